//! SfS relative height RMSE after each illumination correction, on clean frames and on frames
//! multiplied by a smooth ±35 % illumination ramp (176×144, albedo calibrated).
//! Run: `cargo run -p sfs --release --example preprocess_eval`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{bumps_scene, illumination_ramp, relative_rmse, waves_scene};
use sfs::preprocess::illumination_variation;
use sfs::{IlluminationCorrection, Light, PreprocessParams, SfsParams, SfsSolver, preprocess};

fn main() {
    let (cols, rows) = (176, 144);
    let base = PreprocessParams {
        lowpass_sigma_px: 0.0,
        illumination_threshold: 0.0,
        ..PreprocessParams::default()
    };
    let methods: Vec<(&str, PreprocessParams)> = vec![
        ("none", PreprocessParams::none()),
        (
            "gamma2d",
            PreprocessParams {
                illumination: IlluminationCorrection::Gamma2d,
                ..base.clone()
            },
        ),
        (
            "local15",
            PreprocessParams {
                local_mean_sigma_px: 15.0,
                ..base.clone()
            },
        ),
        (
            "local20",
            PreprocessParams {
                local_mean_sigma_px: 20.0,
                ..base.clone()
            },
        ),
        (
            "poly2",
            PreprocessParams {
                illumination: IlluminationCorrection::Polynomial,
                polynomial_degree: 2,
                ..base.clone()
            },
        ),
        (
            "poly3",
            PreprocessParams {
                illumination: IlluminationCorrection::Polynomial,
                polynomial_degree: 3,
                ..base.clone()
            },
        ),
        ("default", PreprocessParams::default()),
    ];
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        let gt = s.height_field(cols, rows, 1.0, 0.1);
        for slant in [30.0f32, 45.0] {
            let light = Light::new(slant, 0.0);
            let solver = SfsSolver::new(
                cols,
                rows,
                &SfsParams {
                    light,
                    ..SfsParams::default()
                },
            )
            .unwrap();
            let clean = s.render(cols, rows, 1.0, &light, 0.7);
            for ramp in [0.0f32, 0.35] {
                let img = illumination_ramp(&clean, ramp);
                let mut line = format!(
                    "{name} slant {slant} ramp {ramp} (variation {:.3}):",
                    illumination_variation(&img)
                );
                for (m, p) in &methods {
                    let f = preprocess(&img, p);
                    line += &format!(" {m} {:.3}", relative_rmse(&solver.solve(&f).unwrap(), &gt));
                }
                println!("{line}");
            }
        }
    }
}
