//! What a swap leaves on disk: the partial folder's marker, the result marker, the journal of
//! a swap in progress, and the check of what a path is.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The marker file inside a partial folder while it is being written.
pub const PARTIAL_MARKER: &str = ".fluidrec-partial";
/// What the partial marker and the result marker hold.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct Marker {
    pub(super) tool: String,
    pub(super) command: String,
    pub(super) pid: u32,
}

/// The journal of a swap in progress, beside the target.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct Journal {
    pub(super) tool: String,
    /// File name of the complete new result.
    pub(super) partial: String,
    /// File name the old result is moved to, when there is one.
    pub(super) old: Option<String>,
}

pub(super) const TOOL: &str = "fluidrec";

/// Whether `path` is an existing folder; an error for a file or a symbolic link.
pub(super) fn exists(path: &Path) -> Result<bool> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => bail!(
            "{} is a symbolic link: fluidrec never replaces a link (or what it points to); write \
             the results to a path that is not a link",
            path.display()
        ),
        Ok(m) if m.is_dir() => Ok(true),
        Ok(_) => bail!(
            "{} is a file, not a folder: fluidrec writes a result folder and never replaces a \
             file; choose another output folder",
            path.display()
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(e).with_context(|| format!("cannot inspect {}", path.display())),
    }
}
