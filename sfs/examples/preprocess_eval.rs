//! SfS error after each preprocessing choice, on clean and illumination-ramped frames.
//! Run: `cargo run -p sfs --release --example preprocess_eval`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::*;
use sfs::*;

fn main() {
    let (cols, rows) = (176, 144);
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        let gt = s.height_field(cols, rows, 1.0, 0.1);
        for slant in [30.0f32, 45.0] {
            for damping in std::env::args()
                .nth(1)
                .map(|s| {
                    s.split(',')
                        .map(|v| v.parse::<f32>().unwrap())
                        .collect::<Vec<_>>()
                })
                .unwrap_or(vec![SfsParams::default().damping])
            {
                let light = Light::new(slant, 0.0);
                let solver = SfsSolver::new(
                    cols,
                    rows,
                    &SfsParams {
                        light,
                        damping,
                        ..SfsParams::default()
                    },
                )
                .unwrap();
                let clean = s.render(cols, rows, 1.0, &light, 0.7);
                for ramp in [0.0f32, 0.35] {
                    let img = illumination_ramp(&clean, ramp);
                    let mut line = format!("{name} slant {slant} damping {damping} ramp {ramp}:");
                    let corr = sfs::preprocess::divide_polynomial(&img, 2);
                    let ratio: Vec<f32> = img
                        .data
                        .iter()
                        .zip(&corr.data)
                        .map(|(a, b)| a / b.max(1e-6))
                        .collect();
                    let (lo, hi) = ratio
                        .iter()
                        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
                    line += &format!(" [poly2 range {:.3}]", (hi - lo) / (0.5 * (hi + lo)));
                    let none = relative_rmse(&solver.solve(&img).unwrap(), &gt);
                    line += &format!(" none {none:.3}");
                    let g = preprocess(
                        &img,
                        &PreprocessParams {
                            illumination: IlluminationCorrection::Gamma2d,
                            lowpass_sigma_px: 0.0,
                            ..PreprocessParams::default()
                        },
                    );
                    line += &format!(
                        " gamma2d {:.3}",
                        relative_rmse(&solver.solve(&g).unwrap(), &gt)
                    );
                    for deg in [1usize, 2, 3, 4] {
                        let p = PreprocessParams {
                            illumination: IlluminationCorrection::Polynomial,
                            polynomial_degree: deg,
                            lowpass_sigma_px: 0.0,
                            ..PreprocessParams::default()
                        };
                        let f = preprocess(&img, &p);
                        line += &format!(
                            " poly{deg} {:.3}",
                            relative_rmse(&solver.solve(&f).unwrap(), &gt)
                        );
                    }
                    for sigma in [15.0f32, 20.0] {
                        for lp in [0.0f32] {
                            let p = PreprocessParams {
                                illumination: IlluminationCorrection::LocalMean,
                                local_mean_sigma_px: sigma,
                                lowpass_sigma_px: lp,
                                ..PreprocessParams::default()
                            };
                            let f = preprocess(&img, &p);
                            line += &format!(
                                " lm{sigma}/lp{lp} {:.3}",
                                relative_rmse(&solver.solve(&f).unwrap(), &gt)
                            );
                        }
                    }
                    println!("{line}");
                }
            }
        }
    }
}

#[allow(dead_code)]
fn gate() {}
