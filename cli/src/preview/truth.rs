//! The demo's comparison with its ground truth: error maps and the error curve.

use super::draw::{HOLE, line_plot, map_panel, panel_scale, panels_image};
use super::style::diverging;
use crate::manifest::frame_path;
use anyhow::{Context, Result};
use rayon::prelude::*;
use sfs::HeightField;
use std::path::Path;

/// Per-frame error figures against the truth, in metres ([`sfs::metrics::depth_error`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameError {
    /// RMS of SfS height − truth.
    pub sfs: f64,
    /// RMS of fluid surface − truth where there is fluid (`None` without fluid).
    pub surface: Option<f64>,
    /// The same with the frame's mean offset removed.
    pub surface_level_removed: Option<f64>,
    /// Mean of fluid surface − truth (0 without fluid).
    pub surface_offset: f32,
}

pub(super) fn frame_error(truth: &[f32], heights: &[f32], surface: &[f32]) -> FrameError {
    let h = sfs::metrics::depth_error(truth, heights, |_| true);
    let s = sfs::metrics::depth_error(truth, surface, |_| true);
    let fluid = s.count > 0;
    FrameError {
        sfs: f64::from(h.raw),
        surface: fluid.then_some(f64::from(s.raw)),
        surface_level_removed: fluid.then_some(f64::from(s.shape)),
        surface_offset: if fluid { s.offset } else { 0.0 },
    }
}

/// With ground truth (the demo): error maps `preview/error/NNNN.png` (SfS − truth and fluid
/// surface − truth, the latter with the frame's mean level removed, in mm) and the error
/// curve `preview/error.png`, read from the result folder `result`'s `heights/` and
/// `surface/`. Returns the per-frame errors. `index.html` shows them when present.
pub fn write_ground_truth(result: &Path, truth: &[HeightField]) -> Result<Vec<FrameError>> {
    let dir = result.join("preview");
    crate::output::create_subdir(&dir.join("error"), 2)
        .with_context(|| format!("cannot create {}", dir.join("error").display()))?;
    let read = |kind: &str, k: usize| -> Result<Vec<f32>> {
        let (_, _, v) = sfs::npy::read_npy_f32(&frame_path(result, kind, k, "npy"))?;
        Ok(v)
    };
    let grids: Vec<(Vec<f32>, Vec<f32>)> = (0..truth.len())
        .map(|k| Ok((read("heights", k)?, read("surface", k)?)))
        .collect::<Result<_>>()?;
    let errors: Vec<FrameError> = truth
        .iter()
        .zip(&grids)
        .map(|(t, (h, s))| frame_error(&t.data, h, s))
        .collect();
    // One colour range for every frame: the largest per-frame RMS, at least 1 mm.
    let span = errors
        .iter()
        .flat_map(|e| [Some(e.sfs), e.surface_level_removed])
        .flatten()
        .fold(0.001f64, f64::max) as f32
        * 2.0;
    truth
        .par_iter()
        .zip(&grids)
        .zip(&errors)
        .enumerate()
        .try_for_each(|(k, ((t, (h, s)), e))| {
            let (cols, rows) = (t.cols, t.rows);
            let sc = panel_scale(cols);
            let offset = e.surface_offset;
            let diff = |data: &[f32], off: f32| {
                map_panel(cols, rows, sc, |c, r| {
                    let i = r * cols + c;
                    let d = data[i] - t.data[i] - off;
                    if d.is_finite() {
                        diverging(d / span)
                    } else {
                        HOLE
                    }
                })
            };
            let img = panels_image(
                &[
                    ("SfS − truth", diff(h, 0.0)),
                    ("fluid − truth, level removed", diff(s, offset)),
                ],
                1000.0 * span,
                "error (mm)",
                &[],
            )?;
            let p = frame_path(&dir, "error", k, "png");
            img.save(&p)
                .with_context(|| format!("cannot write {}", p.display()))
        })?;
    let mm = |v: Option<f64>| v.map(|x| 1000.0 * x);
    line_plot(
        &dir.join("error.png"),
        "Error against the ground truth",
        "RMS (mm)",
        true,
        &[
            (
                "SfS heights",
                errors.iter().map(|e| mm(Some(e.sfs))).collect(),
            ),
            (
                "fluid surface",
                errors.iter().map(|e| mm(e.surface)).collect(),
            ),
            (
                "fluid surface, level removed",
                errors.iter().map(|e| mm(e.surface_level_removed)).collect(),
            ),
        ],
    )?;
    Ok(errors)
}
