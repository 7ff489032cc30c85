//! Synthetic water surfaces shared by the scenario tests and the `evaluate` example.
#![allow(dead_code)]

use sfs::{Frame, HeightField, Light, lambertian};

/// One wave component: amplitude, wave vector (rad per domain unit), phase.
#[derive(Debug, Clone, Copy)]
pub struct Wave {
    pub amp: f32,
    pub kx: f32,
    pub ky: f32,
    pub phase: f32,
}

/// A Gaussian bump: amplitude, centre, radius (σ).
#[derive(Debug, Clone, Copy)]
pub struct Bump {
    pub amp: f32,
    pub x: f32,
    pub y: f32,
    pub sigma: f32,
}

/// An analytic surface: `depth + Σ waves + Σ bumps` (mean then set to `depth`).
#[derive(Debug, Clone, Default)]
pub struct Surface {
    pub waves: Vec<Wave>,
    pub bumps: Vec<Bump>,
}

impl Surface {
    pub fn z(&self, x: f32, y: f32) -> f32 {
        let mut z = 0.0;
        for w in &self.waves {
            z += w.amp * (w.kx * x + w.ky * y + w.phase).sin();
        }
        for b in &self.bumps {
            let r2 = (x - b.x).powi(2) + (y - b.y).powi(2);
            z += b.amp * (-r2 / (2.0 * b.sigma * b.sigma)).exp();
        }
        z
    }

    /// Analytic gradient.
    pub fn grad(&self, x: f32, y: f32) -> [f32; 2] {
        let (mut p, mut q) = (0.0, 0.0);
        for w in &self.waves {
            let c = w.amp * (w.kx * x + w.ky * y + w.phase).cos();
            p += c * w.kx;
            q += c * w.ky;
        }
        for b in &self.bumps {
            let r2 = (x - b.x).powi(2) + (y - b.y).powi(2);
            let e = b.amp * (-r2 / (2.0 * b.sigma * b.sigma)).exp();
            p -= e * (x - b.x) / (b.sigma * b.sigma);
            q -= e * (y - b.y) / (b.sigma * b.sigma);
        }
        [p, q]
    }

    /// Height field with mean exactly `depth`.
    pub fn height_field(&self, cols: usize, rows: usize, width: f32, depth: f32) -> HeightField {
        let dx = width / cols as f32;
        let mut h = HeightField::from_fn(cols, rows, dx, |x, y| self.z(x, y));
        let m = h.mean();
        h.data.iter_mut().for_each(|v| *v += depth - m);
        h
    }

    /// Render with analytic normals (not the solver's finite differences: no inverse crime).
    pub fn render(
        &self,
        cols: usize,
        rows: usize,
        width: f32,
        light: &Light,
        albedo: f32,
    ) -> Frame {
        let dx = width / cols as f32;
        let l = light.direction();
        Frame::from_fn(cols, rows, |c, r| {
            let (x, y) = sfs::pixel_centre(c, r, rows, dx);
            let [p, q] = self.grad(x, y);
            (albedo * lambertian(p, q, l)).clamp(0.0, 1.0)
        })
    }
}

/// Sum of sine waves travelling in several directions, RMS slope about 0.1–0.15.
pub fn waves_scene() -> Surface {
    Surface {
        waves: vec![
            Wave {
                amp: 0.0040,
                kx: 22.0,
                ky: 6.0,
                phase: 0.3,
            },
            Wave {
                amp: 0.0030,
                kx: -9.0,
                ky: 25.0,
                phase: 1.1,
            },
            Wave {
                amp: 0.0025,
                kx: 31.0,
                ky: -14.0,
                phase: 2.0,
            },
            Wave {
                amp: 0.0020,
                kx: 12.0,
                ky: 35.0,
                phase: 4.0,
            },
            Wave {
                amp: 0.0015,
                kx: -40.0,
                ky: -20.0,
                phase: 0.7,
            },
        ],
        bumps: vec![],
    }
}

/// Gaussian bumps and a swell.
pub fn bumps_scene() -> Surface {
    Surface {
        waves: vec![Wave {
            amp: 0.003,
            kx: 14.0,
            ky: 8.0,
            phase: 0.5,
        }],
        bumps: vec![
            Bump {
                amp: 0.008,
                x: 0.3,
                y: 0.45,
                sigma: 0.07,
            },
            Bump {
                amp: 0.006,
                x: 0.7,
                y: 0.25,
                sigma: 0.05,
            },
            Bump {
                amp: -0.005,
                x: 0.65,
                y: 0.6,
                sigma: 0.06,
            },
        ],
    }
}

/// Relative RMSE: rms(z − z_gt) / std(z_gt) (both fields have the same mean by construction).
pub fn relative_rmse(rec: &HeightField, gt: &HeightField) -> f32 {
    let gm = gt.mean() as f64;
    let (mut e, mut v) = (0.0f64, 0.0f64);
    for (&a, &b) in rec.data.iter().zip(&gt.data) {
        e += (a as f64 - b as f64).powi(2);
        v += (b as f64 - gm).powi(2);
    }
    (e / v).sqrt() as f32
}

/// A smooth multiplicative illumination field: a diagonal ramp of ±`amount` with a soft spot.
pub fn illumination_ramp(frame: &Frame, amount: f32) -> Frame {
    let (w, h) = (frame.width as f32, frame.height as f32);
    Frame::from_fn(frame.width, frame.height, |c, r| {
        let u = (c as f32 / (w - 1.0)) * 0.7 + (r as f32 / (h - 1.0)) * 0.3;
        let f = 1.0 + amount * (2.0 * u - 1.0);
        (frame.get(c, r) * f).clamp(0.0, 1.0)
    })
}

/// An isotropic random sea: `n` waves with uniformly random directions, wavenumbers 15–45
/// rad/unit and phases, equal slope amplitudes with total RMS slope `slope_rms`.
pub fn random_sea(seed: u64, n: usize, slope_rms: f32) -> Surface {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let per_wave = slope_rms * (2.0 / n as f32).sqrt();
    let waves = (0..n)
        .map(|_| {
            let k = rng.random_range(15.0..45.0f32);
            let dir = rng.random_range(0.0..std::f32::consts::TAU);
            Wave {
                amp: per_wave / k,
                kx: k * dir.cos(),
                ky: k * dir.sin(),
                phase: rng.random_range(0.0..std::f32::consts::TAU),
            }
        })
        .collect();
    Surface {
        waves,
        bumps: vec![],
    }
}

/// A directional random sea with dispersion: `n` waves, wavenumbers uniform in `k_range`
/// (rad/unit), directions `mean_dir ± spread` (radians; a wave and its opposite both count),
/// random phases, equal slope amplitudes with total RMS slope `slope_rms`, frequencies from the
/// finite-depth relation `ω² = g k tanh(k H)`.
#[derive(Debug, Clone)]
pub struct DirectionalSea {
    pub waves: Vec<(Wave, f32)>,
    /// Stokes-like crest sharpening β: `z + β (z² − σ²)/σ` (skewness ≈ 6β).
    pub stokes: f32,
}

impl DirectionalSea {
    pub fn new(
        seed: u64,
        n: usize,
        k_range: (f32, f32),
        mean_dir: f32,
        spread: f32,
        slope_rms: f32,
    ) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let per_wave = slope_rms * (2.0 / n as f32).sqrt();
        let waves = (0..n)
            .map(|_| {
                let k = rng.random_range(k_range.0..k_range.1);
                let dir = mean_dir + rng.random_range(-spread..=spread);
                let omega = (9.81 * k * (k * 0.1f32).tanh()).sqrt();
                (
                    Wave {
                        amp: per_wave / k,
                        kx: k * dir.cos(),
                        ky: k * dir.sin(),
                        phase: rng.random_range(0.0..std::f32::consts::TAU),
                    },
                    omega,
                )
            })
            .collect();
        Self { waves, stokes: 0.0 }
    }

    /// Heights at time `t` (s) on a `cols × rows` grid of width `width`, mean `depth`.
    pub fn heights(&self, t: f32, cols: usize, rows: usize, width: f32, depth: f32) -> HeightField {
        let dx = width / cols as f32;
        let mut h = HeightField::from_fn(cols, rows, dx, |x, y| {
            self.waves
                .iter()
                .map(|(w, om)| w.amp * (w.kx * x + w.ky * y + w.phase - om * t).sin())
                .sum()
        });
        if self.stokes != 0.0 {
            let m = h.mean();
            let var = h.data.iter().map(|v| (v - m).powi(2)).sum::<f32>() / h.data.len() as f32;
            let sd = var.sqrt();
            h.data
                .iter_mut()
                .for_each(|v| *v += self.stokes * ((*v - m).powi(2) - var) / sd);
        }
        let m = h.mean();
        h.data.iter_mut().for_each(|v| *v += depth - m);
        h
    }
}

/// Standard deviation of a height field.
pub fn height_std(h: &HeightField) -> f32 {
    let m = h.mean();
    (h.data.iter().map(|v| (v - m).powi(2)).sum::<f32>() / h.data.len() as f32).sqrt()
}
