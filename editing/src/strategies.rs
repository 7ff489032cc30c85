//! Test scenes and proptest strategies shared by the modules' tests.

use crate::TargetParticles;
use proptest::prelude::*;
use sph_core::{Real, Vec3};

/// A surface layer on the `ni × nj` lattice of spacing `d` (ids `j·ni + i`, as
/// `guiding::surface_targets` numbers them), height `z(x, y)`, velocity `(z, x, y)` so that
/// velocities can be told apart.
pub fn lattice(ni: usize, nj: usize, d: Real, z: impl Fn(Real, Real) -> Real) -> TargetParticles {
    let mut t = TargetParticles::default();
    for j in 0..nj {
        for i in 0..ni {
            let (x, y) = ((i as Real + 0.5) * d, (j as Real + 0.5) * d);
            let h = z(x, y);
            t.positions.push(Vec3::new(x, y, h));
            t.velocities.push(Vec3::new(h, x, y));
            t.ids.push((j * ni + i) as u32);
            t.layers.push(0);
        }
    }
    t
}

/// Up to `n` particles in the unit square, z on a few levels (so depth ties happen), unique
/// shuffled ids, a few of them in a lower layer (which the id buffer must ignore).
pub fn cloud(n: usize) -> impl Strategy<Value = TargetParticles> {
    prop::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0u8..4, 0u8..8), 0..n)
        .prop_flat_map(|pts| {
            let n = pts.len();
            (
                Just(pts),
                Just((0..n as u32).map(|k| k * 7 + 3).collect::<Vec<_>>()).prop_shuffle(),
            )
        })
        .prop_map(|(pts, ids)| {
            let mut t = TargetParticles::default();
            for (k, (x, y, level, layer)) in pts.into_iter().enumerate() {
                t.positions.push(Vec3::new(x, y, 0.1 * level as Real));
                t.velocities.push(Vec3::zeros());
                t.ids.push(ids[k]);
                t.layers.push(u16::from(layer == 0));
            }
            t
        })
}
