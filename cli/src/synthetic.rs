//! The built-in synthetic wave video of `fluidrec demo`: travelling sines and a moving mound,
//! rendered top-down under a known Lambertian light. No input is needed, and the true heights
//! are known, so the demo can report its own accuracy.

use sfs::{Frame, HeightField, Light, render_lambertian};

/// A synthetic water video.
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
    /// The true surface height at `(x, y)` and time `t` (s).
    pub fn height_at(&self, x: f32, y: f32, t: f32) -> f32 {
        let a = self.amplitude;
        let w = self.width;
        let tau = std::f32::consts::TAU;
        // Two travelling second-order Stokes waves crossing at an angle (sharp crests, flat
        // troughs: positively skewed heights, as on real water), plus a mound drifting across.
        let stokes = |amp: f32, k: f32, phase: f32| {
            amp * (phase.cos() + 0.5 * k * amp * (2.0 * phase).cos())
        };
        let k1 = tau / (0.45 * w);
        let k2 = tau / (0.3 * w);
        let wave1 = stokes(0.6 * a, k1, k1 * (x - 0.12 * t));
        let wave2 = stokes(0.4 * a, k2, k2 * (0.8 * x + 0.6 * y + 0.08 * t) + 1.0);
        let (mx, my) = (0.3 * w + 0.1 * t, 0.4 * w);
        let r2 = ((x - mx).powi(2) + (y - my).powi(2)) / (0.08 * w).powi(2);
        self.depth + wave1 + wave2 + 1.2 * a * (-r2).exp()
    }

    /// The true height field of frame `k`.
    pub fn heights(&self, k: usize) -> HeightField {
        let dx = self.width / self.cols as f32;
        let t = k as f32 / self.fps;
        HeightField::from_fn(self.cols, self.rows, dx, |x, y| self.height_at(x, y, t))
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
}
