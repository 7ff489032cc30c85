//! Per-frame error measures of a reconstruction against the ground truth: the measures are
//! [`sfs::metrics`]' (depth error raw and with the level removed, holes, detail gain), the
//! same ones `fluidrec demo` reports; this module holds the record of one frame.
//!
//! Errors are also given as a fraction of the frame's wave σ = `std(z_GT)`; holes count
//! against the run's own surface target layer `ΔH + (H − mean H)`; the detail high-pass uses
//! `s` = 3 particle spacings.
//!
//! The fluid-surface measures use the interior of the frame, a border of two particle
//! spacings left out (the same region for every model); the SfS measures use every pixel.

pub use sfs::metrics::{DepthError, depth_error, detail, holes, interior, mean_max, mean_std};

/// What one frame's comparison gave.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct FrameMetrics {
    /// Frame index (0-based).
    pub frame: usize,
    /// Wave σ of the ground truth (m).
    pub wave_std: f32,
    /// SfS height: raw e (m).
    pub sfs_raw: f32,
    /// SfS height: e with the mean difference removed (m).
    pub sfs_shape: f32,
    /// Fluid surface: raw e over the finite interior pixels (m).
    pub surf_raw: f32,
    /// Fluid surface: e with the mean difference removed (m).
    pub surf_shape: f32,
    /// Fluid surface mean minus ground-truth mean (m), over the finite interior pixels.
    pub surf_offset: f32,
    /// Interior pixels without fluid (NaN).
    pub surf_nan: usize,
    /// Interior pixels.
    pub interior: usize,
    /// Holes (NaN or more than a spacing below the target layer).
    pub holes: usize,
    /// Interior voids: fraction of the sample points under the fluid surface (one per spacing
    /// up every interior column) with no fluid particle within a spacing
    /// ([`guiding::interior_voids`]).
    pub interior_voids: f32,
    /// Detail gain of the fluid surface (1 = all of the true relief).
    pub detail_gain: f32,
    /// High-pass energy ratio of the fluid surface.
    pub hp_energy: f32,
    /// Fluid particles at the end of the frame.
    pub particles: usize,
    /// Wall-clock seconds of the frame's guided simulation.
    pub simulate_seconds: f64,
    /// SPH steps of the frame's guided simulation.
    pub steps: usize,
    /// Tracking fidelity from `run.json` (`guiding::Tracking`; NaN when not recorded):
    /// correlation of the fluid surface with the surface target layer, level removed.
    pub tracking_correlation: f32,
    /// Std of the fluid surface over the targets' std.
    pub tracking_amplitude_ratio: f32,
    /// RMS of fluid surface − targets (level removed) over the targets' std.
    pub tracking_error: f32,
}

impl FrameMetrics {
    /// `self` with the fluid-surface error `e` over the `interior` pixels filled in.
    pub fn with_surface(self, e: &DepthError, interior: usize) -> Self {
        Self {
            surf_raw: e.raw,
            surf_shape: e.shape,
            surf_offset: e.offset,
            surf_nan: interior - e.count,
            interior,
            ..self
        }
    }
}
