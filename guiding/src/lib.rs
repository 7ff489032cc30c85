//! `guiding`: target particles and the adaptive multilayer external-force guiding model
//! (paper §4, §5.2), with the single-layer model of Nie et al. 2019 as a baseline.
//!
//! It sits on `sph-core` (the SPH solvers) and `emitters` (generation and extinction) and
//! takes its inputs as plain grids ([`Grid2`]): it knows nothing of images or the CLI.
//!
//! - [`vertical_velocity`], [`amend_velocities`]: the 3D surface velocity (SfS + optical
//!   flow hybrid) and the still-region amendment of eq. 11.
//! - [`surface_frame`] / [`surface_frames`]: a frame's guiding input from SfS heights and the
//!   optical flow's velocity.
//! - [`surface_targets`], [`multilayer`], [`target_layers`]: target particles with stable ids
//!   (eqs. 3–5).
//! - [`guiding_accelerations`]: `F_X` and `F_V` of eqs. 6–7 as external accelerations; the
//!   force convention (what `w_a = 0.018/h` and `w_V = 0.005/h` mean) is in [`forces`].
//! - [`GuidedRun`] / [`guide`]: settle, then guide frame by frame; [`fluid_surface_map`]: the
//!   fluid's surface height on the input pixel grid.
//!
//! # Example
//! ```
//! use guiding::{Grid2, GuidedRun, RunParams, Scene, SurfaceFrame};
//!
//! let scene = Scene { width: 0.2, height: 0.12, depth: 0.06 };
//! let mut params = RunParams::for_scene(&scene, 0.02);
//! params.settle_max_time = 0.2;
//! params.settle_min_time = 0.1;
//! let mut run = GuidedRun::new(scene, params)?;
//! let settled = run.settle()?;
//! assert!(settled.delta_h > 0.0);
//! let (cols, rows, dx) = (20, 12, 0.01);
//! let flat = Grid2::constant(cols, rows, dx, scene.depth);
//! let zero = Grid2::constant(cols, rows, dx, 0.0);
//! let frame = SurfaceFrame { height: flat, u: zero.clone(), v: zero.clone(), w: zero };
//! let targets = run.targets(&frame)?;
//! let report = run.advance_frame(&targets)?;
//! assert!(report.steps >= 2);
//! # Ok::<(), guiding::GuidingError>(())
//! ```
//!
//! # From frames to a guided fluid
//! The whole method with the stage crates alone (`sfs` and `optflow` beside this one); a
//! tiny synthetic video stands in for a camera's frames.
//! ```
//! use guiding::{Grid2, GuidedRun, RunParams, Scene, VelocitySource, surface_frames};
//! use sfs::{PreprocessParams, SequencePreprocessor, SfsParams, SfsSolver};
//! use sfs::synthetic::SyntheticVideo;
//! type AnyError = Box<dyn std::error::Error>;
//!
//! let video = SyntheticVideo { cols: 24, rows: 16, frames: 3, width: 0.24, depth: 0.06,
//!                              amplitude: 0.004, ..SyntheticVideo::default() };
//! let (cols, rows, dx) = (video.cols, video.rows, video.width / video.cols as f32);
//! let frames: Vec<_> = (0..video.frames).map(|k| video.frame(k)).collect();
//! // 1. Uneven light fitted on the sequence, then the per-frame low-pass (paper §3).
//! let pre = SequencePreprocessor::from_frames(&frames, &PreprocessParams::default()).unwrap();
//! let frames: Vec<_> = frames.iter().map(|f| pre.apply(f)).collect();
//! // 2. Shape from shading: one factorisation, every frame a right-hand side.
//! let light = video.light;
//! let solver = SfsSolver::new(cols, rows, &SfsParams { light, width: video.width,
//!                                                      depth: video.depth, ..SfsParams::default() })?;
//! let heights = frames.iter().map(|f| Ok(Grid2::new(cols, rows, dx, solver.solve(f)?.data)?))
//!     .collect::<Result<Vec<_>, AnyError>>()?;
//! // 3. Horn–Schunck flow of each pair of frames, in m/s.
//! let images = frames.iter().map(|f| optflow::Image::new(cols, rows, f.data.clone()))
//!     .collect::<Result<Vec<_>, _>>()?;
//! let flows = optflow::flow_sequence(&images, &optflow::HornSchunckParams::for_size(cols, rows))?;
//! let velocities = flows.iter().map(|f| {
//!     let v = f.to_domain_velocity(video.width, video.fps)?;
//!     Ok(Grid2::velocity_pair(cols, rows, dx, v.vx, v.vy)?)
//! }).collect::<Result<Vec<_>, AnyError>>()?;
//! // 4. Targets with 3D velocities, the multilayer model pulling a DFSPH fluid through them.
//! let inputs = surface_frames(&heights, &velocities, 1.0 / video.fps, VelocitySource::Auto,
//!                             video.depth)?;
//! let scene = Scene::of_frames(video.width, video.depth, cols, rows);
//! let params = RunParams::for_scene(&scene, 0.02);
//! let mut run = GuidedRun::new(scene, params)?;
//! run.settle_into(&inputs[0])?;
//! for input in &inputs {
//!     let report = run.advance_frame(&run.targets(input)?)?;
//!     assert!(report.steps >= 2 && run.fluid().len() > 100);
//! }
//! # Ok::<(), AnyError>(())
//! ```
#![warn(missing_docs)]

pub mod forces;
mod frames;
mod grid;
mod resimulate;
mod run;
mod surface;
mod targets;
mod tracking;
mod velocity;

pub use forces::{
    FxLayers, GuidingModel, GuidingParams, GuidingWorkspace, LayerStep, coverage_factors,
    guiding_accelerations,
};
pub use frames::{
    AUTO_FRAMES, SurfaceFrames, SurfaceStream, surface_frame, surface_frames, velocity_pair_of,
};
pub use grid::Grid2;
pub use resimulate::{check_depth_layers, delta_h_shift, drop_inside_obstacles};
pub use run::{
    DEFAULT_DETAIL, DETAIL_RANGE, FPS_RANGE, FluidBox, FrameReport, GuidedRun,
    MAX_ITERATIONS_PER_FRAME, MAX_LENGTH, MAX_SETTLE_TIME, MAX_STEP_RANGE, RunParams, Scene,
    SettleReport, StepSchedule, SurfaceFrame, TargetMotion, default_spacing, far_field_update,
    guide, hydrostatic_column, spacing_for_detail,
};
pub use surface::{InteriorVoids, fluid_surface_map, interior_voids};
pub use targets::{
    MAX_TARGET_SPEED, TargetParticles, amend_velocities, first_outside, motion_start,
    moved_targets, multilayer, surface_targets, target_layers, target_sites, vertical_velocity,
};
pub use velocity::{
    AUTO_DISPERSION_MISFIT, MISFIT_MIN_WAVELENGTH_PX, VelocitySource, WaveVelocity,
    choose_velocity_source, dispersion_omega, height_rate,
};

pub use tracking::{Tracking, tracking_fidelity};

/// The SPH crate the guided runs are made of (their parameters are its types).
pub use sph_core;

use sph_core::SphError;

/// Errors of the guiding model.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GuidingError {
    /// A parameter is out of range.
    #[error("invalid guiding parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Field name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// Target particles the guidance must not follow
    /// ([`TargetParticles::check_in_scene`]).
    #[error("invalid target particles: {0}")]
    InvalidTargets(String),
    /// Grids of the wrong size or an empty grid.
    #[error("invalid grid: {0}")]
    InvalidGrid(String),
    /// A grid value is NaN or infinite.
    #[error("{what} is not finite at pixel ({col}, {row})")]
    NonFinite {
        /// Which grid.
        what: &'static str,
        /// Column.
        col: usize,
        /// Row.
        row: usize,
    },
    /// Targets or guidance were asked for before the fluid was settled (ΔH is unknown).
    #[error("the fluid has not been settled yet (ΔH of eq. 3 is unknown)")]
    NotSettled,
    /// The SPH layer refused something.
    #[error(transparent)]
    Sph(#[from] SphError),
    /// The emitter layer refused something.
    #[error(transparent)]
    Emitters(#[from] emitters::EmitterError),
}
