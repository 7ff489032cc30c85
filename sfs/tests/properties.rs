//! Invariants under random inputs (proptest).

use proptest::prelude::*;
use sfs::frame::natural_cmp;
use sfs::preprocess::gaussian_blur;
use sfs::{Frame, FrameSelection, HeightField, Light, SfsParams, SfsSolver, render_lambertian};

fn small_frame() -> impl Strategy<Value = Frame> {
    (5usize..12, 5usize..10).prop_flat_map(|(w, h)| {
        prop::collection::vec(0.05f32..1.0, w * h).prop_map(move |data| Frame {
            width: w,
            height: h,
            data,
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn solution_mean_is_the_depth(frame in small_frame(), depth in -1.0f32..1.0, slant in 10f32..70.0, tilt in -180f32..180.0) {
        let params = SfsParams { light: Light::new(slant, tilt), depth, ..SfsParams::default() };
        let z = SfsSolver::new(frame.width, frame.height, &params).unwrap().solve(&frame).unwrap();
        prop_assert!(z.data.iter().all(|v| v.is_finite()));
        prop_assert!((z.mean() - depth).abs() < 1e-5);
    }

    #[test]
    fn brightness_scale_does_not_change_the_calibrated_solution(frame in small_frame(), k in 0.3f32..1.0) {
        // With the albedo calibrated, a global brightness factor is absorbed by the albedo.
        let params = SfsParams::default();
        let s = SfsSolver::new(frame.width, frame.height, &params).unwrap();
        let a = s.solve(&frame).unwrap();
        let scaled = Frame { data: frame.data.iter().map(|v| v * k).collect(), ..frame.clone() };
        let b = s.solve(&scaled).unwrap();
        for (x, y) in a.data.iter().zip(&b.data) {
            prop_assert!((x - y).abs() < 1e-4 * (1.0 + x.abs()));
        }
    }

    #[test]
    fn batch_parallel_equals_serial_and_single_solves(frames in prop::collection::vec(prop::collection::vec(0.05f32..1.0, 8 * 6), 1..5)) {
        let frames: Vec<Frame> = frames.into_iter().map(|data| Frame { width: 8, height: 6, data }).collect();
        let s = SfsSolver::new(8, 6, &SfsParams::default()).unwrap();
        let serial = s.solve_batch(&frames, false).unwrap();
        let parallel = s.solve_batch(&frames, true).unwrap();
        prop_assert_eq!(&serial, &parallel);
        for (f, sol) in frames.iter().zip(&serial) {
            prop_assert_eq!(&s.solve_detailed(f).unwrap(), sol);
        }
    }

    #[test]
    fn render_is_bounded_and_flat_is_uniform(h in 0.0f32..1.0, slant in 0f32..80.0, albedo in 0.0f32..1.0) {
        let flat = HeightField::from_fn(6, 5, 0.1, |_, _| h);
        let f = render_lambertian(&flat, &Light::new(slant, 30.0), albedo);
        let expected = albedo * slant.to_radians().cos();
        prop_assert!(f.data.iter().all(|v| (v - expected).abs() < 1e-5));
    }

    #[test]
    fn blur_keeps_values_within_the_input_range(frame in small_frame(), sigma in 0.3f32..4.0) {
        let b = gaussian_blur(&frame, sigma);
        let lo = frame.data.iter().cloned().fold(f32::MAX, f32::min);
        let hi = frame.data.iter().cloned().fold(f32::MIN, f32::max);
        prop_assert!(b.data.iter().all(|&v| v >= lo - 1e-5 && v <= hi + 1e-5));
    }

    #[test]
    fn natural_order_is_antisymmetric_and_numeric(a in 0u32..5000, b in 0u32..5000, p in "[a-z]{0,3}") {
        let (x, y) = (format!("{p}{a}.png"), format!("{p}{b}.png"));
        prop_assert_eq!(natural_cmp(&x, &y), a.cmp(&b));
        prop_assert_eq!(natural_cmp(&x, &y), natural_cmp(&y, &x).reverse());
    }

    #[test]
    fn selection_matches_its_definition(start in 0usize..10, len in 0usize..20, step in 0usize..5, i in 0usize..40) {
        let s = FrameSelection { start, end: Some(start + len), step };
        let st = step.max(1);
        let expected = i >= start && i < start + len && (i - start) % st == 0;
        prop_assert_eq!(s.contains(i), expected);
    }

    /// A selection fits an input of `frames` frames when it starts on one, ends within them,
    /// and a stride above 1 keeps at least two.
    #[test]
    fn selection_check_matches_the_frames_it_keeps(start in 0usize..12, len in 1usize..20, open in any::<bool>(), step in 0usize..6, frames in 1usize..25) {
        let end = (!open).then_some(start + len);
        let s = FrameSelection { start, end, step };
        let kept = (0..frames.max(start + len)).filter(|&i| s.contains(i)).count();
        let fits = start < frames
            && end.is_none_or(|e| e <= frames)
            && (step <= 1 || (0..frames).filter(|&i| s.contains(i)).count() >= 2);
        prop_assert_eq!(s.check(frames).is_ok(), fits, "kept {}", kept);
    }
}

#[test]
fn inconsistent_frames_do_not_panic() {
    use sfs::{PreprocessParams, preprocess};
    let bad = Frame {
        width: 10,
        height: 10,
        data: vec![0.5; 37],
    };
    assert_eq!(preprocess(&bad, &PreprocessParams::default()), bad);
    assert_eq!(gaussian_blur(&bad, 2.0), bad);
    let s = SfsSolver::new(10, 10, &SfsParams::default()).unwrap();
    let e = s.solve(&bad).unwrap_err();
    assert!(e.to_string().contains("37 values for 10×10"), "{e}");
    assert!(sfs::estimate_light(&bad).is_err());
}
