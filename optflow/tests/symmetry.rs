//! Invariants that need no ground truth.

use optflow::{HornSchunckParams, horn_schunck};

use crate::synthetic::{Motion, Texture, pair};

const SIZE: (usize, usize) = (160, 128);

#[test]
fn identical_frames_give_zero_flow() {
    let (a, _, _) = pair(
        &Texture::smoothed_noise(11, 2.0, 120),
        Motion::translation(0.0, 0.0),
        SIZE,
    );
    for params in [
        HornSchunckParams::default(),
        HornSchunckParams::single_scale(),
    ] {
        let flow = horn_schunck(&a, &a, &params).unwrap();
        assert!(
            flow.max_magnitude() == 0.0,
            "max |flow| {}",
            flow.max_magnitude()
        );
    }
}

#[test]
fn reversing_the_frames_negates_the_flow() {
    let texture = Texture::smoothed_noise(12, 2.5, 150);
    for motion in [
        Motion::translation(0.6, -0.4),
        Motion::translation(2.5, 1.5),
    ] {
        let (a, b, _) = pair(&texture, motion, SIZE);
        let params = HornSchunckParams::default();
        let forward = horn_schunck(&a, &b, &params).unwrap();
        let backward = horn_schunck(&b, &a, &params).unwrap();
        let negated = optflow::Flow {
            u: backward.u.iter().map(|x| -x).collect(),
            v: backward.v.iter().map(|x| -x).collect(),
            ..backward
        };
        let e = forward.average_endpoint_error(&negated, 16).unwrap();
        assert!(e < 0.03, "{motion:?}: mean |forward + backward| = {e} px");
    }
}

#[test]
fn intensity_range_does_not_matter() {
    // α is scaled to the intensity range: an affine change of both frames changes nothing
    // beyond rounding.
    let (a, b, _) = pair(
        &Texture::smoothed_noise(13, 2.5, 120),
        Motion::translation(0.5, 0.25),
        SIZE,
    );
    let scaled = |img: &optflow::Image| optflow::Image {
        data: img.data.iter().map(|x| 1e-3 * x - 7.0).collect(),
        ..img.clone()
    };
    let params = HornSchunckParams::default();
    let f1 = horn_schunck(&a, &b, &params).unwrap();
    let f2 = horn_schunck(&scaled(&a), &scaled(&b), &params).unwrap();
    let e = f1.average_endpoint_error(&f2, 0).unwrap();
    assert!(e < 1e-3, "{e}");
}

#[test]
fn warm_start_from_the_answer_stays_there() {
    let (a, b, truth) = pair(
        &Texture::smoothed_noise(14, 2.5, 150),
        Motion::translation(1.5, -0.5),
        SIZE,
    );
    let params = HornSchunckParams::default();
    let flow = optflow::horn_schunck_with_initial(&a, &b, &truth, &params).unwrap();
    let e = flow.average_endpoint_error(&truth, 16).unwrap();
    assert!(e < 0.03, "{e}");
}
