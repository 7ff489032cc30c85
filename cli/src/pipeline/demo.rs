//! `demo`: render the built-in synthetic wave video, reconstruct it, and compare with the
//! truth.

use super::config::ReconstructConfig;
use super::frames::FrameSource;
use super::reconstruct::{Stop, reconstruct_into};
use super::stages::{Progress, with_threads};
use crate::manifest::{RunManifest, frame_path};
use crate::output::OutputDir;
use crate::preview;
use anyhow::{Result, ensure};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sfs::npy::write_npy_f32;
use sfs::{Frame, HeightField};
use std::path::Path;

/// The root-mean-square difference of two grids over the cells where both are finite (0
/// when there is none; [`sfs::metrics::DifferenceSums`], the sums of
/// [`sfs::metrics::depth_error`], in `f64`), and the number of cells where `b` is not finite.
pub fn rmse_finite(a: &[f32], b: &[f32]) -> (f64, usize) {
    let sums = sfs::metrics::DifferenceSums::new(a, b, |_| true);
    let missing = a.iter().zip(b).filter(|(_, y)| !y.is_finite()).count();
    let rms = if sums.count == 0 { 0.0 } else { sums.rms() };
    (rms, missing)
}

/// How well the demo recovered its own synthetic water (RMS over all frames).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DemoAccuracy {
    /// Standard deviation of the true wave heights (m).
    pub wave_std: f64,
    /// RMSE of the SfS heights against the truth (m).
    pub sfs_rmse: f64,
    /// RMSE of the fluid surface against the truth (m), where there is fluid, after the
    /// warm-up frames.
    pub surface_rmse: f64,
    /// The same after removing each frame's mean offset (the settled fluid level need not be
    /// the still depth: ΔH comes from the settled fluid, eq. 3).
    pub surface_rmse_offset_removed: f64,
    /// Mean offset of the fluid surface from the truth (m).
    pub surface_offset: f64,
    /// Pixels without fluid, summed over the frames after the warm-up.
    pub surface_holes: usize,
    /// Frames left out of the surface measures (5 when there are more than 10): the fluid
    /// starts in the first frame's shape but is still guided into its flow then.
    pub warmup_frames: usize,
}

/// Longest built-in video (frames).
const MAX_DEMO_FRAMES: usize = 10_000;

/// `fluidrec demo`: render the built-in synthetic wave video, reconstruct it, and compare
/// with the truth. Writes `input/NNNN.png` (the rendered frames), `truth/NNNN.npy` (the true
/// heights) and `accuracy.json` beside the usual results.
pub fn demo(
    video: &sfs::synthetic::SyntheticVideo,
    config: &ReconstructConfig,
    out: &Path,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<(RunManifest, DemoAccuracy)> {
    let config = ReconstructConfig {
        fps: Some(video.fps),
        width: video.width,
        depth: video.depth,
        ..config.clone()
    };
    config.validate()?;
    ensure!(
        (1..=MAX_DEMO_FRAMES).contains(&video.frames),
        "--frames {} is outside 1..={MAX_DEMO_FRAMES}",
        video.frames
    );
    ensure!(
        (16..=8192).contains(&video.cols) && (16..=8192).contains(&video.rows),
        "--size {}x{} is outside 16..=8192 pixels per side",
        video.cols,
        video.rows
    );
    // The rendered video (true heights and frames, f32 each) is held for the whole run.
    let (scene, params) = config.resolve(video.cols, video.rows)?;
    let mut estimate = config.memory_estimate(&scene, &params, video.cols * video.rows);
    estimate.held_frame_bytes = (video.frames as u64)
        .saturating_mul((video.cols * video.rows) as u64)
        .saturating_mul(8);
    estimate.check(config.allow_large)?;
    let dir = OutputDir::create(out, force, &[])?;
    let result = with_threads(config.threads, || -> Result<_> {
        progress(Progress::Stage {
            name: "render",
            total: video.frames,
        });
        let (rows, cols) = (video.rows, video.cols);
        for sub in ["input", "truth"] {
            crate::output::create_subdir(&dir.path().join(sub), 1)?;
        }
        let truth: Vec<HeightField> = (0..video.frames)
            .into_par_iter()
            .map(|k| video.heights(k))
            .collect();
        let frames: Vec<Frame> = truth
            .par_iter()
            .map(|h| sfs::render_lambertian(h, &video.light, video.albedo))
            .collect();
        frames
            .par_iter()
            .zip(&truth)
            .enumerate()
            .try_for_each(|(k, (f, h))| {
                sfs::save_png(f, &frame_path(dir.path(), "input", k, "png"))?;
                write_npy_f32(
                    &frame_path(dir.path(), "truth", k, "npy"),
                    rows,
                    cols,
                    &h.data,
                )?;
                anyhow::Ok(())
            })?;
        progress(Progress::Advance { done: video.frames });
        let manifest = reconstruct_into(
            dir.path(),
            "built-in synthetic waves (fluidrec demo)",
            FrameSource::Memory(&frames),
            &config,
            Stop::Fluid,
            progress,
        )?;
        let accuracy = demo_accuracy(dir.path(), &truth)?;
        if config.previews {
            preview::write_ground_truth(dir.path(), &truth)?;
        }
        std::fs::write(
            dir.path().join("accuracy.json"),
            serde_json::to_string_pretty(&accuracy)?,
        )?;
        Ok((manifest, accuracy))
    })??;
    dir.commit()?;
    Ok(result)
}

fn demo_accuracy(dir: &Path, truth: &[HeightField]) -> Result<DemoAccuracy> {
    let all: Vec<f32> = truth.iter().flat_map(|h| h.data.iter().copied()).collect();
    let mean = all.iter().map(|&z| z as f64).sum::<f64>() / all.len() as f64;
    let wave_std =
        (all.iter().map(|&z| (z as f64 - mean).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
    let (mut sfs_sq, mut surf_sq, mut surf_sq_centred, mut offset_sum) = (0.0, 0.0, 0.0, 0.0);
    let (mut n_sfs, mut n_surf, mut holes) = (0usize, 0usize, 0usize);
    let warmup = if truth.len() > 10 { 5 } else { 0 };
    for (k, t) in truth.iter().enumerate() {
        let (_, _, h) = sfs::npy::read_npy_f32(&frame_path(dir, "heights", k, "npy"))?;
        let (_, _, s) = sfs::npy::read_npy_f32(&frame_path(dir, "surface", k, "npy"))?;
        let (e, _) = rmse_finite(&t.data, &h);
        sfs_sq += e * e * t.data.len() as f64;
        n_sfs += t.data.len();
        if k < warmup {
            continue;
        }
        let pairs: Vec<(f64, f64)> = t
            .data
            .iter()
            .zip(&s)
            .filter(|(_, z)| z.is_finite())
            .map(|(&a, &b)| (a as f64, b as f64))
            .collect();
        holes += s.len() - pairs.len();
        if pairs.is_empty() {
            continue;
        }
        let offset = pairs.iter().map(|(a, b)| b - a).sum::<f64>() / pairs.len() as f64;
        for (a, b) in &pairs {
            surf_sq += (b - a).powi(2);
            surf_sq_centred += (b - a - offset).powi(2);
        }
        offset_sum += offset * pairs.len() as f64;
        n_surf += pairs.len();
    }
    let n_surf_f = n_surf.max(1) as f64;
    Ok(DemoAccuracy {
        wave_std,
        sfs_rmse: (sfs_sq / n_sfs.max(1) as f64).sqrt(),
        surface_rmse: (surf_sq / n_surf_f).sqrt(),
        surface_rmse_offset_removed: (surf_sq_centred / n_surf_f).sqrt(),
        surface_offset: offset_sum / n_surf_f,
        surface_holes: holes,
        warmup_frames: warmup,
    })
}
