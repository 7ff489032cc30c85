//! Video preprocessing (paper §7.1): illumination correction and a Gaussian low-pass.
//!
//! Three illumination corrections are offered, all judged by their effect on SfS error (a
//! smooth intensity error integrates into a frame-scale height error, so "looks even" is not
//! the criterion):
//! - [`IlluminationCorrection::Gamma2d`], the paper's adaptive 2D gamma (Liu et al. 2016): the
//!   illumination component `L` is the equally weighted mean of Gaussian blurs at 15, 80 and
//!   250 px, and each pixel becomes `O = I^γ` with `γ = 0.5^((m − L)/m)`, `m = mean(L)`.
//!   It brightens dark regions and darkens bright ones, but only partly flattens a smooth
//!   illumination change, which still integrates into a large SfS height error.
//! - [`IlluminationCorrection::LocalMean`]: divide by a local mean,
//!   `O = I · m / G_σ(I)` with `σ` = [`PreprocessParams::local_mean_sigma_px`]. It removes any
//!   illumination shape at scales above `σ`, but also the shading of broad bumps and swells.
//! - [`IlluminationCorrection::Polynomial`] (the default): divide by `exp(P)`, `P` a degree-2
//!   polynomial fitted to `ln I`. It models ramps and vignetting exactly and leaves everything
//!   finer than the frame alone; it had the best worst case in our measurements (see the crate
//!   documentation).
//!
//! Any correction also removes some genuine large-scale shading, so it is applied only when the
//! frame's smooth illumination varies by more than [`PreprocessParams::illumination_threshold`].

use image::{ImageBuffer, Luma};

use crate::frame::Frame;
use crate::solver::SfsError;

/// Which illumination correction [`preprocess`] applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum IlluminationCorrection {
    /// Leave the illumination alone.
    None,
    /// The paper's adaptive 2D gamma on the multi-scale Gaussian illumination component.
    Gamma2d,
    /// Divide by the local mean (Gaussian of σ = `local_mean_sigma_px`), keeping the global mean.
    LocalMean,
    /// Divide by `exp(P(x, y))`, `P` the least-squares polynomial of degree
    /// `polynomial_degree` fitted to `ln I`: removes smooth illumination (ramps, broad spots)
    /// without touching structure finer than the frame.
    #[default]
    Polynomial,
}

/// Preprocessing parameters; each step can be switched off.
#[derive(Debug, Clone, PartialEq)]
pub struct PreprocessParams {
    /// Illumination correction. Default [`IlluminationCorrection::Polynomial`].
    pub illumination: IlluminationCorrection,
    /// Gaussian scales (σ, px) of the illumination component for the 2D gamma, weighted
    /// equally. Default `[15, 80, 250]` (Liu et al. 2016).
    pub gamma_scales_px: Vec<f32>,
    /// σ (px) of the local mean divided out by [`IlluminationCorrection::LocalMean`]. Default 15.
    pub local_mean_sigma_px: f32,
    /// Apply the illumination correction only when the frame's smooth illumination (a
    /// degree-2 polynomial fit of `ln I`) varies by more than this fraction of its mean across
    /// the frame; `0` always corrects. Every correction also removes some genuine large-scale
    /// shading of the waves, which SfS integrates into frame-scale height errors, so frames
    /// that are already evenly lit are better left alone. Default 0.1 (measured: evenly lit
    /// rendered frames 0.008–0.064, a ±35 % ramp 0.69; ramps weaker than about ±5 % are
    /// therefore left alone).
    pub illumination_threshold: f32,
    /// Degree of the polynomial of [`IlluminationCorrection::Polynomial`]. Default 2.
    pub polynomial_degree: usize,
    /// σ (px) of the Gaussian low-pass against foam, spray and specks; `0` disables it.
    /// Default 1.5.
    pub lowpass_sigma_px: f32,
    /// Replace isolated outliers (foam specks, sun glints, dead pixels) by their 5×5 median
    /// before anything else ([`despeckle`]). A low-pass only smears a speck into a bump that
    /// SfS reads as relief, and a few saturated pixels skew the image statistics the light
    /// estimate rests on. Default true.
    pub despeckle: bool,
    /// Replace sun glints before everything else ([`deglint`]): pixels at the sensor's
    /// saturation ([`SATURATION`]) and, with `Some(k)`, pixels more than `k` robust standard
    /// deviations above the frame's median, grown by one pixel, filled in smoothly from their
    /// surroundings. `None` leaves them; `Some(f32::INFINITY)` replaces saturated pixels only.
    /// Default `None` (measured in the crate's `glossy` module docs).
    pub deglint: Option<f32>,
}

impl Default for PreprocessParams {
    fn default() -> Self {
        Self {
            illumination: IlluminationCorrection::Polynomial,
            gamma_scales_px: vec![15.0, 80.0, 250.0],
            local_mean_sigma_px: 15.0,
            illumination_threshold: 0.1,
            polynomial_degree: 2,
            lowpass_sigma_px: 1.5,
            despeckle: true,
            deglint: None,
        }
    }
}

/// Largest Gaussian low-pass σ in pixels: its kernel has 6σ + 1 taps, and beyond 100 px the
/// low-pass removes the waves themselves (`lowpass 1e9` overflowed the filter's kernel size).
pub const MAX_LOWPASS_PX: f32 = 100.0;

/// Largest σ (px) of any blur in preprocessing (the illumination scales, the local mean):
/// [`gaussian_blur`] caps σ here, where a frame of up to ~3000 px is already flattened to
/// its large-scale trend.
pub const MAX_BLUR_SIGMA_PX: f32 = 1000.0;

/// Largest degree of the illumination polynomial: a degree-`n` fit in two variables has
/// `(n + 1)(n + 2)/2` terms, and beyond 8 it follows the waves rather than the light.
pub const MAX_POLYNOMIAL_DEGREE: usize = 8;

impl PreprocessParams {
    /// Check every field: σ values finite and within [`MAX_LOWPASS_PX`] (the low-pass) or
    /// [`MAX_BLUR_SIGMA_PX`] (the illumination scales), the threshold finite and ≥ 0, the
    /// polynomial degree at most [`MAX_POLYNOMIAL_DEGREE`].
    pub fn validate(&self) -> Result<(), SfsError> {
        let bad = |m: String| Err(SfsError::InvalidParams(m));
        if !(0.0..=MAX_LOWPASS_PX).contains(&self.lowpass_sigma_px) {
            return bad(format!(
                "low-pass σ {} px is outside 0..={MAX_LOWPASS_PX} px",
                self.lowpass_sigma_px
            ));
        }
        if let Some(s) = self
            .gamma_scales_px
            .iter()
            .chain([&self.local_mean_sigma_px])
            .find(|s| !(s.is_finite() && **s > 0.0 && **s <= MAX_BLUR_SIGMA_PX))
        {
            return bad(format!(
                "illumination scale σ {s} px is outside (0, {MAX_BLUR_SIGMA_PX}] px"
            ));
        }
        if !(self.illumination_threshold.is_finite() && self.illumination_threshold >= 0.0) {
            return bad(format!(
                "illumination threshold {} must be finite and >= 0",
                self.illumination_threshold
            ));
        }
        if self.polynomial_degree > MAX_POLYNOMIAL_DEGREE {
            return bad(format!(
                "illumination polynomial degree {} is above {MAX_POLYNOMIAL_DEGREE}",
                self.polynomial_degree
            ));
        }
        Ok(())
    }

    /// No preprocessing at all (identity).
    pub fn none() -> Self {
        Self {
            illumination: IlluminationCorrection::None,
            lowpass_sigma_px: 0.0,
            despeckle: false,
            ..Self::default()
        }
    }
}

/// Linear radiance at and above which [`deglint`] takes a pixel as saturated (an 8-bit sRGB
/// code of 254 decodes to 0.991).
pub const SATURATION: f32 = 0.99;

/// Replace glints: pixels at or above [`SATURATION`] and, when `sigmas` is finite, pixels more
/// than `sigmas · 1.4826 · MAD` above the frame's median (MAD the median absolute deviation),
/// grown by one pixel, are filled from their surroundings (onion-peel mean of the known
/// 8-neighbours, then 20 Jacobi sweeps of the Laplace equation over the filled pixels). A
/// saturated glint holds no shading, and a low-pass smears it into a bump SfS reads as relief.
/// Returns the cleaned frame and the number of pixels replaced; a frame with nothing to
/// replace, more than half of it to replace, or inconsistent data is returned unchanged (with
/// 0).
pub fn deglint(frame: &Frame, sigmas: f32) -> (Frame, usize) {
    let (w, h) = (frame.width, frame.height);
    if !frame.is_consistent() || w < 3 || h < 3 {
        return (frame.clone(), 0);
    }
    let mut bound = SATURATION;
    if sigmas.is_finite() {
        let mut v = frame.data.clone();
        let n = v.len() / 2;
        let med = *v.select_nth_unstable_by(n, f32::total_cmp).1;
        let mut dev: Vec<f32> = frame.data.iter().map(|x| (x - med).abs()).collect();
        let mad = *dev.select_nth_unstable_by(n, f32::total_cmp).1;
        bound = bound.min(med + sigmas * 1.4826 * mad);
    }
    // NaN pixels count as glints too.
    let seed: Vec<bool> = frame
        .data
        .iter()
        .map(|&v| v.partial_cmp(&bound) != Some(std::cmp::Ordering::Less))
        .collect();
    let mut mask = seed.clone();
    for r in 0..h {
        for c in 0..w {
            if seed[r * w + c] {
                for rr in r.saturating_sub(1)..(r + 2).min(h) {
                    for cc in c.saturating_sub(1)..(c + 2).min(w) {
                        mask[rr * w + cc] = true;
                    }
                }
            }
        }
    }
    let count = mask.iter().filter(|&&m| m).count();
    if count == 0 || 2 * count > w * h {
        return (frame.clone(), 0);
    }
    let mut data = frame.data.clone();
    let mut known: Vec<bool> = mask.iter().map(|m| !m).collect();
    // Onion peel: fill the masked pixels next to known ones, layer by layer.
    loop {
        let mut layer = Vec::new();
        for r in 0..h {
            for c in 0..w {
                let k = r * w + c;
                if known[k] {
                    continue;
                }
                let (mut sum, mut n) = (0.0f32, 0);
                for rr in r.saturating_sub(1)..(r + 2).min(h) {
                    for cc in c.saturating_sub(1)..(c + 2).min(w) {
                        if known[rr * w + cc] {
                            sum += data[rr * w + cc];
                            n += 1;
                        }
                    }
                }
                if n > 0 {
                    layer.push((k, sum / n as f32));
                }
            }
        }
        if layer.is_empty() {
            break;
        }
        for (k, v) in layer {
            data[k] = v;
            known[k] = true;
        }
    }
    // Smooth the fill: Jacobi sweeps of the Laplace equation on the masked pixels.
    for _ in 0..20 {
        let prev = data.clone();
        for r in 0..h {
            for c in 0..w {
                let k = r * w + c;
                if !mask[k] {
                    continue;
                }
                let (mut sum, mut n) = (0.0f32, 0);
                for (dc, dr) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                    let (cc, rr) = (c as isize + dc, r as isize + dr);
                    if cc >= 0 && rr >= 0 && (cc as usize) < w && (rr as usize) < h {
                        sum += prev[rr as usize * w + cc as usize];
                        n += 1;
                    }
                }
                data[k] = sum / n as f32;
            }
        }
    }
    (
        Frame {
            width: w,
            height: h,
            data,
        },
        count,
    )
}

/// How far from its 5×5 median a pixel must be to count as a speck in [`despeckle`]: this
/// many robust standard deviations of the frame's median residual…
pub const SPECK_SIGMAS: f32 = 6.0;
/// …and at least this fraction of the frame's median brightness (on noise-free frames the
/// residual of smooth shading alone sets the scale).
pub const SPECK_MIN_CONTRAST: f32 = 0.05;

/// Replace isolated outliers by the median of their 5×5 neighbourhood (borders clamped).
///
/// A pixel is an outlier when it differs from that median by more than
/// `max(SPECK_SIGMAS · s, SPECK_MIN_CONTRAST · median(I))`, `s = 1.4826 · median|I − med|`
/// the robust scale of the frame's median residual (sampled on every 9th pixel; the median is
/// taken only where the 5×5 box mean is more than half the bound away). Smooth shading
/// (wavelengths of more than ~10 px) stays well inside the bound; a 3×3 white speck, a glint
/// or a dead pixel does not.
/// Patches wider than about 3×3 px are left alone: they are structure, not specks. Returns the
/// cleaned frame and the number of pixels replaced. An inconsistent frame is returned
/// unchanged.
pub fn despeckle(frame: &Frame) -> (Frame, usize) {
    let (w, h) = (frame.width, frame.height);
    if !frame.is_consistent() || w < 5 || h < 5 {
        return (frame.clone(), 0);
    }
    let median_of = |c: usize, r: usize| {
        let mut win = [0.0f32; 25];
        let mut k = 0;
        for dr in 0..5 {
            let rr = (r + dr).saturating_sub(2).min(h - 1);
            for dc in 0..5 {
                let cc = (c + dc).saturating_sub(2).min(w - 1);
                win[k] = frame.data[rr * w + cc];
                k += 1;
            }
        }
        *win.select_nth_unstable_by(12, f32::total_cmp).1
    };
    let middle = |mut v: Vec<f32>| {
        let n = v.len() / 2;
        *v.select_nth_unstable_by(n, f32::total_cmp).1
    };
    // The robust scale from the medians of every 3rd pixel of every 3rd row.
    let sample: Vec<f32> = (0..h)
        .step_by(3)
        .flat_map(|r| (0..w).step_by(3).map(move |c| (c, r)))
        .map(|(c, r)| (frame.data[r * w + c] - median_of(c, r)).abs())
        .collect();
    let scale = 1.4826 * middle(sample);
    let brightness = middle(frame.data.clone()).abs();
    let bound = (SPECK_SIGMAS * scale).max(SPECK_MIN_CONTRAST * brightness);
    // Only pixels far from their 5×5 box mean can be far from their median (a speck of up to
    // 3×3 px moves the box mean by at most 9/25 of its contrast), so the median is taken only
    // there.
    let box_mean = box_mean_5x5(frame);
    let mut replaced = 0;
    let data = frame
        .data
        .iter()
        .zip(&box_mean)
        .enumerate()
        .map(|(i, (&v, &b))| {
            if (v - b).abs() <= 0.5 * bound {
                return v;
            }
            let m = median_of(i % w, i / w);
            // NaN pixels are replaced too: `!(|v − m| <= bound)`.
            if (v - m).abs() <= bound {
                v
            } else {
                replaced += 1;
                m
            }
        })
        .collect();
    (
        Frame {
            width: w,
            height: h,
            data,
        },
        replaced,
    )
}

/// Mean of each pixel's 5×5 neighbourhood, clipped to the frame (summed-area table).
fn box_mean_5x5(frame: &Frame) -> Vec<f32> {
    let (w, h) = (frame.width, frame.height);
    let mut sat = vec![0.0f64; (w + 1) * (h + 1)];
    for r in 0..h {
        let mut row = 0.0f64;
        for c in 0..w {
            row += f64::from(frame.data[r * w + c]);
            sat[(r + 1) * (w + 1) + c + 1] = sat[r * (w + 1) + c + 1] + row;
        }
    }
    let mut out = Vec::with_capacity(w * h);
    for r in 0..h {
        let (r0, r1) = (r.saturating_sub(2), (r + 3).min(h));
        for c in 0..w {
            let (c0, c1) = (c.saturating_sub(2), (c + 3).min(w));
            let sum = sat[r1 * (w + 1) + c1] - sat[r0 * (w + 1) + c1] - sat[r1 * (w + 1) + c0]
                + sat[r0 * (w + 1) + c0];
            out.push((sum / ((r1 - r0) * (c1 - c0)) as f64) as f32);
        }
    }
    out
}

/// Gaussian blur of a frame with `imageproc` (σ in px, borders padded by continuity).
/// `sigma <= 0` (or NaN) returns a copy; σ above [`MAX_BLUR_SIGMA_PX`] (infinity too) is
/// taken as that, so that the kernel (6σ + 1 taps) stays allocatable.
pub fn gaussian_blur(frame: &Frame, sigma: f32) -> Frame {
    if sigma.is_nan() || sigma <= 0.0 || frame.width == 0 || frame.height == 0 {
        return frame.clone();
    }
    let sigma = sigma.min(MAX_BLUR_SIGMA_PX);
    let Some(img) = ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(
        frame.width as u32,
        frame.height as u32,
        frame.data.clone(),
    ) else {
        // Inconsistent frame (data length ≠ width × height): nothing sensible to blur.
        return frame.clone();
    };
    let out = imageproc::filter::gaussian_blur_f32(&img, sigma);
    Frame {
        width: frame.width,
        height: frame.height,
        data: out.into_raw(),
    }
}

/// The illumination component: the equally weighted mean of Gaussian blurs at `scales_px`.
/// An empty scale list gives the frame's global mean everywhere.
pub fn illumination_component(frame: &Frame, scales_px: &[f32]) -> Frame {
    if scales_px.is_empty() {
        return Frame::filled(frame.width, frame.height, frame.mean());
    }
    let mut acc = vec![0.0f32; frame.data.len()];
    for &s in scales_px {
        let b = gaussian_blur(frame, s);
        for (a, v) in acc.iter_mut().zip(b.data) {
            *a += v;
        }
    }
    let k = 1.0 / scales_px.len() as f32;
    Frame {
        width: frame.width,
        height: frame.height,
        data: acc.into_iter().map(|v| v * k).collect(),
    }
}

/// Adaptive 2D gamma: `O = I^γ`, `γ = 0.5^((m − L)/m)` with `L` the illumination component and
/// `m` its mean. Brightens where `L < m`, darkens where `L > m`. Input is clamped to `[0, 1]`.
pub fn gamma_2d(frame: &Frame, illumination: &Frame) -> Frame {
    let m = illumination.mean().max(1e-6);
    let data = frame
        .data
        .iter()
        .zip(&illumination.data)
        .map(|(&i, &l)| {
            let gamma = 0.5f32.powf((m - l) / m);
            i.clamp(0.0, 1.0).powf(gamma)
        })
        .collect();
    Frame {
        width: frame.width,
        height: frame.height,
        data,
    }
}

/// Divide by the local mean: `O = I · m / G_σ(I)`, `m` the global mean. The result keeps the
/// global mean level and may exceed 1 slightly in bright spots.
pub fn divide_local_mean(frame: &Frame, sigma_px: f32) -> Frame {
    let local = gaussian_blur(frame, sigma_px);
    let m = frame.mean();
    let floor = (m * 1e-3).max(1e-6);
    let data = frame
        .data
        .iter()
        .zip(&local.data)
        .map(|(&i, &l)| i * m / l.max(floor))
        .collect();
    Frame {
        width: frame.width,
        height: frame.height,
        data,
    }
}

/// Divide by `exp(P)`, `P` the least-squares polynomial of total degree `degree` in the
/// normalised pixel coordinates fitted to `ln max(I, 1e-3)`; the global mean is kept.
pub fn divide_polynomial(frame: &Frame, degree: usize) -> Frame {
    match polynomial_illumination(frame, degree) {
        Some(illumination) => divide_illumination(frame, &illumination),
        None => frame.clone(),
    }
}

/// The smooth illumination of `frame`: `exp` of the least-squares polynomial of total degree
/// `degree` in `ln I` over the frame, scaled to mean 1. `None` for an empty or degenerate
/// frame. Fitted on the temporal mean of a video, it separates fixed lighting from moving
/// waves (whose shading averages out), which a per-frame fit cannot.
pub fn polynomial_illumination(frame: &Frame, degree: usize) -> Option<Frame> {
    let (w, h) = (frame.width, frame.height);
    if w == 0 || h == 0 || !frame.is_consistent() {
        return None;
    }
    let terms: Vec<(i32, i32)> = (0..=degree as i32)
        .flat_map(|d| (0..=d).map(move |j| (d - j, j)))
        .collect();
    let nt = terms.len();
    let coord = |i: usize, n: usize| {
        if n > 1 {
            2.0 * i as f64 / (n - 1) as f64 - 1.0
        } else {
            0.0
        }
    };
    let basis = |c: usize, r: usize, out: &mut Vec<f64>| {
        let (x, y) = (coord(c, w), coord(r, h));
        out.clear();
        out.extend(terms.iter().map(|&(a, b)| x.powi(a) * y.powi(b)));
    };
    let mut ata = vec![0.0f64; nt * nt];
    let mut atb = vec![0.0f64; nt];
    let mut phi = Vec::with_capacity(nt);
    for r in 0..h {
        for c in 0..w {
            basis(c, r, &mut phi);
            let v = f64::from(frame.data[r * w + c].max(1e-3)).ln();
            for i in 0..nt {
                atb[i] += phi[i] * v;
                for j in 0..nt {
                    ata[i * nt + j] += phi[i] * phi[j];
                }
            }
        }
    }
    let coef = solve_dense(&ata, &atb, nt)?;
    let mut data = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            basis(c, r, &mut phi);
            let p: f64 = phi.iter().zip(&coef).map(|(a, b)| a * b).sum();
            data.push(p.exp());
        }
    }
    let mean = data.iter().sum::<f64>() / data.len() as f64;
    Some(Frame {
        width: w,
        height: h,
        data: data.into_iter().map(|v| (v / mean) as f32).collect(),
    })
}

/// `frame / illumination` pixel by pixel, rescaled so the mean is kept.
pub fn divide_illumination(frame: &Frame, illumination: &Frame) -> Frame {
    if (frame.width, frame.height) != (illumination.width, illumination.height) {
        return frame.clone();
    }
    let data: Vec<f64> = frame
        .data
        .iter()
        .zip(&illumination.data)
        .map(|(&v, &l)| f64::from(v) / f64::from(l.max(1e-6)))
        .collect();
    let m_in = f64::from(frame.mean());
    let m_out = data.iter().sum::<f64>() / data.len().max(1) as f64;
    let k = if m_out > 0.0 { m_in / m_out } else { 1.0 };
    Frame {
        width: frame.width,
        height: frame.height,
        data: data.into_iter().map(|v| (v * k) as f32).collect(),
    }
}

/// Solve the dense `n × n` system `a x = b` (row-major) by LU with partial pivoting
/// (nalgebra); `None` when it is singular or the solution is not finite.
pub(crate) fn solve_dense(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let m = nalgebra::DMatrix::from_row_slice(n, n, a);
    let x = m.lu().solve(&nalgebra::DVector::from_column_slice(b))?;
    x.iter()
        .all(|v| v.is_finite())
        .then(|| x.iter().copied().collect())
}

/// Relative range `(max − min) / mean` of the smooth illumination of a frame, estimated as
/// the degree-2 polynomial fit of `ln I`.
pub fn illumination_variation(frame: &Frame) -> f32 {
    let corr = divide_polynomial(frame, 2);
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for (a, b) in frame.data.iter().zip(&corr.data) {
        if *b > 1e-6 {
            let r = a / b;
            lo = lo.min(r);
            hi = hi.max(r);
        }
    }
    if lo > hi {
        return 0.0;
    }
    (hi - lo) / (0.5 * (hi + lo)).max(1e-6)
}

/// Apply the configured illumination correction (when the frame's illumination varies by more
/// than `illumination_threshold`), then the low-pass.
///
/// A frame whose `data` length is not `width × height` is returned unchanged.
pub fn preprocess(frame: &Frame, params: &PreprocessParams) -> Frame {
    if !frame.is_consistent() {
        return frame.clone();
    }
    let unglinted;
    let frame = match params.deglint {
        Some(k) => {
            unglinted = deglint(frame, k).0;
            &unglinted
        }
        None => frame,
    };
    let cleaned;
    let frame = if params.despeckle {
        cleaned = despeckle(frame).0;
        &cleaned
    } else {
        frame
    };
    let mode = if params.illumination != IlluminationCorrection::None
        && params.illumination_threshold > 0.0
        && illumination_variation(frame) <= params.illumination_threshold
    {
        IlluminationCorrection::None
    } else {
        params.illumination
    };
    let corrected = match mode {
        IlluminationCorrection::None => frame.clone(),
        IlluminationCorrection::Gamma2d => {
            let l = illumination_component(frame, &params.gamma_scales_px);
            gamma_2d(frame, &l)
        }
        IlluminationCorrection::LocalMean => divide_local_mean(frame, params.local_mean_sigma_px),
        IlluminationCorrection::Polynomial => divide_polynomial(frame, params.polynomial_degree),
    };
    gaussian_blur(&corrected, params.lowpass_sigma_px)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blur_wider_than_any_frame_is_capped_and_stays_in_range() {
        let f = Frame {
            width: 12,
            height: 9,
            data: (0..108).map(|k| (k % 7) as f32 * 0.1 + 0.2).collect(),
        };
        let (lo, hi) = (0.2, 0.8);
        for sigma in [1e9f32, f32::INFINITY] {
            let b = gaussian_blur(&f, sigma);
            assert_eq!(
                b.data,
                gaussian_blur(&f, MAX_BLUR_SIGMA_PX).data,
                "σ {sigma}"
            );
            assert!(
                b.data
                    .iter()
                    .all(|v| v.is_finite() && (lo - 1e-4..=hi + 1e-4).contains(v))
            );
        }
    }

    proptest::proptest! {
        /// The guard refuses exactly the values outside the documented ranges.
        #[test]
        fn preprocess_params_are_refused_outside_their_ranges(
            lowpass in -10.0f32..300.0,
            scale in -10.0f32..3000.0,
            degree in 0usize..20,
        ) {
            let p = PreprocessParams {
                lowpass_sigma_px: lowpass,
                local_mean_sigma_px: scale,
                polynomial_degree: degree,
                ..PreprocessParams::default()
            };
            let ok = (0.0..=MAX_LOWPASS_PX).contains(&lowpass)
                && scale > 0.0
                && scale <= MAX_BLUR_SIGMA_PX
                && degree <= MAX_POLYNOMIAL_DEGREE;
            proptest::prop_assert_eq!(p.validate().is_ok(), ok);
        }
    }

    fn ramp(w: usize, h: usize) -> Frame {
        Frame::from_fn(w, h, |c, _| 0.2 + 0.6 * c as f32 / (w - 1) as f32)
    }

    /// Smooth shading: two waves of 12 and 17 px, ±20 % about 0.4.
    fn shading(w: usize, h: usize) -> Frame {
        Frame::from_fn(w, h, |c, r| {
            let (x, y) = (c as f32, r as f32);
            0.4 * (1.0
                + 0.14 * (x * std::f32::consts::TAU / 12.0).sin()
                + 0.06 * ((0.6 * x + 0.8 * y) * std::f32::consts::TAU / 17.0).cos())
        })
    }

    #[test]
    fn smooth_shading_is_left_alone() {
        let f = shading(96, 80);
        let (out, replaced) = despeckle(&f);
        assert_eq!(replaced, 0);
        assert_eq!(out, f);
    }

    #[test]
    fn specks_and_glints_are_replaced_and_structure_is_kept() {
        use rand::{Rng, SeedableRng};
        let (w, h) = (96, 80);
        let clean = shading(w, h);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut noisy = clean.clone();
        for v in &mut noisy.data {
            *v += 0.01 * (rng.random::<f32>() - 0.5) * 12f32.sqrt();
        }
        let noise_only = noisy.clone();
        // 3×3 white specks, a single saturated glint and a dead pixel, kept apart.
        let mut bad = 0;
        for k in 0..12 {
            let (c0, r0) = (6 + (k % 4) * 22, 8 + (k / 4) * 24);
            for r in r0 - 1..=r0 + 1 {
                for c in c0 - 1..=c0 + 1 {
                    noisy.data[r * w + c] = 1.0;
                    bad += 1;
                }
            }
        }
        noisy.data[70 * w + 50] = 1.0;
        noisy.data[40 * w + 90] = 0.0;
        bad += 2;
        let (out, replaced) = despeckle(&noisy);
        assert!(
            (bad..bad + 20).contains(&replaced),
            "{replaced} replaced for {bad} bad pixels"
        );
        let worst = out
            .data
            .iter()
            .zip(&clean.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        // The specks were 0.5–0.7 off; a replaced pixel is off by its neighbourhood's shading
        // variation plus the noise.
        assert!(
            worst < 0.1,
            "largest difference from the clean frame {worst}"
        );
        // Noise alone is not an outlier.
        assert!(despeckle(&noise_only).1 < 5);
        // A 7×7 bright patch is structure, not a speck.
        let mut patch = clean.clone();
        for r in 30..37 {
            for c in 40..47 {
                patch.data[r * w + c] = 0.9;
            }
        }
        let (kept, _) = despeckle(&patch);
        assert_eq!(kept.get(43, 33), 0.9);
    }

    #[test]
    fn saturated_glints_are_filled_from_their_surroundings() {
        let (w, h) = (96, 80);
        let clean = shading(w, h);
        let mut glinted = clean.clone();
        for r in 30..36 {
            for c in 40..47 {
                glinted.data[r * w + c] = 1.0;
            }
        }
        let (out, replaced) = deglint(&glinted, f32::INFINITY);
        // The 7×6 patch grown by one pixel.
        assert_eq!(replaced, 9 * 8);
        let worst = out
            .data
            .iter()
            .zip(&clean.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst < 0.06,
            "largest difference from the clean frame {worst}"
        );
        // Nothing saturated, nothing replaced; a robust bound finds the bright outliers only.
        assert_eq!(deglint(&clean, f32::INFINITY), (clean.clone(), 0));
        assert_eq!(deglint(&clean, 6.0).1, 0);
    }

    #[test]
    fn gamma_brightens_dark_and_darkens_bright_regions() {
        let f = ramp(64, 16);
        let l = illumination_component(&f, &[15.0, 80.0, 250.0]);
        let o = gamma_2d(&f, &l);
        // Dark left edge brightened, bright right edge darkened.
        assert!(o.get(0, 8) > f.get(0, 8));
        assert!(o.get(63, 8) < f.get(63, 8));
        // Output stays in [0, 1].
        assert!(o.data.iter().all(|&v| (0.0..=1.0).contains(&v)));
    }

    #[test]
    fn local_mean_division_flattens_a_multiplicative_field() {
        let base = Frame::from_fn(80, 40, |c, r| {
            0.5 + 0.05 * ((c as f32 * 0.9).sin() * (r as f32 * 0.7).cos())
        });
        let lit = Frame {
            data: base
                .data
                .iter()
                .enumerate()
                .map(|(i, v)| v * (0.7 + 0.6 * (i % 80) as f32 / 79.0))
                .collect(),
            ..base.clone()
        };
        let spread = |f: &Frame| {
            let big = gaussian_blur(f, 10.0);
            let (lo, hi) = big
                .data
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            (hi - lo) / big.mean()
        };
        let before = spread(&lit);
        let after = spread(&divide_local_mean(&lit, 10.0));
        assert!(before > 0.5, "{before}");
        assert!(after < 0.1 * before, "{after} vs {before}");
    }

    #[test]
    fn blur_keeps_a_constant_frame_and_zero_sigma_is_identity() {
        let f = Frame::filled(9, 7, 0.3);
        let b = gaussian_blur(&f, 2.0);
        assert!(b.data.iter().all(|&v| (v - 0.3).abs() < 1e-6));
        let r = ramp(9, 7);
        assert_eq!(gaussian_blur(&r, 0.0), r);
        assert_eq!(preprocess(&r, &PreprocessParams::none()), r);
    }
}
