//! Obstacle meshes as people have them: any triangle soup either becomes an obstacle whose
//! inside test and clamp answer at once, or is refused with a reason. It never panics.

use proptest::prelude::*;
use sph_core::{Isometry3, Obstacle, Point3, Real, Vec3};

/// Soups of up to 40 triangles over up to 12 vertices on a coarse lattice, so that repeated
/// vertices, shared edges, degenerate and duplicate faces are all common.
fn soup() -> impl Strategy<Value = (Vec<Point3>, Vec<[u32; 3]>)> {
    (3usize..12).prop_flat_map(|n| {
        (
            prop::collection::vec(
                (0u8..3, 0u8..3, 0u8..3)
                    .prop_map(|(x, y, z)| Point3::new(x as Real, y as Real, z as Real) * 0.5),
                n,
            ),
            prop::collection::vec(
                (0..n as u32, 0..n as u32, 0..n as u32).prop_map(|(a, b, c)| [a, b, c]),
                1..40,
            ),
        )
    })
}

/// A closed cube of 12 triangles, each face wound as `flip` says.
fn cube(flip: impl Fn(usize) -> bool) -> (Vec<Point3>, Vec<[u32; 3]>) {
    let v: Vec<Point3> = (0..8)
        .map(|i| {
            Point3::new(
                (i & 1) as Real,
                ((i >> 1) & 1) as Real,
                ((i >> 2) & 1) as Real,
            )
        })
        .collect();
    let faces = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut t = Vec::new();
    for f in faces {
        t.push([f[0], f[1], f[2]]);
        t.push([f[0], f[2], f[3]]);
    }
    for (k, tri) in t.iter_mut().enumerate() {
        if flip(k) {
            tri.swap(1, 2);
        }
    }
    (v, t)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn any_soup_is_an_obstacle_or_refused((v, t) in soup(), probe in (0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0)) {
        match Obstacle::trimesh(v, t, Isometry3::identity()) {
            Ok(o) => {
                let mut p = Vec3::new(probe.0, probe.1, probe.2);
                let mut vel = Vec3::new(0.0, 0.0, -1.0);
                let inside = o.contains(&p);
                prop_assert_eq!(o.clamp(&mut p, &mut vel), inside);
                prop_assert!(p.iter().all(|c| c.is_finite()));
                prop_assert!(o.mesh_repair().is_some());
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// Any mix of face windings on a closed cube gives the same solid: inside is inside.
    #[test]
    fn a_cube_in_any_winding_is_the_same_solid(mask in 0u16..4096, probe in (0.05f32..0.95, 0.05f32..0.95, 0.05f32..0.95)) {
        let (v, t) = cube(|k| mask >> k & 1 == 1);
        let o = Obstacle::trimesh(v, t, Isometry3::identity()).unwrap();
        prop_assert!(o.contains(&Vec3::new(probe.0, probe.1, probe.2)));
        prop_assert!(!o.contains(&Vec3::new(probe.0 + 1.1, probe.1, probe.2)));
        prop_assert!(!o.contains(&Vec3::new(probe.0, probe.1, probe.2 - 1.1)));
    }
}
