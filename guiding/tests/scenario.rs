use guiding::{
    Grid2, GuidedRun, GuidingParams, RunParams, Scene, StepSchedule, SurfaceFrame,
    vertical_velocity,
};
use sph_core::{DfsphParams, PressureSolver, Real};

/// The release-size scenarios: in release builds, and in any build with
/// `FLUIDREC_RELEASE_SIZES` set (CI runs them so in the dev profile, where this crate is
/// optimised like a release build).
fn release() -> bool {
    !cfg!(debug_assertions) || std::env::var_os("FLUIDREC_RELEASE_SIZES").is_some()
}

/// The first frame whose surface the wave scenario measures.
const MEASURED_FROM: usize = 10;

/// A travelling sine wave plus a gentle cross wave, sampled on the frame's pixel grid.
struct Wave {
    depth: Real,
    amplitude: Real,
    k: Real,
    speed: Real,
}

impl Wave {
    fn height(&self, cols: usize, rows: usize, dx: Real, t: Real) -> Grid2 {
        Grid2::from_fn(cols, rows, dx, |x, y| {
            self.depth
                + self.amplitude
                    * ((self.k * (x - self.speed * t)).sin() + 0.3 * (0.7 * self.k * y + 1.0).sin())
        })
    }

    fn frame(&self, cols: usize, rows: usize, dx: Real, t: Real, fps: Real) -> SurfaceFrame {
        let dt = 1.0 / fps;
        let (prev, cur, next) = (
            self.height(cols, rows, dx, t - dt),
            self.height(cols, rows, dx, t),
            self.height(cols, rows, dx, t + dt),
        );
        let u = Grid2::constant(cols, rows, dx, self.speed);
        let v = Grid2::constant(cols, rows, dx, 0.0);
        let w = vertical_velocity(&prev, &cur, &next, &u, &v, dt, dt).unwrap();
        SurfaceFrame {
            height: cur,
            u,
            v,
            w,
        }
    }
}

struct Outcome {
    /// RMSE of the surface anomaly (mean removed) against the target anomaly, over σ.
    shape_rmse_over_std: Real,
    /// Mean fluid surface minus mean target layer height (m).
    offset: Real,
    /// Samples whose surface is more than a spacing below the target (or without fluid).
    holes: usize,
    samples: usize,
    /// Mean compression max(ρ/ρ₀ − 1, 0) of the fluid particles after the last frame (the
    /// incompressible-SPH literature's density error; a free surface's particles have a
    /// kernel deficit, not a compression).
    density_error: f64,
    /// Mean |ρ/ρ₀ − 1| (deficit at the free surface included), for comparison.
    density_deviation: f64,
    /// SPH steps per guided frame.
    steps_per_frame: f64,
}

/// Guide for `seconds` and measure the surface of the frames from the tenth on against the
/// target layer.
/// The mean of `f(ρ/ρ₀ − 1)` over the fluid particles.
fn mean_over_fluid(run: &GuidedRun, f: impl Fn(f64) -> f64) -> f64 {
    let (rho0, rho) = (run.params().sph.rest_density as f64, &run.fluid().densities);
    rho.iter().map(|&r| f(r as f64 / rho0 - 1.0)).sum::<f64>() / rho.len() as f64
}

fn run(
    params: GuidingParams,
    seconds: Real,
    solver: PressureSolver,
    schedule: StepSchedule,
) -> Outcome {
    let spacing = 0.02;
    let (w, h) = if release() { (0.8, 0.48) } else { (0.48, 0.32) };
    let scene = Scene {
        width: w,
        height: h,
        depth: 0.1,
    };
    let wave = Wave {
        depth: scene.depth,
        amplitude: 0.02,
        k: 2.0 * std::f32::consts::PI / 0.32,
        speed: 0.16,
    };
    let dx = 0.01;
    let (cols, rows) = ((w / dx).round() as usize, (h / dx).round() as usize);
    let mut rp = RunParams::for_scene(&scene, spacing);
    rp.guiding = params;
    rp.sph.pressure_solver = solver;
    rp.schedule = schedule;
    let mut run = GuidedRun::new(scene, rp).unwrap();
    // As the pipeline starts: in the first frame's shape (the baseline settles flat).
    let settled = run
        .settle_into(&wave.frame(cols, rows, dx, 0.0, rp.fps))
        .unwrap();
    let frames = (seconds * rp.fps).round() as usize;
    let border = (2.0 * spacing / dx) as usize;
    let (mut sq, mut var, mut offset_sum, mut holes, mut samples, mut frames_measured) =
        (0.0f64, 0.0f64, 0.0f64, 0, 0, 0);
    let mut steps = 0;
    for f in 0..frames {
        let t = f as Real / rp.fps;
        let frame = wave.frame(cols, rows, dx, t, rp.fps);
        let targets = run.targets(&frame).unwrap();
        steps += run.advance_frame(&targets).unwrap().steps;
        if f >= MEASURED_FROM {
            let surf = run.surface_map(cols, rows, dx);
            let mean_h = frame.height.mean();
            let delta_h = run.delta_h().unwrap();
            let mut pairs = Vec::new();
            for r in border..rows - border {
                for c in border..cols - border {
                    let target = delta_h + frame.height.get(c, r) - mean_h;
                    let z = surf.get(c, r);
                    samples += 1;
                    if !z.is_finite() || z < target - spacing {
                        holes += 1;
                    }
                    if z.is_finite() {
                        pairs.push((z, target));
                    }
                }
            }
            let mz = pairs.iter().map(|p| p.0 as f64).sum::<f64>() / pairs.len() as f64;
            let mt = pairs.iter().map(|p| p.1 as f64).sum::<f64>() / pairs.len() as f64;
            for (z, t) in &pairs {
                sq += ((*z as f64 - mz) - (*t as f64 - mt)).powi(2);
                var += (*t as f64 - mt).powi(2);
            }
            offset_sum += mz - mt;
            frames_measured += 1;
        }
    }
    let out = Outcome {
        shape_rmse_over_std: (sq / var).sqrt() as Real,
        offset: (offset_sum / frames_measured as f64) as Real,
        holes,
        samples,
        density_error: mean_over_fluid(&run, |e| e.max(0.0)),
        density_deviation: mean_over_fluid(&run, f64::abs),
        steps_per_frame: steps as f64 / frames as f64,
    };
    eprintln!(
        "{:?}, {}, {schedule:?} ({:.1} steps per frame): ΔH {:.4}, {} particles; shape RMSE / σ = {:.3}, level offset {:.4} m, holes {} of {}, mean compression {:.2} %, mean |ρ/ρ₀ − 1| {:.2} %",
        params.model,
        solver_name(solver),
        out.steps_per_frame,
        settled.delta_h,
        run.fluid().len(),
        out.shape_rmse_over_std,
        out.offset,
        out.holes,
        out.samples,
        100.0 * out.density_error,
        100.0 * out.density_deviation
    );
    out
}

fn solver_name(solver: PressureSolver) -> &'static str {
    match solver {
        PressureSolver::Wcsph => "WCSPH",
        _ => "DFSPH",
    }
}

#[test]
fn multilayer_follows_a_travelling_wave_with_fewer_holes_than_the_baseline() {
    // The paper's solver with the paper's schedule.
    follows_a_travelling_wave(PressureSolver::Wcsph, StepSchedule::PAPER);
}

/// The pipeline's default solver and schedule.
#[test]
fn multilayer_follows_a_travelling_wave_with_dfsph() {
    follows_a_travelling_wave(
        PressureSolver::Dfsph(DfsphParams::default()),
        StepSchedule::default(),
    );
}

/// Guiding in physical time: the forces are accelerations, so the paper's 20 iterations per
/// frame and the adaptive steps pull the fluid alike; the adaptive run takes a fifth of the
/// steps (the flow's CFL step at these speeds is longer than the 0.01 s cap).
#[test]
fn the_adaptive_steps_follow_the_wave_as_the_papers_schedule_does_in_a_fifth_of_the_steps() {
    let dfsph = PressureSolver::Dfsph(DfsphParams::default());
    let paper = run(GuidingParams::default(), 1.2, dfsph, StepSchedule::PAPER);
    let adaptive = run(
        GuidingParams::default(),
        1.2,
        dfsph,
        StepSchedule::default(),
    );
    assert!(paper.steps_per_frame >= 20.0, "{}", paper.steps_per_frame);
    assert!(
        adaptive.steps_per_frame <= 0.25 * paper.steps_per_frame,
        "{} against {}",
        adaptive.steps_per_frame,
        paper.steps_per_frame
    );
    // The same surface within what chaotic reorderings move it (not an equality of two runs).
    assert!(
        adaptive.shape_rmse_over_std <= paper.shape_rmse_over_std + 0.05,
        "{} against {}",
        adaptive.shape_rmse_over_std,
        paper.shape_rmse_over_std
    );
    assert!(adaptive.offset.abs() < 0.02 && adaptive.density_error < 0.01);
    assert!(adaptive.holes <= paper.holes + paper.samples / 100);
}

fn follows_a_travelling_wave(solver: PressureSolver, schedule: StepSchedule) {
    // The shaped start leaves no warm-up to wait out: frames 10–29 are measured. (The last
    // five alone were a chaotic single sample: changing only the summation order of the
    // coverage factors moved their RMSE / σ between 0.15 and 0.30.)
    let seconds = 1.2;
    let spacing = 0.02;
    let ours = run(GuidingParams::default(), seconds, solver, schedule);
    let nie = run(GuidingParams::nie2019(0.0), seconds, solver, schedule);
    assert!(
        ours.shape_rmse_over_std <= 0.35,
        "multilayer surface RMSE / σ = {}",
        ours.shape_rmse_over_std
    );
    eprintln!(
        "{}: mean compression: multilayer {:.2} %, Nie 2019 {:.2} %",
        solver_name(solver),
        100.0 * ours.density_error,
        100.0 * nie.density_error
    );
    // The guided fluid stays weakly compressed: under 1 % as a settled tank is. (The 3.7 %
    // reported earlier was the mean |ρ/ρ₀ − 1|, the free surface's kernel deficit included.)
    assert!(
        ours.density_error < 0.01,
        "mean compression {} %",
        100.0 * ours.density_error
    );
    // The surface sits about half a spacing above the target layer (α_g), never a spacing.
    assert!(ours.offset.abs() < spacing, "level offset {}", ours.offset);
    assert!(
        ours.holes < nie.holes
            || (ours.holes == 0
                && nie.holes == 0
                && ours.shape_rmse_over_std < nie.shape_rmse_over_std),
        "holes: multilayer {} vs Nie 2019 {}",
        ours.holes,
        nie.holes
    );
}

/// What happened to a ball of tagged particles dropped into a guided current.
struct BallDrop {
    dropped: usize,
    /// Tagged particles alive at the end.
    alive: usize,
    /// Mean downstream (x) displacement of the living tagged particles (m).
    mean_dx: Real,
    /// Mean horizontal displacement of the living tagged particles (m).
    mean_displacement: Real,
}

/// Paper Fig. 11: after settling, drop a ball of tagged particles into water guided by a
/// current along +x (with a small travelling wave on it) and follow it for `seconds`.
fn ball_drop(params: GuidingParams, seconds: Real) -> BallDrop {
    let d = 0.02;
    let scene = Scene {
        width: if release() { 0.6 } else { 0.4 },
        height: 0.24,
        depth: 0.1,
    };
    let current = 0.3;
    let mut rp = RunParams::for_scene(&scene, d);
    rp.guiding = params;
    let wave = Wave {
        depth: scene.depth,
        amplitude: 0.25 * d,
        k: std::f32::consts::TAU / 0.2,
        speed: current,
    };
    let dx = 0.01;
    let (cols, rows) = (
        (scene.width / dx).round() as usize,
        (scene.height / dx).round() as usize,
    );
    let mut run = GuidedRun::new(scene, rp).unwrap();
    let first = wave.frame(cols, rows, dx, 0.0, 25.0);
    let level = run.settle_into(&first).unwrap().delta_h - 0.5 * d;
    let centre = sph_core::Vec3::new(0.5 * scene.width, 0.5 * scene.height, level + 2.5 * d);
    let mut start = std::collections::HashMap::new();
    for i in -1i32..=1 {
        for j in -1i32..=1 {
            for k in -1i32..=1 {
                let p = centre + sph_core::Vec3::new(i as Real, j as Real, k as Real) * d;
                let id = run
                    .simulation_mut()
                    .add_particle(p, sph_core::Vec3::zeros())
                    .unwrap();
                start.insert(id, p);
            }
        }
    }
    let frames = (seconds * 25.0).round() as usize;
    for f in 0..frames {
        let frame = wave.frame(cols, rows, dx, f as Real / 25.0, 25.0);
        let targets = run.targets(&frame).unwrap();
        run.advance_frame(&targets).unwrap();
    }
    let fluid = run.fluid();
    let (mut alive, mut sx, mut sd) = (0usize, 0.0f32, 0.0f32);
    for (id, p) in fluid.ids.iter().zip(&fluid.positions) {
        if let Some(s) = start.get(id) {
            alive += 1;
            sx += p.x - s.x;
            sd += (p.x - s.x).hypot(p.y - s.y);
        }
    }
    let n = alive.max(1) as Real;
    BallDrop {
        dropped: start.len(),
        alive,
        mean_dx: sx / n,
        mean_displacement: sd / n,
    }
}

#[test]
fn a_dropped_ball_is_carried_away_by_the_multilayer_model_and_stays_in_the_baseline() {
    let seconds = if release() { 3.0 } else { 2.0 };
    let ours = ball_drop(GuidingParams::default(), seconds);
    let nie = ball_drop(GuidingParams::nie2019(0.0), seconds);
    eprintln!(
        "ball drop after {seconds} s: multilayer {} of {} left, mean dx {:.3} m, |d| {:.3} m; \
         Nie 2019 {} of {} left, mean dx {:.3} m, |d| {:.3} m",
        ours.alive,
        ours.dropped,
        ours.mean_dx,
        ours.mean_displacement,
        nie.alive,
        nie.dropped,
        nie.mean_dx,
        nie.mean_displacement
    );
    // Carried downstream by the guided current, and leaving through extinction.
    assert!(ours.alive < ours.dropped, "no tagged particle left the box");
    assert!(
        ours.alive == 0 || ours.mean_dx > 0.1,
        "tagged particles moved only {} m downstream",
        ours.mean_dx
    );
    // The baseline guides vertically in a closed box: the ball stays and barely moves.
    assert_eq!(nie.alive, nie.dropped);
    assert!(
        nie.mean_displacement < 0.5 * ours.mean_dx.max(0.1),
        "baseline ball moved {} m",
        nie.mean_displacement
    );
}
