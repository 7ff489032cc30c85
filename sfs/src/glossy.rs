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

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::frame::Frame;
use crate::height::{HeightField, Light};
use crate::transfer::Transfer;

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
    /// relative to the body than a body of albedo 0.8 implies; at the default roughness the
    /// lobe's peak then lifts the facets facing the half vector to about white (some clip),
    /// and at roughness 0.2 a glitter patch clips.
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
            f0: 0.02,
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
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let noisy = self.read_noise > 0.0 || self.shot_noise > 0.0;
        for v in &mut frame.data {
            let mut r = *v;
            if noisy {
                let sd = (self.read_noise.powi(2) + self.shot_noise * r.max(0.0)).sqrt();
                let z: f32 = StandardNormal.sample(&mut rng);
                r += sd * z;
            }
            *v = (self.transfer.encode(r.clamp(0.0, 1.0)) * 255.0).round() / 255.0;
        }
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
        let sol = solve_small(&mut a, &mut b, m)?;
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

/// Solve the dense `n × n` system `a x = b` (row-major, overwritten) by Gaussian elimination
/// with partial pivoting; `None` when it is singular.
fn solve_small(a: &mut [f64], b: &mut [f64], n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() < 1e-12 * (1.0 + a[col * n + col].abs()) {
            return None;
        }
        for k in 0..n {
            a.swap(piv * n + k, col * n + k);
        }
        b.swap(piv, col);
        for row in col + 1..n {
            let f = a[row * n + col] / a[col * n + col];
            for k in col..n {
                a[row * n + k] -= f * a[col * n + k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row * n + k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row * n + row];
    }
    Some(x)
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
