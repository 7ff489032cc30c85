//! What the runs share: progress reporting and stage timing, the worker pool, one guided
//! frame and its files, and the parts of `run.json` every command writes.

use crate::manifest::{DomainInfo, FrameRecord, frame_path};
use crate::preview;
use anyhow::{Context, Result};
use guiding::{Grid2, GuidedRun, RunParams, Scene, TargetParticles};
use sfs::npy::write_npy_f32;
use sph_core::ply::write_fluid;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// What a run reports while it works.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Progress<'a> {
    /// A stage begins, with its number of units (frames).
    Stage {
        /// Stage name.
        name: &'a str,
        /// Units of work.
        total: usize,
    },
    /// `done` units of the current stage are finished.
    Advance {
        /// Units done so far.
        done: usize,
    },
    /// Something the user should read before the heavy part (the memory estimate) or about
    /// the result (a warning); shown on stderr.
    Note(String),
}

/// A stage timer that also reports progress. The times are disjoint: a [`Stages::timed`]
/// section inside a stage (the streamed SfS and optical flow while the guided run reads on)
/// counts for its own name only, so the times add up to the run's.
pub(crate) struct Stages<'p, 'a> {
    progress: &'p mut (dyn FnMut(Progress<'a>) + Send),
    pub(crate) timings: BTreeMap<String, f64>,
    current: Option<(String, Instant)>,
    /// Seconds of `timed` sections inside the current stage.
    nested: f64,
}

impl<'p, 'a> Stages<'p, 'a> {
    pub(crate) fn new(progress: &'p mut (dyn FnMut(Progress<'a>) + Send)) -> Self {
        Self {
            progress,
            timings: BTreeMap::new(),
            current: None,
            nested: 0.0,
        }
    }

    pub(crate) fn begin(&mut self, name: &'a str, total: usize) {
        self.end();
        (self.progress)(Progress::Stage { name, total });
        self.current = Some((name.to_string(), Instant::now()));
    }

    /// Report a note (see [`Progress::Note`]).
    pub(crate) fn note(&mut self, text: &str) {
        (self.progress)(Progress::Note(text.to_owned()));
    }

    pub(crate) fn advance(&mut self, done: usize) {
        (self.progress)(Progress::Advance { done });
    }

    /// Time `f` under `name` without reporting it as a stage (the streamed stages of the main
    /// pass interleave under one progress bar).
    pub(crate) fn timed<T>(&mut self, name: &str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        let seconds = start.elapsed().as_secs_f64();
        *self.timings.entry(name.to_string()).or_default() += seconds;
        self.nested += seconds;
        out
    }

    pub(crate) fn end(&mut self) {
        if let Some((name, start)) = self.current.take() {
            let own = (start.elapsed().as_secs_f64() - self.nested).max(0.0);
            *self.timings.entry(name).or_default() += own;
        }
        self.nested = 0.0;
    }

    pub(crate) fn finish(mut self) -> BTreeMap<String, f64> {
        self.end();
        self.timings
    }
}

/// Run `f` on a pool of `threads` workers (the global pool when `None`).
pub(crate) fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> Result<T> {
    match threads {
        None => Ok(f()),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the worker threads")?;
            Ok(pool.install(f))
        }
    }
}

/// A frame just guided: its record so far and a copy of the fluid as it ended the frame, so
/// that its files are written ([`write_guided`]) while the next frame is guided.
pub(crate) struct GuidedFrame {
    record: FrameRecord,
    fluid: sph_core::FluidParticles,
    targets: TargetParticles,
}

impl GuidedFrame {
    /// The frame's index.
    pub(crate) fn index(&self) -> usize {
        self.record.index
    }
}

/// Guide the fluid through frame `k` towards `targets`.
pub(crate) fn guide(
    run: &mut GuidedRun,
    targets: TargetParticles,
    k: usize,
) -> Result<GuidedFrame> {
    let start = Instant::now();
    let report = run.advance_frame(&targets)?;
    let record = FrameRecord {
        index: k,
        fluid_particles: report.particles,
        target_particles: targets.len(),
        born: report.born,
        died: report.died,
        steps: report.steps,
        simulate_seconds: start.elapsed().as_secs_f64(),
        ..Default::default()
    };
    Ok(GuidedFrame {
        record,
        fluid: run.fluid().clone(),
        targets,
    })
}

/// Write a guided frame's fluid (`fluid/NNNN.ply`) and surface (`surface/NNNN.npy`); its record
/// with the tracking fidelity, and the surface.
pub(crate) fn write_guided(
    frame: GuidedFrame,
    params: &RunParams,
    dir: &Path,
    (cols, rows, dx): (usize, usize, f32),
) -> Result<(FrameRecord, Grid2)> {
    let k = frame.record.index;
    write_fluid(&frame_path(dir, "fluid", k, "ply"), &frame.fluid)?;
    let surface = params.surface_map(&frame.fluid, cols, rows, dx);
    write_npy_f32(
        &frame_path(dir, "surface", k, "npy"),
        rows,
        cols,
        &surface.data,
    )?;
    let record = with_tracking(frame.record, params.tracking(&surface, &frame.targets));
    Ok((record, surface))
}

/// [`guide`] then [`write_guided`].
pub(crate) fn guide_and_write(
    run: &mut GuidedRun,
    targets: TargetParticles,
    dir: &Path,
    k: usize,
    grid: (usize, usize, f32),
) -> Result<(FrameRecord, Grid2)> {
    let frame = guide(run, targets, k)?;
    write_guided(frame, run.params(), dir, grid)
}

/// The `outputs` map of `run.json`: each kind's file pattern (`.npy` for grids, `.ply` for
/// particles), plus the preview page when written.
pub(crate) fn output_files(kinds: &[&str], previews: bool) -> BTreeMap<String, String> {
    let mut outputs: BTreeMap<String, String> = kinds
        .iter()
        .map(|&k| {
            let ext = if matches!(k, "heights" | "surface") {
                "npy"
            } else {
                "ply"
            };
            (k.to_string(), format!("{k}/NNNN.{ext}"))
        })
        .collect();
    if previews {
        outputs.insert("preview".into(), "preview/index.html".into());
    }
    outputs
}

/// End the stages; write the preview plots and page (timed as their own stage) when asked.
pub(crate) fn finish_with_previews(
    mut stages: Stages<'_, '_>,
    enabled: bool,
    dir: &Path,
    frames: usize,
    records: &[FrameRecord],
    notes: &[String],
) -> Result<BTreeMap<String, f64>> {
    if !enabled {
        return Ok(stages.finish());
    }
    stages.begin("previews", 1);
    stages.end();
    let start = Instant::now();
    let mut timings = stages.timings.clone();
    preview::write_preview_summary(&dir.join("preview"), frames, records, &timings, notes)?;
    *timings.entry("previews".into()).or_default() += start.elapsed().as_secs_f64();
    stages.advance(1);
    Ok(timings)
}

pub(crate) fn domain_info(scene: &Scene, dx: f32, sim: &sph_core::Simulation) -> DomainInfo {
    let domain = sim.domain();
    DomainInfo {
        width: scene.width,
        height: scene.height,
        depth: scene.depth,
        dx,
        origin: [0.0, 0.0, 0.0],
        extent: [scene.width, scene.height, domain.max.z],
        units: "m".into(),
        axes: crate::manifest::FOLDER_AXES.into(),
    }
}

pub(crate) fn run_params_json(p: &RunParams) -> serde_json::Value {
    // Every field of the library's parameter set, as the run used it (`guiding`'s `serde`).
    serde_json::to_value(p).unwrap_or(serde_json::Value::Null)
}

/// `record` with the frame's tracking fidelity (`guiding::GuidedRun::tracking`) filled in.
fn with_tracking(record: FrameRecord, tracking: Option<guiding::Tracking>) -> FrameRecord {
    FrameRecord {
        tracking_correlation: tracking.map(|t| t.correlation),
        tracking_amplitude_ratio: tracking.map(|t| t.amplitude_ratio),
        tracking_error: tracking.map(|t| t.error),
        ..record
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_sections_count_once_so_the_times_add_up_to_the_run() {
        let mut sink = |_: Progress<'_>| {};
        let start = Instant::now();
        let mut stages = Stages::new(&mut sink);
        stages.begin("guide", 1);
        stages.timed("shape from shading", || {
            std::thread::sleep(std::time::Duration::from_millis(30))
        });
        stages.begin("previews", 1);
        let timings = stages.finish();
        let wall = start.elapsed().as_secs_f64();
        let sum: f64 = timings.values().sum();
        assert!(timings["shape from shading"] >= 0.03, "{timings:?}");
        // Counting the section inside "guide" as well would make the sum exceed the wall time
        // by its 30 ms.
        assert!(sum <= wall, "{timings:?} add up to {sum} s in {wall} s");
        assert!(timings["guide"] >= 0.0 && timings["previews"] >= 0.0);
    }
}
