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

/// Oren–Nayar diffuse factor (without ρ) for unit normal `n`, light `l` and the vertical view.
fn oren_nayar(n: [f32; 3], l: [f32; 3], sigma: f32) -> f32 {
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
    let cos_r = n[2].clamp(-1.0, 1.0);
    let (ti, tr) = (cos_i.min(1.0).acos(), cos_r.acos());
    let (alpha, beta) = (ti.max(tr), ti.min(tr));
    // Azimuths of light and view in the tangent plane.
    let lt = [
        l[0] - n[0] * cos_i,
        l[1] - n[1] * cos_i,
        l[2] - n[2] * cos_i,
    ];
    let vt = [-n[0] * cos_r, -n[1] * cos_r, 1.0 - n[2] * cos_r];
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
    let l = camera.light.direction();
    let half = {
        let h = [l[0], l[1], l[2] + 1.0];
        let n = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
        [h[0] / n, h[1] / n, h[2] / n]
    };
    let data = height
        .gradients()
        .into_iter()
        .map(|[p, q]| {
            let s = (1.0 + p * p + q * q).sqrt();
            let n = [-p / s, -q / s, 1.0 / s];
            let mut radiance = camera.ambient + camera.albedo * oren_nayar(n, l, camera.roughness);
            if camera.specular > 0.0 {
                let nh = (n[0] * half[0] + n[1] * half[1] + n[2] * half[2]).max(0.0);
                radiance += camera.specular * nh.powf(camera.shininess);
            }
            radiance
        })
        .collect();
    Frame {
        width: height.cols,
        height: height.rows,
        data,
    }
}

/// Render a height field as a camera would store it (module docs): the returned values are the
/// 8-bit codes `k/255` of the noisy radiance through `camera.transfer`.
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn render_camera(height: &HeightField, camera: &CameraModel) -> Frame {
    let mut frame = camera_radiance(height, camera);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(camera.seed);
    let noisy = camera.read_noise > 0.0 || camera.shot_noise > 0.0;
    for v in &mut frame.data {
        let mut radiance = *v;
        if noisy {
            let sd = (camera.read_noise.powi(2) + camera.shot_noise * radiance.max(0.0)).sqrt();
            let z: f32 = StandardNormal.sample(&mut rng);
            radiance += sd * z;
        }
        let code = (camera.transfer.encode(radiance.clamp(0.0, 1.0)) * 255.0).round();
        *v = code / 255.0;
    }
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
        assert!((oren_nayar(n, l, 0.0) - l[2]).abs() < 1e-6);
        let rough = oren_nayar(n, l, 0.3);
        assert!(rough < l[2] && rough > 0.8 * l[2], "{rough}");
        assert_eq!(oren_nayar(n, [1.0, 0.0, -0.1], 0.3), 0.0);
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
