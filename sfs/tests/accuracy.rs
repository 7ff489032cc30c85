//! SfS accuracy on rendered synthetic surfaces (issue 3 floors: relative height RMSE ≤ 0.25 at
//! 30° slant and ≤ 0.15 at 45°, at 176×144; mean height = depth to 1e-5).

use crate::scenes::{bumps_scene, relative_rmse, waves_scene};
use sfs::{Light, SfsParams, SfsSolver, render_lambertian};

const COLS: usize = 176;
const ROWS: usize = 144;

fn solve_rel(scene: &crate::scenes::Surface, light: Light, albedo: Option<f32>) -> (f32, f32) {
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let img = scene.render(COLS, ROWS, 1.0, &light, 0.8);
    let params = SfsParams {
        light,
        albedo,
        ..SfsParams::default()
    };
    let z = SfsSolver::new(COLS, ROWS, &params)
        .unwrap()
        .solve(&img)
        .unwrap();
    (relative_rmse(&z, &gt), z.mean())
}

#[test]
fn waves_at_30_degrees_meet_the_floor() {
    for tilt in [0.0, 40.0] {
        for albedo in [Some(0.8), None] {
            let (rel, mean) = solve_rel(&waves_scene(), Light::new(30.0, tilt), albedo);
            println!("waves slant 30 tilt {tilt} albedo {albedo:?}: relative RMSE {rel:.4}");
            assert!(
                rel <= 0.25,
                "tilt {tilt}, albedo {albedo:?}: relative RMSE {rel}"
            );
            assert!((mean - 0.1).abs() < 1e-5, "mean {mean}");
        }
    }
}

#[test]
fn waves_at_45_degrees_meet_the_floor() {
    for albedo in [Some(0.8), None] {
        let (rel, mean) = solve_rel(&waves_scene(), Light::new(45.0, 0.0), albedo);
        println!("waves slant 45 tilt 0 albedo {albedo:?}: relative RMSE {rel:.4}");
        assert!(rel <= 0.15, "albedo {albedo:?}: relative RMSE {rel}");
        assert!((mean - 0.1).abs() < 1e-5, "mean {mean}");
    }
}

#[test]
fn gaussian_bumps_at_30_degrees_meet_the_floor() {
    let (rel, mean) = solve_rel(&bumps_scene(), Light::new(30.0, 0.0), None);
    println!("bumps slant 30 tilt 0: relative RMSE {rel:.4}");
    assert!(rel <= 0.25, "relative RMSE {rel}");
    assert!((mean - 0.1).abs() < 1e-5, "mean {mean}");
}

#[test]
fn refinement_on_the_full_model_beats_the_linear_solve() {
    // The linear model's 1/√(1+p²+q²) bias: the refinement on the full model removes it (with
    // the albedo known the fitted offset takes the mean, so the bias no longer tilts the
    // surface and the gain is smaller than it was: 0.172 → 0.145 at this size).
    let scene = waves_scene();
    let light = Light::new(45.0, 0.0);
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let img = scene.render(COLS, ROWS, 1.0, &light, 0.8);
    let rel = |iters: usize| {
        let params = SfsParams {
            light,
            albedo: Some(0.8),
            refinement_iterations: iters,
            ..SfsParams::default()
        };
        let z = SfsSolver::new(COLS, ROWS, &params)
            .unwrap()
            .solve(&img)
            .unwrap();
        relative_rmse(&z, &gt)
    };
    let (linear, refined) = (rel(0), rel(3));
    println!("known albedo: linear {linear:.4}, refined {refined:.4}");
    assert!(refined < 0.9 * linear, "linear {linear}, refined {refined}");
}

#[test]
fn one_factorisation_serves_many_frames() {
    // Frames of a moving wave through one solver give exactly what a fresh solver per frame
    // gives, stay accurate, and each has the depth as mean.
    let light = Light::new(45.0, 10.0);
    let params = SfsParams {
        light,
        depth: 0.3,
        ..SfsParams::default()
    };
    let solver = SfsSolver::new(COLS, ROWS, &params).unwrap();
    for t in 0..3 {
        let mut scene = waves_scene();
        for w in &mut scene.waves {
            w.phase += 0.7 * t as f32;
        }
        let gt = scene.height_field(COLS, ROWS, 1.0, 0.3);
        let img = render_lambertian(&gt, &light, 0.7);
        let z = solver.solve(&img).unwrap();
        if t == 2 {
            let fresh = SfsSolver::new(COLS, ROWS, &params)
                .unwrap()
                .solve(&img)
                .unwrap();
            assert_eq!(z, fresh);
        }
        let rel = relative_rmse(&z, &gt);
        println!("moving waves frame {t}: relative RMSE {rel:.4}");
        assert!(rel <= 0.25, "frame {t}: {rel}");
        assert!((z.mean() - 0.3).abs() < 1e-5);
    }
}

#[test]
fn noisy_frames_with_default_preprocessing_stay_accurate() {
    use rand::{Rng, SeedableRng};
    use sfs::{PreprocessParams, preprocess};
    let scene = waves_scene();
    let light = Light::new(45.0, 0.0);
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let mut img = scene.render(COLS, ROWS, 1.0, &light, 0.8);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for v in &mut img.data {
        let g: f32 = (0..12).map(|_| rng.random::<f32>()).sum::<f32>() - 6.0;
        *v = (*v + 0.02 * g).clamp(0.0, 1.0);
    }
    let params = SfsParams {
        light,
        ..SfsParams::default()
    };
    let solver = SfsSolver::new(COLS, ROWS, &params).unwrap();
    let raw = relative_rmse(&solver.solve(&img).unwrap(), &gt);
    let pre = relative_rmse(
        &solver
            .solve(&preprocess(&img, &PreprocessParams::default()))
            .unwrap(),
        &gt,
    );
    println!("noise σ = 0.02: raw {raw:.4}, preprocessed {pre:.4}");
    assert!(pre < raw, "{pre} vs {raw}");
    assert!(pre <= 0.2, "{pre}");
}

#[test]
fn full_gauss_newton_steps_improve_a_wave_field() {
    // The true Jacobian sees the slope across the tilt (second order); on the wave field it
    // lowers the error (on bump fields it does not, which is why it is off by default).
    let scene = waves_scene();
    let light = Light::new(45.0, 40.0);
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let img = scene.render(COLS, ROWS, 1.0, &light, 0.8);
    let rel = |newton_iterations: usize| {
        let params = SfsParams {
            light,
            newton_iterations,
            ..SfsParams::default()
        };
        let z = SfsSolver::new(COLS, ROWS, &params)
            .unwrap()
            .solve(&img)
            .unwrap();
        assert!((z.mean() - 0.1).abs() < 1e-5);
        relative_rmse(&z, &gt)
    };
    let (plain, newton) = (rel(0), rel(2));
    println!(
        "waves 45° tilt 40°: fixed-matrix {plain:.4}, with 2 full Gauss–Newton steps {newton:.4}"
    );
    assert!(newton < plain, "{newton} vs {plain}");
}
