//! Issue 36's static tilt: on Lambertian linear frames of a few long travelling waves, with the
//! light and the albedo given, does the time-mean of the SfS heights carry a plane that the
//! truth's does not? Reports, per variant, the plane of the time-mean heights (its RMS over the
//! frame, over the waves' σ) for the SfS and the truth, and the error over σ raw, with each
//! frame's own plane removed, and with the time-mean's plane removed; the albedo's offset
//! fitted per frame, or the video's static offset (the mean of the frames' own, as
//! `sfs::static_offset` gives the pipeline).
//! Run: `cargo run -p sfs --release --example static_tilt [frames] [cols] [rows]`
#[path = "../tests/scenes.rs"]
mod scenes;

use scenes::{few_long_waves, level_removed_error as error, sequence_std};
use sfs::{
    IlluminationCorrection, Light, PreprocessParams, SequencePreprocessor, SfsParams, SfsSolver,
    SpreadSample, TimeMeanPlane, static_offset,
};

/// RMS over a `cols × rows` frame of a plane of `slopes` (height per pixel).
fn tilt_rms(slopes: [f64; 2], cols: usize, rows: usize) -> f64 {
    // The variance of a centred pixel index across n pixels is (n² − 1) / 12.
    let var = |n: usize| ((n * n) as f64 - 1.0) / 12.0;
    (slopes[0].powi(2) * var(cols) + slopes[1].powi(2) * var(rows)).sqrt()
}

fn main() {
    let arg = |i: usize, d: usize| {
        std::env::args()
            .nth(i)
            .map_or(d, |s| s.parse().expect("a number"))
    };
    let (frames, cols, rows) = (arg(1, 12), arg(2, 176), arg(3, 144));
    let (width, depth, fps, albedo) = (1.0f32, 0.1f32, 25.0f32, 0.8f32);
    let surface_at = |t: f32| few_long_waves(t, depth);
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
        let per_frame_offset = SfsSolver::new(cols, rows, &params).expect("solver");
        let (mut truth, mut rendered) = (Vec::new(), Vec::new());
        for k in 0..frames {
            let s = surface_at(k as f32 / fps);
            truth.push(s.height_field(cols, rows, width, depth));
            rendered.push(s.render(cols, rows, width, &light, albedo));
        }
        // The pipeline's offset with a given albedo: the video's static one, the mean of the
        // frames' own, over the spread sample (the frames are linear renders: no
        // preprocessing).
        let mut sample = SpreadSample::for_static_tilt(&rendered[0]);
        rendered.iter().for_each(|f| sample.offer(f));
        let untouched = SequencePreprocessor::fit(
            &rendered[0],
            &PreprocessParams {
                illumination: IlluminationCorrection::None,
                lowpass_sigma_px: 0.0,
                despeckle: false,
                ..PreprocessParams::default()
            },
        );
        let offset = static_offset(&sample, &untouched, &per_frame_offset).expect("offset");
        let with_static_offset = SfsSolver::new(
            cols,
            rows,
            &SfsParams {
                offset: Some(offset),
                ..params.clone()
            },
        )
        .expect("solver");
        for (offset_name, solver) in [
            ("offset per frame", &per_frame_offset),
            (
                "the video's static offset (the pipeline's)",
                &with_static_offset,
            ),
        ] {
            let sfs: Vec<_> = rendered
                .iter()
                .map(|f| solver.solve(f).expect("solve"))
                .collect();
            let std = sequence_std(&truth);
            let (mut mean_sfs, mut mean_truth) =
                (TimeMeanPlane::default(), TimeMeanPlane::default());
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
                "{name}, {offset_name}: time-mean plane / σ: SfS {:.3}, truth {:.3}; error / σ: raw \
             {:.3}, each frame's plane removed {:.3}, the time-mean's plane removed {:.3}",
                tilt_rms(mean_sfs.slopes(), cols, rows) / std,
                tilt_rms(mean_truth.slopes(), cols, rows) / std,
                raw / n,
                per_frame / n,
                static_removed / n
            );
        }
    }
}
