//! A camera-like renderer of glossy water: a diffusing body and a microfacet lobe that
//! reflects the sun (issue 36).
//!
//! [`render_camera`](crate::render_camera)'s sheen is a weak Blinn–Phong term; real water
//! reflects the sun off the facets whose normal is near the half vector `h` of the sun and the
//! camera, at water's Fresnel reflectance. [`glossy_radiance`] renders an orthographic top view
//! (view `v = (0, 0, 1)`) of
//!
//! `L = a + F(n·v)·L_sky + ρ_b (E/π) (1 − F(n·l)) (1 − F(n·v)) max(0, n·l)
//!      + k_g E F(v·h) D(n·h) G₂(n·l, n·v) / (4 n·v)`
//!
//! - `a` the ambient (sky light scattered by the body), `L_sky` the sky's radiance mirrored by
//!   the surface, `ρ_b` the body albedo, `E` the sun's irradiance (normal incidence);
//! - `F` Schlick's Fresnel reflectance `F₀ + (1 − F₀)(1 − cos)⁵` (`F₀ = 0` switches every
//!   surface reflection off: no lobe, no mirrored sky, no Fresnel loss: a matte body);
//! - `D` the GGX (Trowbridge–Reitz) distribution of roughness α,
//!   `α² / (π ((n·h)²(α² − 1) + 1)²)`, with `G₂` Smith's height-correlated masking–shadowing
//!   `1 / (1 + Λ(n·v) + Λ(n·l))`, `Λ(c) = (√(1 + α² (1 − c²)/c²) − 1)/2`;
//! - the sun is a disc of angular radius `r`, approximated by widening the lobe to
//!   `α_eff = √(α² + (r/2)²)` (a disc of radius `r` moves the half vector by up to `r/2`);
//! - `k_g` the glint gain ([`GlossyModel::glint_gain`]): 1 is the lobe of the same sun that
//!   lights the body.
//!
//! Then the sensor as in [`render_camera`](crate::render_camera): read and shot noise, the
//! transfer curve (sRGB by default), 8-bit quantisation; radiances above 1 clip, as glints do
//! in camera frames.
//!
//! Like the camera-like renderer it keeps the top view's sign ambiguity: `(z, l)` and
//! `(−z, l mirrored)` give the same frame.
//!
//! # What the lobe does to shape from shading, and what undoes it (issue 36)
//! Measured with `cargo run -p sfs --release --example glossy_eval` (8 moving frames of each
//! scene, 176×144, analytic normals, sun slant 30° tilt 40°, `GlossyModel::default()` at GGX
//! roughness 0.2 / 0.45 / 0.7 and its matte twin `F₀ = 0`; per frame as the CLI with the sun
//! given: sRGB decode, default preprocessing, default `SfsSolver`, ambient 0, albedo
//! calibrated; relative height RMSE with means removed, mean over the frames). At roughness
//! 0.45 the lobe is 44 % of a flat surface's radiance and 0–2.3 % of the pixels clip; at 0.2,
//! 27–34 % clip.
//!
//! | scene | linear Lambert | matte | glossy 0.2 | glossy 0.45 | glossy 0.7 |
//! |---|---|---|---|---|---|
//! | five waves: sun given | 0.229 | 0.288 | 3.346 | **1.803** | 0.256 |
//! | … [`estimate_glossy`]'s light (roughness given) | 0.250 | 0.294 | 2.481 | **0.365** | 0.319 |
//! | … the true lobe's [`GlossyModel::effective_shading`] | 0.229 | 0.236 | 0.620 | **0.317** | 0.241 |
//! | Gaussian bumps: sun given | 0.220 | 0.256 | 5.535 | **1.881** | 0.268 |
//! | … [`estimate_glossy`] | 0.313 | 0.301 | 3.872 | **0.215** | 0.349 |
//! | … true lobe | 0.220 | 0.213 | 0.418 | **0.216** | 0.210 |
//! | random sea 1: sun given | 0.347 | 0.382 | 3.472 | **1.836** | 0.372 |
//! | … [`estimate_glossy`] | 0.347 | 0.383 | 2.423 | **0.434** | 0.357 |
//! | … true lobe | 0.347 | 0.352 | 0.654 | **0.428** | 0.360 |
//! | random sea 2: sun given | 0.452 | 0.470 | 3.232 | **1.883** | 0.480 |
//! | … [`estimate_glossy`] | 0.452 | 0.471 | 3.226 | **0.499** | 0.457 |
//! | … true lobe | 0.452 | 0.455 | 0.704 | **0.497** | 0.458 |
//!
//! Why: to first order in the slopes the lobe adds to the brightening of facets tilted
//! towards the sun, so a glossy frame is a Lambertian frame under a *steeper* effective light
//! (59° for the sun's 30° at roughness 0.45, 78° at 0.2, 35° at 0.7) and a larger albedo; SfS
//! under the sun reads that contrast as too steep slopes (the calibrated albedo is
//! 0.91–1.04 against the body's 0.45). Removing each frame's plane changes little (α 0.45:
//! 1.77–1.87σ), so this is an amplitude error, not a ramp. With the true lobe's effective
//! light the glossy frames at 0.45 come within 0.05σ of the matte frames (the matte column
//! 0.256–0.470 under the sun); the sensitivity to the lobe is high: the gain off by ×0.5 / ×2
//! costs 0.04–0.17σ, roughness 0.45 assumed on 0.7 frames 0.24–0.41σ.
//!
//! [`estimate_glossy`] reads the lobe from the frames' skewness (the sun and the roughness
//! given): at roughness 0.45 it lands within 4° of the effective slant on every scene (56.3°,
//! 56.9°, 58.7°, 62.8° for 59.1°), within 0.006σ of the true lobe's figure on the seas and
//! the bumps and 0.048σ on the five waves; against the matte twins +0.077 (waves), −0.041,
//! +0.052, +0.029σ. On the five-wave and bump scenes (few components, low image kurtosis)
//! the kurtosis-rescaled skewness exceeds any lobe's, and the Gaussian model's own skewness
//! is matched instead (before that fallback: the bound, 72°, 0.566σ and 0.504σ). It is not
//! applied unconditionally:
//! on matte frames it costs the bumps 0.045–0.09σ (their skewness is positive). Saturated
//! glitter (roughness 0.2) defeats it (2.4–3.9σ). Applied only where
//! [`GlossyEstimate::lobe_evident`] (positive image skewness), with roughness 0.45 assumed,
//! it changes no linear, matte, 0.2 or 0.7 figure above and gives 0.365 / 0.215 / 0.434 /
//! 0.499σ at 0.45. Assuming roughness 0.45 is as good as knowing it here: on the 0.7 frames
//! 0.248 / 0.219 / 0.356 / 0.460σ (true roughness 0.319 / 0.349 / 0.357 / 0.457σ).
//!
//! Tried and not paying: replacing saturated glints before the low-pass
//! ([`crate::preprocess::deglint`]) helps the sun-given runs a little at roughness 0.45
//! (1.80 → 1.72, 1.84 → 1.71, 1.88 → 1.68; the bumps have none) but costs the effective-light
//! runs 0.02–0.04σ (0.317 → 0.359) and more at 0.2 (0.620 → 0.775); leaving the saturated
//! pixels out of the data term (`SfsSolver::with_mask`, one factorisation per frame) costs
//! more still (0.317 → 0.495). A fit of ambient, body and lobe on the SfS heights
//! ([`fit_glossy`], iterated with SfS under the fitted model's effective light) does not
//! find the lobe: at roughness 0.45, for every trial slant from 30° to 70° the fitted lobe's
//! effective slant is within 3.4° of it (`SCAN=1 … glossy_eval 4`), so the iteration stays
//! where it starts (the sun's slant: 1.82σ after 6 rounds on the waves). The light estimate
//! ([`crate::estimate_light_frames`]) gives 85° and albedo 8.8–9.0 at roughness 0.45 and 0.5°
//! (or 52°, albedo 1.4) at 0.2, now flagged in [`crate::LightEstimate::doubts`]; its tilt axis
//! stays within 5–13° of the sun's on every material, as on the matte frames.
//!
//! Given the lobe, [`fit_glossy`] on the effective-light SfS heights calibrates the body
//! radiance to 0.50–0.53 (true 0.45) and the glint gain to 39–41 (true 40) at roughness 0.45,
//! with the ambient (0.06) absorbed into the body; [`estimate_glossy`] gives 0.45 (waves),
//! 0.56 (bumps), 0.60–0.61 (seas) and glint gains of 48, 37, 32, 34.

use crate::frame::Frame;
use crate::height::{HeightField, Light};
use crate::solver::SfsError;
use crate::transfer::Transfer;

/// Water's Fresnel reflectance at normal incidence, `F₀` (refractive index 1.33).
pub const WATER_F0: f32 = 0.02;

/// How [`render_glossy`] images a glossy water surface (module docs for the model). Radiances
/// are linear, in units of the brightest value the sensor stores (1.0 = white).
#[derive(Debug, Clone, PartialEq)]
pub struct GlossyModel {
    /// The sun. Default: slant 30°, tilt 20°.
    pub light: Light,
    /// Body (diffuse) albedo `ρ_b`. Default 0.8.
    pub body_albedo: f32,
    /// The sun's irradiance `E` on a plane facing it, in units that make `ρ_b E / π` the
    /// radiance of a flat matte body lit from overhead. Default `0.45 π / 0.8` (so that
    /// `ρ_b E / π = 0.45`, as [`crate::CameraModel`]'s default albedo).
    pub irradiance: f32,
    /// Ambient radiance `a` scattered by the body, added everywhere. Default 0.06.
    pub ambient: f32,
    /// Radiance of the sky mirrored by the surface (weighted by `F(n·v)`). Default 0.3 (a
    /// dull sky: 0.006 on a flat surface at water's `F₀`).
    pub sky: f32,
    /// Fresnel reflectance at normal incidence `F₀` (water 0.02). `0` makes the surface matte.
    /// Default 0.02.
    pub f0: f32,
    /// GGX roughness α (the lobe's width in slope units). Default 0.45.
    pub roughness: f32,
    /// Angular radius of the sun disc, degrees. Default 0.27 (the real sun).
    pub sun_radius_deg: f32,
    /// Gain of the lobe over the lobe of the sun that lights the body (1 = the same sun).
    /// Default 40: real water's body reflects a few percent (about its `F₀`, 0.02), not 0.8,
    /// so in frames exposed for the body the sun's glitter is `0.8/0.02 = 40` times brighter
    /// relative to the body than a body of albedo 0.8 implies. At the default roughness the
    /// lobe is then 44 % of a flat surface's radiance and lifts the facets facing the half
    /// vector to white (0–2.3 % of the pixels clip on `glossy_eval`'s scenes, sun 30°); at
    /// roughness 0.2, 27–34 % clip.
    pub glint_gain: f32,
    /// Standard deviation of the read noise (linear units). Default 0.002.
    pub read_noise: f32,
    /// Shot-noise gain `k_shot`: the noise variance grows by `k_shot · L`. Default 2e-5.
    pub shot_noise: f32,
    /// Curve the sensor values are stored with. Default sRGB.
    pub transfer: Transfer,
    /// Seed of the noise (use a different one per frame). Default 0.
    pub seed: u64,
}

impl Default for GlossyModel {
    fn default() -> Self {
        Self {
            light: Light::new(30.0, 20.0),
            body_albedo: 0.8,
            irradiance: 0.45 * std::f32::consts::PI / 0.8,
            ambient: 0.06,
            sky: 0.3,
            f0: WATER_F0,
            roughness: 0.45,
            sun_radius_deg: 0.27,
            glint_gain: 40.0,
            read_noise: 0.002,
            shot_noise: 2e-5,
            transfer: Transfer::Srgb,
            seed: 0,
        }
    }
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalised(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

impl GlossyModel {
    /// The matte twin: the same body, ambient, light and sensor, no surface reflection
    /// (`F₀ = 0`, hence no lobe, no mirrored sky and no Fresnel loss).
    pub fn matte(&self) -> Self {
        Self {
            f0: 0.0,
            ..self.clone()
        }
    }

    /// The body's radiance of a flat surface lit from overhead without Fresnel loss,
    /// `ρ_b E / π`: the albedo of the Lambertian model `I = a + ρ (n·l)` the body obeys.
    pub fn body_radiance(&self) -> f32 {
        self.body_albedo * self.irradiance / std::f32::consts::PI
    }

    /// Schlick's Fresnel reflectance at `cos` (0 for a matte surface, `F₀ <= 0`).
    fn fresnel(&self, cos: f32) -> f32 {
        if self.f0 <= 0.0 {
            return 0.0;
        }
        let m = (1.0 - cos.clamp(0.0, 1.0)).powi(5);
        self.f0 + (1.0 - self.f0) * m
    }

    /// The lobe's roughness widened by the sun disc.
    fn alpha(&self) -> f32 {
        let r = 0.5 * self.sun_radius_deg.max(0.0).to_radians();
        (self.roughness.max(0.0).powi(2) + r * r).sqrt().max(1e-4)
    }

    /// Radiance leaving unit normal `n` towards unit direction `v` (any view; the renderer's
    /// is `(0, 0, 1)`): `(body, lobe, sky)` parts, the ambient not included.
    fn parts(&self, n: [f32; 3], v: [f32; 3]) -> (f32, f32, f32) {
        let l = self.light.direction();
        let (nl, nv) = (dot(n, l), dot(n, v));
        if nv <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let fv = self.fresnel(nv);
        let sky = fv * self.sky;
        if nl <= 0.0 {
            return (0.0, 0.0, sky);
        }
        let body = self.body_radiance() * (1.0 - self.fresnel(nl)) * (1.0 - fv) * nl;
        if self.f0 <= 0.0 || self.glint_gain <= 0.0 {
            return (body, 0.0, sky);
        }
        let h = normalised([l[0] + v[0], l[1] + v[1], l[2] + v[2]]);
        let a2 = self.alpha().powi(2);
        let nh = dot(n, h).max(0.0);
        let d = a2 / (std::f32::consts::PI * (nh * nh * (a2 - 1.0) + 1.0).powi(2));
        let lambda = |c: f32| 0.5 * ((1.0 + a2 * (1.0 - c * c) / (c * c)).sqrt() - 1.0);
        let g = 1.0 / (1.0 + lambda(nv) + lambda(nl));
        let lobe = self.glint_gain * self.irradiance * self.fresnel(dot(v, h)) * d * g / (4.0 * nv);
        (body, lobe, sky)
    }

    /// Noise-free linear radiance of a surface of slopes `(p, q) = ∇z`, seen from straight
    /// above (the model in the module docs).
    pub fn radiance(&self, p: f32, q: f32) -> f32 {
        let s = (1.0 + p * p + q * q).sqrt();
        let (body, lobe, sky) = self.parts([-p / s, -q / s, 1.0 / s], [0.0, 0.0, 1.0]);
        self.ambient + body + lobe + sky
    }

    /// The lobe's part of [`GlossyModel::radiance`] alone.
    pub fn lobe(&self, p: f32, q: f32) -> f32 {
        let s = (1.0 + p * p + q * q).sqrt();
        self.parts([-p / s, -q / s, 1.0 / s], [0.0, 0.0, 1.0]).1
    }

    /// The sensor: seeded noise, transfer curve and 8-bit quantisation of a linear radiance
    /// frame (as [`render_glossy`] applies to [`glossy_radiance`]); returns the codes `k/255`.
    pub fn expose(&self, radiance: &Frame) -> Frame {
        let mut frame = radiance.clone();
        crate::camera::sensor_store(
            &mut frame.data,
            (self.read_noise, self.shot_noise),
            self.transfer,
            self.seed,
        );
        frame
    }

    /// The Lambertian shading `I ≈ a + ρ (n·l)` whose image agrees with this model's to first
    /// order in the slopes about the flat surface, for a solver that subtracts `ambient`
    /// ([`EffectiveShading`]).
    pub fn effective_shading(&self, ambient: f32) -> EffectiveShading {
        let e = 1e-3;
        let c0 = self.radiance(0.0, 0.0);
        let cp = (self.radiance(e, 0.0) - self.radiance(-e, 0.0)) / (2.0 * e);
        let cq = (self.radiance(0.0, e) - self.radiance(0.0, -e)) / (2.0 * e);
        EffectiveShading::from_linear(c0, [cp, cq], ambient)
    }
}

/// A Lambertian stand-in for a shading model: the light and albedo under which
/// `a + ρ (n·l)` has the same value and slope derivatives at the flat surface as the model,
/// `a` the ambient the solver subtracts. To first order in the slopes the frames are then
/// Lambertian frames under this light, and linear shape from shading recovers the slopes
/// given it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectiveShading {
    /// The effective light (its tilt is the direction of steepest brightening).
    pub light: Light,
    /// The effective albedo ρ.
    pub albedo: f32,
    /// The ambient it was computed for.
    pub ambient: f32,
}

impl EffectiveShading {
    /// From a linearised image `I ≈ c0 + cp·p + cq·q` and the ambient `a` the solver
    /// subtracts: `ρ l_z = c0 − a`, `ρ (l_x, l_y) = −(cp, cq)`. `c0 <= a` gives a light at
    /// 89° slant.
    pub fn from_linear(c0: f32, grad: [f32; 2], ambient: f32) -> Self {
        let lz = (c0 - ambient).max(1e-6);
        let d = [-grad[0], -grad[1], lz];
        let albedo = dot(d, d).sqrt();
        let mut light = Light::from_direction(d);
        light.slant_deg = light.slant_deg.min(89.0);
        Self {
            light,
            albedo,
            ambient,
        }
    }
}

/// The body, ambient and lobe of a [`GlossyModel`] fitted to frames given their surfaces
/// ([`fit_glossy`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GlossyFit {
    /// The template with `ambient`, `body_albedo` and `glint_gain` replaced by the fit (its
    /// `irradiance` kept).
    pub model: GlossyModel,
    /// Fitted body radiance `ρ_b E/π` (the Lambertian albedo of the body).
    pub body_radiance: f32,
    /// Fitted lobe weight `k_g E`.
    pub lobe_weight: f32,
    /// RMS of the fit's residual (linear image units).
    pub residual_rms: f32,
}

/// Fit the linear parameters of a [`GlossyModel`] — ambient `a`, body radiance `ρ_b E/π` and
/// lobe weight `k_g E` — to linear frames, the surfaces' slopes given (e.g. by shape from
/// shading), with the template's sun, `F₀`, roughness and sky: the model is linear in the three
/// once the normals are known, so this is one 3×3 least-squares solve over every pixel. The
/// weights are kept ≥ 0 (a negative one is dropped and the rest refitted). `None` when the
/// frames and surfaces do not match or the system is singular.
pub fn fit_glossy(
    frames: &[Frame],
    surfaces: &[HeightField],
    template: &GlossyModel,
) -> Option<GlossyFit> {
    if frames.is_empty() || frames.len() != surfaces.len() {
        return None;
    }
    let unit = GlossyModel {
        ambient: 0.0,
        body_albedo: 1.0,
        irradiance: std::f32::consts::PI,
        glint_gain: 1.0 / std::f32::consts::PI,
        ..template.clone()
    };
    // Features per pixel: 1, body (with the mirrored sky, whose weight is known), lobe.
    let mut rows: Vec<([f64; 3], f64)> = Vec::new();
    for (f, h) in frames.iter().zip(surfaces) {
        if (f.width, f.height) != (h.cols, h.rows) || !f.is_consistent() {
            return None;
        }
        for (&v, [p, q]) in f.data.iter().zip(h.gradients()) {
            let s = (1.0 + p * p + q * q).sqrt();
            let (body, lobe, sky) = unit.parts([-p / s, -q / s, 1.0 / s], [0.0, 0.0, 1.0]);
            rows.push(([1.0, f64::from(body), f64::from(lobe)], f64::from(v - sky)));
        }
    }
    let solve = |use_: [bool; 3]| -> Option<[f64; 3]> {
        let idx: Vec<usize> = (0..3).filter(|&i| use_[i]).collect();
        let m = idx.len();
        let mut a = vec![0.0f64; m * m];
        let mut b = vec![0.0f64; m];
        for (x, y) in &rows {
            for (i, &ii) in idx.iter().enumerate() {
                b[i] += x[ii] * y;
                for (j, &jj) in idx.iter().enumerate() {
                    a[i * m + j] += x[ii] * x[jj];
                }
            }
        }
        let sol = crate::preprocess::solve_dense(&a, &b, m)?;
        let mut out = [0.0; 3];
        for (i, &ii) in idx.iter().enumerate() {
            out[ii] = sol[i];
        }
        Some(out)
    };
    // A matte template has no lobe to fit.
    let mut use_ = [true, true, template.f0 > 0.0];
    let mut c = solve(use_)?;
    for _ in 0..2 {
        if let Some(i) = (0..3).find(|&i| use_[i] && c[i] < 0.0) {
            use_[i] = false;
            c = solve(use_)?;
        }
    }
    let ss: f64 = rows
        .iter()
        .map(|(x, y)| (y - (c[0] * x[0] + c[1] * x[1] + c[2] * x[2])).powi(2))
        .sum();
    let (ambient, body, lobe) = (c[0] as f32, c[1] as f32, c[2] as f32);
    let pi = std::f32::consts::PI;
    Some(GlossyFit {
        model: GlossyModel {
            ambient,
            body_albedo: body * pi / template.irradiance,
            glint_gain: lobe / template.irradiance,
            ..template.clone()
        },
        body_radiance: body,
        lobe_weight: lobe,
        residual_rms: (ss / rows.len() as f64).sqrt() as f32,
    })
}

/// What [`estimate_glossy`] read from the frames.
#[derive(Debug, Clone, PartialEq)]
pub struct GlossyEstimate {
    /// The fitted model: the given sun, `F₀`, roughness and ambient; body albedo and glint
    /// gain from the frames (its `irradiance` is π, so `body_albedo` is the body radiance
    /// `ρ_b E/π`); no mirrored sky, no noise.
    pub model: GlossyModel,
    /// The Lambertian stand-in of `model` for a solver that subtracts the given ambient: give
    /// [`SfsParams::light`](crate::SfsParams::light) this light.
    pub effective: EffectiveShading,
    /// Lobe weight over body radiance, `k_g E / (ρ_b E/π)`.
    pub lobe_ratio: f32,
    /// RMS slope `√(2v)` of the Gaussian slope model that matches the frames.
    pub slope_rms: f32,
    /// Pooled image skewness `μ₃/μ₂^{3/2}`.
    pub skewness: f32,
    /// Pooled image kurtosis `μ₄/μ₂²` (clamped to 1.5..9).
    pub kurtosis: f32,
    /// Whether a lobe ratio matched the skewness; `false` when the frames are as negatively
    /// skewed as a matte body or more (`lobe_ratio` 0: no lobe seen) or the ratio reached its
    /// bound (4096).
    pub matched: bool,
}

impl GlossyEstimate {
    /// Whether the frames show a lobe beyond doubt: positive image skewness (a matte body's
    /// darkening of tilted facets makes it negative) and a matched ratio. The rule for applying
    /// the estimate when nobody said the water is glossy: measured on `glossy_eval`'s scenes
    /// (8 preprocessed frames each) the skewness is −0.047 to −0.463 on linear and matte frames,
    /// −0.057 to −0.385 at roughness 0.7 (where SfS under the sun is as good) and −0.065 to
    /// −0.298 at 0.2 (where the estimate does not help), and +0.055 to +0.141 at 0.45, where
    /// the estimate takes SfS from 1.80–1.88σ to 0.215–0.499σ. The margin on the matte side is
    /// thin (the Gaussian bumps: −0.047).
    pub fn lobe_evident(&self) -> bool {
        self.matched && self.skewness > 0.0
    }
}

/// Moments `(m1, cv, skewness, kurtosis)` of a model's radiance over isotropic Gaussian
/// slopes of variance `v` per axis (49×49-node quadrature, ±6σ).
fn gaussian_moments(m: &GlossyModel, v: f64) -> (f64, f64, f64, f64) {
    const N: usize = 49;
    let h = 12.0 / (N - 1) as f64;
    let nodes: Vec<(f64, f64)> = (0..N)
        .map(|i| {
            let x = -6.0 + i as f64 * h;
            (x, (-0.5 * x * x).exp())
        })
        .collect();
    let total: f64 = nodes.iter().map(|n| n.1).sum();
    let sd = v.sqrt();
    let (mut m1, mut m2, mut m3, mut m4) = (0.0, 0.0, 0.0, 0.0);
    for &(a, wa) in &nodes {
        for &(b, wb) in &nodes {
            let f = f64::from(m.radiance((a * sd) as f32, (b * sd) as f32));
            let w = wa * wb / (total * total);
            m1 += w * f;
            m2 += w * f * f;
            m3 += w * f * f * f;
            m4 += w * f * f * f * f;
        }
    }
    let var = (m2 - m1 * m1).max(1e-30);
    let mu3 = m3 - 3.0 * m1 * m2 + 2.0 * m1 * m1 * m1;
    let mu4 = m4 - 4.0 * m1 * m3 + 6.0 * m1 * m1 * m2 - 3.0 * m1.powi(4);
    (m1, var.sqrt() / m1, mu3 / var.powf(1.5), mu4 / (var * var))
}

/// Estimate the lobe of glossy water from linear frames under a known sun, its roughness and
/// `F₀` given, with the ambient `ambient` the solver will subtract (0 as the CLI's default):
/// the body radiance and the glint gain whose image moments match the frames', and the
/// effective Lambertian light to give shape from shading ([`GlossyEstimate::effective`]).
///
/// # Estimator
/// Mean and contrast do not separate the lobe from the body (both brighten the facets
/// tilted towards the sun, to first order a Lambertian image under a steeper light), nor
/// does a fit of the model on the SfS heights (measured: for any trial slant the fitted
/// lobe reproduces that slant). What separates them is the second order: the body darkens
/// tilted facets (negative image skewness), the lobe's peak at the half vector brightens the
/// facets tilted towards it ever faster (positive skewness), and the skewness does not
/// depend on the exposure. So, as [`crate::estimate_shading`] does for the ambient, for
/// isotropic Gaussian slopes of variance `v`: for each lobe ratio `r`, `v` matches the
/// coefficient of variation `std/(mean − a)`; `r` then matches the skewness, the model's
/// rescaled by `(κ − 1)/(κ_model − 1)` (κ the image kurtosis: the skewness scales with the
/// slope kurtosis, which differs on few-wave scenes); the body radiance follows from the mean.
/// The moments are pooled over the frames (per-frame means removed); give preprocessed
/// frames (the low-pass removes most of the noise, which is not removed here).
///
/// When the frames are more skewed than any lobe after the kurtosis rescaling (few-wave
/// fields), the Gaussian model's skewness is matched without it.
///
/// Measured in `sfs::glossy`'s module docs (`glossy_eval`): with roughness 0.45 it brings SfS
/// from 1.80–1.88σ to 0.215–0.499σ; saturated glints (roughness 0.2, 27–34 % of the pixels)
/// defeat it.
///
/// Errors: no frames, a light slant outside (0.5°, 89°), a roughness or `F₀` not in (0, 1],
/// frames too dark above the ambient or without contrast.
pub fn estimate_glossy(
    frames: &[Frame],
    light: Light,
    roughness: f32,
    f0: f32,
    ambient: f32,
) -> Result<GlossyEstimate, SfsError> {
    if frames.is_empty() {
        return Err(SfsError::BadFrame(
            "no frame given to estimate the lobe from".to_string(),
        ));
    }
    if !(light.slant_deg.is_finite() && light.slant_deg > 0.5 && light.slant_deg < 89.0) {
        return Err(SfsError::InvalidParams(format!(
            "light slant {}° must be in (0.5°, 89°) to estimate the lobe",
            light.slant_deg
        )));
    }
    for (what, v) in [("roughness", roughness), ("F₀", f0)] {
        if !(v.is_finite() && v > 0.0 && v <= 1.0) {
            return Err(SfsError::InvalidParams(format!(
                "{what} {v} must be in (0, 1] to estimate the lobe"
            )));
        }
    }
    let (mut s1, mut s2, mut s3, mut s4, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for f in frames {
        if !f.is_consistent() || f.data.is_empty() {
            return Err(SfsError::BadFrame(
                "a frame's data does not match its size".to_string(),
            ));
        }
        let mean = f.data.iter().map(|&v| f64::from(v)).sum::<f64>() / f.data.len() as f64;
        for &v in &f.data {
            let d = f64::from(v) - mean;
            s2 += d * d;
            s3 += d * d * d;
            s4 += d * d * d * d;
        }
        s1 += mean * f.data.len() as f64;
        n += f.data.len() as f64;
    }
    let (mean, mu2, mu3, mu4) = (s1 / n, s2 / n, s3 / n, s4 / n);
    let above = mean - f64::from(ambient);
    if above.is_nan() || above <= 1e-4 {
        return Err(SfsError::BadFrame(format!(
            "mean brightness {mean:.2e} is not above the ambient {ambient}"
        )));
    }
    if mu2.is_nan() || mu2 <= 1e-12 {
        return Err(SfsError::BadFrame(
            "frames have no shading contrast to estimate the lobe from".to_string(),
        ));
    }
    let skew = mu3 / mu2.powf(1.5);
    let kurtosis = (mu4 / (mu2 * mu2)).clamp(1.5, 9.0);
    let cv = mu2.sqrt() / above;
    let pi = std::f32::consts::PI;
    // The model of unit body radiance and lobe ratio r (ambient and sky 0).
    let unit = |r: f64| GlossyModel {
        light,
        body_albedo: 1.0,
        irradiance: pi,
        ambient: 0.0,
        sky: 0.0,
        f0,
        roughness,
        glint_gain: r as f32 / pi,
        read_noise: 0.0,
        shot_noise: 0.0,
        ..GlossyModel::default()
    };
    let v_for = |m: &GlossyModel| {
        let (mut lo, mut hi) = (1e-7f64, 0.25f64);
        for _ in 0..32 {
            let mid = (lo * hi).sqrt();
            if gaussian_moments(m, mid).1 < cv {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (lo * hi).sqrt()
    };
    // g(r): the model's rescaled skewness minus the observed one; rises with r.
    // g(r): the model's skewness (rescaled to the observed kurtosis when `rescale`) minus the
    // observed one; rises with r.
    let g = |r: f64, rescale: bool| {
        let m = unit(r);
        let (_, _, sk, ku) = gaussian_moments(&m, v_for(&m));
        let factor = if rescale {
            (kurtosis - 1.0) / (ku - 1.0).max(0.1)
        } else {
            1.0
        };
        sk * factor - skew
    };
    const MAX_RATIO: f64 = 4096.0;
    let solve = |rescale: bool| -> (f64, bool) {
        if g(0.0, rescale) >= 0.0 {
            return (0.0, false);
        }
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        while g(hi, rescale) < 0.0 && hi < MAX_RATIO {
            lo = hi;
            hi *= 2.0;
        }
        if g(hi, rescale) < 0.0 {
            return (hi, false);
        }
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            if g(mid, rescale) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (0.5 * (lo + hi), true)
    };
    let (mut r, mut matched) = solve(true);
    if !matched && r > 0.0 {
        // More skewed than any lobe after the kurtosis rescaling (few-wave fields, whose
        // image kurtosis is low): try the Gaussian model's own skewness.
        (r, matched) = solve(false);
    }
    let unit_model = unit(r);
    let v = v_for(&unit_model);
    let body = above / gaussian_moments(&unit_model, v).0;
    let model = GlossyModel {
        ambient,
        body_albedo: body as f32,
        glint_gain: (body * r) as f32 / pi,
        ..unit_model
    };
    Ok(GlossyEstimate {
        effective: model.effective_shading(ambient),
        model,
        lobe_ratio: r as f32,
        slope_rms: (2.0 * v).sqrt() as f32,
        skewness: skew as f32,
        kurtosis: kurtosis as f32,
        matched,
    })
}

/// The glossy water's lobe when the sun's slant is not known, only its tilt (e.g. from the
/// structure tensor of [`crate::estimate_light_frames_at_slant`]): of the sun slants at which
/// [`estimate_glossy`] finds a lobe beyond doubt ([`GlossyEstimate::lobe_evident`]), in the
/// run of them that starts from the lowest sun (slants from 70° down to 10°, every 2.5°), the
/// one whose effective light is the least steep. `None` when no slant shows a lobe (matte
/// frames, or a lobe the skewness cannot read).
///
/// A second run of slants near the zenith can match the skewness too (a sun within ~10° of
/// overhead, mirrored by flat facets): on the validation's glossy scene at roughness 0.45
/// the sun at 10° did, with an effective light of 36.5° (34.4° at the estimated tilt, SfS
/// 1.79σ) against 61°. It is left out: this reads the sun as low rather than overhead.
///
/// Why the least steep: shading alone cannot tell the sun's slant from the lobe's strength
/// (a lower sun and a stronger lobe skew the image alike), but what shape from shading needs
/// is the effective light, and along the slants that match the frames' skewness it has a
/// minimum, flat to first order, that sat within 1.4° of the estimate with the sun given on
/// the validation's glossy scenes at roughness 0.2 and 0.45 (67.4° against 67.0°, 62.4°
/// against 61.0°) and 2.5° below it on the glossy random sea (52.9° against 55.4°, in a
/// range where the sea's SfS error moves by 0.02σ); the slant it picks sat within 5° of
/// the true sun on the scenes (50°, 45° for 45°) and 8° on the sea (40° for 32°). Measured in
/// ARCHITECTURE.md, "Glossy water reflecting the sun".
pub fn infer_glossy_sun(
    frames: &[Frame],
    tilt_deg: f32,
    roughness: f32,
    f0: f32,
    ambient: f32,
) -> Option<GlossyEstimate> {
    // From the lowest sun up, the run of slants that show a lobe; a second run near the
    // zenith (a sun mirrored by flat facets) is not taken.
    let mut best: Option<GlossyEstimate> = None;
    for i in 0..=24 {
        let slant = 70.0 - 2.5 * i as f32;
        let lobe = estimate_glossy(frames, Light::new(slant, tilt_deg), roughness, f0, ambient)
            .ok()
            .filter(GlossyEstimate::lobe_evident);
        match lobe {
            Some(e)
                if best
                    .as_ref()
                    .is_none_or(|b| e.effective.light.slant_deg < b.effective.light.slant_deg) =>
            {
                best = Some(e);
            }
            Some(_) => {}
            None if best.is_some() => break,
            None => {}
        }
    }
    best
}

/// Noise-free linear radiance of the top view ([`GlossyModel::radiance`] per pixel), normals
/// from [`HeightField::gradients`].
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn glossy_radiance(height: &HeightField, model: &GlossyModel) -> Frame {
    let data = height
        .gradients()
        .into_iter()
        .map(|[p, q]| model.radiance(p, q))
        .collect();
    Frame {
        width: height.cols,
        height: height.rows,
        data,
    }
}

/// Render a height field as a camera would store it: [`glossy_radiance`] through
/// [`GlossyModel::expose`] (noise, transfer curve, 8-bit codes `k/255`; glints clip at 1).
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn render_glossy(height: &HeightField, model: &GlossyModel) -> Frame {
    model.expose(&glossy_radiance(height, model))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::height::render_lambertian;

    fn wave() -> HeightField {
        HeightField::from_fn(40, 30, 0.025, |x, y| {
            0.1 + 0.01 * (9.0 * x + 4.0 * y).sin() + 0.006 * (3.0 * x - 11.0 * y).cos()
        })
    }

    fn quiet(model: GlossyModel) -> GlossyModel {
        GlossyModel {
            read_noise: 0.0,
            shot_noise: 0.0,
            ..model
        }
    }

    #[test]
    fn matte_without_sky_is_lambert_plus_ambient() {
        let h = wave();
        let m = GlossyModel {
            light: Light::new(40.0, 30.0),
            sky: 0.0,
            ..GlossyModel::default()
        }
        .matte();
        let lin = glossy_radiance(&h, &m);
        let lam = render_lambertian(&h, &m.light, m.body_radiance());
        for (a, b) in lin.data.iter().zip(&lam.data) {
            assert!((a - (b + m.ambient)).abs() < 1e-5, "{a} {b}");
        }
    }

    #[test]
    fn radiance_is_positive_and_reflectance_conserves_energy() {
        // With the lobe of the sun that lights the body (gain 1), a flat surface reflects at
        // most the irradiance it receives: the radiance integrated over the hemisphere of views
        // (∫ L cos θ_v dω) is at most E cos θ_l, for every roughness and sun slant.
        let n = [0.0, 0.0, 1.0];
        for roughness in [0.05f32, 0.2, 0.45, 0.7, 1.0] {
            for slant in [0.0f32, 30.0, 60.0, 80.0] {
                let m = GlossyModel {
                    light: Light::new(slant, 0.0),
                    body_albedo: 1.0,
                    f0: 0.05,
                    glint_gain: 1.0,
                    roughness,
                    sky: 0.0,
                    ambient: 0.0,
                    irradiance: 1.0,
                    ..GlossyModel::default()
                };
                let (nt, np) = (400, 200);
                let mut flux = 0.0f64;
                for i in 0..nt {
                    let t = (i as f64 + 0.5) / nt as f64 * std::f64::consts::FRAC_PI_2;
                    for j in 0..np {
                        let ph = (j as f64 + 0.5) / np as f64 * std::f64::consts::TAU;
                        let v = [
                            (t.sin() * ph.cos()) as f32,
                            (t.sin() * ph.sin()) as f32,
                            t.cos() as f32,
                        ];
                        let (b, s, k) = m.parts(n, v);
                        assert!(b >= 0.0 && s >= 0.0 && k >= 0.0);
                        let dw = t.sin()
                            * (std::f64::consts::FRAC_PI_2 / nt as f64)
                            * (std::f64::consts::TAU / np as f64);
                        flux += f64::from(b + s) * t.cos() * dw;
                    }
                }
                let incoming = f64::from(m.light.direction()[2]);
                assert!(
                    flux <= incoming * 1.001,
                    "α {roughness} slant {slant}: {flux} > {incoming}"
                );
                assert!(flux > 0.5 * incoming, "α {roughness} slant {slant}: {flux}");
            }
        }
        // The default model is positive and at least the ambient on any normal.
        let m = GlossyModel::default();
        for k in 0..200 {
            let (p, q) = (0.02 * (k % 20) as f32 - 0.2, 0.03 * (k / 20) as f32 - 0.15);
            let r = m.radiance(p, q);
            assert!(r.is_finite() && r >= m.ambient, "{p} {q}: {r}");
        }
    }

    #[test]
    fn the_glint_peaks_where_the_normal_is_the_half_vector() {
        // A bowl whose slopes span ±0.5 in both directions.
        let h = HeightField::from_fn(101, 101, 0.01, |x, y| {
            0.5 * ((x - 0.505).powi(2) + (y - 0.505).powi(2))
        });
        let m = quiet(GlossyModel {
            roughness: 0.1,
            ..GlossyModel::default()
        });
        let g = h.gradients();
        let (k, _) = g
            .iter()
            .map(|&[p, q]| m.lobe(p, q))
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let [p, q] = g[k];
        let s = (1.0 + p * p + q * q).sqrt();
        let n = [-p / s, -q / s, 1.0 / s];
        let l = m.light.direction();
        let hv = normalised([l[0], l[1], l[2] + 1.0]);
        let angle = dot(n, hv).min(1.0).acos().to_degrees();
        assert!(angle < 2.0, "peak {angle:.2}° from the half vector");
        // And it is far brighter than the body there: a glint.
        assert!(m.lobe(p, q) > 2.0 * m.radiance(0.0, 0.0));
    }

    #[test]
    fn noise_is_seeded_and_glints_clip() {
        let h = wave();
        let m = GlossyModel {
            roughness: 0.2,
            seed: 5,
            ..GlossyModel::default()
        };
        let a = render_glossy(&h, &m);
        assert_eq!(a, render_glossy(&h, &m));
        assert_ne!(
            a,
            render_glossy(
                &h,
                &GlossyModel {
                    seed: 6,
                    ..m.clone()
                }
            )
        );
        assert!(a.data.iter().all(|v| (0.0..=1.0).contains(v)));
        for &s in &a.data {
            let code = s * 255.0;
            assert!(
                (code - code.round()).abs() < 1e-3,
                "not an 8-bit code: {code}"
            );
        }
    }

    /// A moving isotropic sea of 60 waves, slope RMS about 0.12.
    fn sea(t: f32) -> HeightField {
        HeightField::from_fn(96, 80, 1.0 / 96.0, |x, y| {
            (0..60)
                .map(|i| {
                    let i = i as f32;
                    let dir = 2.399 * i;
                    let k = 18.0 + 0.45 * i;
                    let a = 0.12 * (2.0f32 / 60.0).sqrt() / k;
                    a * (k * (x * dir.cos() + y * dir.sin()) + 1.3 * i * i + (9.81 * k).sqrt() * t)
                        .sin()
                })
                .sum::<f32>()
                + 0.1
        })
    }

    #[test]
    fn the_lobe_estimate_finds_the_effective_light_and_no_lobe_on_matte_frames() {
        let light = Light::new(30.0, 40.0);
        let model = quiet(GlossyModel {
            light,
            transfer: Transfer::Linear,
            sky: 0.0,
            ambient: 0.0,
            ..GlossyModel::default()
        });
        let frames = |m: &GlossyModel| -> Vec<Frame> {
            (0..6)
                .map(|t| glossy_radiance(&sea(0.05 * t as f32), m))
                .collect()
        };
        let truth = model.effective_shading(0.0).light.slant_deg;
        let e = estimate_glossy(&frames(&model), light, 0.45, 0.02, 0.0).unwrap();
        assert!(e.matched && e.lobe_evident(), "{e:?}");
        assert!(
            (e.model.body_radiance() - model.body_radiance()).abs() < 0.05 * model.body_radiance(),
            "{e:?}"
        );
        assert!(
            (e.effective.light.slant_deg - truth).abs() < 2.0,
            "effective slant {} against {truth}",
            e.effective.light.slant_deg
        );
        assert!((e.effective.light.tilt_deg - 40.0).abs() < 0.1);
        let matte = estimate_glossy(&frames(&model.matte()), light, 0.45, 0.02, 0.0).unwrap();
        assert!(!matte.lobe_evident(), "{matte:?}");
        assert!(
            (matte.effective.light.slant_deg - 30.0).abs() < 2.0,
            "{:?}",
            matte.effective
        );
        assert!(estimate_glossy(&[], light, 0.45, 0.02, 0.0).is_err());
        assert!(estimate_glossy(&frames(&model), light, 0.0, 0.02, 0.0).is_err());
    }

    #[test]
    fn the_effective_shading_of_a_matte_body_is_its_light() {
        let m = quiet(GlossyModel {
            light: Light::new(35.0, 50.0),
            ..GlossyModel::default()
        })
        .matte();
        let e = m.effective_shading(m.ambient);
        assert!((e.light.slant_deg - 35.0).abs() < 0.05, "{:?}", e.light);
        assert!((e.light.tilt_deg - 50.0).abs() < 0.05, "{:?}", e.light);
        assert!((e.albedo - m.body_radiance()).abs() < 1e-3, "{}", e.albedo);
        // The lobe steepens the brightening towards the sun: a larger effective slant.
        let g = GlossyModel {
            light: Light::new(35.0, 50.0),
            ..GlossyModel::default()
        }
        .effective_shading(0.06);
        assert!(g.light.slant_deg > 36.0, "{:?}", g.light);
        assert!((g.light.tilt_deg - 50.0).abs() < 0.05, "{:?}", g.light);
    }
}
