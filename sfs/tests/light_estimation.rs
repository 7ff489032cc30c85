//! Light/albedo estimation on rendered frames (issue 3: slant within 5°).

use crate::scenes::{bumps_scene, waves_scene};
use sfs::{Light, estimate_light};

#[test]
fn slant_is_recovered_within_five_degrees() {
    for (name, scene) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for (slant, tilt) in [(30.0f32, 0.0f32), (30.0, 40.0), (45.0, 0.0), (45.0, 40.0)] {
            let img = scene.render(176, 144, 1.0, &Light::new(slant, tilt), 0.8);
            let e = estimate_light(&img).unwrap();
            println!(
                "{name} slant {slant} tilt {tilt}: estimated slant {:.2}, tilt {:.1}, albedo {:.3}",
                e.light.slant_deg, e.light.tilt_deg, e.albedo
            );
            assert!((e.light.slant_deg - slant).abs() <= 5.0, "{name}: {e:?}");
            // The albedo follows from the slant: within 10 %.
            assert!((e.albedo - 0.8).abs() <= 0.08, "{name}: {e:?}");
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
    use crate::scenes::illumination_ramp;
    use sfs::{PreprocessParams, preprocess};
    for (name, scene) in [("waves", waves_scene()), ("bumps", bumps_scene())] {
        for slant in [30.0f32, 45.0] {
            let img = scene.render(176, 144, 1.0, &Light::new(slant, 0.0), 0.8);
            let lit = illumination_ramp(&img, 0.35);
            let raw = estimate_light(&lit).unwrap();
            let e = estimate_light(&preprocess(&lit, &PreprocessParams::default())).unwrap();
            println!(
                "{name} slant {slant} with ramp: raw estimate {:.2}, after preprocessing {:.2}",
                raw.light.slant_deg, e.light.slant_deg
            );
            assert!((e.light.slant_deg - slant).abs() <= 5.0, "{name}: {e:?}");
        }
    }
}
