//! `run.json`: what a reconstruction did, with every resolved parameter. Later stages
//! (`simulate`, `edit`, `mesh`) read it back to know the grid, the spacing and `ΔH`.

use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Largest frame (pixels) a manifest may declare: 2^28, a 16k × 16k frame.
const MAX_PIXELS: u64 = 1 << 28;

/// Finest spacing a manifest may declare, as a fraction of the domain's size.
const MAX_SPACINGS_ACROSS: f32 = 100_000.0;

/// The file name inside a result folder.
pub const MANIFEST_FILE: &str = "run.json";

/// The input video or frame folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputInfo {
    /// Path as given (or a description for built-in inputs).
    pub name: String,
    /// Frame width in pixels.
    pub cols: usize,
    /// Frame height in pixels.
    pub rows: usize,
    /// Frames read (after range and stride).
    pub frames: usize,
}

/// The simulation domain, in domain units (metres by convention).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DomainInfo {
    /// Frame width (x extent).
    pub width: f32,
    /// Frame height (y extent) = `width · rows / cols`.
    pub height: f32,
    /// Still-water depth.
    pub depth: f32,
    /// Pixel size `width / cols`.
    pub dx: f32,
    /// Lower corner of the central region (the frame's footprint), floor at z = 0.
    pub origin: [f32; 3],
    /// Extent of the central region (x, y) and the domain height (z).
    pub extent: [f32; 3],
    /// Unit of length.
    pub units: String,
    /// The axes of every PLY and NPY file of the folder ([`FOLDER_AXES`]; the exports of
    /// `fluidrec mesh` record their own in `mesh/mesh.json`).
    #[serde(default = "folder_axes")]
    pub axes: String,
}

/// The axes of a result folder's own files: fluidrec's coordinates, which Blender (z-up) and
/// ParaView show upright.
pub const FOLDER_AXES: &str = "x right, y up the image, z up; floor at z = 0";

fn folder_axes() -> String {
    FOLDER_AXES.into()
}

/// The light used by shape from shading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LightInfo {
    /// Unit direction towards the light (z up).
    pub direction: [f32; 3],
    /// Slant from the vertical (degrees).
    pub slant_deg: f32,
    /// Tilt in the image plane (degrees).
    pub tilt_deg: f32,
    /// Albedo.
    pub albedo: f32,
    /// True when estimated from the frames, false when given.
    pub estimated: bool,
    /// True when the estimate could not tell the light from its mirror image (tilt + 180°,
    /// which gives the same frames with the surface inverted): see [`Self::alternative`].
    #[serde(default)]
    pub ambiguous: bool,
    /// The other candidate of an estimated light (same slant, tilt + 180°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternative: Option<[f32; 3]>,
    /// Confidence of the estimate's tilt sign (the height skewness over its sampling noise;
    /// below 2.5 it is ambiguous).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sign_confidence: Option<f32>,
}

/// The particle grid the guidance ran on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticleInfo {
    /// Fluid particle spacing `d`.
    pub spacing: f32,
    /// The SPH kernels' support radius `h` (the paper's smooth radius; the layer step of
    /// eq. 4). Absent in results written before it was recorded, which used `h = 2d`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_radius: Option<f32>,
    /// The step of the multilayer targets' copies (eq. 4). Absent in results written before it
    /// was recorded, which stepped by the support radius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layer_step: Option<f32>,
    /// Target sites `(ni, nj)`: the surface layer has one target per site, id `j·ni + i`.
    pub sites: [usize; 2],
    /// `ΔH` of eq. 3: where the surface layer of a flat frame sits.
    pub delta_h: f32,
    /// `multilayer` or `nie2019`.
    pub method: String,
}

impl ParticleInfo {
    /// The support radius `h` of the run (`2d` for results that predate its record).
    pub fn support_radius(&self) -> f32 {
        self.support_radius.unwrap_or(2.0 * self.spacing)
    }

    /// The step of the target layers (the support radius for results that predate its record).
    pub fn layer_step(&self) -> f32 {
        self.layer_step.unwrap_or_else(|| self.support_radius())
    }
}

/// Which part of a longer video a chunk's result holds (`reconstruct --frames A..B
/// --overlap K`), for `fluidrec stitch`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChunkInfo {
    /// The chunk's frames in the whole video's kept frames (the single run's output indices).
    #[serde(flatten)]
    pub range: crate::pipeline::ChunkRange,
    /// Kept frames guided before `start` and dropped (the overlap asked for).
    pub overlap: usize,
    /// The video's stride.
    pub stride: usize,
}

/// One frame's record.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Frame index in the output (0-based, `NNNN` in the file names).
    pub index: usize,
    /// Fluid particles at the end of the frame.
    pub fluid_particles: usize,
    /// Target particles (all layers).
    pub target_particles: usize,
    /// Particles generated during the frame.
    pub born: usize,
    /// Particles removed by extinction during the frame.
    pub died: usize,
    /// SPH steps.
    pub steps: usize,
    /// Wall-clock seconds of the guided simulation of this frame.
    pub simulate_seconds: f64,
    /// Tracking fidelity (`guiding::Tracking`): correlation of the fluid surface with the
    /// frame's surface target layer, both level-removed (None: no fluid surface or flat
    /// targets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_correlation: Option<f64>,
    /// Standard deviation of the fluid surface over that of the surface targets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_amplitude_ratio: Option<f64>,
    /// RMS of the level-removed fluid surface minus targets over the targets' std.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking_error: Option<f64>,
    /// The file the frame was read from, relative to the input folder (a single image: its
    /// name). Absent for a video's frames, for frames made in memory, and in results written
    /// before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_file: Option<String>,
}

impl FrameRecord {
    /// The record of a frame that was only turned into target particles (no fluid).
    pub fn targets_only(index: usize, target_particles: usize) -> Self {
        Self {
            index,
            fluid_particles: 0,
            target_particles,
            born: 0,
            died: 0,
            steps: 0,
            simulate_seconds: 0.0,
            ..Default::default()
        }
    }
}

/// The whole manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// `fluidrec` version that wrote it.
    pub version: String,
    /// Which command wrote it (`reconstruct`, `demo`, `targets`, `simulate`).
    pub command: String,
    /// The input.
    pub input: InputInfo,
    /// The domain.
    pub domain: DomainInfo,
    /// The light.
    pub light: Option<LightInfo>,
    /// The particles.
    pub particles: ParticleInfo,
    /// Every resolved parameter, as the command saw them.
    pub parameters: serde_json::Value,
    /// Wall-clock seconds per stage.
    pub timings: BTreeMap<String, f64>,
    /// Per frame.
    pub frames: Vec<FrameRecord>,
    /// Files per kind, relative to the folder (e.g. `"fluid": "fluid/NNNN.ply"`).
    pub outputs: BTreeMap<String, String>,
    /// The part of the video a chunk holds (absent: the whole run's frames).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chunk: Option<ChunkInfo>,
}

impl RunManifest {
    /// Write as pretty JSON into `dir/run.json`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(MANIFEST_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(self)?)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Read `dir/run.json` (at most [`crate::limits::MAX_MANIFEST_FILE`] bytes) and check
    /// the values later stages compute with ([`Self::validate`]).
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST_FILE);
        let text = crate::limits::read_text_capped(&path, crate::limits::MAX_MANIFEST_FILE)
            .with_context(|| {
                format!(
                    "cannot read {} (is {} a fluidrec result folder?)",
                    path.display(),
                    dir.display()
                )
            })?;
        let manifest: Self = serde_json::from_str(&text)
            .with_context(|| format!("{} is not valid", path.display()))?;
        manifest
            .validate()
            .with_context(|| format!("{} is not valid", path.display()))?;
        Ok(manifest)
    }

    /// Check the numbers that `simulate`, `edit` and `mesh` compute with: sizes that fit in
    /// memory, lengths that are finite, positive and physical, a spacing that fits the domain.
    /// A hand-edited or damaged `run.json` is refused here, naming the field, instead of
    /// reaching a solver.
    pub fn validate(&self) -> Result<()> {
        let (cols, rows) = (self.input.cols, self.input.rows);
        ensure!(
            cols >= 1 && rows >= 1 && (cols as u64) * (rows as u64) <= MAX_PIXELS,
            "input size {cols}×{rows} is outside 1..={MAX_PIXELS} pixels"
        );
        let d = &self.domain;
        for (name, v) in [
            ("domain.width", d.width),
            ("domain.height", d.height),
            ("domain.depth", d.depth),
            ("domain.dx", d.dx),
        ] {
            crate::limits::check_length(name, v)?;
        }
        let p = &self.particles;
        let d_max = d.width.max(d.depth);
        ensure!(
            p.spacing.is_finite() && p.spacing > 0.0 && p.spacing <= d_max,
            "particles.spacing = {} must be > 0 and at most the domain's size ({d_max} m)",
            p.spacing
        );
        ensure!(
            p.spacing >= d_max / MAX_SPACINGS_ACROSS,
            "particles.spacing = {} is finer than 1/{MAX_SPACINGS_ACROSS} of the domain",
            p.spacing
        );
        let h = p.support_radius();
        ensure!(
            h.is_finite() && h >= p.spacing && h <= 10.0 * p.spacing,
            "particles.support_radius = {h} must lie between 1 and 10 spacings"
        );
        ensure!(
            p.delta_h.is_finite() && p.delta_h.abs() <= d.depth + d_max,
            "particles.delta_h = {} is not a level inside a domain of depth {} m",
            p.delta_h,
            d.depth
        );
        let across = |len: f32| (len / p.spacing) as f64 + 3.0;
        ensure!(
            (p.sites[0] as f64) <= across(d.width) && (p.sites[1] as f64) <= across(d.height),
            "particles.sites {:?} do not fit a {}×{} m frame at spacing {}",
            p.sites,
            d.width,
            d.height,
            p.spacing
        );
        Ok(())
    }
}

/// `dir/<kind>/NNNN.<ext>`.
pub fn frame_path(dir: &Path, kind: &str, index: usize, ext: &str) -> std::path::PathBuf {
    dir.join(kind).join(format!("{index:04}.{ext}"))
}
