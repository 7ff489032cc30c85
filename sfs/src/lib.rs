//! `sfs`: from a monocular video of water to one height field per frame (paper §5.2, §7.1).
//!
//! Entry points, in pipeline order:
//! - [`load_frames`] / [`FrameReader`]: luminance frames from a folder (natural file order), a
//!   single PNG/JPEG image, or a video decoded by the system `ffmpeg`, with a
//!   [`FrameSelection`] of range and stride.
//! - [`preprocess()`] with [`PreprocessParams`]: illumination correction (the paper's adaptive
//!   2D gamma, or the default local-mean division) and a Gaussian low-pass.
//! - [`estimate_light`]: light direction and albedo from one frame's statistics, when unknown.
//! - [`SfsSolver`]: builds and factors the sparse normal matrix once per grid and light
//!   ([`SfsSolver::new`]), then [`SfsSolver::solve`] recovers a [`HeightField`] per frame whose
//!   mean is the still-water depth.
//! - [`render_lambertian`]: the forward model, to render synthetic ground-truth frames.
//!
//! Conventions: frames are row-major with row 0 at the top; heights are in domain units with
//! the frame `width` wide (default 1.0), pixel `(col, row)` centred at `x = (col + 0.5)·dx`,
//! `y = (rows − row − 0.5)·dx`, `z` up. `sfs` knows nothing of particles.
//!
//! # Which illumination correction, and why
//! Measured on a 176×144 sum-of-waves surface lit at 45° and multiplied by a smooth ±35 %
//! illumination ramp (see `tests/preprocessing.rs`; figures from
//! `cargo test -p sfs --test lib -- --nocapture preprocessing`), relative height RMSE
//! of SfS was: no correction ≈ 2.6, paper 2D gamma ≈ 2.2, local-mean division (σ = 15 px)
//! ≈ 0.3. The 2D gamma is kept as asked by the paper but the local-mean division is the
//! default.
//!
//! # Example
//! ```
//! use sfs::{HeightField, Light, SfsParams, SfsSolver, render_lambertian};
//!
//! // A synthetic wave, rendered under a known light…
//! let (cols, rows) = (48, 40);
//! let dx = 1.0 / cols as f32;
//! let truth = HeightField::from_fn(cols, rows, dx, |x, y| {
//!     0.1 + 0.004 * (12.0 * x + 3.0 * y).sin()
//! });
//! let light = Light::new(45.0, 20.0);
//! let frame = render_lambertian(&truth, &light, 0.9);
//!
//! // …and recovered: factor once, then one solve per frame.
//! let params = SfsParams { light, ..SfsParams::default() };
//! let solver = SfsSolver::new(cols, rows, &params)?;
//! let height = solver.solve(&frame)?;
//! assert!((height.mean() - params.depth).abs() < 1e-5);
//! # Ok::<(), sfs::SfsError>(())
//! ```
#![warn(missing_docs)]

pub mod frame;
pub mod height;
pub mod light;
pub mod preprocess;
pub mod solver;

pub use frame::{Frame, FrameError, FrameReader, FrameSelection, load_frames, load_image};
pub use height::{HeightField, Light, lambertian, pixel_centre, render_lambertian};
pub use light::{LightEstimate, estimate_light};
pub use preprocess::{IlluminationCorrection, PreprocessParams, preprocess};
pub use solver::{SfsError, SfsParams, SfsSolution, SfsSolver};
