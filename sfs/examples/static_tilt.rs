//! Issue 36's static tilt: on Lambertian linear frames of a few long travelling waves, with the
//! light and the albedo given, does the time-mean of the SfS heights carry a plane that the
//! truth's does not? Reports, per variant, the plane of the time-mean heights (its RMS over the
//! frame, over the waves' σ) for the SfS and the truth, and the error over σ raw, with each
//! frame's own plane removed, and with the time-mean's plane removed.
//! Run: `cargo run -p sfs --release --example static_tilt [frames] [cols] [rows]`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{Surface, Wave};
use sfs::{HeightField, Light, SfsParams, SfsSolver, TimeMeanPlane};

/// RMS over a `cols × rows` frame of a plane of `slopes` (height per pixel).
fn tilt_rms(slopes: [f64; 2], cols: usize, rows: usize) -> f64 {
    // The variance of a centred pixel index across n pixels is (n² − 1) / 12.
    let var = |n: usize| ((n * n) as f64 - 1.0) / 12.0;
    (slopes[0].powi(2) * var(cols) + slopes[1].powi(2) * var(rows)).sqrt()
}

/// RMS of `a − b` with both means removed, over `std`.
fn error(a: &HeightField, b: &HeightField, std: f64) -> f64 {
    let (ma, mb) = (a.mean() as f64, b.mean() as f64);
    let e: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| ((x as f64 - ma) - (y as f64 - mb)).powi(2))
        .sum();
    (e / a.data.len() as f64).sqrt() / std
}

fn main() {
    let arg = |i: usize, d: usize| {
        std::env::args()
            .nth(i)
            .map_or(d, |s| s.parse().expect("a number"))
    };
    let (frames, cols, rows) = (arg(1, 12), arg(2, 176), arg(3, 144));
    let (width, depth, fps, albedo) = (1.0f32, 0.1f32, 25.0f32, 0.8f32);
    // Three travelling waves of 0.13–0.35 m (issue 36), slopes ~0.1 each.
    let waves = [
        (0.35f32, 0.006f32, 0.3f32),
        (0.2, 0.004, 1.9),
        (0.13, 0.003, 3.6),
    ];
    let surface_at = |t: f32| Surface {
        waves: waves
            .iter()
            .map(|&(lambda, amp, dir)| {
                let k = 2.0 * std::f32::consts::PI / lambda;
                let omega = (9.81 * k * (k * depth).tanh()).sqrt();
                Wave {
                    amp,
                    kx: k * dir.cos(),
                    ky: k * dir.sin(),
                    phase: -omega * t + dir,
                }
            })
            .collect(),
        bumps: vec![],
    };
    let defaults = SfsParams::default();
    let newton = SfsParams {
        newton_iterations: 3,
        refinement_iterations: 3,
        ..SfsParams::default()
    };
    for (name, light, base) in [
        (
            "light slant 45°, tilt 30°",
            Light::new(45.0, 30.0),
            &defaults,
        ),
        (
            "the same, 3 Newton + 3 refinement steps",
            Light::new(45.0, 30.0),
            &newton,
        ),
        (
            "light slant 45°, tilt 120°",
            Light::new(45.0, 120.0),
            &defaults,
        ),
        (
            "light slant 20°, tilt 30°",
            Light::new(20.0, 30.0),
            &defaults,
        ),
        (
            "the same, 3 Newton + 3 refinement steps",
            Light::new(20.0, 30.0),
            &newton,
        ),
    ] {
        let params = SfsParams {
            light,
            albedo: Some(albedo),
            width,
            depth,
            ..base.clone()
        };
        let solver = SfsSolver::new(cols, rows, &params).expect("solver");
        let (mut truth, mut sfs) = (Vec::new(), Vec::new());
        for k in 0..frames {
            let s = surface_at(k as f32 / fps);
            truth.push(s.height_field(cols, rows, width, depth));
            let frame = s.render(cols, rows, width, &light, albedo);
            sfs.push(solver.solve(&frame).expect("solve"));
        }
        let std = {
            let all: Vec<f64> = truth
                .iter()
                .flat_map(|t| {
                    let m = t.mean() as f64;
                    t.data.iter().map(move |&z| z as f64 - m)
                })
                .collect();
            (all.iter().map(|d| d * d).sum::<f64>() / all.len() as f64).sqrt()
        };
        let (mut mean_sfs, mut mean_truth) = (TimeMeanPlane::default(), TimeMeanPlane::default());
        for (s, t) in sfs.iter().zip(&truth) {
            mean_sfs.add(s).expect("one size");
            mean_truth.add(t).expect("one size");
        }
        let (mut raw, mut per_frame, mut static_removed) = (0.0, 0.0, 0.0);
        for (s, t) in sfs.iter().zip(&truth) {
            raw += error(s, t, std);
            let mut own = s.clone();
            own.subtract_plane(s.plane_slopes());
            per_frame += error(&own, t, std);
            let mut levelled = s.clone();
            mean_sfs.level(&mut levelled);
            static_removed += error(&levelled, t, std);
        }
        let n = frames as f64;
        println!(
            "{name}: time-mean plane / σ: SfS {:.3}, truth {:.3}; error / σ: raw {:.3}, each \
             frame's plane removed {:.3}, the time-mean's plane removed {:.3}",
            tilt_rms(mean_sfs.slopes(), cols, rows) / std,
            tilt_rms(mean_truth.slopes(), cols, rows) / std,
            raw / n,
            per_frame / n,
            static_removed / n
        );
    }
}
