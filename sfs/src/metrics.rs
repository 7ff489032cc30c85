//! Error measures of a height field against another (a reconstruction against the ground
//! truth, a fluid surface against its targets), as `fluidrec demo` and `xtask validate`
//! report them.
//!
//! - **Depth error** (the paper's §7.2, after Nie et al.): `e = √(Σ (z_GT − z_RE)² / n)`;
//!   *raw* is that formula as printed, *shape* first removes the frame's mean difference
//!   (`std(z_GT − z_RE)`: the error of the surface's form with the water level taken out).
//! - **Holes**: pixels whose fluid surface is missing (NaN) or more than one particle spacing
//!   below the surface target layer the guidance pulls towards.
//! - **Detail**: both fields high-passed (`z − G_s z`, NaN filled with the mean first);
//!   *detail gain* = `⟨HP_RE, HP_GT⟩ / ⟨HP_GT, HP_GT⟩` (the share of the true small-scale
//!   relief reproduced in phase; noise does not count), *HP energy ratio* =
//!   `⟨HP_RE, HP_RE⟩ / ⟨HP_GT, HP_GT⟩` (all small-scale energy, noise included).
//!
//! Fields are row-major `cols × rows` slices of `f32`; `keep` selects the pixels that count.
//!
//! ```
//! let truth = [0.10, 0.11, 0.12, 0.13];
//! let reconstruction = [0.12, 0.13, 0.14, 0.15];
//! let e = sfs::metrics::depth_error(&truth, &reconstruction, |_| true);
//! assert!((e.raw - 0.02).abs() < 1e-6 && e.shape < 1e-6 && (e.offset - 0.02).abs() < 1e-6);
//! ```

/// The depth error of one field against another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthError {
    /// Root mean square of the difference (m).
    pub raw: f32,
    /// Standard deviation of the difference: the raw error with the mean level removed (m).
    pub shape: f32,
    /// Mean of the second field minus the first (m).
    pub offset: f32,
    /// Pixels that counted (both finite and kept).
    pub count: usize,
}

/// The sums behind [`depth_error`], in `f64`: of the difference `a − b` (taken in `f32`) and
/// of its square, over the pixels where `keep` holds and both fields are finite.
///
/// ```
/// let d = sfs::metrics::DifferenceSums::new(&[1.0, 2.0, f32::NAN], &[0.5, 2.5, 1.0], |_| true);
/// assert_eq!((d.sum, d.sum_sq, d.count), (0.0, 0.5, 2));
/// assert_eq!(d.rms(), 0.5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DifferenceSums {
    /// `Σ (a − b)`.
    pub sum: f64,
    /// `Σ (a − b)²`.
    pub sum_sq: f64,
    /// Pixels that counted.
    pub count: usize,
}

impl DifferenceSums {
    /// The sums of `a − b` over the pixels where `keep` holds and both are finite.
    pub fn new(a: &[f32], b: &[f32], keep: impl Fn(usize) -> bool) -> Self {
        let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
        for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
            if keep(i) && x.is_finite() && y.is_finite() {
                let d = (x - y) as f64;
                s += d;
                s2 += d * d;
                n += 1;
            }
        }
        Self {
            sum: s,
            sum_sq: s2,
            count: n,
        }
    }

    /// Root mean square of the difference in `f64` ([`DepthError::raw`] before its rounding
    /// to `f32`); NaN when no pixel counted.
    pub fn rms(&self) -> f64 {
        (self.sum_sq / self.count as f64).sqrt()
    }
}

/// The depth error of `b` against `a` over the pixels where `keep` holds and both are
/// finite (NaN fields and a zero count when there is none).
pub fn depth_error(a: &[f32], b: &[f32], keep: impl Fn(usize) -> bool) -> DepthError {
    let sums = DifferenceSums::new(a, b, keep);
    let (s, s2, n) = (sums.sum, sums.sum_sq, sums.count);
    if n == 0 {
        return DepthError {
            raw: f32::NAN,
            shape: f32::NAN,
            offset: f32::NAN,
            count: 0,
        };
    }
    let mean = s / n as f64;
    let raw = sums.rms();
    let shape = (s2 / n as f64 - mean * mean).max(0.0).sqrt();
    DepthError {
        raw: raw as f32,
        shape: shape as f32,
        offset: -mean as f32,
        count: n,
    }
}

/// Mean and standard deviation of the finite values (NaN for none).
pub fn mean_std(v: &[f32]) -> (f32, f32) {
    mean_std_of(v.iter().copied())
}

/// [`mean_std`] of the finite values an iterator yields, in its order: e.g. every frame of a
/// sequence pooled, `mean_std_of(frames.iter().flat_map(|f| f.data.iter().copied()))`.
pub fn mean_std_of(values: impl IntoIterator<Item = f32>) -> (f32, f32) {
    let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
    for x in values.into_iter().filter(|x| x.is_finite()) {
        s += x as f64;
        s2 += (x as f64).powi(2);
        n += 1;
    }
    if n == 0 {
        return (f32::NAN, f32::NAN);
    }
    let m = s / n as f64;
    (m as f32, (s2 / n as f64 - m * m).max(0.0).sqrt() as f32)
}

/// The interior mask: pixels at least `border` pixels from every edge.
pub fn interior(cols: usize, rows: usize, border: usize) -> impl Fn(usize) -> bool {
    move |i| {
        let (c, r) = (i % cols, i / cols);
        c >= border && r >= border && c + border < cols && r + border < rows
    }
}

/// High-pass `z − G_s z` after filling NaN with the mean.
pub fn high_pass(z: &[f32], cols: usize, rows: usize, sigma_px: f32) -> Vec<f32> {
    let (m, _) = mean_std(z);
    let filled: Vec<f32> = z
        .iter()
        .map(|v| if v.is_finite() { *v } else { m })
        .collect();
    let low = blur_grid(&filled, cols, rows, sigma_px);
    filled.iter().zip(&low).map(|(a, b)| a - b).collect()
}

/// Detail gain and high-pass energy ratio of `re` against `gt` over `keep`.
pub fn detail(
    gt: &[f32],
    re: &[f32],
    cols: usize,
    rows: usize,
    sigma_px: f32,
    keep: impl Fn(usize) -> bool,
) -> (f32, f32) {
    let hg = high_pass(gt, cols, rows, sigma_px);
    let hr = high_pass(re, cols, rows, sigma_px);
    let (mut gg, mut rg, mut rr) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..gt.len() {
        if keep(i) {
            let (g, r) = (hg[i] as f64, hr[i] as f64);
            gg += g * g;
            rg += r * g;
            rr += r * r;
        }
    }
    if gg <= 0.0 {
        return (f32::NAN, f32::NAN);
    }
    ((rg / gg) as f32, (rr / gg) as f32)
}

/// Holes: interior pixels with no fluid or a surface more than `spacing` below `target`.
pub fn holes(surface: &[f32], target: &[f32], spacing: f32, keep: impl Fn(usize) -> bool) -> usize {
    surface
        .iter()
        .zip(target)
        .enumerate()
        .filter(|(i, (z, t))| keep(*i) && (!z.is_finite() || **z < **t - spacing))
        .count()
}

/// Summary over frames: mean and maximum of a measure (NaN frames skipped).
pub fn mean_max(values: impl Iterator<Item = f32>) -> (f32, f32) {
    let (mut s, mut n, mut mx) = (0.0f64, 0usize, f32::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        s += v as f64;
        n += 1;
        mx = mx.max(v);
    }
    if n == 0 {
        (f32::NAN, f32::NAN)
    } else {
        ((s / n as f64) as f32, mx)
    }
}

/// Separable Gaussian blur of a `cols × rows` grid (σ in px), borders clamped.
pub fn blur_grid(data: &[f32], cols: usize, rows: usize, sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 {
        return data.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let weights: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = weights.iter().sum();
    let pass = |src: &[f32], along_rows: bool| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for r in 0..rows {
            for c in 0..cols {
                let mut s = 0.0;
                for (k, w) in weights.iter().enumerate() {
                    let o = k as isize - radius;
                    let (cc, rr) = if along_rows {
                        ((c as isize + o).clamp(0, cols as isize - 1) as usize, r)
                    } else {
                        (c, (r as isize + o).clamp(0, rows as isize - 1) as usize)
                    };
                    s += w * src[rr * cols + cc];
                }
                out[r * cols + c] = s / norm;
            }
        }
        out
    };
    let tmp = pass(data, true);
    pass(&tmp, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_split_level_from_shape() {
        let gt = [1.0, 2.0, 3.0, 4.0];
        let re = [1.5, 2.5, 3.5, 4.5];
        let e = depth_error(&gt, &re, |_| true);
        assert!((e.raw - 0.5).abs() < 1e-6 && e.shape.abs() < 1e-6);
        assert!((e.offset - 0.5).abs() < 1e-6);
        assert_eq!(e.count, 4);
        let nan = [1.0, f32::NAN, 3.0, 4.0];
        assert_eq!(depth_error(&gt, &nan, |_| true).count, 3);
    }

    #[test]
    fn detail_gain_is_one_for_the_truth_and_half_for_half() {
        let (cols, rows) = (40, 30);
        let gt: Vec<f32> = (0..cols * rows)
            .map(|i| ((i % cols) as f32 * 0.9).sin() + ((i / cols) as f32 * 0.7).cos())
            .collect();
        let half: Vec<f32> = gt.iter().map(|z| 0.5 * z + 3.0).collect();
        let keep = interior(cols, rows, 4);
        let (g, e) = detail(&gt, &gt, cols, rows, 3.0, &keep);
        assert!((g - 1.0).abs() < 1e-5 && (e - 1.0).abs() < 1e-5);
        let (g, e) = detail(&gt, &half, cols, rows, 3.0, &keep);
        assert!((g - 0.5).abs() < 1e-4 && (e - 0.25).abs() < 1e-4, "{g} {e}");
    }

    #[test]
    fn holes_count_missing_and_sunken_columns() {
        let target = [0.1; 4];
        let surface = [0.1, f32::NAN, 0.05, 0.095];
        assert_eq!(holes(&surface, &target, 0.02, |_| true), 2);
    }

    #[test]
    fn blur_keeps_a_constant_and_the_mean_of_a_ramp() {
        let (cols, rows) = (12, 9);
        let flat = vec![2.5f32; cols * rows];
        assert!(
            blur_grid(&flat, cols, rows, 1.5)
                .iter()
                .all(|v| (v - 2.5).abs() < 1e-5)
        );
        let ramp: Vec<f32> = (0..cols * rows).map(|i| (i % cols) as f32).collect();
        let smooth = blur_grid(&ramp, cols, rows, 1.0);
        // Inside, a symmetric kernel leaves a linear ramp as it is.
        assert!((smooth[4 * cols + 6] - 6.0).abs() < 1e-4);
    }
}
