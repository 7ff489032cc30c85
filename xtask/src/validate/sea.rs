//! The random-sea ground truth (issue 15, item 4): a directional Pierson–Moskowitz spectrum
//! with a `cos^{2s}` spreading, random phases and the finite-depth dispersion relation
//! `ω² = g k tanh(k H)`, sampled on the frame's own Fourier grid.
//!
//! Every component has a whole number of cycles across the frame (`k_x = 2π i / W`,
//! `k_y = 2π j / H_frame`), so the components are exactly orthogonal on the pixel grid: the
//! part of any error field that lies on a set of components is its discrete Fourier projection
//! onto them ([`Sea::projection_rms`]). That is how the report measures how much of the SfS
//! error sits on the components running near perpendicular to the light's azimuth, which a
//! single light barely observes.

use super::scenes::{Footage, GroundTruth};
use sfs::{Frame, HeightField, Light};
use std::f64::consts::TAU;

/// Gravity (m/s²).
const G: f64 = sph_core::math::GRAVITY as f64;

/// Options of the random sea.
#[derive(Debug, Clone, Copy)]
pub struct SeaOptions {
    /// The recorded frames; their still depth is the H of the dispersion relation.
    pub footage: Footage,
    /// Peak wavelength of the Pierson–Moskowitz spectrum (m).
    pub peak_wavelength: f32,
    /// Shortest and longest wavelength kept (m).
    pub wavelengths: (f32, f32),
    /// Standard deviation of the height the amplitudes are scaled to (m).
    pub height_std: f32,
    /// Spreading exponent `s` of `cos^{2s}((θ − θ_wind)/2)`.
    pub spreading: f32,
    /// Mean wave direction (degrees, counter-clockwise from +x).
    pub wind_deg: f32,
    /// The light the frames are rendered under.
    pub light: Light,
    /// Albedo of the render.
    pub albedo: f32,
    /// Seed of the random phases.
    pub seed: u64,
}

impl SeaOptions {
    /// The validation's sea: 1 m frame, 0.1 m deep, wavelengths 5–40 cm (peak 20 cm), height
    /// std 5 mm, broad spreading (s = 2) about a wind 50° from the light's azimuth, light slant
    /// 32°: a good part of the energy runs near perpendicular to the light's azimuth.
    pub fn validation(cols: usize, rows: usize, frames: usize) -> Self {
        Self {
            footage: Footage {
                width: 1.0,
                depth: 0.1,
                cols,
                rows,
                frames,
                fps: 25.0,
            },
            peak_wavelength: 0.2,
            wavelengths: (0.05, 0.4),
            height_std: 0.005,
            spreading: 2.0,
            wind_deg: 70.0,
            light: Light::new(32.0, 20.0),
            albedo: 0.8,
            seed: 15,
        }
    }
}

/// `(cos, sin)` of one phase.
type Phasor = (f64, f64);

/// One Fourier component `a cos(k_x x + k_y y − ω t + φ)`.
#[derive(Debug, Clone, Copy)]
pub struct Mode {
    /// Whole cycles across the frame along x.
    pub i: i32,
    /// Whole cycles across the frame along y.
    pub j: i32,
    /// Amplitude (m).
    pub amp: f64,
    /// Angular frequency from the finite-depth dispersion relation (rad/s).
    pub omega: f64,
    /// Phase (rad).
    pub phase: f64,
}

/// The sea's components and the frame geometry they live on.
#[derive(Debug, Clone)]
pub struct Sea {
    /// Components, one per half-plane grid wave vector within the wavelength band.
    pub modes: Vec<Mode>,
    cols: usize,
    rows: usize,
}

impl Sea {
    /// Sample the spectrum on the frame's Fourier grid.
    pub fn new(o: &SeaOptions) -> Self {
        let dx = f64::from(o.footage.width) / o.footage.cols as f64;
        let (w, h) = (f64::from(o.footage.width), dx * o.footage.rows as f64);
        let (dkx, dky) = (TAU / w, TAU / h);
        let (kmin, kmax) = (
            TAU / f64::from(o.wavelengths.1),
            TAU / f64::from(o.wavelengths.0),
        );
        let depth = f64::from(o.footage.depth);
        let omega = |k: f64| guiding::dispersion_omega(k, depth);
        let wp = omega(TAU / f64::from(o.peak_wavelength));
        let wind = f64::from(o.wind_deg).to_radians();
        let mut rng = super::scenes::SplitMix::new(o.seed);
        let mut modes = Vec::new();
        let imax = (kmax / dkx).floor() as i32;
        let jmax = (kmax / dky).floor() as i32;
        for i in 0..=imax {
            for j in -jmax..=jmax {
                if i == 0 && j <= 0 {
                    continue;
                }
                let (kx, ky) = (f64::from(i) * dkx, f64::from(j) * dky);
                let k = kx.hypot(ky);
                if !(kmin..=kmax).contains(&k) {
                    continue;
                }
                let wk = omega(k);
                // Group velocity dω/dk of the finite-depth relation.
                let kh = k * depth;
                let cg = G * (kh.tanh() + kh / kh.cosh().powi(2)) / (2.0 * wk);
                let pm = wk.powi(-5) * (-1.25 * (wp / wk).powi(4)).exp();
                // Both half-plane directions of the grid vector: waves travel either way.
                for (dir, sign) in [(ky.atan2(kx), 1.0), ((-ky).atan2(-kx), -1.0)] {
                    let spread = (0.5 * (dir - wind))
                        .cos()
                        .abs()
                        .powf(2.0 * f64::from(o.spreading));
                    // F(k_x, k_y) = S(ω) D(θ) (dω/dk) / k; amplitude √(2 F Δk_x Δk_y).
                    let f = pm * spread * cg / k;
                    let amp = (2.0 * f * dkx * dky).sqrt();
                    let phase = TAU * f64::from(rng.uniform());
                    if amp > 0.0 {
                        modes.push(Mode {
                            i,
                            j,
                            amp,
                            // cos(k·x − ω t + φ) for the +k direction, cos(k·x + ω t + φ) for −k.
                            omega: sign * wk,
                            phase,
                        });
                    }
                }
            }
        }
        // Scale to the asked height std (each cosine has variance a²/2; the two directions of
        // a grid vector are not orthogonal, so measure the first frame instead).
        let mut sea = Self {
            modes,
            cols: o.footage.cols,
            rows: o.footage.rows,
        };
        let std = std_of(&sea.heights(0.0, 0.0));
        let k = f64::from(o.height_std) / std.max(1e-12);
        sea.modes.iter_mut().for_each(|m| m.amp *= k);
        sea
    }

    /// Heights (zero mean, m) at time `t`, plus `offset`, row-major with row 0 at the top.
    pub fn heights(&self, t: f64, offset: f64) -> Vec<f32> {
        let (cols, rows) = (self.cols, self.rows);
        let mut z = vec![offset; cols * rows];
        let (cx, cy) = self.phasors();
        for m in &self.modes {
            let ph = m.phase - m.omega * t;
            let (s0, c0) = ph.sin_cos();
            let ex = &cx[(m.i.unsigned_abs() as usize) * cols..][..cols];
            let ey = &cy[self.jrow(m.j)..][..rows];
            for (r, &(cyr, syr)) in ey.iter().enumerate() {
                // cos(a + b + ph) with a = k_x x, b = k_y y.
                let (cb, sb) = (cyr * c0 - syr * s0, syr * c0 + cyr * s0);
                let row = &mut z[r * cols..][..cols];
                for (v, &(cxa, sxa)) in row.iter_mut().zip(ex) {
                    *v += m.amp * (cxa * cb - sxa * sb);
                }
            }
        }
        z.into_iter().map(|v| v as f32).collect()
    }

    /// `(cos, sin)` of `k_x x_c` per (i, column) and of `k_y y_r` per (j, row) at pixel centres.
    fn phasors(&self) -> (Vec<Phasor>, Vec<Phasor>) {
        let (cols, rows) = (self.cols, self.rows);
        let imax = self.modes.iter().map(|m| m.i).max().unwrap_or(0) as usize;
        let mut cx = Vec::with_capacity((imax + 1) * cols);
        for i in 0..=imax {
            for c in 0..cols {
                let a = TAU * i as f64 * (c as f64 + 0.5) / cols as f64;
                cx.push((a.cos(), a.sin()));
            }
        }
        let jmax = self.jmax();
        let mut cy = Vec::with_capacity((2 * jmax + 1) * rows);
        for j in -(jmax as i64)..=jmax as i64 {
            for r in 0..rows {
                let a = TAU * j as f64 * (rows as f64 - r as f64 - 0.5) / rows as f64;
                cy.push((a.cos(), a.sin()));
            }
        }
        (cx, cy)
    }

    fn jmax(&self) -> usize {
        self.modes
            .iter()
            .map(|m| m.j.unsigned_abs() as usize)
            .max()
            .unwrap_or(0)
    }

    fn jrow(&self, j: i32) -> usize {
        (j as i64 + self.jmax() as i64) as usize * self.rows
    }

    /// RMS of the orthogonal projection of `field − mean(field)` onto the grid wave vectors
    /// `(i, j)` of the sea's components for which `keep(direction)` holds (direction of the
    /// wave vector in radians, in (−π, π]). Each grid vector counts once.
    pub fn projection_rms(&self, field: &[f32], keep: impl Fn(f64) -> bool) -> f64 {
        let (cols, rows) = (self.cols, self.rows);
        let n = (cols * rows) as f64;
        let mean = field.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let mut vectors: Vec<(i32, i32)> = self.modes.iter().map(|m| (m.i, m.j)).collect();
        vectors.sort_unstable();
        vectors.dedup();
        let (cx, cy) = self.phasors();
        let imax = vectors.iter().map(|v| v.0).max().unwrap_or(0) as usize;
        // Row transforms F[r][i] = Σ_c e[r][c] e^{i k_x x_c}.
        let mut rowft = vec![(0.0f64, 0.0f64); rows * (imax + 1)];
        for r in 0..rows {
            for i in 0..=imax {
                let ex = &cx[i * cols..][..cols];
                let (mut re, mut im) = (0.0, 0.0);
                for (c, &(co, si)) in ex.iter().enumerate() {
                    let v = f64::from(field[r * cols + c]) - mean;
                    re += v * co;
                    im += v * si;
                }
                rowft[r * (imax + 1) + i] = (re, im);
            }
        }
        let (dkx, dky) = (1.0 / cols as f64, 1.0 / rows as f64);
        let mut ms = 0.0;
        for &(i, j) in &vectors {
            if !keep((f64::from(j) * dky).atan2(f64::from(i) * dkx)) {
                continue;
            }
            let ey = &cy[self.jrow(j)..][..rows];
            let (mut re, mut im) = (0.0, 0.0);
            for (r, &(co, si)) in ey.iter().enumerate() {
                let (a, b) = rowft[r * (imax + 1) + i as usize];
                re += a * co - b * si;
                im += a * si + b * co;
            }
            // Coefficients of cos and sin: (2/n)·(re, −im); mean square (c² + s²)/2.
            ms += 2.0 * (re * re + im * im) / (n * n);
        }
        ms.sqrt()
    }
}

/// Whether a wave-vector direction lies within `half_width` (radians) of perpendicular to the
/// light's azimuth `tilt` (both radians; directions taken modulo π).
pub fn near_perpendicular(dir: f64, tilt: f64, half_width: f64) -> bool {
    let d = (dir - tilt - 0.5 * std::f64::consts::PI).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d) <= half_width
}

fn std_of(v: &[f32]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    (v.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// How the sea's frames are rendered: the one place a camera-like renderer replaces the
/// linear Lambertian one.
pub fn render(height: &HeightField, light: &Light, albedo: f32) -> Frame {
    sfs::render_lambertian(height, light, albedo)
}

/// The random sea as a ground-truth video, and its components.
pub fn random_sea(name: &str, o: &SeaOptions) -> (GroundTruth, Sea) {
    let sea = Sea::new(o);
    let dx = o.footage.width / o.footage.cols as f32;
    let mut heights = Vec::with_capacity(o.footage.frames);
    let mut frames = Vec::with_capacity(o.footage.frames);
    for f in 0..o.footage.frames {
        let t = f64::from(f as f32 / o.footage.fps);
        let h = HeightField {
            cols: o.footage.cols,
            rows: o.footage.rows,
            dx,
            data: sea.heights(t, f64::from(o.footage.depth)),
        };
        frames.push(render(&h, &o.light, o.albedo));
        heights.push(h);
    }
    let gt = GroundTruth {
        encoded: false,
        camera: None,
        name: name.into(),
        description: format!(
            "random sea: Pierson–Moskowitz spectrum (peak wavelength {} m, band {}–{} m) with \
             cos^{}((θ − {}°)/2) spreading, {} components on the frame's Fourier grid, random \
             phases, finite-depth dispersion ω² = g k tanh(k H) at H = {} m; height std {} m; \
             {}×{} px, {} frames at {} fps, {} m wide; rendered by `sfs::render_lambertian`, \
             light slant {}° tilt {}°, albedo {}",
            o.peak_wavelength,
            o.wavelengths.0,
            o.wavelengths.1,
            2.0 * o.spreading,
            o.wind_deg,
            sea.modes.len(),
            o.footage.depth,
            o.height_std,
            o.footage.cols,
            o.footage.rows,
            o.footage.frames,
            o.footage.fps,
            o.footage.width,
            o.light.slant_deg,
            o.light.tilt_deg,
            o.albedo
        ),
        width: o.footage.width,
        depth: o.footage.depth,
        fps: o.footage.fps,
        light: o.light,
        albedo: o.albedo,
        heights,
        frames,
    };
    (gt, sea)
}

/// Per-run split of the SfS error over the sea's components: within `half_width_deg` of
/// perpendicular to the light's azimuth, the rest of the spectrum, and off the spectrum.
#[derive(Debug, Clone, Copy, Default)]
pub struct ErrorSplit {
    /// Mean over frames of the SfS error (mean removed) over the frame's wave σ.
    pub total: f64,
    /// The part on the near-perpendicular components, over σ.
    pub perpendicular: f64,
    /// The part on the other components of the spectrum, over σ.
    pub other: f64,
    /// The true heights' part on the near-perpendicular components, over σ.
    pub truth_perpendicular: f64,
}

/// Split the SfS error of every frame of a finished run (its `heights/`) over the components,
/// once per sector half-width of `half_widths_deg` (each frame is read once for all of them).
pub fn error_splits(
    gt: &GroundTruth,
    sea: &Sea,
    run_dir: &std::path::Path,
    half_widths_deg: &[f64],
) -> anyhow::Result<Vec<ErrorSplit>> {
    let tilt = f64::from(gt.light.tilt_deg).to_radians();
    let mut acc = vec![ErrorSplit::default(); half_widths_deg.len()];
    for (k, truth) in gt.heights.iter().enumerate() {
        let (sfs, _) = super::recon::read_frame(run_dir, k)?;
        let err: Vec<f32> = sfs.iter().zip(&truth.data).map(|(a, b)| a - b).collect();
        let sigma = std_of(&truth.data);
        let total = std_of(&err) / sigma;
        for (a, &hw) in acc.iter_mut().zip(half_widths_deg) {
            let hw = hw.to_radians();
            let perp = |d: f64| near_perpendicular(d, tilt, hw);
            a.total += total;
            a.perpendicular += sea.projection_rms(&err, perp) / sigma;
            a.other += sea.projection_rms(&err, |d| !perp(d)) / sigma;
            a.truth_perpendicular += sea.projection_rms(&truth.data, perp) / sigma;
        }
    }
    let n = gt.heights.len().max(1) as f64;
    Ok(acc
        .into_iter()
        .map(|a| ErrorSplit {
            total: a.total / n,
            perpendicular: a.perpendicular / n,
            other: a.other / n,
            truth_perpendicular: a.truth_perpendicular / n,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SeaOptions {
        SeaOptions::validation(64, 48, 2)
    }

    #[test]
    fn sea_has_the_asked_std_and_mean() {
        let o = small();
        let (gt, sea) = random_sea("sea", &o);
        assert!(sea.modes.len() > 50, "{} modes", sea.modes.len());
        let h = &gt.heights[0];
        let s = std_of(&h.data);
        assert!((s - 0.005).abs() < 1e-4, "std {s}");
        assert!((f64::from(h.mean()) - 0.1).abs() < 1e-6);
        // Dispersion: the second frame differs from the first.
        assert!(gt.heights[1].data != h.data);
    }

    #[test]
    fn projection_recovers_the_whole_field_and_a_sector() {
        let o = small();
        let sea = Sea::new(&o);
        let z = sea.heights(0.3, 0.0);
        let all = sea.projection_rms(&z, |_| true);
        assert!((all - std_of(&z)).abs() < 1e-3 * std_of(&z), "{all}");
        // The sectors within and beyond 45° of perpendicular split the variance exactly.
        let tilt = 0.4;
        let a = sea.projection_rms(&z, |d| {
            near_perpendicular(d, tilt, 0.25 * std::f64::consts::PI)
        });
        let b = sea.projection_rms(&z, |d| {
            !near_perpendicular(d, tilt, 0.25 * std::f64::consts::PI)
        });
        assert!((a * a + b * b - all * all).abs() < 1e-3 * all * all);
        assert!(a > 0.1 * all && b > 0.1 * all, "{a} {b}");
    }

    #[test]
    fn perpendicular_sector_wraps_modulo_pi() {
        let p = std::f64::consts::PI;
        assert!(near_perpendicular(0.5 * p, 0.0, 0.1));
        assert!(near_perpendicular(-0.5 * p, 0.0, 0.1));
        assert!(!near_perpendicular(0.0, 0.0, 0.1));
        assert!(near_perpendicular(0.0, 0.5 * p + 0.05, 0.1));
    }
}
