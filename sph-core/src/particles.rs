//! Fluid particles as a struct of arrays with stable ids.

use crate::error::SphError;
use crate::math::{Real, Vec3};

/// Fluid particles, struct-of-arrays. All arrays have the same length.
///
/// Indices change: the solver reorders the arrays by grid cell for memory locality, and
/// [`FluidParticles::retain`] compacts them. Ids do not: every particle keeps the `u32` id it
/// was given by [`FluidParticles::push`] for its whole life, and ids are never reused.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FluidParticles {
    /// Positions in domain units (z up).
    pub positions: Vec<Vec3>,
    /// Velocities in domain units per second.
    pub velocities: Vec<Vec3>,
    /// Densities from the last step (kg/m³; `rest_density` for new particles).
    pub densities: Vec<Real>,
    /// Pressures from the last step (Pa).
    pub pressures: Vec<Real>,
    /// Stable ids.
    pub ids: Vec<u32>,
    next_id: u32,
}

impl FluidParticles {
    /// No particles.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when there are no particles.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The id the next pushed particle will get.
    pub fn next_id(&self) -> u32 {
        self.next_id
    }

    /// Add a particle with the given density estimate; returns its new id.
    pub fn push(&mut self, position: Vec3, velocity: Vec3, density: Real) -> Result<u32, SphError> {
        if !position.iter().all(|c| c.is_finite()) {
            return Err(SphError::NonFinite {
                index: self.len(),
                what: "position",
            });
        }
        if !velocity.iter().all(|c| c.is_finite()) {
            return Err(SphError::NonFinite {
                index: self.len(),
                what: "velocity",
            });
        }
        let id = self.next_id;
        self.next_id = self.next_id.checked_add(1).ok_or(SphError::IdsExhausted)?;
        self.positions.push(position);
        self.velocities.push(velocity);
        self.densities.push(density);
        self.pressures.push(0.0);
        self.ids.push(id);
        Ok(id)
    }

    /// Keep only the particles for which `keep(index, position, id)` is true, preserving the
    /// order of the survivors. Returns how many were removed. O(N).
    pub fn retain(&mut self, mut keep: impl FnMut(usize, &Vec3, u32) -> bool) -> usize {
        let n = self.len();
        let mut w = 0;
        for r in 0..n {
            if keep(r, &self.positions[r], self.ids[r]) {
                if w != r {
                    self.positions[w] = self.positions[r];
                    self.velocities[w] = self.velocities[r];
                    self.densities[w] = self.densities[r];
                    self.pressures[w] = self.pressures[r];
                    self.ids[w] = self.ids[r];
                }
                w += 1;
            }
        }
        self.truncate(w);
        n - w
    }

    fn truncate(&mut self, n: usize) {
        self.positions.truncate(n);
        self.velocities.truncate(n);
        self.densities.truncate(n);
        self.pressures.truncate(n);
        self.ids.truncate(n);
    }

    /// Reorder every array so that new slot `k` holds old particle `order[k]`.
    ///
    /// # Panics
    /// Panics if `order` is not a permutation of `0..len`.
    pub fn permute(&mut self, order: &[u32]) {
        assert_eq!(order.len(), self.len(), "permutation length");
        fn apply<T: Copy>(v: &mut Vec<T>, order: &[u32]) {
            let permuted: Vec<T> = order.iter().map(|&i| v[i as usize]).collect();
            *v = permuted;
        }
        apply(&mut self.positions, order);
        apply(&mut self.velocities, order);
        apply(&mut self.densities, order);
        apply(&mut self.pressures, order);
        apply(&mut self.ids, order);
    }

    /// Check array lengths and that positions and velocities are finite.
    pub fn validate(&self) -> Result<(), SphError> {
        let n = self.len();
        for (what, len) in [
            ("velocities", self.velocities.len()),
            ("densities", self.densities.len()),
            ("pressures", self.pressures.len()),
            ("ids", self.ids.len()),
        ] {
            if len != n {
                return Err(SphError::LengthMismatch {
                    what,
                    actual: len,
                    expected: n,
                });
            }
        }
        for (index, (p, v)) in self.positions.iter().zip(&self.velocities).enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(SphError::NonFinite {
                    index,
                    what: "position",
                });
            }
            if !v.iter().all(|c| c.is_finite()) {
                return Err(SphError::NonFinite {
                    index,
                    what: "velocity",
                });
            }
        }
        Ok(())
    }
}

/// Positions of a block of particles on a simple cubic lattice: `counts[a]` sites along axis
/// `a`, the first at `min + spacing / 2` (so the block fills `[min, min + counts·spacing]`).
pub fn lattice_block(min: Vec3, counts: [usize; 3], spacing: Real) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(counts[0] * counts[1] * counts[2]);
    for k in 0..counts[2] {
        for j in 0..counts[1] {
            for i in 0..counts[0] {
                out.push(
                    min + Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * spacing,
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_survive_retain_and_permute() {
        let mut p = FluidParticles::new();
        for i in 0..10 {
            p.push(Vec3::new(i as Real, 0.0, 0.0), Vec3::zeros(), 1000.0)
                .unwrap();
        }
        let removed = p.retain(|_, pos, _| pos.x as i32 % 3 != 0);
        assert_eq!(removed, 4);
        assert_eq!(p.ids, vec![1, 2, 4, 5, 7, 8]);
        p.permute(&[5, 4, 3, 2, 1, 0]);
        assert_eq!(p.ids, vec![8, 7, 5, 4, 2, 1]);
        for (pos, id) in p.positions.iter().zip(&p.ids) {
            assert_eq!(pos.x as u32, *id);
        }
        assert_eq!(p.push(Vec3::zeros(), Vec3::zeros(), 1000.0).unwrap(), 10);
        p.validate().unwrap();
    }

    #[test]
    fn bad_particles_are_errors() {
        let mut p = FluidParticles::new();
        assert!(
            p.push(Vec3::new(Real::NAN, 0.0, 0.0), Vec3::zeros(), 1.0)
                .is_err()
        );
        assert!(
            p.push(Vec3::zeros(), Vec3::new(0.0, Real::INFINITY, 0.0), 1.0)
                .is_err()
        );
        p.push(Vec3::zeros(), Vec3::zeros(), 1.0).unwrap();
        p.densities.pop();
        assert!(matches!(
            p.validate(),
            Err(SphError::LengthMismatch {
                what: "densities",
                ..
            })
        ));
    }

    #[test]
    fn lattice_block_fills_its_box() {
        let b = lattice_block(Vec3::new(1.0, 2.0, 0.0), [4, 3, 2], 0.5);
        assert_eq!(b.len(), 24);
        assert_eq!(b[0], Vec3::new(1.25, 2.25, 0.25));
        assert_eq!(b[23], Vec3::new(2.75, 3.25, 0.75));
    }
}
