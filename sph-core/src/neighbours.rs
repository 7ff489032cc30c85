//! Neighbour search on a uniform grid.
//!
//! [`NeighbourGrid`] counting-sorts a point set by grid cell (cell size ≥ the search radius)
//! and keeps a copy of the points in cell order, so a query scans a few contiguous runs of
//! memory. Queries return one flat CSR [`NeighbourList`] (offsets + indices), built in parallel
//! with rayon or serially; both paths give identical lists. A query set may be the grid's own
//! point set (fluid–fluid) or any other (fluid–boundary, fluid–target): the cross-set queries
//! the guiding forces need. [`brute_force_neighbours`] is the O(N²) oracle the tests compare
//! against.

use crate::error::SphError;
use crate::math::{Real, Vec3};
use rayon::prelude::*;

/// Queries per parallel work item: large enough to amortise rayon's overhead, small enough to
/// balance two cores.
const QUERY_CHUNK: usize = 512;

/// Largest number of cells of the requested size along one axis of a grid. Sparse point sets
/// get enlarged cells (exact, slower queries), but an extent beyond this many cells is not a
/// simulation any more (a coordinate of 1e38 m, or a cell size of 1e-30): it is refused with
/// [`SphError::DomainTooLarge`] instead of degrading into one huge cell that every query
/// scans whole.
pub const MAX_CELLS_PER_AXIS: f64 = 2_147_483_648.0;

/// Neighbours of every query point as one flat list: the neighbours of query `i` are
/// `indices[offsets[i]..offsets[i + 1]]` (indices into the grid's point set).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NeighbourList {
    /// `offsets[i]..offsets[i + 1]` is the slice of `indices` that belongs to query `i`;
    /// `offsets.len()` is the number of queries + 1.
    pub offsets: Vec<u32>,
    /// Neighbour indices, query after query.
    pub indices: Vec<u32>,
}

impl NeighbourList {
    /// Number of query points.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// True when there are no query points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The neighbours of query `i`.
    ///
    /// # Panics
    /// Panics if `i >= self.len()`.
    #[inline]
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Total number of (query, neighbour) pairs.
    pub fn pair_count(&self) -> usize {
        self.indices.len()
    }

    /// The list of the permuted query set: new query `k` is old query `order[k]`; with
    /// `inverse` (`inverse[old] = new`), the neighbour indices are renumbered too (for a
    /// list of a point set against itself).
    ///
    /// # Panics
    /// Panics if `order` has other length than the list or holds an index out of range.
    pub fn permuted(&self, order: &[u32], inverse: Option<&[u32]>) -> Self {
        assert_eq!(order.len(), self.len(), "permutation length");
        let mut out = Self {
            offsets: Vec::with_capacity(self.offsets.len()),
            indices: Vec::with_capacity(self.indices.len()),
        };
        out.offsets.push(0);
        for &i in order {
            let old = self.neighbours(i as usize);
            match inverse {
                Some(inv) => out.indices.extend(old.iter().map(|&j| inv[j as usize])),
                None => out.indices.extend_from_slice(old),
            }
            out.offsets.push(out.indices.len() as u32);
        }
        out
    }

    /// The same list with each query's neighbours sorted ascending (for comparisons in tests).
    pub fn sorted(&self) -> Self {
        let mut out = self.clone();
        for i in 0..out.len() {
            let (a, b) = (out.offsets[i] as usize, out.offsets[i + 1] as usize);
            out.indices[a..b].sort_unstable();
        }
        out
    }
}

/// A uniform grid over a point set, points counting-sorted by cell.
#[derive(Debug, Clone, Default)]
pub struct NeighbourGrid {
    origin: Vec3,
    cell_size: Real,
    inv_cell_size: Real,
    dims: [usize; 3],
    /// `cell_start[c]..cell_start[c + 1]` are the sorted slots of cell `c`.
    cell_start: Vec<u32>,
    /// The original index of the point in each sorted slot.
    sorted_index: Vec<u32>,
    /// The points in sorted order (a copy, for memory locality while scanning cells).
    sorted_points: Vec<Vec3>,
    keys: Vec<u32>,
}

impl NeighbourGrid {
    /// Build a grid over `points` with cells of at least `cell_size` (usually the kernel's
    /// support radius). When the points are spread so widely that the dense cell array would
    /// be much larger than the point count, the cells are enlarged: queries stay exact, only
    /// slower.
    pub fn build(points: &[Vec3], cell_size: Real, parallel: bool) -> Result<Self, SphError> {
        let mut grid = Self::default();
        grid.rebuild(points, cell_size, parallel)?;
        Ok(grid)
    }

    /// Rebuild in place, reusing this grid's buffers.
    pub fn rebuild(
        &mut self,
        points: &[Vec3],
        cell_size: Real,
        parallel: bool,
    ) -> Result<(), SphError> {
        crate::error::positive("cell_size", cell_size)?;
        if u32::try_from(points.len()).is_err() {
            return Err(SphError::IdsExhausted);
        }
        let mut lo = Vec3::repeat(Real::INFINITY);
        let mut hi = Vec3::repeat(Real::NEG_INFINITY);
        for (index, p) in points.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(SphError::NonFinite {
                    index,
                    what: "position",
                });
            }
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if points.is_empty() {
            lo = Vec3::zeros();
            hi = Vec3::zeros();
        }
        // Cell counts are computed in f64: an extent of 1e38 over a 0.04 cell is not
        // representable in f32 and would wrap the usize dims.
        let extent = [
            f64::from(hi.x) - f64::from(lo.x),
            f64::from(hi.y) - f64::from(lo.y),
            f64::from(hi.z) - f64::from(lo.z),
        ];
        let widest = extent.iter().copied().fold(0.0f64, f64::max);
        let along_axis = widest / f64::from(cell_size);
        if !(hi - lo).iter().all(|e| e.is_finite()) || along_axis > MAX_CELLS_PER_AXIS {
            return Err(SphError::DomainTooLarge {
                extent: widest,
                cell_size,
            });
        }
        let max_cells = (8 * points.len()).max(1 << 16) as f64;
        let mut cs = f64::from(cell_size);
        let dims = loop {
            let dims = extent.map(|e| (e / cs) as usize + 1);
            let n = dims[0] as f64 * dims[1] as f64 * dims[2] as f64;
            if n <= max_cells {
                break dims;
            }
            cs *= (n / max_cells).cbrt().max(1.01);
        };
        let cs = cs as Real;
        self.origin = lo;
        self.cell_size = cs;
        self.inv_cell_size = 1.0 / cs;
        self.dims = dims;
        let n_cells = dims[0] * dims[1] * dims[2];

        // Cell key of every point.
        self.keys.resize(points.len(), 0);
        let mut keys = std::mem::take(&mut self.keys);
        let key_of = |p: &Vec3| self.cell_key(p);
        if parallel {
            keys.par_iter_mut()
                .zip(points.par_iter())
                .for_each(|(k, p)| *k = key_of(p));
        } else {
            keys.iter_mut()
                .zip(points)
                .for_each(|(k, p)| *k = key_of(p));
        }

        // Counting sort.
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        for &k in &keys {
            self.cell_start[k as usize + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted_index.resize(points.len(), 0);
        self.sorted_points.resize(points.len(), Vec3::zeros());
        let mut cursor = self.cell_start[..n_cells].to_vec();
        for (i, (&k, p)) in keys.iter().zip(points).enumerate() {
            let slot = cursor[k as usize] as usize;
            cursor[k as usize] += 1;
            self.sorted_index[slot] = i as u32;
            self.sorted_points[slot] = *p;
        }
        self.keys = keys;
        Ok(())
    }

    #[inline]
    fn cell_coords(&self, p: &Vec3) -> [i64; 3] {
        let c = (p - self.origin) * self.inv_cell_size;
        [floor_to_i64(c.x), floor_to_i64(c.y), floor_to_i64(c.z)]
    }

    #[inline]
    fn cell_key(&self, p: &Vec3) -> u32 {
        let c = self.cell_coords(p);
        let x = (c[0].max(0) as usize).min(self.dims[0] - 1);
        let y = (c[1].max(0) as usize).min(self.dims[1] - 1);
        let z = (c[2].max(0) as usize).min(self.dims[2] - 1);
        ((z * self.dims[1] + y) * self.dims[0] + x) as u32
    }

    /// Number of points in the grid.
    pub fn len(&self) -> usize {
        self.sorted_index.len()
    }

    /// True when the grid holds no points.
    pub fn is_empty(&self) -> bool {
        self.sorted_index.is_empty()
    }

    /// The cell size actually used (≥ the requested one).
    pub fn cell_size(&self) -> Real {
        self.cell_size
    }

    /// The permutation that sorts the points by cell: `sorted_order()[k]` is the index of the
    /// point in sorted slot `k`. Reordering particle arrays by it improves cache locality.
    pub fn sorted_order(&self) -> &[u32] {
        &self.sorted_index
    }

    /// Call `f(index, point)` for every grid point strictly closer than `radius` to `q`.
    #[inline]
    pub fn for_each_neighbour(&self, q: &Vec3, radius: Real, mut f: impl FnMut(u32, &Vec3)) {
        if self.is_empty() {
            return;
        }
        let r2 = radius * radius;
        let reach = (radius * self.inv_cell_size).ceil().max(1.0) as i64;
        let c = self.cell_coords(q);
        let [nx, ny, nz] = self.dims.map(|d| d as i64);
        let x0 = c[0].saturating_sub(reach).max(0);
        let x1 = c[0].saturating_add(reach).min(nx - 1);
        if x0 > x1 {
            return;
        }
        let (y0, y1) = (
            c[1].saturating_sub(reach).max(0),
            c[1].saturating_add(reach).min(ny - 1),
        );
        let (z0, z1) = (
            c[2].saturating_sub(reach).max(0),
            c[2].saturating_add(reach).min(nz - 1),
        );
        for z in z0..=z1 {
            for y in y0..=y1 {
                let row = ((z * ny + y) * nx) as usize;
                let start = self.cell_start[row + x0 as usize] as usize;
                let end = self.cell_start[row + x1 as usize + 1] as usize;
                // One bounds check per row, not two per candidate.
                let points = &self.sorted_points[start..end];
                let indices = &self.sorted_index[start..end];
                for (p, &index) in points.iter().zip(indices) {
                    if (p - q).norm_squared() < r2 {
                        f(index, p);
                    }
                }
            }
        }
    }

    /// The point set the grid was built from, in its original order (the grid holds it
    /// sorted by cell).
    pub fn own_points(&self) -> Vec<Vec3> {
        let mut points = vec![Vec3::zeros(); self.len()];
        for (&i, p) in self.sorted_index.iter().zip(&self.sorted_points) {
            points[i as usize] = *p;
        }
        points
    }

    /// The neighbours (grid points strictly closer than `radius`) of every query point.
    pub fn query(&self, queries: &[Vec3], radius: Real, parallel: bool) -> NeighbourList {
        let mut out = NeighbourList::default();
        self.query_into(queries, radius, parallel, &mut out);
        out
    }

    /// [`Self::query`] into an existing list, reusing its buffers.
    pub fn query_into(
        &self,
        queries: &[Vec3],
        radius: Real,
        parallel: bool,
        out: &mut NeighbourList,
    ) {
        let run = |chunk: &[Vec3]| {
            let mut counts = Vec::with_capacity(chunk.len());
            let mut idx = Vec::with_capacity(chunk.len() * 40);
            for q in chunk {
                let before = idx.len();
                self.for_each_neighbour(q, radius, |j, _| idx.push(j));
                counts.push((idx.len() - before) as u32);
            }
            (counts, idx)
        };
        let parts: Vec<(Vec<u32>, Vec<u32>)> = if parallel {
            queries.par_chunks(QUERY_CHUNK).map(run).collect()
        } else {
            queries.chunks(QUERY_CHUNK).map(run).collect()
        };
        out.offsets.clear();
        out.offsets.reserve(queries.len() + 1);
        out.offsets.push(0);
        out.indices.clear();
        out.indices
            .reserve(parts.iter().map(|(_, idx)| idx.len()).sum());
        let mut total = 0u32;
        for (counts, idx) in &parts {
            for &c in counts {
                total += c;
                out.offsets.push(total);
            }
            out.indices.extend_from_slice(idx);
        }
    }
}

/// `x.floor() as i64` without the floor call: on the x86-64 baseline (no SSE4.1) `floor` is a
/// library call, and this runs three times per query and per point of every grid build.
/// Truncation equals the floor for x ≥ 0; below, one less unless x is whole. Saturates and maps
/// NaN to 0 as the cast does.
#[inline]
fn floor_to_i64(x: Real) -> i64 {
    let t = x as i64;
    if x < t as Real {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// O(N·M) reference search: for each query, the indices of all `points` strictly closer than
/// `radius`, ascending. The oracle every fast path is tested against.
pub fn brute_force_neighbours(queries: &[Vec3], points: &[Vec3], radius: Real) -> NeighbourList {
    let r2 = radius * radius;
    let mut out = NeighbourList {
        offsets: vec![0],
        indices: Vec::new(),
    };
    for q in queries {
        for (j, p) in points.iter().enumerate() {
            if (p - q).norm_squared() < r2 {
                out.indices.push(j as u32);
            }
        }
        out.offsets.push(out.indices.len() as u32);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cloud() -> impl Strategy<Value = Vec<Vec3>> {
        (0usize..400, 0.1f32..5.0).prop_flat_map(|(n, extent)| {
            prop::collection::vec(
                (-extent..extent, -extent..extent, -extent..extent)
                    .prop_map(|(x, y, z)| Vec3::new(x, y, z)),
                n,
            )
        })
    }

    proptest! {
        #[test]
        fn grid_equals_brute_force(points in cloud(), radius in 0.05f32..2.0, cell_factor in 0.3f32..2.0) {
            let grid = NeighbourGrid::build(&points, radius * cell_factor, false).unwrap();
            let fast = grid.query(&points, radius, false).sorted();
            prop_assert_eq!(fast, brute_force_neighbours(&points, &points, radius));
        }

        #[test]
        fn cross_set_equals_brute_force(points in cloud(), queries in cloud(), radius in 0.05f32..2.0) {
            let grid = NeighbourGrid::build(&points, radius, true).unwrap();
            let fast = grid.query(&queries, radius, true).sorted();
            prop_assert_eq!(fast, brute_force_neighbours(&queries, &points, radius));
        }

        #[test]
        fn permuted_list_is_the_list_of_the_permuted_points(points in cloud(), radius in 0.05f32..2.0, seed in any::<u64>()) {
            let list = brute_force_neighbours(&points, &points, radius);
            let n = points.len();
            // A deterministic shuffle from the seed.
            let mut order: Vec<u32> = (0..n as u32).collect();
            let mut s = seed | 1;
            for k in (1..n).rev() {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                order.swap(k, (s % (k as u64 + 1)) as usize);
            }
            let mut inverse = vec![0u32; n];
            for (k, &i) in order.iter().enumerate() { inverse[i as usize] = k as u32; }
            let moved: Vec<Vec3> = order.iter().map(|&i| points[i as usize]).collect();
            prop_assert_eq!(list.permuted(&order, Some(&inverse)).sorted(), brute_force_neighbours(&moved, &moved, radius));
            prop_assert_eq!(list.permuted(&order, None), brute_force_neighbours(&moved, &points, radius));
        }

        #[test]
        fn a_query_of_the_own_points_is_the_query_of_the_points(points in cloud(), radius in 0.05f32..2.0, cell_factor in 0.3f32..2.0) {
            let grid = NeighbourGrid::build(&points, radius * cell_factor, false).unwrap();
            let own = grid.own_points();
            prop_assert_eq!(&own, &points);
            prop_assert_eq!(grid.query(&own, radius, true), grid.query(&points, radius, false));
        }

        #[test]
        fn parallel_and_serial_lists_are_identical(points in cloud(), radius in 0.05f32..2.0) {
            let serial = NeighbourGrid::build(&points, radius, false).unwrap();
            let parallel = NeighbourGrid::build(&points, radius, true).unwrap();
            prop_assert_eq!(serial.sorted_order(), parallel.sorted_order());
            prop_assert_eq!(serial.query(&points, radius, false), parallel.query(&points, radius, true));
        }
    }

    #[test]
    fn far_apart_points_enlarge_cells_but_stay_exact() {
        let mut points: Vec<Vec3> = (0..50)
            .map(|i| Vec3::new(i as Real * 0.01, 0.0, 0.0))
            .collect();
        points.push(Vec3::new(1.0e6, -1.0e6, 1.0e6));
        let grid = NeighbourGrid::build(&points, 0.02, true).unwrap();
        assert!(grid.cell_size() > 0.02);
        assert_eq!(
            grid.query(&points, 0.02, true).sorted(),
            brute_force_neighbours(&points, &points, 0.02)
        );
    }

    #[test]
    fn the_cell_floor_is_the_floor() {
        for x in [
            0.0, -0.0, 0.5, 1.0, 1.5, -0.5, -1.0, -1.5, 2.9999, -2.9999, 1e9, -1e9, 1e30, -1e30,
        ] {
            assert_eq!(floor_to_i64(x), x.floor() as i64, "{x}");
        }
        assert_eq!(floor_to_i64(Real::NAN), 0);
        assert_eq!(floor_to_i64(Real::INFINITY), i64::MAX);
        assert_eq!(floor_to_i64(Real::NEG_INFINITY), i64::MIN);
    }

    #[test]
    fn non_finite_position_is_an_error() {
        let points = vec![Vec3::zeros(), Vec3::new(Real::NAN, 0.0, 0.0)];
        let err = NeighbourGrid::build(&points, 0.1, false).unwrap_err();
        assert_eq!(
            err,
            SphError::NonFinite {
                index: 1,
                what: "position"
            }
        );
        assert!(NeighbourGrid::build(&points[..1], 0.0, false).is_err());
    }

    #[test]
    fn domains_beyond_the_cell_range_are_refused() {
        // ±1e38 over 0.04 m cells: 5e39 cells along x (the f32 quotient is infinite).
        let points = vec![Vec3::new(-1e38, 0.0, 0.0), Vec3::new(1e38, 0.0, 0.0)];
        let err = NeighbourGrid::build(&points, 0.04, true).unwrap_err();
        assert!(matches!(err, SphError::DomainTooLarge { .. }), "{err}");
        // The extent itself overflows f32.
        let points = vec![Vec3::new(0.0, -3e38, 0.0), Vec3::new(0.0, 3e38, 0.0)];
        assert!(matches!(
            NeighbourGrid::build(&points, 1.0, false),
            Err(SphError::DomainTooLarge { .. })
        ));
        // A sane extent over an absurdly small cell.
        let points = vec![Vec3::zeros(), Vec3::new(0.0, 0.0, 1.0)];
        assert!(matches!(
            NeighbourGrid::build(&points, 1e-30, false),
            Err(SphError::DomainTooLarge { .. })
        ));
        // Just inside the range still works and stays exact.
        let points = vec![
            Vec3::zeros(),
            Vec3::new(0.01, 0.0, 0.0),
            Vec3::new(1e6, 0.0, 0.0),
        ];
        let grid = NeighbourGrid::build(&points, 0.001, false).unwrap();
        assert_eq!(
            grid.query(&points, 0.02, false).sorted(),
            brute_force_neighbours(&points, &points, 0.02)
        );
    }

    #[test]
    fn queries_far_outside_the_grid_find_nothing() {
        let points = vec![Vec3::zeros(), Vec3::new(0.05, 0.0, 0.0)];
        let grid = NeighbourGrid::build(&points, 0.1, false).unwrap();
        let q = [Vec3::new(1e30, -1e30, 5.0), Vec3::new(Real::NAN, 0.0, 0.0)];
        let list = grid.query(&q, 0.1, false);
        assert_eq!(list.pair_count(), 0);
        assert_eq!(list.len(), 2);
    }
}
