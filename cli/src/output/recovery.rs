//! Recovery of what dead processes left beside a target: half-done swaps (finished from
//! their journal) and stale partial folders (deleted when they carry our marker).

use super::journal::{Journal, Marker, PARTIAL_MARKER, TOOL, exists};
use anyhow::{Context, Result, bail};
use std::path::Path;

/// The PID in `name` = `.{target}.{kind}-{pid}`, if it has that form.
fn pid_of(name: &str, target: &str, kind: &str) -> Option<u32> {
    let digits = name.strip_prefix(&format!(".{target}.{kind}-"))?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Whether process `pid` may still be running (always true without `/proc`).
fn alive(pid: u32) -> bool {
    !Path::new("/proc/self").exists() || Path::new("/proc").join(pid.to_string()).exists()
}

pub(super) fn entries(parent: &Path) -> Vec<String> {
    std::fs::read_dir(parent)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Finish the swaps that dead processes left half done for `parent/name`, whose working names
/// start with `.stem.`.
pub(super) fn recover(parent: &Path, name: &str, stem: &str) -> Result<()> {
    for entry in entries(parent) {
        let Some(pid) = pid_of(&entry, stem, "swap") else {
            continue;
        };
        if alive(pid) {
            continue;
        }
        let path = parent.join(&entry);
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        let Ok(journal) = serde_json::from_slice::<Journal>(&bytes) else {
            continue;
        };
        // Only names of our own making, beside the target.
        let ours = |n: &str, kind: &str| pid_of(n, stem, kind) == Some(pid);
        if journal.tool != TOOL
            || !ours(&journal.partial, "partial")
            || journal.old.as_deref().is_some_and(|o| !ours(o, "old"))
        {
            continue;
        }
        let target = parent.join(name);
        let partial = parent.join(&journal.partial);
        let old = journal.old.as_ref().map(|o| parent.join(o));
        let context = || {
            format!(
                "cannot finish the interrupted replacement of {} (journal {})",
                target.display(),
                path.display()
            )
        };
        if partial.is_dir() {
            if exists(&target).with_context(context)? {
                match &old {
                    Some(old) if !old.exists() => {
                        std::fs::rename(&target, old).with_context(context)?;
                    }
                    _ => bail!(
                        "{}: {} and the complete new result {} both exist; keep one of them and \
                         delete the journal",
                        context(),
                        target.display(),
                        partial.display()
                    ),
                }
            }
            let _ = std::fs::remove_file(partial.join(PARTIAL_MARKER));
            std::fs::rename(&partial, &target).with_context(context)?;
        }
        if let Some(old) = &old
            && old.is_dir()
        {
            std::fs::remove_dir_all(old).with_context(context)?;
        }
        std::fs::remove_file(&path).with_context(context)?;
        eprintln!(
            "note: finished replacing {} (interrupted in process {pid})",
            target.display()
        );
    }
    Ok(())
}

/// Delete `.stem.partial-PID` folders of dead processes that carry our marker.
pub(super) fn remove_stale_partials(parent: &Path, stem: &str) {
    for entry in entries(parent) {
        let Some(pid) = pid_of(&entry, stem, "partial") else {
            continue;
        };
        let path = parent.join(&entry);
        let is_dir = std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_dir());
        let marked = std::fs::read(path.join(PARTIAL_MARKER))
            .ok()
            .and_then(|b| serde_json::from_slice::<Marker>(&b).ok())
            .is_some_and(|m| m.tool == TOOL && m.pid == pid);
        if is_dir && marked && !alive(pid) {
            let _ = std::fs::remove_dir_all(&path);
        }
    }
}
