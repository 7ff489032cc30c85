//! One Horn–Schunck linearisation: the 2×2×2 data term and the red-black SOR sweeps.
//!
//! # Discretisation
//! For the pixel at column `j`, row `i` the derivatives are the averages over the cube formed
//! by the 2×2 pixel block `{i, i+1} × {j, j+1}` of the first frame and of the warped second
//! frame (Horn & Schunck 1981): `Ex`, `Ey` average the four first differences along x or y,
//! `Et` the four differences between the frames. On the last row/column the block moves one
//! pixel inwards. Because both frames enter the spatial derivatives and both columns/rows enter
//! the temporal one, all three derivatives are estimates at the same point (no half-frame bias
//! between `Et` and `Ex, Ey`).
//!
//! The smoothness term couples each pixel to its 8 neighbours with the Horn–Schunck weights
//! 1/6 (edge neighbours) and 1/12 (diagonal ones); at the image border the missing neighbours
//! are dropped and the weights renormalised, which keeps the system symmetric positive definite
//! (natural boundary condition). The per-pixel update is the exact 2×2 block solve
//! `u = ū − Ex·(Ex·ū + Ey·v̄ + Et′) / (α²·W + Ex² + Ey²)` (and alike for `v`), relaxed by ω.
//!
//! # Ordering
//! The 9-point stencil connects a pixel to the rows above and below only, so all even rows can
//! be updated at once, then all odd rows ("red-black" by rows). Inside a row the even columns
//! are updated first, then the odd ones, which see their freshly updated left/right neighbours.
//! This order does not depend on the schedule, so the serial and parallel paths give the same
//! bits (the convergence test sums per-row partial sums in a fixed order, too).
//!
//! # Layout
//! During the sweeps the flow, the per-pixel change and the data term live in two buffers,
//! even rows and odd rows, and every row is permuted to `[even columns | odd columns]`
//! ([`split_layout`]). A pass then mutates one buffer while reading the other, which rayon can
//! split by rows without `unsafe`, and every neighbour a run of same-colour pixels reads is a
//! contiguous slice, so the inner loop vectorises.

use crate::filter::{for_each_row, sample_bicubic};
use rayon::prelude::*;

/// Below this many pixels the sweeps stay serial even when asked to run in parallel: a
/// half-sweep is then shorter than the hand-off between threads (two per sweep). Results are
/// identical either way.
const SOR_PARALLEL_MIN_PIXELS: usize = 1 << 16;

const EDGE: f32 = 1.0 / 6.0;
const DIAG: f32 = 1.0 / 12.0;

/// Per-pixel coefficients `[Ex, Ey, Et′, 1 / (α²·W + Ex² + Ey²)]`, where
/// `Et′ = Et − Ex·u₀ − Ey·v₀` folds in the flow the second frame was warped with.
pub(crate) type Coeff = [f32; 4];

/// Builds the linearised data term between `i1` and the warped `i2w` (both row-major) around
/// the current flow, in the layout of [`split_layout`].
pub(crate) fn data_term(
    i1: &[f32],
    i2w: &[f32],
    flow: &SplitFlow,
    alpha2: f32,
    parallel: bool,
    out: &mut [Vec<Coeff>; 2],
) {
    let (width, height) = (flow.width, flow.height);
    for (parity, part) in out.iter_mut().enumerate() {
        part.clear();
        part.resize(flow.u[parity].len(), [0.0; 4]);
        for_each_row(part, width, parallel, |k, row| {
            let i = 2 * k + parity;
            // Block rows/columns: (a, a+1), clamped inside the image; a 1-pixel axis has no
            // difference along it.
            let (ia, ib) = block(i, height);
            let wv = present(i, height);
            let (a0, a1) = (row_of(i1, ia, width), row_of(i1, ib, width));
            let (b0, b1) = (row_of(i2w, ia, width), row_of(i2w, ib, width));
            let u0 = row_of(&flow.u[parity], k, width);
            let v0 = row_of(&flow.v[parity], k, width);
            for j in 0..width {
                let (ja, jb) = block(j, width);
                let (a00, a01, a10, a11) = (a0[ja], a0[jb], a1[ja], a1[jb]);
                let (b00, b01, b10, b11) = (b0[ja], b0[jb], b1[ja], b1[jb]);
                let ex = 0.25 * ((a01 - a00) + (a11 - a10) + (b01 - b00) + (b11 - b10));
                let ey = 0.25 * ((a10 - a00) + (a11 - a01) + (b10 - b00) + (b11 - b01));
                let et = 0.25 * ((b00 - a00) + (b01 - a01) + (b10 - a10) + (b11 - a11));
                let wh = present(j, width);
                let weight = (wv + wh) as f32 * EDGE + (wv * wh) as f32 * DIAG;
                let q = pos(j, width);
                row[q] = [
                    ex,
                    ey,
                    et - ex * u0[q] - ey * v0[q],
                    inverse(alpha2 * weight + ex * ex + ey * ey),
                ];
            }
        });
    }
}

/// `out(x, y) = img(x + u(x, y), y + v(x, y))` (bicubic, row-major out) for a flow in the
/// split layout.
pub(crate) fn warp(img: &[f32], flow: &SplitFlow, parallel: bool) -> Vec<f32> {
    let (width, height) = (flow.width, flow.height);
    let mut out = vec![0.0f32; img.len()];
    for_each_row(&mut out, width, parallel, |i, row| {
        let u = row_of(&flow.u[i % 2], i / 2, width);
        let v = row_of(&flow.v[i % 2], i / 2, width);
        let y = i as f32;
        for (j, o) in row.iter_mut().enumerate() {
            let q = pos(j, width);
            *o = sample_bicubic(img, width, height, j as f32 + u[q], y + v[q]);
        }
    });
    out
}

/// `1 / x`, or 0 for a zero denominator (a 1×1 level without texture).
#[inline]
fn inverse(x: f32) -> f32 {
    if x > 0.0 { 1.0 / x } else { 0.0 }
}

/// The 2-pixel block starting at `i` along an axis of length `n`, moved inwards at the end.
#[inline]
fn block(i: usize, n: usize) -> (usize, usize) {
    if n < 2 {
        (0, 0)
    } else if i + 1 < n {
        (i, i + 1)
    } else {
        (n - 2, n - 1)
    }
}

/// Number of neighbours (0, 1 or 2) of index `i` along an axis of length `n`.
#[inline]
fn present(i: usize, n: usize) -> usize {
    usize::from(i > 0) + usize::from(i + 1 < n)
}

/// Position of column `j` in a permuted row of width `w`: even columns first, then odd ones.
#[inline]
fn pos(j: usize, w: usize) -> usize {
    if j.is_multiple_of(2) {
        j / 2
    } else {
        w.div_ceil(2) + j / 2
    }
}

/// Splits a row-major buffer into `[even rows, odd rows]`, each row permuted to
/// `[even columns | odd columns]`: the layout of the sweeps, in which every neighbour run a
/// sweep reads is contiguous.
pub(crate) fn split_layout<T: Copy>(src: &[T], w: usize, h: usize) -> [Vec<T>; 2] {
    let mut out = [
        Vec::with_capacity(h.div_ceil(2) * w),
        Vec::with_capacity((h / 2) * w),
    ];
    for (r, row) in src.chunks(w).enumerate() {
        let dst = &mut out[r % 2];
        dst.extend(row.iter().step_by(2));
        dst.extend(row.iter().skip(1).step_by(2));
    }
    out
}

/// Inverse of [`split_layout`].
fn merge_layout<T: Copy>(parts: &[Vec<T>; 2], w: usize, dst: &mut [T]) {
    for (r, row) in dst.chunks_mut(w).enumerate() {
        let k = r / 2;
        let src = &parts[r % 2][k * w..(k + 1) * w];
        for (j, x) in row.iter_mut().enumerate() {
            *x = src[pos(j, w)];
        }
    }
}

/// The flow (and the per-pixel change of the last sweep) in the layout of [`split_layout`].
pub(crate) struct SplitFlow {
    width: usize,
    height: usize,
    u: [Vec<f32>; 2],
    v: [Vec<f32>; 2],
    delta: [Vec<f32>; 2],
}

impl SplitFlow {
    pub(crate) fn from_rows(u: &[f32], v: &[f32], width: usize, height: usize) -> Self {
        let delta = [
            vec![0.0; height.div_ceil(2) * width],
            vec![0.0; (height / 2) * width],
        ];
        Self {
            width,
            height,
            u: split_layout(u, width, height),
            v: split_layout(v, width, height),
            delta,
        }
    }

    pub(crate) fn to_rows(&self, u: &mut [f32], v: &mut [f32]) {
        merge_layout(&self.u, self.width, u);
        merge_layout(&self.v, self.width, v);
    }
}

/// Runs SOR sweeps until the RMS change of a sweep drops below `tolerance` or `max_iterations`
/// sweeps are done. `coeffs` is the data term in the layout of [`split_layout`]. Returns the
/// number of sweeps.
pub(crate) fn sor(
    flow: &mut SplitFlow,
    coeffs: &[Vec<Coeff>; 2],
    omega: f32,
    tolerance: f32,
    max_iterations: usize,
    parallel: bool,
) -> usize {
    let (w, h) = (flow.width, flow.height);
    let parallel = parallel && w * h >= SOR_PARALLEL_MIN_PIXELS;
    let threshold = f64::from(tolerance) * f64::from(tolerance) * (w * h) as f64;
    let mut sums: Vec<f32> = Vec::with_capacity(h);
    for it in 1..=max_iterations {
        sums.clear();
        let [ue, uo] = &mut flow.u;
        let [ve, vo] = &mut flow.v;
        let [de, dodd] = &mut flow.delta;
        let job = HalfSweep {
            w,
            h,
            omega,
            parallel,
        };
        job.run((ue, ve, de), (uo, vo), &coeffs[0], 0, &mut sums);
        job.run((uo, vo, dodd), (ue, ve), &coeffs[1], 1, &mut sums);
        // Summed in a fixed order, so the serial and parallel paths agree exactly.
        let total: f64 = sums.iter().map(|&s| f64::from(s)).sum();
        if total < threshold {
            return it;
        }
    }
    max_iterations
}

struct HalfSweep {
    w: usize,
    h: usize,
    omega: f32,
    parallel: bool,
}

type Rows<'a> = (&'a mut [f32], &'a mut [f32], &'a mut [f32]);

impl HalfSweep {
    /// Updates every row of parity `parity` (held in `mine`: u, v, delta), reading the rows of
    /// the other parity from `other`. Pushes one sum of squared changes per row onto `sums`.
    fn run(
        &self,
        mine: Rows<'_>,
        other: (&[f32], &[f32]),
        coeffs: &[Coeff],
        parity: usize,
        sums: &mut Vec<f32>,
    ) {
        let HalfSweep {
            w,
            h,
            omega,
            parallel,
        } = *self;
        let (ou, ov) = other;
        let row_job = |k: usize, urow: &mut [f32], vrow: &mut [f32], drow: &mut [f32]| -> f32 {
            let r = 2 * k + parity;
            // Rows r−1 and r+1 are rows (r−1)/2 and (r+1)/2 of `other`.
            let up = (r > 0).then(|| (r - 1) / 2);
            let down = (r + 1 < h).then_some(r.div_ceil(2));
            let up = up.map(|i| (row_of(ou, i, w), row_of(ov, i, w)));
            let down = down.map(|i| (row_of(ou, i, w), row_of(ov, i, w)));
            update_row(urow, vrow, drow, up, down, row_of(coeffs, k, w), omega);
            sum_lanes(drow)
        };
        let (mu, mv, md) = mine;
        let rows = mu.len() / w;
        if parallel {
            let part: Vec<f32> = mu
                .par_chunks_mut(w)
                .zip(mv.par_chunks_mut(w))
                .zip(md.par_chunks_mut(w))
                .enumerate()
                // One task per thread: the rows are equal work, and every task hand-off costs.
                .with_min_len(rows_per_task(rows))
                .map(|(k, ((urow, vrow), drow))| row_job(k, urow, vrow, drow))
                .collect();
            sums.extend(part);
        } else {
            sums.extend(
                mu.chunks_mut(w)
                    .zip(mv.chunks_mut(w))
                    .zip(md.chunks_mut(w))
                    .enumerate()
                    .map(|(k, ((urow, vrow), drow))| row_job(k, urow, vrow, drow)),
            );
        }
    }
}

/// Rows per rayon task so that a pass splits into about one task per thread.
fn rows_per_task(rows: usize) -> usize {
    rows.div_ceil(rayon::current_num_threads().max(1)).max(1)
}

/// Row `idx` of a buffer of `w`-long rows.
#[inline]
fn row_of<T>(buf: &[T], idx: usize, w: usize) -> &[T] {
    &buf[idx * w..(idx + 1) * w]
}

/// Sum with eight independent accumulators (vectorisable, and a fixed order).
fn sum_lanes(d: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = d.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for ch in chunks {
        for (a, x) in acc.iter_mut().zip(ch) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + rest
}

type RowPair<'a> = Option<(&'a [f32], &'a [f32])>;

/// A neighbour row seen from a run of same-colour pixels: the pixel above/below (`c`) and its
/// left/right neighbours (`l`, `r`), each a contiguous run of the permuted row.
struct Nbr<'a> {
    c: &'a [f32],
    l: &'a [f32],
    r: &'a [f32],
}

/// One SOR pass over a permuted row: even columns, then odd columns (which see the updated
/// even ones).
fn update_row(
    u: &mut [f32],
    v: &mut [f32],
    d: &mut [f32],
    up: RowPair<'_>,
    down: RowPair<'_>,
    c: &[Coeff],
    omega: f32,
) {
    let w = u.len();
    let me = w.div_ceil(2);
    let mo = w / 2;
    let (Some((uu, vu)), Some((ud, vd))) = (up, down) else {
        for j in (0..w).step_by(2).chain((1..w).step_by(2)) {
            general_pixel(u, v, d, up, down, c, omega, j);
        }
        return;
    };
    // Even columns 2m, interior m ∈ [1, mo): left/right are odd m−1, m.
    if mo >= 2 {
        let (ue, uo) = u.split_at_mut(me);
        let (ve, vo) = v.split_at_mut(me);
        relax_run(
            &mut ue[1..mo],
            &mut ve[1..mo],
            &mut d[1..mo],
            &c[1..mo],
            (&uo[..mo - 1], &uo[1..mo]),
            (&vo[..mo - 1], &vo[1..mo]),
            [
                Nbr {
                    c: &uu[1..mo],
                    l: &uu[me..me + mo - 1],
                    r: &uu[me + 1..me + mo],
                },
                Nbr {
                    c: &ud[1..mo],
                    l: &ud[me..me + mo - 1],
                    r: &ud[me + 1..me + mo],
                },
            ],
            [
                Nbr {
                    c: &vu[1..mo],
                    l: &vu[me..me + mo - 1],
                    r: &vu[me + 1..me + mo],
                },
                Nbr {
                    c: &vd[1..mo],
                    l: &vd[me..me + mo - 1],
                    r: &vd[me + 1..me + mo],
                },
            ],
            omega,
        );
    }
    general_pixel(u, v, d, up, down, c, omega, 0);
    if w % 2 == 1 && w > 1 {
        // The last even column has no right neighbour.
        general_pixel(u, v, d, up, down, c, omega, w - 1);
    }
    // Odd columns 2m + 1, interior m ∈ [0, n): left/right are even m, m + 1.
    let n = mo.min(me - 1);
    if n >= 1 {
        let (ue, uo) = u.split_at_mut(me);
        let (ve, vo) = v.split_at_mut(me);
        relax_run(
            &mut uo[..n],
            &mut vo[..n],
            &mut d[me..me + n],
            &c[me..me + n],
            (&ue[..n], &ue[1..=n]),
            (&ve[..n], &ve[1..=n]),
            [
                Nbr {
                    c: &uu[me..me + n],
                    l: &uu[..n],
                    r: &uu[1..=n],
                },
                Nbr {
                    c: &ud[me..me + n],
                    l: &ud[..n],
                    r: &ud[1..=n],
                },
            ],
            [
                Nbr {
                    c: &vu[me..me + n],
                    l: &vu[..n],
                    r: &vu[1..=n],
                },
                Nbr {
                    c: &vd[me..me + n],
                    l: &vd[..n],
                    r: &vd[1..=n],
                },
            ],
            omega,
        );
    }
    if w.is_multiple_of(2) {
        // The last odd column has no right neighbour.
        general_pixel(u, v, d, up, down, c, omega, w - 1);
    }
}

/// The relaxed block update of a contiguous run of same-colour pixels with all 8 neighbours.
/// `own` are the left/right neighbours in the same row, `nu`/`nv` the rows above and below.
#[allow(clippy::too_many_arguments)] // internal kernel; the arguments are the stencil
#[inline(always)]
fn relax_run(
    u: &mut [f32],
    v: &mut [f32],
    d: &mut [f32],
    c: &[Coeff],
    own_u: (&[f32], &[f32]),
    own_v: (&[f32], &[f32]),
    nu: [Nbr<'_>; 2],
    nv: [Nbr<'_>; 2],
    omega: f32,
) {
    let n = u.len();
    let (v, d, c) = (&mut v[..n], &mut d[..n], &c[..n]);
    let (ul, ur, vl, vr) = (&own_u.0[..n], &own_u.1[..n], &own_v.0[..n], &own_v.1[..n]);
    let (auc, aul, aur) = (&nu[0].c[..n], &nu[0].l[..n], &nu[0].r[..n]);
    let (buc, bul, bur) = (&nu[1].c[..n], &nu[1].l[..n], &nu[1].r[..n]);
    let (avc, avl, avr) = (&nv[0].c[..n], &nv[0].l[..n], &nv[0].r[..n]);
    let (bvc, bvl, bvr) = (&nv[1].c[..n], &nv[1].l[..n], &nv[1].r[..n]);
    for m in 0..n {
        let ub =
            EDGE * (ul[m] + ur[m] + auc[m] + buc[m]) + DIAG * (aul[m] + aur[m] + bul[m] + bur[m]);
        let vb =
            EDGE * (vl[m] + vr[m] + avc[m] + bvc[m]) + DIAG * (avl[m] + avr[m] + bvl[m] + bvr[m]);
        let k = c[m];
        let t = (k[0] * ub + k[1] * vb + k[2]) * k[3];
        let du = omega * (ub - k[0] * t - u[m]);
        let dv = omega * (vb - k[1] * t - v[m]);
        u[m] += du;
        v[m] += dv;
        d[m] = du * du + dv * dv;
    }
}

/// The relaxed block update of one pixel given its neighbour averages; returns |Δ|².
#[inline(always)]
fn relax(u: &mut f32, v: &mut f32, ub: f32, vb: f32, c: Coeff, omega: f32) -> f32 {
    let t = (c[0] * ub + c[1] * vb + c[2]) * c[3];
    let du = omega * (ub - c[0] * t - *u);
    let dv = omega * (vb - c[1] * t - *v);
    *u += du;
    *v += dv;
    du * du + dv * dv
}

/// General update for the pixel in column `j` of a permuted row, any neighbours missing
/// (renormalised weights).
#[allow(clippy::too_many_arguments)] // internal helper
fn general_pixel(
    u: &mut [f32],
    v: &mut [f32],
    d: &mut [f32],
    up: RowPair<'_>,
    down: RowPair<'_>,
    coeffs: &[Coeff],
    omega: f32,
    j: usize,
) {
    let w = u.len();
    let mut su = 0.0;
    let mut sv = 0.0;
    let mut weight = 0.0;
    let mut add = |cu: f32, cv: f32, wt: f32| {
        su += wt * cu;
        sv += wt * cv;
        weight += wt;
    };
    let left = j.checked_sub(1).map(|c| pos(c, w));
    let right = (j + 1 < w).then(|| pos(j + 1, w));
    for col in [left, right].into_iter().flatten() {
        add(u[col], v[col], EDGE);
    }
    let k = pos(j, w);
    for (ru, rv) in [up, down].into_iter().flatten() {
        add(ru[k], rv[k], EDGE);
        for col in [left, right].into_iter().flatten() {
            add(ru[col], rv[col], DIAG);
        }
    }
    let (ub, vb) = if weight > 0.0 {
        (su / weight, sv / weight)
    } else {
        // A 1×1 image: no smoothness term, the block solve is the pure data term.
        (u[k], v[k])
    };
    d[k] = relax(&mut u[k], &mut v[k], ub, vb, coeffs[k], omega);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(w: usize, h: usize) -> (Vec<f32>, Vec<f32>, [Vec<Coeff>; 2]) {
        let i1: Vec<f32> = (0..w * h)
            .map(|k| ((k * 37 % 97) as f32 / 97.0).sin())
            .collect();
        let i2: Vec<f32> = (0..w * h)
            .map(|k| ((k * 53 % 89) as f32 / 89.0).cos())
            .collect();
        let zeros = vec![0.0; w * h];
        let mut c = [Vec::new(), Vec::new()];
        data_term(
            &i1,
            &i2,
            &SplitFlow::from_rows(&zeros, &zeros, w, h),
            0.01,
            false,
            &mut c,
        );
        (i1, i2, c)
    }

    #[test]
    fn split_layout_round_trips() {
        for (w, h) in [(5, 1), (4, 4), (3, 7)] {
            let u: Vec<f32> = (0..w * h).map(|k| k as f32).collect();
            let v: Vec<f32> = (0..w * h).map(|k| -(k as f32)).collect();
            let s = SplitFlow::from_rows(&u, &v, w, h);
            assert_eq!(s.u[0].len() + s.u[1].len(), w * h);
            let (mut u2, mut v2) = (vec![0.0; w * h], vec![0.0; w * h]);
            s.to_rows(&mut u2, &mut v2);
            assert_eq!((u, v), (u2, v2));
        }
    }

    #[test]
    fn cube_derivatives_of_a_linear_ramp_are_exact() {
        let (w, h) = (6, 5);
        let i1: Vec<f32> = (0..h)
            .flat_map(|y| (0..w).map(move |x| 0.3 * x as f32 + 0.1 * y as f32))
            .collect();
        let i2: Vec<f32> = i1.iter().map(|x| x + 0.05).collect();
        let zeros = vec![0.0; w * h];
        let mut c = [Vec::new(), Vec::new()];
        data_term(
            &i1,
            &i2,
            &SplitFlow::from_rows(&zeros, &zeros, w, h),
            1.0,
            false,
            &mut c,
        );
        for k in c.into_iter().flatten() {
            assert!(
                (k[0] - 0.3).abs() < 1e-5
                    && (k[1] - 0.1).abs() < 1e-5
                    && (k[2] - 0.05).abs() < 1e-5
            );
        }
    }

    #[test]
    fn sor_converges_to_the_fixed_point_for_any_omega() {
        let (w, h) = (13, 9);
        let (_, _, c) = problem(w, h);
        let zeros = vec![0.0; w * h];
        let mut reference = SplitFlow::from_rows(&zeros, &zeros, w, h);
        sor(&mut reference, &c, 1.0, 0.0, 4000, false);
        for omega in [0.7, 1.5, 1.9] {
            let mut f = SplitFlow::from_rows(&zeros, &zeros, w, h);
            sor(&mut f, &c, omega, 0.0, 4000, false);
            let flat = |s: &SplitFlow| {
                [&s.u[0], &s.u[1], &s.v[0], &s.v[1]]
                    .into_iter()
                    .flatten()
                    .copied()
                    .collect::<Vec<f32>>()
            };
            for (a, b) in flat(&f).iter().zip(&flat(&reference)) {
                assert!(
                    (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                    "omega {omega}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn degenerate_sizes_do_not_panic() {
        for (w, h) in [(1, 1), (1, 4), (4, 1), (2, 2), (3, 3), (5, 2)] {
            let (_, _, c) = problem(w, h);
            let zeros = vec![0.0; w * h];
            let mut f = SplitFlow::from_rows(&zeros, &zeros, w, h);
            sor(&mut f, &c, 1.5, 0.0, 50, false);
            assert!(
                [&f.u[0], &f.u[1], &f.v[0], &f.v[1]]
                    .into_iter()
                    .flatten()
                    .all(|x| x.is_finite())
            );
        }
    }
}

/// The sweeps equal a plain lexicographic-free reference: a straightforward implementation of
/// the same ordering on the row-major grid.
#[cfg(test)]
mod reference {
    use super::*;

    /// Red-black-by-rows SOR on the row-major grid, written for clarity.
    fn naive_sweep(u: &mut [f32], v: &mut [f32], c: &[Coeff], w: usize, h: usize, omega: f32) {
        for row_parity in 0..2 {
            for i in (row_parity..h).step_by(2) {
                for col_parity in 0..2 {
                    for j in (col_parity..w).step_by(2) {
                        let (mut su, mut sv, mut wt) = (0.0f32, 0.0f32, 0.0f32);
                        for di in -1i32..=1 {
                            for dj in -1i32..=1 {
                                if di == 0 && dj == 0 {
                                    continue;
                                }
                                let (ii, jj) = (i as i32 + di, j as i32 + dj);
                                if ii < 0 || jj < 0 || ii >= h as i32 || jj >= w as i32 {
                                    continue;
                                }
                                let k = ii as usize * w + jj as usize;
                                let weight = if di == 0 || dj == 0 { EDGE } else { DIAG };
                                su += weight * u[k];
                                sv += weight * v[k];
                                wt += weight;
                            }
                        }
                        let k = i * w + j;
                        let (ub, vb) = if wt > 0.0 {
                            (su / wt, sv / wt)
                        } else {
                            (u[k], v[k])
                        };
                        let (mut uk, mut vk) = (u[k], v[k]);
                        relax(&mut uk, &mut vk, ub, vb, c[k], omega);
                        u[k] = uk;
                        v[k] = vk;
                    }
                }
            }
        }
    }

    #[test]
    fn fast_sweep_matches_the_naive_sweep() {
        for (w, h) in [(9, 7), (10, 6), (2, 3), (3, 2), (1, 5), (16, 1)] {
            let i1: Vec<f32> = (0..w * h)
                .map(|k| ((k * 37 % 97) as f32 / 9.0).sin())
                .collect();
            let i2: Vec<f32> = (0..w * h)
                .map(|k| ((k * 53 % 89) as f32 / 7.0).cos())
                .collect();
            let u0: Vec<f32> = (0..w * h).map(|k| (k % 5) as f32 * 0.1).collect();
            let v0: Vec<f32> = (0..w * h).map(|k| (k % 3) as f32 * -0.2).collect();
            let mut split_c = [Vec::new(), Vec::new()];
            data_term(
                &i1,
                &i2,
                &SplitFlow::from_rows(&u0, &v0, w, h),
                0.05,
                false,
                &mut split_c,
            );
            let mut c = vec![[0.0; 4]; w * h];
            merge_layout(&split_c, w, &mut c);
            let (mut u, mut v) = (u0.clone(), v0.clone());
            for _ in 0..3 {
                naive_sweep(&mut u, &mut v, &c, w, h, 1.7);
            }
            let mut f = SplitFlow::from_rows(&u0, &v0, w, h);
            sor(&mut f, &split_c, 1.7, 0.0, 3, false);
            let (mut u2, mut v2) = (vec![0.0; w * h], vec![0.0; w * h]);
            f.to_rows(&mut u2, &mut v2);
            for k in 0..w * h {
                assert!(
                    (u[k] - u2[k]).abs() < 1e-5 && (v[k] - v2[k]).abs() < 1e-5,
                    "{w}x{h} at {k}: {} {} vs {} {}",
                    u[k],
                    v[k],
                    u2[k],
                    v2[k]
                );
            }
        }
    }
}
