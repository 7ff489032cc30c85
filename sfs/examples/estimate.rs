//! Prints light estimates on the synthetic scenes.
//! Run: `cargo run -p sfs --release --example estimate`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::*;
use sfs::*;

fn main() {
    let (cols, rows) = (176, 144);
    for (name, s) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for slant in [20.0f32, 30.0, 45.0, 60.0] {
            for tilt in [0.0f32, 40.0, 120.0, -100.0] {
                let light = Light::new(slant, tilt);
                let img = s.render(cols, rows, 1.0, &light, 0.8);
                let e = estimate_light(&img).unwrap();
                println!(
                    "{name} slant {slant} tilt {tilt} -> slant {:.2} tilt {:.1} albedo {:.3} slope {:.3} noise {:.4} aniso {:.2}",
                    e.light.slant_deg,
                    e.light.tilt_deg,
                    e.albedo,
                    e.slope_rms,
                    e.noise_sigma,
                    e.anisotropy
                );
            }
        }
    }
}
