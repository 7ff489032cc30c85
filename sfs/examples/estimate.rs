//! Light estimates on the synthetic scenes: on the clean render, after the default
//! preprocessing, and on a frame with a ±35 % illumination ramp after preprocessing.
//! Run: `cargo run -p sfs --release --example estimate`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{bumps_scene, illumination_ramp, waves_scene};
use sfs::{Light, PreprocessParams, estimate_light, preprocess};

fn main() {
    let (cols, rows) = (176, 144);
    let no_lowpass = PreprocessParams {
        lowpass_sigma_px: 0.0,
        ..PreprocessParams::default()
    };
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for slant in [20.0f32, 30.0, 45.0, 60.0] {
            for tilt in [0.0f32, 40.0, 120.0, -100.0] {
                let img = s.render(cols, rows, 1.0, &Light::new(slant, tilt), 0.8);
                let e = estimate_light(&img).unwrap();
                let slant_of = |f: &sfs::Frame| estimate_light(f).unwrap().light.slant_deg;
                let pre = slant_of(&preprocess(&img, &PreprocessParams::default()));
                let ramped = illumination_ramp(&img, 0.35);
                let ramp_pre = slant_of(&preprocess(&ramped, &PreprocessParams::default()));
                let ramp_nolp = slant_of(&preprocess(&ramped, &no_lowpass));
                println!(
                    "{name} slant {slant} tilt {tilt}: slant {:.2} tilt {:.1} albedo {:.3} slope {:.3} anisotropy {:.2} | after default preprocessing {pre:.2} | ramp + preprocessing {ramp_pre:.2}, without low-pass {ramp_nolp:.2}",
                    e.light.slant_deg, e.light.tilt_deg, e.albedo, e.slope_rms, e.anisotropy
                );
            }
        }
    }
}
