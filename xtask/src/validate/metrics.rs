//! Per-frame error measures of a reconstruction against the ground truth.
//!
//! - **Depth error** (paper §7.2, after Nie et al.): `e = √(Σ (z_GT − z_RE)² / n)`.
//!   *raw* is that formula as printed; *shape* first removes the frame's mean difference
//!   (`e_shape = std(z_GT − z_RE)`), i.e. the error of the surface's form with the water level
//!   taken out. Both are also given as a fraction of the frame's wave σ = `std(z_GT)`.
//! - **Holes**: pixels whose fluid surface is missing (NaN) or more than one particle spacing
//!   below the run's own surface target layer `ΔH + (H − mean H)` (what the guidance pulls
//!   towards), as in the guided wave scenario test of the guiding crate.
//! - **Detail kept**: both surfaces high-passed (`z − G_s z`, `s` = 3 particle spacings, NaN
//!   filled with the frame mean first); *detail gain* = `⟨HP_RE, HP_GT⟩ / ⟨HP_GT, HP_GT⟩` (the
//!   share of the true small-scale relief reproduced, in phase; noise does not count),
//!   *HP energy ratio* = `⟨HP_RE, HP_RE⟩ / ⟨HP_GT, HP_GT⟩` (all small-scale energy, noise
//!   included).
//!
//! The fluid-surface measures use the interior of the frame, a border of two particle
//! spacings left out (the same region for every model); the SfS measures use every pixel.

use super::scenes::blur;

/// What one frame's comparison gave.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct FrameMetrics {
    /// Frame index (0-based).
    pub frame: usize,
    /// Wave σ of the ground truth (m).
    pub wave_std: f32,
    /// SfS height: raw e (m).
    pub sfs_raw: f32,
    /// SfS height: e with the mean difference removed (m).
    pub sfs_shape: f32,
    /// Fluid surface: raw e over the finite interior pixels (m).
    pub surf_raw: f32,
    /// Fluid surface: e with the mean difference removed (m).
    pub surf_shape: f32,
    /// Fluid surface mean minus ground-truth mean (m), over the finite interior pixels.
    pub surf_offset: f32,
    /// Interior pixels without fluid (NaN).
    pub surf_nan: usize,
    /// Interior pixels.
    pub interior: usize,
    /// Holes (NaN or more than a spacing below the target layer).
    pub holes: usize,
    /// Detail gain of the fluid surface (1 = all of the true relief).
    pub detail_gain: f32,
    /// High-pass energy ratio of the fluid surface.
    pub hp_energy: f32,
    /// Fluid particles at the end of the frame.
    pub particles: usize,
    /// Wall-clock seconds of the frame's guided simulation.
    pub simulate_seconds: f64,
    /// SPH steps of the frame's guided simulation.
    pub steps: usize,
    /// Tracking fidelity from `run.json` (`guiding::Tracking`; NaN when not recorded):
    /// correlation of the fluid surface with the surface target layer, level removed.
    pub tracking_correlation: f32,
    /// Std of the fluid surface over the targets' std.
    pub tracking_amplitude_ratio: f32,
    /// RMS of fluid surface − targets (level removed) over the targets' std.
    pub tracking_error: f32,
}

/// Root mean square of `a − b` (raw) and the standard deviation of `a − b` (shape), and the
/// mean of `b − a`, over the pixels where `keep` holds and both are finite.
pub fn errors(a: &[f32], b: &[f32], keep: impl Fn(usize) -> bool) -> (f32, f32, f32, usize) {
    let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        if keep(i) && x.is_finite() && y.is_finite() {
            let d = (x - y) as f64;
            s += d;
            s2 += d * d;
            n += 1;
        }
    }
    if n == 0 {
        return (f32::NAN, f32::NAN, f32::NAN, 0);
    }
    let mean = s / n as f64;
    let raw = (s2 / n as f64).sqrt();
    let shape = (s2 / n as f64 - mean * mean).max(0.0).sqrt();
    (raw as f32, shape as f32, -mean as f32, n)
}

/// Mean and standard deviation of the finite values.
pub fn mean_std(v: &[f32]) -> (f32, f32) {
    let (mut s, mut s2, mut n) = (0.0f64, 0.0f64, 0usize);
    for &x in v.iter().filter(|x| x.is_finite()) {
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
    let low = blur(&filled, cols, rows, sigma_px);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_split_level_from_shape() {
        let gt = [1.0, 2.0, 3.0, 4.0];
        let re = [1.5, 2.5, 3.5, 4.5];
        let (raw, shape, offset, n) = errors(&gt, &re, |_| true);
        assert!((raw - 0.5).abs() < 1e-6 && shape.abs() < 1e-6 && (offset - 0.5).abs() < 1e-6);
        assert_eq!(n, 4);
        let nan = [1.0, f32::NAN, 3.0, 4.0];
        assert_eq!(errors(&gt, &nan, |_| true).3, 3);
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
}
