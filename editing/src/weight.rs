//! The dynamic weight ζ of the feature fusion (paper §6.2, eqs. 13–15); see [`dynamic_weight`].

use crate::EditError;
use crate::lattice::CellGrid;
use serde::{Deserialize, Serialize};
use sph_core::Real;

/// What `C₁..C₄` of eq. 13 count (see [`dynamic_weight`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Counting {
    /// Particles of the area along +x, +y, −x, −y from g up to the area's edge (default).
    #[default]
    Axes,
    /// All particles of the area in g's four open quadrants I, II, III, IV.
    Quadrants,
}

/// Parameters of the dynamic weight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeightParams {
    /// What `C₁..C₄` count. Default [`Counting::Axes`].
    pub counting: Counting,
    /// The threshold ϖ in particles; `None` (default): `varpi_fraction` × the mean of all
    /// `C₁..C₄`.
    pub varpi: Option<Real>,
    /// ϖ as a fraction of the mean count when `varpi` is `None`. Default 0.5.
    pub varpi_fraction: Real,
    /// The proportion coefficient τ (per particle); `None` (default): `1/ϖ`.
    pub tau: Option<Real>,
}

impl Default for WeightParams {
    fn default() -> Self {
        Self {
            counting: Counting::Axes,
            varpi: None,
            varpi_fraction: 0.5,
            tau: None,
        }
    }
}

impl WeightParams {
    fn validate(&self) -> Result<(), EditError> {
        let bad = |name, reason: String| Err(EditError::InvalidParameter { name, reason });
        // ζ = min(D, ϖ) τ: a zero ϖ or τ makes every weight 0, and the fusion would report
        // particles fused while changing none of them.
        if let Some(v) = self.varpi
            && !(v.is_finite() && v > 0.0)
        {
            return bad(
                "varpi",
                format!("must be > 0 particles (got {v}; 0 gives every particle weight 0)"),
            );
        }
        if !(self.varpi_fraction.is_finite() && self.varpi_fraction > 0.0) {
            return bad(
                "varpi_fraction",
                format!("must be > 0 (got {})", self.varpi_fraction),
            );
        }
        if let Some(t) = self.tau
            && !(t.is_finite() && t > 0.0)
        {
            return bad(
                "tau",
                format!("must be > 0 (got {t}; 0 gives every particle weight 0)"),
            );
        }
        Ok(())
    }
}

/// The dynamic weight of every particle of an area.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicWeight {
    /// `[C₁, C₂, C₃, C₄]` per particle (Axes: +x, +y, −x, −y; Quadrants: I, II, III, IV).
    pub counts: Vec<[u32; 4]>,
    /// `D = min(C₁..C₄)` per particle (eq. 13).
    pub distance: Vec<u32>,
    /// `ζ = min(D, ϖ) τ`, clamped to `[0, 1]` (eq. 15).
    pub zeta: Vec<Real>,
    /// The threshold ϖ used (particles).
    pub varpi: Real,
    /// The proportion coefficient τ used.
    pub tau: Real,
}

/// The dynamic weight ζ (paper §6.2, eqs. 13–15) of the particles at `points` (x, y), which
/// make up the area.
///
/// The paper overlays "a temporary mesh on the edited area M and the selected feature area S"
/// and, for a target particle g of M taken as the origin, counts "the total number of particles
/// (C₁, C₂, C₃, C₄) in each grid cell in its four quadrants"; `D = min(C₁, C₂, C₃, C₄)` (eq. 13)
/// is its distance to the edge of M. "Given a threshold ϖ of particles number according to
/// statistics of all C₁, C₂, C₃, C₄", ζ ∝ 1/D below ϖ and ∝ D above it (eq. 14), "unified into"
/// `ζ = min(D, ϖ) × τ` with "τ the proportion coefficient" (eq. 15).
///
/// Read as written, eq. 14 would make ζ large next to the edge; eq. 15 and the text ("when g is
/// close to the edge, ζ is as small as possible to ensure the seamless fusion") fix the
/// meaning: ζ grows with D up to the threshold ϖ and stays there. fluidrec's choices:
///
/// - The grid has cells of the particle spacing `d`, one surface target per cell.
/// - [`Counting::Axes`] (default): `C₁..C₄` count the particles of the area met walking from
///   g's cell along +x, +y, −x, −y up to the first cell outside it: a particle count to the
///   edge, so `D = 0` exactly on the edge (a particle with a 4-neighbour outside the area) for
///   any shape, and `D` grows by at most one per cell inward on convex areas.
///   [`Counting::Quadrants`] is the literal reading: all particles of the area in the four open
///   quadrants around g (cells strictly right-and-above, left-and-above, …). It is 0 on the
///   edge of a rectangle but not on every edge of a non-convex area, and grows like the product
///   of the distances to two sides, so it is kept for comparison only.
/// - ϖ is `varpi_fraction` (default ½) × the mean of all `C₁..C₄` of the area's particles,
///   unless given; τ is `1/ϖ` unless given, so that ζ runs from 0 on the edge to exactly 1 at
///   `D ≥ ϖ`. Whatever τ, ζ is clamped to `[0, 1]` (it is a blending weight).
pub fn dynamic_weight(
    points: &[[Real; 2]],
    spacing: Real,
    params: &WeightParams,
) -> Result<DynamicWeight, EditError> {
    crate::check_spacing(spacing)?;
    params.validate()?;
    if points.iter().flatten().any(|c| !c.is_finite()) {
        return Err(EditError::InvalidInput(
            "a point of the area is not finite".into(),
        ));
    }
    let grid = CellGrid::build(points, spacing)?;
    let cell_counts = match params.counting {
        Counting::Axes => axis_counts(&grid),
        Counting::Quadrants => quadrant_counts(&grid),
    };
    let counts: Vec<[u32; 4]> = grid.cell_of_point.iter().map(|&c| cell_counts[c]).collect();
    let distance: Vec<u32> = counts.iter().map(|c| *c.iter().min().expect("4")).collect();
    let varpi = match params.varpi {
        Some(v) => v,
        None if counts.is_empty() => 0.0,
        None => {
            let sum: f64 = counts.iter().flatten().map(|&c| c as f64).sum();
            (params.varpi_fraction as f64 * sum / (4 * counts.len()) as f64) as Real
        }
    };
    let tau = params
        .tau
        .unwrap_or(if varpi > 0.0 { 1.0 / varpi } else { 0.0 });
    let zeta = distance
        .iter()
        .map(|&d| ((d as Real).min(varpi) * tau).clamp(0.0, 1.0))
        .collect();
    Ok(DynamicWeight {
        counts,
        distance,
        zeta,
        varpi,
        tau,
    })
}

/// Per cell: particles met along +x, +y, −x, −y up to the first empty cell.
fn axis_counts(g: &CellGrid) -> Vec<[u32; 4]> {
    let (ni, nj) = (g.ni, g.nj);
    let mut out = vec![[0u32; 4]; ni * nj];
    for j in 0..nj {
        let row = j * ni;
        let (mut left, mut right) = (0u32, 0u32);
        for i in 0..ni {
            let c = row + i;
            if g.count[c] > 0 {
                out[c][2] = left;
                left += g.count[c];
            } else {
                left = 0;
            }
            let c = row + ni - 1 - i;
            if g.count[c] > 0 {
                out[c][0] = right;
                right += g.count[c];
            } else {
                right = 0;
            }
        }
    }
    for i in 0..ni {
        let (mut down, mut up) = (0u32, 0u32);
        for j in 0..nj {
            let c = j * ni + i;
            if g.count[c] > 0 {
                out[c][3] = down;
                down += g.count[c];
            } else {
                down = 0;
            }
            let c = (nj - 1 - j) * ni + i;
            if g.count[c] > 0 {
                out[c][1] = up;
                up += g.count[c];
            } else {
                up = 0;
            }
        }
    }
    out
}

/// Per cell: particles in the open quadrants I (+x +y), II (−x +y), III (−x −y), IV (+x −y).
fn quadrant_counts(g: &CellGrid) -> Vec<[u32; 4]> {
    let (ni, nj) = (g.ni, g.nj);
    // s[j][i] = particles in cells i' < i, j' < j.
    let w = ni + 1;
    let mut s = vec![0u64; w * (nj + 1)];
    for j in 0..nj {
        for i in 0..ni {
            s[(j + 1) * w + i + 1] =
                g.count[j * ni + i] as u64 + s[j * w + i + 1] + s[(j + 1) * w + i] - s[j * w + i];
        }
    }
    let at = |i: usize, j: usize| s[j * w + i];
    let total = at(ni, nj);
    let mut out = vec![[0u32; 4]; ni * nj];
    for j in 0..nj {
        for i in 0..ni {
            let q3 = at(i, j);
            let q2 = at(i, nj) - at(i, j + 1);
            let q4 = at(ni, j) - at(i + 1, j);
            let q1 = total + at(i + 1, j + 1) - at(i + 1, nj) - at(ni, j + 1);
            out[j * ni + i] = [q1, q2, q3, q4].map(|q| q as u32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::HashSet;

    fn sites(cells: &[(i64, i64)], d: Real) -> Vec<[Real; 2]> {
        cells
            .iter()
            .map(|&(i, j)| [(i as Real + 0.5) * d, (j as Real + 0.5) * d])
            .collect()
    }

    /// Cells of a union of discs (a random blob, convex or not).
    fn blob() -> impl Strategy<Value = Vec<(i64, i64)>> {
        prop::collection::vec((0i64..30, 0i64..30, 1.0f32..8.0), 1..4).prop_map(|discs| {
            let mut cells = vec![];
            for j in -10..40 {
                for i in -10..40 {
                    if discs.iter().any(|&(ci, cj, r)| {
                        ((i - ci) as f32).powi(2) + ((j - cj) as f32).powi(2) <= r * r
                    }) {
                        cells.push((i, j));
                    }
                }
            }
            cells
        })
    }

    #[test]
    fn axis_distance_on_a_rectangle_is_the_count_to_the_nearest_side() {
        let (a, b) = (13i64, 8i64);
        let cells: Vec<(i64, i64)> = (0..b).flat_map(|j| (0..a).map(move |i| (i, j))).collect();
        let w = dynamic_weight(&sites(&cells, 0.1), 0.1, &WeightParams::default()).unwrap();
        for (k, &(i, j)) in cells.iter().enumerate() {
            let want = i.min(a - 1 - i).min(j).min(b - 1 - j) as u32;
            assert_eq!(w.distance[k], want, "cell ({i}, {j})");
            assert_eq!(
                w.counts[k],
                [(a - 1 - i) as u32, (b - 1 - j) as u32, i as u32, j as u32]
            );
        }
        // ϖ = ½ × mean count = ½ × ((a − 1) + (b − 1)) / 4; τ = 1/ϖ.
        let varpi = 0.5 * ((a - 1) + (b - 1)) as Real / 4.0;
        assert!((w.varpi - varpi).abs() < 1e-6 && (w.tau - 1.0 / varpi).abs() < 1e-5);
        for (k, &d) in w.distance.iter().enumerate() {
            let want = (d as Real).min(varpi) / varpi;
            assert!((w.zeta[k] - want).abs() < 1e-6);
        }
    }

    #[test]
    fn quadrant_counts_equal_brute_force() {
        let cells: Vec<(i64, i64)> = (0..9)
            .flat_map(|j| (0..11).map(move |i| (i, j)))
            .filter(|&(i, j)| !((4..7).contains(&i) && j > 4))
            .collect();
        let params = WeightParams {
            counting: Counting::Quadrants,
            ..WeightParams::default()
        };
        let w = dynamic_weight(&sites(&cells, 1.0), 1.0, &params).unwrap();
        for (k, &(i, j)) in cells.iter().enumerate() {
            let n = |f: &dyn Fn(i64, i64) -> bool| {
                cells.iter().filter(|&&(a, b)| f(a, b)).count() as u32
            };
            let want = [
                n(&|a, b| a > i && b > j),
                n(&|a, b| a < i && b > j),
                n(&|a, b| a < i && b < j),
                n(&|a, b| a > i && b < j),
            ];
            assert_eq!(w.counts[k], want, "cell ({i}, {j})");
        }
        // A U shape (a slot cut into the top): zero on the outer sides, not beside the slot.
        let at = |i, j| cells.iter().position(|&c| c == (i, j)).unwrap();
        assert_eq!(w.distance[at(0, 3)], 0);
        assert!(
            w.distance[at(3, 6)] > 0,
            "the literal reading is not 0 on this edge"
        );
    }

    #[test]
    fn parameters_are_checked_and_tiny_areas_get_no_weight() {
        let pts = sites(&[(0, 0), (1, 0), (2, 0)], 0.1);
        let w = dynamic_weight(&pts, 0.1, &WeightParams::default()).unwrap();
        assert!(
            w.zeta.iter().all(|&z| z == 0.0),
            "a one-row area is all edge"
        );
        for bad in [
            WeightParams {
                varpi: Some(-1.0),
                ..WeightParams::default()
            },
            WeightParams {
                tau: Some(Real::NAN),
                ..WeightParams::default()
            },
            WeightParams {
                varpi_fraction: 0.0,
                ..WeightParams::default()
            },
        ] {
            assert!(matches!(
                dynamic_weight(&pts, 0.1, &bad),
                Err(EditError::InvalidParameter { .. })
            ));
        }
        assert!(
            dynamic_weight(&[], 0.1, &WeightParams::default())
                .unwrap()
                .zeta
                .is_empty()
        );
    }

    proptest! {
        #[test]
        fn zeta_is_zero_exactly_on_the_edge_and_grows_inward(cells in blob(), fraction in 0.2f32..1.0) {
            let d = 0.02;
            let params = WeightParams { varpi_fraction: fraction, ..WeightParams::default() };
            let w = dynamic_weight(&sites(&cells, d), d, &params).unwrap();
            let set: HashSet<(i64, i64)> = cells.iter().copied().collect();
            for (k, &(i, j)) in cells.iter().enumerate() {
                let edge = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .any(|&(di, dj)| !set.contains(&(i + di, j + dj)));
                prop_assert_eq!(w.distance[k] == 0, edge, "cell ({}, {})", i, j);
                prop_assert!((0.0..=1.0).contains(&w.zeta[k]));
                prop_assert_eq!(w.zeta[k] == 0.0, edge || w.varpi == 0.0);
                // Growing inward: along each axis, walking from g away from the nearest
                // edge does not lower D until the middle of the run (D = C of that side).
                let c = w.counts[k];
                let dk = w.distance[k];
                prop_assert!(c.iter().all(|&x| x >= dk));
            }
            // ζ is non-decreasing in D.
            let mut by_d: Vec<(u32, Real)> = w.distance.iter().copied().zip(w.zeta.iter().copied()).collect();
            by_d.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            prop_assert!(by_d.windows(2).all(|p| p[0].1 <= p[1].1));
        }
    }
}
