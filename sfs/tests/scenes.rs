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

/// A random few-wave scene (issue 15, item 5): the surface, the light, and which wave runs
/// near perpendicular to the light's azimuth.
#[derive(Debug, Clone)]
pub struct FewWaveScene {
    pub surface: Surface,
    pub light: Light,
    /// Index of the wave within 30° of perpendicular to the light's azimuth (always 0).
    pub perpendicular: usize,
}

/// Seeded random few-wave scene: 2–4 waves with wavenumbers 12–45 rad/unit (wavelengths
/// 0.14–0.52 of the frame width) and RMS slopes 0.03–0.1 each, random phases; wave 0 runs
/// within 30° of perpendicular to the light's azimuth, the others in random directions; light
/// slant 30–45°, random tilt.
pub fn few_wave_scene(seed: u64) -> FewWaveScene {
    use rand::{Rng, SeedableRng};
    use std::f32::consts::{FRAC_PI_2, PI, TAU};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let light = Light::new(
        rng.random_range(30.0..45.0),
        rng.random_range(-180.0..180.0),
    );
    let tilt = light.tilt_deg.to_radians();
    let n = rng.random_range(2..=4usize);
    let waves = (0..n)
        .map(|i| {
            let k = rng.random_range(12.0..45.0f32);
            let dir = if i == 0 {
                let flip = if rng.random_bool(0.5) { PI } else { 0.0 };
                tilt + FRAC_PI_2 + flip + rng.random_range(-30f32..30.0).to_radians()
            } else {
                rng.random_range(0.0..TAU)
            };
            let slope = rng.random_range(0.03..0.1f32);
            Wave {
                // A sine of amplitude a has RMS slope a·k/√2.
                amp: slope * std::f32::consts::SQRT_2 / k,
                kx: k * dir.cos(),
                ky: k * dir.sin(),
                phase: rng.random_range(0.0..TAU),
            }
        })
        .collect();
    FewWaveScene {
        surface: Surface {
            waves,
            bumps: vec![],
        },
        light,
        perpendicular: 0,
    }
}

/// Least-squares projection of `field − mean` onto each wave's `sin`/`cos` pair jointly
/// (pixel centres as in [`Surface::height_field`]); returns the RMS of each wave's fitted part
/// and the RMS of what no wave explains.
pub fn wave_projection(field: &HeightField, surface: &Surface, width: f32) -> (Vec<f32>, f32) {
    let nw = surface.waves.len();
    let nb = 2 * nw;
    let dx = width / field.cols as f32;
    let mean = field.mean() as f64;
    let basis = |x: f32, y: f32, out: &mut [f64]| {
        for (j, w) in surface.waves.iter().enumerate() {
            let a = w.kx * x + w.ky * y;
            out[2 * j] = f64::from(a.sin());
            out[2 * j + 1] = f64::from(a.cos());
        }
    };
    let mut ata = vec![0.0f64; nb * nb];
    let mut atb = vec![0.0f64; nb];
    let mut phi = vec![0.0f64; nb];
    for r in 0..field.rows {
        for c in 0..field.cols {
            let (x, y) = sfs::pixel_centre(c, r, field.rows, dx);
            basis(x, y, &mut phi);
            let v = f64::from(field.data[r * field.cols + c]) - mean;
            for i in 0..nb {
                atb[i] += phi[i] * v;
                for j in 0..nb {
                    ata[i * nb + j] += phi[i] * phi[j];
                }
            }
        }
    }
    let coef = solve_small(ata, atb, nb);
    let mut part = vec![0.0f64; nw];
    let mut rest = 0.0f64;
    let n = field.data.len() as f64;
    for r in 0..field.rows {
        for c in 0..field.cols {
            let (x, y) = sfs::pixel_centre(c, r, field.rows, dx);
            basis(x, y, &mut phi);
            let mut fit = 0.0;
            for j in 0..nw {
                let v = coef[2 * j] * phi[2 * j] + coef[2 * j + 1] * phi[2 * j + 1];
                part[j] += v * v;
                fit += v;
            }
            let v = f64::from(field.data[r * field.cols + c]) - mean;
            rest += (v - fit).powi(2);
        }
    }
    (
        part.iter().map(|p| (p / n).sqrt() as f32).collect(),
        (rest / n).sqrt() as f32,
    )
}

/// The small dense normal equations of the projection, by faer's LU with partial pivoting.
fn solve_small(a: Vec<f64>, b: Vec<f64>, n: usize) -> Vec<f64> {
    use faer::linalg::solvers::Solve;
    let m = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i * n + j]);
    let rhs = faer::Mat::<f64>::from_fn(n, 1, |i, _| b[i]);
    let x = m.partial_piv_lu().solve(&rhs);
    (0..n).map(|i| x[(i, 0)]).collect()
}

/// Issue 36's few long waves at time `t` (s) over water `depth` deep: three travelling waves of
/// 0.35, 0.2 and 0.13 m (6, 4 and 3 mm, slopes about 0.1 each) in three directions, each at
/// its linear dispersion relation's speed.
pub fn few_long_waves(t: f32, depth: f32) -> Surface {
    let waves = [
        (0.35f32, 0.006f32, 0.3f32),
        (0.2, 0.004, 1.9),
        (0.13, 0.003, 3.6),
    ];
    Surface {
        waves: waves
            .iter()
            .map(|&(lambda, amp, dir)| {
                let k = std::f32::consts::TAU / lambda;
                let omega = (9.81 * k * (k * depth).tanh()).sqrt();
                Wave {
                    amp,
                    kx: k * dir.cos(),
                    ky: k * dir.sin(),
                    phase: dir - omega * t,
                }
            })
            .collect(),
        bumps: vec![],
    }
}

/// RMS of `a − b` with both means removed, over `std`.
pub fn level_removed_error(a: &HeightField, b: &HeightField, std: f64) -> f64 {
    let (ma, mb) = (a.mean() as f64, b.mean() as f64);
    let e: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(&x, &y)| ((x as f64 - ma) - (y as f64 - mb)).powi(2))
        .sum();
    (e / a.data.len() as f64).sqrt() / std
}

/// The standard deviation of a sequence's heights about each frame's mean.
pub fn sequence_std(fields: &[HeightField]) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for f in fields {
        let m = f.mean() as f64;
        sum += f.data.iter().map(|&z| (z as f64 - m).powi(2)).sum::<f64>();
        n += f.data.len();
    }
    (sum / n.max(1) as f64).sqrt()
}
