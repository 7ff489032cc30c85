//! A camera-like renderer: synthetic frames written the way a camera writes them.
//!
//! [`render_lambertian`](crate::render_lambertian) writes exact linear Lambertian intensities,
//! which no camera produces. [`render_camera`] renders an orthographic top view with
//! - linear radiance `L = a + ρ · D(n, l) + k_s · (n·h)^m`: an ambient (sky) term `a`, an
//!   Oren–Nayar diffuse term `D` with roughness σ (σ = 0 is Lambert, `D = max(0, n·l)`), and
//!   an optional weak Blinn–Phong sheen (`h` the half vector of the light and the vertical
//!   view);
//! - seeded sensor noise, Gaussian with variance `σ_read² + k_shot · L` (read and shot noise),
//!   added to the linear radiance;
//! - then the transfer curve (sRGB by default) and 8-bit quantisation.
//!
//! The returned [`Frame`] holds the stored values `k/255`; written with
//! [`save_png_encoded`](crate::frame::save_png_encoded) (no colour chunk, as many cameras do) and
//! read back by [`load_frames`](crate::load_frames), they decode to the noisy linear radiance
//! within the quantisation step. [`camera_radiance`] gives the noise-free radiance.
//!
//! The renderer keeps the top view's exact sign ambiguity: `(z, l)` and `(−z, l with l_x, l_y
//! negated)` give identical frames, specular term included.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::frame::Frame;
use crate::height::{HeightField, Light};
use crate::transfer::Transfer;

/// How [`render_camera`] images a surface. Radiances are linear, in units of the brightest
/// value the sensor stores (1.0 = white).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// The distant light (the sun). Default: slant 33°, tilt 20°.
    pub light: Light,
    /// Diffuse reflectance ρ times the irradiance (the radiance of a flat Lambertian surface lit
    /// from overhead). Default 0.45.
    pub albedo: f32,
    /// Ambient (sky) radiance `a`, added everywhere. Default 0.06.
    pub ambient: f32,
    /// Oren–Nayar roughness σ in radians (0 = Lambert). Default 0.1.
    pub roughness: f32,
    /// Weight `k_s` of the Blinn–Phong sheen (0 = none). Default 0.02.
    pub specular: f32,
    /// Blinn–Phong exponent `m` of the sheen. Default 60.
    pub shininess: f32,
    /// Standard deviation of the read noise (linear units). Default 0.002.
    pub read_noise: f32,
    /// Shot-noise gain `k_shot`: the noise variance grows by `k_shot · L`. Default 2e-5.
    pub shot_noise: f32,
    /// Curve the sensor values are stored with. Default sRGB.
    pub transfer: Transfer,
    /// Seed of the noise (use a different one per frame). Default 0.
    pub seed: u64,
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            light: Light::new(33.0, 20.0),
            albedo: 0.45,
            ambient: 0.06,
            roughness: 0.1,
            specular: 0.02,
            shininess: 60.0,
            read_noise: 0.002,
            shot_noise: 2e-5,
            transfer: Transfer::Srgb,
            seed: 0,
        }
    }
}

impl CameraModel {
    /// The model without noise, sheen or roughness: `L = a + ρ max(0, n·l)` exactly, still
    /// stored through the transfer curve and quantised.
    pub fn lambert_with_ambient(light: Light, albedo: f32, ambient: f32) -> Self {
        Self {
            light,
            albedo,
            ambient,
            roughness: 0.0,
            specular: 0.0,
            read_noise: 0.0,
            shot_noise: 0.0,
            ..Self::default()
        }
    }
}

/// Oren–Nayar diffuse factor (without ρ) for unit normal `n`, light `l` and unit view `v`.
fn oren_nayar(n: [f32; 3], l: [f32; 3], v: [f32; 3], sigma: f32) -> f32 {
    let cos_i = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
    if cos_i <= 0.0 {
        return 0.0;
    }
    if sigma <= 0.0 {
        return cos_i;
    }
    let s2 = sigma * sigma;
    let a = 1.0 - 0.5 * s2 / (s2 + 0.33);
    let b = 0.45 * s2 / (s2 + 0.09);
    let cos_r = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).clamp(-1.0, 1.0);
    let (ti, tr) = (cos_i.min(1.0).acos(), cos_r.acos());
    let (alpha, beta) = (ti.max(tr), ti.min(tr));
    // Azimuths of light and view in the tangent plane.
    let lt = [
        l[0] - n[0] * cos_i,
        l[1] - n[1] * cos_i,
        l[2] - n[2] * cos_i,
    ];
    let vt = [
        v[0] - n[0] * cos_r,
        v[1] - n[1] * cos_r,
        v[2] - n[2] * cos_r,
    ];
    let nl = (lt[0] * lt[0] + lt[1] * lt[1] + lt[2] * lt[2]).sqrt();
    let nv = (vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2]).sqrt();
    let cos_phi = if nl > 1e-6 && nv > 1e-6 {
        (lt[0] * vt[0] + lt[1] * vt[1] + lt[2] * vt[2]) / (nl * nv)
    } else {
        0.0
    };
    cos_i * (a + b * cos_phi.max(0.0) * alpha.sin() * beta.tan())
}

/// Noise-free linear radiance of the top view (the model in the module docs), normals from
/// central differences as in [`render_lambertian`](crate::render_lambertian).
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn camera_radiance(height: &HeightField, camera: &CameraModel) -> Frame {
    let data = height
        .gradients()
        .into_iter()
        .map(|g| camera.radiance(g, [0.0, 0.0, 1.0]))
        .collect();
    Frame {
        width: height.cols,
        height: height.rows,
        data,
    }
}

impl CameraModel {
    /// Noise-free linear radiance of a surface element with gradient `[∂z/∂x, ∂z/∂y]` seen
    /// from the unit direction `view` (towards the camera).
    pub fn radiance(&self, gradient: [f32; 2], view: [f32; 3]) -> f32 {
        let l = self.light.direction();
        let [p, q] = gradient;
        let s = (1.0 + p * p + q * q).sqrt();
        let n = [-p / s, -q / s, 1.0 / s];
        let mut radiance = self.ambient + self.albedo * oren_nayar(n, l, view, self.roughness);
        if self.specular > 0.0 {
            let h = [l[0] + view[0], l[1] + view[1], l[2] + view[2]];
            let hn = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt().max(1e-12);
            let nh = ((n[0] * h[0] + n[1] * h[1] + n[2] * h[2]) / hn).max(0.0);
            radiance += self.specular * nh.powf(self.shininess);
        }
        radiance
    }

    /// Noise, the transfer curve and 8-bit quantisation applied to linear radiances, in place
    /// (what the sensor stores; see [`render_camera`]).
    pub fn store(&self, frame: &mut Frame) {
        sensor_store(
            &mut frame.data,
            (self.read_noise, self.shot_noise),
            self.transfer,
            self.seed,
        );
    }
}

/// The sensor of the camera-like renderers: Gaussian noise of variance `σ_read² + k_shot · L`
/// (`noise = (σ_read, k_shot)`, seeded) added to each linear radiance `L`, then `transfer`
/// and 8-bit quantisation; the values become the codes `k/255`.
pub(crate) fn sensor_store(data: &mut [f32], noise: (f32, f32), transfer: Transfer, seed: u64) {
    let (read_noise, shot_noise) = noise;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noisy = read_noise > 0.0 || shot_noise > 0.0;
    for v in data {
        let mut radiance = *v;
        if noisy {
            let sd = (read_noise.powi(2) + shot_noise * radiance.max(0.0)).sqrt();
            let z: f32 = StandardNormal.sample(&mut rng);
            radiance += sd * z;
        }
        let code = (transfer.encode(radiance.clamp(0.0, 1.0)) * 255.0).round();
        *v = code / 255.0;
    }
}

/// Render a water surface as an oblique perspective camera stores it: each pixel's rays (3×3
/// per pixel, averaged, as a sensor integrates its footprint) meet the surface `surface`
/// (heights over the ground rectangle whose lower-left corner is `origin`, m), seen from the
/// camera of `homography` (its position must be known); the water plane of the homography is
/// at height `level`. The shading is [`CameraModel::radiance`] with the true view direction;
/// rays that miss the surface's rectangle see it clamped at its edge.
///
/// # Panics
/// When the homography's camera position is unknown.
pub fn render_camera_oblique(
    surface: &HeightField,
    origin: [f64; 2],
    level: f32,
    homography: &crate::geometry::Homography,
    image_size: (usize, usize),
    camera: &CameraModel,
) -> Frame {
    use rayon::prelude::*;
    let cam = homography
        .camera
        .expect("render_camera_oblique needs the camera position");
    let (cols, rows, dx) = (surface.cols, surface.rows, f64::from(surface.dx));
    let grads = surface.gradients();
    // Bilinear sample of the heights and gradients at ground (x, y).
    let sample = |x: f64, y: f64| -> (f32, [f32; 2]) {
        let fc = ((x - origin[0]) / dx - 0.5).clamp(0.0, (cols - 1) as f64);
        let fr = (rows as f64 - (y - origin[1]) / dx - 0.5).clamp(0.0, (rows - 1) as f64);
        let (c0, r0) = (fc.floor() as usize, fr.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(cols - 1), (r0 + 1).min(rows - 1));
        let (ax, ay) = ((fc - c0 as f64) as f32, (fr - r0 as f64) as f32);
        let w = [
            (1.0 - ax) * (1.0 - ay),
            ax * (1.0 - ay),
            (1.0 - ax) * ay,
            ax * ay,
        ];
        let idx = [
            r0 * cols + c0,
            r0 * cols + c1,
            r1 * cols + c0,
            r1 * cols + c1,
        ];
        let mut z = 0.0;
        let mut g = [0.0f32; 2];
        for (wk, &i) in w.iter().zip(&idx) {
            z += wk * surface.data[i];
            g[0] += wk * grads[i][0];
            g[1] += wk * grads[i][1];
        }
        (z, g)
    };
    let (iw, ih) = image_size;
    const SUB: usize = 3;
    let data = (0..iw * ih)
        .into_par_iter()
        .map(|k| {
            let (c, r) = (k % iw, k / iw);
            let mut sum = 0.0;
            let mut n = 0;
            for a in 0..SUB {
                for b in 0..SUB {
                    let px = [
                        c as f64 + (b as f64 + 0.5) / SUB as f64,
                        r as f64 + (a as f64 + 0.5) / SUB as f64,
                    ];
                    let Some(q) = homography.ground(px) else {
                        continue;
                    };
                    // The point of the ray at height η above the plane lies at
                    // q + η (C − q)/C_z; find η = z(that point) − level.
                    let mut eta = 0.0f64;
                    let mut at = q;
                    let mut g = [0.0f32; 2];
                    for _ in 0..12 {
                        at = [
                            q[0] + eta * (cam[0] - q[0]) / cam[2],
                            q[1] + eta * (cam[1] - q[1]) / cam[2],
                        ];
                        let (z, gz) = sample(at[0], at[1]);
                        eta = f64::from(z - level);
                        g = gz;
                    }
                    let view = [cam[0] - at[0], cam[1] - at[1], cam[2] - eta];
                    let norm = (view[0] * view[0] + view[1] * view[1] + view[2] * view[2]).sqrt();
                    let v = [
                        (view[0] / norm) as f32,
                        (view[1] / norm) as f32,
                        (view[2] / norm) as f32,
                    ];
                    sum += camera.radiance(g, v);
                    n += 1;
                }
            }
            if n == 0 {
                camera.ambient
            } else {
                sum / n as f32
            }
        })
        .collect();
    let mut frame = Frame {
        width: iw,
        height: ih,
        data,
    };
    camera.store(&mut frame);
    frame
}

/// Render a height field as a camera would store it (module docs): the returned values are the
/// 8-bit codes `k/255` of the noisy radiance through `camera.transfer`.
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn render_camera(height: &HeightField, camera: &CameraModel) -> Frame {
    let mut frame = camera_radiance(height, camera);
    camera.store(&mut frame);
    frame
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

    #[test]
    fn zero_roughness_is_lambert_plus_ambient() {
        let h = wave();
        let light = Light::new(40.0, 30.0);
        let cam = CameraModel::lambert_with_ambient(light, 0.5, 0.07);
        let lin = camera_radiance(&h, &cam);
        let lam = render_lambertian(&h, &light, 0.5);
        for (a, b) in lin.data.iter().zip(&lam.data) {
            assert!((a - (b + 0.07)).abs() < 1e-6, "{a} {b}");
        }
    }

    #[test]
    fn oren_nayar_is_darker_than_lambert_and_equals_it_at_zero_roughness() {
        let l = Light::new(33.0, 0.0).direction();
        let n = [0.0, 0.0, 1.0];
        assert!((oren_nayar(n, l, n, 0.0) - l[2]).abs() < 1e-6);
        let rough = oren_nayar(n, l, n, 0.3);
        assert!(rough < l[2] && rough > 0.8 * l[2], "{rough}");
        assert_eq!(oren_nayar(n, [1.0, 0.0, -0.1], n, 0.3), 0.0);
    }

    #[test]
    fn decoded_frames_are_the_radiance_within_quantisation() {
        let h = wave();
        let cam = CameraModel {
            read_noise: 0.0,
            shot_noise: 0.0,
            ..CameraModel::default()
        };
        let stored = render_camera(&h, &cam);
        let lin = camera_radiance(&h, &cam);
        for (&s, &l) in stored.data.iter().zip(&lin.data) {
            let code = s * 255.0;
            assert!(
                (code - code.round()).abs() < 1e-3,
                "not an 8-bit code: {code}"
            );
            // Half a code step in the encoded domain, mapped through the decode slope.
            let step = Transfer::Srgb.decode(s + 0.5 / 255.0) - Transfer::Srgb.decode(s);
            assert!(
                (Transfer::Srgb.decode(s) - l).abs() <= step + 1e-6,
                "{s} {l}"
            );
        }
    }

    #[test]
    fn noise_is_seeded_and_has_the_model_spread() {
        let h = HeightField::from_fn(64, 64, 0.01, |_, _| 0.1);
        let cam = CameraModel {
            specular: 0.0,
            read_noise: 0.01,
            shot_noise: 0.0,
            transfer: Transfer::Linear,
            seed: 3,
            ..CameraModel::default()
        };
        let a = render_camera(&h, &cam);
        assert_eq!(a, render_camera(&h, &cam));
        let b = render_camera(
            &h,
            &CameraModel {
                seed: 4,
                ..cam.clone()
            },
        );
        assert_ne!(a, b);
        let m = a.mean();
        let sd = (a.data.iter().map(|v| (v - m).powi(2)).sum::<f32>() / a.data.len() as f32).sqrt();
        assert!((sd - 0.01).abs() < 0.0015, "noise std {sd}");
    }

    #[test]
    fn mirrored_light_and_negated_surface_give_the_same_frame() {
        let h = wave();
        let mut neg = h.clone();
        neg.data.iter_mut().for_each(|z| *z = 0.2 - *z);
        let cam = CameraModel {
            specular: 0.2,
            shininess: 20.0,
            roughness: 0.3,
            ..CameraModel::default()
        };
        let mirrored = CameraModel {
            light: Light::new(cam.light.slant_deg, cam.light.tilt_deg + 180.0),
            ..cam.clone()
        };
        let (a, b) = (camera_radiance(&h, &cam), camera_radiance(&neg, &mirrored));
        for (x, y) in a.data.iter().zip(&b.data) {
            assert!((x - y).abs() < 1e-5, "{x} {y}");
        }
    }
}
