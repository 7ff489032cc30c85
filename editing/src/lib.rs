//! `editing`: fluid editing on target particles (paper §6, §7.5).
//!
//! A fluid is edited by deforming its target particles: pick a feature from the top view,
//! extract it as its own target sequence, and fuse it into the surface layer of another (or
//! the same) scene with the dynamic weight of eqs. 12–15. The lower target layers are then
//! rebuilt ([`Fusion::frame_targets`]) and the guided simulation makes the edited fluid.
//!
//! The crate works on [`TargetParticles`] surface layers (λ = 0) on the fluid lattice (site
//! `(i, j)` at `x = (i + ½) d`, `y = (j + ½) d`, as [`guiding::surface_targets`] makes them);
//! it knows nothing of files or the CLI.
//!
//! - Selection ([`select`] and the pieces under it): a software off-screen id buffer
//!   ([`IdBuffer`]: every surface particle splatted from the top view as a disc, the particle
//!   id as the "colour", nearest to the camera wins) read by a click with a radius
//!   ([`select_click`]); also [`select_polygon`] and [`select_height`]. A [`Selection`] is a set
//!   of stable ids, so one selection applies to every frame of a sequence.
//! - Extraction ([`extract`]): the selected feature `S` as a [`Feature`], heights relative to
//!   the local mean (the mean height of the unselected ring around `S`), velocities kept.
//! - Fusion ([`fuse`]): `S` placed onto the edited area `M` (position, rotation, scale, frame
//!   range looped or clamped), `H = H_M (1 − ζ) + H_S ζ` (eq. 12) with the dynamic weight
//!   [`dynamic_weight`] `ζ = min(D, ϖ) τ` (eqs. 13–15). Positions (x, y) and ids of `M` never
//!   change; `ζ = 0` on the edge of `M`, so the fusion is seamless.
//! - The edited scene ([`Fusion::check_weighted`], [`Fusion::frame_targets`],
//!   [`TargetLayout`]): a fusion whose every ζ is 0 is refused; each edited frame's target
//!   layers are rebuilt below its fused surface layer as the scene's guiding model lays them.
//!
//! # Example: move a bump
//! ```
//! use editing::{ExtractParams, FuseParams, Region, SelectParams, extract, fuse, select};
//! use guiding::{Grid2, surface_targets};
//!
//! // A 0.4 m × 0.4 m scene at spacing d = 0.01 with a bump at (0.1, 0.1).
//! let d = 0.01;
//! let bump = |x: f32, y: f32| 0.1 + 0.02 * (-((x - 0.1).powi(2) + (y - 0.1).powi(2)) / 0.001).exp();
//! let height = Grid2::from_fn(40, 40, d, bump);
//! let zero = Grid2::constant(40, 40, d, 0.0);
//! let scene = surface_targets(&height, &zero, &zero, &zero, d, 0.1)?;
//! let frames = vec![scene];
//!
//! // Select the bump with a click, extract it, and fuse it onto a disc around (0.3, 0.3).
//! let click = Region::Click { x: 0.1, y: 0.1, radius: 0.07 };
//! let s = select(&frames[0], d, &click, &SelectParams::default())?;
//! let feature = extract(&frames, d, &s, &ExtractParams::default())?;
//! let area = Region::Click { x: 0.3, y: 0.3, radius: 0.09 };
//! let m = select(&frames[0], d, &area, &SelectParams::default())?;
//! let mut params = FuseParams::default();
//! params.placement.position = Some([0.3, 0.3]);
//! let fused = fuse(&frames, d, &m, &feature, &params)?;
//!
//! // The site nearest (0.3, 0.3) rose by about the bump's height; ids are unchanged.
//! let k = 30 * 40 + 30;
//! let before = frames[0].positions[k].z;
//! let after = fused.frames[0].positions[k].z;
//! assert!(after - before > 0.015, "{before} → {after}");
//! assert_eq!(fused.frames[0].ids, frames[0].ids);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

mod extract;
mod fuse;
mod lattice;
mod layers;
mod select;
#[cfg(test)]
mod strategies;
mod weight;

pub use extract::{ExtractParams, Feature, extract, selection_anchor};
pub use fuse::{FrameFusion, FrameRange, FuseParams, Fusion, Placement, Timing, fuse};
pub use layers::TargetLayout;
pub use select::{
    IdBuffer, NO_ID, Region, SelectParams, Selection, View, select, select_click, select_height,
    select_polygon, surface_bounds,
};
pub use weight::{Counting, DynamicWeight, WeightParams, dynamic_weight};

pub use guiding::TargetParticles;
use sph_core::Real;

/// Errors of the editing operations. Every one names what was wrong with the input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EditError {
    /// A parameter is out of range.
    #[error("invalid editing parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Field name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The particle data cannot be used (empty, non-finite, arrays of different lengths, …).
    #[error("invalid particles: {0}")]
    InvalidInput(String),
    /// A selection (of the feature `S` or of the edited area `M`) contains no particle.
    #[error("the selection hits nothing: {0}")]
    EmptySelection(String),
    /// A click, polygon or position lies outside the scene's surface layer.
    #[error(
        "{what} lies outside the scene (its surface layer covers x {:.4}..{:.4}, y {:.4}..{:.4})",
        bounds[0], bounds[2], bounds[1], bounds[3]
    )]
    OutsideScene {
        /// What was outside.
        what: String,
        /// The scene's surface bounds `[x_min, y_min, x_max, y_max]`.
        bounds: [Real; 4],
    },
    /// The placed feature covers no particle of the edited area `M`.
    #[error(
        "the feature placed at ({:.4}, {:.4}) covers no particle of the edited area M in scene frame {frame}",
        position[0], position[1]
    )]
    NoOverlap {
        /// Where the feature's anchor was placed.
        position: [Real; 2],
        /// The scene frame.
        frame: usize,
    },
    /// A requested frame range does not overlap the frames there are.
    #[error(
        "{what} frames {start}..{} do not overlap the {available} frames it has (0..{available})",
        if *end == usize::MAX { String::new() } else { end.to_string() }
    )]
    FramesDoNotOverlap {
        /// `"scene"` or `"feature"`.
        what: &'static str,
        /// First requested frame.
        start: usize,
        /// One past the last requested frame (`usize::MAX`: open-ended).
        end: usize,
        /// Frames available.
        available: usize,
    },
    /// The feature and the scene were sampled at different particle spacings.
    #[error(
        "the feature's particle spacing {feature} differs from the scene's {scene}: its heights \
         would have to be resampled onto the scene's lattice, which was not allowed"
    )]
    SpacingMismatch {
        /// The feature's spacing.
        feature: Real,
        /// The scene's spacing.
        scene: Real,
    },
    /// Every weight ζ of a fusion is 0: the fused area lies on its own edge, so the fusion
    /// would change nothing ([`Fusion::check_weighted`]).
    #[error(
        "the fusion would change nothing: all {fused} particles of the fused area lie on its \
         edge, where the weight ζ is 0 (eq. 15); pick a larger area or feature"
    )]
    NothingWeighted {
        /// Particles of the fused area (over all edited frames).
        fused: usize,
    },
}

/// Check a spacing argument.
fn check_spacing(spacing: Real) -> Result<(), EditError> {
    if spacing.is_finite() && spacing > 0.0 {
        Ok(())
    } else {
        Err(EditError::InvalidParameter {
            name: "spacing",
            reason: format!("must be a finite length > 0 (got {spacing})"),
        })
    }
}

/// Check that the arrays of a frame agree and that positions and velocities are finite.
fn check_frame(frame: &TargetParticles, what: &str) -> Result<(), EditError> {
    frame
        .check_lengths()
        .map_err(|e| EditError::InvalidInput(format!("{what}: {e}")))?;
    let n = frame.positions.len();
    if let Some(k) = (0..n).find(|&k| {
        frame.positions[k].iter().any(|c| !c.is_finite())
            || frame.velocities[k].iter().any(|c| !c.is_finite())
    }) {
        return Err(EditError::InvalidInput(format!(
            "{what}: particle {} (id {}) has a non-finite position or velocity",
            k, frame.ids[k]
        )));
    }
    Ok(())
}

/// Indices of the surface-layer (λ = 0) particles of a frame.
fn surface_indices(frame: &TargetParticles) -> Vec<usize> {
    (0..frame.len()).filter(|&k| frame.layers[k] == 0).collect()
}
