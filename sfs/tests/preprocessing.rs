//! Preprocessing judged by its effect on SfS (issue 3): a smooth illumination ramp must lose at
//! least half of its large-scale variation and the SfS error must drop; specks must go.

use crate::scenes::{illumination_ramp, relative_rmse, waves_scene};
use rand::{Rng, SeedableRng};
use sfs::preprocess::gaussian_blur;
use sfs::{
    Frame, IlluminationCorrection, Light, PreprocessParams, SfsParams, SfsSolver, preprocess,
};

const COLS: usize = 176;
const ROWS: usize = 144;

/// Large-scale variation: std/mean of the frame blurred at σ = 20 px.
fn large_scale_variation(f: &Frame) -> f32 {
    let b = gaussian_blur(f, 20.0);
    let m = b.mean();
    let v = b.data.iter().map(|&x| (x - m).powi(2)).sum::<f32>() / b.data.len() as f32;
    v.sqrt() / m
}

/// A radial vignetting: bright centre, edges darker by `amount`.
fn vignette(frame: &Frame, amount: f32) -> Frame {
    let (w, h) = (frame.width as f32, frame.height as f32);
    Frame::from_fn(frame.width, frame.height, |c, r| {
        let dx = (c as f32 + 0.5) / w - 0.45;
        let dy = (r as f32 + 0.5) / h - 0.55;
        let f = 1.0 - amount * (dx * dx + dy * dy) / 0.5;
        frame.get(c, r) * f
    })
}

#[test]
fn illumination_correction_flattens_the_ramp_and_lowers_sfs_error() {
    let scene = waves_scene();
    let light = Light::new(45.0, 0.0);
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let clean = scene.render(COLS, ROWS, 1.0, &light, 0.7);
    let solver = SfsSolver::new(
        COLS,
        ROWS,
        &SfsParams {
            light,
            ..SfsParams::default()
        },
    )
    .unwrap();
    let rel = |f: &Frame| relative_rmse(&solver.solve(f).unwrap(), &gt);
    for (field, lit) in [
        ("ramp", illumination_ramp(&clean, 0.35)),
        ("vignette", vignette(&clean, 0.4)),
    ] {
        let raw_var = large_scale_variation(&lit);
        let raw_rel = rel(&lit);
        println!(
            "{field}, no correction: large-scale variation {raw_var:.4}, SfS relative RMSE {raw_rel:.3}"
        );
        let mut results = Vec::new();
        for mode in [
            IlluminationCorrection::Gamma2d,
            IlluminationCorrection::LocalMean,
            IlluminationCorrection::Polynomial,
        ] {
            let params = PreprocessParams {
                illumination: mode,
                ..PreprocessParams::default()
            };
            let out = preprocess(&lit, &params);
            let (v, r) = (large_scale_variation(&out), rel(&out));
            println!("{field}, {mode:?}: large-scale variation {v:.4}, SfS relative RMSE {r:.3}");
            results.push((mode, v, r));
        }
        // The default correction halves the variation and lowers the SfS error.
        let out = preprocess(&lit, &PreprocessParams::default());
        let (v, r) = (large_scale_variation(&out), rel(&out));
        assert!(v <= 0.5 * raw_var, "{field}: variation {v} vs {raw_var}");
        assert!(r < raw_rel, "{field}: SfS error {r} vs {raw_rel}");
        // The paper's 2D gamma reduces the variation too, but is the weakest correction.
        let (_, vg, rg) = results[0];
        assert!(vg < raw_var, "{field}: gamma variation {vg} vs {raw_var}");
        assert!(
            results[1].2 < rg && results[2].2 < rg,
            "{field}: {results:?}"
        );
    }
    // The default pipeline leaves an evenly lit frame (almost) alone: within the 45° floor.
    let pre_clean = preprocess(&clean, &PreprocessParams::default());
    let r_clean = rel(&pre_clean);
    println!("default preprocessing on the clean frame: SfS relative RMSE {r_clean:.3}");
    assert!(r_clean <= 0.17, "{r_clean}");
}

#[test]
fn low_pass_removes_specks() {
    let scene = waves_scene();
    let light = Light::new(45.0, 0.0);
    let gt = scene.height_field(COLS, ROWS, 1.0, 0.1);
    let clean = scene.render(COLS, ROWS, 1.0, &light, 0.7);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut specked = clean.clone();
    for _ in 0..(COLS * ROWS / 300) {
        let i = rng.random_range(0..specked.data.len());
        specked.data[i] = 1.0;
    }
    let params = PreprocessParams {
        illumination: IlluminationCorrection::None,
        lowpass_sigma_px: 1.5,
        ..PreprocessParams::default()
    };
    let max_dev = |a: &Frame, b: &Frame| {
        a.data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let before = max_dev(&specked, &clean);
    let after = max_dev(&preprocess(&specked, &params), &preprocess(&clean, &params));
    println!("speck amplitude before {before:.3}, after low-pass {after:.3}");
    assert!(after <= 0.2 * before, "{after} vs {before}");
    let solver = SfsSolver::new(
        COLS,
        ROWS,
        &SfsParams {
            light,
            ..SfsParams::default()
        },
    )
    .unwrap();
    let raw = relative_rmse(&solver.solve(&specked).unwrap(), &gt);
    let filtered = relative_rmse(&solver.solve(&preprocess(&specked, &params)).unwrap(), &gt);
    println!("specked frame SfS relative RMSE: raw {raw:.3}, low-passed {filtered:.3}");
    assert!(filtered < raw, "{filtered} vs {raw}");
}
