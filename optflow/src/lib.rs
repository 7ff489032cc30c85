//! Dense Horn–Schunck optical flow for grey-level frames.
//!
//! `optflow` estimates the apparent motion between two frames of a video: the horizontal
//! motion of the water surface in fluidrec (paper §5.2 combines Horn–Schunck with shape from
//! shading). It knows nothing about particles, shading or the command line: frames come in as
//! plain row-major `f32` buffers ([`Image`]) and the flow goes out as two buffers ([`Flow`]).
//!
//! # Entry points
//! - [`horn_schunck`]`(&first, &second, &params)` → [`Flow`] in **pixels per frame**,
//!   `u` to the right (+column), `v` **down** the image (+row), on the grid of `first`:
//!   `first(x, y) ≈ second(x + u, y + v)`.
//! - [`horn_schunck_with_initial`] warm-starts from a previous flow.
//! - [`flow_sequence`] solves every consecutive pair of a sequence in parallel, with
//!   [`HornSchunckParams::for_size`] choosing the pyramid for the frame size.
//! - [`HornSchunckParams`]: smoothness α, tolerance, iteration cap, pyramid levels and zoom,
//!   warps, SOR ω, pre-smoothing and the `parallel` switch; `Default` is the tuned multiscale
//!   solver, [`HornSchunckParams::single_scale`] the classic one.
//! - [`Flow::to_domain_velocity`] converts to domain units per second with domain **y up**
//!   (`vx = u·dx·fps`, `vy = −v·dx·fps`, `dx = domain_width / width`).
//! - [`VelocityStream`] does both for a video one frame at a time: push each frame, get the
//!   domain velocity from the frame before it (the pipeline's solver choice).
//! - [`flow_to_rgb`] / [`write_flow_png`] draw the flow with the Middlebury colour wheel.
//! - [`Flow::average_endpoint_error`] compares a flow with a reference.
//!
//! # Method
//! Classic Horn & Schunck (1981): the derivatives are the averages over the 2×2×2 cube of the
//! two frames (central differences of one frame with a one-sided time difference would
//! overestimate the flow by several percent on fine texture), the smoothness term uses the
//! weighted 3×3 neighbour average (1/6 edges, 1/12 corners) and α is expressed for intensities
//! normalised jointly to `[0, 1]`. Large displacements are handled as in the IPOL multiscale
//! Horn–Schunck (Meinhardt-Llopis, Sánchez & Kondermann 2013): a Gaussian pyramid with zoom 0.5,
//! several warps of the second frame (bicubic) per level, each solved by successive
//! over-relaxation. The sweeps use a red-black ordering by rows, run on the rayon pool when
//! `parallel` is set, and give the same bits either way.
//!
//! # Accuracy and speed
//! On textured 352×288 frames (smoothed noise, exact ground truth, 16-px border excluded) the
//! defaults reach an average endpoint error of 0.004–0.015 px for sub-pixel translations,
//! rotations and expansions and ~0.004 px for a 3-px shift, where single-scale Horn–Schunck
//! is off by ~0.75 px; one such pair takes ~20 ms on a 2-core machine (release build).
//! `cargo run --release -p optflow --example accuracy` prints the table,
//! `cargo run --release -p optflow --example timing` and `cargo bench -p optflow` the times.
//!
//! # Example
//! ```
//! use optflow::{horn_schunck, HornSchunckParams, Image};
//!
//! // A smooth texture and the same texture moved 0.5 px to the right and 0.25 px down.
//! let texture = |x: f32, y: f32| (0.31 * x + 0.17 * y).sin() + (0.23 * x - 0.29 * y).cos();
//! let (w, h) = (96, 80);
//! let first = Image::from_fn(w, h, |x, y| texture(x as f32, y as f32));
//! let second = Image::from_fn(w, h, |x, y| texture(x as f32 - 0.5, y as f32 - 0.25));
//!
//! let flow = horn_schunck(&first, &second, &HornSchunckParams::default())?;
//! let centre = (h / 2) * w + w / 2;
//! assert!((flow.u[centre] - 0.5).abs() < 0.05);
//! assert!((flow.v[centre] - 0.25).abs() < 0.05);
//!
//! // 1 px spans 2 m / 96 px of domain; at 25 fps, flow down the image is negative domain y.
//! let vel = flow.to_domain_velocity(2.0, 25.0)?;
//! assert!(vel.vy[centre] < 0.0);
//! # Ok::<(), optflow::FlowError>(())
//! ```
#![warn(missing_docs)]

mod error;
mod filter;
mod hs;
mod params;
mod solver;
mod stream;
mod types;
mod visual;

pub use error::FlowError;
pub use hs::{flow_sequence, horn_schunck, horn_schunck_with_initial};
pub use params::{COARSEST_LEVEL_SIZE, HornSchunckParams, MIN_LEVEL_SIZE};
pub use stream::VelocityStream;
pub use types::{DomainVelocity, Flow, Image};
pub use visual::{flow_to_rgb, write_flow_png};
