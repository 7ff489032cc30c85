//! Light and albedo estimation from the statistics of one frame of a water surface.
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
//!   heights (sharp crests, flat troughs, as on real water and on bumps) is chosen.
//! - **Slant and slope variance**: the coefficient of variation `std(I)/mean(I) ≈ tan σ · √v`
//!   fixes `v` for each slant, and the albedo-free skewness ratio
//!   `μ₃ / (μ₂ · mean(I)) ≈ −3v` (the darkening `1/√(1+|∇z|²)` correlates with the squared
//!   slope) then fixes the slant. Both moments are computed exactly for the Gaussian slope
//!   model by quadrature. Image noise is estimated (Immerkær 1996) and removed from the
//!   variance, and the albedo follows as `mean(I) / E[n·l]`. (Correcting the ratio for a
//!   non-Gaussian slope kurtosis read off the image, or off a first SfS solution, was tried:
//!   it helped bump fields and hurt wave fields, and did worse overall on the test scenes.)
//!
//! The estimate rests on the Gaussian-slope prior; for surfaces far from it (one single wave,
//! say) slant and slope amplitude are genuinely not separable from shading, and a known light
//! should be given instead.

use crate::frame::Frame;
use crate::height::{Light, lambertian};
use crate::solver::{SfsError, SfsParams, SfsSolver};

/// A light/albedo estimate with the statistics it was derived from.
#[derive(Debug, Clone, PartialEq)]
pub struct LightEstimate {
    /// Estimated light (tilt resolved by the positive-skewness prior).
    pub light: Light,
    /// Estimated albedo ρ.
    pub albedo: f32,
    /// Estimated RMS surface slope `√(2v)` (magnitude of `∇z`).
    pub slope_rms: f32,
    /// Estimated standard deviation of the image noise (removed from the variance).
    pub noise_sigma: f32,
    /// Ratio of the structure tensor's eigenvalues (3 for an isotropic surface); far from 3
    /// means the isotropy assumption behind the tilt is weak.
    pub anisotropy: f32,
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
    let l = [slant.sin() as f32, 0.0, slant.cos() as f32];
    let sd = v.sqrt();
    let (mut m1, mut m2, mut m3) = (0.0, 0.0, 0.0);
    for &(a, wa) in nodes {
        for &(b, wb) in nodes {
            let f = f64::from(lambertian((a * sd) as f32, (b * sd) as f32, l));
            let w = wa * wb;
            m1 += w * f;
            m2 += w * f * f;
            m3 += w * f * f * f;
        }
    }
    let var = (m2 - m1 * m1).max(0.0);
    let mu3 = m3 - 3.0 * m1 * m2 + 2.0 * m1 * m1 * m1;
    (m1, var.sqrt() / m1, mu3 / (var.max(1e-30) * m1))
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
fn slant_for(nodes: &[(f64, f64)], cv: f64, c3: f64) -> f64 {
    let c3_at = |s: f64| {
        let v = v_for_cv(nodes, s, cv);
        model_moments(nodes, s, v.max(1e-12)).2
    };
    let (mut lo, mut hi) = (0.5f64.to_radians(), 85f64.to_radians());
    if c3 <= c3_at(lo) {
        return lo;
    }
    if c3 >= c3_at(hi) {
        return hi;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if c3_at(mid) < c3 {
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
    let k = f.width.div_ceil(max_cols).max(1);
    if k == 1 {
        return f.clone();
    }
    let (w, h) = (f.width / k, f.height / k);
    Frame::from_fn(w, h, |c, r| {
        let mut s = 0.0;
        for dr in 0..k {
            for dc in 0..k {
                s += f.data[(r * k + dr) * f.width + c * k + dc];
            }
        }
        s / (k * k) as f32
    })
}

/// Estimate the light direction and albedo from one frame (use the frame after illumination
/// correction but before a strong low-pass, which changes the moments).
pub fn estimate_light(frame: &Frame) -> Result<LightEstimate, SfsError> {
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
    let (mut mu2, mut mu3) = (0.0, 0.0);
    for &v in &frame.data {
        let d = f64::from(v) - mean;
        mu2 += d * d;
        mu3 += d * d * d;
    }
    mu2 /= n;
    mu3 /= n;
    let sn = noise_sigma(frame);
    let mu2_signal = mu2 - sn * sn;
    if mu2_signal.is_nan() || mu2_signal <= 1e-10 {
        return Err(SfsError::BadFrame(
            "frame has no shading contrast above the noise; the light cannot be estimated"
                .to_string(),
        ));
    }
    let cv = mu2_signal.sqrt() / mean;
    let c3_raw = mu3 / (mu2_signal * mean);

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
    let axis = 0.5 * (2.0 * jxy).atan2(jxx - jyy);
    let tr = jxx + jyy;
    let disc = ((jxx - jyy).powi(2) + 4.0 * jxy * jxy).sqrt();
    let anisotropy = ((tr + disc) / (tr - disc).max(1e-30)) as f32;

    let nodes = normal_nodes();
    let slant = slant_for(&nodes, cv, c3_raw);

    let small = downsample(frame, 128);
    let mut tilt = axis.to_degrees() as f32;
    let params = SfsParams {
        light: Light::new(slant.to_degrees() as f32, tilt),
        refinement_iterations: 0,
        ..SfsParams::default()
    };
    if let Ok(solver) = SfsSolver::new(small.width, small.height, &params)
        && let Ok(z) = solver.solve(&small)
    {
        // Tilt sign: the positive-skewness prior on the heights.
        let m = z.mean();
        let (mut s2, mut s3) = (0.0f64, 0.0f64);
        for &v in &z.data {
            let d = f64::from(v - m);
            s2 += d * d;
            s3 += d * d * d;
        }
        if s3 < 0.0 && s2 > 0.0 {
            tilt += 180.0;
        }
    }
    let v = v_for_cv(&nodes, slant, cv).max(1e-12);
    let (m1, _, _) = model_moments(&nodes, slant, v);
    let albedo = (mean / m1) as f32;
    let tilt = (tilt + 180.0).rem_euclid(360.0) - 180.0;
    Ok(LightEstimate {
        light: Light::new(slant.to_degrees() as f32, tilt),
        albedo,
        slope_rms: (2.0 * v).sqrt() as f32,
        noise_sigma: sn as f32,
        anisotropy,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn too_small_or_dark_frames_are_errors() {
        assert!(estimate_light(&Frame::filled(3, 3, 0.5)).is_err());
        let e = estimate_light(&Frame::filled(10, 10, 0.0)).unwrap_err();
        assert!(e.to_string().contains("dark"), "{e}");
        let e = estimate_light(&Frame::filled(10, 10, 0.5)).unwrap_err();
        assert!(e.to_string().contains("contrast"), "{e}");
    }
}
