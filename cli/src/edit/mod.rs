//! `fluidrec edit select|extract|fuse|batch`: fluid editing on the target particles of result
//! folders (paper §6, §7.5), with the [`editing`] crate doing the work.
//!
//! - `select` reads a region (click with a radius, polygon, height range, an earlier
//!   selection; several are intersected) on one frame's top view and writes
//!   `selection.json` (the ids, which hold for every frame) and `selected.ply`.
//! - `extract` writes the selected feature S as `frames/NNNN.ply` (surface targets, heights
//!   relative to the local mean, velocities kept) and `feature.json`.
//! - `fuse` lays a feature onto an area M of a scene with the dynamic weight (eqs. 12–15) and
//!   writes an edited *scene* folder: `run.json` (the source's, with the edit appended to its
//!   `parameters.edits`) and `targets/NNNN.ply` with every layer rebuilt by
//!   [`editing::Fusion::frame_targets`] in the layout of the scene's recorded model, spacing and
//!   layer step ([`editing::TargetLayout`]; a fusion whose every weight is 0 is refused), so
//!   `fluidrec simulate --targets DIR` runs on it.
//! - `serve` opens the interactive editor ([`crate::serve`]): a local page doing the above
//!   with live feedback, which logs its operations and writes them as a batch file.
//! - `batch` runs a TOML file of such operations in order ([`BatchFile`]); later operations
//!   may use what earlier ones made, by `name` or by their `out` folder. Every output folder
//!   is staged and only committed when the whole batch succeeded: a failed batch leaves none.
//!
//! Coordinates are the scene's domain coordinates in metres (x right, y up, origin at the
//! lower-left corner of the frame; pixel `(col, row)` is at `x = (col + ½)·dx`,
//! `y = (rows − row − ½)·dx`).

mod ops;
mod runner;

pub use ops::{
    BatchFile, EditOp, ExtractOp, FEATURE_FILE, FeatureFrame, FeatureManifest, FuseOp, Pick,
    SELECTION_FILE, SelectOp, SelectionManifest, parse_batch,
};
pub use runner::{load_feature, run_ops};
