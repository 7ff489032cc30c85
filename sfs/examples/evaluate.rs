//! Relative height RMSE of SfS on the synthetic test scenes at 176×144 (analytic-normal
//! renders, no preprocessing), for known and calibrated albedo.
//! Run: `cargo run -p sfs --release --example evaluate [smoothness,..] [iterations,..]`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{bumps_scene, relative_rmse, waves_scene};
use sfs::{Light, SfsParams, SfsSolver};

fn list<T: std::str::FromStr>(arg: Option<String>, default: T) -> Vec<T>
where
    T::Err: std::fmt::Debug,
{
    arg.map(|s| s.split(',').map(|v| v.parse().unwrap()).collect())
        .unwrap_or_else(|| vec![default])
}

fn main() {
    let (cols, rows) = (176, 144);
    let d = SfsParams::default();
    let lambdas = list(std::env::args().nth(1), d.smoothness);
    let iters = list(std::env::args().nth(2), d.refinement_iterations);
    // Optional Gaussian image noise σ, then the default preprocessing.
    let noise: f32 = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.0);
    let newtons = list(std::env::args().nth(4), d.newton_iterations);
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        let gt = s.height_field(cols, rows, 1.0, 0.1);
        for slant in [30.0f32, 45.0, 60.0] {
            for tilt in [0.0f32, 40.0, 120.0] {
                let light = Light::new(slant, tilt);
                let mut img = s.render(cols, rows, 1.0, &light, 0.8);
                if noise > 0.0 {
                    use rand::{Rng, SeedableRng};
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
                    for v in &mut img.data {
                        // Sum of 12 uniforms: approximately normal.
                        let g: f32 = (0..12).map(|_| rng.random::<f32>()).sum::<f32>() - 6.0;
                        *v = (*v + noise * g).clamp(0.0, 1.0);
                    }
                    img = sfs::preprocess(&img, &sfs::PreprocessParams::default());
                }
                for &smoothness in &lambdas {
                    for &it in &iters {
                        for &newton in &newtons {
                            let mut line = format!(
                                "{name} slant {slant:2} tilt {tilt:3} smoothness {smoothness} iterations {it} newton {newton}:"
                            );
                            for albedo in [Some(0.8), None] {
                                let p = SfsParams {
                                    light,
                                    albedo,
                                    smoothness,
                                    refinement_iterations: it,
                                    newton_iterations: newton,
                                    ..SfsParams::default()
                                };
                                let sol = SfsSolver::new(cols, rows, &p)
                                    .unwrap()
                                    .solve_detailed(&img)
                                    .unwrap();
                                let tag = if albedo.is_some() {
                                    "known"
                                } else {
                                    "calibrated"
                                };
                                line += &format!(
                                    " {tag} {:.4} (albedo {:.4})",
                                    relative_rmse(&sol.height, &gt),
                                    sol.albedo
                                );
                            }
                            println!("{line}");
                        }
                    }
                }
            }
        }
    }
}
