//! The temporary 2D grid of §6.2: cells of the particle spacing `d` over a set of points, cell
//! `(i, j) = (⌊x/d⌋, ⌊y/d⌋)`, so a surface target at `x = (i + ½) d`, `y = (j + ½) d` lands in
//! cell `(i, j)` and a surface layer fills one particle per cell.

use crate::EditError;
use sph_core::Real;

/// Marks an empty cell.
pub(crate) const EMPTY: u32 = u32::MAX;

/// The largest grid a call may build (cells), unless the points themselves are more numerous.
const MAX_CELLS: usize = 1 << 24;

/// Cells over the bounding box of some points: the first point in each cell and the count.
#[derive(Debug, Clone)]
pub(crate) struct CellGrid {
    /// Cell index of the first column.
    pub i0: i64,
    /// Cell index of the first row.
    pub j0: i64,
    /// Columns.
    pub ni: usize,
    /// Rows.
    pub nj: usize,
    /// Cell size.
    pub spacing: Real,
    /// Index (into the points given to [`CellGrid::build`]) of the first point per cell.
    pub first: Vec<u32>,
    /// Points per cell.
    pub count: Vec<u32>,
    /// Cell of each point, as an index into `first`/`count`.
    pub cell_of_point: Vec<usize>,
}

/// The cell holding `(x, y)`.
#[inline]
pub(crate) fn cell(spacing: Real, x: Real, y: Real) -> (i64, i64) {
    ((x / spacing).floor() as i64, (y / spacing).floor() as i64)
}

impl CellGrid {
    /// Bin the points (finite coordinates, checked by the callers) into cells of `spacing`.
    pub fn build(points: &[[Real; 2]], spacing: Real) -> Result<Self, EditError> {
        if points.is_empty() {
            return Ok(Self {
                i0: 0,
                j0: 0,
                ni: 0,
                nj: 0,
                spacing,
                first: vec![],
                count: vec![],
                cell_of_point: vec![],
            });
        }
        let cells: Vec<(i64, i64)> = points.iter().map(|p| cell(spacing, p[0], p[1])).collect();
        let (mut i0, mut j0, mut i1, mut j1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &(i, j) in &cells {
            i0 = i0.min(i);
            j0 = j0.min(j);
            i1 = i1.max(i);
            j1 = j1.max(j);
        }
        let (ni, nj) = ((i1 - i0 + 1) as u128, (j1 - j0 + 1) as u128);
        let limit = MAX_CELLS.max(64 * points.len()) as u128;
        if ni * nj > limit {
            return Err(EditError::InvalidInput(format!(
                "{} particles spread over {ni} × {nj} cells of the spacing {spacing}: are they \
                 on the lattice of that spacing?",
                points.len()
            )));
        }
        let (ni, nj) = (ni as usize, nj as usize);
        let mut grid = Self {
            i0,
            j0,
            ni,
            nj,
            spacing,
            first: vec![EMPTY; ni * nj],
            count: vec![0; ni * nj],
            cell_of_point: Vec::with_capacity(points.len()),
        };
        for (k, &(i, j)) in cells.iter().enumerate() {
            let c = (j - j0) as usize * ni + (i - i0) as usize;
            if grid.first[c] == EMPTY {
                grid.first[c] = k as u32;
            }
            grid.count[c] += 1;
            grid.cell_of_point.push(c);
        }
        Ok(grid)
    }

    /// The flat index of cell `(i, j)` if it is inside the grid.
    #[inline]
    pub fn index(&self, i: i64, j: i64) -> Option<usize> {
        let (a, b) = (i - self.i0, j - self.j0);
        if a < 0 || b < 0 || a as usize >= self.ni || b as usize >= self.nj {
            None
        } else {
            Some(b as usize * self.ni + a as usize)
        }
    }

    /// The first point in cell `(i, j)`, if any.
    #[inline]
    pub fn point_in(&self, i: i64, j: i64) -> Option<usize> {
        self.index(i, j)
            .map(|c| self.first[c])
            .filter(|&p| p != EMPTY)
            .map(|p| p as usize)
    }

    /// Cell coordinates `(i, j)` of a flat index.
    #[inline]
    pub fn coords(&self, c: usize) -> (i64, i64) {
        (
            self.i0 + (c % self.ni) as i64,
            self.j0 + (c / self.ni) as i64,
        )
    }
}

/// Points of `all` that are not in `inner` and lie within `width` cells (Chebyshev distance)
/// of a cell holding a point of `inner`: the ring around a region on the lattice.
/// `all` and `inner` index the same points; `inner[k]` says whether point `k` is inside.
pub(crate) fn ring(grid: &CellGrid, inner: &[bool], width: usize) -> Vec<usize> {
    if grid.ni == 0 || width == 0 {
        return vec![];
    }
    let w = width as i64;
    let mut near = vec![false; grid.ni * grid.nj];
    for (k, &c) in grid.cell_of_point.iter().enumerate() {
        if !inner[k] {
            continue;
        }
        let (i, j) = grid.coords(c);
        for jj in (j - w).max(grid.j0)..=(j + w).min(grid.j0 + grid.nj as i64 - 1) {
            for ii in (i - w).max(grid.i0)..=(i + w).min(grid.i0 + grid.ni as i64 - 1) {
                if let Some(n) = grid.index(ii, jj) {
                    near[n] = true;
                }
            }
        }
    }
    (0..inner.len())
        .filter(|&k| !inner[k] && near[grid.cell_of_point[k]])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_sites_fill_one_cell_each() {
        let d = 0.03;
        let pts: Vec<[Real; 2]> = (0..7)
            .flat_map(|j| (0..5).map(move |i| [(i as Real + 0.5) * d, (j as Real + 0.5) * d]))
            .collect();
        let g = CellGrid::build(&pts, d).unwrap();
        assert_eq!((g.i0, g.j0, g.ni, g.nj), (0, 0, 5, 7));
        assert!(g.count.iter().all(|&c| c == 1));
        assert_eq!(g.point_in(3, 2), Some(2 * 5 + 3));
        assert_eq!(g.point_in(5, 2), None);
        // The ring of width 1 around the centre site is its 8 neighbours.
        let mut inner = vec![false; pts.len()];
        inner[3 * 5 + 2] = true;
        let r = ring(&g, &inner, 1);
        assert_eq!(r.len(), 8);
    }

    #[test]
    fn far_apart_points_are_refused() {
        let err = CellGrid::build(&[[0.0, 0.0], [1.0e4, 1.0e4]], 0.001).unwrap_err();
        assert!(err.to_string().contains("lattice"), "{err}");
    }
}
