//! proptest strategies shared by the property tests.

use optflow::{HornSchunckParams, Image};
use proptest::prelude::*;

/// A pair of frames of the same (small) size with arbitrary finite intensities: either smooth
/// random texture or raw values spanning many orders of magnitude.
pub fn frame_pair(min: usize, max: usize) -> impl Strategy<Value = (Image, Image)> {
    (min..=max, min..=max).prop_flat_map(|(w, h)| {
        let n = w * h;
        let values = prop_oneof![
            3 => prop::collection::vec(-1.0f32..1.0, n),
            1 => prop::collection::vec(
                prop_oneof![
                    prop::num::f32::NORMAL,
                    prop::num::f32::ZERO,
                    prop::num::f32::SUBNORMAL,
                ],
                n
            ),
        ];
        (values.clone(), values)
            .prop_map(move |(a, b)| (Image::new(w, h, a).unwrap(), Image::new(w, h, b).unwrap()))
    })
}

/// Valid solver parameters for frames of at least `8 · 2^(levels−1)` pixels with levels ≤ 2.
pub fn params() -> impl Strategy<Value = HornSchunckParams> {
    (
        0.005f32..0.5,
        0.5f32..1.95,
        1usize..=2,
        1usize..=3,
        1usize..=30,
        0.0f32..1.5,
    )
        .prop_map(
            |(alpha, sor_omega, levels, warps, max_iterations, presmoothing_sigma)| {
                HornSchunckParams {
                    alpha,
                    sor_omega,
                    levels,
                    warps,
                    max_iterations,
                    presmoothing_sigma,
                    ..HornSchunckParams::default()
                }
            },
        )
}
