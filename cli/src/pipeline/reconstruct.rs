//! `reconstruct` and `targets`: frames → preprocessing → shape from shading → optical flow →
//! target particles → settled, guided SPH fluid, with every output of the result-folder
//! contract (see the crate README and [`crate::manifest`]).
//!
//! The frames stream: a first pass fits the illumination on their mean (and, when the light
//! is not given, a second one pools the light estimate over up to 32 of them); the main pass
//! then takes [`super::WINDOW`] frames at a time through preprocessing, shape from shading and
//! optical flow and guides the fluid through them, so memory does not grow with the video's
//! length.

use super::config::ReconstructConfig;
use super::frames::{FrameSource, FrameStream, WINDOW};
use super::stages::{
    GuidedFrame, Progress, Stages, domain_info, finish_with_previews, guide, output_files,
    run_params_json, with_threads, write_guided,
};
use crate::manifest::{
    ChunkInfo, FrameRecord, InputInfo, LightInfo, ParticleInfo, RunManifest, frame_path,
};
use crate::output::OutputDir;
use crate::preview::{self, PreviewFrame, PreviewStyle};
use anyhow::{Context, Result, ensure};
use guiding::{GuidedRun, SurfaceFrame, target_sites};
use optflow::HornSchunckParams;
use sfs::{Frame, Light, SequencePreprocessor, TransferDecision};
use std::collections::VecDeque;
use std::path::Path;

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
    let resolved = resolved_for(source, config, progress)?;
    let config = &resolved;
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

/// What a run of `input` with `config` would do, before it does it (`fluidrec reconstruct
/// --plan`): its frames, frame size, memory estimate and threads, for a scheduler to reserve.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunPlan {
    /// Kept frames (after `stride`) the sequence passes read: the selected range, or the
    /// whole video for a chunk.
    pub video_frames: usize,
    /// Frames the run writes.
    pub frames: usize,
    /// Frames the fluid is guided through (a chunk's overlap included).
    pub guided_frames: usize,
    /// Frame size shape from shading solves at (after rectification and downscaling).
    pub cols: usize,
    /// See `cols`.
    pub rows: usize,
    /// The frame rate the run uses.
    pub fps: f32,
    /// Every `stride`-th frame is kept; `video_frames` and `frames` count kept frames.
    pub stride: usize,
    /// The memory estimate the run prints and checks, in bytes.
    pub memory_bytes: u64,
    /// The most fluid particles the estimate allows for.
    pub fluid_particles: u64,
    /// Worker threads the run uses.
    pub threads: usize,
    /// The work estimate: at most this many particle-steps.
    pub particle_steps: f64,
}

/// The [`RunPlan`] of [`reconstruct`] on `input`: the first frame decoded for its size, the
/// frames counted from the folder's listing or the video's packets (`ffprobe`, nothing
/// decoded; a scheduler plans every chunk of a long video this way), and by a decoding pass
/// only when the video reports too few timestamps. Nothing is solved or written.
pub fn plan(input: &Path, config: &ReconstructConfig) -> Result<RunPlan> {
    let source = FrameSource::Input(input);
    let config = resolved_for(source, config, &mut |_| {})?;
    let whole = config.sequence_pass();
    let first = source
        .frames(&whole)?
        .next()
        .context("no frames in the input for the selected range")??;
    let listed = match sfs::input_kind(input)? {
        sfs::InputKind::Video => sfs::frame::video_timing(input)?.map(|t| t.intervals + 1),
        sfs::InputKind::Folder => Some(sfs::scan_folder(input)?.frames.len()),
        sfs::InputKind::Image => Some(1),
    };
    let video_frames = match listed {
        Some(total) => {
            let selection = whole.frame_selection();
            (0..total).filter(|&k| selection.contains(k)).count()
        }
        None => source.frames(&whole)?.count(),
    };
    let range = config.chunk_range(video_frames)?;
    let (cols, rows) = (first.width, first.height);
    let (scene, params) = config.resolve(cols, rows)?;
    let memory = config.memory_estimate(&scene, &params, cols * rows);
    Ok(RunPlan {
        video_frames,
        frames: range.kept(),
        guided_frames: range.read(),
        cols,
        rows,
        fps: config.fps(),
        stride: config.stride,
        memory_bytes: memory.bytes(),
        fluid_particles: memory.fluid_particles,
        threads: config
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        particle_steps: particle_steps(&scene, &params, range.read()),
    })
}

/// `config` with what the input fixes: the frame rate and the camera geometry's
/// rectification; validated.
fn resolved_for(
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<ReconstructConfig> {
    // The frame rate is fixed here, so that run.json records the one used: `--fps`, else a
    // video file's own, else the default. The input is checked here too, before the output
    // folder exists: a FIFO or device refused unopened, a variable-rate video refused from its
    // timestamps (also with `--fps`: its frames are unequally spaced whatever the rate).
    let own_rate = match source {
        FrameSource::Input(path) => sfs::video_frame_rate(path)
            .with_context(|| format!("cannot open input {}", path.display()))?,
        FrameSource::Memory(_) => None,
    };
    let resolved = ReconstructConfig {
        fps: Some(match (config.fps, source) {
            (Some(fps), _) => fps,
            (None, FrameSource::Input(path)) => match own_rate {
                Some(rate) => {
                    let fps = rate as f32;
                    ensure!(
                        crate::limits::FPS_RANGE.contains(&fps),
                        "{} reports {rate} frames per second, outside {:?}: give --fps",
                        path.display(),
                        crate::limits::FPS_RANGE
                    );
                    progress(Progress::Note(format!(
                        "frame rate {fps:.3} fps, the video's own (--fps sets another)"
                    )));
                    fps
                }
                None => config.fps(),
            },
            (None, FrameSource::Memory(_)) => config.fps(),
        }),
        ..config.clone()
    };
    let resolved = with_rectification(source, resolved, progress)?;
    resolved.validate()?;
    Ok(resolved)
}

/// `config` with the rectification of its camera geometry (if any) for the frames of
/// `source`, and the domain width it sets; the geometry is reported as a note.
fn with_rectification(
    source: FrameSource<'_>,
    config: ReconstructConfig,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<ReconstructConfig> {
    // Without a geometry `validate` refuses a lone --ground-domain.
    if config.ground_points.is_none() && config.camera.is_none() {
        return Ok(config);
    }
    config.validate()?;
    ensure!(
        config.width == ReconstructConfig::default().width,
        "--width is set by the camera geometry (the domain's width in metres): leave it out"
    );
    // The frames' size as read, before rectification and downscaling.
    let first = source
        .frames(&config.as_read())?
        .next()
        .context("no frames in the input for the selected range")??;
    let rect = config
        .rectification_for((first.width, first.height))?
        .context("camera geometry")?;
    let d = rect.domain;
    progress(Progress::Note(format!(
        "camera geometry: ground x {:.3}..{:.3} m, y {:.3}..{:.3} m on a {}×{} grid of {:.4} m \
         cells; pixel footprints {:.4}..{:.4} m (mean {:.4}); {:.1} % of the cells seen{}",
        d.x0,
        d.x1,
        d.y0,
        d.y1,
        rect.cols,
        rect.rows,
        rect.cell,
        rect.finest_footprint,
        rect.coarsest_footprint,
        rect.mean_footprint,
        100.0 * rect.valid_fraction(),
        match (rect.homography.camera, config.parallax) {
            (Some(c), true) => format!(
                "; camera at ({:.2}, {:.2}) m, {:.2} m above the water: each frame is solved \
                 again with its shading moved to where the rays met the surface",
                c[0], c[1], c[2]
            ),
            (Some(_), false) => String::new(),
            (None, _) => {
                "; camera position not observable from the points: no parallax correction".into()
            }
        }
    )));
    Ok(ReconstructConfig {
        width: rect.domain.width() as f32,
        rectification: Some(std::sync::Arc::new(rect)),
        ..config
    })
}

/// How far [`reconstruct_into`] goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// Up to the target particles.
    Targets,
    /// Up to the guided fluid.
    Fluid,
}

/// Frames of at least this many pixels get a note that `--downscale` exists (1920×1080 has
/// 2.07M: `fluidrec targets` on 4 such frames took 22 s, 17.5 s of it shape from shading,
/// at 2.3 GiB peak).
const LARGE_FRAME_PIXELS: usize = 1_500_000;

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
    // A chunk's sequence passes read the whole video, its main pass its own frames and the
    // overlap before them ([`ChunkRange`]); an ordinary run's are one range.
    let whole = config.sequence_pass();
    stages.begin("read", 0);
    let light_given = config.given_light()?;
    let (mut light_pass, transfer) = first_pass(
        source,
        &whole,
        config.sequence_params(light_given, seen_pixels(config)),
        &mut stages,
    )?;
    let sequence_frames = light_pass.frames();
    let range = config.chunk_range(sequence_frames)?;
    let main = config.main_pass(&range);
    let n = range.kept();
    // The folder's unread files and numbering gaps, on stderr and the preview page.
    let listing = source.listing(&main)?;
    for warning in &listing.warnings {
        stages.note(warning);
    }
    if config.overlap.is_some() {
        stages.note(&format!(
            "chunk: frames {}..{} of the video's {sequence_frames}, the fluid guided from frame \
             {} (overlap {}); the sequence passes read the whole video",
            range.start,
            range.end,
            range.guided_from,
            range.start - range.guided_from
        ));
    }
    let (cols, rows) = light_pass.size();
    let (scene, params) = config.resolve(cols, rows)?;
    // `resolve` checked it; the user sees it before the heavy part.
    stages.note(
        &config
            .memory_estimate(&scene, &params, cols * rows)
            .describe(),
    );
    if cols * rows >= LARGE_FRAME_PIXELS && config.downscale == 1 {
        let across = (scene.width / params.sph.spacing).round();
        stages.note(&format!(
            "frames of {cols}×{rows}: shape from shading's memory and time grow with the pixel \
             count, while the fluid carries {across} particles across; --downscale 2 would run \
             at {}×{}",
            cols / 2,
            rows / 2
        ));
    }
    if stop == Stop::Fluid {
        stages.note(&work_estimate(&scene, &params, range.read()));
    }
    if config.previews
        && let Some(rect) = config.rectification.as_deref()
    {
        // The camera's own view with the domain outlined: the frame as read, unrectified.
        if let Some(first) = source.frames(&config.as_read())?.next() {
            preview::write_camera_preview(&dir.join("preview"), &first?, rect)?;
        }
    }

    stages.begin("light", 1);
    if light_pass.needs_frames() {
        // The light pooled over up to 32 preprocessed frames spread over the video.
        for frame in source.frames(&whole)? {
            light_pass.offer(&frame?);
        }
    }
    // The light, the specular lobe, a given albedo's static offset, the static tilt and the
    // factorisation: the video's decisions, made once (`sfs::passes`).
    let shading = stages
        .timed("shape from shading", || light_pass.finish())
        .map_err(|e| match e {
            sfs::SequenceError::Light(_) => {
                anyhow::anyhow!("{e} (pass --sun-azimuth/--sun-elevation)")
            }
            sfs::SequenceError::Specular(_) => anyhow::anyhow!("--specular on: {e}"),
            e => anyhow::Error::new(e),
        })?;
    stages.advance(1);
    let (light, estimate) = (shading.light, shading.estimate.as_ref());
    let lobe_applied = shading.specular.as_ref().is_some_and(|s| s.applied);
    let (mut notes, arrows) = light_notes(light, estimate, lobe_applied);
    if let Some(sfs::SpecularChoice {
        estimate: e,
        applied: true,
        sun_inferred,
    }) = &shading.specular
    {
        let l = e.effective.light;
        notes.push(format!(
            "specular lobe: the frames show the sun's glitter (image skewness {:+.3}, lobe \
             {:.2}× the body at roughness {}); shape from shading solves under its effective \
             light, slant {:.1}° tilt {:.1}° (--specular off for a matte body)",
            e.skewness, e.lobe_ratio, config.roughness, l.slant_deg, l.tilt_deg
        ));
        if *sun_inferred {
            notes.push(format!(
                "warning: the sun was not given and the frames fit no matte shading: its \
                 elevation is inferred from the glitter, {:.0}° (the least steep effective light \
                 that matches it), a reading, not a measurement; give --sun-elevation (the time \
                 and place of filming tell it) to be sure",
                e.model.light.elevation_deg()
            ));
        }
        if config.albedo.is_some() {
            notes.push(
                "specular lobe: the albedo given is the body's, not the effective shading's: \
                 shape from shading calibrates it from the frames"
                    .to_string(),
            );
        }
    }
    for note in &notes {
        stages.note(note);
    }

    let stream = |pass: &ReconstructConfig,
                  frames: usize,
                  written: std::ops::Range<usize>,
                  velocity: guiding::VelocitySource|
     -> Result<FrameStream<'_>> {
        Ok(FrameStream {
            source: source.frames(pass)?,
            shading: &shading,
            flow: HornSchunckParams::for_size(cols, rows),
            config,
            dir,
            n: frames,
            written,
            next_index: 0,
            window: VecDeque::new(),
            surfaces: guiding::SurfaceStream::new(
                velocity,
                config.depth,
                1.0 / config.kept_frame_rate(),
            )
            .context("guiding input")?,
            emitted: 0,
            albedo_sum: 0.0,
        })
    };
    // A chunk after the video's first frames decides what the single run decided on them:
    // the velocity source (`auto` reads the first frames) and the previews' colour scale
    // (the first window's heights). They are read by a probe that writes nothing.
    let probe = if range.guided_from > 0 {
        let first = ReconstructConfig {
            start: 0,
            end: Some((WINDOW.min(sequence_frames) - 1) * config.stride.max(1) + 1),
            ..whole.clone()
        };
        let mut probe = stream(&first, WINDOW.min(sequence_frames), 0..0, config.velocity)?;
        probe.fill(&mut stages)?;
        probe.next_frame(&mut stages)?;
        Some((probe.surfaces.velocity_choice(), probe.height_sample()))
    } else {
        None
    };
    let velocity = probe.as_ref().and_then(|p| p.0);
    let mut frames = stream(
        &main,
        range.read(),
        range.written(),
        velocity.map_or(config.velocity, |(used, _)| used),
    )?;
    frames.fill(&mut stages)?;
    let next = frames.next_frame(&mut stages)?;
    let velocity = velocity.or(frames.surfaces.velocity_choice());
    if let Some((used, Some(misfit))) = velocity {
        let (relation, how) = if misfit < guiding::AUTO_DISPERSION_MISFIT {
            ("below", "as")
        } else {
            ("not below", "unlike")
        };
        stages.note(&format!(
            "velocity auto: {} (dispersion misfit {misfit:.2} of the first frames, {relation} \
             {:.2}: they move {how} linear waves over still water)",
            velocity_name(used),
            guiding::AUTO_DISPERSION_MISFIT,
        ));
    }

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
        crate::output::create_subdir(&dir.join(kind), 1)?;
    }
    let mut records = guide_frames(
        &mut frames,
        next,
        &mut run,
        scene,
        &mut stages,
        stop,
        (&arrows, probe.map(|p| p.1)),
    )?;
    // Which file each frame came from (run.json), so that a gap or a skipped file can be
    // traced to the output frames it touched.
    if listing.files.len() == range.read() {
        let files = listing.files.into_iter().skip(range.written().start);
        for (record, file) in records.iter_mut().zip(files) {
            record.input_file = Some(file);
        }
    }
    ensure!(
        records.len() == n,
        "the input gave {} frames on the main pass but {n} on the first",
        records.len()
    );
    // The mean of the per-frame calibrations (used only when no albedo was given).
    let calibrated_albedo = frames.albedo_sum / n as f32;
    if config.albedo.is_none()
        && let Some(w) = sfs::albedo_warning(calibrated_albedo, "the frames' calibration")
    {
        stages.note(&w);
        notes.push(w);
    }
    let page_notes: Vec<String> = listing.warnings.iter().chain(&notes).cloned().collect();
    let timings = finish_with_previews(stages, config.previews, dir, n, &records, &page_notes)?;

    let manifest = RunSummary {
        specular: shading.specular.as_ref(),
        albedo_offset: shading.solver.params().offset,
        name,
        stop,
        cols,
        rows,
        scene: &scene,
        params: &params,
        run: &run,
        light,
        estimate,
        albedo: config.albedo.unwrap_or(calibrated_albedo),
        settled: &settled,
        transfer,
        velocity,
        preprocessor: &shading.preprocessor,
        kinds,
        chunk: config.overlap.map(|overlap| ChunkInfo {
            range,
            overlap,
            stride: config.stride,
        }),
    }
    .manifest(config, timings, records);
    manifest.write(dir)?;
    Ok(manifest)
}

/// The main pass: each frame's targets (and, for `Stop::Fluid`, its guided fluid), files and
/// previews, as the frames stream in; `next` is the first frame.
fn guide_frames(
    frames: &mut FrameStream<'_>,
    mut next: Option<(usize, Frame, SurfaceFrame)>,
    run: &mut GuidedRun,
    scene: guiding::Scene,
    stages: &mut Stages<'_, '_>,
    stop: Stop,
    (arrows, mut height_sample): (&[[f32; 3]], Option<Vec<f32>>),
) -> Result<Vec<FrameRecord>> {
    let (config, dir) = (frames.config, frames.dir);
    let written = frames.written.clone();
    let (cols, rows) = frames.shading.solver.size();
    let dx = scene.width / cols as f32;
    let mut style = None;
    let mut records = Vec::with_capacity(frames.n);
    // A guided frame's files, surface map, tracking and previews are made while the next frame
    // is guided (the guided loops leave part of the second core idle; ARCHITECTURE.md,
    // "Guiding in physical time"): the frame, its input and its heights.
    let mut in_flight: Option<(GuidedFrame, Frame, Vec<f32>)> = None;
    let params = *run.params();
    let finish = |(guided, input, heights): (GuidedFrame, Frame, Vec<f32>),
                  style: &PreviewStyle|
     -> Result<FrameRecord> {
        let j = guided.index();
        let (record, surface) = write_guided(guided, &params, dir, (cols, rows, dx))?;
        if config.previews {
            let p = PreviewFrame::capture(&input, &heights, &surface.data, style)?;
            preview::write_preview_frame(&dir.join("preview"), j, &p)?;
        }
        Ok(record)
    };
    while let Some((read, input, surface_frame)) = next.take() {
        // The preview colours span the heights of the first window (a chunk's: the video's).
        let style: &PreviewStyle = style.get_or_insert_with(|| {
            let sample = height_sample.take();
            PreviewStyle::new(
                scene,
                &sample.unwrap_or_else(|| frames.height_sample()),
                arrows,
            )
        });
        if read >= written.end {
            // The frame after a chunk's last only gave that one its velocity.
            break;
        }
        let targets = run.targets(&surface_frame)?;
        if read < written.start {
            // A chunk's overlap: guided, not written.
            guide(run, targets, read)?;
            next = frames.next_frame(stages)?;
            continue;
        }
        let k = read - written.start;
        targets.write_ply(&frame_path(dir, "targets", k, "ply"))?;
        let heights = &surface_frame.height.data;
        if stop == Stop::Fluid {
            let previous = in_flight.take();
            let heights = heights.clone();
            let (guided, finished) = rayon::join(
                || guide(run, targets, k),
                || previous.map(|p| finish(p, style)).transpose(),
            );
            if let Some(record) = finished? {
                records.push(record);
                stages.advance(records.len());
            }
            in_flight = Some((guided?, input, heights));
        } else {
            if config.previews {
                let p = PreviewFrame::capture_targets(&input, heights, style)?;
                preview::write_preview_frame(&dir.join("preview"), k, &p)?;
            }
            records.push(FrameRecord::targets_only(k, targets.len()));
            stages.advance(k + 1);
        }
        next = frames.next_frame(stages)?;
    }
    if let (Some(last), Some(style)) = (in_flight, &style) {
        records.push(finish(last, style)?);
        stages.advance(records.len());
    }
    Ok(records)
}

/// What a finished run hands to its `run.json`.
struct RunSummary<'a> {
    /// The specular lobe's estimate, when the run made one.
    specular: Option<&'a sfs::SpecularChoice>,
    /// The static offset of a given albedo's shading.
    albedo_offset: Option<f32>,
    name: &'a str,
    stop: Stop,
    cols: usize,
    rows: usize,
    scene: &'a guiding::Scene,
    params: &'a guiding::RunParams,
    run: &'a GuidedRun,
    light: Light,
    estimate: Option<&'a sfs::LightEstimate>,
    /// The albedo given, or the mean of the per-frame estimates.
    albedo: f32,
    settled: &'a guiding::SettleReport,
    transfer: Option<TransferDecision>,
    /// The velocity source used and the misfit `auto` chose it by.
    velocity: Option<(guiding::VelocitySource, Option<f64>)>,
    preprocessor: &'a SequencePreprocessor,
    kinds: &'a [&'a str],
    /// The part of the video a chunk holds.
    chunk: Option<ChunkInfo>,
}

impl RunSummary<'_> {
    /// The manifest of the run.
    fn manifest(
        self,
        config: &ReconstructConfig,
        timings: std::collections::BTreeMap<String, f64>,
        records: Vec<FrameRecord>,
    ) -> RunManifest {
        let (scene, params, d) = (self.scene, self.params, self.params.sph.spacing);
        let (ni, nj) = target_sites(scene.width, scene.height, d);
        let dx = scene.width / self.cols as f32;
        let estimate = self.estimate;
        RunManifest {
            version: env!("CARGO_PKG_VERSION").into(),
            command: match self.stop {
                Stop::Fluid => "reconstruct",
                Stop::Targets => "targets",
            }
            .into(),
            input: InputInfo {
                name: self.name.into(),
                cols: self.cols,
                rows: self.rows,
                frames: records.len(),
            },
            domain: domain_info(scene, dx, self.run.simulation()),
            light: Some(LightInfo {
                direction: self.light.direction(),
                slant_deg: self.light.slant_deg,
                tilt_deg: self.light.tilt_deg,
                albedo: self.albedo,
                estimated: estimate.is_some(),
                ambiguous: estimate.is_some_and(|e| e.sign.ambiguous),
                alternative: estimate.map(|e| e.alternative.direction()),
                sign_confidence: estimate.map(|e| e.sign.confidence),
            }),
            particles: ParticleInfo {
                spacing: d,
                support_radius: Some(params.sph.support_radius),
                layer_step: Some(params.layer_step_length()),
                sites: [ni, nj],
                delta_h: self.settled.delta_h,
                method: config.method.name().into(),
            },
            parameters: serde_json::json!({
                "config": config,
                // How the frames were decoded to linear radiance, and why (null: frames given in
                // memory, linear already).
                "transfer": self.transfer.map(|t| serde_json::json!({
                    "curve": t.transfer.to_string(),
                    "reason": t.reason,
                })),
                // The targets' horizontal velocity: what `velocity` stood for in this run.
                "velocity": self.velocity.map(|(used, misfit)| serde_json::json!({
                    "used": used,
                    "dispersion_misfit": misfit,
                    "auto_bound": guiding::AUTO_DISPERSION_MISFIT,
                })),
                "illumination": {
                    "variation_of_mean_frame": self.preprocessor.variation,
                    "corrected": self.preprocessor.illumination.is_some(),
                },
                "settle": {
                    "steps": self.settled.steps,
                    "time": self.settled.time,
                    "energy_per_particle": self.settled.energy_per_particle,
                    "particles": self.settled.particles,
                },
                "run": run_params_json(params),
                // With a given albedo, the static offset of the shading fitted over the video.
                "albedo_offset": self.albedo_offset,
                // The specular lobe read from the frames (null: not estimated) and whether
                // shape from shading solved under its effective light.
                "specular": self.specular.map(|sp| serde_json::json!({
                    "applied": sp.applied,
                    "sun_inferred": sp.sun_inferred,
                    "roughness": config.roughness,
                    "skewness": sp.estimate.skewness,
                    "kurtosis": sp.estimate.kurtosis,
                    "lobe_ratio": sp.estimate.lobe_ratio,
                    "matched": sp.estimate.matched,
                    "effective_light": {
                        "slant_deg": sp.estimate.effective.light.slant_deg,
                        "tilt_deg": sp.estimate.effective.light.tilt_deg,
                    },
                })),
                // The camera geometry the frames were rectified with (null: a top view).
                "camera_geometry": config.rectification.as_deref().map(|r| serde_json::json!({
                    "image_size": [r.image_size.0, r.image_size.1],
                    "image_to_ground": (0..3)
                        .map(|i| (0..3).map(|j| r.homography.to_ground[(i, j)]).collect())
                        .collect::<Vec<Vec<f64>>>(),
                    "camera_position": r.homography.camera,
                    "domain": [r.domain.x0, r.domain.y0, r.domain.x1, r.domain.y1],
                    "grid": [r.cols, r.rows],
                    "cell": r.cell,
                    "footprint": {
                        "finest": r.finest_footprint,
                        "mean": r.mean_footprint,
                        "coarsest": r.coarsest_footprint,
                    },
                    "seen_fraction": r.valid_fraction(),
                    "parallax_corrected": config.parallax_rectification().is_some(),
                })),
            }),
            timings,
            frames: records,
            outputs: output_files(self.kinds, config.previews),
            chunk: self.chunk,
        }
    }
}

/// The pixels of the rectified grid (the frames', after downscaling) that the camera sees, or
/// `None` when it sees them all (or there is no camera geometry).
fn seen_pixels(config: &ReconstructConfig) -> Option<Vec<bool>> {
    let rect = config.rectification.as_deref()?;
    (!rect.valid.iter().all(|&v| v)).then(|| rect.valid.clone())
}

/// The first pass ([`sfs::FirstPass`]): every frame once, for the mean frame and the spread
/// sample; and the transfer curve the frames are decoded with.
fn first_pass(
    source: FrameSource<'_>,
    config: &ReconstructConfig,
    params: sfs::SequenceParams,
    stages: &mut Stages<'_, '_>,
) -> Result<(sfs::LightPass, Option<TransferDecision>)> {
    let mut first = sfs::FirstPass::new(params);
    let (pass, transfer) = source.frames_and_transfer(config)?;
    for (k, frame) in pass.enumerate() {
        first.offer(&frame?)?;
        stages.advance(k + 1);
    }
    let light = first.finish().map_err(|e| match e {
        sfs::SequenceError::NoFrames => anyhow::anyhow!("no frames for the selected range"),
        e => anyhow::Error::new(e),
    })?;
    Ok((light, transfer))
}

/// What the user must be told about the run's light, shown on stderr and at the top of the
/// preview page, and the directions drawn on the preview (both candidates when the estimate
/// could not tell them apart). With the specular lobe applied (the sun's elevation given,
/// its azimuth estimated) the glitter explains an estimate's albedo above 1, so that is not
/// a doubt.
fn light_notes(
    light: Light,
    estimate: Option<&sfs::LightEstimate>,
    lobe_applied: bool,
) -> (Vec<String>, Vec<[f32; 3]>) {
    let ambiguous = estimate.filter(|e| e.sign.ambiguous);
    let doubted = estimate.filter(|_| !lobe_applied);
    let notes = ambiguous
        .map(ambiguity_warning)
        .into_iter()
        .chain(doubted.and_then(|e| sfs::albedo_warning(e.albedo, "the light estimate")))
        .chain(doubted.iter().flat_map(|e| {
            e.doubts.iter().map(|d| {
                format!(
                    "warning: the light estimate is uncertain: {d} (glossy water reflecting the \
                     sun misleads it: give the sun's elevation, --sun-elevation, which the time \
                     and place of filming tell, or the whole sun with --sun-azimuth too)"
                )
            })
        }))
        .collect();
    let arrows = match ambiguous {
        Some(e) => vec![light.direction(), e.alternative.direction()],
        None => vec![light.direction()],
    };
    (notes, arrows)
}

/// The line that says how much SPH work a guided run of `frames` frames is. The particle count
/// is the memory check's upper estimate (the open box's generator and extinction bands filled
/// to 1.2 × the depth): the demo's run ends with 13.3k of the 30.3k it names.
pub(crate) fn work_estimate(
    scene: &guiding::Scene,
    params: &guiding::RunParams,
    frames: usize,
) -> String {
    format!(
        "work estimate: {frames} frames × about {} SPH steps of at most about {} fluid \
         particles (at most {:.2e} particle-steps)",
        params.estimate_steps_per_frame(),
        params.estimate_fluid_particles(scene),
        particle_steps(scene, params, frames)
    )
}

/// The most particle-steps a guided run of `frames` frames takes ([`work_estimate`]).
fn particle_steps(scene: &guiding::Scene, params: &guiding::RunParams, frames: usize) -> f64 {
    params.estimate_steps_per_frame() as f64
        * frames as f64
        * params.estimate_fluid_particles(scene) as f64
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

/// The config spelling of a velocity source: its serde name, as `run.json` writes it.
fn velocity_name(source: guiding::VelocitySource) -> String {
    match serde_json::to_value(source) {
        Ok(serde_json::Value::String(name)) => name,
        _ => format!("{source:?}"),
    }
}
