//! Camera-like frames: albedo/ambient estimation, SfS amplitude, and the tilt-sign confidence.
//! Run: `cargo run -p sfs --release --example camera_eval`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{DirectionalSea, height_std};
use sfs::{
    CameraModel, Frame, Light, SfsParams, SfsSolver, Transfer, estimate_light_frames,
    estimate_shading, render_camera,
};

const COLS: usize = 128;
const ROWS: usize = 96;

fn frames_of(
    sea: &DirectionalSea,
    cam: &CameraModel,
    n: usize,
) -> (Vec<Frame>, Vec<sfs::HeightField>) {
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for t in 0..n {
        let h = sea.heights(0.1 * t as f32, COLS, ROWS, 1.0, 0.1);
        let mut f = render_camera(
            &h,
            &CameraModel {
                seed: cam.seed + t as u64,
                ..cam.clone()
            },
        );
        Transfer::Srgb.decode_in_place(&mut f.data);
        frames.push(f);
        truth.push(h);
    }
    (frames, truth)
}

fn main() {
    let light = Light::new(33.0, 20.0);
    println!("== albedo/ambient estimator, Lambert + ambient + noise, sRGB 8-bit, 16 frames");
    let mut worst = (0.0f32, 0.0f32);
    for seed in 1..5u64 {
        for (rho, a) in [(0.45f32, 0.06f32), (0.6, 0.15), (0.3, 0.02), (0.5, 0.3)] {
            let sea = DirectionalSea::new(seed, 40, (16.0, 100.0), 0.35, 3.1, 0.15);
            let cam = CameraModel {
                read_noise: 0.003,
                ..CameraModel::lambert_with_ambient(light, rho, a)
            };
            let (frames, _) = frames_of(&sea, &cam, 16);
            let e = estimate_shading(&frames, &light).unwrap();
            let mean: f32 = frames.iter().map(Frame::mean).sum::<f32>() / frames.len() as f32;
            let er = (e.albedo - rho) / rho;
            let ea = (e.ambient - a) / mean;
            worst = (worst.0.max(er.abs()), worst.1.max(ea.abs()));
            println!(
                "sea {seed} rho {rho} a {a}: est rho {:.3} ({:+.1} %), a {:.3} ({:+.1} % of mean {:.3}), skew {:.3} kurt {:.2} slope {:.3}",
                e.albedo,
                100.0 * er,
                e.ambient,
                100.0 * ea,
                mean,
                e.skewness,
                e.kurtosis,
                e.slope_rms
            );
        }
    }
    println!(
        "worst |rho error| {:.1} %, worst |a error| {:.1} % of the mean image",
        100.0 * worst.0,
        100.0 * worst.1
    );

    println!("== which camera term hides the darkening signature (sea 1, a = 0.06)");
    for (label, roughness, specular, noise) in [
        ("Lambert, no sheen, no noise", 0.0f32, 0.0f32, 0.0f32),
        ("Oren-Nayar 0.1 only", 0.1, 0.0, 0.0),
        ("sheen 0.02 only", 0.0, 0.02, 0.0),
        ("noise only", 0.0, 0.0, 0.002),
        ("default camera", 0.1, 0.02, 0.002),
    ] {
        let sea = DirectionalSea::new(1, 40, (16.0, 100.0), 0.35, 0.7, 0.15);
        let cam = CameraModel {
            light,
            roughness,
            specular,
            read_noise: noise,
            shot_noise: if noise > 0.0 { 2e-5 } else { 0.0 },
            ..CameraModel::default()
        };
        let (frames, _) = frames_of(&sea, &cam, 16);
        let e = estimate_shading(&frames, &light).unwrap();
        println!(
            "{label}: est a {:.3} rho {:.3} skew {:.3} kurt {:.2} clamped {}",
            e.ambient, e.albedo, e.skewness, e.kurtosis, e.clamped
        );
    }

    println!("== SfS amplitude on camera-like frames (default CameraModel), light given");
    for seed in 1..7u64 {
        let sea = DirectionalSea::new(seed, 40, (16.0, 100.0), 0.35, 0.7, 0.15);
        let cam = CameraModel {
            light,
            seed: 100 * seed,
            ..CameraModel::default()
        };
        let (frames, truth) = frames_of(&sea, &cam, 16);
        let e = estimate_shading(&frames, &light).unwrap();
        let mut ratios = [0.0f32; 3];
        for (i, (ambient, label)) in [
            (e.ambient, "estimated"),
            (0.0, "zero"),
            (cam.ambient, "true"),
        ]
        .into_iter()
        .enumerate()
        {
            let params = SfsParams {
                light,
                ambient,
                ..SfsParams::default()
            };
            let solver = SfsSolver::new(COLS, ROWS, &params).unwrap();
            let mut r = 0.0;
            for (f, h) in frames.iter().zip(&truth) {
                r += height_std(&solver.solve(f).unwrap()) / height_std(h);
            }
            ratios[i] = r / frames.len() as f32;
            let _ = label;
        }
        println!(
            "sea {seed}: est a {:.3} (true {:.3}) rho {:.3}; amplitude ratio std(SfS)/std(true): estimated a {:.3}, a = 0 {:.3}, true a {:.3}",
            e.ambient, cam.ambient, e.albedo, ratios[0], ratios[1], ratios[2]
        );
    }

    println!("== tilt sign confidence, camera-like frames, light estimated");
    for stokes in [0.0f32, 0.08] {
        for seed in 1..7u64 {
            let mut sea = DirectionalSea::new(seed, 40, (16.0, 100.0), 0.35, 0.7, 0.15);
            sea.stokes = stokes;
            let cam = CameraModel {
                light,
                seed: 100 * seed,
                ..CameraModel::default()
            };
            let (frames, truth) = frames_of(&sea, &cam, 16);
            let skew_true = {
                let h = &truth[0];
                let m = h.mean();
                let s = height_std(h);
                h.data.iter().map(|v| ((v - m) / s).powi(3)).sum::<f32>() / h.data.len() as f32
            };
            let e = estimate_light_frames(&frames).unwrap();
            let d = (e.light.tilt_deg - light.tilt_deg + 540.0).rem_euclid(360.0) - 180.0;
            println!(
                "stokes {stokes} sea {seed}: true skew {skew_true:.2}; est slant {:.1} tilt {:.1} (err {d:.0}°); SfS skew {:.3} σ {:.3} conf {:.2} k_eff {:.1} ambiguous {}",
                e.light.slant_deg,
                e.light.tilt_deg,
                e.sign.skewness,
                e.sign.sigma,
                e.sign.confidence,
                e.sign.independent_frames,
                e.sign.ambiguous
            );
        }
    }
}
