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
//!   [`guiding::multilayer`], so `fluidrec simulate --targets DIR` runs on it.
//! - `serve` opens the interactive editor ([`crate::serve`]): a local page doing the above
//!   with live feedback, which logs its operations and writes them as a batch file.
//! - `batch` runs a TOML file of such operations in order ([`BatchFile`]); later operations
//!   may use what earlier ones made, by `name` or by their `out` folder. Every output folder
//!   is staged and only committed when the whole batch succeeded: a failed batch leaves none.
//!
//! Coordinates are the scene's domain coordinates in metres (x right, y up, origin at the
//! lower-left corner of the frame; pixel `(col, row)` is at `x = (col + ½)·dx`,
//! `y = (rows − row − ½)·dx`).

use crate::manifest::{MANIFEST_FILE, RunManifest, frame_path};
use crate::output::OutputDir;
use crate::pipeline::{read_targets, write_targets};
use anyhow::{Context, Result, bail, ensure};
use editing::{
    Counting, ExtractParams, Feature, FrameRange, FuseParams, Placement, Region, SelectParams,
    Selection, Timing, WeightParams,
};
use guiding::TargetParticles;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::str::FromStr;
use std::time::Instant;

/// The file `edit select` writes into its folder.
pub const SELECTION_FILE: &str = "selection.json";
/// The file `edit extract` writes into its folder.
pub const FEATURE_FILE: &str = "feature.json";

/// The `fluidrec edit` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum EditCommand {
    /// Select surface targets of one frame from the top view and save the selection (its ids
    /// hold for every frame of the scene).
    Select {
        /// The scene: a result folder with run.json and targets/NNNN.ply.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The region to select.
        #[command(flatten)]
        region: RegionArgs,
        /// Output folder (selection.json, selected.ply).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Extract a selected feature S as its own target sequence (frames/NNNN.ply with heights
    /// relative to the local mean, feature.json).
    Extract {
        /// The scene to extract from.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The feature S.
        #[command(flatten)]
        region: RegionArgs,
        /// Scene frames to extract, `A..B` (half-open) or `A..`; default all.
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        frames: Option<FrameRange>,
        /// Width in particles of the ring around S whose mean height is the local mean.
        #[arg(long, default_value_t = 2)]
        ring_width: usize,
        /// Output folder.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Fuse a feature into the area M of a scene with the dynamic weight (eqs. 12–15) and
    /// write the edited scene (run.json, targets/NNNN.ply with all layers).
    Fuse {
        /// The scene to edit.
        #[arg(long, value_name = "DIR")]
        scene: PathBuf,
        /// The feature folder written by `fluidrec edit extract`.
        #[arg(long, value_name = "DIR")]
        feature: PathBuf,
        /// The edited area M.
        #[command(flatten)]
        area: RegionArgs,
        /// Where the feature's anchor (the centroid of S) goes, `X,Y` in metres; default the
        /// centroid of M.
        #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_hyphen_values = true)]
        at: Option<[f32; 2]>,
        /// Rotation of the feature, degrees counter-clockwise seen from the top.
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        rotate: f32,
        /// Horizontal scale of the feature.
        #[arg(long, default_value_t = 1.0)]
        scale: f32,
        /// Scale of the feature's heights (relative to its local mean).
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        height_scale: f32,
        /// Scene frames to edit, `A..B` or `A..`; default all (the others are copied).
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        scene_frames: Option<FrameRange>,
        /// Feature frames to use, `A..B` or `A..`; default all.
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        feature_frames: Option<FrameRange>,
        /// Hold the feature's last frame when the scene has more frames (default: loop).
        #[arg(long)]
        clamp: bool,
        /// The threshold ϖ of eq. 15 in particles; default `--varpi-fraction` × the mean of
        /// all counts C1..C4.
        #[arg(long)]
        varpi: Option<f32>,
        /// ϖ as a fraction of the mean count.
        #[arg(long, default_value_t = 0.5)]
        varpi_fraction: f32,
        /// The proportion coefficient τ of eq. 15; default 1/ϖ (ζ reaches 1 at D = ϖ).
        #[arg(long)]
        tau: Option<f32>,
        /// Count C1..C4 over the four quadrants (the paper's words taken literally) instead of
        /// along the four axes to the edge of M.
        #[arg(long)]
        quadrants: bool,
        /// Width in particles of the ring around the fused area whose mean height the
        /// feature's relative heights are added to.
        #[arg(long, default_value_t = 2)]
        ring_width: usize,
        /// Accept a feature of another particle spacing and resample it bilinearly.
        #[arg(long)]
        resample: bool,
        /// Output folder: the edited scene.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
    },
    /// Open the interactive editor: a local web page to select features, place them onto an
    /// area of a second scene with a live preview of the fused heights, and save, apply and
    /// write the session as a batch file (see `fluidrec::serve`).
    Serve {
        /// Scene folders (run.json and targets/NNNN.ply); the page edits between them.
        #[arg(value_name = "SCENE_DIR", required = true)]
        scenes: Vec<PathBuf>,
        /// Port on 127.0.0.1 (0: any free port).
        #[arg(long, default_value_t = crate::serve::DEFAULT_PORT)]
        port: u16,
        /// Loopback address to bind (127.0.0.1 or ::1).
        #[arg(long, default_value = "127.0.0.1")]
        host: std::net::IpAddr,
        /// Where saved features, fused scenes and batch files go (new folders only).
        #[arg(long, value_name = "DIR", default_value = "out/edits")]
        out: PathBuf,
    },
    /// Run a TOML file of edit operations in order (see examples/edits/).
    Batch {
        /// The batch file.
        file: PathBuf,
        /// Replace existing output folders.
        #[arg(long)]
        force: bool,
    },
}

/// A region on the command line; several given are intersected.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RegionArgs {
    /// A click at X,Y (metres) selecting what the top-view id buffer shows within radius R.
    #[arg(long, value_name = "X,Y,R", value_parser = parse_click, allow_hyphen_values = true)]
    pub click: Option<[f32; 3]>,
    /// A polygon `X1,Y1;X2,Y2;X3,Y3;…` (metres): the surface targets inside it.
    #[arg(long, value_name = "X,Y;X,Y;…", allow_hyphen_values = true)]
    pub polygon: Option<Polygon>,
    /// Surface heights `MIN,MAX` (metres above the floor).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_pair, allow_hyphen_values = true)]
    pub height: Option<[f32; 2]>,
    /// A selection folder (or its selection.json) written by `fluidrec edit select`.
    #[arg(long, value_name = "DIR")]
    pub selection: Option<PathBuf>,
    /// The frame the regions are read on.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
}

/// A polygon given as `X1,Y1;X2,Y2;…`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon(pub Vec<[f32; 2]>);

impl FromStr for Polygon {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        s.split(';')
            .filter(|v| !v.trim().is_empty())
            .map(parse_pair)
            .collect::<Result<Vec<_>, _>>()
            .map(Polygon)
    }
}

fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got `{s}`"));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p
            .parse::<f32>()
            .map_err(|e| format!("`{p}` is not a number ({e})"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(out)
}

fn parse_click(s: &str) -> Result<[f32; 3], String> {
    parse_floats::<3>(s)
}

fn parse_pair(s: &str) -> Result<[f32; 2], String> {
    parse_floats::<2>(s)
}

fn parse_range(s: &str) -> Result<FrameRange, String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected A..B or A.., got `{s}`"))?;
    let start = a
        .trim()
        .parse()
        .map_err(|e| format!("`{a}` is not a frame index ({e})"))?;
    let end = if b.trim().is_empty() {
        usize::MAX
    } else {
        b.trim()
            .parse()
            .map_err(|e| format!("`{b}` is not a frame index ({e})"))?
    };
    Ok(FrameRange { start, end })
}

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

impl RegionArgs {
    fn to_pick(&self) -> Pick {
        let mut regions = Vec::new();
        if let Some([x, y, radius]) = self.click {
            regions.push(Region::Click { x, y, radius });
        }
        if let Some(p) = &self.polygon {
            regions.push(Region::Polygon {
                points: p.0.clone(),
            });
        }
        if let Some([min, max]) = self.height {
            regions.push(Region::Height { min, max });
        }
        Pick {
            selection: self
                .selection
                .as_ref()
                .map(|p| p.to_string_lossy().into_owned()),
            regions,
            frame: self.frame,
            render: SelectParams::default(),
        }
    }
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
    fn out(&self) -> Option<&Path> {
        match self {
            EditOp::Select(op) => op.out.as_deref(),
            EditOp::Extract(op) => Some(&op.out),
            EditOp::Fuse(op) => Some(&op.out),
        }
    }

    fn kind(&self) -> &'static str {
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

/// Run one `fluidrec edit` subcommand; prints a summary unless `quiet`.
pub fn run_edit(cmd: &EditCommand, quiet: bool) -> Result<()> {
    let (op, force) = match cmd {
        EditCommand::Batch { file, force } => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let batch =
                parse_batch(&text).with_context(|| format!("{} is not valid", file.display()))?;
            run_ops(&batch.ops, *force, quiet)?;
            return Ok(());
        }
        EditCommand::Serve {
            scenes,
            port,
            host,
            out,
        } => {
            let server = crate::serve::serve(crate::serve::ServeConfig {
                scenes: scenes.clone(),
                out: out.clone(),
                host: *host,
                port: *port,
            })?;
            // The address is printed even with --quiet: without it the editor cannot be used.
            println!(
                "fluidrec editor on {} (writes into {}; Ctrl-C to stop)",
                server.url(),
                out.display()
            );
            server.wait();
            return Ok(());
        }
        EditCommand::Select {
            scene,
            region,
            out,
            force,
        } => (
            {
                let pick = region.to_pick();
                EditOp::Select(SelectOp {
                    scene: scene.clone(),
                    name: None,
                    out: Some(out.clone()),
                    selection: pick.selection,
                    regions: pick.regions,
                    frame: pick.frame,
                    render: pick.render,
                })
            },
            *force,
        ),
        EditCommand::Extract {
            scene,
            region,
            frames,
            ring_width,
            out,
            force,
        } => (
            EditOp::Extract(ExtractOp {
                scene: scene.clone(),
                name: None,
                out: out.clone(),
                select: region.to_pick(),
                frames: *frames,
                params: ExtractParams {
                    ring_width: *ring_width,
                },
            }),
            *force,
        ),
        EditCommand::Fuse {
            scene,
            feature,
            area,
            at,
            rotate,
            scale,
            height_scale,
            scene_frames,
            feature_frames,
            clamp,
            varpi,
            varpi_fraction,
            tau,
            quadrants,
            ring_width,
            resample,
            out,
            force,
        } => (
            EditOp::Fuse(FuseOp {
                scene: scene.clone(),
                feature: feature.to_string_lossy().into_owned(),
                out: out.clone(),
                area: area.to_pick(),
                params: FuseParams {
                    placement: Placement {
                        position: *at,
                        rotation_deg: *rotate,
                        scale: *scale,
                        height_scale: *height_scale,
                    },
                    scene_frames: *scene_frames,
                    feature_frames: *feature_frames,
                    timing: if *clamp { Timing::Clamp } else { Timing::Loop },
                    weight: WeightParams {
                        counting: if *quadrants {
                            Counting::Quadrants
                        } else {
                            Counting::Axes
                        },
                        varpi: *varpi,
                        varpi_fraction: *varpi_fraction,
                        tau: *tau,
                    },
                    ring_width: *ring_width,
                    resample: *resample,
                },
            }),
            *force,
        ),
    };
    run_ops(std::slice::from_ref(&op), force, quiet)?;
    Ok(())
}

/// Run operations in order. Every output folder is created first (so an existing one fails
/// before any work), filled as its operation runs (later operations read earlier outputs from
/// there), and all are committed at the end; on any error none is. Returns the folders.
pub fn run_ops(ops: &[EditOp], force: bool, quiet: bool) -> Result<Vec<PathBuf>> {
    let mut runner = Runner::new();
    let mut names: HashMap<&str, usize> = HashMap::new();
    for (k, op) in ops.iter().enumerate() {
        let name = match op {
            EditOp::Select(s) => s.name.as_deref(),
            EditOp::Extract(e) => e.name.as_deref(),
            EditOp::Fuse(_) => None,
        };
        if let Some(name) = name
            && let Some(first) = names.insert(name, k)
        {
            bail!(
                "operations {} and {} are both named `{name}`",
                first + 1,
                k + 1
            );
        }
        if let EditOp::Select(s) = op {
            ensure!(
                s.name.is_some() || s.out.is_some(),
                "operation {} (select) needs a `name` or an `out` folder",
                k + 1
            );
        }
        if let Some(out) = op.out() {
            ensure!(
                !runner.redirect.contains_key(out),
                "operation {} writes {} again",
                k + 1,
                out.display()
            );
            let dir = OutputDir::create(out, force)?;
            runner
                .redirect
                .insert(out.to_path_buf(), (dir.path().to_path_buf(), k));
            runner.staged.push(dir);
        }
    }
    for (k, op) in ops.iter().enumerate() {
        let start = Instant::now();
        let what = format!("operation {} ({})", k + 1, op.kind());
        runner.current = k;
        let summary = match op {
            EditOp::Select(s) => runner.select(s),
            EditOp::Extract(e) => runner.extract(e),
            EditOp::Fuse(f) => runner.fuse(f, start),
        }
        .with_context(|| what.clone())?;
        if !quiet {
            println!("{what}: {summary} ({:.2} s)", start.elapsed().as_secs_f64());
        }
    }
    let mut done = Vec::new();
    for dir in runner.staged {
        done.push(dir.commit()?);
    }
    Ok(done)
}

/// A scene's surface layers, in memory.
struct Scene {
    /// The folder as the user named it (for messages and manifests).
    name: String,
    /// Where its files are (a staged folder for outputs of this batch).
    dir: PathBuf,
    manifest: RunManifest,
    surfaces: Vec<TargetParticles>,
}

impl Scene {
    fn spacing(&self) -> f32 {
        self.manifest.particles.spacing
    }

    fn sites(&self) -> [usize; 2] {
        self.manifest.particles.sites
    }
}

struct Runner {
    staged: Vec<OutputDir>,
    /// Output folder → (its staged folder, the operation writing it).
    redirect: HashMap<PathBuf, (PathBuf, usize)>,
    /// The operation running.
    current: usize,
    scenes: HashMap<PathBuf, Rc<Scene>>,
    selections: HashMap<String, (Selection, [usize; 2])>,
    features: HashMap<String, PathBuf>,
}

impl Runner {
    fn new() -> Self {
        Self {
            staged: Vec::new(),
            redirect: HashMap::new(),
            current: 0,
            scenes: HashMap::new(),
            selections: HashMap::new(),
            features: HashMap::new(),
        }
    }

    /// Where the files of `path` are now: the staged folder when an earlier operation of
    /// this batch wrote it, else the path itself (also when this or a later operation is
    /// about to replace it, e.g. an in-place `fuse` with `--force`).
    fn resolve(&self, path: &Path) -> PathBuf {
        match self.redirect.get(path) {
            Some((staged, writer)) if *writer < self.current => staged.clone(),
            _ => path.to_path_buf(),
        }
    }

    /// The staged folder of an output.
    fn staged(&self, out: &Path) -> PathBuf {
        self.redirect.get(out).expect("created up front").0.clone()
    }

    fn scene(&mut self, path: &Path) -> Result<Rc<Scene>> {
        let dir = self.resolve(path);
        if let Some(s) = self.scenes.get(&dir) {
            return Ok(s.clone());
        }
        let scene = Rc::new(
            load_scene(path, &dir)
                .with_context(|| format!("cannot load the scene {}", path.display()))?,
        );
        self.scenes.insert(dir, scene.clone());
        Ok(scene)
    }

    /// The particles a [`Pick`] selects in a scene.
    fn pick(&self, pick: &Pick, scene: &Scene, what: &str) -> Result<Selection> {
        ensure!(
            pick.selection.is_some() || !pick.regions.is_empty(),
            "{what}: give a region (click, polygon, height) or a selection"
        );
        let mut chosen: Option<Selection> = None;
        if let Some(name) = &pick.selection {
            let (sel, sites) = match self.selections.get(name) {
                Some(s) => s.clone(),
                None => {
                    let m = read_selection(&self.resolve(Path::new(name))).with_context(|| {
                        format!(
                            "{what}: `{name}` is neither an earlier selection nor a selection folder"
                        )
                    })?;
                    (m.ids, m.sites)
                }
            };
            ensure!(
                sites == scene.sites(),
                "{what}: the selection `{name}` was made on a scene of {sites:?} sites, {} has {:?}",
                scene.name,
                scene.sites()
            );
            chosen = Some(sel);
        }
        let frame = scene.surfaces.get(pick.frame).with_context(|| {
            format!(
                "{what}: frame {} is not among the {} frames of {}",
                pick.frame,
                scene.surfaces.len(),
                scene.name
            )
        })?;
        for region in &pick.regions {
            let sel = editing::select(frame, scene.spacing(), region, &pick.render)
                .with_context(|| format!("{what} in {}", scene.name))?;
            chosen = Some(match chosen {
                Some(c) => c.intersection(&sel),
                None => sel,
            });
        }
        let sel = chosen.expect("checked above");
        ensure!(
            !sel.is_empty(),
            "{what} in {}: the selection hits nothing (the regions do not intersect)",
            scene.name
        );
        Ok(sel)
    }

    fn select(&mut self, op: &SelectOp) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let pick = op.pick();
        let sel = self.pick(&pick, &scene, "the region")?;
        if let Some(out) = &op.out {
            let dir = self.staged(out);
            let manifest = SelectionManifest {
                version: env!("CARGO_PKG_VERSION").into(),
                command: "edit select".into(),
                scene: scene.name.clone(),
                spacing: scene.spacing(),
                sites: scene.sites(),
                pick: pick.clone(),
                ids: sel.clone(),
            };
            write_json(&dir.join(SELECTION_FILE), &manifest)?;
            let frame = &scene.surfaces[pick.frame];
            let keep: Vec<usize> = (0..frame.len())
                .filter(|&k| sel.contains(frame.ids[k]))
                .collect();
            write_targets(&dir.join("selected.ply"), &subset(frame, &keep))?;
        }
        if let Some(name) = &op.name {
            self.selections
                .insert(name.clone(), (sel.clone(), scene.sites()));
        }
        Ok(format!(
            "{} particles of {} selected{}",
            sel.len(),
            scene.name,
            op.out
                .as_ref()
                .map(|o| format!(" → {}", o.display()))
                .unwrap_or_default()
        ))
    }

    fn extract(&mut self, op: &ExtractOp) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let sel = self.pick(&op.select, &scene, "the feature S")?;
        let n = scene.surfaces.len();
        let range = op.frames.unwrap_or(FrameRange { start: 0, end: n });
        ensure!(
            range.start < range.end && range.start < n,
            "the extracted frames {}..{} do not overlap the {n} frames of {} (0..{n})",
            range.start,
            if range.end == usize::MAX {
                String::new()
            } else {
                range.end.to_string()
            },
            scene.name
        );
        let frames = &scene.surfaces[range.start..range.end.min(n)];
        let feature = editing::extract(frames, scene.spacing(), &sel, &op.params)
            .with_context(|| format!("cannot extract the feature from {}", scene.name))?;
        let dir = self.staged(&op.out);
        std::fs::create_dir_all(dir.join("frames"))?;
        let mut records = Vec::with_capacity(feature.len());
        for (k, frame) in feature.frames.iter().enumerate() {
            write_targets(&frame_path(&dir, "frames", k, "ply"), frame)?;
            records.push(FeatureFrame {
                index: k,
                source_frame: range.start + k,
                particles: frame.len(),
                base: feature.base[k],
            });
        }
        let manifest = FeatureManifest {
            version: env!("CARGO_PKG_VERSION").into(),
            command: "edit extract".into(),
            scene: scene.name.clone(),
            spacing: scene.spacing(),
            sites: scene.sites(),
            anchor: feature.anchor,
            pick: op.select.clone(),
            params: op.params,
            frames: records,
            outputs: BTreeMap::from([("frames".into(), "frames/NNNN.ply".into())]),
        };
        write_json(&dir.join(FEATURE_FILE), &manifest)?;
        if let Some(name) = &op.name {
            self.features.insert(name.clone(), op.out.clone());
        }
        Ok(format!(
            "{} particles × {} frames of {} → {}",
            sel.len(),
            feature.len(),
            scene.name,
            op.out.display()
        ))
    }

    fn fuse(&mut self, op: &FuseOp, start: Instant) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let feature_dir = self
            .features
            .get(&op.feature)
            .cloned()
            .unwrap_or_else(|| PathBuf::from(&op.feature));
        let (feature, feature_manifest) =
            load_feature(&self.resolve(&feature_dir)).with_context(|| {
                format!(
                    "`{}` is neither an earlier extract nor a feature folder",
                    op.feature
                )
            })?;
        let area = self.pick(&op.area, &scene, "the edited area M")?;
        let fusion = editing::fuse(
            &scene.surfaces,
            scene.spacing(),
            &area,
            &feature,
            &op.params,
        )
        .map_err(|e| {
            let hint = match e {
                editing::EditError::SpacingMismatch { .. } => {
                    " (pass --resample, or `resample = true` in a batch's fuse params)"
                }
                _ => "",
            };
            anyhow::anyhow!("{e}{hint}")
        })
        .with_context(|| {
            format!(
                "cannot fuse the feature {} into {}",
                feature_dir.display(),
                scene.name
            )
        })?;

        let dir = self.staged(&op.out);
        std::fs::create_dir_all(dir.join("targets"))?;
        let d = scene.spacing();
        let [ni, nj] = scene.sites();
        let stride = u32::try_from(ni * nj).context("too many target sites")?;
        let single_layer = scene.manifest.particles.method == "nie2019";
        let edited: HashMap<usize, &editing::FrameFusion> =
            fusion.report.iter().map(|r| (r.scene_frame, r)).collect();
        let mut manifest = scene.manifest.clone();
        for (k, record) in manifest.frames.iter_mut().enumerate() {
            let path = frame_path(&dir, "targets", record.index, "ply");
            let count = if edited.contains_key(&k) {
                let targets = if single_layer {
                    fusion.frames[k].clone()
                } else {
                    guiding::multilayer(&fusion.frames[k], 2.0 * d, 0.5 * d, stride)
                };
                write_targets(&path, &targets)?;
                targets.len()
            } else {
                let source = frame_path(&scene.dir, "targets", record.index, "ply");
                std::fs::copy(&source, &path)
                    .with_context(|| format!("cannot copy {}", source.display()))?;
                record.target_particles
            };
            // The folder holds targets only: no fluid was simulated for it.
            *record = crate::manifest::FrameRecord {
                index: record.index,
                fluid_particles: 0,
                target_particles: count,
                born: 0,
                died: 0,
                steps: 0,
                simulate_seconds: 0.0,
                ..Default::default()
            };
        }
        let report: Vec<serde_json::Value> = fusion
            .report
            .iter()
            .map(|r| {
                serde_json::json!({
                    "scene_frame": r.scene_frame,
                    "feature_frame": r.feature_frame,
                    "fused": r.fused,
                    "weighted": r.weighted,
                    "max_zeta": r.max_zeta,
                    "varpi": r.varpi,
                    "tau": r.tau,
                    "base": r.base,
                })
            })
            .collect();
        let entry = serde_json::json!({
            "command": "edit fuse",
            "scene": scene.name,
            "feature": {
                "folder": feature_dir.display().to_string(),
                "source_scene": feature_manifest.scene,
                "spacing": feature.spacing,
                "anchor": feature.anchor,
                "frames": feature.len(),
            },
            "area": { "pick": op.area, "particles": area.len() },
            "params": op.params,
            "report": report,
        });
        match &mut manifest.parameters {
            serde_json::Value::Object(map) => {
                let edits = map
                    .entry("edits")
                    .or_insert_with(|| serde_json::Value::Array(vec![]));
                match edits {
                    serde_json::Value::Array(list) => list.push(entry),
                    other => *other = serde_json::Value::Array(vec![entry]),
                }
            }
            other => {
                *other = serde_json::json!({ "source": other.clone(), "edits": [entry] });
            }
        }
        manifest.version = env!("CARGO_PKG_VERSION").into();
        manifest.command = "edit fuse".into();
        manifest.timings = BTreeMap::from([("edit".into(), start.elapsed().as_secs_f64())]);
        manifest.outputs = BTreeMap::from([("targets".into(), "targets/NNNN.ply".into())]);
        manifest.write(&dir)?;
        let fused: usize = fusion.report.iter().map(|r| r.fused).sum();
        Ok(format!(
            "{} frames of {} edited ({} particles fused over {} frames) → {}",
            fusion.report.len(),
            scene.name,
            fused,
            fusion.report.len(),
            op.out.display()
        ))
    }
}

/// Read a scene folder's surface layers. `name` is the folder as the user gave it, `dir`
/// where its files are.
fn load_scene(name: &Path, dir: &Path) -> Result<Scene> {
    let manifest = RunManifest::read(dir)?;
    ensure!(
        !manifest.frames.is_empty(),
        "{} lists no frames",
        name.join(MANIFEST_FILE).display()
    );
    let d = manifest.particles.spacing;
    ensure!(
        d.is_finite() && d > 0.0,
        "{} has an invalid particle spacing {d}",
        name.join(MANIFEST_FILE).display()
    );
    let mut surfaces = Vec::with_capacity(manifest.frames.len());
    for record in &manifest.frames {
        let path = frame_path(dir, "targets", record.index, "ply");
        ensure!(
            path.exists(),
            "{} is missing: the scene needs its target particles (made by `reconstruct` or \
             `targets`)",
            frame_path(name, "targets", record.index, "ply").display()
        );
        surfaces.push(read_targets(&path)?.surface_layer());
    }
    Ok(Scene {
        name: name.display().to_string(),
        dir: dir.to_path_buf(),
        manifest,
        surfaces,
    })
}

fn read_selection(path: &Path) -> Result<SelectionManifest> {
    let file = if path.is_dir() {
        path.join(SELECTION_FILE)
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", file.display()))
}

/// Read a feature folder written by `edit extract`.
pub fn load_feature(dir: &Path) -> Result<(Feature, FeatureManifest)> {
    let file = dir.join(FEATURE_FILE);
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    let manifest: FeatureManifest =
        serde_json::from_str(&text).with_context(|| format!("{} is not valid", file.display()))?;
    let mut frames = Vec::with_capacity(manifest.frames.len());
    for f in &manifest.frames {
        frames.push(read_targets(&frame_path(dir, "frames", f.index, "ply"))?);
    }
    let feature = Feature {
        spacing: manifest.spacing,
        anchor: manifest.anchor,
        frames,
        base: manifest.frames.iter().map(|f| f.base).collect(),
    };
    feature
        .validate()
        .with_context(|| format!("{} is not a usable feature", dir.display()))?;
    Ok((feature, manifest))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn subset(t: &TargetParticles, keep: &[usize]) -> TargetParticles {
    TargetParticles {
        positions: keep.iter().map(|&k| t.positions[k]).collect(),
        velocities: keep.iter().map(|&k| t.velocities[k]).collect(),
        ids: keep.iter().map(|&k| t.ids[k]).collect(),
        layers: keep.iter().map(|&k| t.layers[k]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse() {
        assert_eq!(parse_click("1, 2.5,0.3").unwrap(), [1.0, 2.5, 0.3]);
        assert!(parse_click("1,2").is_err());
        assert!(parse_pair("a,b").is_err());
        assert_eq!(
            parse_range("2..7").unwrap(),
            FrameRange { start: 2, end: 7 }
        );
        assert_eq!(parse_range("3..").unwrap().end, usize::MAX);
        assert!(parse_range("3").is_err());
        let p: Polygon = "0,0; 1,0; 1,1".parse().unwrap();
        assert_eq!(p.0.len(), 3);
    }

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
