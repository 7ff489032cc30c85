//! Synthetic water with known heights: travelling waves and drifting mounds
//! ([`WaveScene`]), and the small top-view video `fluidrec demo` reconstructs
//! ([`SyntheticVideo`]). The demo and `xtask validate` build their scenes from these, so the
//! truth they measure against is one generator.
//!
//! ```
//! use sfs::synthetic::SyntheticVideo;
//!
//! let video = SyntheticVideo { cols: 32, rows: 24, frames: 2, ..SyntheticVideo::default() };
//! let (heights, frame) = (video.heights(1), video.frame(1));
//! assert_eq!((frame.width, frame.height), (32, 24));
//! assert!((heights.mean() - video.depth).abs() < video.amplitude);
//! ```

use crate::{Frame, HeightField, Light, render_lambertian};

/// One travelling wave: phase `θ = kx·x + ky·y − ω·t + phase` and height
/// `A·(cos θ + s·½·|k|·A·cos 2θ)`, a sine for `s = 0` and a second-order Stokes wave (sharp
/// crests, flat troughs: positively skewed heights, as on real water) for `s = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TravellingWave {
    /// Amplitude `A` (m).
    pub amplitude: f32,
    /// Wave vector `(kx, ky)` (rad/m).
    pub wavenumber: [f32; 2],
    /// Angular frequency `ω` (rad/s); the crests move along the wave vector at `ω/|k|`.
    pub omega: f32,
    /// Phase at the origin at `t = 0` (rad).
    pub phase: f32,
    /// Weight `s` of the second-order Stokes term (0: a pure sine).
    pub stokes: f32,
}

/// A Gaussian mound `A·exp(−r²/(2σ²))` whose centre moves at a constant velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftingMound {
    /// Peak height `A` (m).
    pub amplitude: f32,
    /// Width `σ` (m).
    pub sigma: f32,
    /// Centre at `t = 0` (m).
    pub start: [f32; 2],
    /// Velocity of the centre (m/s).
    pub velocity: [f32; 2],
}

/// A surface made of travelling waves and drifting mounds over a still level.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WaveScene {
    /// Still-water level the relief is added to (m).
    pub level: f32,
    /// The travelling waves.
    pub waves: Vec<TravellingWave>,
    /// The mounds.
    pub mounds: Vec<DriftingMound>,
}

impl WaveScene {
    /// The validation's analytic surface over a `width × height_extent` frame (`cargo xtask
    /// validate`, its glossy and oblique scenes): a 12 mm sine of wavelength 0.32 m travelling
    /// along +x at 0.16 m/s, a 6 mm sine of wavelength 0.21 m travelling at 60° to it at
    /// 0.12 m/s, and a 15 mm Gaussian mound (σ = 5 cm) drifting at (0.10, 0.05) m/s from
    /// `(0.3 width, 0.4 height_extent)`.
    pub fn validation(width: f32, height_extent: f32) -> Self {
        let tau = std::f32::consts::TAU;
        let (k1, k2) = (tau / 0.32, tau / 0.21);
        let dir2 = 60f32.to_radians();
        // Sines as cosines a quarter period later: `A·sin(θ) = A·cos(θ − π/2)`.
        let quarter = std::f32::consts::FRAC_PI_2;
        Self {
            level: 0.0,
            waves: vec![
                TravellingWave {
                    amplitude: 0.012,
                    wavenumber: [k1, 0.0],
                    omega: k1 * 0.16,
                    phase: 0.4 - quarter,
                    stokes: 0.0,
                },
                TravellingWave {
                    amplitude: 0.006,
                    wavenumber: [k2 * dir2.cos(), k2 * dir2.sin()],
                    omega: k2 * 0.12,
                    phase: 1.3 - quarter,
                    stokes: 0.0,
                },
            ],
            mounds: vec![DriftingMound {
                amplitude: 0.015,
                sigma: 0.05,
                start: [0.3 * width, 0.4 * height_extent],
                velocity: [0.10, 0.05],
            }],
        }
    }

    /// The height at `(x, y)` (m, as [`HeightField::from_fn`] gives them) and time `t` (s), and
    /// its exact gradient `(∂z/∂x, ∂z/∂y)` (renderers use it to avoid the solver's own finite
    /// differences).
    pub fn height_and_gradient(&self, x: f32, y: f32, t: f32) -> (f32, [f32; 2]) {
        let (mut z, mut p, mut q) = (self.level, 0.0, 0.0);
        for w in &self.waves {
            let [kx, ky] = w.wavenumber;
            let theta = kx * x + ky * y - w.omega * t + w.phase;
            let stokes = 0.5 * w.stokes * kx.hypot(ky) * w.amplitude;
            z += w.amplitude * (theta.cos() + stokes * (2.0 * theta).cos());
            let dz = -w.amplitude * (theta.sin() + 2.0 * stokes * (2.0 * theta).sin());
            p += dz * kx;
            q += dz * ky;
        }
        for m in &self.mounds {
            let dx = x - (m.start[0] + m.velocity[0] * t);
            let dy = y - (m.start[1] + m.velocity[1] * t);
            let s2 = m.sigma * m.sigma;
            let e = m.amplitude * (-(dx * dx + dy * dy) / (2.0 * s2)).exp();
            z += e;
            p -= e * dx / s2;
            q -= e * dy / s2;
        }
        (z, [p, q])
    }

    /// The height at `(x, y)` and time `t`.
    pub fn height(&self, x: f32, y: f32, t: f32) -> f32 {
        self.height_and_gradient(x, y, t).0
    }

    /// The heights of a `cols × rows` grid of spacing `dx` at time `t`.
    pub fn height_field(&self, cols: usize, rows: usize, dx: f32, t: f32) -> HeightField {
        HeightField::from_fn(cols, rows, dx, |x, y| self.height(x, y, t))
    }
}

/// The built-in synthetic water video of `fluidrec demo`: two travelling Stokes waves
/// crossing at an angle and a mound drifting across, rendered top-down under a known
/// Lambertian light. No input is needed, and the true heights are known, so the demo can
/// report its own accuracy.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticVideo {
    /// Frame width in pixels.
    pub cols: usize,
    /// Frame height in pixels.
    pub rows: usize,
    /// Number of frames.
    pub frames: usize,
    /// Frames per second.
    pub fps: f32,
    /// Domain width of a frame (m).
    pub width: f32,
    /// Still-water depth (m).
    pub depth: f32,
    /// Wave amplitude scale (m).
    pub amplitude: f32,
    /// The light it is rendered under.
    pub light: Light,
    /// Albedo.
    pub albedo: f32,
}

impl Default for SyntheticVideo {
    fn default() -> Self {
        Self {
            cols: 176,
            rows: 144,
            frames: 50,
            fps: 25.0,
            width: 1.0,
            depth: 0.1,
            amplitude: 0.02,
            light: Light::new(45.0, 30.0),
            albedo: 0.85,
        }
    }
}

impl SyntheticVideo {
    /// The surface: a 0.6·a Stokes wave of wavelength 0.45·width moving along +x at
    /// 0.12 m/s, a 0.4·a one of wavelength 0.3·width moving the other way along
    /// (0.8, 0.6) at 0.08 m/s, and a 1.2·a mound (σ = 0.057·width) drifting along +x at
    /// 0.1 m/s, over the still depth.
    pub fn scene(&self) -> WaveScene {
        let (a, w) = (self.amplitude, self.width);
        let tau = std::f32::consts::TAU;
        let (k1, k2) = (tau / (0.45 * w), tau / (0.3 * w));
        WaveScene {
            level: self.depth,
            waves: vec![
                TravellingWave {
                    amplitude: 0.6 * a,
                    wavenumber: [k1, 0.0],
                    omega: 0.12 * k1,
                    phase: 0.0,
                    stokes: 1.0,
                },
                TravellingWave {
                    amplitude: 0.4 * a,
                    wavenumber: [0.8 * k2, 0.6 * k2],
                    omega: -0.08 * k2,
                    phase: 1.0,
                    stokes: 1.0,
                },
            ],
            mounds: vec![DriftingMound {
                amplitude: 1.2 * a,
                sigma: 0.08 * w * std::f32::consts::FRAC_1_SQRT_2,
                start: [0.3 * w, 0.4 * w],
                velocity: [0.1, 0.0],
            }],
        }
    }

    /// The true surface height at `(x, y)` and time `t` (s).
    pub fn height_at(&self, x: f32, y: f32, t: f32) -> f32 {
        self.scene().height(x, y, t)
    }

    /// The true height field of frame `k`.
    pub fn heights(&self, k: usize) -> HeightField {
        let dx = self.width / self.cols as f32;
        let t = k as f32 / self.fps;
        self.scene().height_field(self.cols, self.rows, dx, t)
    }

    /// The rendered frame `k`.
    pub fn frame(&self, k: usize) -> Frame {
        render_lambertian(&self.heights(k), &self.light, self.albedo)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_lit_and_heights_move() {
        let v = SyntheticVideo {
            cols: 40,
            rows: 30,
            frames: 3,
            ..SyntheticVideo::default()
        };
        let f = v.frame(0);
        assert_eq!((f.width, f.height), (40, 30));
        assert!(f.data.iter().all(|x| (0.0..=1.0).contains(x)));
        let (h0, h2) = (v.heights(0), v.heights(2));
        assert!(h0.rmse(&h2).unwrap() > 1e-4);
        assert!((h0.mean() - v.depth).abs() < 0.5 * v.amplitude);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let scene = SyntheticVideo::default().scene();
        let e = 1e-3;
        for &(x, y, t) in &[
            (0.2f32, 0.3f32, 0.0f32),
            (0.71, 0.12, 0.4),
            (0.33, 0.5, 1.3),
        ] {
            let (_, [p, q]) = scene.height_and_gradient(x, y, t);
            let fp = (scene.height(x + e, y, t) - scene.height(x - e, y, t)) / (2.0 * e);
            let fq = (scene.height(x, y + e, t) - scene.height(x, y - e, t)) / (2.0 * e);
            assert!(
                (p - fp).abs() < 2e-3 && (q - fq).abs() < 2e-3,
                "{p} {fp} {q} {fq}"
            );
        }
    }

    #[test]
    fn stokes_crests_are_sharper_than_troughs() {
        let scene = WaveScene {
            level: 0.0,
            waves: vec![TravellingWave {
                amplitude: 0.01,
                wavenumber: [40.0, 0.0],
                omega: 0.0,
                phase: 0.0,
                stokes: 1.0,
            }],
            mounds: vec![],
        };
        // Crest at θ = 0 rises above A, trough at θ = π stays above −A.
        let crest = scene.height(0.0, 0.0, 0.0);
        let trough = scene.height(std::f32::consts::PI / 40.0, 0.0, 0.0);
        assert!(crest > 0.01 && trough > -0.01 && crest + trough > 0.0);
    }
}
