//! The reconstructed fluid's surface height map: the 0.5 iso-surface of the SPH colour field
//! `c(x) = Σ_j (m/ρ_j) W(x − x_j)` along vertical columns.

use crate::Grid2;
use rayon::prelude::*;
use sph_core::{CubicSpline, FluidParticles, NeighbourGrid, Real, Vec3};

/// Surface height of `fluid` on a `cols × rows` pixel grid of pixel size `dx` (NaN where a
/// column holds no fluid). The colour field is evaluated on columns at most half a particle
/// spacing apart (or at every pixel when pixels are coarser) and interpolated bilinearly to
/// the pixels.
#[allow(clippy::too_many_arguments)] // plain data in, one grid out
pub fn fluid_surface_map(
    fluid: &FluidParticles,
    mass: Real,
    support_radius: Real,
    spacing: Real,
    cols: usize,
    rows: usize,
    dx: Real,
    parallel: bool,
) -> Grid2 {
    let width = cols as Real * dx;
    let height = rows as Real * dx;
    let step = dx.max(0.5 * spacing);
    let (sc, sr) = (
        (width / step).ceil() as usize,
        (height / step).ceil() as usize,
    );
    let sdx = width / sc as Real;
    let coarse = column_heights(fluid, mass, support_radius, spacing, sc, sr, sdx, parallel);
    if sc == cols && sr == rows {
        return coarse;
    }
    Grid2::from_fn(cols, rows, dx, |x, y| coarse.sample(x, y))
}

#[allow(clippy::too_many_arguments)]
fn column_heights(
    fluid: &FluidParticles,
    mass: Real,
    h: Real,
    spacing: Real,
    cols: usize,
    rows: usize,
    dx: Real,
    parallel: bool,
) -> Grid2 {
    let kernel = CubicSpline::new(h);
    let flat: Vec<Vec3> = fluid
        .positions
        .iter()
        .map(|p| Vec3::new(p.x, p.y, 0.0))
        .collect();
    let Ok(grid) = NeighbourGrid::build(&flat, h, parallel) else {
        return Grid2::constant(cols, rows, dx, Real::NAN);
    };
    // `near` holds the column's particles (horizontal distance², height, volume), sorted by
    // height from the top down, so an evaluation at `z` reads only the run of particles within
    // a support radius of `z`: the search starts just above the top and rarely descends more
    // than a spacing, while the column holds the whole depth.
    let column = |near: &mut Vec<(Real, Real, Real)>, (x, y): (Real, Real)| -> Real {
        near.clear();
        grid.for_each_neighbour(&Vec3::new(x, y, 0.0), h, |j, q| {
            let j = j as usize;
            let r2 = (q.x - x).powi(2) + (q.y - y).powi(2);
            near.push((r2, fluid.positions[j].z, mass / fluid.densities[j]));
        });
        if near.is_empty() {
            return Real::NAN;
        }
        near.sort_unstable_by(|a, b| b.1.total_cmp(&a.1));
        let near = &near[..];
        let colour = |z: Real| -> Real {
            let first = near.partition_point(|n| n.1 >= z + h);
            near[first..]
                .iter()
                .take_while(|n| n.1 > z - h)
                .map(|&(r2, zj, v)| v * kernel.value((r2 + (z - zj).powi(2)).sqrt()))
                .sum()
        };
        let top = near[0].1;
        let dz = 0.25 * spacing;
        let mut hi = top + 0.5 * h;
        let mut lo = hi - dz;
        while colour(lo) < 0.5 {
            if lo < 0.0 {
                return Real::NAN;
            }
            hi = lo;
            lo -= dz;
        }
        for _ in 0..10 {
            let mid = 0.5 * (lo + hi);
            if colour(mid) >= 0.5 {
                lo = mid
            } else {
                hi = mid
            }
        }
        0.5 * (lo + hi)
    };
    let centres: Vec<(Real, Real)> = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| Grid2::centre_of(c, r, rows, dx)))
        .collect();
    let data: Vec<Real> = if parallel {
        centres
            .par_iter()
            .map_init(Vec::new, |near, &c| column(near, c))
            .collect()
    } else {
        let mut near = Vec::new();
        centres.iter().map(|&c| column(&mut near, c)).collect()
    };
    Grid2 {
        cols,
        rows,
        dx,
        data,
    }
}

/// Interior voids of a fluid under its surface map (issue 16: holes are not only a sagging
/// surface): sample points on every kept column of `surface` (a finite surface height), one
/// every `spacing` from half a spacing above the floor up to half a spacing below the surface;
/// a sample is a void when no particle of `positions` lies within `spacing` of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InteriorVoids {
    /// Samples with no particle within a spacing.
    pub voids: usize,
    /// Samples taken.
    pub samples: usize,
}

impl InteriorVoids {
    /// The void fraction (0 without samples).
    pub fn fraction(&self) -> f64 {
        self.voids as f64 / self.samples.max(1) as f64
    }
}

/// [`InteriorVoids`] of `positions` under `surface`, over the pixels where `keep` holds.
///
/// # Errors
/// [`crate::GuidingError::Sph`] when the particles' neighbour grid cannot be built (e.g. a
/// domain too large for the spacing): no void count is better than a count of zero.
pub fn interior_voids(
    positions: &[Vec3],
    surface: &Grid2,
    spacing: Real,
    keep: impl Fn(usize) -> bool + Sync,
) -> Result<InteriorVoids, crate::GuidingError> {
    let grid = NeighbourGrid::build(positions, spacing, true)?;
    let r2 = spacing * spacing;
    let (voids, samples) = (0..surface.data.len())
        .into_par_iter()
        .filter(|&i| keep(i) && surface.data[i].is_finite())
        .map(|i| {
            let (x, y) =
                Grid2::centre_of(i % surface.cols, i / surface.cols, surface.rows, surface.dx);
            let top = surface.data[i] - 0.5 * spacing;
            let (mut voids, mut samples) = (0usize, 0usize);
            let mut z = 0.5 * spacing;
            while z <= top {
                let q = Vec3::new(x, y, z);
                let mut near = false;
                grid.for_each_neighbour(&q, spacing, |_, p| near |= (p - q).norm_squared() <= r2);
                samples += 1;
                voids += usize::from(!near);
                z += spacing;
            }
            (voids, samples)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    Ok(InteriorVoids { voids, samples })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sph_core::{WcsphParams, lattice_block};

    #[test]
    fn flat_lattice_surface_is_at_its_nominal_depth() {
        let d = 0.02;
        let sph = WcsphParams::for_spacing(d, 0.1);
        let mut f = FluidParticles::new();
        for p in lattice_block(Vec3::zeros(), [20, 15, 5], d) {
            f.push(p, Vec3::zeros(), 1000.0).unwrap();
        }
        let map = fluid_surface_map(
            &f,
            sph.particle_mass(),
            sph.support_radius,
            d,
            40,
            30,
            0.01,
            true,
        );
        // Away from the block's sides the iso-surface is at 5 spacings, within a quarter spacing.
        for r in 6..24 {
            for c in 6..34 {
                let z = map.get(c, r);
                assert!((z - 0.1).abs() < 0.25 * d, "({c},{r}): {z}");
            }
        }
        // A frame wider than the fluid: no fluid, NaN.
        let wide = fluid_surface_map(
            &f,
            sph.particle_mass(),
            sph.support_radius,
            d,
            80,
            30,
            0.01,
            false,
        );
        assert!(wide.get(75, 10).is_nan());
        assert!(wide.get(10, 10).is_finite());
    }

    #[test]
    fn a_lattice_has_no_voids_and_a_cavity_is_found() {
        let d = 0.02;
        let mut block = lattice_block(Vec3::zeros(), [20, 15, 6], d);
        let surface = Grid2::constant(40, 30, 0.01, 6.0 * d);
        let all = interior_voids(&block, &surface, d, |_| true).unwrap();
        assert!(all.samples > 0);
        assert_eq!(all.voids, 0, "{all:?}");
        // Remove the 5 × 5 × 5 sites around the middle: the samples at the cavity's centre are
        // more than a spacing from every particle left.
        let centre = Vec3::new(0.2, 0.15, 0.06);
        block.retain(|p| (p - centre).abs().max() > 2.5 * d);
        let holed = interior_voids(&block, &surface, d, |_| true).unwrap();
        assert!(holed.voids > 0 && holed.fraction() < 0.05, "{holed:?}");
    }
}
