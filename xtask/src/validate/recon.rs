//! One reconstruction of a ground-truth video through the full `reconstruct` pipeline, and its
//! per-frame comparison with the truth.

use super::metrics::{self, FrameMetrics};
use super::scenes::GroundTruth;
use anyhow::{Context, Result, ensure};
use fluidrec::manifest::{RunManifest, frame_path};
use fluidrec::pipeline::{Method, Progress, ReconstructConfig, reconstruct_frames};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which run of a scene.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Label in the tables (`multilayer`, `nie2019 ΔH=0`, …).
    pub label: String,
    /// File-name stem.
    pub stem: String,
    /// Guiding method.
    pub method: Method,
    /// Hand the pipeline the light the frames were rendered with (else it estimates it).
    pub light_known: bool,
    /// Without `light_known`: hand the pipeline the sun's elevation alone (the azimuth is
    /// estimated at it), as a user who knows the time and place of filming would.
    pub sun_elevation_known: bool,
    /// A light handed to the pipeline in place of the truth's (an estimate's other candidate:
    /// what the run gives once the user takes the flags its ambiguity warning names).
    pub light_given: Option<sfs::Light>,
    /// Particle spacing (None: the pipeline's default for the frame size).
    pub spacing: Option<f32>,
    /// The pipeline's illumination correction (`ReconstructConfig::illumination`; it is
    /// applied only to frames whose fitted illumination varies by more than 10 %).
    pub illumination: bool,
    /// The guided fluid's box for this run (`None`: [`RunOptions::fluid_box`]).
    pub fluid_box: Option<guiding::FluidBox>,
}

/// A finished run with its comparison.
#[derive(Debug, Clone)]
pub struct Recon {
    /// What was run.
    pub spec: RunSpec,
    /// The result folder.
    pub dir: PathBuf,
    /// Its `run.json`.
    pub manifest: RunManifest,
    /// Wall-clock seconds of the whole pipeline call.
    pub wall: f64,
    /// Per frame.
    pub frames: Vec<FrameMetrics>,
}

/// Options of every run of a validation.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Worker threads (all cores when absent).
    pub threads: Option<usize>,
    /// Pressure solver of the guided runs.
    pub solver: fluidrec::pipeline::Solver,
    /// The absorbing layer's far-field time constant (s); `None` = the default.
    pub far_field_time: Option<f32>,
    /// The multilayer targets' step.
    pub layer_step: guiding::LayerStep,
    /// The guided fluid's box.
    pub fluid_box: guiding::FluidBox,
    /// How the targets move within a frame.
    pub target_motion: guiding::TargetMotion,
    /// The viscosity factor α (`None` = the default).
    pub viscosity_factor: Option<f32>,
    /// Guiding iterations per frame (`None` = the default).
    pub iterations_per_frame: Option<usize>,
    /// Longest guided SPH step (s), when not the pipeline's.
    pub max_step: Option<f32>,
    /// The targets' horizontal velocity.
    pub velocity: guiding::VelocitySource,
    /// Remove the plane of the time-mean SfS heights.
    pub remove_static_tilt: bool,
    /// With a camera geometry, undo its parallax (the pipeline's default).
    pub parallax: bool,
    /// Glossy water: the pipeline's `--specular`.
    pub specular: fluidrec::pipeline::Specular,
    /// Give the albedo on camera-like frames too (`GroundTruth::albedo`).
    pub give_albedo: bool,
}

/// Run the pipeline on `gt`'s frames (it sees only the frames, and the light if `light_known`)
/// into `out_root/<scene>_<stem>/`, then compare every frame with the truth.
pub fn reconstruct(
    gt: &GroundTruth,
    spec: &RunSpec,
    out_root: &Path,
    opts: RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<Recon> {
    let dir = out_root.join(format!("{}_{}", gt.name, spec.stem));
    let config = ReconstructConfig {
        fps: Some(gt.fps),
        // With a camera geometry the domain's width follows from it.
        width: if gt.camera.is_some() {
            ReconstructConfig::default().width
        } else {
            gt.width
        },
        camera: gt.camera.clone(),
        parallax: opts.parallax,
        specular: opts.specular,
        depth: gt.depth,
        light: spec
            .light_given
            .or(spec.light_known.then_some(gt.light))
            .map(|l| l.direction()),
        sun_elevation: (!spec.light_known
            && spec.light_given.is_none()
            && spec.sun_elevation_known)
            .then_some(90.0 - gt.light.slant_deg),
        // A camera's frames have no Lambertian albedo to give (ambient, Oren–Nayar, sheen):
        // the pipeline calibrates it, as it does for a user who knows only the sun.
        albedo: (spec.light_known && (!gt.encoded || opts.give_albedo)).then_some(gt.albedo),
        spacing: spec.spacing,
        method: spec.method,
        illumination: spec.illumination,
        previews: false,
        threads: opts.threads,
        solver: opts.solver,
        velocity: opts.velocity,
        remove_static_tilt: opts.remove_static_tilt,
        far_field_time: opts
            .far_field_time
            .unwrap_or(ReconstructConfig::default().far_field_time),
        layer_step: opts.layer_step,
        fluid_box: spec.fluid_box.unwrap_or(opts.fluid_box),
        target_motion: opts.target_motion,
        viscosity_factor: opts
            .viscosity_factor
            .unwrap_or(ReconstructConfig::default().viscosity_factor),
        iterations_per_frame: opts.iterations_per_frame,
        max_step: opts
            .max_step
            .unwrap_or(ReconstructConfig::default().max_step),
        ..ReconstructConfig::default()
    };
    log(&format!(
        "{} / {}: reconstructing {} frames",
        gt.name,
        spec.label,
        gt.frames.len()
    ));
    let started = Instant::now();
    let mut last = Instant::now();
    let mut progress = |p: Progress<'_>| {
        if last.elapsed().as_secs_f64() > 20.0 {
            last = Instant::now();
            eprintln!("    … {p:?}");
        }
    };
    let manifest = if gt.encoded {
        // Camera codes go through files, as a user's frames do: untagged 8-bit PNGs, which
        // the pipeline decodes as sRGB (`--transfer auto`).
        let folder = out_root.join(format!("{}_frames", gt.name));
        if !folder.exists() {
            let partial = out_root.join(format!(".{}_frames.partial", gt.name));
            std::fs::create_dir_all(&partial)?;
            for (k, f) in gt.frames.iter().enumerate() {
                let codes: Vec<u8> = f
                    .data
                    .iter()
                    .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
                    .collect();
                image::GrayImage::from_raw(f.width as u32, f.height as u32, codes)
                    .context("frame size")?
                    .save(partial.join(format!("{k:04}.png")))?;
            }
            std::fs::rename(&partial, &folder)?;
        }
        fluidrec::pipeline::reconstruct(&folder, &config, &dir, true, &mut progress)
    } else {
        reconstruct_frames(
            &format!("{} ({})", gt.name, spec.label),
            gt.frames.clone(),
            &config,
            &dir,
            true,
            &mut progress,
        )
    }
    .with_context(|| format!("reconstruct {} / {}", gt.name, spec.label))?;
    let wall = started.elapsed().as_secs_f64();
    let frames = evaluate(gt, &dir, &manifest)?;
    Ok(Recon {
        spec: spec.clone(),
        dir,
        manifest,
        wall,
        frames,
    })
}

/// Compare every written frame with the truth.
pub fn evaluate(gt: &GroundTruth, dir: &Path, manifest: &RunManifest) -> Result<Vec<FrameMetrics>> {
    let (cols, rows) = gt.size();
    let dx = gt.width / cols as f32;
    let d = manifest.particles.spacing;
    let border = (2.0 * d / dx).ceil() as usize;
    let keep = metrics::interior(cols, rows, border);
    let sigma_hp = 3.0 * d / dx;
    // The surface target layer of the run: ΔH (+ the baseline's offset) + (H − mean H).
    let delta_h = manifest.particles.delta_h + spec_offset(manifest).unwrap_or(0.0);
    let mut out = Vec::with_capacity(gt.heights.len());
    for (k, truth) in gt.heights.iter().enumerate() {
        let read = |kind: &str| -> Result<Vec<f32>> {
            let path = frame_path(dir, kind, k, "npy");
            let (r, c, data) = sfs::npy::read_npy_f32(&path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            ensure!(
                (r, c) == (rows, cols),
                "{} is {r}×{c}, the frames are {rows}×{cols}",
                path.display()
            );
            Ok(data)
        };
        let sfs = read("heights")?;
        let surf = read("surface")?;
        let z = &truth.data;
        let (_, wave_std) = metrics::mean_std(z);
        let sfs_error = metrics::depth_error(z, &sfs, |_| true);
        let surf_error = metrics::depth_error(z, &surf, &keep);
        let interior = (0..z.len()).filter(|&i| keep(i)).count();
        let (sfs_mean, _) = metrics::mean_std(&sfs);
        let target: Vec<f32> = sfs.iter().map(|h| delta_h + h - sfs_mean).collect();
        let holes = metrics::holes(&surf, &target, d, &keep);
        let fluid_path = frame_path(dir, "fluid", k, "ply");
        let fluid = sph_core::ply::read_ply(&fluid_path)
            .with_context(|| format!("cannot read {}", fluid_path.display()))?;
        let surface_grid = guiding::Grid2::new(cols, rows, dx, surf.clone())?;
        let voids = guiding::interior_voids(&fluid.positions, &surface_grid, d, &keep)
            .with_context(|| format!("interior voids of {}", fluid_path.display()))?;
        let (detail_gain, hp_energy) = metrics::detail(z, &surf, cols, rows, sigma_hp, &keep);
        let rec = manifest.frames.get(k);
        out.push(
            FrameMetrics {
                frame: k,
                wave_std,
                sfs_raw: sfs_error.raw,
                sfs_shape: sfs_error.shape,
                holes,
                interior_voids: voids.fraction() as f32,
                detail_gain,
                hp_energy,
                particles: rec.map_or(0, |r| r.fluid_particles),
                simulate_seconds: rec.map_or(0.0, |r| r.simulate_seconds),
                steps: rec.map_or(0, |r| r.steps),
                tracking_correlation: tracked(rec.and_then(|r| r.tracking_correlation)),
                tracking_amplitude_ratio: tracked(rec.and_then(|r| r.tracking_amplitude_ratio)),
                tracking_error: tracked(rec.and_then(|r| r.tracking_error)),
                ..FrameMetrics::default()
            }
            .with_surface(&surf_error, interior),
        );
    }
    Ok(out)
}

fn tracked(v: Option<f64>) -> f32 {
    v.map_or(f32::NAN, |v| v as f32)
}

/// The SfS heights and fluid surface of frame `k` of a finished run.
pub fn read_frame(dir: &Path, k: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    let h = sfs::npy::read_npy_f32(&frame_path(dir, "heights", k, "npy"))?.2;
    let s = sfs::npy::read_npy_f32(&frame_path(dir, "surface", k, "npy"))?.2;
    Ok((h, s))
}

/// The baseline's ΔH offset, from the configuration recorded in `run.json`.
fn spec_offset(manifest: &RunManifest) -> Option<f32> {
    let method = manifest.parameters.get("config")?.get("method")?;
    let nie = method.get("nie2019")?;
    nie.get("delta_h")?.as_f64().map(|v| v as f32)
}
