//! The runs behind the subcommands, as library calls with a progress callback.
//!
//! - [`reconstruct`] / [`reconstruct_frames`]: frames → preprocessing → shape from shading →
//!   optical flow → target particles → settled, guided SPH fluid, with every output of the
//!   result-folder contract (see the crate README and [`crate::manifest`]).
//! - [`targets_only`]: the same up to the target particles (no guided fluid).
//! - [`simulate`]: target particles of a result folder (e.g. after editing) → fluid, optionally
//!   around obstacles.
//!
//! Everything is written into a temporary folder beside the destination and renamed at the
//! end ([`OutputDir`]).

use crate::manifest::{
    DomainInfo, FrameRecord, InputInfo, LightInfo, ParticleInfo, RunManifest, frame_path,
};
use crate::npy::write_npy_f32;
use crate::output::OutputDir;
use crate::ply::{PlyParticles, read_ply, write_ply};
use crate::preview::{self, PreviewFrame, PreviewStyle};
use anyhow::{Context, Result, bail, ensure};
use guiding::{
    Grid2, GuidedRun, GuidingParams, RunParams, Scene, SurfaceFrame, TargetParticles, target_sites,
    vertical_velocity,
};
use optflow::{Flow, HornSchunckParams, Image, horn_schunck};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sfs::{
    Frame, FrameReader, FrameSelection, HeightField, IlluminationCorrection, Light,
    PreprocessParams, SfsParams, SfsSolver, estimate_light_frames, preprocess,
};
use sph_core::{Obstacle, Vec3};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// The guiding model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's adaptive multilayer model in the open box with generation and extinction.
    #[default]
    Multilayer,
    /// The single-layer baseline of Nie et al. 2019 (closed box, vertical guidance only), its
    /// layer `delta_h` above the settled surface (the paper compares 0 and −0.015).
    Nie2019 {
        /// Offset of the target layer from `ΔH` (m).
        delta_h: f32,
    },
}

impl Method {
    /// The name written to `run.json`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Multilayer => "multilayer",
            Method::Nie2019 { .. } => "nie2019",
        }
    }
}

/// Every parameter of a reconstruction. The defaults are the paper's; a `--config` TOML file
/// sets any of them by name, and command-line flags win over the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReconstructConfig {
    /// Frames per second of the video. Default 25.
    pub fps: f32,
    /// Domain width of a frame (m). Default 1.0.
    pub width: f32,
    /// Still-water depth (m). Default 0.1.
    pub depth: f32,
    /// Direction towards the light `(lx, ly, lz)`, z up (need not be unit). Estimated from
    /// the frames when absent.
    pub light: Option<[f32; 3]>,
    /// Surface albedo. Calibrated per frame when absent.
    pub albedo: Option<f32>,
    /// First frame (0-based).
    pub start: usize,
    /// One past the last frame; all when absent.
    pub end: Option<usize>,
    /// Keep every `stride`-th frame. Default 1.
    pub stride: usize,
    /// Fluid particle spacing (m); default `min(width / 48, depth / 5)` (see [`default_spacing`]).
    pub spacing: Option<f32>,
    /// Guiding model. Default multilayer.
    pub method: Method,
    /// Correct uneven illumination (applied only to frames that need it). Default true.
    pub illumination: bool,
    /// σ (px) of the Gaussian low-pass against foam and specks; 0 disables. Default 1.5.
    pub lowpass_sigma_px: f32,
    /// Worker threads (all cores when absent). Results do not depend on it.
    pub threads: Option<usize>,
    /// Write `preview/` (PNGs, plots, index.html). Default true.
    pub previews: bool,
    /// Largest number of fluid particles a run may create (a memory guard). Default 5 million.
    pub max_particles: usize,
    /// Longest settling time before guidance (simulated seconds). Default 3.
    pub settle_max_time: f32,
    /// Guiding iterations per video frame. Default 20 (paper §7.4).
    pub iterations_per_frame: usize,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        Self {
            fps: 25.0,
            width: 1.0,
            depth: 0.1,
            light: None,
            albedo: None,
            start: 0,
            end: None,
            stride: 1,
            spacing: None,
            method: Method::Multilayer,
            illumination: true,
            lowpass_sigma_px: 1.5,
            threads: None,
            previews: true,
            max_particles: 5_000_000,
            settle_max_time: 3.0,
            iterations_per_frame: 20,
        }
    }
}

/// The default particle spacing: 48 particles across the frame, at least 5 over the depth.
/// Measured (`cargo xtask bench pipeline`): the guided run dominates the cost and grows with
/// `1 / d⁴` (particles × CFL steps).
pub fn default_spacing(width: f32, depth: f32) -> f32 {
    (width / 48.0).min(depth / 5.0)
}

/// Bytes per fluid particle of a run (state, neighbour lists, guiding workspace), measured
/// from the resident size of runs at two sizes; used for the memory estimate.
const BYTES_PER_PARTICLE: usize = 1200;

impl ReconstructConfig {
    /// Load a TOML file of parameters (unknown keys are errors).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("invalid config {}", path.display()))
    }

    /// The particle spacing in use.
    pub fn resolved_spacing(&self) -> f32 {
        self.spacing
            .unwrap_or_else(|| default_spacing(self.width, self.depth))
    }

    /// Check every parameter before any work.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f32| {
            ensure!(v.is_finite() && v > 0.0, "{name} must be > 0 (got {v})");
            Ok(())
        };
        positive("--fps", self.fps)?;
        positive("--width", self.width)?;
        positive("--depth", self.depth)?;
        positive("--spacing", self.resolved_spacing())?;
        if let Some(l) = self.light {
            ensure!(
                l.iter().all(|c| c.is_finite()),
                "--light must be three finite numbers"
            );
            ensure!(
                l[2] > 0.0,
                "--light {},{},{} points down or along the surface: its z component must be > 0 \
                 (the light shines from above)",
                l[0],
                l[1],
                l[2]
            );
        }
        if let Some(a) = self.albedo {
            positive("--albedo", a)?;
        }
        ensure!(
            self.lowpass_sigma_px.is_finite() && self.lowpass_sigma_px >= 0.0,
            "the low-pass sigma must be >= 0"
        );
        ensure!(self.stride >= 1, "--stride must be at least 1");
        ensure!(
            self.settle_max_time.is_finite() && self.settle_max_time >= 0.0,
            "settle_max_time must be >= 0"
        );
        ensure!(
            self.iterations_per_frame >= 1,
            "iterations_per_frame must be at least 1"
        );
        if let Some(end) = self.end {
            ensure!(end > self.start, "--frames {}..{end} is empty", self.start);
        }
        if let Some(t) = self.threads {
            ensure!(t >= 1, "--threads must be at least 1");
        }
        if let Method::Nie2019 { delta_h } = self.method {
            ensure!(
                delta_h.is_finite() && delta_h.abs() < self.depth,
                "the baseline's ΔH offset must be smaller than the depth"
            );
        }
        let d = self.resolved_spacing();
        ensure!(
            d <= 0.5 * self.depth,
            "--spacing {d} leaves fewer than two particle layers in depth {}",
            self.depth
        );
        Ok(())
    }

    /// Refuse runs whose particle count will not fit: the estimate covers the frame's
    /// footprint, the generator and extinction bands, and the water above the still depth.
    pub fn check_size(&self, cols: usize, rows: usize) -> Result<usize> {
        let d = self.resolved_spacing() as f64;
        let height = self.width as f64 * rows as f64 / cols as f64;
        let band = 2.0 * 10.0 * d;
        let estimate = ((self.width as f64 + band) / d).ceil()
            * ((height + band) / d).ceil()
            * (1.2 * self.depth as f64 / d).ceil();
        let estimate = estimate as usize;
        let bytes = estimate.saturating_mul(BYTES_PER_PARTICLE);
        ensure!(
            estimate <= self.max_particles,
            "this run would need about {estimate} fluid particles (about {:.1} GiB of memory); the \
             limit is {} — use a larger --spacing",
            bytes as f64 / (1u64 << 30) as f64,
            self.max_particles
        );
        if let Some(available) = available_memory() {
            ensure!(
                bytes < available,
                "this run would need about {:.1} GiB of memory for {estimate} particles, but only \
                 {:.1} GiB are available — use a larger --spacing",
                bytes as f64 / (1u64 << 30) as f64,
                available as f64 / (1u64 << 30) as f64
            );
        }
        Ok(estimate)
    }

    fn preprocess_params(&self) -> PreprocessParams {
        PreprocessParams {
            illumination: if self.illumination {
                IlluminationCorrection::Polynomial
            } else {
                IlluminationCorrection::None
            },
            lowpass_sigma_px: self.lowpass_sigma_px,
            ..PreprocessParams::default()
        }
    }
}

/// The pixel-wise mean of equally sized frames.
fn mean_frame(frames: &[Frame]) -> Frame {
    let (w, h) = (frames[0].width, frames[0].height);
    let mut sum = vec![0.0f64; w * h];
    for f in frames {
        for (s, &v) in sum.iter_mut().zip(&f.data) {
            *s += f64::from(v);
        }
    }
    let n = frames.len() as f64;
    Frame {
        width: w,
        height: h,
        data: sum.into_iter().map(|s| (s / n) as f32).collect(),
    }
}

/// `MemAvailable` of `/proc/meminfo` (Linux), in bytes.
fn available_memory() -> Option<usize> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// What a run reports while it works.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress<'a> {
    /// A stage begins, with its number of units (frames).
    Stage {
        /// Stage name.
        name: &'a str,
        /// Units of work.
        total: usize,
    },
    /// `done` units of the current stage are finished.
    Advance {
        /// Units done so far.
        done: usize,
    },
}

/// A stage timer that also reports progress.
struct Stages<'p, 'a> {
    progress: &'p mut (dyn FnMut(Progress<'a>) + Send),
    timings: BTreeMap<String, f64>,
    current: Option<(String, Instant)>,
}

impl<'p, 'a> Stages<'p, 'a> {
    fn new(progress: &'p mut (dyn FnMut(Progress<'a>) + Send)) -> Self {
        Self {
            progress,
            timings: BTreeMap::new(),
            current: None,
        }
    }

    fn begin(&mut self, name: &'a str, total: usize) {
        self.end();
        (self.progress)(Progress::Stage { name, total });
        self.current = Some((name.to_string(), Instant::now()));
    }

    fn advance(&mut self, done: usize) {
        (self.progress)(Progress::Advance { done });
    }

    fn end(&mut self) {
        if let Some((name, start)) = self.current.take() {
            *self.timings.entry(name).or_default() += start.elapsed().as_secs_f64();
        }
    }

    fn finish(mut self) -> BTreeMap<String, f64> {
        self.end();
        self.timings
    }
}

/// Run `f` on a pool of `threads` workers (the global pool when `None`).
fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the worker threads")?;
            Ok(pool.install(f))
        }
    }
}

/// Read the frames of `input` (video, folder or image) with the configured range and stride.
pub fn read_frames(
    input: &Path,
    config: &ReconstructConfig,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<Vec<Frame>> {
    let selection = FrameSelection {
        start: config.start,
        end: config.end,
        step: config.stride,
    };
    let mut reader = FrameReader::open(input, &selection)
        .with_context(|| format!("cannot open input {}", input.display()))?;
    progress(Progress::Stage {
        name: "read",
        total: config
            .end
            .map_or(0, |e| (e - config.start).div_ceil(config.stride)),
    });
    let mut frames = Vec::new();
    for frame in reader.by_ref() {
        frames.push(frame.with_context(|| format!("cannot read {}", input.display()))?);
        progress(Progress::Advance { done: frames.len() });
    }
    ensure!(
        !frames.is_empty(),
        "no frames in {} for the selected range",
        input.display()
    );
    Ok(frames)
}

/// Reconstruct the fluid of the video (or frame folder, or image) `input` into `out`.
pub fn reconstruct(
    input: &Path,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    run_input(input, config, out, force, Stop::Fluid, progress)
}

/// Read `input`, then [`reconstruct_into`] a new folder `out` up to `stop`.
fn run_input(
    input: &Path,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    stop: Stop,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    config.validate()?;
    let dir = OutputDir::create(out, force)?;
    let frames = with_threads(config.threads, || read_frames(input, config, progress))??;
    let manifest = with_threads(config.threads, || {
        reconstruct_into(
            dir.path(),
            &input.display().to_string(),
            frames,
            config,
            stop,
            progress,
        )
    })??;
    dir.commit()?;
    Ok(manifest)
}

/// [`reconstruct`] on frames already in memory (e.g. rendered ones); `name` describes them in
/// `run.json`.
pub fn reconstruct_frames(
    name: &str,
    frames: Vec<Frame>,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    config.validate()?;
    let dir = OutputDir::create(out, force)?;
    let manifest = with_threads(config.threads, || {
        reconstruct_into(dir.path(), name, frames, config, Stop::Fluid, progress)
    })??;
    dir.commit()?;
    Ok(manifest)
}

/// Video → target particles only (`fluidrec targets`): heights, targets and `run.json`, no
/// guided fluid. `fluidrec simulate --targets` makes the fluid later.
pub fn targets_only(
    input: &Path,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    run_input(input, config, out, force, Stop::Targets, progress)
}

/// How far [`reconstruct_into`] goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Up to the target particles.
    Targets,
    /// Up to the guided fluid.
    Fluid,
}

fn scene_and_params(config: &ReconstructConfig, cols: usize, rows: usize) -> (Scene, RunParams) {
    let dx = config.width / cols as f32;
    let scene = Scene {
        width: config.width,
        height: dx * rows as f32,
        depth: config.depth,
    };
    let mut params = RunParams::for_scene(&scene, config.resolved_spacing());
    params.fps = config.fps;
    params.iterations_per_frame = config.iterations_per_frame;
    params.settle_max_time = config.settle_max_time;
    params.settle_min_time = params.settle_min_time.min(config.settle_max_time);
    if let Method::Nie2019 { delta_h } = config.method {
        params.guiding = GuidingParams::nie2019(delta_h);
    }
    (scene, params)
}

/// The whole pipeline into the (temporary) folder `dir`. Public so that `demo` and the
/// validation can add their own files beside the results.
pub fn reconstruct_into(
    dir: &Path,
    name: &str,
    frames: Vec<Frame>,
    config: &ReconstructConfig,
    stop: Stop,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    config.validate()?;
    ensure!(!frames.is_empty(), "no frames to reconstruct");
    let (cols, rows) = (frames[0].width, frames[0].height);
    if let Some(k) = frames
        .iter()
        .position(|f| (f.width, f.height) != (cols, rows))
    {
        bail!(
            "frame {k} is {}×{} but the first frame is {cols}×{rows}",
            frames[k].width,
            frames[k].height
        );
    }
    config.check_size(cols, rows)?;
    let d = config.resolved_spacing();
    let dx = config.width / cols as f32;
    ensure!(
        d >= dx,
        "--spacing {d} is finer than a pixel ({dx}): the height field cannot guide it"
    );
    let (scene, params) = scene_and_params(config, cols, rows);
    let (ni, nj) = target_sites(scene.width, scene.height, d);
    ensure!(
        ni >= 4 && nj >= 4,
        "the frame is only {ni}×{nj} particle spacings: use a smaller --spacing"
    );
    let n = frames.len();
    let mut stages = Stages::new(progress);

    stages.begin("preprocess", n);
    // Uneven illumination is fitted on the temporal mean of the frames: fixed lighting stays in
    // it while the shading of moving waves averages out, so genuine large-scale wave shading
    // is not mistaken for lighting (a per-frame fit took the 0.11–0.17 frame-scale variation
    // of the demo's 2 cm waves for lighting and raised the SfS error from 0.23σ to 0.46–0.61σ).
    let pre_params = config.preprocess_params();
    let mean = mean_frame(&frames);
    let variation = sfs::illumination_variation(&mean);
    let illumination = if config.illumination && variation > pre_params.illumination_threshold {
        sfs::polynomial_illumination(&mean, pre_params.polynomial_degree)
    } else {
        None
    };
    let lowpass_only = PreprocessParams {
        illumination: IlluminationCorrection::None,
        ..pre_params.clone()
    };
    let pre: Vec<Frame> = frames
        .par_iter()
        .map(|f| match &illumination {
            Some(l) => preprocess(&sfs::divide_illumination(f, l), &lowpass_only),
            None => preprocess(f, &lowpass_only),
        })
        .collect();
    stages.advance(n);

    stages.begin("light", 1);
    let (light, albedo, estimated) = match config.light {
        Some(l) => (Light::from_direction(l), config.albedo, false),
        None => {
            // Pooled statistics of up to 32 frames spread over the video.
            let step = n.div_ceil(32).max(1);
            let sample: Vec<Frame> = pre.iter().step_by(step).cloned().collect();
            let est = estimate_light_frames(&sample)
                .context("cannot estimate the light from the frames (pass --light)")?;
            (est.light, config.albedo, true)
        }
    };
    stages.advance(1);

    stages.begin("shape from shading", n);
    let sfs_params = SfsParams {
        light,
        albedo,
        width: config.width,
        depth: config.depth,
        ..SfsParams::default()
    };
    let solver = SfsSolver::new(cols, rows, &sfs_params).context("shape from shading")?;
    let mut heights: Vec<HeightField> = Vec::with_capacity(n);
    let mut used_albedo = Vec::with_capacity(n);
    for chunk in pre.chunks(8) {
        for s in solver
            .solve_batch(chunk, true)
            .context("shape from shading")?
        {
            used_albedo.push(s.albedo);
            heights.push(s.height);
        }
        stages.advance(heights.len());
    }
    drop(solver);
    let sampled: Vec<f32> = heights
        .iter()
        .flat_map(|h| h.data.iter().step_by(7).copied())
        .collect();
    let style = PreviewStyle::new(scene, &sampled, &[light.direction()]);
    std::fs::create_dir_all(dir.join("heights"))?;
    heights.par_iter().enumerate().try_for_each(|(k, h)| {
        write_npy_f32(&frame_path(dir, "heights", k, "npy"), rows, cols, &h.data)
    })?;

    stages.begin("optical flow", n.saturating_sub(1));
    let images: Vec<Image> = pre
        .iter()
        .map(|f| Image::new(f.width, f.height, f.data.clone()))
        .collect::<Result<_, _>>()
        .context("optical flow input")?;
    // As many pyramid levels (up to the default 4) as keep the coarsest at 8 px or more.
    let mut levels = 1;
    while levels < 4 && cols.min(rows) >> levels >= 8 {
        levels += 1;
    }
    let flow_params = HornSchunckParams {
        parallel: false,
        levels,
        ..HornSchunckParams::default()
    };
    let done = std::sync::atomic::AtomicUsize::new(0);
    let flows: Vec<Flow> = if n > 1 {
        // Frame pairs in parallel; each pair serial, so the result does not depend on the
        // thread count.
        let flows = images
            .par_windows(2)
            .map(|w| {
                let f = horn_schunck(&w[0], &w[1], &flow_params);
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                f
            })
            .collect::<Result<Vec<_>, _>>()
            .context("optical flow")?;
        stages.advance(done.into_inner());
        flows
    } else {
        vec![Flow::zeros(cols, rows)]
    };
    drop(images);

    let frame_dt = 1.0 / config.fps;
    let grid = |h: &HeightField| Grid2::new(cols, rows, dx, h.data.clone());
    let surface_frame = |k: usize| -> Result<SurfaceFrame> {
        // The flow from frame k to k+1 (the last frame keeps the previous pair's).
        let vel = flows[k.min(flows.len() - 1)]
            .to_domain_velocity(config.width, config.fps)
            .context("optical flow")?;
        let u = Grid2::new(cols, rows, dx, vel.vx)?;
        let v = Grid2::new(cols, rows, dx, vel.vy)?;
        let (kp, kn) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let (dtp, dtn) = (
            if kp < k { frame_dt } else { 0.0 },
            if kn > k { frame_dt } else { 0.0 },
        );
        let w = if n > 1 {
            vertical_velocity(
                &grid(&heights[kp])?,
                &grid(&heights[k])?,
                &grid(&heights[kn])?,
                &u,
                &v,
                dtp,
                dtn,
            )?
        } else {
            Grid2::constant(cols, rows, dx, 0.0)
        };
        Ok(SurfaceFrame {
            height: grid(&heights[k])?,
            u,
            v,
            w,
        })
    };

    stages.begin("settle", 1);
    let mut run = GuidedRun::new(scene, params).context("cannot set up the fluid")?;
    let settled = run.settle().context("settling failed")?;
    stages.advance(1);

    let guide_name = if stop == Stop::Fluid {
        "guide"
    } else {
        "targets"
    };
    stages.begin(guide_name, n);
    for kind in ["targets", "fluid", "surface"] {
        if stop == Stop::Fluid || kind == "targets" {
            std::fs::create_dir_all(dir.join(kind))?;
        }
    }
    let mut records = Vec::with_capacity(n);
    let mut previews = Vec::new();
    for k in 0..n {
        let frame = surface_frame(k)?;
        let targets = run.targets(&frame)?;
        write_targets(&frame_path(dir, "targets", k, "ply"), &targets)?;
        let mut record = FrameRecord {
            index: k,
            fluid_particles: 0,
            target_particles: targets.len(),
            born: 0,
            died: 0,
            steps: 0,
            simulate_seconds: 0.0,
            ..Default::default()
        };
        if stop == Stop::Fluid {
            let surface;
            (record, surface) = guide_and_write(&mut run, &targets, dir, k, (cols, rows, dx))?;
            if config.previews {
                previews.push(PreviewFrame::capture(
                    &frames[k],
                    &heights[k].data,
                    &surface.data,
                    &style,
                )?);
            }
        } else if config.previews {
            previews.push(PreviewFrame::capture_targets(
                &frames[k],
                &heights[k].data,
                &style,
            )?);
        }
        records.push(record);
        stages.advance(k + 1);
    }

    let timings = finish_with_previews(stages, config.previews, dir, &previews, &records)?;

    let kinds: &[&str] = if stop == Stop::Fluid {
        &["heights", "targets", "fluid", "surface"]
    } else {
        &["heights", "targets"]
    };
    let outputs = output_files(kinds, config.previews);
    let mean_albedo = used_albedo.iter().sum::<f32>() / used_albedo.len().max(1) as f32;
    let dir_l = light.direction();
    let manifest = RunManifest {
        version: env!("CARGO_PKG_VERSION").into(),
        command: if stop == Stop::Fluid {
            "reconstruct"
        } else {
            "targets"
        }
        .into(),
        input: InputInfo {
            name: name.into(),
            cols,
            rows,
            frames: n,
        },
        domain: domain_info(&scene, dx, run.simulation()),
        light: Some(LightInfo {
            direction: dir_l,
            slant_deg: light.slant_deg,
            tilt_deg: light.tilt_deg,
            albedo: config.albedo.unwrap_or(mean_albedo),
            estimated,
        }),
        particles: ParticleInfo {
            spacing: d,
            sites: [ni, nj],
            delta_h: settled.delta_h,
            method: config.method.name().into(),
        },
        parameters: serde_json::json!({
            "config": config,
            "resolved_spacing": d,
            "illumination": {
                "variation_of_mean_frame": variation,
                "corrected": illumination.is_some(),
            },
            "settle": {
                "steps": settled.steps,
                "time": settled.time,
                "energy_per_particle": settled.energy_per_particle,
                "particles": settled.particles,
            },
            "run": run_params_json(&params),
        }),
        timings,
        frames: records,
        outputs,
    };
    manifest.write(dir)?;
    Ok(manifest)
}

/// Guide frame `k` with `targets`, then write `fluid/NNNN.ply` and `surface/NNNN.npy` on the
/// `(cols, rows, dx)` pixel grid; returns the frame's record and its surface map.
fn guide_and_write(
    run: &mut GuidedRun,
    targets: &TargetParticles,
    dir: &Path,
    k: usize,
    (cols, rows, dx): (usize, usize, f32),
) -> Result<(FrameRecord, Grid2)> {
    let start = Instant::now();
    let report = run.advance_frame(targets)?;
    let simulate_seconds = start.elapsed().as_secs_f64();
    write_fluid(&frame_path(dir, "fluid", k, "ply"), run.fluid())?;
    let surface = run.surface_map(cols, rows, dx);
    write_npy_f32(
        &frame_path(dir, "surface", k, "npy"),
        rows,
        cols,
        &surface.data,
    )?;
    let record = FrameRecord {
        index: k,
        fluid_particles: report.particles,
        target_particles: targets.len(),
        born: report.born,
        died: report.died,
        steps: report.steps,
        simulate_seconds,
        ..Default::default()
    };
    Ok((record, surface))
}

/// The `outputs` map of `run.json`: each kind's file pattern (`.npy` for grids, `.ply` for
/// particles), plus the preview page when written.
fn output_files(kinds: &[&str], previews: bool) -> BTreeMap<String, String> {
    let mut outputs: BTreeMap<String, String> = kinds
        .iter()
        .map(|&k| {
            let ext = if matches!(k, "heights" | "surface") {
                "npy"
            } else {
                "ply"
            };
            (k.to_string(), format!("{k}/NNNN.{ext}"))
        })
        .collect();
    if previews {
        outputs.insert("preview".into(), "preview/index.html".into());
    }
    outputs
}

/// End the stages; write the previews (timed as their own stage) when asked.
fn finish_with_previews(
    mut stages: Stages<'_, '_>,
    enabled: bool,
    dir: &Path,
    previews: &[PreviewFrame],
    records: &[FrameRecord],
) -> Result<BTreeMap<String, f64>> {
    if !enabled {
        return Ok(stages.finish());
    }
    stages.begin("previews", previews.len());
    stages.end();
    let start = Instant::now();
    let mut timings = stages.timings.clone();
    preview::write_previews(&dir.join("preview"), previews, records, &timings)?;
    timings.insert("previews".into(), start.elapsed().as_secs_f64());
    stages.advance(previews.len());
    Ok(timings)
}

fn domain_info(scene: &Scene, dx: f32, sim: &sph_core::Simulation) -> DomainInfo {
    let domain = sim.domain();
    DomainInfo {
        width: scene.width,
        height: scene.height,
        depth: scene.depth,
        dx,
        origin: [0.0, 0.0, 0.0],
        extent: [scene.width, scene.height, domain.max.z],
        units: "m".into(),
        axes: crate::manifest::FOLDER_AXES.into(),
    }
}

fn run_params_json(p: &RunParams) -> serde_json::Value {
    serde_json::json!({
        "spacing": p.sph.spacing,
        "support_radius": p.sph.support_radius,
        "rest_density": p.sph.rest_density,
        "speed_of_sound": p.sph.speed_of_sound,
        "viscosity": p.sph.viscosity,
        "cfl": p.sph.cfl,
        "fps": p.fps,
        "iterations_per_frame": p.iterations_per_frame,
        "settle_dt": p.settle_dt,
        "position_weight": p.guiding.position_weight,
        "velocity_weight": p.guiding.velocity_weight,
        "amend_threshold": p.guiding.amend_threshold,
        "model": format!("{:?}", p.guiding.model),
        "fx_layers": format!("{:?}", p.guiding.fx_layers),
        "emitter_period": p.emitter_period,
        "generator_width": p.generator_width,
        "extinction_distance": p.extinction_distance,
    })
}

/// Write target particles (all layers) as `targets/NNNN.ply` does.
pub fn write_targets(path: &Path, t: &TargetParticles) -> Result<()> {
    write_ply(
        path,
        &PlyParticles {
            positions: &t.positions,
            velocities: &t.velocities,
            densities: None,
            ids: &t.ids,
            layers: Some(&t.layers),
        },
    )
}

fn write_fluid(path: &Path, f: &sph_core::FluidParticles) -> Result<()> {
    write_ply(
        path,
        &PlyParticles {
            positions: &f.positions,
            velocities: &f.velocities,
            densities: Some(&f.densities),
            ids: &f.ids,
            layers: None,
        },
    )
}

/// Read the target particles `targets/NNNN.ply` of a result folder.
pub fn read_targets(path: &Path) -> Result<TargetParticles> {
    let data = read_ply(path)?;
    let n = data.positions.len();
    Ok(TargetParticles {
        positions: data.positions,
        velocities: data.velocities,
        ids: data.ids,
        layers: data.layers.unwrap_or_else(|| vec![0; n]),
    })
}

/// Parameters of [`simulate`].
#[derive(Debug, Clone, Default)]
pub struct SimulateConfig {
    /// Obstacles to place in the fluid.
    pub obstacles: Vec<Obstacle>,
    /// A different still depth (the domain changed); the target layers follow the new level.
    pub depth: Option<f32>,
    /// Worker threads.
    pub threads: Option<usize>,
    /// Write `preview/`.
    pub previews: bool,
}

/// Target particles of the result folder `targets_dir` (from `reconstruct`, `targets` or an
/// edit) → guided fluid in `out`. The targets are shifted by the difference between the new
/// settled level and the recorded `ΔH`, so they sit where they did relative to the water.
pub fn simulate(
    targets_dir: &Path,
    config: &SimulateConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    let source = RunManifest::read(targets_dir)?;
    let n = source.frames.len();
    ensure!(n > 0, "{} lists no frames", targets_dir.display());
    for k in 0..n {
        let p = frame_path(targets_dir, "targets", k, "ply");
        ensure!(p.exists(), "{} is missing", p.display());
    }
    let recon: ReconstructConfig = source
        .parameters
        .get("config")
        .cloned()
        .map(serde_json::from_value)
        .transpose()
        .context("run.json has an unreadable config")?
        .unwrap_or_default();
    let mut recon = ReconstructConfig {
        spacing: Some(source.particles.spacing),
        threads: config.threads,
        previews: config.previews,
        ..recon
    };
    if let Some(depth) = config.depth {
        recon.depth = depth;
    }
    recon.validate()?;
    let dir = OutputDir::create(out, force)?;
    let manifest = with_threads(config.threads, || {
        simulate_into(dir.path(), targets_dir, &source, &recon, config, progress)
    })??;
    dir.commit()?;
    Ok(manifest)
}

fn simulate_into(
    dir: &Path,
    targets_dir: &Path,
    source: &RunManifest,
    recon: &ReconstructConfig,
    config: &SimulateConfig,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    let (cols, rows) = (source.input.cols, source.input.rows);
    let n = source.frames.len();
    let dx = source.domain.dx;
    let (scene, params) = scene_and_params(recon, cols, rows);
    let mut stages = Stages::new(progress);
    stages.begin("settle", 1);
    let mut run = GuidedRun::with_obstacles(scene, params, config.obstacles.clone())
        .context("cannot set up the fluid")?;
    let settled = run.settle().context("settling failed")?;
    stages.advance(1);
    let shift = settled.delta_h - source.particles.delta_h;

    stages.begin("guide", n);
    for kind in ["fluid", "surface", "targets"] {
        std::fs::create_dir_all(dir.join(kind))?;
    }
    let mut style: Option<PreviewStyle> = None;
    let lights: Vec<[f32; 3]> = source.light.iter().map(|l| l.direction).collect();
    let mut records = Vec::with_capacity(n);
    let mut previews = Vec::new();
    for k in 0..n {
        let mut targets = read_targets(&frame_path(targets_dir, "targets", k, "ply"))?;
        for p in &mut targets.positions {
            p.z += shift;
        }
        // Targets inside an obstacle cannot be reached; dropping them keeps the fluid from
        // being pulled into the solid.
        if !config.obstacles.is_empty() {
            retain_targets(&mut targets, |p| {
                !config.obstacles.iter().any(|o| o.contains(p))
            });
        }
        write_targets(&frame_path(dir, "targets", k, "ply"), &targets)?;
        let (record, surface) = guide_and_write(&mut run, &targets, dir, k, (cols, rows, dx))?;
        if recon.previews {
            // The source's SfS heights when it has them (an edited scene may not).
            let heights = crate::npy::read_npy_f32(&frame_path(targets_dir, "heights", k, "npy"))
                .ok()
                .filter(|(r, c, _)| (*r, *c) == (rows, cols))
                .map(|(_, _, h)| h)
                .unwrap_or_else(|| surface.data.clone());
            let style = style.get_or_insert_with(|| PreviewStyle::new(scene, &heights, &lights));
            let blank = Frame::filled(cols, rows, 0.0);
            previews.push(PreviewFrame::capture(
                &blank,
                &heights,
                &surface.data,
                style,
            )?);
        }
        records.push(record);
        stages.advance(k + 1);
    }
    let timings = finish_with_previews(stages, recon.previews, dir, &previews, &records)?;
    let outputs = output_files(&["targets", "fluid", "surface"], recon.previews);
    let manifest = RunManifest {
        version: env!("CARGO_PKG_VERSION").into(),
        command: "simulate".into(),
        input: InputInfo {
            name: targets_dir.display().to_string(),
            ..source.input.clone()
        },
        domain: domain_info(&scene, dx, run.simulation()),
        light: source.light.clone(),
        particles: ParticleInfo {
            delta_h: settled.delta_h,
            ..source.particles.clone()
        },
        parameters: serde_json::json!({
            "config": recon,
            "obstacles": config.obstacles.len(),
            "target_shift": shift,
            "run": run_params_json(&params),
        }),
        timings,
        frames: records,
        outputs,
    };
    manifest.write(dir)?;
    Ok(manifest)
}

fn retain_targets(t: &mut TargetParticles, keep: impl Fn(&Vec3) -> bool) {
    let mut out = TargetParticles::default();
    for k in 0..t.len() {
        if keep(&t.positions[k]) {
            out.positions.push(t.positions[k]);
            out.velocities.push(t.velocities[k]);
            out.ids.push(t.ids[k]);
            out.layers.push(t.layers[k]);
        }
    }
    *t = out;
}

/// The root-mean-square difference of two grids over the cells where both are finite, and
/// the number of cells where `b` is not finite.
pub fn rmse_finite(a: &[f32], b: &[f32]) -> (f64, usize) {
    let (mut sum, mut n, mut missing) = (0.0f64, 0usize, 0usize);
    for (x, y) in a.iter().zip(b) {
        if x.is_finite() && y.is_finite() {
            sum += ((x - y) as f64).powi(2);
            n += 1;
        } else if !y.is_finite() {
            missing += 1;
        }
    }
    ((sum / n.max(1) as f64).sqrt(), missing)
}

/// How well the demo recovered its own synthetic water (RMS over all frames).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DemoAccuracy {
    /// Standard deviation of the true wave heights (m).
    pub wave_std: f64,
    /// RMSE of the SfS heights against the truth (m).
    pub sfs_rmse: f64,
    /// RMSE of the fluid surface against the truth (m), where there is fluid, after the
    /// warm-up frames.
    pub surface_rmse: f64,
    /// The same after removing each frame's mean offset (the settled fluid level need not be
    /// the still depth: ΔH comes from the settled fluid, eq. 3).
    pub surface_rmse_offset_removed: f64,
    /// Mean offset of the fluid surface from the truth (m).
    pub surface_offset: f64,
    /// Pixels without fluid, summed over the frames after the warm-up.
    pub surface_holes: usize,
    /// Frames left out of the surface measures: the settled, flat fluid is pulled into the
    /// shape of the first frame during the first few frames (5 when there are more than 10).
    pub warmup_frames: usize,
}

/// `fluidrec demo`: render the built-in synthetic wave video, reconstruct it, and compare
/// with the truth. Writes `input/NNNN.png` (the rendered frames), `truth/NNNN.npy` (the true
/// heights) and `accuracy.json` beside the usual results.
pub fn demo(
    video: &crate::synthetic::SyntheticVideo,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<(RunManifest, DemoAccuracy)> {
    let config = ReconstructConfig {
        fps: video.fps,
        width: video.width,
        depth: video.depth,
        ..config.clone()
    };
    config.validate()?;
    ensure!(video.frames > 0, "the demo needs at least one frame");
    let dir = OutputDir::create(out, force)?;
    let result = with_threads(config.threads, || -> Result<_> {
        progress(Progress::Stage {
            name: "render",
            total: video.frames,
        });
        let (rows, cols) = (video.rows, video.cols);
        for sub in ["input", "truth"] {
            std::fs::create_dir_all(dir.path().join(sub))?;
        }
        let truth: Vec<HeightField> = (0..video.frames)
            .into_par_iter()
            .map(|k| video.heights(k))
            .collect();
        let frames: Vec<Frame> = truth
            .par_iter()
            .map(|h| sfs::render_lambertian(h, &video.light, video.albedo))
            .collect();
        frames
            .par_iter()
            .zip(&truth)
            .enumerate()
            .try_for_each(|(k, (f, h))| {
                sfs::save_png(f, &frame_path(dir.path(), "input", k, "png"))?;
                write_npy_f32(
                    &frame_path(dir.path(), "truth", k, "npy"),
                    rows,
                    cols,
                    &h.data,
                )
            })?;
        progress(Progress::Advance { done: video.frames });
        let manifest = reconstruct_into(
            dir.path(),
            "built-in synthetic waves (fluidrec demo)",
            frames,
            &config,
            Stop::Fluid,
            progress,
        )?;
        let accuracy = demo_accuracy(dir.path(), &truth)?;
        if config.previews {
            preview::write_ground_truth(dir.path(), &truth)?;
        }
        std::fs::write(
            dir.path().join("accuracy.json"),
            serde_json::to_string_pretty(&accuracy)?,
        )?;
        Ok((manifest, accuracy))
    })??;
    dir.commit()?;
    Ok(result)
}

fn demo_accuracy(dir: &Path, truth: &[HeightField]) -> Result<DemoAccuracy> {
    let all: Vec<f32> = truth.iter().flat_map(|h| h.data.iter().copied()).collect();
    let mean = all.iter().map(|&z| z as f64).sum::<f64>() / all.len() as f64;
    let wave_std =
        (all.iter().map(|&z| (z as f64 - mean).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
    let (mut sfs_sq, mut surf_sq, mut surf_sq_centred, mut offset_sum) = (0.0, 0.0, 0.0, 0.0);
    let (mut n_sfs, mut n_surf, mut holes) = (0usize, 0usize, 0usize);
    let warmup = if truth.len() > 10 { 5 } else { 0 };
    for (k, t) in truth.iter().enumerate() {
        let (_, _, h) = crate::npy::read_npy_f32(&frame_path(dir, "heights", k, "npy"))?;
        let (_, _, s) = crate::npy::read_npy_f32(&frame_path(dir, "surface", k, "npy"))?;
        let (e, _) = rmse_finite(&t.data, &h);
        sfs_sq += e * e * t.data.len() as f64;
        n_sfs += t.data.len();
        if k < warmup {
            continue;
        }
        let pairs: Vec<(f64, f64)> = t
            .data
            .iter()
            .zip(&s)
            .filter(|(_, z)| z.is_finite())
            .map(|(&a, &b)| (a as f64, b as f64))
            .collect();
        holes += s.len() - pairs.len();
        if pairs.is_empty() {
            continue;
        }
        let offset = pairs.iter().map(|(a, b)| b - a).sum::<f64>() / pairs.len() as f64;
        for (a, b) in &pairs {
            surf_sq += (b - a).powi(2);
            surf_sq_centred += (b - a - offset).powi(2);
        }
        offset_sum += offset * pairs.len() as f64;
        n_surf += pairs.len();
    }
    let n_surf_f = n_surf.max(1) as f64;
    Ok(DemoAccuracy {
        wave_std,
        sfs_rmse: (sfs_sq / n_sfs.max(1) as f64).sqrt(),
        surface_rmse: (surf_sq / n_surf_f).sqrt(),
        surface_rmse_offset_removed: (surf_sq_centred / n_surf_f).sqrt(),
        surface_offset: offset_sum / n_surf_f,
        surface_holes: holes,
        warmup_frames: warmup,
    })
}
