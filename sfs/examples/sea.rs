//! Slant estimates on isotropic random seas, from one frame and pooled over moving frames.
//! Run: `cargo run -p sfs --release --example sea`
#[path = "../tests/scenes.rs"]
mod scenes;

fn main() {
    let mut errs1 = Vec::new();
    let mut errs16 = Vec::new();
    for seed in 1..9u64 {
        for slant in [30.0f32, 45.0] {
            let light = sfs::Light::new(slant, 30.0 * seed as f32);
            let frames: Vec<sfs::Frame> = (0..16)
                .map(|t| {
                    let mut s = scenes::random_sea(seed, 40, 0.12);
                    for w in &mut s.waves {
                        // Deep-water dispersion, ω = √(g k) with g = 9.81 (domain units = m).
                        let k = w.kx.hypot(w.ky);
                        w.phase += (9.81 * k).sqrt() * 0.04 * t as f32;
                    }
                    s.render(176, 144, 1.0, &light, 0.8)
                })
                .collect();
            let one = sfs::estimate_light(&frames[0]).unwrap().light.slant_deg;
            let pooled = sfs::estimate_light_frames(&frames).unwrap().light.slant_deg;
            let gt = scenes::random_sea(seed, 40, 0.12).height_field(176, 144, 1.0, 0.1);
            let params = sfs::SfsParams {
                light,
                ..sfs::SfsParams::default()
            };
            let z = sfs::SfsSolver::new(176, 144, &params)
                .unwrap()
                .solve(&frames[0])
                .unwrap();
            let rel = scenes::relative_rmse(&z, &gt);
            println!(
                "sea {seed} slant {slant}: one frame {one:.2}, 16 frames {pooled:.2}; SfS relative RMSE (true light) {rel:.3}"
            );
            errs1.push((one - slant).abs());
            errs16.push((pooled - slant).abs());
        }
    }
    errs1.sort_by(f32::total_cmp);
    errs16.sort_by(f32::total_cmp);
    println!(
        "median |error|: one frame {:.1}°, 16 frames {:.1}°; worst {:.1}° / {:.1}°",
        errs1[errs1.len() / 2],
        errs16[errs16.len() / 2],
        errs1[errs1.len() - 1],
        errs16[errs16.len() - 1]
    );
}
