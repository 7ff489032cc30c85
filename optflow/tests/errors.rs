//! Bad input is an error, never a panic.

use optflow::{Flow, FlowError, HornSchunckParams, Image, MIN_LEVEL_SIZE, horn_schunck};

fn frame(w: usize, h: usize) -> Image {
    Image::from_fn(w, h, |x, y| ((x * 7 + y * 13) % 17) as f32)
}

#[test]
fn mismatched_sizes() {
    let err = horn_schunck(
        &frame(64, 48),
        &frame(64, 50),
        &HornSchunckParams::default(),
    );
    assert!(matches!(
        err,
        Err(FlowError::SizeMismatch {
            first_height: 48,
            second_height: 50,
            ..
        })
    ));
}

#[test]
fn buffer_length_must_match_the_size() {
    assert!(matches!(
        Image::new(4, 4, vec![0.0; 15]),
        Err(FlowError::DataLength { len: 15, .. })
    ));
    let bad = Image {
        width: 64,
        height: 64,
        data: vec![0.0; 10],
    };
    let err = horn_schunck(&bad, &frame(64, 64), &HornSchunckParams::default());
    assert!(matches!(err, Err(FlowError::DataLength { .. })));
}

#[test]
fn too_small_for_the_pyramid() {
    let params = HornSchunckParams::default();
    // 4 levels at zoom 0.5 need 8·2³ = 64 px for the coarsest level to keep 8 px.
    let ok = 8 * MIN_LEVEL_SIZE;
    assert!(horn_schunck(&frame(ok, ok), &frame(ok, ok), &params).is_ok());
    let err = horn_schunck(&frame(40, 100), &frame(40, 100), &params);
    match err {
        Err(FlowError::TooSmall {
            coarsest_width,
            levels: 4,
            ..
        }) => assert_eq!(coarsest_width, 5),
        other => panic!("{other:?}"),
    }
    // Single scale needs only one level.
    let single = HornSchunckParams::single_scale();
    assert!(horn_schunck(&frame(8, 8), &frame(8, 8), &single).is_ok());
    assert!(matches!(
        horn_schunck(&frame(7, 8), &frame(7, 8), &single),
        Err(FlowError::TooSmall { .. })
    ));
    assert!(matches!(
        horn_schunck(&frame(0, 0), &frame(0, 0), &single),
        Err(FlowError::TooSmall { .. })
    ));
}

#[test]
fn non_finite_input() {
    let a = frame(64, 64);
    let mut b = frame(64, 64);
    b.data[3 * 64 + 5] = f32::NAN;
    let err = horn_schunck(&a, &b, &HornSchunckParams::default());
    assert!(matches!(
        err,
        Err(FlowError::NonFinite {
            frame: 1,
            x: 5,
            y: 3
        })
    ));
    let mut c = frame(64, 64);
    c.data[0] = f32::INFINITY;
    assert!(matches!(
        horn_schunck(&c, &a, &HornSchunckParams::default()),
        Err(FlowError::NonFinite { frame: 0, .. })
    ));
}

#[test]
fn invalid_parameters_are_named() {
    let a = frame(64, 64);
    let base = HornSchunckParams::default();
    let cases: Vec<(&str, HornSchunckParams)> = vec![
        (
            "alpha",
            HornSchunckParams {
                alpha: 0.0,
                ..base.clone()
            },
        ),
        (
            "alpha",
            HornSchunckParams {
                alpha: f32::NAN,
                ..base.clone()
            },
        ),
        (
            "tolerance",
            HornSchunckParams {
                tolerance: -1.0,
                ..base.clone()
            },
        ),
        (
            "max_iterations",
            HornSchunckParams {
                max_iterations: 0,
                ..base.clone()
            },
        ),
        (
            "levels",
            HornSchunckParams {
                levels: 0,
                ..base.clone()
            },
        ),
        (
            "zoom",
            HornSchunckParams {
                zoom: 1.0,
                ..base.clone()
            },
        ),
        (
            "zoom",
            HornSchunckParams {
                zoom: f32::NAN,
                ..base.clone()
            },
        ),
        (
            "warps",
            HornSchunckParams {
                warps: 0,
                ..base.clone()
            },
        ),
        (
            "sor_omega",
            HornSchunckParams {
                sor_omega: 2.0,
                ..base.clone()
            },
        ),
        (
            "presmoothing_sigma",
            HornSchunckParams {
                presmoothing_sigma: f32::INFINITY,
                ..base.clone()
            },
        ),
    ];
    for (name, params) in cases {
        match horn_schunck(&a, &a, &params) {
            Err(FlowError::InvalidParameter { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: {other:?}"),
        }
    }
    // Absurd level counts are reported as too small, not as an overflow.
    let many = HornSchunckParams {
        levels: usize::MAX,
        ..base
    };
    assert!(matches!(
        horn_schunck(&a, &a, &many),
        Err(FlowError::TooSmall { .. })
    ));
}

#[test]
fn extreme_but_valid_parameters_do_not_panic() {
    let a = frame(64, 64);
    let b = Image::from_fn(64, 64, |x, y| ((x * 5 + y * 11) % 17) as f32);
    for params in [
        HornSchunckParams {
            presmoothing_sigma: 1e30,
            ..HornSchunckParams::default()
        },
        HornSchunckParams {
            alpha: 1e30,
            ..HornSchunckParams::default()
        },
        HornSchunckParams {
            alpha: 1e-30,
            ..HornSchunckParams::default()
        },
        HornSchunckParams {
            zoom: 0.99,
            levels: 10,
            ..HornSchunckParams::default()
        },
        HornSchunckParams {
            zoom: 0.125,
            levels: 2,
            ..HornSchunckParams::default()
        },
        HornSchunckParams {
            tolerance: 0.0,
            max_iterations: 3,
            ..HornSchunckParams::default()
        },
    ] {
        let flow = horn_schunck(&a, &b, &params).unwrap();
        assert!(
            flow.u.iter().chain(&flow.v).all(|x| x.is_finite()),
            "{params:?}"
        );
    }
}

#[test]
fn initial_flow_must_match() {
    let a = frame(64, 64);
    let params = HornSchunckParams::default();
    let wrong = Flow::zeros(32, 64);
    assert!(matches!(
        optflow::horn_schunck_with_initial(&a, &a, &wrong, &params),
        Err(FlowError::SizeMismatch { .. })
    ));
    let mut nan = Flow::zeros(64, 64);
    nan.u[0] = f32::NAN;
    assert!(matches!(
        optflow::horn_schunck_with_initial(&a, &a, &nan, &params),
        Err(FlowError::InvalidParameter {
            name: "initial",
            ..
        })
    ));
}

#[test]
fn errors_have_messages() {
    let err = horn_schunck(
        &frame(64, 48),
        &frame(64, 50),
        &HornSchunckParams::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("64×48"), "{err}");
}
