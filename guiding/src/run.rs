//! A guided run as a library call: settle, then guide frame by frame.

use crate::forces::{GuidingModel, GuidingParams, GuidingWorkspace, guiding_accelerations};
use crate::surface::fluid_surface_map;
use crate::targets::{amend_velocities, surface_targets, target_layers, target_sites};
use crate::tracking::{Tracking, tracking_fidelity};
use crate::{Grid2, GuidingError, TargetParticles};
use emitters::{EmitterParams, Emitters};
use sph_core::math::GRAVITY;
use sph_core::{
    Domain, FluidParticles, Obstacle, PressureSolver, Real, SideWalls, Simulation, Vec3,
    WcsphParams, lattice_block,
};
use std::ops::RangeInclusive;

/// Frame rates a run accepts (frames per second). Below 0.1 fps a frame lasts more than 10 s
/// of simulated time (fps = 1e-30 made one frame last for ever); above 1000 fps each frame is
/// shorter than one SPH step.
pub const FPS_RANGE: RangeInclusive<Real> = 0.1..=1000.0;

/// Largest number of guiding iterations per frame of the run ([`StepSchedule::Fixed`]; the
/// paper uses 20). Each iteration is at least one SPH step, so 1000 is at least 1000 steps per
/// frame, 50 times the paper's: at 25 fps an iteration of 40 µs, shorter than the shortest
/// adaptive step [`MAX_STEP_RANGE`] allows (0.1 ms), where a run of seconds of video takes
/// tens of thousands of steps per second. The limit is per frame the run sees: a caller that
/// guides a kept frame through several video frames' iterations (the CLI's `--stride`) checks
/// their product against it.
pub const MAX_ITERATIONS_PER_FRAME: usize = 1000;

/// Range of [`StepSchedule::Adaptive`]'s `max_step` (s): below 0.1 ms a run of seconds of
/// video takes tens of thousands of steps per second; above 0.1 s a step spans several frames
/// of any video.
pub const MAX_STEP_RANGE: RangeInclusive<Real> = 1.0e-4..=0.1;

/// How the guided run divides a video frame into SPH steps.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum StepSchedule {
    /// Steps as long as the solver's CFL condition allows (for DFSPH the flow's,
    /// [`sph_core::dfsph::cfl_step`]; for WCSPH the speed of sound's), at most `max_step`
    /// seconds, a frame split evenly; the guiding accelerations are recomputed for every step.
    /// The default, `max_step` measured in ARCHITECTURE.md ("Guiding in physical time").
    Adaptive {
        /// The longest step (s).
        max_step: Real,
    },
    /// The paper's schedule (§7.4): `iterations_per_frame` guiding iterations of
    /// `1 / (fps · iterations_per_frame)` each (20, i.e. 0.002 s at 25 fps), each made of
    /// CFL-limited SPH steps with the accelerations of the iteration's start.
    Fixed {
        /// Guiding iterations per video frame.
        iterations_per_frame: usize,
    },
}

impl StepSchedule {
    /// The default: adaptive steps of at most this long (s).
    pub const DEFAULT_MAX_STEP: Real = 0.01;

    /// The paper's fixed schedule: 20 iterations per frame.
    pub const PAPER: Self = Self::Fixed {
        iterations_per_frame: 20,
    };

    /// Check the schedule's number.
    pub fn validate(&self) -> Result<(), GuidingError> {
        match *self {
            Self::Adaptive { max_step } if !MAX_STEP_RANGE.contains(&max_step) => {
                Err(GuidingError::InvalidParameter {
                    name: "max_step",
                    reason: format!(
                        "{max_step} s is outside {}..={} s",
                        MAX_STEP_RANGE.start(),
                        MAX_STEP_RANGE.end()
                    ),
                })
            }
            Self::Fixed {
                iterations_per_frame,
            } if !(1..=MAX_ITERATIONS_PER_FRAME).contains(&iterations_per_frame) => {
                Err(GuidingError::InvalidParameter {
                    name: "iterations_per_frame",
                    reason: format!(
                        "{iterations_per_frame} is outside 1..={MAX_ITERATIONS_PER_FRAME}"
                    ),
                })
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod schedule_tests {
    use super::*;

    #[test]
    fn a_stride_lengthens_the_fixed_schedule_and_keeps_the_adaptive_step() {
        assert_eq!(
            StepSchedule::PAPER.for_stride(3),
            StepSchedule::Fixed {
                iterations_per_frame: 60
            }
        );
        let adaptive = StepSchedule::default();
        assert_eq!(adaptive.for_stride(3), adaptive);
    }

    #[test]
    fn schedules_are_checked_at_their_edges() {
        for n in [1, 20, MAX_ITERATIONS_PER_FRAME] {
            let s = StepSchedule::Fixed {
                iterations_per_frame: n,
            };
            assert!(s.validate().is_ok(), "{n}");
        }
        for n in [0, MAX_ITERATIONS_PER_FRAME + 1, usize::MAX] {
            let e = StepSchedule::Fixed {
                iterations_per_frame: n,
            }
            .validate()
            .unwrap_err();
            assert!(
                matches!(
                    e,
                    GuidingError::InvalidParameter {
                        name: "iterations_per_frame",
                        ..
                    }
                ),
                "{n}: {e}"
            );
        }
        for max_step in [*MAX_STEP_RANGE.start(), *MAX_STEP_RANGE.end()] {
            assert!(StepSchedule::Adaptive { max_step }.validate().is_ok());
        }
        for max_step in [0.0, -0.01, 0.5, Real::NAN, Real::INFINITY] {
            let e = StepSchedule::Adaptive { max_step }.validate().unwrap_err();
            assert!(
                matches!(
                    e,
                    GuidingError::InvalidParameter {
                        name: "max_step",
                        ..
                    }
                ),
                "{max_step}: {e}"
            );
        }
        assert!(StepSchedule::PAPER.validate().is_ok());
        assert!(StepSchedule::default().validate().is_ok());
    }
}

impl StepSchedule {
    /// The schedule of a frame kept every `stride` video frames, from that of one video frame:
    /// the frame lasts `stride` times as long, so the fixed schedule gets `stride` times the
    /// iterations (each keeps its length) and the adaptive one, stated in seconds, stays.
    pub fn for_stride(self, stride: usize) -> Self {
        match self {
            Self::Fixed {
                iterations_per_frame,
            } => Self::Fixed {
                iterations_per_frame: iterations_per_frame.saturating_mul(stride),
            },
            adaptive => adaptive,
        }
    }
}

impl Default for StepSchedule {
    fn default() -> Self {
        Self::Adaptive {
            max_step: Self::DEFAULT_MAX_STEP,
        }
    }
}

/// Longest settling or far-field time (simulated seconds; settling ends after 0.5–3 s).
pub const MAX_SETTLE_TIME: Real = 60.0;

/// Largest scene length (width, height, depth, obstacle extent) in metres. The method
/// reconstructs water seen by a camera, a tank to a harbour basin; beyond 10 km a value is a
/// typo.
pub const MAX_LENGTH: Real = 1.0e4;

/// The default particle spacing of a scene `width` wide over water `depth` deep: 48 particles
/// across the frame ([`DEFAULT_DETAIL`]), at least 5 over the depth. Measured (`cargo xtask
/// bench pipeline`): the guided run dominates the cost and grows with `1 / d⁴` (particles ×
/// CFL steps).
pub fn default_spacing(width: Real, depth: Real) -> Real {
    detail_spacing(width, depth, DEFAULT_DETAIL)
}

/// Particles across the frame of [`default_spacing`].
pub const DEFAULT_DETAIL: Real = 48.0;

/// Particles across the frame a spacing may be asked for by ([`spacing_for_detail`]): fewer
/// than 4 cannot carry a wave; above 2000 the particle count (≥ 2000² × 5 layers = 2·10⁷,
/// some 24 GB at the 1.2 kB per particle a guided run holds) is beyond any memory this tool is
/// run in.
pub const DETAIL_RANGE: RangeInclusive<Real> = 4.0..=2000.0;

/// The particle spacing of `detail` particles across a frame `width` wide over water `depth`
/// deep: `min(width / detail, depth / 5)` (at least 5 particles over the depth), the rule of
/// [`default_spacing`] with another count.
///
/// # Errors
/// [`GuidingError::InvalidParameter`] named `detail` when `detail` is not finite or outside
/// [`DETAIL_RANGE`].
pub fn spacing_for_detail(width: Real, depth: Real, detail: Real) -> Result<Real, GuidingError> {
    if !(detail.is_finite() && DETAIL_RANGE.contains(&detail)) {
        return Err(GuidingError::InvalidParameter {
            name: "detail",
            reason: format!(
                "{detail} particles across the frame is outside {}..={}",
                DETAIL_RANGE.start(),
                DETAIL_RANGE.end()
            ),
        });
    }
    Ok(detail_spacing(width, depth, detail))
}

/// The one formula of [`default_spacing`] and [`spacing_for_detail`].
fn detail_spacing(width: Real, depth: Real, detail: Real) -> Real {
    (width / detail).min(depth / 5.0)
}

#[cfg(test)]
mod spacing_tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_default_is_the_detail_rule_at_48() {
        assert!(DETAIL_RANGE.contains(&DEFAULT_DETAIL));
        for (w, d) in [(1.0, 0.1), (0.96, 0.2), (3.0, 0.05), (1e4, 1e4)] {
            assert_eq!(
                default_spacing(w, d),
                spacing_for_detail(w, d, 48.0).unwrap()
            );
            assert_eq!(default_spacing(w, d), (w / 48.0).min(d / 5.0));
        }
        // Five layers over the depth at the least.
        assert_eq!(spacing_for_detail(0.96, 0.02, 96.0).unwrap(), 0.02 / 5.0);
        assert_eq!(spacing_for_detail(0.96, 0.2, 96.0).unwrap(), 0.96 / 96.0);
    }

    #[test]
    fn details_outside_the_range_are_refused() {
        for bad in [
            0.0,
            -3.0,
            1.0,
            3.999,
            2000.001,
            1e9,
            Real::NAN,
            Real::INFINITY,
            Real::NEG_INFINITY,
        ] {
            let e = spacing_for_detail(1.0, 0.1, bad).unwrap_err();
            assert!(
                matches!(e, GuidingError::InvalidParameter { name: "detail", .. }),
                "{bad}: {e}"
            );
            assert!(e.to_string().contains("4..=2000"), "{bad}: {e}");
        }
        for edge in [*DETAIL_RANGE.start(), *DETAIL_RANGE.end()] {
            assert_eq!(
                spacing_for_detail(1.0, 1.0, edge).unwrap(),
                (1.0 / edge).min(0.2)
            );
        }
    }

    proptest! {
        #[test]
        fn a_detail_is_accepted_exactly_inside_the_range(
            detail in -10.0f32..3000.0,
            width in 0.01f32..100.0,
            depth in 0.01f32..10.0,
        ) {
            match spacing_for_detail(width, depth, detail) {
                Ok(d) => {
                    prop_assert!(DETAIL_RANGE.contains(&detail));
                    prop_assert_eq!(d, (width / detail).min(depth / 5.0));
                    prop_assert!(d > 0.0 && d <= depth / 5.0);
                }
                Err(_) => prop_assert!(!DETAIL_RANGE.contains(&detail)),
            }
        }
    }
}

/// The reconstructed scene: the frame's footprint and the still-water depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// Frame width in domain units (x extent).
    pub width: Real,
    /// Frame height in domain units (y extent).
    pub height: Real,
    /// Still-water depth (m).
    pub depth: Real,
}

impl Scene {
    /// The scene of `cols × rows` frames `width` wide over water `depth` deep: square pixels
    /// of `width / cols`, so the frame is `rows` of them high.
    pub fn of_frames(width: Real, depth: Real, cols: usize, rows: usize) -> Self {
        Self {
            width,
            height: width / cols as Real * rows as Real,
            depth,
        }
    }

    /// Check every length: finite, positive and at most [`MAX_LENGTH`].
    pub fn validate(&self) -> Result<(), GuidingError> {
        for (name, v) in [
            ("width", self.width),
            ("height", self.height),
            ("depth", self.depth),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= MAX_LENGTH) {
                return Err(GuidingError::InvalidParameter {
                    name,
                    reason: format!("{v} m must be > 0 and at most {MAX_LENGTH} m"),
                });
            }
        }
        Ok(())
    }
}

/// The box the guided fluid is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum FluidBox {
    /// The model's own (the paper's): the open box with generation and extinction for the
    /// multilayer model, a closed box for the baseline.
    #[default]
    Model,
    /// Open sides with generation and extinction ([`emitters`]), whatever the model.
    Open,
    /// Closed walls, no generation or extinction, whatever the model.
    Closed,
}

/// How the target particles move within a video frame's SPH steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum TargetMotion {
    /// From the previous frame's positions to this frame's, linearly in time over the frame's
    /// steps, with the previous frame's velocity, the flow that carried the water from there
    /// to here ([`crate::motion_start`], [`crate::moved_targets`]; a target matched by its id;
    /// one new in this frame, and every target of the first frame, stays in its place with
    /// its own velocity). The targets reach the frame's positions at its end, when the surface
    /// is read, and the position and velocity forces agree on where the water goes, instead
    /// of the position force holding the fluid to a shape that jumps once a frame while the
    /// velocity force moves it on. ARCHITECTURE.md, "Targets that move within a frame", has
    /// the measurements.
    #[default]
    Interpolated,
    /// Each frame's targets held where they are for the whole frame (the paper's).
    Held,
}

/// Parameters of a guided run. `RunParams::for_scene` gives the paper's schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RunParams {
    /// The SPH solver.
    pub sph: WcsphParams,
    /// The guiding forces.
    pub guiding: GuidingParams,
    /// Video frame rate (frames per second). Default 25.
    pub fps: Real,
    /// How a frame is divided into SPH steps. Default [`StepSchedule::default`] (adaptive);
    /// [`StepSchedule::PAPER`] is the paper's 20 iterations per frame.
    pub schedule: StepSchedule,
    /// Largest SPH step while settling (s). Default 0.01 (paper §7.4).
    pub settle_dt: Real,
    /// Velocity damping while settling (1/s). Default 5.
    pub settle_damping: Real,
    /// Settling ends when the kinetic energy per particle is below this (J)…
    pub settle_energy: f64,
    /// …but not before this much simulated time (s). Default 0.5.
    pub settle_min_time: Real,
    /// …and at the latest after this much (s). Default 3.
    pub settle_max_time: Real,
    /// Emission period of the generators (s). Default 0.002 s: in practice after every step, so
    /// the generator strips stay full while the open sides drain.
    pub emitter_period: Real,
    /// Thickness of the generator strips, in particle spacings. Default 3.
    pub generator_width: Real,
    /// Extinction distance beyond the central region, in particle spacings. Default 6.
    pub extinction_distance: Real,
    /// Gain of the level controller (0 = off): each control step moves the generators' fill
    /// height by this fraction of the central level's error. Default 0 (off): measured with
    /// the `wave_follow` example, a gain of 0.5 brought the settled level to the still depth
    /// but made it oscillate by ±8 % of the depth while guiding, and the guided amplitude fell
    /// to 0.1–0.6 of the target's.
    pub level_gain: Real,
    /// Gain of the same controller while settling, every 0.1 s of simulated time.
    pub settle_level_gain: Real,
    /// Largest rate (1/s) of the absorbing layer outside the central region: particles there
    /// relax to the far-field flow by `−k(s) (v − v_far)` with `k = sponge_rate · s²`, `s`
    /// their distance outside the central region over the extinction distance, and `v_far` the
    /// mean horizontal velocity of the frame's surface targets (0 while settling). 0 switches
    /// it off. Default 500 (integrated exactly over each step, so any step length is
    /// stable). Measured with the
    /// `wave_follow` example (d = 0.02, depth 0.1, 2 cm travelling wave): without it the open
    /// sides drain the settled level to 0.072 m (ΔH) and 190 particles per frame are born and
    /// killed; with 500 ΔH is 0.092 m, the guided surface's mean is 0.101 m (the still depth),
    /// 20 particles per frame are born and killed, and the shape follows as well (correlation
    /// 0.995–0.998, amplitude ratio 0.82–0.86 in both).
    pub sponge_rate: Real,
    /// Time constant (s) of the far-field flow `v_far` the absorbing layer relaxes to: an
    /// exponential moving average of the frames' mean surface-target velocity, started at the
    /// first guided frame's ([`far_field_update`]), so a steady current passes unchanged and
    /// the back-and-forth mean of sloshing water is smoothed instead of being pumped through
    /// the open sides. 0 = the current frame's mean alone. Default 0.25 s, measured with
    /// `cargo xtask validate --only sloshing --no-baselines --far-field-time T` (level-removed
    /// surface error / holes per frame / interior voids): T = 0: 0.915σ / 9.0 / 0.07 %,
    /// 0.1: 0.534σ / 0.7 / 0.05 %, **0.25: 0.444σ / 4.2 / 0.12 %**, 0.5: 0.450σ / 19.5 / 0.30 %,
    /// 1: 0.472σ / 79.6 / 0.50 %, 2: 0.491σ / 154 / 0.65 %, 5: 0.524σ / 254 / 0.80 %; the ball
    /// drop and the analytic and degraded scenes are unchanged (0.239σ → 0.241σ, 0.357σ).
    pub far_field_time: Real,
    /// Simulated time (s) of the damped start of [`GuidedRun::settle_into`]: the fluid filled in
    /// the first frame's shape is guided by the first frame's targets with `settle_damping`
    /// for this long (whole frames, rounded up).
    pub start_time: Real,
    /// The box: the model's own by default ([`FluidBox::Model`]); the other kinds separate
    /// what the open sides cost from what the model does (issue 33).
    pub fluid_box: FluidBox,
    /// How the targets move within a frame. Default [`TargetMotion::Interpolated`].
    pub target_motion: TargetMotion,
}

impl RunParams {
    /// Whether the fluid is in the open box with generation and extinction.
    pub fn open_box(&self) -> bool {
        match self.fluid_box {
            FluidBox::Model => matches!(self.guiding.model, GuidingModel::Multilayer),
            FluidBox::Open => true,
            FluidBox::Closed => false,
        }
    }

    /// The surface height of `fluid` (e.g. a copy of [`GuidedRun::fluid`] taken after a frame,
    /// so that the map is made while the next frame is guided) on a `cols × rows` pixel grid of
    /// pixel size `dx` (NaN where there is no fluid): the colour field's 0.5 iso-surface along
    /// each column, with these parameters' particle mass and support radius.
    pub fn surface_map(&self, fluid: &FluidParticles, cols: usize, rows: usize, dx: Real) -> Grid2 {
        let sph = &self.sph;
        fluid_surface_map(
            fluid,
            sph.particle_mass(),
            sph.support_radius,
            sph.spacing,
            cols,
            rows,
            dx,
            sph.parallel,
        )
    }

    /// Tracking fidelity of a surface map against the surface layer of the frame's `targets`,
    /// over the targets at least two spacings inside the footprint (the validation's border).
    pub fn tracking(&self, surface: &Grid2, targets: &TargetParticles) -> Option<Tracking> {
        tracking_fidelity(surface, targets, 2.0 * self.sph.spacing)
    }

    /// The paper's schedule for a scene at particle spacing `spacing`.
    pub fn for_scene(scene: &Scene, spacing: Real) -> Self {
        let mut sph = WcsphParams::for_spacing(spacing, scene.depth);
        // DFSPH, the pipeline's solver since 2026-12-17: equal or better fidelity than the
        // paper's WCSPH on the validation scenes at about a third of the guided time
        // (ARCHITECTURE.md, "Pressure solver of the guided run").
        sph.pressure_solver = PressureSolver::Dfsph(sph_core::DfsphParams::default());
        // Twice sph-core's artificial viscosity (μ = ρ₀ α c d / 10 with α = 0.2): the guided
        // surface tracks its targets better with it, measured in ARCHITECTURE.md ("Viscosity").
        sph.set_viscosity_factor(0.2);
        // The guided fluid follows targets of up to MAX_TARGET_SPEED (a river filmed 100 m
        // wide over the default 0.1 m of depth flows faster than that depth's speed of sound):
        // a blow-up is what goes beyond twice the fastest target accepted.
        sph.unstable_speed = sph.speed_of_sound.max(2.0 * crate::MAX_TARGET_SPEED);
        let mass = sph.particle_mass() as f64;
        Self {
            sph,
            guiding: GuidingParams::default(),
            fps: 25.0,
            schedule: StepSchedule::default(),
            settle_dt: 0.01,
            settle_damping: 5.0,
            // ½ m v² with v = 1 % of the shallow-water wave speed.
            settle_energy: 0.5
                * mass
                * (0.01 * (f64::from(GRAVITY) * scene.depth as f64).sqrt()).powi(2),
            settle_min_time: 0.5,
            settle_max_time: 3.0,
            emitter_period: 0.002,
            generator_width: 3.0,
            extinction_distance: 6.0,
            level_gain: 0.0,
            settle_level_gain: 0.0,
            sponge_rate: 500.0,
            far_field_time: 0.25,
            start_time: 0.2,
            fluid_box: FluidBox::Model,
            target_motion: TargetMotion::Interpolated,
        }
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), GuidingError> {
        self.sph.validate()?;
        self.guiding.validate()?;
        let bad = |name, reason: &str| {
            Err(GuidingError::InvalidParameter {
                name,
                reason: reason.into(),
            })
        };
        if !FPS_RANGE.contains(&self.fps) {
            return bad(
                "fps",
                &format!(
                    "{} is outside {}..={} frames per second",
                    self.fps,
                    FPS_RANGE.start(),
                    FPS_RANGE.end()
                ),
            );
        }
        self.schedule.validate()?;
        if !(self.settle_dt.is_finite() && self.settle_dt > 0.0) {
            return bad("settle_dt", "must be > 0");
        }
        if !(self.settle_max_time <= MAX_SETTLE_TIME
            && self.settle_max_time >= self.settle_min_time
            && self.settle_min_time >= 0.0)
        {
            return bad(
                "settle_max_time",
                &format!("must be in settle_min_time..={MAX_SETTLE_TIME} s, settle_min_time >= 0"),
            );
        }
        if !(0.0..=MAX_SETTLE_TIME).contains(&self.far_field_time) {
            return bad(
                "far_field_time",
                &format!("{} is outside 0..={MAX_SETTLE_TIME} s", self.far_field_time),
            );
        }
        if !(self.start_time.is_finite() && self.start_time >= 0.0) {
            return bad("start_time", "must be finite and >= 0");
        }
        Ok(())
    }

    /// An upper estimate of the fluid particles a run of `scene` holds, for memory checks
    /// before any work: the frame's footprint plus, for the open box of the multilayer model,
    /// the generator strips, the extinction band and one spacing of slack on every side, filled
    /// to 1.2 × the still depth.
    pub fn estimate_fluid_particles(&self, scene: &Scene) -> usize {
        let d = self.sph.spacing as f64;
        let band = if self.open_box() {
            2.0 * (self.generator_width + self.extinction_distance + 1.0) as f64 * d
        } else {
            0.0
        };
        let estimate = ((scene.width as f64 + band) / d).ceil()
            * ((scene.height as f64 + band) / d).ceil()
            * (1.2 * scene.depth as f64 / d).ceil();
        if estimate.is_finite() && estimate < usize::MAX as f64 {
            estimate as usize
        } else {
            usize::MAX
        }
    }

    /// About how many SPH steps one video frame takes, for the work estimate shown before a
    /// run: the frame (or, with the fixed schedule, each guiding iteration) split into steps of
    /// at most `cfl · d / c` for WCSPH (the still-water speed of sound; moving water takes a
    /// few more), and for DFSPH into steps of the schedule's length (the flow's CFL step is
    /// longer at the speeds of water waves). 4 for the defaults at 25 fps; 80 for WCSPH with
    /// the paper's schedule at d = 0.02 m, depth 0.1 m. Saturates instead of overflowing.
    pub fn estimate_steps_per_frame(&self) -> u64 {
        let (interval, intervals) = match self.schedule {
            StepSchedule::Adaptive { max_step } => (f64::from(max_step), 1.0),
            StepSchedule::Fixed {
                iterations_per_frame,
            } => (f64::from(self.iteration_dt()), iterations_per_frame as f64),
        };
        let frame = f64::from(1.0 / self.fps);
        let per_interval = |dt: f64, length: f64| (length / dt - 1e-9).ceil().max(1.0);
        let step = match self.sph.pressure_solver {
            PressureSolver::Dfsph(_) => interval,
            _ => f64::from(self.sph.cfl * self.sph.spacing / self.sph.speed_of_sound).min(interval),
        };
        let steps = match self.schedule {
            StepSchedule::Adaptive { .. } => per_interval(step, frame),
            StepSchedule::Fixed { .. } => per_interval(step, interval) * intervals,
        };
        if steps.is_finite() && steps < u64::MAX as f64 {
            steps as u64
        } else {
            u64::MAX
        }
    }

    /// The step of the multilayer target copies ([`GuidingParams::layer_step`] at this run's
    /// spacing and support radius).
    pub fn layer_step_length(&self) -> Real {
        self.guiding
            .layer_step
            .length(self.sph.spacing, self.sph.support_radius)
    }

    /// The length of a guiding interval, within which the guiding accelerations are held: the
    /// fixed schedule's iteration `1 / (fps · iterations_per_frame)` (0.002 s for the paper's),
    /// the adaptive schedule's `max_step`.
    pub fn iteration_dt(&self) -> Real {
        match self.schedule {
            StepSchedule::Adaptive { max_step } => max_step,
            StepSchedule::Fixed {
                iterations_per_frame,
            } => 1.0 / (self.fps * iterations_per_frame as Real),
        }
    }
}

/// One frame's surface input: SfS heights (absolute z) and the 3D surface velocity.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceFrame {
    /// Surface height (m), absolute.
    pub height: Grid2,
    /// Horizontal velocity along x (m/s).
    pub u: Grid2,
    /// Horizontal velocity along y (m/s).
    pub v: Grid2,
    /// Vertical velocity (m/s), e.g. from [`crate::vertical_velocity`].
    pub w: Grid2,
}

/// What settling did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleReport {
    /// SPH steps taken.
    pub steps: usize,
    /// Simulated time (s).
    pub time: Real,
    /// Kinetic energy per particle at the end (J).
    pub energy_per_particle: f64,
    /// `ΔH` of eq. 3 (m): half a spacing above the settled free surface of the central region.
    pub delta_h: Real,
    /// Particles at the end.
    pub particles: usize,
}

/// What one guided frame did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameReport {
    /// SPH steps (CFL substeps of the iterations).
    pub steps: usize,
    /// Particles generated.
    pub born: usize,
    /// Particles removed by extinction.
    pub died: usize,
    /// Particles at the end of the frame.
    pub particles: usize,
    /// Target particles used.
    pub targets: usize,
    /// DFSPH only: Jacobi iterations of the constant-density solves, summed over the steps.
    pub density_iterations: u64,
    /// DFSPH only: Jacobi iterations of the divergence-free solves, summed over the steps.
    pub divergence_iterations: u64,
    /// Steps that rebuilt the neighbour lists (all of them without a Verlet skin).
    pub neighbour_rebuilds: u64,
}

/// A guided reconstruction in progress.
#[derive(Debug)]
pub struct GuidedRun {
    scene: Scene,
    params: RunParams,
    sim: Simulation,
    emitters: Option<Emitters>,
    delta_h: Option<Real>,
    workspace: GuidingWorkspace,
    external: Vec<Vec3>,
    /// The accelerations of one guided step: `external` plus the absorbing layer's.
    step_external: Vec<Vec3>,
    /// The far-field flow the absorbing layer relaxes to: the mean horizontal velocity of the
    /// current frame's surface targets (zero while settling), averaged over
    /// `far_field_time`; `None` before the first guided frame.
    far_velocity: Option<Vec3>,
    /// The last guided frame's targets, where [`TargetMotion::Interpolated`] starts the next
    /// (kept only then).
    previous_targets: Option<TargetParticles>,
    /// The targets at their place within the frame, a buffer reused from step to step.
    moving_targets: TargetParticles,
}

/// One frame of the far-field flow's moving average: `previous` moved towards this frame's
/// mean target velocity `mean` with time constant `time` (s) at `fps` frames per second; the
/// first frame (`previous = None`) or `time = 0` takes `mean` as it is.
pub fn far_field_update(previous: Option<Vec3>, mean: Vec3, fps: Real, time: Real) -> Vec3 {
    match previous {
        Some(far) if time > 0.0 => {
            let w = 1.0 - (-1.0 / (fps * time)).exp();
            far + w * (mean - far)
        }
        _ => mean,
    }
}

impl GuidedRun {
    /// Fill the scene with fluid at rest: the open box with generators for the multilayer
    /// model, a closed box for the baseline (unless [`RunParams::fluid_box`] says otherwise).
    pub fn new(scene: Scene, params: RunParams) -> Result<Self, GuidingError> {
        Self::with_obstacles(scene, params, Vec::new())
    }

    /// [`GuidedRun::new`] with solid obstacles in the water (the paper's application scenes:
    /// reconstructed water re-simulated around new geometry). Fluid is not placed inside them.
    pub fn with_obstacles(
        scene: Scene,
        params: RunParams,
        obstacles: Vec<Obstacle>,
    ) -> Result<Self, GuidingError> {
        params.validate()?;
        scene.validate()?;
        let d = params.sph.spacing;
        for (name, v) in [
            ("width", scene.width),
            ("height", scene.height),
            ("depth", scene.depth),
        ] {
            if !(v.is_finite() && v >= d) {
                return Err(GuidingError::InvalidParameter {
                    name,
                    reason: format!("{v} must be at least one particle spacing ({d})"),
                });
            }
        }
        let (ni, nj) = target_sites(scene.width, scene.height, d);
        let layers = (scene.depth / d).round().max(1.0) as usize;
        let (sim, emitters) = if params.open_box() {
            let mut ep = EmitterParams::for_region(
                [0.0, 0.0],
                [ni as Real * d, nj as Real * d],
                layers as Real * d,
                d,
            );
            ep.period = params.emitter_period;
            ep.generator_width = params.generator_width * d;
            ep.extinction_distance = params.extinction_distance * d;
            let emitters = Emitters::new(ep)?;
            let mut sim = Simulation::new(params.sph, emitters.domain(), obstacles)?;
            emitters.fill(&mut sim)?;
            (sim, Some(emitters))
        } else {
            let max = Vec3::new(ni as Real * d, nj as Real * d, 4.0 * scene.depth);
            let mut sim = Simulation::new(
                params.sph,
                Domain::new(Vec3::zeros(), max, SideWalls::CLOSED)?,
                obstacles,
            )?;
            for p in lattice_block(Vec3::zeros(), [ni, nj, layers], d) {
                if !sim.obstacles().iter().any(|o| o.contains(&p)) {
                    sim.add_particle(p, Vec3::zeros())?;
                }
            }
            (sim, None)
        };
        Ok(Self {
            scene,
            params,
            sim,
            emitters,
            delta_h: None,
            workspace: GuidingWorkspace::default(),
            external: Vec::new(),
            step_external: Vec::new(),
            far_velocity: None,
            previous_targets: None,
            moving_targets: TargetParticles::default(),
        })
    }

    /// The simulation (fluid particles, boundary, time).
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// The fluid particles.
    pub fn fluid(&self) -> &FluidParticles {
        &self.sim.fluid
    }

    /// The emitters, for the multilayer model.
    pub fn emitters(&self) -> Option<&Emitters> {
        self.emitters.as_ref()
    }

    /// Mutable access to the simulation (e.g. to drop tagged particles in for an experiment).
    pub fn simulation_mut(&mut self) -> &mut Simulation {
        &mut self.sim
    }

    /// The parameters.
    pub fn params(&self) -> &RunParams {
        &self.params
    }

    /// `ΔH` (eq. 3), known after [`GuidedRun::settle`].
    pub fn delta_h(&self) -> Option<Real> {
        self.delta_h
    }

    fn emit_and_extinguish(&mut self) -> Result<(usize, usize), GuidingError> {
        match &mut self.emitters {
            Some(e) => {
                let born = e.emit(&mut self.sim)?;
                let died = e.extinguish(&mut self.sim);
                Ok((born, died))
            }
            None => Ok((0, 0)),
        }
    }

    /// The central region's water level (median over the site columns of the top particle
    /// centre, + half a spacing) and the kinetic energy per particle there.
    fn central_state(&self) -> (Real, f64) {
        let d = self.params.sph.spacing;
        let (ni, nj) = target_sites(self.scene.width, self.scene.height, d);
        let mut top = vec![Real::NEG_INFINITY; ni * nj];
        let (mut energy, mut n) = (0.0f64, 0usize);
        let m = self.sim.particle_mass() as f64;
        for (x, v) in self
            .sim
            .fluid
            .positions
            .iter()
            .zip(&self.sim.fluid.velocities)
        {
            let (i, j) = ((x.x / d).floor(), (x.y / d).floor());
            if i >= 0.0 && j >= 0.0 && (i as usize) < ni && (j as usize) < nj {
                let c = j as usize * ni + i as usize;
                top[c] = top[c].max(x.z);
                energy += 0.5 * m * v.norm_squared() as f64;
                n += 1;
            }
        }
        let mut filled: Vec<Real> = top.into_iter().filter(|z| z.is_finite()).collect();
        filled.sort_by(Real::total_cmp);
        let median = filled.get(filled.len() / 2).copied().unwrap_or(0.0);
        (median + 0.5 * d, energy / n.max(1) as f64)
    }

    fn sponge_active(&self) -> bool {
        self.params.sponge_rate > 0.0 && self.emitters.is_some()
    }

    /// Add the absorbing layer's relaxation toward the far-field flow to `out` (one entry per
    /// particle) for a step of at most `max_dt`: outside the central region the
    /// water relaxes to the far-field flow, so the layer absorbs the drainage of a still scene
    /// and lets a current pass. The rate `k = sponge_rate · s²` is integrated exactly over
    /// `max_dt`, `a = −(1 − e^{−k Δt}) (v − v_far) / Δt`, so that no step length makes it
    /// overshoot (explicitly, `k Δt > 2` would: 500/s at 0.004 s).
    fn add_sponge(&self, max_dt: Real, out: &mut [Vec3]) {
        let Some(em) = &self.emitters else { return };
        let ep = *em.params();
        let rate = self.params.sponge_rate;
        let far = self.far_velocity.unwrap_or_else(Vec3::zeros);
        for ((a, x), v) in out
            .iter_mut()
            .zip(&self.sim.fluid.positions)
            .zip(&self.sim.fluid.velocities)
        {
            let s = (ep.distance_outside(x) / ep.extinction_distance).min(1.0);
            if s > 0.0 {
                *a -= (1.0 - (-rate * s * s * max_dt).exp()) / max_dt * (v - far);
            }
        }
    }

    /// One step of the level controller: move the generators' fill height by half the
    /// central region's level error (the open sides drain, the guidance pulls water in).
    fn control_level(&mut self, level: Real, gain: Real) -> Result<(), GuidingError> {
        let depth = self.scene.depth;
        if let Some(em) = &mut self.emitters {
            let fill =
                (em.params().fill_height + gain * (depth - level)).clamp(0.5 * depth, 2.5 * depth);
            em.set_fill_height(fill)?;
        }
        Ok(())
    }

    /// Pure SPH (with generation and extinction) with the large step and velocity damping
    /// until equilibrium; then `ΔH` from eq. 3.
    ///
    /// In the open box the sides drain; the absorbing layer outside the central region
    /// ([`RunParams::sponge_rate`]) holds the level. An optional level controller
    /// ([`RunParams::settle_level_gain`], off by default) can also move the generators' fill
    /// height by the remaining level error every 0.1 s of simulated time. Equilibrium is
    /// declared when the level is within a quarter spacing of the depth (only when the
    /// controller is on) and either the central
    /// region's kinetic energy per particle is below `settle_energy` or its level moved less
    /// than a tenth of a spacing in the last 0.5 s, after `settle_min_time`; or at
    /// `settle_max_time`.
    pub fn settle(&mut self) -> Result<SettleReport, GuidingError> {
        let p = self.params;
        let d = p.sph.spacing;
        self.sim.set_velocity_damping(p.settle_damping)?;
        let start = self.sim.time();
        let mut next_control = start + 0.1;
        let mut steps = 0;
        // The level every 0.1 s, to see when it has stopped moving.
        let mut levels: Vec<Real> = Vec::new();
        let energy = loop {
            if self.sponge_active() {
                let mut ext = std::mem::take(&mut self.external);
                ext.clear();
                ext.resize(self.sim.fluid.len(), Vec3::zeros());
                self.add_sponge(p.settle_dt, &mut ext);
                self.sim.step(p.settle_dt, Some(&ext))?;
                self.external = ext;
            } else {
                self.sim.step(p.settle_dt, None)?;
            }
            steps += 1;
            self.emit_and_extinguish()?;
            let (level, e) = self.central_state();
            if self.sim.time() >= next_control {
                next_control += 0.1;
                self.control_level(level, p.settle_level_gain)?;
                levels.push(level);
            }
            let t = (self.sim.time() - start) as Real;
            let level_ok =
                p.settle_level_gain == 0.0 || (level - self.scene.depth).abs() < 0.25 * d;
            // Steady: the level moved less than a tenth of a spacing over the last 0.5 s (the
            // open sides keep a slow drainage flow going, so the energy alone may never drop).
            let steady = levels.len() > 5
                && (levels[levels.len() - 1] - levels[levels.len() - 6]).abs() < 0.1 * d;
            if (t >= p.settle_min_time && level_ok && (e < p.settle_energy || steady))
                || t >= p.settle_max_time
            {
                break e;
            }
        };
        self.sim.set_velocity_damping(0.0)?;
        // Eq. 3: ΔH ≥ max z_i(t = 0), "slightly larger". The settled free surface is the
        // median of the central columns' top particles + half a spacing (robust to a stray
        // particle); ΔH is half a spacing above it. Measured with the `wave_follow` example
        // (d = 0.02, a 2 cm travelling wave): target layer at the top particle centres →
        // guided amplitude 0.50 of the target's, at the surface → 0.75, half a spacing above
        // → 0.87 (correlation 0.999). The guided surface ends about half a spacing above the
        // target layer, where α_g lets the fluid cover the targets.
        let delta_h = self.central_state().0 + 0.5 * d;
        self.delta_h = Some(delta_h);
        Ok(SettleReport {
            steps,
            time: (self.sim.time() - start) as Real,
            energy_per_particle: energy,
            delta_h,
            particles: self.sim.fluid.len(),
        })
    }

    /// Start in the first frame's shape instead of a flat settle (multilayer model): `ΔH` is
    /// set from the generators' still level (`ΔH = fill height − d/2`, so the top particle
    /// centres of the flat fill lie on the target layer, eq. 3's `ΔH ≥ max z_i`), the central
    /// region is refilled column by column up to the first frame's surface target layer at
    /// rest and in hydrostatic equilibrium (see [`hydrostatic_column`]), and the fluid is
    /// guided by `first`'s targets with velocity damping `settle_damping` for `start_time`.
    /// The baseline keeps its flat [`GuidedRun::settle`] (its `ΔH` offsets are relative to
    /// the settled surface).
    pub fn settle_into(&mut self, first: &SurfaceFrame) -> Result<SettleReport, GuidingError> {
        if !matches!(self.params.guiding.model, GuidingModel::Multilayer) {
            return self.settle();
        }
        self.delta_h = Some(self.still_level());
        let targets = self.targets(first)?;
        self.settle_into_targets(&targets)
    }

    /// `ΔH` of a run started with [`GuidedRun::settle_into`]: half a spacing below the
    /// generators' fill height (the still depth for a run without emitters), so the top
    /// particle centres of the flat fill lie on the surface target layer of a flat frame.
    pub fn still_level(&self) -> Real {
        let fill = self
            .emitters
            .as_ref()
            .map_or(self.scene.depth, |e| e.params().fill_height);
        fill - 0.5 * self.params.sph.spacing
    }

    /// [`GuidedRun::settle_into`] from the first frame's target particles themselves (e.g.
    /// read back from a file, whose surface layer sits at [`GuidedRun::still_level`] plus the
    /// frame's height anomaly): `ΔH` is set to the still level, the central region is filled
    /// up to `targets`' surface layer and guided by them for `start_time`. The baseline
    /// settles flat ([`GuidedRun::settle`]).
    pub fn settle_into_targets(
        &mut self,
        targets: &TargetParticles,
    ) -> Result<SettleReport, GuidingError> {
        if !matches!(self.params.guiding.model, GuidingModel::Multilayer) {
            return self.settle();
        }
        let p = self.params;
        let delta_h = self.still_level();
        self.delta_h = Some(delta_h);
        self.fill_in_shape(targets)?;
        let start = self.sim.time();
        self.sim.set_velocity_damping(p.settle_damping)?;
        let frames = (p.start_time * p.fps - 1e-3).ceil().max(0.0) as usize;
        let mut steps = 0;
        for _ in 0..frames {
            steps += self.advance_frame(targets)?.steps;
        }
        self.sim.set_velocity_damping(0.0)?;
        let (_, energy) = self.central_state();
        Ok(SettleReport {
            steps,
            time: (self.sim.time() - start) as Real,
            energy_per_particle: energy,
            delta_h,
            particles: self.sim.fluid.len(),
        })
    }

    /// Replace the central region's fluid by columns under the surface targets (layer 0):
    /// each column's top particle centre on its target, the rest hydrostatically compressed
    /// below it, at rest; no fluid inside obstacles.
    fn fill_in_shape(&mut self, targets: &TargetParticles) -> Result<(), GuidingError> {
        let Some(em) = &self.emitters else {
            return Ok(());
        };
        let ep = *em.params();
        self.sim
            .fluid
            .retain(|_, x, _| ep.distance_outside(x) > 0.0);
        let sph = self.params.sph;
        let g = -sph.gravity.z;
        for (t, _) in targets
            .positions
            .iter()
            .zip(&targets.layers)
            .filter(|(_, l)| **l == 0)
        {
            for z in hydrostatic_column(t.z, &sph, g) {
                let x = Vec3::new(t.x, t.y, z);
                if !self.sim.obstacles().iter().any(|o| o.contains(&x)) {
                    self.sim.add_particle(x, Vec3::zeros())?;
                }
            }
        }
        Ok(())
    }

    /// Tracking fidelity of a surface map of this run (e.g. [`GuidedRun::surface_map`] after
    /// [`GuidedRun::advance_frame`]) against the surface layer of the frame's `targets`, over
    /// the targets at least two spacings inside the footprint (the validation's border).
    pub fn tracking(&self, surface: &Grid2, targets: &TargetParticles) -> Option<Tracking> {
        self.params.tracking(surface, targets)
    }

    /// The target particles for one frame: eq. 11 amendment of the horizontal flow, the
    /// surface layer at `ΔH + (H − mean H)`, and for the multilayer model the copies below it
    /// (eqs. 4–5). For the baseline, one layer at `ΔH + delta_h`.
    ///
    /// # Errors
    /// [`GuidingError::NotSettled`] before [`GuidedRun::settle`].
    pub fn targets(&self, frame: &SurfaceFrame) -> Result<TargetParticles, GuidingError> {
        let delta_h = self.delta_h.ok_or(GuidingError::NotSettled)?;
        let d = self.params.sph.spacing;
        match self.params.guiding.model {
            GuidingModel::Multilayer => {
                let (mut u, mut v) = (frame.u.clone(), frame.v.clone());
                amend_velocities(&mut u, &mut v, self.params.guiding.amend_threshold);
                let surface = surface_targets(&frame.height, &u, &v, &frame.w, d, delta_h)?;
                Ok(target_layers(&surface, d, self.params.layer_step_length()))
            }
            GuidingModel::Nie2019 { delta_h: offset } => {
                // Vertical guidance only: the horizontal flow is not used.
                let zero = Grid2::constant(frame.u.cols, frame.u.rows, frame.u.dx, 0.0);
                surface_targets(&frame.height, &zero, &zero, &frame.w, d, delta_h + offset)
            }
        }
    }

    /// The guiding accelerations of `targets` on the fluid as it is now, into `self.external`.
    fn update_guiding(&mut self, targets: &TargetParticles) -> Result<(), GuidingError> {
        guiding_accelerations(
            &self.sim.fluid,
            targets,
            &self.params.sph,
            &self.params.guiding,
            &mut self.workspace,
            &mut self.external,
        )
    }

    /// Where each of `targets` starts the frame under [`TargetMotion::Interpolated`]
    /// ([`crate::motion_start`] from the previous frame's). `None` on the first guided frame,
    /// and when the targets are held (no previous frame is kept then).
    fn motion_start(&self, targets: &TargetParticles) -> Option<TargetParticles> {
        let previous = self.previous_targets.as_ref()?;
        Some(crate::motion_start(previous, targets))
    }

    /// [`Self::update_guiding`] with the targets moved `progress` (0 at the frame's start, 1
    /// at its end) of the way from `start` to their positions; `targets` as they are without a
    /// start.
    fn update_guiding_moving(
        &mut self,
        targets: &TargetParticles,
        start: Option<&TargetParticles>,
        progress: Real,
    ) -> Result<(), GuidingError> {
        let Some(start) = start else {
            return self.update_guiding(targets);
        };
        let mut moving = std::mem::take(&mut self.moving_targets);
        crate::moved_targets(start, targets, progress, &mut moving);
        let result = self.update_guiding(&moving);
        self.moving_targets = moving;
        result
    }

    /// One SPH step of at most `max_dt` with the held guiding accelerations plus the
    /// absorbing layer's, which follows the current velocities.
    fn guided_step(&mut self, max_dt: Real, report: &mut FrameReport) -> Result<(), GuidingError> {
        let info = if self.sponge_active() {
            // The held guiding part plus the absorbing part of the current velocities, in a
            // buffer reused from step to step.
            let mut total = std::mem::take(&mut self.step_external);
            total.clone_from(&self.external);
            self.add_sponge(max_dt, &mut total);
            let info = self.sim.step(max_dt, Some(&total));
            self.step_external = total;
            info?
        } else {
            self.sim.step(max_dt, Some(&self.external))?
        };
        report.steps += 1;
        report.density_iterations += u64::from(info.density_solve.iterations);
        report.divergence_iterations += u64::from(info.divergence_solve.iterations);
        report.neighbour_rebuilds += u64::from(info.neighbours_rebuilt);
        if info.reordered {
            let order = self.sim.last_reorder();
            self.external = order.iter().map(|&i| self.external[i as usize]).collect();
        }
        Ok(())
    }

    /// Guide the fluid through one video frame with `targets`, in the steps of
    /// [`RunParams::schedule`], with generation and extinction after every step (adaptive) or
    /// guiding iteration (fixed).
    pub fn advance_frame(
        &mut self,
        targets: &TargetParticles,
    ) -> Result<FrameReport, GuidingError> {
        if self.delta_h.is_none() {
            return Err(GuidingError::NotSettled);
        }
        let p = self.params;
        let mut report = FrameReport {
            targets: targets.len(),
            ..FrameReport::default()
        };
        let (mut sum, mut n) = (Vec3::zeros(), 0usize);
        for (v, &layer) in targets.velocities.iter().zip(&targets.layers) {
            if layer == 0 {
                sum += Vec3::new(v.x, v.y, 0.0);
                n += 1;
            }
        }
        let mean = if n > 0 {
            sum / n as Real
        } else {
            Vec3::zeros()
        };
        self.far_velocity = Some(far_field_update(
            self.far_velocity,
            mean,
            p.fps,
            p.far_field_time,
        ));
        let frame_start = self.sim.time();
        let frame_time = 1.0 / f64::from(p.fps);
        let start = self.motion_start(targets);
        match p.schedule {
            StepSchedule::Fixed {
                iterations_per_frame,
            } => {
                for _ in 0..iterations_per_frame {
                    let end = self.sim.time() + p.iteration_dt() as f64;
                    let progress = ((end - frame_start) / frame_time) as Real;
                    self.update_guiding_moving(targets, start.as_ref(), progress)?;
                    while self.sim.time() < end - 1e-9 {
                        let remaining = (end - self.sim.time()) as Real;
                        self.guided_step(remaining, &mut report)?;
                    }
                    let (born, died) = self.emit_and_extinguish()?;
                    report.born += born;
                    report.died += died;
                }
            }
            StepSchedule::Adaptive { max_step } => {
                let end = self.sim.time() + 1.0 / f64::from(p.fps);
                while self.sim.time() < end - 1e-9 {
                    // What is left of the frame in equal steps of at most `max_step`, so the
                    // frame does not end on a sliver (the solver may still shorten a step).
                    let remaining = end - self.sim.time();
                    let left = (remaining / f64::from(max_step) - 1e-6).ceil().max(1.0);
                    let step_end = self.sim.time() + remaining / left;
                    let progress = ((step_end - frame_start) / frame_time) as Real;
                    self.update_guiding_moving(targets, start.as_ref(), progress)?;
                    self.guided_step((remaining / left) as Real, &mut report)?;
                    let (born, died) = self.emit_and_extinguish()?;
                    report.born += born;
                    report.died += died;
                }
            }
        }
        if p.target_motion == TargetMotion::Interpolated {
            match &mut self.previous_targets {
                Some(previous) => previous.clone_from(targets),
                None => self.previous_targets = Some(targets.clone()),
            }
        }
        let (level, _) = self.central_state();
        self.control_level(level, p.level_gain)?;
        report.particles = self.sim.fluid.len();
        Ok(report)
    }

    /// The fluid's surface height on a `cols × rows` pixel grid of pixel size `dx` (NaN where
    /// there is no fluid): the colour field's 0.5 iso-surface along each column.
    pub fn surface_map(&self, cols: usize, rows: usize, dx: Real) -> Grid2 {
        self.params.surface_map(&self.sim.fluid, cols, rows, dx)
    }
}

/// Heights of the particles of one fluid column at rest whose top particle centre is at
/// `top` (m): from half a spacing above the floor up, spaced by `d ρ₀/ρ(z)` with the Tait
/// density of the hydrostatic pressure `ρ(z) = ρ₀ (1 + ρ₀ g (top + d/2 − z)/B)^{1/γ}`, so the
/// column starts at its equilibrium compression; the (up to) three top gaps share the
/// remainder to `top` evenly, each within ±1/6 of a spacing of `d`. A column lower than one
/// spacing holds a single particle at `d/2`.
pub fn hydrostatic_column(top: Real, sph: &WcsphParams, gravity: Real) -> Vec<Real> {
    let d = sph.spacing;
    let (rho0, b) = (sph.rest_density, sph.stiffness());
    let surface = top + 0.5 * d;
    let compressed_gap = |z: Real| {
        let ratio = (1.0 + rho0 * gravity * (surface - z).max(0.0) / b).powf(1.0 / sph.gamma);
        d / ratio
    };
    let mut zs = vec![0.5 * d];
    if top <= 0.5 * d {
        return zs;
    }
    let gaps = ((top - 0.5 * d) / d).round().max(1.0) as usize;
    let shared = gaps.min(3);
    for _ in 0..gaps - shared {
        let z = *zs.last().expect("non-empty");
        zs.push(z + compressed_gap(z + 0.5 * d));
    }
    let base = *zs.last().expect("non-empty");
    for k in 1..=shared {
        zs.push(base + (top - base) * k as Real / shared as Real);
    }
    zs
}

/// Guide a whole sequence: settle into the first frame's shape ([`GuidedRun::settle_into`]), then one [`GuidedRun::advance_frame`] per surface frame.
/// Returns the settling report and, per frame, its report and the fluid's surface map on the
/// frames' pixel grid.
pub fn guide(
    scene: Scene,
    params: RunParams,
    frames: &[SurfaceFrame],
) -> Result<(SettleReport, Vec<(FrameReport, Grid2)>), GuidingError> {
    let mut run = GuidedRun::new(scene, params)?;
    let settle = match frames.first() {
        Some(first) => run.settle_into(first)?,
        None => run.settle()?,
    };
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        let targets = run.targets(f)?;
        let report = run.advance_frame(&targets)?;
        out.push((
            report,
            run.surface_map(f.height.cols, f.height.rows, f.height.dx),
        ));
    }
    Ok((settle, out))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_far_field_keeps_a_current_and_smooths_sloshing() {
        let (fps, time) = (25.0, 0.25);
        let current = Vec3::new(0.2, -0.1, 0.0);
        let mut far = None;
        for _ in 0..50 {
            far = Some(far_field_update(far, current, fps, time));
        }
        assert_eq!(far, Some(current));
        // A mean that swings ±0.3 m/s with a 1 s period (the sloshing tank's first mode).
        let swing = |k: usize| Vec3::x() * 0.3 * (std::f32::consts::TAU * k as f32 / fps).sin();
        let (mut far, mut peak) = (None, 0.0f32);
        for k in 0..200 {
            let v = far_field_update(far, swing(k), fps, time);
            if k >= 100 {
                peak = peak.max(v.x.abs());
            }
            far = Some(v);
        }
        // A first-order low-pass at ωτ = π/2: gain 1/√(1 + (π/2)²) ≈ 0.54.
        assert!(peak > 0.12 && peak < 0.2, "{peak}");
        assert_eq!(
            far_field_update(Some(current), swing(5), fps, 0.0),
            swing(5)
        );
    }

    /// The box follows the model unless the parameters say otherwise: generators and
    /// extinction exactly when the box is open, and the memory estimate counts their band.
    #[test]
    fn the_fluid_box_decides_generation_and_extinction() {
        let scene = Scene {
            width: 0.3,
            height: 0.2,
            depth: 0.06,
        };
        let baseline = GuidingModel::Nie2019 { delta_h: 0.0 };
        for (model, fluid_box, open) in [
            (GuidingModel::Multilayer, FluidBox::Model, true),
            (baseline, FluidBox::Model, false),
            (GuidingModel::Multilayer, FluidBox::Closed, false),
            (baseline, FluidBox::Open, true),
        ] {
            let mut params = RunParams::for_scene(&scene, 0.02);
            params.guiding.model = model;
            params.fluid_box = fluid_box;
            assert_eq!(params.open_box(), open);
            let run = GuidedRun::new(scene, params).unwrap();
            assert_eq!(run.emitters().is_some(), open, "{model:?}, {fluid_box:?}");
            let estimate = params.estimate_fluid_particles(&scene);
            assert!(
                run.fluid().len() <= estimate,
                "{} > {estimate}",
                run.fluid().len()
            );
        }
    }

    #[test]
    fn the_guided_speed_of_sound_keeps_the_hydrostatic_compression_under_one_percent() {
        for depth in [0.02, 0.1, 0.5, 3.0] {
            for spacing in [0.005, 0.02, 0.05] {
                let scene = Scene {
                    width: 1.0,
                    height: 1.0,
                    depth,
                };
                let sph = RunParams::for_scene(&scene, spacing).sph;
                // Tait: the density at the floor under a still column of `depth`.
                let floor = (1.0
                    + sph.rest_density * GRAVITY * depth.max(spacing) / sph.stiffness())
                .powf(1.0 / sph.gamma);
                assert!(
                    floor - 1.0 < 0.01 && floor > 1.0,
                    "{depth} m, d = {spacing}: {floor}"
                );
                assert!(sph.viscosity > 0.0 && sph.speed_of_sound > 1.0);
                // The blow-up stop leaves room for the fastest targets accepted.
                assert!(sph.unstable_speed >= 2.0 * crate::MAX_TARGET_SPEED);
                assert!(sph.unstable_speed >= sph.speed_of_sound);
            }
        }
    }

    #[test]
    fn the_step_estimate_follows_the_solver_and_saturates() {
        let scene = Scene {
            width: 1.0,
            height: 0.8,
            depth: 0.1,
        };
        let mut params = RunParams::for_scene(&scene, 0.02);
        // DFSPH, adaptive: 0.04 s frames in steps of at most 0.01 s.
        assert_eq!(params.estimate_steps_per_frame(), 4);
        params.schedule = StepSchedule::PAPER;
        assert_eq!(params.estimate_steps_per_frame(), 20);
        // WCSPH: the sound's step, 0.4 · 0.02 / 14.0 m/s = 0.57 ms, 4 per 2 ms iteration…
        params.sph.pressure_solver = PressureSolver::Wcsph;
        assert_eq!(params.estimate_steps_per_frame(), 80);
        // …and 71 per 40 ms frame.
        params.schedule = StepSchedule::default();
        assert_eq!(params.estimate_steps_per_frame(), 71);
        params.fps = 1e-30;
        assert_eq!(params.estimate_steps_per_frame(), u64::MAX);
    }

    use super::*;

    #[test]
    fn a_hydrostatic_column_ends_on_its_top_and_is_compressed_at_depth() {
        let sph = WcsphParams::for_spacing(0.02, 0.1);
        let d = sph.spacing;
        for top in [0.05, 0.071, 0.09, 0.1033, 0.129] {
            let zs = hydrostatic_column(top, &sph, GRAVITY);
            assert!((zs[0] - 0.5 * d).abs() < 1e-6);
            assert!((zs.last().unwrap() - top).abs() < 1e-5, "{top}: {zs:?}");
            let gaps: Vec<Real> = zs.windows(2).map(|w| w[1] - w[0]).collect();
            assert!(
                gaps.iter().all(|g| (g / d - 1.0).abs() <= 1.0 / 6.0 + 1e-4),
                "{top}: gaps {gaps:?}"
            );
        }
        // A deep column: the lattice gaps below the top three shrink towards the floor, by
        // the Tait density of the hydrostatic pressure.
        let zs = hydrostatic_column(0.5, &sph, GRAVITY);
        let gaps: Vec<Real> = zs.windows(2).map(|w| w[1] - w[0]).collect();
        let n = gaps.len() - 3;
        assert!(gaps[..n].windows(2).all(|w| w[0] <= w[1] + 1e-7));
        let expect = d / (1.0 + 1000.0 * GRAVITY * 0.5 / sph.stiffness()).powf(1.0 / 7.0);
        assert!(
            (gaps[0] - expect).abs() < 0.002 * d,
            "{} vs {expect}",
            gaps[0]
        );
        assert!(gaps[0] < d * 0.999);
    }

    /// Targets that stay where they were are not moved: interpolated and held runs are the
    /// same to the bit. Targets that move are: the two runs part.
    #[test]
    fn only_targets_that_move_are_moved_within_a_frame() {
        let scene = Scene {
            width: 0.2,
            height: 0.16,
            depth: 0.06,
        };
        let (cols, rows, dx) = (20, 16, 0.01);
        let frame = |phase: Real| {
            let height = Grid2::from_fn(cols, rows, dx, |x, _| {
                0.06 + 0.01 * (20.0 * x + phase).sin()
            });
            let zero = Grid2::constant(cols, rows, dx, 0.0);
            SurfaceFrame {
                height,
                u: zero.clone(),
                v: zero.clone(),
                w: zero,
            }
        };
        let fluid_after = |motion: TargetMotion, phases: &[Real]| {
            let mut params = RunParams::for_scene(&scene, 0.02);
            params.start_time = 0.0;
            params.target_motion = motion;
            let mut run = GuidedRun::new(scene, params).unwrap();
            run.settle_into(&frame(phases[0])).unwrap();
            for &phase in phases {
                let targets = run.targets(&frame(phase)).unwrap();
                run.advance_frame(&targets).unwrap();
            }
            run.fluid().positions.clone()
        };
        let still = [0.0, 0.0, 0.0];
        assert_eq!(
            fluid_after(TargetMotion::Interpolated, &still),
            fluid_after(TargetMotion::Held, &still)
        );
        let moving = [0.0, 0.5, 1.0];
        assert_ne!(
            fluid_after(TargetMotion::Interpolated, &moving),
            fluid_after(TargetMotion::Held, &moving)
        );
    }

    #[test]
    fn settling_into_the_first_frame_fills_the_columns_up_to_the_targets() {
        let scene = Scene {
            width: 0.2,
            height: 0.16,
            depth: 0.06,
        };
        let mut params = RunParams::for_scene(&scene, 0.02);
        params.start_time = 0.0;
        let mut run = GuidedRun::new(scene, params).unwrap();
        let (cols, rows, dx) = (20, 16, 0.01);
        let height = Grid2::from_fn(cols, rows, dx, |x, _| 0.06 + 0.01 * (20.0 * x).sin());
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let frame = SurfaceFrame {
            height,
            u: zero.clone(),
            v: zero.clone(),
            w: zero,
        };
        let report = run.settle_into(&frame).unwrap();
        assert_eq!(report.steps, 0);
        assert!((report.delta_h - 0.05).abs() < 1e-6, "{report:?}");
        let targets = run.targets(&frame).unwrap();
        let ep = *run.emitters().unwrap().params();
        // Every surface target has the top particle of its column on it.
        for t in targets
            .positions
            .iter()
            .zip(&targets.layers)
            .filter(|(_, l)| **l == 0)
            .map(|(p, _)| p)
        {
            let top = run
                .fluid()
                .positions
                .iter()
                .filter(|p| (p.x - t.x).abs() < 1e-4 && (p.y - t.y).abs() < 1e-4)
                .map(|p| p.z)
                .fold(Real::NEG_INFINITY, Real::max);
            assert!((top - t.z).abs() < 1e-5, "column at {t:?}: top {top}");
        }
        // The generator strips are untouched: fluid outside the central region is still there.
        assert!(
            run.fluid()
                .positions
                .iter()
                .any(|p| ep.distance_outside(p) > 0.0)
        );
        // The surface map of the filled fluid has the targets' shape.
        let surface = run.surface_map(cols, rows, dx);
        let tracking = run.tracking(&surface, &targets).unwrap();
        assert!(tracking.correlation > 0.9, "{tracking:?}");
        assert!((tracking.amplitude_ratio - 1.0).abs() < 0.3, "{tracking:?}");
    }
}
