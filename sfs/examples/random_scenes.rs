//! Relative height RMSE and slant-estimate error on random wave and bump fields (seeded), to
//! see the spread beyond the fixed test scenes.
//! Run: `cargo run -p sfs --release --example random_scenes [count]`
#[path = "../tests/scenes.rs"]
mod scenes;

use rand::{Rng, SeedableRng};
use scenes::{Bump, Surface, Wave, relative_rmse};
use sfs::{Light, SfsParams, SfsSolver, estimate_light};

fn main() {
    let count: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(12);
    let arg = |i: usize| std::env::args().nth(i);
    let newton_iterations: usize = arg(2).map(|s| s.parse().unwrap()).unwrap_or(0);
    let smoothness: f32 = arg(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(SfsParams::default().smoothness);
    let (cols, rows) = (176, 144);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    for slant in [30.0f32, 45.0] {
        let mut rels = Vec::new();
        let mut slant_errs = Vec::new();
        for i in 0..count {
            let mut s = Surface::default();
            if i % 2 == 0 {
                for _ in 0..rng.random_range(3..7) {
                    let k = rng.random_range(12.0..45.0f32);
                    let dir = rng.random_range(0.0..std::f32::consts::TAU);
                    // RMS slope per wave about 0.03–0.1.
                    let slope = rng.random_range(0.03..0.1f32);
                    s.waves.push(Wave {
                        amp: slope / k,
                        kx: k * dir.cos(),
                        ky: k * dir.sin(),
                        phase: rng.random_range(0.0..6.3),
                    });
                }
            } else {
                for _ in 0..rng.random_range(2..6) {
                    let sigma = rng.random_range(0.04..0.1f32);
                    let amp = rng.random_range(-1.0..1.0f32) * sigma * 0.12;
                    s.bumps.push(Bump {
                        amp,
                        x: rng.random_range(0.1..0.9),
                        y: rng.random_range(0.1..0.72),
                        sigma,
                    });
                }
            }
            let tilt = rng.random_range(-180.0..180.0f32);
            let light = Light::new(slant, tilt);
            let gt = s.height_field(cols, rows, 1.0, 0.1);
            let img = s.render(cols, rows, 1.0, &light, 0.8);
            let z = SfsSolver::new(
                cols,
                rows,
                &SfsParams {
                    light,
                    newton_iterations,
                    smoothness,
                    ..SfsParams::default()
                },
            )
            .unwrap()
            .solve(&img)
            .unwrap();
            let rel = relative_rmse(&z, &gt);
            let variation = sfs::preprocess::illumination_variation(&img);
            // Diagnostics: error left after removing its mean along each tilt line (the part a
            // single image cannot see), and after removing a best-fit plane.
            let (tc, ts) = (tilt.to_radians().cos(), tilt.to_radians().sin());
            let err: Vec<f32> = z.data.iter().zip(&gt.data).map(|(a, b)| a - b).collect();
            let nb = 2 * (cols + rows);
            let mut sum = vec![0.0f32; nb];
            let mut cnt = vec![0usize; nb];
            let bin = |c: usize, r: usize| {
                let (x, y) = sfs::pixel_centre(c, r, rows, 1.0);
                ((-x * ts + y * tc) + (cols + rows) as f32) as usize
            };
            for r in 0..rows {
                for c in 0..cols {
                    let b = bin(c, r);
                    sum[b] += err[r * cols + c];
                    cnt[b] += 1;
                }
            }
            let gm = gt.mean();
            let var: f32 = gt.data.iter().map(|v| (v - gm).powi(2)).sum();
            let mut e2 = 0.0f32;
            for r in 0..rows {
                for c in 0..cols {
                    let b = bin(c, r);
                    let d = err[r * cols + c] - sum[b] / cnt[b] as f32;
                    e2 += d * d;
                }
            }
            let lines_removed = (e2 / var).sqrt();
            let est = estimate_light(&img)
                .map(|e| e.light.slant_deg - slant)
                .unwrap_or(f32::NAN);
            println!(
                "slant {slant} scene {i} ({}) tilt {tilt:.0}: illumination variation {variation:.3}, relative RMSE {rel:.3} (without per-tilt-line error means {lines_removed:.3}), slant estimate error {est:.1}°",
                if i % 2 == 0 { "waves" } else { "bumps" }
            );
            rels.push(rel);
            slant_errs.push(est.abs());
        }
        rels.sort_by(f32::total_cmp);
        slant_errs.sort_by(f32::total_cmp);
        println!(
            "slant {slant}: median relative RMSE {:.3}, worst {:.3}; median |slant error| {:.1}°, worst {:.1}°",
            rels[rels.len() / 2],
            rels[rels.len() - 1],
            slant_errs[slant_errs.len() / 2],
            slant_errs[slant_errs.len() - 1]
        );
    }
}
