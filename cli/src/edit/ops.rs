//! The edit operations as data: what a command line, the editor or a batch file asks for, and
//! the manifests the operations write.

use anyhow::{Result, ensure};
use editing::{ExtractParams, FrameRange, FuseParams, Region, SelectParams, Selection};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The file `edit select` writes into its folder.
pub const SELECTION_FILE: &str = "selection.json";
/// The file `edit extract` writes into its folder.
pub const FEATURE_FILE: &str = "feature.json";

/// How an operation picks particles: an earlier selection and/or regions, intersected.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Pick {
    /// The `name` of an earlier `select` operation of the batch, or a selection folder (or its
    /// selection.json) written by `edit select`.
    pub selection: Option<String>,
    /// Regions read on `frame`, e.g. `{ kind = "click", x = 1.2, y = 0.8, radius = 0.3 }`,
    /// `{ kind = "polygon", points = [[x, y], …] }`, `{ kind = "height", min = 0.3, max = 0.5 }`.
    pub regions: Vec<Region>,
    /// The frame the regions are read on. Default 0.
    pub frame: usize,
    /// The id buffer (pixel size and splat radius in units of the particle spacing).
    pub render: SelectParams,
}

/// `kind = "select"`: pick particles of a scene (the fields of [`Pick`] inline).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectOp {
    /// The scene folder (or the `out` of an earlier `fuse`).
    pub scene: PathBuf,
    /// A name later operations refer to (`selection = "name"`).
    #[serde(default)]
    pub name: Option<String>,
    /// Output folder (selection.json, selected.ply); optional in a batch.
    #[serde(default)]
    pub out: Option<PathBuf>,
    /// As [`Pick::selection`].
    #[serde(default)]
    pub selection: Option<String>,
    /// As [`Pick::regions`].
    #[serde(default)]
    pub regions: Vec<Region>,
    /// As [`Pick::frame`].
    #[serde(default)]
    pub frame: usize,
    /// As [`Pick::render`].
    #[serde(default)]
    pub render: SelectParams,
}

impl SelectOp {
    /// What to select.
    pub fn pick(&self) -> Pick {
        Pick {
            selection: self.selection.clone(),
            regions: self.regions.clone(),
            frame: self.frame,
            render: self.render,
        }
    }
}

/// `kind = "extract"`: a selected feature as its own sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtractOp {
    /// The scene folder.
    pub scene: PathBuf,
    /// A name later `fuse` operations refer to (`feature = "name"`).
    #[serde(default)]
    pub name: Option<String>,
    /// Output folder (feature.json, frames/NNNN.ply).
    pub out: PathBuf,
    /// The feature S.
    pub select: Pick,
    /// Scene frames to extract; default all.
    #[serde(default)]
    pub frames: Option<FrameRange>,
    /// The local mean.
    #[serde(default)]
    pub params: ExtractParams,
}

/// `kind = "fuse"`: a feature laid onto an area M of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuseOp {
    /// The scene folder to edit (or the `out` of an earlier `fuse`).
    pub scene: PathBuf,
    /// The `name` of an earlier `extract`, or a feature folder.
    pub feature: String,
    /// Output folder: the edited scene.
    pub out: PathBuf,
    /// The edited area M.
    pub area: Pick,
    /// Position, rotation and scale, the frame ranges, ϖ and τ (see `editing::FuseParams`).
    #[serde(default)]
    pub params: FuseParams,
}

/// One operation of a batch, tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EditOp {
    /// Pick particles.
    Select(SelectOp),
    /// Extract a feature.
    Extract(ExtractOp),
    /// Fuse a feature into a scene.
    Fuse(FuseOp),
}

impl EditOp {
    pub(crate) fn out(&self) -> Option<&Path> {
        match self {
            EditOp::Select(op) => op.out.as_deref(),
            EditOp::Extract(op) => Some(&op.out),
            EditOp::Fuse(op) => Some(&op.out),
        }
    }

    pub(crate) fn kind(&self) -> &'static str {
        match self {
            EditOp::Select(_) => "select",
            EditOp::Extract(_) => "extract",
            EditOp::Fuse(_) => "fuse",
        }
    }
}

/// A batch file: `[[op]]` tables run in order.
///
/// ```toml
/// [[op]]
/// kind = "extract"
/// scene = "out/fountain"
/// name = "fountain"
/// out = "out/edits/fountain-feature"
/// select = { regions = [{ kind = "click", x = 1.76, y = 1.44, radius = 0.4 }] }
///
/// [[op]]
/// kind = "fuse"
/// scene = "out/calm"
/// feature = "fountain"
/// out = "out/edits/calm-with-fountain"
/// area = { regions = [{ kind = "click", x = 1.2, y = 1.0, radius = 0.5 }] }
/// params = { placement = { position = [1.2, 1.0] } }
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchFile {
    /// The operations.
    #[serde(rename = "op")]
    pub ops: Vec<EditOp>,
}

/// Parse a batch file's text.
pub fn parse_batch(text: &str) -> Result<BatchFile> {
    let batch: BatchFile = toml::from_str(text)?;
    ensure!(
        !batch.ops.is_empty(),
        "the batch lists no operation ([[op]])"
    );
    Ok(batch)
}

/// `selection.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionManifest {
    /// Tool version.
    pub version: String,
    /// `edit select`.
    pub command: String,
    /// The scene folder as given.
    pub scene: String,
    /// The scene's particle spacing.
    pub spacing: f32,
    /// The scene's target sites `[ni, nj]`: the ids are `j·ni + i`.
    pub sites: [usize; 2],
    /// How the selection was made.
    pub pick: Pick,
    /// The selected surface ids.
    pub ids: Selection,
}

/// One frame of `feature.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureFrame {
    /// Frame index in the feature (`frames/NNNN.ply`).
    pub index: usize,
    /// The scene frame it was extracted from.
    pub source_frame: usize,
    /// Particles.
    pub particles: usize,
    /// The local mean subtracted from the heights.
    pub base: f32,
}

/// `feature.json`: an extracted feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureManifest {
    /// Tool version.
    pub version: String,
    /// `edit extract`.
    pub command: String,
    /// The source scene folder as given.
    pub scene: String,
    /// The source's particle spacing.
    pub spacing: f32,
    /// The source's target sites `[ni, nj]` (the feature keeps the source ids).
    pub sites: [usize; 2],
    /// The centroid of S in frame 0, placed by `fuse`.
    pub anchor: [f32; 2],
    /// How S was selected.
    pub pick: Pick,
    /// Extraction parameters.
    pub params: ExtractParams,
    /// Per frame.
    pub frames: Vec<FeatureFrame>,
    /// Files, relative to the folder.
    pub outputs: BTreeMap<String, String>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use editing::Timing;

    #[test]
    fn batch_files_parse_with_defaults_and_refuse_unknown_fields() {
        let text = r#"
            [[op]]
            kind = "select"
            scene = "out/a"
            name = "s"
            regions = [{ kind = "click", x = 1.0, y = 2.0, radius = 0.5 }, { kind = "height", min = 0.1, max = 0.2 }]

            [[op]]
            kind = "extract"
            scene = "out/a"
            out = "out/f"
            select = { selection = "s" }

            [[op]]
            kind = "fuse"
            scene = "out/b"
            feature = "out/f"
            out = "out/c"
            area = { regions = [{ kind = "polygon", points = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]] }] }
            params = { placement = { position = [0.5, 0.5], rotation_deg = 30.0 }, timing = "clamp", weight = { tau = 1.0 } }
        "#;
        let batch = parse_batch(text).unwrap();
        assert_eq!(batch.ops.len(), 3);
        let EditOp::Fuse(f) = &batch.ops[2] else {
            panic!("{:?}", batch.ops[2])
        };
        assert_eq!(f.params.placement.rotation_deg, 30.0);
        assert_eq!(f.params.placement.scale, 1.0);
        assert_eq!(f.params.timing, Timing::Clamp);
        assert_eq!(f.params.ring_width, 2);
        let bad = text.replace("rotation_deg", "rotation");
        assert!(parse_batch(&bad).is_err());
        let bad = text.replace("name = \"s\"", "nmae = \"s\"");
        let err = format!("{:#}", parse_batch(&bad).unwrap_err());
        assert!(err.contains("nmae"), "{err}");
    }
}
