//! Light/albedo estimation on rendered frames (issue 3: slant within 5°).

use crate::scenes::{bumps_scene, random_sea, waves_scene};
use sfs::{
    GlossyModel, Light, estimate_light, estimate_light_frames, estimate_light_frames_at_slant,
};

/// Frames of a moving isotropic sea (deep-water dispersion), lit by `light`.
fn moving_sea(seed: u64, light: &Light, frames: usize) -> Vec<sfs::Frame> {
    (0..frames)
        .map(|t| {
            let mut s = random_sea(seed, 40, 0.12);
            for w in &mut s.waves {
                let k = w.kx.hypot(w.ky);
                w.phase += (9.81 * k).sqrt() * 0.04 * t as f32;
            }
            s.render(176, 144, 1.0, light, 0.8)
        })
        .collect()
}

#[test]
fn slant_is_recovered_within_five_degrees_from_a_moving_sea() {
    // The estimator's prior: isotropic, near-Gaussian slopes. One frame holds few independent
    // waves (single-frame estimates scatter by ~6°); pooling 16 frames of the moving sea
    // removes that scatter (measured worst case 1.8° over 16 seas, `examples/sea.rs`).
    for (seed, slant, tilt) in [(1u64, 30.0f32, 30.0f32), (2, 45.0, 60.0), (7, 30.0, -150.0)] {
        let frames = moving_sea(seed, &Light::new(slant, tilt), 16);
        let e = estimate_light_frames(&frames).unwrap();
        let single = estimate_light(&frames[0]).unwrap();
        println!(
            "sea {seed} slant {slant} tilt {tilt}: pooled slant {:.2} (one frame {:.2}), tilt {:.1}, albedo {:.3}",
            e.light.slant_deg, single.light.slant_deg, e.light.tilt_deg, e.albedo
        );
        assert!(
            (e.light.slant_deg - slant).abs() <= 3.0,
            "sea {seed}: {e:?}"
        );
        assert!((e.albedo - 0.8).abs() <= 0.04, "sea {seed}: {e:?}");
        // Tilt axis (mod 180°): 40 fixed wave directions are not perfectly isotropic, so the
        // structure tensor's axis is only good to ~20°.
        let d = (e.light.tilt_deg - tilt).rem_euclid(180.0);
        assert!(d.min(180.0 - d) <= 25.0, "sea {seed}: {e:?}");
    }
}

#[test]
fn slant_is_near_on_the_fixed_wave_and_bump_scenes() {
    // Far from the isotropic-Gaussian prior (five waves; three bumps): looser, 8°.
    for (name, scene) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for (slant, tilt) in [(30.0f32, 0.0f32), (30.0, 40.0), (45.0, 0.0), (45.0, 40.0)] {
            let img = scene.render(176, 144, 1.0, &Light::new(slant, tilt), 0.8);
            let e = estimate_light(&img).unwrap();
            println!(
                "{name} slant {slant} tilt {tilt}: estimated slant {:.2}, tilt {:.1}, albedo {:.3}",
                e.light.slant_deg, e.light.tilt_deg, e.albedo
            );
            assert!((e.light.slant_deg - slant).abs() <= 8.0, "{name}: {e:?}");
        }
    }
}

#[test]
fn tilt_axis_is_found_on_a_roughly_isotropic_surface() {
    // The tilt is only defined mod 180° by shading (z under τ looks like −z under τ + 180°).
    let scene = waves_scene();
    for tilt in [0.0f32, 40.0] {
        let img = scene.render(176, 144, 1.0, &Light::new(45.0, tilt), 0.8);
        let e = estimate_light(&img).unwrap();
        let d = (e.light.tilt_deg - tilt).rem_euclid(180.0);
        assert!(d.min(180.0 - d) <= 15.0, "{e:?}");
    }
}

/// The bump scene, drifting, as glossy water at `roughness` (matte for `None`) under the sun
/// at slant 40°, tilt `tilt` (sRGB 8-bit with noise), read as the pipeline reads frames:
/// decoded to linear light and preprocessed.
fn bumps_as_water(roughness: Option<f32>, tilt: f32) -> Vec<sfs::Frame> {
    (0..8)
        .map(|t| {
            let mut s = bumps_scene();
            for b in &mut s.bumps {
                b.x += 0.01 * t as f32;
            }
            let model = GlossyModel {
                light: Light::new(40.0, tilt),
                roughness: roughness.unwrap_or(0.45),
                seed: t,
                ..GlossyModel::default()
            };
            let model = if roughness.is_some() {
                model
            } else {
                model.matte()
            };
            let mut f = sfs::render_glossy(&s.height_field(176, 144, 1.0, 0.1), &model);
            sfs::Transfer::Srgb.decode_in_place(&mut f.data);
            sfs::preprocess(&f, &sfs::PreprocessParams::default())
        })
        .collect()
}

fn glossy_bumps(roughness: f32, tilt: f32) -> Vec<sfs::Frame> {
    bumps_as_water(Some(roughness), tilt)
}

#[test]
fn with_the_slant_given_glossy_frames_give_the_suns_tilt_and_sign() {
    // Glossy frames fit no Lambertian slant (the free estimate ends at its 85° bound); with
    // the sun's slant given the tilt comes from the structure tensor and its sign from the
    // vote on Gaussianised frames, which the glitter's image skewness does not sway.
    for roughness in [0.45f32, 0.7] {
        for tilt in [0.0f32, 120.0] {
            let frames = glossy_bumps(roughness, tilt);
            let free = estimate_light_frames(&frames).unwrap();
            let e = estimate_light_frames_at_slant(&frames, 40.0).unwrap();
            println!(
                "roughness {roughness} tilt {tilt}: free slant {:.1} tilt {:.1}; at 40°: tilt {:.1} \
                 (confidence {:.2})",
                free.light.slant_deg, free.light.tilt_deg, e.light.tilt_deg, e.sign.confidence
            );
            assert_eq!(e.light.slant_deg, 40.0);
            let d = (e.light.tilt_deg - tilt).rem_euclid(360.0);
            // Three bumps are far from isotropic: the axis is good to ~30° (as for matte bumps).
            assert!(d.min(360.0 - d) <= 30.0, "roughness {roughness}: {e:?}");
        }
    }
    for bad in [0.0f32, 89.5, f32::NAN] {
        assert!(estimate_light_frames_at_slant(&glossy_bumps(0.45, 0.0), bad).is_err());
    }
}

#[test]
fn tilt_sign_follows_positive_bumps() {
    // Positive Gaussian bumps: the positive-skewness prior picks the right sign.
    let scene = crate::scenes::Surface {
        waves: vec![],
        bumps: vec![
            crate::scenes::Bump {
                amp: 0.006,
                x: 0.3,
                y: 0.4,
                sigma: 0.06,
            },
            crate::scenes::Bump {
                amp: 0.005,
                x: 0.7,
                y: 0.6,
                sigma: 0.05,
            },
            crate::scenes::Bump {
                amp: 0.004,
                x: 0.55,
                y: 0.25,
                sigma: 0.05,
            },
        ],
    };
    let img = scene.render(176, 144, 1.0, &Light::new(40.0, 30.0), 0.8);
    let e = estimate_light(&img).unwrap();
    let d = (e.light.tilt_deg - 30.0).rem_euclid(360.0);
    assert!(d.min(360.0 - d) <= 30.0, "{e:?}");
}

#[test]
fn slant_survives_an_illumination_ramp_after_preprocessing() {
    // A ±35 % ramp ruins the raw moments; after the default preprocessing the estimate is
    // within 4° of the estimate on the evenly lit frame.
    use crate::scenes::illumination_ramp;
    use sfs::{PreprocessParams, preprocess};
    for (name, scene) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for slant in [30.0f32, 45.0] {
            let img = scene.render(176, 144, 1.0, &Light::new(slant, 0.0), 0.8);
            let clean = estimate_light(&img).unwrap().light.slant_deg;
            let lit = illumination_ramp(&img, 0.35);
            let raw = estimate_light(&lit).unwrap().light.slant_deg;
            let e = estimate_light(&preprocess(&lit, &PreprocessParams::default())).unwrap();
            println!(
                "{name} slant {slant}: clean {clean:.2}, ramp raw {raw:.2}, ramp preprocessed {:.2}",
                e.light.slant_deg
            );
            assert!((e.light.slant_deg - clean).abs() <= 4.0, "{name}: {e:?}");
            assert!((raw - slant).abs() > 10.0, "the ramp should matter: {raw}");
        }
    }
}

#[test]
fn empty_frame_list_is_an_error() {
    let e = estimate_light_frames(&[]).unwrap_err();
    assert!(e.to_string().contains("no frame"), "{e}");
}

#[test]
fn glossy_frames_without_a_sun_give_it_from_their_glitter() {
    // The sun at slant 40°: with nothing known of it but its tilt, the least steep effective
    // light that matches the glitter is near the one read with the sun given; matte frames
    // show no lobe at any slant.
    for tilt in [0.0f32, 120.0] {
        let frames = glossy_bumps(0.45, tilt);
        let given = sfs::estimate_glossy(&frames, Light::new(40.0, tilt), 0.45, 0.02, 0.0).unwrap();
        let inferred = sfs::infer_glossy_sun(&frames, tilt, 0.45, 0.02, 0.0).unwrap();
        println!(
            "tilt {tilt}: sun inferred at {:.1}°, effective {:.1}° (with the sun given {:.1}°)",
            inferred.model.light.slant_deg,
            inferred.effective.light.slant_deg,
            given.effective.light.slant_deg
        );
        assert!(
            (inferred.effective.light.slant_deg - given.effective.light.slant_deg).abs() < 5.0,
            "{inferred:?} against {given:?}"
        );
    }
    let matte = bumps_as_water(None, 0.0);
    assert!(sfs::infer_glossy_sun(&matte, 0.0, 0.45, 0.02, 0.0).is_none());
}
