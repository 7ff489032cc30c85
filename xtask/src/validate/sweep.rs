//! The open defaults of the guiding model, measured: which layers `F_X` sums over
//! ([`guiding::FxLayers`]), the eq. 11 amendment threshold, and the extinction distance.
//!
//! The pipeline's configuration does not expose these, so each variant drives the guiding
//! crate directly, on the same inputs the pipeline gives it: the SfS heights a pipeline run
//! wrote (`heights/NNNN.npy`) and the Horn–Schunck flow of the frames (low-passed as the
//! pipeline does), converted to domain velocity, with `w` from
//! [`guiding::vertical_velocity`]. Everything else is [`RunParams::for_scene`].

use super::metrics::{self, FrameMetrics};
use super::scenes::GroundTruth;
use anyhow::{Context, Result};
use guiding::{FxLayers, Grid2, GuidedRun, RunParams, Scene, SurfaceFrame};
use optflow::{HornSchunckParams, Image};
use std::path::Path;
use std::time::Instant;

/// One variant of the guiding parameters.
#[derive(Debug, Clone, Copy)]
pub struct Variant {
    /// Label.
    pub label: &'static str,
    /// F_X layers.
    pub fx_layers: FxLayers,
    /// Amendment threshold (m/s).
    pub amend_threshold: f32,
    /// Extinction distance (spacings).
    pub extinction_distance: f32,
}

/// The variants compared: the current defaults first, then one change at a time.
pub fn variants() -> Vec<Variant> {
    let base = Variant {
        label: "defaults (F_X surface, amend 0.005 m/s, extinction 6 d)",
        fx_layers: FxLayers::Surface,
        amend_threshold: 0.005,
        extinction_distance: 6.0,
    };
    vec![
        base,
        Variant {
            label: "F_X over all layers",
            fx_layers: FxLayers::All,
            ..base
        },
        Variant {
            label: "amendment off (threshold 0)",
            amend_threshold: 0.0,
            ..base
        },
        Variant {
            label: "amend threshold 0.02 m/s",
            amend_threshold: 0.02,
            ..base
        },
        Variant {
            label: "extinction 4 d",
            extinction_distance: 4.0,
            ..base
        },
        Variant {
            label: "extinction 10 d",
            extinction_distance: 10.0,
            ..base
        },
    ]
}

/// A variant's outcome.
#[derive(Debug, Clone)]
pub struct SweepRun {
    /// What was run.
    pub variant: Variant,
    /// Per frame.
    pub frames: Vec<FrameMetrics>,
    /// Wall-clock seconds, settling included.
    pub seconds: f64,
    /// Still pixels the amendment replaced, mean per frame.
    pub amended: f32,
}

/// The guiding inputs of every frame, from a pipeline run's heights and the frames' flow.
pub fn surface_frames(gt: &GroundTruth, run_dir: &Path) -> Result<Vec<SurfaceFrame>> {
    let (cols, rows) = gt.size();
    let dx = gt.width / cols as f32;
    let n = gt.frames.len();
    let mut heights = Vec::with_capacity(n);
    for k in 0..n {
        let path = fluidrec::manifest::frame_path(run_dir, "heights", k, "npy");
        let (_, _, data) = sfs::npy::read_npy_f32(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        heights.push(Grid2::new(cols, rows, dx, data)?);
    }
    let pre = sfs::preprocess::PreprocessParams {
        illumination: sfs::preprocess::IlluminationCorrection::None,
        lowpass_sigma_px: 1.5,
        ..Default::default()
    };
    let images: Vec<Image> = gt
        .frames
        .iter()
        .map(|f| {
            let p = sfs::preprocess::preprocess(f, &pre);
            Image::new(p.width, p.height, p.data)
        })
        .collect::<Result<_, _>>()?;
    let flows = optflow::flow_sequence(&images, &HornSchunckParams::for_size(cols, rows))?;
    let velocities = flows
        .iter()
        .map(|f| {
            let vel = f.to_domain_velocity(gt.width, gt.fps)?;
            Ok(Grid2::velocity_pair(cols, rows, dx, vel.vx, vel.vy)?)
        })
        .collect::<Result<Vec<_>>>()?;
    // The sweep varies one parameter at a time on the paper's velocity, the flow.
    Ok(guiding::surface_frames(
        &heights,
        &velocities,
        1.0 / gt.fps,
        guiding::VelocitySource::Flow,
        gt.depth,
    )?)
}

/// Guide `frames` with one variant and compare with the truth.
pub fn run(
    gt: &GroundTruth,
    frames: &[SurfaceFrame],
    spacing: f32,
    variant: Variant,
) -> Result<SweepRun> {
    let started = Instant::now();
    let (cols, rows) = gt.size();
    let scene = Scene::of_frames(gt.width, gt.depth, cols, rows);
    let dx = gt.width / cols as f32;
    let mut params = RunParams::for_scene(&scene, spacing);
    params.fps = gt.fps;
    params.guiding.fx_layers = variant.fx_layers;
    params.guiding.amend_threshold = variant.amend_threshold;
    params.extinction_distance = variant.extinction_distance;
    let mut run = GuidedRun::new(scene, params)?;
    let settled = run.settle()?;
    let border = (2.0 * spacing / dx).ceil() as usize;
    let keep = metrics::interior(cols, rows, border);
    let mut out = Vec::with_capacity(frames.len());
    let mut amended = 0usize;
    for (k, f) in frames.iter().enumerate() {
        let (mut u, mut v) = (f.u.clone(), f.v.clone());
        amended += guiding::amend_velocities(&mut u, &mut v, variant.amend_threshold);
        let targets = run.targets(f)?;
        let t0 = Instant::now();
        let report = run.advance_frame(&targets)?;
        let sim = t0.elapsed().as_secs_f64();
        let surf = run.surface_map(cols, rows, dx).data;
        let z = &gt.heights[k].data;
        let (_, wave_std) = metrics::mean_std(z);
        let surf_error = metrics::depth_error(z, &surf, &keep);
        let interior = (0..z.len()).filter(|&i| keep(i)).count();
        let hmean = f.height.mean();
        let target: Vec<f32> = f
            .height
            .data
            .iter()
            .map(|h| settled.delta_h + h - hmean)
            .collect();
        let (detail_gain, hp_energy) =
            metrics::detail(z, &surf, cols, rows, 3.0 * spacing / dx, &keep);
        out.push(
            FrameMetrics {
                frame: k,
                wave_std,
                holes: metrics::holes(&surf, &target, spacing, &keep),
                detail_gain,
                hp_energy,
                particles: report.particles,
                simulate_seconds: sim,
                ..FrameMetrics::default()
            }
            .with_surface(&surf_error, interior),
        );
    }
    Ok(SweepRun {
        variant,
        amended: amended as f32 / frames.len().max(1) as f32,
        frames: out,
        seconds: started.elapsed().as_secs_f64(),
    })
}
