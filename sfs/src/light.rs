//! Light and albedo estimation from the statistics of water-surface frames.
//!
//! Classical estimators (Pentland 1982; Lee & Rosenfeld 1985; Zheng & Chellappa 1991) assume
//! the normals of an object spread over the whole visible hemisphere; a water surface has
//! small slopes, and under those estimators its slant comes out near zero. This module keeps the
//! statistical idea of Zheng & Chellappa (match image moments to the moments predicted by a
//! distribution of surface normals) but uses the distribution that fits water: isotropic,
//! Gaussian slopes `∇z ~ N(0, v·I)` (the Cox–Munk model of a wind-ruffled sea).
//!
//! - **Tilt** (mod 180°): for an isotropic surface the structure tensor of the image gradient is
//!   `∝ |l_h|² I + 2 l_h l_hᵀ`, whose principal axis is the light's horizontal direction.
//! - **Tilt sign**: the image of `z` under tilt `τ` equals the image of `−z` under `τ + 180°`
//!   exactly, so the sign is a prior: the one whose linear SfS solution has positively skewed
//!   heights (sharp crests, flat troughs, as on real water and on bumps) is chosen. On
//!   symmetric wave fields (sums of sines, a linear random sea) it is a coin toss. The vote's
//!   solves read each frame with its intensities mapped to Gaussian quantiles of their ranks
//!   (the same ordering of bright and dark, no marginal skewness): the image's own skewness —
//!   the darkening of steep facets, a glossy lobe's glitter — otherwise passes into the
//!   heights' and outvotes their shape. Measured (`xtask validate`, light estimated): the
//!   degraded analytic scene's sign went from wrong to right (SfS 1.934σ → 0.216σ), glossy
//!   water at roughness 0.7 likewise (1.751σ → 0.302σ), and the analytic scenes' sign
//!   confidence rose from 0.05–0.12 to 0.83–1.36; no sign that was right turned wrong.
//! - **Slant and slope variance**: the coefficient of variation `std(I)/mean(I) ≈ tan σ · √v`
//!   fixes `v` for each slant, and the albedo-free skewness ratio
//!   `μ₃ / (μ₂ · mean(I)) ≈ −3v` (the darkening `1/√(1+|∇z|²)` correlates with the squared
//!   slope) then fixes the slant. The moments are computed exactly for the Gaussian slope model
//!   by quadrature. For other slope distributions the ratio scales with `(κ − 1)/2`, κ the
//!   kurtosis of the slope along the tilt; the image is linear in that slope to first order,
//!   so the observed ratio is rescaled by `(κ_model − 1)/(κ_image − 1)`. Image noise is
//!   estimated (Immerkær 1996) and removed from the moments, and the albedo follows as
//!   `mean(I) / E[n·l]`.
//!
//! Measured accuracy: the ratio is a subtle second-order effect, and one 176×144 frame holds
//! few independent waves, so single-frame estimates scatter (isotropic 40-wave seas: median
//! error 5.7°, worst 13°); pooling 16 frames of the moving sea with [`estimate_light_frames`]
//! gives median 0.4°, worst 1.8° (`cargo run -p sfs --release --example sea`). On fields far
//! from the prior (a few dominant waves, a few bumps; `examples/random_scenes.rs`) single-frame
//! errors have median 8–9° and reach 40–55°: there slant and slope amplitude are genuinely not
//! separable from shading, and a known light should be given instead.

use crate::frame::Frame;
use crate::height::{HeightField, Light, lambertian};
use crate::solver::{SfsError, SfsParams, SfsSolver};

/// A light/albedo estimate with the statistics it was derived from.
#[derive(Debug, Clone, PartialEq)]
pub struct LightEstimate {
    /// Estimated light (tilt resolved by the positive-skewness prior).
    pub light: Light,
    /// The other candidate: the same slant, tilt + 180°. A top view cannot tell `(z, l)` from
    /// `(−z, l mirrored)`; [`LightEstimate::sign`] says how decisive the prior was.
    pub alternative: Light,
    /// How the tilt sign was chosen, and how confidently.
    pub sign: TiltSign,
    /// Estimated albedo ρ.
    pub albedo: f32,
    /// Estimated RMS surface slope `√(2v)` (magnitude of `∇z`).
    pub slope_rms: f32,
    /// Estimated standard deviation of the image noise (removed from the variance).
    pub noise_sigma: f32,
    /// Ratio of the structure tensor's eigenvalues (3 for an isotropic surface); far from 3
    /// means the isotropy assumption behind the tilt is weak.
    pub anisotropy: f32,
    /// Why the slant and albedo are not to be trusted, one sentence each; empty when nothing
    /// speaks against them ([`LightEstimate::is_uncertain`]). Raised for an albedo above 1
    /// (more light than a matte surface reflects: sun glints on glossy water, a mirrored bright
    /// sky, frames not decoded to linear light) and for a slant above [`MAX_PLAUSIBLE_SLANT`]
    /// or below [`MIN_PLAUSIBLE_SLANT`] (at the search's bounds, 85° and 0.5°: the image
    /// moments fit no Lambertian slant). Measured on glossy frames (`cargo run -p sfs
    /// --release --example glossy_eval`, sun 30°): GGX roughness 0.45 gave 85.0° and albedo
    /// 8.8–9.0 on all four scenes, roughness 0.2 gave 0.5° (three scenes) or 52° with albedo
    /// 1.1–1.4; the tilt axis stayed within a few degrees of the sun's in every case.
    pub doubts: Vec<String>,
}

/// Slants above this (degrees) are flagged in [`LightEstimate::doubts`]: the estimator's
/// search stops at 85°, where moments that no Lambertian slant explains end up.
pub const MAX_PLAUSIBLE_SLANT: f32 = 80.0;

/// Slants below this (degrees) are flagged in [`LightEstimate::doubts`]: the search's lower
/// bound is 0.5°, and a top view of water under a sun within 1° of overhead shows no shading
/// asymmetry to estimate from.
pub const MIN_PLAUSIBLE_SLANT: f32 = 1.0;

impl LightEstimate {
    /// Whether [`LightEstimate::doubts`] holds a reason to distrust the slant or the albedo
    /// (the tilt sign has its own flag, [`TiltSign::ambiguous`]).
    pub fn is_uncertain(&self) -> bool {
        !self.doubts.is_empty()
    }
}

/// The reasons to distrust an estimated slant (`None`: given) and albedo
/// ([`LightEstimate::doubts`]).
fn doubts_of(slant_deg: Option<f32>, albedo: f32) -> Vec<String> {
    let mut out = Vec::new();
    if albedo.is_nan() || albedo > 1.0 {
        out.push(format!(
            "the albedo came out at {albedo:.2}, above 1, which no matte surface has: the frames \
             hold light the Lambertian model does not (sun glints on glossy water, a bright \
             sky's reflection, frames not decoded to linear light)"
        ));
    }
    let Some(slant_deg) = slant_deg else {
        return out;
    };
    if slant_deg.is_nan() || slant_deg > MAX_PLAUSIBLE_SLANT {
        out.push(format!(
            "the slant came out at {slant_deg:.1}°, above {MAX_PLAUSIBLE_SLANT}°, at the \
             estimator's bound: the image moments fit no Lambertian slant (glints, foam)"
        ));
    } else if slant_deg < MIN_PLAUSIBLE_SLANT {
        out.push(format!(
            "the slant came out at {slant_deg:.1}°, below {MIN_PLAUSIBLE_SLANT}°, at the \
             estimator's bound: the image moments fit no Lambertian slant (glints, foam)"
        ));
    }
    out
}

/// The evidence behind the tilt sign of a [`LightEstimate`].
///
/// The linear SfS solution of one candidate is exactly the negative of the other's, so the
/// sign is decided by one statistic: the height skewness `g` of the solution for the chosen
/// candidate (positive: sharp crests and flat troughs, as on real water). Its sampling noise on
/// a Gaussian (symmetric) field is `σ_g² ≈ (6/N²) Σ_ij ρ_ij³` (the variance of the sample
/// skewness of correlated Gaussian values, `ρ_ij` the height autocorrelation between pixels
/// `i` and `j`, estimated from the solution itself); over `k` frames it shrinks by the
/// effective number of independent frames `k_eff = k (1 − r)/(1 + r)`, `r` the correlation
/// of consecutive sampled solutions. The confidence is `g / σ_g`; below
/// [`AMBIGUITY_THRESHOLD`] the sign is called ambiguous.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltSign {
    /// Mean height skewness of the chosen candidate's solutions (≥ 0 by construction).
    pub skewness: f32,
    /// Its sampling standard deviation under a symmetric (Gaussian) surface.
    pub sigma: f32,
    /// `skewness / sigma` (0 when it could not be measured).
    pub confidence: f32,
    /// Effective number of independent frames the skewness was averaged over.
    pub independent_frames: f32,
    /// Whether the confidence is below [`AMBIGUITY_THRESHOLD`]: the other candidate is about
    /// as likely.
    pub ambiguous: bool,
}

/// Confidence (skewness in units of its sampling noise) below which the tilt sign is
/// ambiguous. A symmetric sea exceeds 2.5 by chance in ~1 % of draws.
pub const AMBIGUITY_THRESHOLD: f32 = 2.5;

/// Sample skewness of a height field and its sampling std under a Gaussian field with the
/// same autocorrelation (evaluated on a copy reduced to at most 48 columns).
fn skewness_with_noise(z: &HeightField) -> Option<(f64, f64)> {
    let m = f64::from(z.mean());
    let (mut s2, mut s3) = (0.0f64, 0.0f64);
    for &v in &z.data {
        let d = f64::from(v) - m;
        s2 += d * d;
        s3 += d * d * d;
    }
    let n = z.data.len() as f64;
    if s2 <= 0.0 || n < 9.0 {
        return None;
    }
    let g = (s3 / n) / (s2 / n).powf(1.5);
    // Autocorrelation on a reduced grid: Σ_lags N_lag ρ(lag)³.
    let small = downsample(
        &Frame {
            width: z.cols,
            height: z.rows,
            data: z.data.clone(),
        },
        48,
    );
    let (w, h) = (small.width, small.height);
    let sm = f64::from(small.mean());
    let x: Vec<f64> = small.data.iter().map(|&v| f64::from(v) - sm).collect();
    let var = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
    if var <= 0.0 {
        return None;
    }
    let mut sum = 0.0;
    for dy in -(h as isize - 1)..h as isize {
        for dx in -(w as isize - 1)..w as isize {
            let (mut acc, mut count) = (0.0, 0usize);
            for r in 0isize.max(-dy) as usize..(h as isize).min(h as isize - dy) as usize {
                let r2 = (r as isize + dy) as usize;
                for c in 0isize.max(-dx) as usize..(w as isize).min(w as isize - dx) as usize {
                    let c2 = (c as isize + dx) as usize;
                    acc += x[r * w + c] * x[r2 * w + c2];
                    count += 1;
                }
            }
            if count > 0 {
                let rho = acc / (count as f64 * var);
                sum += count as f64 * rho.powi(3);
            }
        }
    }
    let ns = x.len() as f64;
    Some((g, (6.0 * sum.max(ns)).sqrt() / ns))
}

/// Correlation coefficient of two height fields of one grid.
fn correlation(a: &HeightField, b: &HeightField) -> f64 {
    let (ma, mb) = (f64::from(a.mean()), f64::from(b.mean()));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.data.iter().zip(&b.data) {
        let (dx, dy) = (f64::from(x) - ma, f64::from(y) - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

/// Nodes and weights of a standard normal on a uniform grid (spectrally accurate for smooth
/// integrands).
fn normal_nodes() -> Vec<(f64, f64)> {
    let n = 49;
    let half = 6.0;
    let h = 2.0 * half / (n - 1) as f64;
    let mut out: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let x = -half + i as f64 * h;
            (x, (-0.5 * x * x).exp())
        })
        .collect();
    let s: f64 = out.iter().map(|o| o.1).sum();
    out.iter_mut().for_each(|o| o.1 /= s);
    out
}

/// `(mean, std/mean, μ₃/(μ₂·mean))` of `max(0, n·l)` for slopes `N(0, v·I)`, light of slant σ
/// along +x.
fn model_moments(nodes: &[(f64, f64)], slant: f64, v: f64) -> (f64, f64, f64) {
    let m = model_moments4(nodes, slant, v);
    (m.0, m.1, m.2)
}

/// [`model_moments`] plus the kurtosis `μ₄/μ₂²` of the image.
fn model_moments4(nodes: &[(f64, f64)], slant: f64, v: f64) -> (f64, f64, f64, f64) {
    let l = [slant.sin() as f32, 0.0, slant.cos() as f32];
    let sd = v.sqrt();
    let (mut m1, mut m2, mut m3, mut m4) = (0.0, 0.0, 0.0, 0.0);
    for &(a, wa) in nodes {
        for &(b, wb) in nodes {
            let f = f64::from(lambertian((a * sd) as f32, (b * sd) as f32, l));
            let w = wa * wb;
            m1 += w * f;
            m2 += w * f * f;
            m3 += w * f * f * f;
            m4 += w * f * f * f * f;
        }
    }
    let var = (m2 - m1 * m1).max(1e-30);
    let mu3 = m3 - 3.0 * m1 * m2 + 2.0 * m1 * m1 * m1;
    let mu4 = m4 - 4.0 * m1 * m3 + 6.0 * m1 * m1 * m2 - 3.0 * m1.powi(4);
    (m1, var.sqrt() / m1, mu3 / (var * m1), mu4 / (var * var))
}

/// Slope variance `v` matching a coefficient of variation `cv` at slant `slant` (bisection).
fn v_for_cv(nodes: &[(f64, f64)], slant: f64, cv: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if model_moments(nodes, slant, mid.max(1e-12)).1 < cv {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Slant (radians) whose Gaussian-model moments reproduce the coefficient of variation `cv`
/// and the skewness ratio `c3` (bisection; `c3` rises towards 0 with the slant).
///
/// `kurtosis` is the observed image kurtosis: the observed ratio is rescaled by
/// `(κ_model − 1)/(κ_obs − 1)` at each candidate, `κ_model` the Gaussian model's image kurtosis.
fn slant_for(nodes: &[(f64, f64)], cv: f64, c3: f64, kurtosis: f64) -> f64 {
    // g(σ) = model ratio − rescaled observed ratio; rises through 0 at the estimate.
    let g = |s: f64| {
        let v = v_for_cv(nodes, s, cv);
        let (_, _, c3m, km) = model_moments4(nodes, s, v.max(1e-12));
        c3m - c3 * (km - 1.0).max(0.1) / (kurtosis - 1.0)
    };
    let (mut lo, mut hi) = (0.5f64.to_radians(), 85f64.to_radians());
    if g(lo) >= 0.0 {
        return lo;
    }
    if g(hi) <= 0.0 {
        return hi;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Immerkær's fast noise estimate (σ of additive white noise).
fn noise_sigma(f: &Frame) -> f64 {
    let (w, h) = (f.width, f.height);
    if w < 3 || h < 3 {
        return 0.0;
    }
    let px = |c: usize, r: usize| f64::from(f.data[r * w + c]);
    let mut s = 0.0;
    for r in 1..h - 1 {
        for c in 1..w - 1 {
            let v = px(c - 1, r - 1) - 2.0 * px(c, r - 1) + px(c + 1, r - 1) - 2.0 * px(c - 1, r)
                + 4.0 * px(c, r)
                - 2.0 * px(c + 1, r)
                + px(c - 1, r + 1)
                - 2.0 * px(c, r + 1)
                + px(c + 1, r + 1);
            s += v.abs();
        }
    }
    (std::f64::consts::PI / 2.0).sqrt() * s / (6.0 * ((w - 2) * (h - 2)) as f64)
}

/// Block-average a frame so that it is at most `max_cols` wide.
fn downsample(f: &Frame, max_cols: usize) -> Frame {
    f.downscaled(f.width.div_ceil(max_cols))
}

/// The frame with its intensities replaced by Gaussian quantiles of their ranks, at the
/// frame's mean and standard deviation: the same ordering of bright and dark, without the
/// marginal skewness that a nonlinear reflectance (the darkening of steep facets, a
/// glossy lobe's glitter) adds to the image.
fn gaussianised(f: &Frame) -> Frame {
    let n = f.data.len();
    let mean = f.data.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
    let var = f
        .data
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n as f64;
    let sd = var.sqrt();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| f.data[a].total_cmp(&f.data[b]));
    let mut data = vec![0.0f32; n];
    for (rank, &k) in order.iter().enumerate() {
        let u = (rank as f64 + 0.5) / n as f64;
        data[k] = (mean + sd * standard_normal_quantile(u)) as f32;
    }
    Frame {
        width: f.width,
        height: f.height,
        data,
    }
}

/// `Φ⁻¹(u)` for `u` in (0, 1): Acklam's rational approximation (relative error below
/// 1.2e-9).
fn standard_normal_quantile(u: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    const LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if u < LOW {
        tail((-2.0 * u.ln()).sqrt())
    } else if u > 1.0 - LOW {
        -tail((-2.0 * (1.0 - u).ln()).sqrt())
    } else {
        let q = u - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Albedo-free statistics of one frame.
struct FrameStats {
    mean: f64,
    /// `μ₂ / mean²` with the noise variance removed.
    cv2: f64,
    /// `μ₃ / (μ₂ · mean)`.
    c3: f64,
    /// `μ₄ / μ₂²`, noise removed.
    kurtosis: f64,
    /// Structure tensor of the image gradient divided by `mean²`.
    j: [f64; 3],
    noise: f64,
}

fn frame_stats(frame: &Frame) -> Result<FrameStats, SfsError> {
    let (w, h) = (frame.width, frame.height);
    if w < 5 || h < 5 || !frame.is_consistent() {
        return Err(SfsError::GridTooSmall { cols: w, rows: h });
    }
    let n = frame.data.len() as f64;
    let mean = frame.data.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    if mean.is_nan() || mean <= 1e-4 {
        return Err(SfsError::BadFrame(format!(
            "mean brightness {mean:.2e} is too dark to estimate the light"
        )));
    }
    let (mut mu2, mut mu3, mut mu4) = (0.0, 0.0, 0.0);
    for &v in &frame.data {
        let d = f64::from(v) - mean;
        mu2 += d * d;
        mu3 += d * d * d;
        mu4 += d * d * d * d;
    }
    mu2 /= n;
    mu3 /= n;
    mu4 /= n;
    let sn = noise_sigma(frame);
    let s2n = sn * sn;
    let mu2_signal = mu2 - s2n;
    if mu2_signal.is_nan() || mu2_signal <= 1e-10 {
        return Err(SfsError::BadFrame(
            "frame has no shading contrast above the noise; the light cannot be estimated"
                .to_string(),
        ));
    }
    let mu4_signal = mu4 - 6.0 * s2n * mu2_signal - 3.0 * s2n * s2n;
    // Tilt axis from the structure tensor (y up: ∂/∂y = −∂/∂row).
    let (mut jxx, mut jxy, mut jyy) = (0.0, 0.0, 0.0);
    let px = |c: usize, r: usize| f64::from(frame.data[r * w + c]);
    for r in 1..h - 1 {
        for c in 1..w - 1 {
            let gx = 0.5 * (px(c + 1, r) - px(c - 1, r));
            let gy = 0.5 * (px(c, r - 1) - px(c, r + 1));
            jxx += gx * gx;
            jxy += gx * gy;
            jyy += gy * gy;
        }
    }
    let m2 = mean * mean;
    Ok(FrameStats {
        mean,
        cv2: mu2_signal / m2,
        c3: mu3 / (mu2_signal * mean),
        kurtosis: mu4_signal / (mu2_signal * mu2_signal),
        j: [jxx / m2, jxy / m2, jyy / m2],
        noise: sn,
    })
}

/// Estimate the light direction and albedo from one frame (use the frame after illumination
/// correction; the default low-pass changes the estimate by well under a degree). One frame
/// holds few independent waves, so the estimate scatters by several degrees from frame to
/// frame; prefer [`estimate_light_frames`] on a video.
pub fn estimate_light(frame: &Frame) -> Result<LightEstimate, SfsError> {
    estimate_light_frames(std::slice::from_ref(frame))
}

/// Estimate the light direction and albedo from several frames of one video, pooling the
/// albedo-free image statistics of all frames (the frames must share light and albedo; they
/// need not share a size). The tilt sign is a vote of up to eight frames.
pub fn estimate_light_frames(frames: &[Frame]) -> Result<LightEstimate, SfsError> {
    estimate_pooled(frames, None)
}

/// [`estimate_light_frames`] when the light's slant is known (the sun's elevation from the
/// time and place of filming: slant = 90° − elevation): only the tilt, its sign and the
/// albedo are estimated. This is the estimate for frames whose moments fit no Lambertian
/// slant, glossy water above all (issue 36: the frames' skewness is the sun's glitter, and
/// the free estimate ends at 85° with an albedo of 7–9); with the sun's slant known the
/// specular lobe can then be read ([`crate::estimate_glossy`]). The slant must be in
/// (0.5°, 89°).
pub fn estimate_light_frames_at_slant(
    frames: &[Frame],
    slant_deg: f32,
) -> Result<LightEstimate, SfsError> {
    if !(slant_deg.is_finite() && slant_deg > 0.5 && slant_deg < 89.0) {
        return Err(SfsError::InvalidParams(format!(
            "light slant {slant_deg}° must be in (0.5°, 89°) (sun elevation 1°–89.5°)"
        )));
    }
    estimate_pooled(frames, Some(f64::from(slant_deg).to_radians()))
}

/// [`estimate_light_frames`], with the slant (radians) given or estimated.
fn estimate_pooled(frames: &[Frame], given_slant: Option<f64>) -> Result<LightEstimate, SfsError> {
    if frames.is_empty() {
        return Err(SfsError::BadFrame(
            "no frame given to estimate the light from".to_string(),
        ));
    }
    let stats = frames
        .iter()
        .map(frame_stats)
        .collect::<Result<Vec<_>, _>>()?;
    let k = stats.len() as f64;
    let avg = |f: fn(&FrameStats) -> f64| stats.iter().map(f).sum::<f64>() / k;
    let mean = avg(|s| s.mean);
    let cv = avg(|s| s.cv2).sqrt();
    let c3_raw = avg(|s| s.c3);
    let kurtosis = avg(|s| s.kurtosis).clamp(1.5, 9.0);
    let sn = avg(|s| s.noise);
    let (jxx, jxy, jyy) = (avg(|s| s.j[0]), avg(|s| s.j[1]), avg(|s| s.j[2]));
    let axis = 0.5 * (2.0 * jxy).atan2(jxx - jyy);
    let tr = jxx + jyy;
    let disc = ((jxx - jyy).powi(2) + 4.0 * jxy * jxy).sqrt();
    let anisotropy = ((tr + disc) / (tr - disc).max(1e-30)) as f32;

    let nodes = normal_nodes();
    let slant = given_slant.unwrap_or_else(|| slant_for(&nodes, cv, c3_raw, kurtosis));

    // Tilt sign from the positive-skewness prior on small linear solves: a vote over up to
    // eight frames spread through the sequence.
    let mut tilt = axis.to_degrees() as f32;
    let params = SfsParams {
        light: Light::new(slant.to_degrees() as f32, tilt),
        refinement_iterations: 0,
        ..SfsParams::default()
    };
    let step = frames.len().div_ceil(8).max(1);
    let mut solver: Option<SfsSolver> = None;
    let mut skews = Vec::new();
    let mut sigmas = Vec::new();
    let mut correlations = Vec::new();
    let mut previous: Option<HeightField> = None;
    for f in frames.iter().step_by(step) {
        // Gaussianised first: the image's own skewness (the darkening of steep facets, a
        // glossy lobe's glitter) otherwise passes into the heights' and outvotes their
        // shape (issue 36; ARCHITECTURE.md, "Glossy water reflecting the sun").
        let small = gaussianised(&downsample(f, 128));
        if solver.as_ref().map(SfsSolver::size) != Some((small.width, small.height)) {
            solver = SfsSolver::new(small.width, small.height, &params).ok();
            previous = None;
        }
        let Some(z) = solver.as_ref().and_then(|s| s.solve(&small).ok()) else {
            continue;
        };
        let Some((g, sg)) = skewness_with_noise(&z) else {
            continue;
        };
        skews.push(g);
        sigmas.push(sg);
        if let Some(p) = &previous {
            correlations.push(correlation(p, &z));
        }
        previous = Some(z);
    }
    let k = skews.len() as f64;
    let sign = if skews.is_empty() {
        TiltSign {
            skewness: 0.0,
            sigma: 0.0,
            confidence: 0.0,
            independent_frames: 0.0,
            ambiguous: true,
        }
    } else {
        let g = skews.iter().sum::<f64>() / k;
        let r = if correlations.is_empty() {
            0.0
        } else {
            correlations.iter().sum::<f64>() / correlations.len() as f64
        };
        let k_eff = (k * (1.0 - r.max(0.0)) / (1.0 + r.max(0.0))).clamp(1.0, k);
        let sigma = sigmas.iter().sum::<f64>() / k / k_eff.sqrt();
        if g < 0.0 {
            tilt += 180.0;
        }
        let confidence = if sigma > 0.0 { g.abs() / sigma } else { 0.0 };
        TiltSign {
            skewness: g.abs() as f32,
            sigma: sigma as f32,
            confidence: confidence as f32,
            independent_frames: k_eff as f32,
            ambiguous: (confidence as f32) < AMBIGUITY_THRESHOLD,
        }
    };
    let v = v_for_cv(&nodes, slant, cv).max(1e-12);
    let (m1, _, _) = model_moments(&nodes, slant, v);
    let albedo = (mean / m1) as f32;
    let wrap = |t: f32| (t + 180.0).rem_euclid(360.0) - 180.0;
    let slant_deg = slant.to_degrees() as f32;
    Ok(LightEstimate {
        light: Light::new(slant_deg, wrap(tilt)),
        alternative: Light::new(slant_deg, wrap(tilt + 180.0)),
        sign,
        albedo,
        slope_rms: (2.0 * v).sqrt() as f32,
        noise_sigma: sn as f32,
        anisotropy,
        // A given slant is the user's, not a guess; the albedo can still be implausible.
        doubts: doubts_of(given_slant.is_none().then_some(slant_deg), albedo),
    })
}

/// Albedo and ambient of the shading model `I = a + ρ · max(0, n·l)`, estimated from frames
/// under a known light by [`estimate_shading`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShadingEstimate {
    /// Diffuse albedo ρ (linear image units).
    pub albedo: f32,
    /// Ambient (sky) term `a ≥ 0` (linear image units).
    pub ambient: f32,
    /// RMS slope along the light's tilt implied by the image skewness.
    pub slope_rms: f32,
    /// Pooled image skewness `μ₃/μ₂^{3/2}` (noise removed from μ₂).
    pub skewness: f32,
    /// Pooled image kurtosis `μ₄/μ₂²` (noise removed).
    pub kurtosis: f32,
    /// Image noise σ (Immerkær) removed from the moments.
    pub noise_sigma: f32,
    /// Whether the fit gave a negative ambient and `a` was clamped to 0 (ρ then follows from
    /// the mean alone), or the image showed no darkening signature to fit.
    pub clamped: bool,
}

/// Model skewness of `max(0, n·l)` for Gaussian slopes of variance `v` at slant `slant`,
/// with its image kurtosis.
fn model_skew(nodes: &[(f64, f64)], slant: f64, v: f64) -> (f64, f64) {
    let (_, cv, c3, km) = model_moments4(nodes, slant, v);
    (c3 / cv, km)
}

/// Estimate the albedo ρ and ambient term `a` of `I = a + ρ · max(0, n·l)` from linear frames
/// under a known light (pooled over the frames, which must share light, albedo and ambient).
///
/// # Estimator
/// Mean and variance alone cannot separate ρ, `a` and the slope amplitude: to first order the
/// image is `a + ρ (l_z − l_h s)`, `s` the slope along the light's tilt, so only `ρ·std(s)`
/// and `a + ρ l_z` are observed. What separates them is the second-order darkening of tilted
/// facets, `n·l ≈ l_z (1 − |∇z|²/2) − l_h s`: it makes the image negatively skewed, and the
/// skewness `γ = μ₃/μ₂^{3/2}` does not depend on `a` or ρ (an affine change of `I`). For
/// isotropic Gaussian slopes of variance `v` per axis, `γ ≈ −3 √v / tan σ` (σ the slant), and
/// the moments are computed exactly by quadrature ([`estimate_light`]'s model). So:
/// 1. pool the frames' mean `m`, variance `μ₂` (minus the Immerkær noise variance), `μ₃` and
///    kurtosis κ;
/// 2. solve `γ_model(v) · (κ − 1)/(κ_model(v) − 1) = γ` for `v` (the kurtosis rescaling makes
///    the skewness of non-Gaussian slopes, e.g. few waves, comparable: it scales with the
///    slope kurtosis);
/// 3. `ρ = √μ₂ / std_model(v)`, `a = m − ρ E_model[n·l](v)`; when that is negative, `a = 0` and
///    `ρ = m / E_model[n·l]` (the SfS's per-frame calibration).
///
/// The skewness is small (−0.1 to −0.5 for slopes of 0.03–0.2 at 30–45° slant), so the
/// estimate needs contrast well above the noise and many independent waves: pool a video's
/// frames. The relative error of ρ (and of the SfS amplitude, which scales as `1/ρ`) is about
/// that of γ. Skewness from other sources — a specular sheen, strong Oren–Nayar roughness,
/// foam — biases it; give the ambient (`SfsParams::ambient`) when it is known.
///
/// Measured (`cargo run -p sfs --example camera_eval`, 128×96, 16 frames of a moving sea,
/// slant 33°, sRGB 8-bit with noise): on Lambert + ambient frames (ρ 0.3–0.6, a 0.02–0.3, four
/// seas) ρ within 7.1 % and `a` within 6.3 % of the mean image. A weak Blinn–Phong sheen
/// (k_s = 0.02, exponent 60: the default [`crate::CameraModel`]) lifts the skewness from −0.49
/// to −0.20, below what the Lambertian model needs for any `a ≥ 0`, and the estimate falls
/// back to `a = 0` with `clamped` set; the SfS amplitude is then 0.93–0.95 of the truth
/// (1.09–1.10 with the true `a` given).
///
/// Errors: as [`estimate_light`] (frames too small, too dark, without contrast).
pub fn estimate_shading(frames: &[Frame], light: &Light) -> Result<ShadingEstimate, SfsError> {
    if frames.is_empty() {
        return Err(SfsError::BadFrame(
            "no frame given to estimate albedo and ambient from".to_string(),
        ));
    }
    let slant = f64::from(light.slant_deg).to_radians();
    if !(slant.is_finite() && (0.5f64.to_radians()..89f64.to_radians()).contains(&slant)) {
        return Err(SfsError::InvalidParams(format!(
            "light slant {}° must be in (0.5°, 89°) to estimate albedo and ambient",
            light.slant_deg
        )));
    }
    let stats = frames
        .iter()
        .map(frame_stats)
        .collect::<Result<Vec<_>, _>>()?;
    let k = stats.len() as f64;
    let mean = stats.iter().map(|s| s.mean).sum::<f64>() / k;
    let mu2 = stats.iter().map(|s| s.cv2 * s.mean * s.mean).sum::<f64>() / k;
    let mu3 = stats
        .iter()
        .map(|s| s.c3 * s.cv2 * s.mean.powi(3))
        .sum::<f64>()
        / k;
    let kurtosis = (stats.iter().map(|s| s.kurtosis).sum::<f64>() / k).clamp(1.5, 9.0);
    let noise = stats.iter().map(|s| s.noise).sum::<f64>() / k;
    let skew = mu3 / mu2.powf(1.5);
    let nodes = normal_nodes();
    // g(v) = rescaled model skewness − observed; the model skewness falls from 0 with v.
    let g = |v: f64| {
        let (sm, km) = model_skew(&nodes, slant, v);
        sm * (kurtosis - 1.0) / (km - 1.0).max(0.1) - skew
    };
    let (mut lo, mut hi) = (1e-7f64, 0.5f64);
    let fitted = g(lo) > 0.0 && g(hi) < 0.0;
    if fitted {
        for _ in 0..50 {
            let mid = (lo * hi).sqrt();
            if g(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    let fit = |v: f64| {
        let (m1, cv, _) = model_moments(&nodes, slant, v);
        let albedo = mu2.sqrt() / (cv * m1);
        (albedo, mean - albedo * m1, m1)
    };
    let v = if fitted {
        (lo * hi).sqrt()
    } else {
        // No darkening signature: fall back to no ambient; v from the contrast.
        v_for_cv(&nodes, slant, mu2.sqrt() / mean).max(1e-12)
    };
    let (mut albedo, mut ambient, m1) = fit(v);
    let clamped = !fitted || ambient < 0.0;
    if clamped {
        ambient = 0.0;
        albedo = mean / m1;
    }
    Ok(ShadingEstimate {
        albedo: albedo as f32,
        ambient: ambient as f32,
        slope_rms: v.sqrt() as f32,
        skewness: skew as f32,
        kurtosis: kurtosis as f32,
        noise_sigma: noise as f32,
        clamped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The Gaussianised frame keeps the order of its pixels, its mean and its spread,
        /// and loses the marginal skewness however skewed the frame was.
        #[test]
        fn gaussianised_frames_keep_order_mean_and_spread_and_lose_skewness(
            seed in 0u64..1000,
            power in 0.2f32..5.0,
        ) {
            let f = Frame::from_fn(40, 30, |c, r| {
                let h = ((c as u64 * 7919 + r as u64 * 104729 + seed * 31) % 1009) as f32 / 1009.0;
                0.05 + h.powf(power)
            });
            let g = gaussianised(&f);
            let moments = |d: &[f32]| {
                let n = d.len() as f64;
                let m = d.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
                let c = |p: i32| d.iter().map(|&v| (f64::from(v) - m).powi(p)).sum::<f64>() / n;
                (m, c(2).sqrt(), c(3) / c(2).powf(1.5))
            };
            let ((m0, s0, _), (m1, s1, k1)) = (moments(&f.data), moments(&g.data));
            prop_assert!((m0 - m1).abs() < 1e-3 * s0.max(1e-6) + 1e-6, "{m0} {m1}");
            prop_assert!((s0 - s1).abs() < 0.02 * s0, "{s0} {s1}");
            prop_assert!(k1.abs() < 0.02, "skewness {k1}");
            for i in 0..f.data.len() {
                for j in [(i + 1) % f.data.len(), (i * 13 + 5) % f.data.len()] {
                    if f.data[i] < f.data[j] {
                        prop_assert!(g.data[i] <= g.data[j]);
                    }
                }
            }
        }
    }

    #[test]
    fn the_normal_quantile_inverts_the_normal_cdf() {
        // Φ(1.959964) = 0.975, Φ(−1) = 0.158655, Φ(3.090232) = 0.999, Φ(0) = 0.5.
        for (u, z) in [
            (0.975, 1.959964),
            (0.158655254, -1.0),
            (0.999, 3.090232),
            (0.5, 0.0),
        ] {
            assert!((standard_normal_quantile(u) - z).abs() < 1e-5, "{u}");
        }
    }

    #[test]
    fn model_moments_match_small_slope_approximations() {
        let nodes = normal_nodes();
        let (s, v) = (0.5f64, 0.004f64);
        let (m1, cv, c3) = model_moments(&nodes, s, v);
        assert!((m1 - s.cos() * (1.0 - v)).abs() < 2e-3 * m1, "{m1}");
        assert!((cv - s.tan() * v.sqrt()).abs() < 0.05 * cv, "{cv}");
        assert!((c3 + 3.0 * v).abs() < 0.15 * 3.0 * v, "{c3}");
    }

    #[test]
    fn noise_estimate_is_near_the_true_sigma() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let f = Frame::from_fn(100, 80, |_, _| {
            0.5 + 0.02 * (rng.random::<f32>() - 0.5) * 12f32.sqrt()
        });
        let s = noise_sigma(&f);
        assert!((s - 0.02).abs() < 0.003, "{s}");
    }

    #[test]
    fn implausible_slants_and_albedos_are_doubted() {
        assert!(doubts_of(Some(33.0), 0.5).is_empty());
        assert_eq!(doubts_of(Some(85.0), 0.5).len(), 1);
        assert_eq!(doubts_of(Some(0.5), 0.5).len(), 1);
        assert_eq!(doubts_of(Some(33.0), 1.3).len(), 1);
        assert_eq!(doubts_of(Some(85.0), 4.9).len(), 2);
        assert!(doubts_of(Some(f32::NAN), f32::NAN).len() == 2);
    }

    #[test]
    fn too_small_or_dark_frames_are_errors() {
        assert!(estimate_light(&Frame::filled(3, 3, 0.5)).is_err());
        let e = estimate_light(&Frame::filled(10, 10, 0.0)).unwrap_err();
        assert!(e.to_string().contains("dark"), "{e}");
        let e = estimate_light(&Frame::filled(10, 10, 0.5)).unwrap_err();
        assert!(e.to_string().contains("contrast"), "{e}");
    }
}
