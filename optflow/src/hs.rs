//! The coarse-to-fine Horn–Schunck driver.

use crate::filter::{gaussian_blur, zoom_in_flow, zoom_out};
use crate::solver::{Coeff, SplitFlow, data_term, sor, warp};
use crate::types::check_len;
use crate::{Flow, FlowError, HornSchunckParams, Image};

/// The flow of every consecutive pair of a sequence, `frames[k] → frames[k + 1]` (one fewer
/// than the frames; none for fewer than two). The pairs run side by side on the rayon pool;
/// each pair is solved as `params` says (use [`HornSchunckParams::for_size`], whose sweeps are
/// serial, so the pool is not oversubscribed). The result does not depend on the thread count.
///
/// # Errors
/// The first error of [`horn_schunck`] on any pair.
pub fn flow_sequence(frames: &[Image], params: &HornSchunckParams) -> Result<Vec<Flow>, FlowError> {
    use rayon::prelude::*;
    frames
        .par_windows(2)
        .map(|w| horn_schunck(&w[0], &w[1], params))
        .collect()
}

/// Dense Horn–Schunck optical flow from `first` to `second`, coarse to fine with warping.
///
/// Returns the flow in pixels per frame on the grid of `first`:
/// `first(x, y) ≈ second(x + u, y + v)`, `u` to the right, `v` down the image
/// (see [`Flow`]). With `params.levels == 1` and `params.warps == 1` this is the classic
/// single-scale method ([`HornSchunckParams::single_scale`]), which only recovers
/// displacements of about a pixel or less.
///
/// Both frames are first mapped jointly to `[0, 1]` (so `alpha` is independent of the
/// intensity range) and smoothed by `presmoothing_sigma`. Then, from the coarsest pyramid level
/// to the finest, the flow of the coarser level is upsampled and refined by `warps`
/// re-linearisations, each solved by SOR sweeps until `tolerance` or `max_iterations`.
///
/// # Errors
/// - [`FlowError::DataLength`] if a frame's buffer is not `width * height` long,
/// - [`FlowError::SizeMismatch`] if the frames differ in size,
/// - [`FlowError::NonFinite`] if a frame holds NaN or ±∞,
/// - [`FlowError::InvalidParameter`] if a parameter is out of range,
/// - [`FlowError::TooSmall`] if the coarsest pyramid level would be smaller than
///   [`MIN_LEVEL_SIZE`](crate::MIN_LEVEL_SIZE).
pub fn horn_schunck(
    first: &Image,
    second: &Image,
    params: &HornSchunckParams,
) -> Result<Flow, FlowError> {
    horn_schunck_from(first, second, None, params)
}

/// Like [`horn_schunck`], but starts from `initial` (a flow on the grid of `first`, e.g. the
/// previous frame pair's result) instead of zero at the coarsest level.
///
/// The initial flow is subsampled to the coarsest level, so a good guess mostly saves work at
/// the coarse levels and helps with large displacements.
///
/// # Errors
/// As [`horn_schunck`]; also [`FlowError::SizeMismatch`] if `initial` does not match the
/// frames, [`FlowError::DataLength`] if its buffers do not match its size and
/// [`FlowError::InvalidParameter`] if it holds non-finite vectors.
pub fn horn_schunck_with_initial(
    first: &Image,
    second: &Image,
    initial: &Flow,
    params: &HornSchunckParams,
) -> Result<Flow, FlowError> {
    horn_schunck_from(first, second, Some(initial), params)
}

fn validate_frames(first: &Image, second: &Image) -> Result<(), FlowError> {
    check_len(first.width, first.height, first.data.len())?;
    check_len(second.width, second.height, second.data.len())?;
    if (first.width, first.height) != (second.width, second.height) {
        return Err(FlowError::SizeMismatch {
            first_width: first.width,
            first_height: first.height,
            second_width: second.width,
            second_height: second.height,
        });
    }
    for (frame, img) in [first, second].into_iter().enumerate() {
        if let Some(k) = img.data.iter().position(|x| !x.is_finite()) {
            return Err(FlowError::NonFinite {
                frame,
                x: k % img.width,
                y: k / img.width,
            });
        }
    }
    Ok(())
}

fn horn_schunck_from(
    first: &Image,
    second: &Image,
    initial: Option<&Flow>,
    params: &HornSchunckParams,
) -> Result<Flow, FlowError> {
    params.validate()?;
    validate_frames(first, second)?;
    let (width, height) = (first.width, first.height);
    let sizes = params.level_sizes(width, height)?;
    if let Some(init) = initial {
        init.check()?;
        if (init.width, init.height) != (width, height) {
            return Err(FlowError::SizeMismatch {
                first_width: width,
                first_height: height,
                second_width: init.width,
                second_height: init.height,
            });
        }
        if init.u.iter().chain(&init.v).any(|x| !x.is_finite()) {
            return Err(FlowError::InvalidParameter {
                name: "initial",
                reason: "the initial flow holds non-finite vectors".into(),
            });
        }
    }
    let par = params.parallel;

    // Joint normalisation to [0, 1], in f64 so that huge ranges cannot overflow.
    let (lo, hi) = first
        .data
        .iter()
        .chain(&second.data)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(f64::from(x)), hi.max(f64::from(x)))
        });
    let scale = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
    let normalise = |img: &Image| -> Vec<f32> {
        let data: Vec<f32> = img
            .data
            .iter()
            .map(|&x| ((f64::from(x) - lo) * scale) as f32)
            .collect();
        gaussian_blur(&data, width, height, params.presmoothing_sigma, par)
    };

    // Pyramids, finest first; the two frames' pyramids are independent.
    let build = |img: &Image| -> Vec<Vec<f32>> {
        let mut pyramid = vec![normalise(img)];
        for l in 1..sizes.len() {
            let next = zoom_out(&pyramid[l - 1], sizes[l - 1], sizes[l], params.zoom, par);
            pyramid.push(next);
        }
        pyramid
    };
    let (pyr1, pyr2) = if par {
        rayon::join(|| build(first), || build(second))
    } else {
        (build(first), build(second))
    };

    let coarsest = sizes.len() - 1;
    let (cw, ch) = sizes[coarsest];
    let (mut u, mut v) = match initial {
        None => (vec![0.0f32; cw * ch], vec![0.0f32; cw * ch]),
        Some(init) => subsample_flow(init, &sizes, params.zoom),
    };
    let alpha2 = params.alpha * params.alpha;
    let mut coeffs: [Vec<Coeff>; 2] = [Vec::new(), Vec::new()];
    for level in (0..sizes.len()).rev() {
        let (w, h) = sizes[level];
        if level != coarsest {
            u = zoom_in_flow(&u, sizes[level + 1], (w, h), params.zoom, par);
            v = zoom_in_flow(&v, sizes[level + 1], (w, h), params.zoom, par);
        }
        let (i1, i2) = (&pyr1[level], &pyr2[level]);
        let mut split = SplitFlow::from_rows(&u, &v, w, h);
        for _ in 0..params.warps {
            let i2w = warp(i2, &split, par);
            data_term(i1, &i2w, &split, alpha2, par, &mut coeffs);
            sor(
                &mut split,
                &coeffs,
                params.sor_omega,
                params.tolerance,
                params.max_iterations,
                par,
            );
        }
        split.to_rows(&mut u, &mut v);
    }
    Ok(Flow {
        width,
        height,
        u,
        v,
    })
}

/// Brings a full-resolution flow to the coarsest level: point-sampled at the positions the
/// coarse pixels stand for and scaled by the accumulated zoom.
fn subsample_flow(init: &Flow, sizes: &[(usize, usize)], zoom: f32) -> (Vec<f32>, Vec<f32>) {
    let (fw, fh) = sizes[0];
    let (cw, ch) = sizes[sizes.len() - 1];
    let levels = sizes.len() - 1;
    let factor = zoom.powi(levels as i32);
    let mut u = vec![0.0; cw * ch];
    let mut v = vec![0.0; cw * ch];
    for i in 0..ch {
        let y = ((i as f32 / factor).round() as usize).min(fh - 1);
        for j in 0..cw {
            let x = ((j as f32 / factor).round() as usize).min(fw - 1);
            u[i * cw + j] = init.u[y * fw + x] * factor;
            v[i * cw + j] = init.v[y * fw + x] * factor;
        }
    }
    (u, v)
}
