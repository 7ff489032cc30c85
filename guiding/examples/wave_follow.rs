//! Diagnostic: guide a fluid with an analytic travelling wave and print, every 5 frames, the
//! surface RMSE against the target layer, its correlation and amplitude ratio.
//! `cargo run --release -p guiding --example wave_follow` (env: WA, WV, ALL, NIE=ΔH, EP, GW, EX, SPEED, FLAT=1 for the flat settle,
//! C = speed of sound, VISC = viscosity factor α of μ = ρ₀ α c d / 10, FAR = far_field_time,
//! START = start_time, SOLVER=dfsph, FRAMES = number of guided frames, default 50).
use guiding::*;
use sph_core::Real;
fn main() {
    let spacing = 0.02;
    let (w, h) = (0.48, 0.32);
    let scene = Scene {
        width: w,
        height: h,
        depth: 0.1,
    };
    let amp = 0.02;
    let k = 2.0 * std::f32::consts::PI / 0.32;
    let speed: f32 = std::env::var("SPEED")
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.16);
    let dx = 0.01;
    let (cols, rows) = ((w / dx).round() as usize, (h / dx).round() as usize);
    let mut rp = RunParams::for_scene(&scene, spacing);
    if let Ok(v) = std::env::var("WA") {
        rp.guiding.position_weight = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("WV") {
        rp.guiding.velocity_weight = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("EP") {
        rp.emitter_period = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("GW") {
        rp.generator_width = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("EX") {
        rp.extinction_distance = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("GAIN") {
        rp.level_gain = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("SPONGE") {
        rp.sponge_rate = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("SGAIN") {
        rp.settle_level_gain = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("C") {
        rp.sph.speed_of_sound = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("VISC") {
        rp.sph.try_set_viscosity_factor(v.parse().unwrap()).unwrap();
    }
    if let Ok(v) = std::env::var("FAR") {
        rp.far_field_time = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("START") {
        rp.start_time = v.parse().unwrap();
    }
    if std::env::var("SOLVER").as_deref() == Ok("dfsph") {
        rp.sph.pressure_solver = sph_core::PressureSolver::Dfsph(Default::default());
    }
    if std::env::var_os("ALL").is_some() {
        rp.guiding.fx_layers = FxLayers::All;
    }
    if let Ok(v) = std::env::var("NIE") {
        rp.guiding = GuidingParams::nie2019(v.parse().unwrap());
    }
    let height = |t: Real| {
        Grid2::from_fn(cols, rows, dx, |x, _y| {
            scene.depth + amp * (k * (x - speed * t)).sin()
        })
    };
    let frame_at = |f: usize| {
        let t = f as Real / 25.0;
        let dt = 0.04;
        let (p, c, n) = (height(t - dt), height(t), height(t + dt));
        let u = Grid2::constant(cols, rows, dx, speed);
        let v = Grid2::constant(cols, rows, dx, 0.0);
        let wv = vertical_velocity(&p, &c, &n, &u, &v, dt, dt).unwrap();
        SurfaceFrame {
            height: c,
            u,
            v,
            w: wv,
        }
    };
    let mut run = GuidedRun::new(scene, rp).unwrap();
    let started = std::time::Instant::now();
    let s = if std::env::var_os("FLAT").is_some() {
        run.settle().unwrap()
    } else {
        run.settle_into(&frame_at(0)).unwrap()
    };
    println!(
        "settle {:?} wall {:.1} s",
        s,
        started.elapsed().as_secs_f64()
    );
    let started = std::time::Instant::now();
    let mut total_steps = 0;
    let (mut density_iterations, mut divergence_iterations, mut rebuilds) = (0, 0, 0);
    let frames: usize = std::env::var("FRAMES")
        .map(|s| s.parse().unwrap())
        .unwrap_or(50);
    for f in 0..frames {
        let frame = frame_at(f);
        let c = frame.height.clone();
        let targets = run.targets(&frame).unwrap();
        let rep = run.advance_frame(&targets).unwrap();
        total_steps += rep.steps;
        density_iterations += rep.density_iterations;
        divergence_iterations += rep.divergence_iterations;
        rebuilds += rep.neighbour_rebuilds;
        let tr = run
            .tracking(&run.surface_map(cols, rows, dx), &targets)
            .unwrap();
        if f < 6 || f % 5 == 4 {
            println!(
                "frame {f} tracking corr {:.3} amp {:.3} err {:.3}",
                tr.correlation, tr.amplitude_ratio, tr.error
            );
        }
        if f % 5 == 4 {
            let surf = run.surface_map(cols, rows, dx);
            let m = c.mean();
            let sm = surf.mean();
            let (mut sq, mut var, mut cov, mut vs) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            for r in 4..rows - 4 {
                for cc in 4..cols - 4 {
                    let ta = (c.get(cc, r) - m) as f64;
                    let z = surf.get(cc, r);
                    if !z.is_finite() {
                        continue;
                    }
                    let sa = (z - sm) as f64;
                    let target = run.delta_h().unwrap() + c.get(cc, r) - m;
                    sq += ((z - target) as f64).powi(2);
                    var += ta * ta;
                    cov += ta * sa;
                    vs += sa * sa;
                }
            }
            let vel: f32 =
                run.fluid().velocities.iter().map(|v| v.x).sum::<f32>() / run.fluid().len() as f32;
            println!(
                "f {f} n {} steps {} born {} died {} surf mean {sm:.4} target mean {:.4} rmse/σ {:.3} corr {:.3} amp ratio {:.3} mean vx {vel:.3}",
                rep.particles,
                rep.steps,
                rep.born,
                rep.died,
                run.delta_h().unwrap(),
                (sq / var).sqrt(),
                cov / (var * vs).sqrt(),
                (vs / var).sqrt()
            );
        }
    }
    println!(
        "guided {frames} frames: {total_steps} steps ({:.1}/frame, {rebuilds} rebuilt the neighbour lists), {:.1} s wall; DFSPH iterations per step: density {:.2}, divergence {:.2}",
        total_steps as f64 / frames as f64,
        started.elapsed().as_secs_f64(),
        density_iterations as f64 / total_steps as f64,
        divergence_iterations as f64 / total_steps as f64,
    );
}
