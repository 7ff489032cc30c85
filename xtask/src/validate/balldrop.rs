//! The ball-drop experiment of the paper's Fig. 11, as numbers.
//!
//! After settling, a ball of tagged fluid particles is dropped into the water; then the run
//! is guided by the targets of flowing water (a uniform current along +x with a travelling
//! wave on it). The multilayer model guides the horizontal flow and its open box lets water in
//! and out (generation and extinction), so the ball should be carried downstream and leave;
//! the single-layer baseline (Nie et al. 2019) guides only vertically in a closed box, so the
//! ball should stay, its particles moving little. Reported per frame: tagged particles left,
//! their mean horizontal displacement from where they were dropped, their mean height.

use anyhow::Result;
use guiding::{Grid2, GuidedRun, GuidingParams, RunParams, Scene, SurfaceFrame, vertical_velocity};
use sph_core::{Real, Vec3};
use std::collections::HashMap;
use std::time::Instant;

/// Options of the experiment.
#[derive(Debug, Clone, Copy)]
pub struct BallDropOptions {
    /// Frame footprint (m).
    pub width: f32,
    /// Frame footprint (m).
    pub height: f32,
    /// Still depth (m).
    pub depth: f32,
    /// Particle spacing (m).
    pub spacing: f32,
    /// Guided frames after the drop.
    pub frames: usize,
    /// Current along +x (m/s).
    pub current: f32,
    /// Ball radius (m).
    pub radius: f32,
    /// The validation's run options: the solver, and the far-field time and iterations per
    /// frame when given (its layer step and viscosity factor are not applied here).
    pub run: super::recon::RunOptions,
}

/// One frame of the experiment.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct BallSample {
    /// Frame index.
    pub frame: usize,
    /// Time since the drop (s).
    pub time: f32,
    /// Tagged particles still alive.
    pub tagged: usize,
    /// Mean horizontal displacement of the living tagged particles from their drop position (m).
    pub mean_displacement: f32,
    /// Mean x displacement (downstream) (m).
    pub mean_dx: f32,
    /// Mean height of the living tagged particles (m).
    pub mean_z: f32,
    /// All fluid particles.
    pub particles: usize,
}

/// The whole run of one model.
#[derive(Debug, Clone)]
pub struct BallDropRun {
    /// Label.
    pub model: String,
    /// Tagged particles dropped.
    pub dropped: usize,
    /// Per frame.
    pub samples: Vec<BallSample>,
    /// Wall-clock seconds (settling included).
    pub seconds: f64,
}

/// Run the experiment for one model.
pub fn run(o: &BallDropOptions, model: &str, guiding: GuidingParams) -> Result<BallDropRun> {
    let started = Instant::now();
    let scene = Scene {
        width: o.width,
        height: o.height,
        depth: o.depth,
    };
    let mut params = RunParams::for_scene(&scene, o.spacing);
    params.guiding = guiding;
    params.sph.pressure_solver = o.run.solver.pressure_solver();
    if let Some(max_step) = o.run.max_step {
        params.schedule = guiding::StepSchedule::Adaptive { max_step };
    }
    if let Some(iterations_per_frame) = o.run.iterations_per_frame {
        params.schedule = guiding::StepSchedule::Fixed {
            iterations_per_frame,
        };
    }
    if let Some(t) = o.run.far_field_time {
        params.far_field_time = t;
    }
    let mut run = GuidedRun::new(scene, params)?;
    let settled = run.settle()?;
    let d = o.spacing;
    // The ball: lattice sites within `radius` of its centre, 1.5 radii above the surface.
    let level = settled.delta_h - 0.5 * d;
    let centre = Vec3::new(0.5 * o.width, 0.5 * o.height, level + 1.5 * o.radius + d);
    let n = (o.radius / d).ceil() as i32;
    let mut start: HashMap<u32, Vec3> = HashMap::new();
    for i in -n..=n {
        for j in -n..=n {
            for k in -n..=n {
                let off = Vec3::new(i as Real, j as Real, k as Real) * d;
                if off.norm() <= o.radius {
                    let id = run
                        .simulation_mut()
                        .add_particle(centre + off, Vec3::zeros())?;
                    start.insert(id, centre + off);
                }
            }
        }
    }
    let dropped = start.len();
    let dx = 0.5 * d;
    let (cols, rows) = (
        (o.width / dx).round() as usize,
        (o.height / dx).round() as usize,
    );
    let fps = params.fps;
    let amp = 0.25 * d;
    let k = std::f32::consts::TAU / (0.5 * o.width);
    let c = o.current + 0.1;
    let height = |t: Real| {
        Grid2::from_fn(cols, rows, dx, |x, _| {
            o.depth + amp * (k * (x - c * t)).sin()
        })
    };
    let mut samples = Vec::with_capacity(o.frames);
    // `--velocity auto` decides on the pipeline's first window of frames, as the pipeline
    // does; the transform of `mass-conserving` is planned once.
    let first: Vec<Grid2> = (0..fluidrec::pipeline::WINDOW)
        .map(|f| height(f as Real / fps))
        .collect();
    let (source, misfit) = guiding::choose_velocity_source(
        o.run.velocity,
        &first.iter().collect::<Vec<_>>(),
        1.0 / fps,
        o.depth,
    )?;
    if let Some(m) = misfit {
        eprintln!("ball drop, velocity auto: {source:?} (dispersion misfit {m:.3})");
    }
    let wave = match source {
        guiding::VelocitySource::MassConserving => {
            Some(guiding::WaveVelocity::new(cols, rows, dx, o.depth)?)
        }
        _ => None,
    };
    for f in 0..o.frames {
        let t = f as Real / fps;
        let dt = 1.0 / fps;
        let (p, cur, nx) = (height(t - dt), height(t), height(t + dt));
        let (u, v) = match &wave {
            None => (
                Grid2::constant(cols, rows, dx, o.current),
                Grid2::constant(cols, rows, dx, 0.0),
            ),
            Some(wave) => wave.surface_velocity(&guiding::height_rate(&p, &cur, &nx, dt, dt)?)?,
        };
        let w = vertical_velocity(&p, &cur, &nx, &u, &v, dt, dt)?;
        let frame = SurfaceFrame {
            height: cur,
            u,
            v,
            w,
        };
        let targets = run.targets(&frame)?;
        let report = run.advance_frame(&targets)?;
        let fluid = run.fluid();
        let (mut alive, mut disp, mut ddx, mut z) = (0usize, 0.0f64, 0.0f64, 0.0f64);
        for (id, pos) in fluid.ids.iter().zip(&fluid.positions) {
            if let Some(s) = start.get(id) {
                alive += 1;
                disp += ((pos.x - s.x).hypot(pos.y - s.y)) as f64;
                ddx += (pos.x - s.x) as f64;
                z += pos.z as f64;
            }
        }
        let mean = |s: f64| {
            if alive == 0 {
                f32::NAN
            } else {
                (s / alive as f64) as f32
            }
        };
        samples.push(BallSample {
            frame: f,
            time: (f + 1) as f32 / fps,
            tagged: alive,
            mean_displacement: mean(disp),
            mean_dx: mean(ddx),
            mean_z: mean(z),
            particles: report.particles,
        });
    }
    Ok(BallDropRun {
        model: model.into(),
        dropped,
        samples,
        seconds: started.elapsed().as_secs_f64(),
    })
}
