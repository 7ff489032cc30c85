//! `simulate`: the target particles of a result folder (e.g. after editing) → guided fluid,
//! optionally around obstacles.

use super::config::ReconstructConfig;
use super::stages::{
    Progress, Stages, domain_info, finish_with_previews, guide_and_write, output_files,
    run_params_json, with_threads,
};
use crate::manifest::{InputInfo, ParticleInfo, RunManifest, frame_path};
use crate::output::OutputDir;
use crate::preview::{self, PreviewFrame, PreviewStyle};
use anyhow::{Context, Result, ensure};
use guiding::{GuidedRun, TargetParticles};
use sfs::Frame;
use sph_core::Obstacle;
use std::path::Path;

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
    /// Run even when the memory estimate exceeds what the machine has available.
    pub allow_large: bool,
    /// Files the obstacles were read from (see [`crate::obstacles::obstacle_files`]), inputs
    /// the output folder may never overlap.
    pub input_files: Vec<std::path::PathBuf>,
}

/// Target particles of the result folder `targets_dir` (from `reconstruct`, `targets` or an
/// edit) → guided fluid in `out`. The targets are shifted by the difference between the new
/// settled level and the recorded `ΔH`, so they sit where they did relative to the water, and
/// those inside obstacles are dropped (the rules of [`guiding::delta_h_shift`],
/// [`guiding::drop_inside_obstacles`] and [`guiding::check_depth_layers`]).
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
    let mut recon = ReconstructConfig::default();
    if let Some(recorded) = source.parameters.get("config") {
        let options: super::ReconstructOptions = serde_json::from_value(recorded.clone())
            .context("run.json has an unreadable config")?;
        recon.apply(&options)?;
    }
    // The targets' spacing, in place of the size the reconstruction was given (a spacing or
    // a detail).
    recon.give_particle_size(Some(source.particles.spacing), None);
    let mut recon = ReconstructConfig {
        threads: config.threads,
        previews: config.previews,
        ..recon
    };
    if let Some(depth) = config.depth {
        // Said here in simulate's own terms: the spacing is the targets', not a flag of this
        // command (validate() names reconstruct's --spacing).
        let d = source.particles.spacing;
        guiding::check_depth_layers(depth, d).map_err(|_| {
            anyhow::anyhow!(
                "--depth {depth} holds fewer than two particle layers at the targets' spacing \
                 {d} m (give at least {} m)",
                2.0 * d
            )
        })?;
        recon.depth = depth;
    }
    recon.allow_large |= config.allow_large;
    recon.validate()?;
    crate::limits::check_threads(config.threads)?;
    let inputs: Vec<&Path> = std::iter::once(targets_dir)
        .chain(config.input_files.iter().map(|p| p.as_path()))
        .collect();
    let dir = OutputDir::create(out, force, &inputs)?;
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
    let (scene, params) = recon.resolve(cols, rows)?;
    // The obstacles' boundary samples with the fluid, before any is sampled (a ball of radius
    // 1000 m at a 2 cm spacing needs about 10¹⁰).
    let estimate = crate::limits::MemoryEstimate {
        fluid_particles: params.estimate_fluid_particles(&scene) as u64,
        boundary_samples: config.obstacles.iter().fold(0u64, |a, o| {
            a.saturating_add(o.surface_sample_count(params.sph.spacing))
        }),
        sfs_pixels: 0,
        held_frame_bytes: 0,
    };
    estimate.check(recon.allow_large)?;
    let mut stages = Stages::new(progress);
    stages.note(&estimate.describe());
    stages.note(&super::reconstruct::work_estimate(&scene, &params, n));
    stages.begin("settle", 1);
    let mut run = GuidedRun::with_obstacles(scene, params, config.obstacles.clone())
        .context("cannot set up the fluid")?;
    // Frame k's targets, checked, moved by `shift` and without those inside an obstacle
    // (guiding::drop_inside_obstacles).
    let frame_targets = |k: usize, shift: f32| -> Result<TargetParticles> {
        let path = frame_path(targets_dir, "targets", k, "ply");
        let mut targets = TargetParticles::read_ply(&path)?;
        crate::limits::check_targets(&targets, &scene, &path.display().to_string())?;
        targets.shift_vertically(shift);
        guiding::drop_inside_obstacles(targets, &config.obstacles)
            .with_context(|| format!("frame {k} ({})", path.display()))
    };
    // The fluid starts in the first frame's shape (see `reconstruct`); its ΔH is the new
    // still level, and every frame's targets move by its difference to the recorded one.
    let recorded = source.particles.delta_h;
    let first = frame_targets(0, guiding::delta_h_shift(run.still_level(), recorded))?;
    let settled = run.settle_into_targets(&first).context("settling failed")?;
    ensure!(
        !run.fluid().is_empty(),
        "no fluid is left after settling: the obstacles fill the domain"
    );
    stages.advance(1);
    let shift = guiding::delta_h_shift(settled.delta_h, recorded);

    stages.begin("guide", n);
    for kind in ["fluid", "surface", "targets"] {
        crate::output::create_subdir(&dir.join(kind), 1)?;
    }
    let mut style: Option<PreviewStyle> = None;
    let lights: Vec<[f32; 3]> = source.light.iter().map(|l| l.direction).collect();
    let mut records = Vec::with_capacity(n);
    for k in 0..n {
        let targets = frame_targets(k, shift)?;
        targets.write_ply(&frame_path(dir, "targets", k, "ply"))?;
        let (record, surface) = guide_and_write(&mut run, targets, dir, k, (cols, rows, dx))?;
        if recon.previews {
            // The source's SfS heights when it has them (an edited scene may not).
            let heights = sfs::npy::read_npy_f32(&frame_path(targets_dir, "heights", k, "npy"))
                .ok()
                .filter(|(r, c, _)| (*r, *c) == (rows, cols))
                .map(|(_, _, h)| h)
                .unwrap_or_else(|| surface.data.clone());
            let style = style.get_or_insert_with(|| PreviewStyle::new(scene, &heights, &lights));
            let blank = Frame::filled(cols, rows, 0.0);
            let preview = PreviewFrame::capture(&blank, &heights, &surface.data, style)?;
            preview::write_preview_frame(&dir.join("preview"), k, &preview)?;
        }
        records.push(record);
        stages.advance(k + 1);
    }
    let timings = finish_with_previews(stages, recon.previews, dir, n, &records, &[])?;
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
            support_radius: Some(params.sph.support_radius),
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
        // A re-simulated chunk is still that part of its video.
        chunk: source.chunk,
    };
    manifest.write(dir)?;
    Ok(manifest)
}
