//! SfS accuracy on seeded random few-wave scenes with one wave near perpendicular to the
//! light's azimuth (issue 15, item 5): the default solver against the plain linear
//! least-squares oracle.

use crate::oracle::linear_sfs;
use crate::scenes::{few_wave_scene, relative_rmse};
use sfs::{SfsParams, SfsSolver};

/// Small enough for the debug profile; `cargo run -p sfs --release --example few_waves` runs
/// the same scenes at 176×144 with every factor varied (there the default's median is 0.349σ,
/// the bound 0.35σ; the plain linear oracle at λ = 0.01 measures 0.408σ).
const COLS: usize = 96;
const ROWS: usize = 80;
const SCENES: u64 = 24;

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    let n = v.len();
    0.5 * (v[(n - 1) / 2] + v[n / 2])
}

#[test]
fn few_wave_scenes_median_error_meets_the_bound() {
    let (mut ours, mut reference) = (Vec::new(), Vec::new());
    for seed in 0..SCENES {
        let scene = few_wave_scene(seed);
        let gt = scene.surface.height_field(COLS, ROWS, 1.0, 0.1);
        let img = scene.surface.render(COLS, ROWS, 1.0, &scene.light, 0.8);
        let params = SfsParams {
            light: scene.light,
            ..SfsParams::default()
        };
        let z = SfsSolver::new(COLS, ROWS, &params)
            .unwrap()
            .solve(&img)
            .unwrap();
        ours.push(relative_rmse(&z, &gt));
        let oracle = linear_sfs(&img, &scene.light, Some(0.8), 0.01, 1.0, 0.1);
        reference.push(relative_rmse(&oracle, &gt));
    }
    let (m, r) = (median(ours), median(reference));
    println!("{SCENES} few-wave scenes at {COLS}×{ROWS}: median e/σ default {m:.3}, oracle {r:.3}");
    // Measured 0.357 at this size (0.349 at 176×144): coarser frames resolve the short waves
    // worse, so the debug-size bound sits above the 176×144 one.
    assert!(m <= 0.37, "median {m}");
    assert!(m <= r + 0.02, "default {m} vs oracle {r}");
}
