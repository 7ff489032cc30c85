//! Re-simulating stored target particles: targets written by an earlier run (or an edit) are
//! read back and guide a new fluid, possibly in a deeper or shallower domain and around
//! obstacles (what `fluidrec simulate` does with a result folder).
//!
//! Three rules make stored targets fit the new run:
//! - [`check_depth_layers`]: a changed still depth must hold at least two particle layers
//!   at the targets' spacing.
//! - [`delta_h_shift`] and [`TargetParticles::shift_vertically`]: the targets sit at the `ΔH`
//!   (eq. 3) of the run that made them; every frame moves by the difference between the new
//!   fluid's `ΔH` and that one, so the targets keep their place relative to the water.
//! - [`drop_inside_obstacles`]: targets inside a solid cannot be reached; they are dropped so
//!   the guidance does not pull the fluid into it.
//!
//! # Example
//! ```
//! use guiding::{TargetParticles, check_depth_layers, delta_h_shift, drop_inside_obstacles};
//! use sph_core::{Isometry3, Obstacle, Vec3};
//!
//! // Targets made over water whose ΔH was 0.09 m, one of them inside a ball.
//! let mut targets = TargetParticles {
//!     positions: vec![Vec3::new(0.1, 0.1, 0.09), Vec3::new(0.5, 0.5, 0.09)],
//!     velocities: vec![Vec3::zeros(); 2],
//!     ids: vec![0, 1],
//!     layers: vec![0, 0],
//! };
//! check_depth_layers(0.12, 0.02)?;
//! // The new fluid settled with ΔH = 0.11 m: the targets rise by 2 cm.
//! let shift = delta_h_shift(0.11, 0.09);
//! targets.shift_vertically(shift);
//! let ball = Obstacle::ball(0.05, Isometry3::translation(0.5, 0.5, 0.1))?;
//! let kept = drop_inside_obstacles(targets, &[ball])?;
//! assert_eq!(kept.ids, vec![0]);
//! assert!((kept.positions[0].z - 0.11).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::{GuidingError, TargetParticles};
use sph_core::{Obstacle, Real};

/// Refuse a still depth that holds fewer than two particle layers at `spacing` (the targets'
/// particle spacing), or that is not finite: the fluid of such a domain cannot carry the
/// surface layer and one layer below it.
///
/// # Errors
/// [`GuidingError::InvalidParameter`] named `depth`, saying the least depth that would do.
pub fn check_depth_layers(depth: Real, spacing: Real) -> Result<(), GuidingError> {
    if depth.is_finite() && spacing <= 0.5 * depth {
        Ok(())
    } else {
        Err(GuidingError::InvalidParameter {
            name: "depth",
            reason: format!(
                "{depth} holds fewer than two particle layers at the spacing {spacing} m \
                 (give at least {} m)",
                2.0 * spacing
            ),
        })
    }
}

/// How far stored targets move up (down when negative) to sit over a fluid whose `ΔH` (eq. 3)
/// is `delta_h` when they were made with `recorded_delta_h`: the difference, so each target
/// keeps its height relative to the still level. Apply it with
/// [`TargetParticles::shift_vertically`]; before settling, pass [`crate::GuidedRun::still_level`]
/// as `delta_h` (the level a run started with [`crate::GuidedRun::settle_into_targets`] gets).
pub fn delta_h_shift(delta_h: Real, recorded_delta_h: Real) -> Real {
    delta_h - recorded_delta_h
}

impl TargetParticles {
    /// Move every target up by `dz` (down when negative); velocities, ids and layers are
    /// unchanged. See [`delta_h_shift`].
    pub fn shift_vertically(&mut self, dz: Real) {
        for p in &mut self.positions {
            p.z += dz;
        }
    }
}

/// The targets outside every obstacle, in their order: those inside a solid cannot be
/// reached, and following them would pull the fluid into it. Without obstacles the targets
/// are returned unchanged.
///
/// # Errors
/// [`GuidingError::InvalidTargets`] when there are obstacles and no target is left outside
/// them: there is no water to guide.
pub fn drop_inside_obstacles(
    targets: TargetParticles,
    obstacles: &[Obstacle],
) -> Result<TargetParticles, GuidingError> {
    if obstacles.is_empty() {
        return Ok(targets);
    }
    let positions = &targets.positions;
    let kept = targets.select(|k| !obstacles.iter().any(|o| o.contains(&positions[k])));
    if kept.is_empty() {
        return Err(GuidingError::InvalidTargets(format!(
            "the obstacles cover all {} target particles: there is no water to guide",
            targets.len()
        )));
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use sph_core::{Isometry3, Vec3};

    fn column_targets(points: &[(Real, Real, Real)]) -> TargetParticles {
        let n = points.len();
        TargetParticles {
            positions: points.iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect(),
            velocities: (0..n).map(|k| Vec3::new(k as Real, 0.5, -0.25)).collect(),
            ids: (0..n as u32).map(|k| 3 * k + 1).collect(),
            layers: (0..n).map(|k| (k % 3) as u16).collect(),
        }
    }

    #[test]
    fn two_layers_are_the_least_depth() {
        assert_eq!(check_depth_layers(0.04, 0.02), Ok(()));
        assert_eq!(check_depth_layers(0.5, 0.02), Ok(()));
        for bad in [0.039, 0.0, -1.0, Real::NAN, Real::INFINITY] {
            let err = check_depth_layers(bad, 0.02).unwrap_err();
            assert!(
                matches!(err, GuidingError::InvalidParameter { name: "depth", .. }),
                "{err}"
            );
            assert!(err.to_string().contains("give at least 0.04 m"), "{err}");
        }
        assert!(check_depth_layers(0.1, Real::NAN).is_err());
    }

    #[test]
    fn the_shift_is_the_difference_of_the_levels() {
        assert_eq!(delta_h_shift(0.11, 0.09), 0.11 - 0.09);
        assert_eq!(delta_h_shift(0.09, 0.09), 0.0);
        assert!(delta_h_shift(0.05, 0.09) < 0.0);
    }

    #[test]
    fn targets_inside_an_obstacle_are_dropped_in_order() {
        let targets = column_targets(&[
            (0.1, 0.1, 0.05),
            (0.5, 0.5, 0.1),
            (0.9, 0.9, 0.05),
            (0.52, 0.5, 0.08),
        ]);
        let ball = Obstacle::ball(0.05, Isometry3::translation(0.5, 0.5, 0.1)).unwrap();
        let kept = drop_inside_obstacles(targets.clone(), std::slice::from_ref(&ball)).unwrap();
        assert_eq!(kept, targets.subset(&[0, 2]));
        assert_eq!(drop_inside_obstacles(targets.clone(), &[]), Ok(targets));
    }

    #[test]
    fn obstacles_covering_every_target_are_refused() {
        let targets = column_targets(&[(0.5, 0.5, 0.1), (0.51, 0.5, 0.1)]);
        let ball = Obstacle::ball(0.05, Isometry3::translation(0.5, 0.5, 0.1)).unwrap();
        let err = drop_inside_obstacles(targets, &[ball]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid target particles: the obstacles cover all 2 target particles: there is \
             no water to guide"
        );
    }

    proptest! {
        #[test]
        fn shifting_moves_only_heights(
            points in prop::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0.0f32..0.5), 0..40),
            delta_h in 0.01f32..0.5,
            recorded in 0.01f32..0.5,
        ) {
            let before = column_targets(&points);
            let mut after = before.clone();
            let shift = delta_h_shift(delta_h, recorded);
            after.shift_vertically(shift);
            prop_assert_eq!(&after.velocities, &before.velocities);
            prop_assert_eq!(&after.ids, &before.ids);
            prop_assert_eq!(&after.layers, &before.layers);
            for (a, b) in after.positions.iter().zip(&before.positions) {
                prop_assert_eq!((a.x, a.y), (b.x, b.y));
                prop_assert_eq!(a.z, b.z + shift);
            }
            // A target at the recorded level lands on the new one.
            let mut level = column_targets(&[(0.5, 0.5, recorded)]);
            level.shift_vertically(shift);
            prop_assert!((level.positions[0].z - delta_h).abs() < 1e-5);
        }

        #[test]
        fn kept_targets_are_exactly_those_outside(
            points in prop::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0.0f32..0.5), 1..60),
            centre in (0.0f32..1.0, 0.0f32..1.0, 0.0f32..0.5),
            radius in 0.01f32..0.6,
        ) {
            let targets = column_targets(&points);
            let ball = Obstacle::ball(radius, Isometry3::translation(centre.0, centre.1, centre.2))
                .unwrap();
            let outside: Vec<usize> = (0..targets.len())
                .filter(|&k| !ball.contains(&targets.positions[k]))
                .collect();
            match drop_inside_obstacles(targets.clone(), std::slice::from_ref(&ball)) {
                Ok(kept) => prop_assert_eq!(kept, targets.subset(&outside)),
                Err(e) => {
                    prop_assert!(outside.is_empty());
                    prop_assert!(matches!(e, GuidingError::InvalidTargets(_)));
                }
            }
        }
    }
}
