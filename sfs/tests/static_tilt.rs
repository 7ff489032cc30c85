//! Issue 36's static tilt: with the light and the albedo given, a few long travelling waves
//! come out of shape from shading with a plane that stays the same in every frame. Removing the
//! plane of the time-mean heights of a spread sample (`TimeMeanPlane::of_sample`) must do as
//! well as removing each frame's own plane (which would also remove real long waves), and
//! better than keeping it.

use crate::scenes::{Surface, Wave};
use sfs::{
    Frame, HeightField, Light, MeanFrame, PreprocessParams, SequencePreprocessor, SfsParams,
    SfsSolver, SpreadSample, TimeMeanPlane,
};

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

#[test]
fn the_time_mean_plane_of_a_spread_sample_levels_a_few_long_waves() {
    let (cols, rows, frames) = (88, 72, 12);
    let (width, depth, fps, albedo) = (1.0f32, 0.1f32, 25.0f32, 0.8f32);
    let light = Light::new(20.0, 30.0);
    let surface = |t: f32| Surface {
        waves: [
            (0.35f32, 0.006f32, 0.3f32),
            (0.2, 0.004, 1.9),
            (0.13, 0.003, 3.6),
        ]
        .iter()
        .map(|&(lambda, amp, dir)| {
            let k = std::f32::consts::TAU / lambda;
            let omega = (9.81 * k * (k * depth).tanh()).sqrt();
            Wave {
                amp,
                kx: k * dir.cos(),
                ky: k * dir.sin(),
                phase: dir - omega * t,
            }
        })
        .collect(),
        bumps: vec![],
    };
    let truth: Vec<HeightField> = (0..frames)
        .map(|k| surface(k as f32 / fps).height_field(cols, rows, width, depth))
        .collect();
    let images: Vec<Frame> = (0..frames)
        .map(|k| surface(k as f32 / fps).render(cols, rows, width, &light, albedo))
        .collect();
    // The pipeline's passes: the mean frame and the spread sample, then the solves.
    let mut mean = MeanFrame::default();
    let mut sample = SpreadSample::for_static_tilt(&images[0]);
    for f in &images {
        mean.add(f);
        sample.offer(f);
    }
    let pre = SequencePreprocessor::fit(&mean.mean().unwrap(), &PreprocessParams::default());
    let params = SfsParams {
        light,
        albedo: Some(albedo),
        width,
        depth,
        ..SfsParams::default()
    };
    let solver = SfsSolver::new(cols, rows, &params).unwrap();
    let plane = TimeMeanPlane::of_sample(&sample, &pre, &solver, depth).unwrap();
    assert_eq!(plane.frames(), frames);
    let std = {
        let d: Vec<f64> = truth
            .iter()
            .flat_map(|t| {
                let m = t.mean() as f64;
                t.data.iter().map(move |&z| z as f64 - m)
            })
            .collect();
        (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (mut kept, mut own, mut levelled) = (0.0, 0.0, 0.0);
    for (image, t) in images.iter().zip(&truth) {
        let h = solver.solve(&pre.apply(image)).unwrap();
        kept += error(&h, t, std);
        let mut per_frame = h.clone();
        per_frame.subtract_plane(h.plane_slopes());
        own += error(&per_frame, t, std);
        let mut l = h.clone();
        plane.level(&mut l);
        levelled += error(&l, t, std);
    }
    let n = frames as f64;
    let (kept, own, levelled) = (kept / n, own / n, levelled / n);
    eprintln!(
        "error / σ: plane kept {kept:.3}, each frame's removed {own:.3}, time-mean's removed {levelled:.3}"
    );
    assert!(levelled <= own + 0.03, "{levelled} vs {own}");
    assert!(levelled < kept - 0.05, "{levelled} vs {kept}");
}
