//! The runs behind the subcommands, as library calls with a progress callback.
//!
//! - [`reconstruct`] / [`reconstruct_frames`]: frames → preprocessing → shape from shading →
//!   optical flow → target particles → settled, guided SPH fluid, with every output of the
//!   result-folder contract (see the crate README and [`crate::manifest`]).
//! - [`targets_only`]: the same up to the target particles (no guided fluid).
//! - [`simulate()`]: target particles of a result folder (e.g. after editing) → fluid,
//!   optionally around obstacles.
//! - [`demo()`]: the built-in synthetic video, reconstructed and compared with its truth.
//! - [`ReconstructConfig`]: every parameter, resolved once into the library parameter structs
//!   ([`ReconstructConfig::resolve`]).
//! - [`ReconstructOptions`]: the options as a user gives them, the one schema of the command
//!   line's flags and the `--config` file's keys, laid over the defaults
//!   ([`ReconstructConfig::apply`]).
//!
//! Everything is written into a temporary folder beside the destination and renamed at the
//! end ([`crate::output::OutputDir`]).

mod config;
mod demo;
mod frames;
mod options;
mod reconstruct;
mod simulate;
mod stages;

pub use config::{
    ChunkRange, DEFAULT_FPS, MAX_OVERLAP, Method, ReconstructConfig, Solver, Specular,
    default_spacing,
};
pub use demo::{DemoAccuracy, demo, rmse_finite};
pub use frames::{FrameSource, WINDOW};
pub use options::ReconstructOptions;
pub use reconstruct::{
    RunPlan, Stop, plan, read_frames, reconstruct, reconstruct_frames, reconstruct_into,
    targets_only,
};
pub use simulate::{SimulateConfig, simulate};
pub use stages::Progress;
