//! Issue 36's static tilt: with the light and the albedo given, a few long travelling waves
//! came out of shape from shading with a plane that stayed the same in every frame (the mean
//! brightness fixed the mean slope). The solver now fits an offset with a given albedo, so the
//! heights must be as level as with each frame's own plane removed (which would also remove
//! real long waves), and removing the plane of the time-mean heights of a spread sample
//! (`TimeMeanPlane::of_sample`) must then cost nothing.

use crate::scenes::{few_long_waves, level_removed_error as error, sequence_std};
use sfs::{
    Frame, HeightField, Light, MeanFrame, PreprocessParams, SequencePreprocessor, SfsParams,
    SfsSolver, SpreadSample, TimeMeanPlane,
};

#[test]
fn a_given_albedo_leaves_no_static_tilt_on_a_few_long_waves() {
    let (cols, rows, frames) = (88, 72, 12);
    let (width, depth, fps, albedo) = (1.0f32, 0.1f32, 25.0f32, 0.8f32);
    let light = Light::new(20.0, 30.0);
    let surface = |t: f32| few_long_waves(t, depth);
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
    let std = sequence_std(&truth);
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
    assert!(kept <= own + 0.03, "{kept} vs {own}");
    assert!(levelled <= kept + 0.01, "{levelled} vs {kept}");
}
