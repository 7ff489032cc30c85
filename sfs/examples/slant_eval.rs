//! Which camera term biases the estimated slant: `estimate_light_frames` on 16 frames of four
//! directional seas (128×96, sRGB 8-bit, decoded), each camera term alone and all together.
//! Run: `cargo run -p sfs --release --example slant_eval`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::DirectionalSea;
use sfs::{CameraModel, Frame, Light, Transfer, estimate_light_frames, render_camera};

const COLS: usize = 128;
const ROWS: usize = 96;

fn main() {
    for slant in [20.0f32, 33.0, 45.0] {
        let light = Light::new(slant, 20.0);
        println!("== true slant {slant}°");
        for (label, ambient, roughness, specular, noise) in [
            ("Lambert only", 0.0f32, 0.0f32, 0.0f32, 0.0f32),
            ("ambient 0.06", 0.06, 0.0, 0.0, 0.0),
            ("Oren-Nayar 0.1", 0.0, 0.1, 0.0, 0.0),
            ("sheen 0.02", 0.0, 0.0, 0.02, 0.0),
            ("noise", 0.0, 0.0, 0.0, 0.002),
            ("default camera", 0.06, 0.1, 0.02, 0.002),
        ] {
            let mut slants = Vec::new();
            for seed in 1..5u64 {
                let sea = DirectionalSea::new(seed, 40, (16.0, 100.0), 0.35, 0.7, 0.15);
                let cam = CameraModel {
                    light,
                    ambient,
                    roughness,
                    specular,
                    read_noise: noise,
                    shot_noise: if noise > 0.0 { 2e-5 } else { 0.0 },
                    seed: 100 * seed,
                    ..CameraModel::default()
                };
                let frames: Vec<Frame> = (0..16)
                    .map(|t| {
                        let h = sea.heights(0.1 * t as f32, COLS, ROWS, 1.0, 0.1);
                        let mut f = render_camera(
                            &h,
                            &CameraModel {
                                seed: cam.seed + t,
                                ..cam.clone()
                            },
                        );
                        Transfer::Srgb.decode_in_place(&mut f.data);
                        f
                    })
                    .collect();
                let e = estimate_light_frames(&frames).expect("light estimate");
                slants.push(format!("{:.1}", e.light.slant_deg));
            }
            println!("{label}: estimated slants {}", slants.join(", "));
        }
    }
}
