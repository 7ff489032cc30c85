//! `reconstruct` and `targets`: frames → preprocessing → shape from shading → optical flow →
//! target particles → settled, guided SPH fluid, with every output of the result-folder
//! contract (see the crate README and [`crate::manifest`]).
//!
//! The frames stream: a first pass fits the illumination on their mean (and, when the light
//! is not given, a second one pools the light estimate over up to 32 of them); the main pass
//! then takes [`WINDOW`] frames at a time through preprocessing, shape from shading and
//! optical flow and guides the fluid through them, so memory does not grow with the video's
//! length.

use super::config::ReconstructConfig;
use super::stages::{
    Progress, Stages, domain_info, finish_with_previews, guide_and_write, output_files,
    run_params_json, with_threads,
};
use crate::manifest::{FrameRecord, InputInfo, LightInfo, ParticleInfo, RunManifest, frame_path};
use crate::npy::write_npy_f32;
use crate::output::OutputDir;
use crate::ply::write_targets;
use crate::preview::{self, PreviewFrame, PreviewStyle};
use anyhow::{Context, Result, bail, ensure};
use guiding::{Grid2, GuidedRun, SurfaceFrame, target_sites};
use optflow::{HornSchunckParams, Image};
use rayon::prelude::*;
use sfs::{
    Frame, FrameReader, FrameSelection, HeightField, Light, MeanFrame, SequencePreprocessor,
    SfsSolver, TransferDecision,
};
use std::collections::VecDeque;
use std::path::Path;

/// Frames the main pass holds at once (preprocessed, heights, flow): the parallel stages run
/// over a window, and memory does not grow with the number of frames.
pub const WINDOW: usize = 16;

/// One pass over a run's frames.
type FramePass<'s> = Box<dyn Iterator<Item = Result<Frame>> + 's>;

/// Where the frames of a run come from. Each pass over the video reads them again.
#[derive(Debug, Clone, Copy)]
pub enum FrameSource<'a> {
    /// A video file, a folder of images or one image, with the configured range and stride.
    Input(&'a Path),
    /// Frames already in memory (e.g. rendered ones), described by a name in `run.json`.
    Memory(&'a [Frame]),
}

impl FrameSource<'_> {
    /// One pass over the frames.
    fn frames<'s>(
        &'s self,
        config: &ReconstructConfig,
    ) -> Result<Box<dyn Iterator<Item = Result<Frame>> + 's>> {
        Ok(self.frames_and_transfer(config)?.0)
    }

    /// One pass over the frames, and the transfer curve they are decoded with (`None` for
    /// frames in memory, which are linear already).
    fn frames_and_transfer<'s>(
        &'s self,
        config: &ReconstructConfig,
    ) -> Result<(FramePass<'s>, Option<TransferDecision>)> {
        match *self {
            FrameSource::Input(path) => {
                let selection = FrameSelection {
                    start: config.start,
                    end: config.end,
                    step: config.stride,
                };
                let reader = FrameReader::open_with(path, &selection, config.transfer_choice()?)
                    .with_context(|| format!("cannot open input {}", path.display()))?;
                let decision = reader.transfer().clone();
                let pass: FramePass<'s> =
                    Box::new(reader.map(move |f| {
                        f.with_context(|| format!("cannot read {}", path.display()))
                    }));
                Ok((pass, Some(decision)))
            }
            FrameSource::Memory(frames) => Ok((Box::new(frames.iter().cloned().map(Ok)), None)),
        }
    }
}

/// Read the frames of `input` (video, folder or image) with the configured range and stride.
pub fn read_frames(
    input: &Path,
    config: &ReconstructConfig,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<Vec<Frame>> {
    progress(Progress::Stage {
        name: "read",
        total: config
            .end
            .map_or(0, |e| (e - config.start).div_ceil(config.stride)),
    });
    let mut frames = Vec::new();
    for frame in FrameSource::Input(input).frames(config)? {
        frames.push(frame?);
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
    let source = FrameSource::Memory(&frames);
    run_source(name, source, config, out, force, Stop::Fluid, progress)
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

/// [`run_source`] on the frames of `input`, named by its path in `run.json`.
fn run_input(
    input: &Path,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    stop: Stop,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    let name = input.display().to_string();
    run_source(
        &name,
        FrameSource::Input(input),
        config,
        out,
        force,
        stop,
        progress,
    )
}

/// [`reconstruct_into`] a new folder `out` up to `stop`.
fn run_source(
    name: &str,
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    stop: Stop,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    config.validate()?;
    let inputs: Vec<&Path> = match source {
        FrameSource::Input(path) => Some(path),
        FrameSource::Memory(_) => None,
    }
    .into_iter()
    .chain(config.config_file.as_deref())
    .collect();
    let dir = OutputDir::create(out, force, &inputs)?;
    let manifest = with_threads(config.threads, || {
        reconstruct_into(dir.path(), name, source, config, stop, progress)
    })??;
    dir.commit()?;
    Ok(manifest)
}

/// How far [`reconstruct_into`] goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Up to the target particles.
    Targets,
    /// Up to the guided fluid.
    Fluid,
}

/// The whole pipeline into the (temporary) folder `dir`, as the paper's Fig. 1 composes it:
/// preprocessing, the light, shape from shading, optical flow, target particles, the settled
/// and guided fluid. Public so that `demo` and the validation can add their own files beside
/// the results.
pub fn reconstruct_into(
    dir: &Path,
    name: &str,
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    stop: Stop,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<RunManifest> {
    config.validate()?;
    let mut stages = Stages::new(progress);
    stages.begin("read", 0);
    let (mean, n, transfer) = mean_frame(source, config, &mut stages)?;
    let (cols, rows) = (mean.width, mean.height);
    let (scene, params) = config.resolve(cols, rows)?;
    // `resolve` checked it; the user sees it before the heavy part.
    stages.note(
        &config
            .memory_estimate(&scene, &params, cols * rows)
            .describe(),
    );
    if stop == Stop::Fluid {
        stages.note(&work_estimate(&scene, &params, n));
    }
    let preprocessor = SequencePreprocessor::fit(&mean, &config.preprocess_params());
    drop(mean);

    stages.begin("light", 1);
    let (light, estimate) = match config.given_light()? {
        Some(l) => (l, None),
        None => {
            let e = estimate_light(source, config, &preprocessor, n)?;
            (e.light, Some(e))
        }
    };
    // Shown now and at the top of the preview page.
    let notes: Vec<String> = estimate
        .as_ref()
        .filter(|e| e.sign.ambiguous)
        .map(ambiguity_warning)
        .into_iter()
        .collect();
    for note in &notes {
        stages.note(note);
    }
    // Both candidates are drawn on the preview when the estimate could not tell them apart.
    let arrows: Vec<[f32; 3]> = match &estimate {
        Some(e) if e.sign.ambiguous => vec![light.direction(), e.alternative.direction()],
        _ => vec![light.direction()],
    };
    let solver =
        SfsSolver::new(cols, rows, &config.sfs_params(light)).context("shape from shading")?;
    stages.advance(1);

    let mut frames = FrameStream {
        source: source.frames(config)?,
        preprocessor: &preprocessor,
        solver: &solver,
        flow: HornSchunckParams::for_size(cols, rows),
        config,
        dir,
        n,
        next_index: 0,
        window: VecDeque::new(),
        previous: None,
        previous_velocity: None,
        emitted: 0,
        albedo_sum: 0.0,
    };
    frames.fill(&mut stages)?;
    let mut next = frames.next_frame(&mut stages)?;

    // The fluid starts in the first frame's shape, at rest and hydrostatic, guided by its
    // targets for `start_time` (issue 16): no flat settle, no pull into shape. `targets`
    // needs only ΔH, which that start sets before any step, so it takes none.
    stages.begin("settle", 1);
    let mut params = params;
    if stop == Stop::Targets {
        params.start_time = 0.0;
    }
    let mut run = GuidedRun::new(scene, params).context("cannot set up the fluid")?;
    let settled = match &next {
        Some((_, _, first)) => run.settle_into(first),
        None => run.settle(),
    }
    .context("settling failed")?;
    stages.advance(1);

    stages.begin(
        if stop == Stop::Fluid {
            "guide"
        } else {
            "targets"
        },
        n,
    );
    let kinds: &[&str] = match stop {
        Stop::Fluid => &["heights", "targets", "fluid", "surface"],
        Stop::Targets => &["heights", "targets"],
    };
    for kind in &kinds[1..] {
        std::fs::create_dir_all(dir.join(kind))?;
    }
    let (d, dx) = (params.sph.spacing, scene.width / cols as f32);
    let mut style = None;
    let mut records = Vec::with_capacity(n);
    while let Some((k, input, surface_frame)) = next.take() {
        // The preview colours span the heights of the first window.
        let style =
            style.get_or_insert_with(|| PreviewStyle::new(scene, &frames.height_sample(), &arrows));
        let targets = run.targets(&surface_frame)?;
        write_targets(&frame_path(dir, "targets", k, "ply"), &targets)?;
        let heights = &surface_frame.height.data;
        let (record, preview) = if stop == Stop::Fluid {
            let (record, surface) = guide_and_write(&mut run, &targets, dir, k, (cols, rows, dx))?;
            let preview = config
                .previews
                .then(|| PreviewFrame::capture(&input, heights, &surface.data, style));
            (record, preview)
        } else {
            let preview = config
                .previews
                .then(|| PreviewFrame::capture_targets(&input, heights, style));
            (FrameRecord::targets_only(k, targets.len()), preview)
        };
        if let Some(p) = preview.transpose()? {
            preview::write_preview_frame(&dir.join("preview"), k, &p)?;
        }
        records.push(record);
        stages.advance(k + 1);
        next = frames.next_frame(&mut stages)?;
    }
    ensure!(
        records.len() == n,
        "the input gave {} frames on the main pass but {n} on the first",
        records.len()
    );
    let timings = finish_with_previews(stages, config.previews, dir, n, &records, &notes)?;

    let (ni, nj) = target_sites(scene.width, scene.height, d);
    let manifest = RunManifest {
        version: env!("CARGO_PKG_VERSION").into(),
        command: match stop {
            Stop::Fluid => "reconstruct",
            Stop::Targets => "targets",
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
            direction: light.direction(),
            slant_deg: light.slant_deg,
            tilt_deg: light.tilt_deg,
            albedo: config.albedo.unwrap_or(frames.albedo_sum / n as f32),
            estimated: estimate.is_some(),
            ambiguous: estimate.as_ref().is_some_and(|e| e.sign.ambiguous),
            alternative: estimate.as_ref().map(|e| e.alternative.direction()),
            sign_confidence: estimate.as_ref().map(|e| e.sign.confidence),
        }),
        particles: ParticleInfo {
            spacing: d,
            support_radius: Some(params.sph.support_radius),
            sites: [ni, nj],
            delta_h: settled.delta_h,
            method: config.method.name().into(),
        },
        parameters: serde_json::json!({
            "config": config,
            "resolved_spacing": d,
            // How the frames were decoded to linear radiance, and why (null: frames given in
            // memory, linear already).
            "transfer": transfer.map(|t| serde_json::json!({
                "curve": t.transfer.to_string(),
                "reason": t.reason,
            })),
            "illumination": {
                "variation_of_mean_frame": preprocessor.variation,
                "corrected": preprocessor.illumination.is_some(),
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
        outputs: output_files(kinds, config.previews),
    };
    manifest.write(dir)?;
    Ok(manifest)
}

/// The first pass: the frame count and the mean frame (mixed sizes refused).
fn mean_frame(
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    stages: &mut Stages<'_, '_>,
) -> Result<(Frame, usize, Option<TransferDecision>)> {
    let mut mean = MeanFrame::default();
    let (pass, transfer) = source.frames_and_transfer(config)?;
    for (k, frame) in pass.enumerate() {
        let frame = frame?;
        if !mean.add(&frame) {
            let first = mean.mean().context("no first frame")?;
            bail!(
                "frame {k} is {}×{} but the first frame is {}×{}",
                frame.width,
                frame.height,
                first.width,
                first.height
            );
        }
        stages.advance(k + 1);
    }
    let n = mean.count();
    let mean = mean.mean().context("no frames for the selected range")?;
    Ok((mean, n, transfer))
}

/// The light pooled over up to 32 preprocessed frames spread over the video (a second pass).
fn estimate_light(
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    preprocessor: &SequencePreprocessor,
    n: usize,
) -> Result<sfs::LightEstimate> {
    let step = sfs::light_sample_step(n);
    let mut sample = Vec::new();
    for (k, frame) in source.frames(config)?.enumerate() {
        let frame = frame?;
        if k % step == 0 {
            sample.push(preprocessor.apply(&frame));
        }
    }
    sfs::estimate_light_frames(&sample)
        .context("cannot estimate the light from the frames (pass --sun-azimuth/--sun-elevation)")
}

/// The line that says how much SPH work a guided run of `frames` frames is.
pub(crate) fn work_estimate(
    scene: &guiding::Scene,
    params: &guiding::RunParams,
    frames: usize,
) -> String {
    let steps = params.estimate_steps_per_frame();
    let particles = params.estimate_fluid_particles(scene);
    format!(
        "work estimate: {frames} frames × about {steps} SPH steps of about {particles} fluid \
         particles ({:.2e} particle-steps)",
        steps as f64 * frames as f64 * particles as f64
    )
}

/// The sun of `light` as the flags that give it.
pub fn sun_flags(light: &Light) -> String {
    format!(
        "--sun-azimuth {:.0} --sun-elevation {:.0}",
        light.tilt_deg.rem_euclid(360.0),
        90.0 - light.slant_deg
    )
}

/// What the user reads when the light's tilt sign is a guess: which light was used and the
/// flags that pick the other.
pub fn ambiguity_warning(e: &sfs::LightEstimate) -> String {
    format!(
        "warning: the light's direction is ambiguous: a top view looks the same lit from the \
         other side with the surface inverted, and the frames do not say which (tilt-sign \
         confidence {:.1} < {}). Using {}; if the preview's surface looks inverted (sharp \
         troughs, flat crests), run again with {}",
        e.sign.confidence,
        sfs::AMBIGUITY_THRESHOLD,
        sun_flags(&e.light),
        sun_flags(&e.alternative)
    )
}

/// A frame of the main pass: the input frame, its SfS heights and the velocity of its flow
/// pair (known once the next frame is read).
struct WindowFrame {
    input: Frame,
    image: Image,
    height: Grid2,
    velocity: Option<(Grid2, Grid2)>,
}

/// The main pass: frames in, a window at a time through preprocessing, SfS and optical flow;
/// each frame's [`SurfaceFrame`] out once its successor is known.
struct FrameStream<'a> {
    source: Box<dyn Iterator<Item = Result<Frame>> + 'a>,
    preprocessor: &'a SequencePreprocessor,
    solver: &'a SfsSolver,
    flow: HornSchunckParams,
    config: &'a ReconstructConfig,
    dir: &'a Path,
    n: usize,
    next_index: usize,
    window: VecDeque<WindowFrame>,
    /// The height of the frame before the window's first (for its `w`).
    previous: Option<Grid2>,
    /// That frame's flow velocity (the last frame keeps it).
    previous_velocity: Option<(Grid2, Grid2)>,
    /// Frames handed out so far.
    emitted: usize,
    albedo_sum: f32,
}

impl FrameStream<'_> {
    /// Read and process frames until the window holds [`WINDOW`] (or the video ends).
    fn fill(&mut self, stages: &mut Stages<'_, '_>) -> Result<()> {
        let mut inputs = Vec::new();
        while self.window.len() + inputs.len() < WINDOW {
            match self.source.next() {
                Some(frame) => inputs.push(frame?),
                None => break,
            }
        }
        if inputs.is_empty() {
            return Ok(());
        }
        let (cols, rows) = (inputs[0].width, inputs[0].height);
        ensure!(
            self.next_index + inputs.len() <= self.n,
            "the input holds more frames than on the first pass"
        );
        let dx = self.config.width / cols as f32;
        let pre: Vec<Frame> = stages.timed("preprocess", || {
            inputs
                .par_iter()
                .map(|f| self.preprocessor.apply(f))
                .collect()
        });
        let solutions = stages.timed("shape from shading", || {
            pre.chunks(8)
                .map(|chunk| self.solver.solve_batch(chunk, true))
                .collect::<Result<Vec<_>, _>>()
        });
        let heights: Vec<HeightField> = solutions
            .context("shape from shading")?
            .into_iter()
            .flatten()
            .map(|s| {
                self.albedo_sum += s.albedo;
                s.height
            })
            .collect();
        for (k, h) in heights.iter().enumerate() {
            crate::limits::check_heights(&h.data, self.config.depth, self.config.width)
                .with_context(|| format!("frame {}", self.next_index + k))?;
        }
        write_grids(self.dir, "heights", self.next_index, (cols, rows), &heights)?;
        let mut images: Vec<Image> = pre
            .into_iter()
            .map(|f| Image::new(f.width, f.height, f.data))
            .collect::<Result<_, _>>()
            .context("optical flow input")?;
        // The pairs of this window, and the pair from the last frame held to the first new one.
        let held = self.window.back().map(|w| w.image.clone());
        let with_held: Vec<Image> = held.into_iter().chain(images.iter().cloned()).collect();
        let flows = stages.timed("optical flow", || {
            optflow::flow_sequence(&with_held, &self.flow)
        });
        let mut velocities = flows
            .context("optical flow")?
            .iter()
            .map(|f| {
                let vel = f.to_domain_velocity(self.config.width, self.config.fps)?;
                Ok((
                    Grid2::new(cols, rows, dx, vel.vx)?,
                    Grid2::new(cols, rows, dx, vel.vy)?,
                ))
            })
            .collect::<Result<Vec<_>>>()
            .context("optical flow")?
            .into_iter();
        if let Some(last) = self.window.back_mut() {
            last.velocity = velocities.next();
        }
        self.next_index += inputs.len();
        for ((input, height), image) in inputs.into_iter().zip(heights).zip(images.drain(..)) {
            self.window.push_back(WindowFrame {
                input,
                image,
                height: Grid2::new(cols, rows, dx, height.data)?,
                velocity: velocities.next(),
            });
        }
        Ok(())
    }

    /// A sample of the heights of the frames in the window (the previews' colour scale).
    fn height_sample(&self) -> Vec<f32> {
        let sampled: Vec<f32> = self
            .window
            .iter()
            .flat_map(|w| w.height.data.iter().step_by(7).copied())
            .collect();
        sampled
    }

    /// The next frame's index, input and guiding input, or `None` at the end.
    fn next_frame(
        &mut self,
        stages: &mut Stages<'_, '_>,
    ) -> Result<Option<(usize, Frame, SurfaceFrame)>> {
        if self.window.len() < 2 {
            self.fill(stages)?;
        }
        let Some(current) = self.window.pop_front() else {
            return Ok(None);
        };
        let k = self.emitted;
        self.emitted += 1;
        let next = self.window.front();
        // The last frame keeps the previous pair's velocity; a single frame has none.
        let (u, v) = match (&current.velocity, &self.previous_velocity) {
            (Some(vel), _) | (None, Some(vel)) => vel.clone(),
            (None, None) => {
                let h = &current.height;
                let zero = Grid2::constant(h.cols, h.rows, h.dx, 0.0);
                (zero.clone(), zero)
            }
        };
        let frame = guiding::surface_frame(
            self.previous.as_ref(),
            &current.height,
            next.map(|w| &w.height),
            u,
            v,
            1.0 / self.config.fps,
        )?;
        self.previous = Some(current.height);
        self.previous_velocity = current.velocity;
        Ok(Some((k, current.input, frame)))
    }
}

/// Write one `.npy` grid per frame into `dir/kind/`, numbered from `first`.
fn write_grids(
    dir: &Path,
    kind: &str,
    first: usize,
    (cols, rows): (usize, usize),
    grids: &[HeightField],
) -> Result<()> {
    std::fs::create_dir_all(dir.join(kind))?;
    grids.par_iter().enumerate().try_for_each(|(k, g)| {
        write_npy_f32(
            &frame_path(dir, kind, first + k, "npy"),
            rows,
            cols,
            &g.data,
        )
    })
}
