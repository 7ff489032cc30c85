//! Which horizontal velocity the target particles carry.
//!
//! Horn–Schunck optical flow measures how the *pattern* of the water moves. On waves over still
//! water that is the phase speed (tens of cm/s), not the water's own (orbital) velocity, so
//! with the flow F_V drives a current that real waves do not have, and the kinematic vertical
//! velocity `w = ∂H/∂t + u·∇H` of a travelling wave vanishes. [`VelocitySource::MassConserving`]
//! takes the velocity from the height change alone instead: the linear (Airy) potential flow
//! whose surface rises at `∂H/∂t`. In the frame's cosine basis (no flow through its edges),
//! each mode of wavenumber `k` gets the surface potential `φ̂ = (∂H/∂t)^ / (k tanh(k D))` for
//! still depth `D`, and `u = ∇φ` at the surface. It conserves mass exactly for linear waves
//! (`∂H/∂t + ∇·∫u dz = 0`) but cannot see a uniform current that moves no height (the ball
//! drop's stream): for that the flow stays the reference.

use crate::{Grid2, GuidingError};
use rustdct::{DctPlanner, TransformType2And3};
use sph_core::Real;
use std::sync::Arc;

/// The source of the targets' horizontal velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum VelocitySource {
    /// The optical flow `(u, v)` (the paper's, with the still-region amendment of eq. 11).
    Flow,
    /// The linear potential flow of the height change ([`WaveVelocity`]).
    MassConserving,
    /// `MassConserving` when the first frames move as linear gravity waves over still water
    /// ([`choose_velocity_source`]: dispersion misfit below [`AUTO_DISPERSION_MISFIT`]), else
    /// `Flow`. The default: on every validation scene it picks the better of the two.
    #[default]
    Auto,
}

/// The dispersion misfit below which [`VelocitySource::Auto`] takes the frames for waves over
/// still water. Measured on SfS heights (`xtask validate`): physical waves 0.26–0.36 (the SPH
/// tank, the random sea linear and camera-like), kinematic patterns 0.90–1.06 (the analytic
/// and degraded scenes), the ball drop's wave on a current 0.58.
pub const AUTO_DISPERSION_MISFIT: f64 = 0.45;

/// The velocity source [`VelocitySource::Auto`] stands for on these heights (consecutive
/// frames `dt` apart, over water `depth` deep), with the pooled dispersion misfit
/// `Σ r̂² / Σ ŝ²` of [`WaveVelocity::dispersion_misfit`] (`None` with fewer than three
/// frames: then `Flow`). A source other than `Auto` is returned as is.
///
/// The misfit is near 0 for waves that follow `ω² = g k tanh(k D)` and about `(1 − s²)²` for a
/// pattern moving at `s` times their phase speed, so a current weaker than about a third of
/// the waves' phase speed passes for still water (its pattern speed is within ~30 % of theirs).
pub fn choose_velocity_source(
    requested: VelocitySource,
    heights: &[&Grid2],
    dt: Real,
    depth: Real,
) -> Result<(VelocitySource, Option<f64>), GuidingError> {
    if requested != VelocitySource::Auto {
        return Ok((requested, None));
    }
    if heights.len() < 3 {
        return Ok((VelocitySource::Flow, None));
    }
    let first = heights[0];
    let (misfit, scale) = WaveVelocity::new(first.cols, first.rows, first.dx, depth)?
        .dispersion_misfit(heights, dt)?;
    if scale <= 0.0 {
        // No height change at all: nothing moves, and the flow is the reference.
        return Ok((VelocitySource::Flow, None));
    }
    let ratio = misfit / scale;
    let source = if ratio < AUTO_DISPERSION_MISFIT {
        VelocitySource::MassConserving
    } else {
        VelocitySource::Flow
    };
    Ok((source, Some(ratio)))
}

/// The angular frequency `ω` (rad/s) of linear gravity waves of wavenumber `k` (rad/m) over
/// still water `depth` (m) deep: the finite-depth dispersion relation `ω² = g k tanh(k D)`,
/// with `g` = [`sph_core::math::GRAVITY`]. 0 for `k = 0`; deep water (`k D ≫ 1`) gives
/// `ω² ≈ g k`, shallow water (`k D ≪ 1`) `ω ≈ k √(g D)`.
///
/// ```
/// let (k, depth) = (std::f64::consts::TAU / 0.2, 0.1); // 20 cm waves over 10 cm of water
/// let omega = guiding::dispersion_omega(k, depth);
/// assert!((omega * omega - 9.81 * k * (k * depth).tanh()).abs() < 1e-4);
/// assert_eq!(guiding::dispersion_omega(0.0, depth), 0.0);
/// ```
pub fn dispersion_omega(k: f64, depth: f64) -> f64 {
    (f64::from(sph_core::math::GRAVITY) * (k * (k * depth).tanh())).sqrt()
}

/// Shortest wavelength (px) [`WaveVelocity::dispersion_misfit`] looks at: shorter modes of SfS
/// heights are mostly noise.
pub const MISFIT_MIN_WAVELENGTH_PX: f64 = 8.0;

/// The surface velocity of linear waves from the rate of change of the heights, for one grid
/// size and still depth (the transforms are planned once).
#[derive(Clone)]
pub struct WaveVelocity {
    cols: usize,
    rows: usize,
    dx: Real,
    /// `1 / (k tanh(k D))` per cosine mode, row-major `(q, p)`, and the DCT normalisation.
    gain: Vec<f64>,
    along_x: Arc<dyn TransformType2And3<f64>>,
    along_y: Arc<dyn TransformType2And3<f64>>,
    /// Linear-wave angular frequency `√(g k tanh(k D))` per cosine mode (0 for the mean).
    omega: Vec<f64>,
    /// Whether a mode is long enough ([`MISFIT_MIN_WAVELENGTH_PX`]) for
    /// [`WaveVelocity::dispersion_misfit`].
    resolved: Vec<bool>,
}

impl std::fmt::Debug for WaveVelocity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WaveVelocity")
            .field("cols", &self.cols)
            .field("rows", &self.rows)
            .field("dx", &self.dx)
            .finish_non_exhaustive()
    }
}

impl WaveVelocity {
    /// For `cols × rows` grids of pixel size `dx` (m) over water `depth` (m) deep.
    pub fn new(cols: usize, rows: usize, dx: Real, depth: Real) -> Result<Self, GuidingError> {
        if cols < 2 || rows < 2 {
            return Err(GuidingError::InvalidGrid(format!(
                "{cols} × {rows} is too small for a wave velocity"
            )));
        }
        for (name, value) in [("dx", dx), ("depth", depth)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(GuidingError::InvalidParameter {
                    name,
                    reason: format!("must be finite and > 0, got {value}"),
                });
            }
        }
        let (lx, ly) = (cols as f64 * dx as f64, rows as f64 * dx as f64);
        let depth = depth as f64;
        // dct3(dct2(x)) = (N / 2) x along each axis.
        let norm = 4.0 / (cols as f64 * rows as f64);
        let mut gain = Vec::with_capacity(cols * rows);
        let mut omega = Vec::with_capacity(cols * rows);
        let mut resolved = Vec::with_capacity(cols * rows);
        let k_max = std::f64::consts::TAU / (MISFIT_MIN_WAVELENGTH_PX * dx as f64);
        for q in 0..rows {
            for p in 0..cols {
                let k = std::f64::consts::PI
                    * ((p as f64 / lx).powi(2) + (q as f64 / ly).powi(2)).sqrt();
                let k_tanh = k * (k * depth).tanh();
                omega.push(dispersion_omega(k, depth));
                resolved.push(k > 0.0 && k <= k_max);
                gain.push(if p == 0 && q == 0 { 0.0 } else { norm / k_tanh });
            }
        }
        let mut planner = DctPlanner::new();
        Ok(Self {
            cols,
            rows,
            dx,
            gain,
            along_x: planner.plan_dct2(cols),
            along_y: planner.plan_dct2(rows),
            omega,
            resolved,
        })
    }

    /// How far equally spaced frames of heights (`dt` apart) are from linear gravity waves
    /// over still water: `(Σ r̂², Σ ŝ²)` over every three consecutive frames and the cosine
    /// modes of wavelength ≥ [`MISFIT_MIN_WAVELENGTH_PX`], with
    /// `r̂ = Ĥ₊ + Ĥ₋ − 2 cos(ω dt) Ĥ₀` (zero for every superposition of such waves, standing or
    /// travelling, at any `dt`) and `ŝ = (2 − 2 cos(ω dt)) Ĥ₀` its scale; `(0, 0)` for fewer
    /// than three frames. Their ratio is near 0 for waves that follow the dispersion relation,
    /// near 1 or above for a pattern carried by a current or moving at any other speed. Each
    /// frame is transformed once.
    pub fn dispersion_misfit(
        &self,
        heights: &[&Grid2],
        dt: Real,
    ) -> Result<(f64, f64), GuidingError> {
        let (cols, rows) = (self.cols, self.rows);
        for g in heights {
            if g.cols != cols || g.rows != rows {
                return Err(GuidingError::InvalidGrid(format!(
                    "heights are {} × {}, the wave velocity was planned for {cols} × {rows}",
                    g.cols, g.rows
                )));
            }
            g.check_finite("heights")?;
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(GuidingError::InvalidParameter {
                name: "dt",
                reason: format!("must be finite and > 0, got {dt}"),
            });
        }
        let spectra: Vec<Vec<f64>> = heights
            .iter()
            .map(|g| {
                let mut a: Vec<f64> = g.data.iter().map(|&x| x as f64).collect();
                self.transform(&mut a, true);
                a
            })
            .collect();
        let (mut misfit, mut scale) = (0.0, 0.0);
        for t in spectra.windows(3) {
            let (p, c, n) = (&t[0], &t[1], &t[2]);
            for i in 0..p.len() {
                if !self.resolved[i] {
                    continue;
                }
                let two_cos = 2.0 * (self.omega[i] * dt as f64).cos();
                misfit += (n[i] + p[i] - two_cos * c[i]).powi(2);
                scale += ((2.0 - two_cos) * c[i]).powi(2);
            }
        }
        Ok((misfit, scale))
    }

    /// The surface velocity `(u, v)` (m/s, y up) of the height rate `dhdt` (m/s, rows growing
    /// downward like the frames).
    pub fn surface_velocity(&self, dhdt: &Grid2) -> Result<(Grid2, Grid2), GuidingError> {
        let (cols, rows) = (self.cols, self.rows);
        if dhdt.cols != cols || dhdt.rows != rows {
            return Err(GuidingError::InvalidGrid(format!(
                "height rate is {} × {}, the wave velocity was planned for {cols} × {rows}",
                dhdt.cols, dhdt.rows
            )));
        }
        dhdt.check_finite("height rate")?;
        let mut a: Vec<f64> = dhdt.data.iter().map(|&x| x as f64).collect();
        self.transform(&mut a, true);
        for (x, g) in a.iter_mut().zip(&self.gain) {
            *x *= g;
        }
        self.transform(&mut a, false);
        // u = ∂φ/∂x, v = ∂φ/∂y with y up (rows grow downward); one-sided at the edges.
        let dx = self.dx as f64;
        let phi = |c: usize, r: usize| a[r * cols + c];
        let mut u = Vec::with_capacity(cols * rows);
        let mut v = Vec::with_capacity(cols * rows);
        for r in 0..rows {
            for c in 0..cols {
                let (cl, cr) = (c.saturating_sub(1), (c + 1).min(cols - 1));
                let (ru, rd) = (r.saturating_sub(1), (r + 1).min(rows - 1));
                u.push(((phi(cr, r) - phi(cl, r)) / ((cr - cl) as f64 * dx)) as Real);
                v.push(((phi(c, ru) - phi(c, rd)) / ((rd - ru) as f64 * dx)) as Real);
            }
        }
        Ok((
            Grid2::new(cols, rows, self.dx, u)?,
            Grid2::new(cols, rows, self.dx, v)?,
        ))
    }

    /// 2D DCT-II (`forward`) or DCT-III, rows then columns, in place (row-major data).
    fn transform(&self, a: &mut [f64], forward: bool) {
        let (cols, rows) = (self.cols, self.rows);
        let run = |t: &Arc<dyn TransformType2And3<f64>>, buf: &mut [f64], scratch: &mut [f64]| {
            if forward {
                t.process_dct2_with_scratch(buf, scratch);
            } else {
                t.process_dct3_with_scratch(buf, scratch);
            }
        };
        let mut scratch = vec![
            0.0;
            self.along_x
                .get_scratch_len()
                .max(self.along_y.get_scratch_len())
        ];
        for row in a.chunks_exact_mut(cols) {
            run(&self.along_x, row, &mut scratch);
        }
        let mut column = vec![0.0; rows];
        for c in 0..cols {
            for r in 0..rows {
                column[r] = a[r * cols + c];
            }
            run(&self.along_y, &mut column, &mut scratch);
            for r in 0..rows {
                a[r * cols + c] = column[r];
            }
        }
    }
}

/// `∂H/∂t` from the previous and next frames' heights (`dt_previous`, `dt_next` seconds away;
/// 0 for a missing side, which uses the current frame): a central difference where both exist.
pub fn height_rate(
    previous: &Grid2,
    current: &Grid2,
    next: &Grid2,
    dt_previous: Real,
    dt_next: Real,
) -> Result<Grid2, GuidingError> {
    if !previous.same_shape(current) || !next.same_shape(current) {
        return Err(GuidingError::InvalidGrid(
            "height grids differ in size".into(),
        ));
    }
    let span = dt_previous + dt_next;
    if !(span.is_finite() && span > 0.0) {
        return Err(GuidingError::InvalidParameter {
            name: "dt",
            reason: "time between frames must be > 0".into(),
        });
    }
    let data = next
        .data
        .iter()
        .zip(&previous.data)
        .map(|(n, p)| (n - p) / span)
        .collect();
    Grid2::new(current.cols, current.rows, current.dx, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    fn omega(k: f32, depth: f32) -> f32 {
        dispersion_omega(k.into(), depth.into()) as f32
    }

    #[test]
    fn a_standing_wave_gets_the_airy_surface_velocity() {
        // η = a cos(kx) cos(ωt) with k a cosine mode of the frame: u_s = a ω sin(kx) sin(ωt) /
        // tanh(kD) exactly (linear theory).
        let (cols, rows, dx, depth, a) = (128, 16, 1.0 / 128.0, 0.1, 0.004);
        let k = PI * 6.0;
        let w = omega(k, depth);
        let t = 0.3 / w;
        let rate = Grid2::from_fn(cols, rows, dx, |x, _| {
            -a * w * (k * x).cos() * (w * t).sin()
        });
        let solver = WaveVelocity::new(cols, rows, dx, depth).unwrap();
        let (u, v) = solver.surface_velocity(&rate).unwrap();
        let scale = a * w / (k * depth).tanh();
        for c in 2..cols - 2 {
            let (x, _) = Grid2::centre_of(c, 8, rows, dx);
            let exact = scale * (k * x).sin() * (w * t).sin();
            assert!(
                (u.get(c, 8) - exact).abs() < 0.02 * scale,
                "u {} vs {exact} at {c}",
                u.get(c, 8)
            );
            assert!(v.get(c, 8).abs() < 1e-3 * scale);
        }
    }

    /// Three-wave heights on a 1 m × 0.75 m frame at time `t`; each wave travels at `speed`
    /// times its linear phase speed (1 = real waves over still water).
    fn three_waves(t: f32, speed: f32) -> Grid2 {
        let (cols, rows, dx, depth) = (160, 120, 1.0 / 160.0, 0.1);
        let waves = [
            (0.3f32, 0.2f32, 0.004f32),
            (0.17, 1.9, 0.003),
            (0.11, -0.7, 0.002),
        ];
        Grid2::from_fn(cols, rows, dx, |x, y| {
            depth
                + waves
                    .iter()
                    .map(|&(wavelength, angle, a)| {
                        let k = 2.0 * PI / wavelength;
                        let w = speed * omega(k, depth);
                        a * (k * (angle.cos() * x + angle.sin() * y) - w * t + angle).sin()
                    })
                    .sum::<f32>()
        })
    }

    #[test]
    fn auto_tells_waves_over_still_water_from_other_motion() {
        let dt = 0.04;
        let choose = |speed: f32| {
            let frames: Vec<Grid2> = (0..8).map(|f| three_waves(f as f32 * dt, speed)).collect();
            let refs: Vec<&Grid2> = frames.iter().collect();
            choose_velocity_source(VelocitySource::Auto, &refs, dt, 0.1).unwrap()
        };
        let (source, misfit) = choose(1.0);
        assert_eq!(source, VelocitySource::MassConserving, "misfit {misfit:?}");
        assert!(misfit.unwrap() < 0.2, "{misfit:?}");
        // Patterns carried at a quarter, half and twice the waves' speed are not still-water waves.
        for speed in [0.25, 0.5, 2.0] {
            let (source, misfit) = choose(speed);
            assert_eq!(
                source,
                VelocitySource::Flow,
                "speed {speed}: misfit {misfit:?}"
            );
        }
        // Still relief, two frames, or a source given explicitly.
        let still = three_waves(0.0, 1.0);
        let (source, misfit) =
            choose_velocity_source(VelocitySource::Auto, &[&still, &still, &still], dt, 0.1)
                .unwrap();
        assert_eq!(source, VelocitySource::Flow);
        assert!(misfit.unwrap() > 0.9);
        assert_eq!(
            choose_velocity_source(VelocitySource::Auto, &[&still, &still], dt, 0.1).unwrap(),
            (VelocitySource::Flow, None)
        );
        assert_eq!(
            choose_velocity_source(VelocitySource::MassConserving, &[&still], dt, 0.1).unwrap(),
            (VelocitySource::MassConserving, None)
        );
        let flat = Grid2::constant(160, 120, 1.0 / 160.0, 0.1);
        assert_eq!(
            choose_velocity_source(VelocitySource::Auto, &[&flat, &flat, &flat], dt, 0.1)
                .unwrap()
                .0,
            VelocitySource::Flow
        );
    }

    #[test]
    fn a_travelling_wave_moves_the_water_back_and_forth_not_along() {
        // Optical flow sees the phase speed ω/k everywhere; the water's surface velocity is
        // a ω coth(kD) cos(kx − ωt) with no mean.
        let (cols, rows, dx, depth, a) = (160, 120, 1.0 / 160.0, 0.1, 0.003);
        let (k, angle) = (2.0 * PI / 0.12, 0.5f32);
        let w = omega(k, depth);
        let (kx, ky) = (k * angle.cos(), k * angle.sin());
        let rate = Grid2::from_fn(cols, rows, dx, |x, y| a * w * (kx * x + ky * y).sin());
        let (u, v) = WaveVelocity::new(cols, rows, dx, depth)
            .unwrap()
            .surface_velocity(&rate)
            .unwrap();
        let scale = a * w / (k * depth).tanh();
        let (mut dot, mut nn, mut ee, mut mean_u) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut count = 0;
        for r in 20..rows - 20 {
            for c in 20..cols - 20 {
                let (x, y) = Grid2::centre_of(c, r, rows, dx);
                let s = scale * (kx * x + ky * y).cos();
                let (eu, ev) = (s * angle.cos(), s * angle.sin());
                dot += (u.get(c, r) * eu + v.get(c, r) * ev) as f64;
                nn += (u.get(c, r).powi(2) + v.get(c, r).powi(2)) as f64;
                ee += (eu * eu + ev * ev) as f64;
                mean_u += u.get(c, r) as f64;
                count += 1;
            }
        }
        let correlation = dot / (nn * ee).sqrt();
        let amplitude = (nn / ee).sqrt();
        assert!(correlation > 0.95, "correlation {correlation}");
        assert!(
            (amplitude - 1.0).abs() < 0.15,
            "amplitude ratio {amplitude}"
        );
        let phase_speed = (w / k) as f64;
        assert!((mean_u / count as f64).abs() < 0.05 * phase_speed);
    }

    #[test]
    fn bad_sizes_and_values_are_errors() {
        assert!(WaveVelocity::new(1, 5, 0.1, 0.1).is_err());
        assert!(WaveVelocity::new(5, 5, 0.0, 0.1).is_err());
        assert!(WaveVelocity::new(5, 5, 0.1, Real::NAN).is_err());
        let s = WaveVelocity::new(5, 5, 0.1, 0.1).unwrap();
        assert!(
            s.surface_velocity(&Grid2::constant(4, 5, 0.1, 0.0))
                .is_err()
        );
        let g = Grid2::constant(5, 5, 0.1, 0.0);
        assert!(height_rate(&g, &g, &g, 0.0, 0.0).is_err());
        let r = height_rate(&g, &g, &Grid2::constant(5, 5, 0.1, 0.01), 0.0, 0.5).unwrap();
        assert!(r.data.iter().all(|&x| (x - 0.02).abs() < 1e-6));
    }
}
