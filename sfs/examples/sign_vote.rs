//! Issue 36: how often the light estimate's tilt sign is right, over scenes, lights and
//! materials (linear Lambert, matte sRGB, glossy water at GGX roughness 0.45 and 0.7), with
//! the slant given (`estimate_light_frames_at_slant`) and free (`estimate_light_frames`).
//! Frames as the pipeline reads them: decoded to linear light, default preprocessing.
//!
//! Run: `cargo run -p sfs --release --example sign_vote [frames]` (default 16).
#[path = "../tests/scenes.rs"]
mod scenes;

use sfs::synthetic::WaveScene;
use sfs::{
    Frame, GlossyModel, HeightField, Light, PreprocessParams, Transfer, estimate_light_frames,
    estimate_light_frames_at_slant, preprocess,
};

const COLS: usize = 176;
const ROWS: usize = 144;

/// The heights of scene `name` at frame `k` (25 fps), starting `t0` seconds in.
fn heights(name: &str, k: usize, t0: f32) -> HeightField {
    let dx = 1.0 / COLS as f32;
    let t = t0 + k as f32 / 25.0;
    match name {
        "analytic" => {
            let scene = WaveScene::validation(1.0, ROWS as f32 * dx);
            HeightField::from_fn(COLS, ROWS, dx, |x, y| 0.1 + scene.height(x, y, t))
        }
        _ => {
            let mut s = if name == "bumps" {
                scenes::bumps_scene()
            } else {
                scenes::waves_scene()
            };
            for b in &mut s.bumps {
                b.x += 0.05 * t;
            }
            for w in &mut s.waves {
                w.phase += (9.81 * w.kx.hypot(w.ky)).sqrt() * t;
            }
            s.height_field(COLS, ROWS, 1.0, 0.1)
        }
    }
}

/// Frame `k` of a scene under `light` in `material`, as the pipeline reads it.
fn frame(name: &str, material: &str, light: Light, k: usize, t0: f32) -> Frame {
    let h = heights(name, k, t0);
    let mut f = match material {
        "lambert" => {
            let mut f = sfs::render_lambertian(&h, &light, 0.8);
            f.data
                .iter_mut()
                .for_each(|v| *v = (*v * 255.0).round() / 255.0);
            return preprocess(&f, &PreprocessParams::default());
        }
        m => {
            let base = GlossyModel {
                light,
                roughness: if m == "glossy70" { 0.7 } else { 0.45 },
                seed: k as u64,
                ..GlossyModel::default()
            };
            let model = if m == "matte" { base.matte() } else { base };
            sfs::render_glossy(&h, &model)
        }
    };
    Transfer::Srgb.decode_in_place(&mut f.data);
    preprocess(&f, &PreprocessParams::default())
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(16);
    println!("| material | sign right, slant given | sign right, free | free slant (median) |");
    println!("|---|---|---|---|");
    for material in ["lambert", "matte", "glossy45", "glossy70"] {
        let (mut right_given, mut right_free, mut total) = (0, 0, 0);
        let mut slants = Vec::new();
        for name in ["analytic", "bumps", "waves"] {
            for t0 in [0.0f32, 1.0, 2.0] {
                for (slant, tilt) in [(30.0f32, 0.0f32), (45.0, 60.0), (45.0, -150.0)] {
                    let light = Light::new(slant, tilt);
                    let frames: Vec<Frame> = (0..n)
                        .map(|k| frame(name, material, light, k, t0))
                        .collect();
                    let right = |e: &sfs::LightEstimate| {
                        let d = (e.light.tilt_deg - tilt).rem_euclid(360.0);
                        d.min(360.0 - d) < 90.0
                    };
                    total += 1;
                    if let Ok(e) = estimate_light_frames_at_slant(&frames, slant) {
                        right_given += usize::from(right(&e));
                    }
                    if let Ok(e) = estimate_light_frames(&frames) {
                        right_free += usize::from(right(&e));
                        slants.push(e.light.slant_deg);
                    }
                }
            }
        }
        slants.sort_by(f32::total_cmp);
        println!(
            "| {material} | {right_given} of {total} | {right_free} of {total} | {:.1}° |",
            slants.get(slants.len() / 2).copied().unwrap_or(f32::NAN)
        );
    }
}
