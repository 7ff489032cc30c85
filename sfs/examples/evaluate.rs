//! Prints the relative height RMSE of SfS on the synthetic test scenes.
//! Run: `cargo run -p sfs --release --example evaluate`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::*;
use sfs::*;

fn main() {
    let (cols, rows) = (176, 144);
    let d = SfsParams::default();
    let lambdas: Vec<f32> = std::env::args()
        .nth(1)
        .map(|s| s.split(',').map(|v| v.parse().unwrap()).collect())
        .unwrap_or(vec![d.smoothness]);
    let iters: Vec<usize> = std::env::args()
        .nth(2)
        .map(|s| s.split(',').map(|v| v.parse().unwrap()).collect())
        .unwrap_or(vec![d.refinement_iterations]);
    let betas: Vec<usize> = std::env::args()
        .nth(3)
        .map(|s| s.split(',').map(|v| v.parse().unwrap()).collect())
        .unwrap_or(vec![0]);
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        let gt = s.height_field(cols, rows, 1.0, 0.1);
        for slant in [30.0f32, 45.0, 60.0] {
            for tilt in [0.0f32, 40.0, 120.0] {
                let light = Light::new(slant, tilt);
                let img = s.render(cols, rows, 1.0, &light, 0.8);
                for &lambda in &lambdas {
                    for &it in &iters {
                        for &beta in &betas {
                            for albedo in [Some(0.8), None] {
                                let p = SfsParams {
                                    light,
                                    albedo,
                                    smoothness: lambda,
                                    refinement_iterations: it,
                                    ..SfsParams::default()
                                };
                                let solver = SfsSolver::new(cols, rows, &p).unwrap();
                                let sol = solver.solve_detailed(&img).unwrap();
                                let e: Vec<f32> = sol
                                    .height
                                    .data
                                    .iter()
                                    .zip(&gt.data)
                                    .map(|(a, b)| a - b)
                                    .collect();
                                let mut e2 = e.clone();
                                for r in 0..rows {
                                    let m: f32 = e[r * cols..(r + 1) * cols].iter().sum::<f32>()
                                        / cols as f32;
                                    for c in 0..cols {
                                        e2[r * cols + c] -= m;
                                    }
                                }
                                let gm = gt.mean();
                                let v: f32 = gt.data.iter().map(|b| (b - gm) * (b - gm)).sum();
                                let rowfree = (e2.iter().map(|x| x * x).sum::<f32>() / v).sqrt();
                                let bw = beta;
                                let mut eb = 0.0f32;
                                let mut vb = 0.0f32;
                                for r in bw..rows - bw {
                                    for c in bw..cols - bw {
                                        let i = r * cols + c;
                                        eb += e[i] * e[i];
                                        vb += (gt.data[i] - gm).powi(2);
                                    }
                                }
                                print!("rowfree {rowfree:.3} border{bw} {:.3} ", (eb / vb).sqrt());
                                println!(
                                    "{name:6} slant {slant:4} tilt {tilt:5} lambda {lambda:6} it {it} albedo {:5} -> rel {:.4} (albedo used {:.4}) beta {beta}",
                                    format!("{:?}", albedo.is_some()),
                                    relative_rmse(&sol.height, &gt),
                                    sol.albedo
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}
