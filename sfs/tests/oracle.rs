//! Test oracle: the plainest linear least-squares shape from shading (issue 15, item 5), the
//! reference the default [`sfs::SfsSolver`] is measured against on few-wave scenes.
//!
//! Unknowns are the heights `u` in pixel units. Every pixel with a right and an upper
//! neighbour gives one data row with forward differences (y up, so "up" is row − 1):
//! `l_x (u[r][c+1] − u[r][c]) + l_y (u[r−1][c] − u[r][c]) = b`, `b = l_z − I/ρ` with its mean
//! subtracted (water has no mean slope), plus `λ Σ_edges (u_i − u_j)²` and `ε Σ u²`. No
//! preprocessing, no refinement; the mean of the result is set to `depth`.
#![allow(dead_code)]

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{MatMut, Side};
use sfs::{Frame, HeightField, Light};

/// Heights of `frame` by plain linear SfS. `albedo: None` takes `ρ = mean(I) / l_z`.
pub fn linear_sfs(
    frame: &Frame,
    light: &Light,
    albedo: Option<f32>,
    lambda: f64,
    width: f32,
    depth: f32,
) -> HeightField {
    let (cols, rows) = (frame.width, frame.height);
    let n = cols * rows;
    let l = light.direction().map(f64::from);
    let rho = albedo.map_or_else(|| f64::from(frame.mean()) / l[2], f64::from);
    let idx = |r: usize, c: usize| r * cols + c;
    // Data rows: (pixel, right neighbour, upper neighbour, b).
    let mut data = Vec::with_capacity(n);
    for r in 1..rows {
        for c in 0..cols - 1 {
            let b = l[2] - f64::from(frame.data[idx(r, c)]) / rho;
            data.push((idx(r, c), idx(r, c + 1), idx(r - 1, c), b));
        }
    }
    let bmean = data.iter().map(|d| d.3).sum::<f64>() / data.len() as f64;
    let mut trip = Vec::with_capacity(9 * data.len() + 4 * 2 * n + n);
    let mut rhs = vec![0.0f64; n];
    for &(i, right, up, b) in &data {
        let row = [(i, -l[0] - l[1]), (right, l[0]), (up, l[1])];
        for &(a, wa) in &row {
            rhs[a] += wa * (b - bmean);
            for &(bb, wb) in &row {
                trip.push(Triplet::new(a, bb, wa * wb));
            }
        }
    }
    for r in 0..rows {
        for c in 0..cols {
            let i = idx(r, c);
            for j in [
                (c + 1 < cols).then_some(i + 1),
                (r + 1 < rows).then_some(i + cols),
            ]
            .into_iter()
            .flatten()
            {
                trip.extend([
                    Triplet::new(i, i, lambda),
                    Triplet::new(j, j, lambda),
                    Triplet::new(i, j, -lambda),
                    Triplet::new(j, i, -lambda),
                ]);
            }
            trip.push(Triplet::new(i, i, 1e-8));
        }
    }
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip).expect("pattern");
    let llt = m.sp_cholesky(Side::Lower).expect("SPD normal matrix");
    llt.solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, n, 1));
    let dx = f64::from(width) / cols as f64;
    let mean = rhs.iter().sum::<f64>() / n as f64;
    HeightField {
        cols,
        rows,
        dx: dx as f32,
        data: rhs
            .iter()
            .map(|u| ((u - mean) * dx + f64::from(depth)) as f32)
            .collect(),
    }
}
