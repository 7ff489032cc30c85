//! `sfs`: from a monocular video of water to one height field per frame (paper §5.2, §7.1).
//!
//! For a whole video, [`passes`] is the one entry: [`SequenceShading::from_frames`] (or its
//! steps [`FirstPass`] → [`LightPass`] → [`SequenceShading`], which the caller drives one
//! frame at a time) makes the video's decisions once — the illumination on the mean frame, the
//! light given or estimated, the specular lobe, a given albedo's static offset, the static
//! tilt — and then gives each frame's heights, as `fluidrec reconstruct` does.
//!
//! Entry points, in pipeline order:
//! - [`load_frames`] / [`FrameReader`]: luminance frames from a folder (natural file order), a
//!   single PNG/JPEG image, or a video decoded by the system `ffmpeg`, with a
//!   [`FrameSelection`] of range and stride. [`input_kind`] and [`scan_folder`] tell what an
//!   input is before anything is opened, and which files of a folder are frames.
//! - [`geometry`]: frames filmed at an angle, from ground points or the camera's pose
//!   ([`geometry::Homography`]), resampled onto a metric top view with a validity mask
//!   ([`geometry::Rectification`], [`SfsSolver::with_mask`]) and solved with the camera's
//!   parallax undone ([`geometry::Rectification::solve_with_parallax`]).
//! - [`preprocess()`] with [`PreprocessParams`]: illumination correction of one frame (the
//!   default degree-2 polynomial division, the paper's adaptive 2D gamma, or a local-mean
//!   division), after [`preprocess::despeckle`] has replaced isolated outliers (specks, glints)
//!   by their 5×5 median, and a Gaussian low-pass; [`SequencePreprocessor`] fits the illumination once on
//!   a video's mean frame ([`MeanFrame`], one pass) and applies it frame by frame.
//! - [`estimate_light`] / [`estimate_light_frames`]: light direction and albedo from image
//!   statistics (pooled over frames of a video: much steadier), when unknown.
//! - [`SfsSolver`]: builds and factors the sparse normal matrix once per grid and light
//!   ([`SfsSolver::new`]), then [`SfsSolver::solve`] recovers a [`HeightField`] per frame whose
//!   mean is the still-water depth.
//! - [`estimate_shading`]: albedo ρ and ambient `a` of `I = a + ρ·(n·l)` under a known light
//!   ([`SfsParams::ambient`] takes `a`).
//! - [`render_lambertian`]: the forward model, to render synthetic ground-truth frames;
//!   [`render_camera`] with a [`CameraModel`]: frames as a camera writes them (ambient,
//!   Oren–Nayar, sheen, noise, sRGB, 8 bits).
//!
//! Frames are linear radiance: the loaders decode the input's transfer curve ([`transfer`]).
//!
//! Conventions: frames are row-major with row 0 at the top; heights are in domain units with
//! the frame `width` wide (default 1.0), pixel `(col, row)` centred at `x = (col + 0.5)·dx`,
//! `y = (rows − row − 0.5)·dx`, `z` up. `sfs` knows nothing of particles.
//!
//! # Which illumination correction, and why
//! Relative height RMSE of SfS (176×144, light tilt 0°, albedo calibrated, no low-pass),
//! on frames multiplied by a smooth ±35 % illumination ramp, measured with
//! `cargo run -p sfs --release --example preprocess_eval`:
//!
//! | scene, slant | none | 2D gamma (paper) | local mean σ=15 | polynomial deg 2 |
//! |---|---|---|---|---|
//! | waves, 30° | 10.6 | 8.38 | 0.350 | 0.423 |
//! | waves, 45° | 6.02 | 4.17 | 0.268 | 0.421 |
//! | bumps, 30° | 17.7 | 13.9 | 0.663 | 0.388 |
//! | bumps, 45° | 9.97 | 6.89 | 0.587 | 0.348 |
//!
//! On the evenly lit frames the same corrections raise the error (waves 45°: none 0.147,
//! local mean 0.224, polynomial 0.385; bumps 45°: none 0.176, local mean 0.539, polynomial
//! 0.294), because they also remove genuine large-scale shading. Hence the default: the paper's
//! 2D gamma is kept (it is much too weak on its own), the degree-2 polynomial division is the
//! default for its best worst case, and it is applied only when the fitted illumination varies
//! by more than 10 % across the frame (evenly lit rendered frames measure 0.8–6.4 %, the ramp
//! 69 %), so clean frames keep their accuracy (default pipeline: waves 45° 0.155, bumps 45°
//! 0.177).
//!
//! # Accuracy and cost
//! Relative height RMSE `rms(z − z_true) / std(z_true)` on analytic renders at 176×144 with the
//! true light, default parameters, calibrated albedo:
//! - the test scenes (`cargo run -p sfs --release --example evaluate`): five-wave field at 30°
//!   slant 0.170 (tilt 0°) and 0.178 (tilt 40°), at 45° 0.147 and 0.162; Gaussian bumps at 30°
//!   0.180, at 45° 0.176;
//! - isotropic 40-wave seas (`--example sea`): 0.15–0.59, median ≈ 0.30, nearly independent of
//!   the slant;
//! - random few-wave and few-bump fields (`--example random_scenes 24`): median 0.47–0.49,
//!   worst 0.97.
//!
//! Almost all of that error is the part of the surface that is constant along the light's tilt
//! direction (one integration constant per line along the tilt), which a single shaded image
//! does not observe: removing the per-line mean of the error leaves 0.02–0.25 on the random
//! fields. The smoothness prior sets those constants so that the line means are flat, which is
//! the best guess without further information; waves running at right angles to the tilt are
//! invisible (relative RMSE up to 0.9). Full Gauss–Newton steps (`newton_iterations`) do not
//! recover it. Temporal coherence (optical flow across frames) is the remaining lever.
//!
//! Cost at 352×288 (`cargo bench -p sfs`, medians of two runs on this 2-core machine): the
//! one-off factorisation 210–270 ms, each frame 21–26 ms (11–13 ms for the linear solve alone;
//! the default refinement step doubles it), default preprocessing ≈ 9 ms.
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

pub mod camera;
pub mod frame;
pub mod geometry;
pub mod glossy;
pub mod height;
pub mod input;
pub mod light;
pub mod metrics;
pub mod npy;
pub mod passes;
pub mod preprocess;
pub mod sequence;
pub mod solver;
pub mod synthetic;
pub mod transfer;

pub use camera::{CameraModel, camera_radiance, render_camera, render_camera_oblique};
pub use frame::{
    Frame, FrameError, FrameReader, FrameSelection, MAX_DOWNSCALE, load_frames, load_frames_with,
    load_image, save_png, save_png_encoded, save_png_with, video_frame_rate,
};
pub use glossy::{
    EffectiveShading, GlossyEstimate, GlossyFit, GlossyModel, estimate_glossy, fit_glossy,
    glossy_radiance, infer_glossy_sun, render_glossy,
};
pub use height::{HeightField, Light, lambertian, pixel_centre, render_lambertian};
pub use input::{FolderListing, InputKind, input_kind, scan_folder};
pub use light::{
    AMBIGUITY_THRESHOLD, LightEstimate, MAX_PLAUSIBLE_SLANT, MIN_PLAUSIBLE_SLANT, ShadingEstimate,
    TiltSign, estimate_light, estimate_light_frames, estimate_light_frames_at_slant,
    estimate_shading,
};
pub use passes::{
    FirstPass, LightPass, SequenceError, SequenceParams, SequenceShading, SpecularChoice,
    SpecularMode,
};
pub use preprocess::{
    IlluminationCorrection, MAX_BLUR_SIGMA_PX, MAX_LOWPASS_PX, MAX_POLYNOMIAL_DEGREE,
    PreprocessParams, divide_illumination, illumination_variation, polynomial_illumination,
    preprocess,
};
pub use sequence::{
    LightSample, MeanFrame, SequencePreprocessor, SpreadSample, TimeMeanPlane,
    estimate_light_sequence, light_sample_step, static_offset,
};
pub use solver::{
    ALBEDO_RANGE, AMBIENT_RANGE, SfsError, SfsParams, SfsSolution, SfsSolver, SfsWorkspace,
    albedo_warning,
};
pub use transfer::{Transfer, TransferChoice, TransferDecision, TransferSource};
