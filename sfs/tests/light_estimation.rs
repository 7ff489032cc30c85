//! Light/albedo estimation on rendered frames (issue 3: slant within 5°).

use crate::scenes::waves_scene;
use sfs::{Light, estimate_light};

#[test]
fn slant_is_recovered_within_five_degrees() {
    let scene = waves_scene();
    for (slant, tilt) in [(30.0f32, 0.0f32), (30.0, 40.0), (45.0, 0.0), (45.0, 40.0)] {
        let img = scene.render(176, 144, 1.0, &Light::new(slant, tilt), 0.8);
        let e = estimate_light(&img).unwrap();
        println!(
            "slant {slant} tilt {tilt}: estimated slant {:.2}, tilt {:.1}, albedo {:.3}",
            e.light.slant_deg, e.light.tilt_deg, e.albedo
        );
        assert!((e.light.slant_deg - slant).abs() <= 5.0, "{e:?}");
        // The albedo follows from the slant: within 10 %.
        assert!((e.albedo - 0.8).abs() <= 0.08, "{e:?}");
        // The tilt axis (mod 180°) is within 15° on this roughly isotropic surface.
        let d = (e.light.tilt_deg - tilt).rem_euclid(180.0);
        assert!(d.min(180.0 - d) <= 15.0, "{e:?}");
    }
}
