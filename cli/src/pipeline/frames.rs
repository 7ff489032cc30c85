//! The frames of a run: where they come from ([`FrameSource`], one pass per read), and the
//! main pass's window ([`FrameStream`]): [`WINDOW`] frames at a time through preprocessing,
//! shape from shading and optical flow, each frame's [`SurfaceFrame`] handed out once its
//! successor is known.

use super::config::ReconstructConfig;
use super::stages::Stages;
use crate::manifest::frame_path;
use anyhow::{Context, Result, ensure};
use guiding::{Grid2, SurfaceFrame};
use optflow::{HornSchunckParams, Image};
use rayon::prelude::*;
use sfs::npy::write_npy_f32;
use sfs::{Frame, FrameReader, HeightField, TransferDecision};
use std::collections::VecDeque;
use std::path::Path;

/// Frames the main pass holds at once (preprocessed, heights, flow): the parallel stages run
/// over a window, and memory does not grow with the number of frames.
pub const WINDOW: usize = 16;
// The surface stream decides `auto` on its first AUTO_FRAMES frames: the first window must
// hold them (or the whole input) for the first frame to come out.
const _: () = assert!(WINDOW >= guiding::AUTO_FRAMES);

/// `frame` averaged over `n × n` blocks (`--downscale`), refused when that leaves it smaller
/// than the solvers take (the library's guard, [`Frame::try_downscaled`]).
fn downscaled(frame: Frame, n: usize) -> Result<Frame> {
    if n == 1 {
        return Ok(frame);
    }
    frame
        .try_downscaled(n)
        .map_err(|e| anyhow::anyhow!("--downscale {n}: {e}"))
}

/// `frame` resampled onto the metric top view of the camera geometry, when there is one.
fn rectified(frame: Frame, rect: Option<&sfs::geometry::Rectification>) -> Result<Frame> {
    match rect {
        None => Ok(frame),
        Some(r) => r
            .apply(&frame)
            .context("camera geometry (all frames must have the first one's size)"),
    }
}

/// One pass over a run's frames.
type FramePass<'s> = Box<dyn Iterator<Item = Result<Frame>> + 's>;

/// Where the frames of a run come from. Each pass over the video reads them again.
#[derive(Debug, Clone, Copy)]
pub enum FrameSource<'a> {
    /// A video file, a folder of images or one image, with the configured range and stride.
    Input(&'a Path),
    /// Frames already in memory (e.g. rendered ones), described by a name in `run.json`.
    Memory(&'a [Frame]),
}

impl FrameSource<'_> {
    /// One pass over the frames.
    pub(super) fn frames<'s>(
        &'s self,
        config: &ReconstructConfig,
    ) -> Result<Box<dyn Iterator<Item = Result<Frame>> + 's>> {
        Ok(self.frames_and_transfer(config)?.0)
    }

    /// One pass over the frames, and the transfer curve they are decoded with (`None` for
    /// frames in memory, which are linear already).
    pub(super) fn frames_and_transfer<'s>(
        &'s self,
        config: &ReconstructConfig,
    ) -> Result<(FramePass<'s>, Option<TransferDecision>)> {
        match *self {
            FrameSource::Input(path) => {
                let selection = config.frame_selection();
                let reader = FrameReader::open_with(path, &selection, config.transfer_choice()?)
                    .with_context(|| format!("cannot open input {}", path.display()))?;
                let decision = reader.transfer().clone();
                let n = config.frame_downscale();
                let rect = config.rectification.clone();
                let pass: FramePass<'s> = Box::new(reader.map(move |f| {
                    f.with_context(|| format!("cannot read {}", path.display()))
                        .and_then(|f| rectified(f, rect.as_deref()))
                        .and_then(|f| downscaled(f, n))
                }));
                Ok((pass, Some(decision)))
            }
            FrameSource::Memory(frames) => {
                let n = config.frame_downscale();
                let rect = config.rectification.clone();
                let selection = config.frame_selection();
                Ok((
                    Box::new(
                        frames
                            .iter()
                            .enumerate()
                            .filter(move |&(k, _)| selection.contains(k))
                            .map(move |(_, f)| {
                                rectified(f.clone(), rect.as_deref()).and_then(|f| downscaled(f, n))
                            }),
                    ),
                    None,
                ))
            }
        }
    }
}

/// What the run reads of its input besides the pixels: the frame files in reading order (after
/// range and stride) and the warnings about the input the user must read.
#[derive(Debug, Default)]
pub(super) struct InputListing {
    /// The file each frame is read from, relative to the input folder (a single image: its
    /// name; a video or frames in memory: none).
    pub(super) files: Vec<String>,
    /// Files of the folder not read as frames, gaps and repeats in the frame numbers
    /// ([`sfs::FolderListing::warnings`]).
    pub(super) warnings: Vec<String>,
}

impl FrameSource<'_> {
    /// The input's [`InputListing`]. A special file given as the input is refused here, before
    /// anything opens it.
    pub(super) fn listing(&self, config: &ReconstructConfig) -> Result<InputListing> {
        let FrameSource::Input(path) = *self else {
            return Ok(InputListing::default());
        };
        let kind = sfs::input_kind(path)
            .with_context(|| format!("cannot open input {}", path.display()))?;
        let selection = config.frame_selection();
        let name = |p: &Path| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        };
        Ok(match kind {
            sfs::InputKind::Folder => {
                let folder = sfs::scan_folder(path)
                    .with_context(|| format!("cannot open input {}", path.display()))?;
                InputListing {
                    files: folder
                        .frames
                        .iter()
                        .enumerate()
                        .filter(|&(k, _)| selection.contains(k))
                        .map(|(_, p)| name(p))
                        .collect(),
                    warnings: folder.warnings(),
                }
            }
            sfs::InputKind::Image => InputListing {
                files: selection
                    .contains(0)
                    .then(|| name(path))
                    .into_iter()
                    .collect(),
                warnings: Vec::new(),
            },
            sfs::InputKind::Video => InputListing::default(),
        })
    }
}

/// A frame of the main pass: the input frame and its preprocessed image (for the flow to the
/// next window); its heights and flow are in [`FrameStream::surfaces`].
pub(super) struct WindowFrame {
    input: Frame,
    image: Image,
}

/// The main pass: frames in, a window at a time through preprocessing, SfS and optical flow;
/// each frame's [`SurfaceFrame`] out once its successor is known.
pub(super) struct FrameStream<'a> {
    pub(super) source: Box<dyn Iterator<Item = Result<Frame>> + 'a>,
    /// Shape from shading with the video's decisions ([`sfs::SequenceShading`]).
    pub(super) shading: &'a sfs::SequenceShading,
    pub(super) flow: HornSchunckParams,
    pub(super) config: &'a ReconstructConfig,
    pub(super) dir: &'a Path,
    pub(super) n: usize,
    /// The frames of this pass whose heights are written (and whose calibrated albedo counts),
    /// numbered from its start: all for an ordinary run, a chunk's own frames after its
    /// overlap, none for a probe.
    pub(super) written: std::ops::Range<usize>,
    pub(super) next_index: usize,
    pub(super) window: VecDeque<WindowFrame>,
    /// The window's heights and flows in, the guiding input out: the library's velocity rule
    /// ([`guiding::SurfaceStream`]).
    pub(super) surfaces: guiding::SurfaceStream,
    /// Frames handed out so far.
    pub(super) emitted: usize,
    pub(super) albedo_sum: f32,
}

impl FrameStream<'_> {
    /// Read and process frames until the window holds [`WINDOW`] (or the video ends).
    pub(super) fn fill(&mut self, stages: &mut Stages<'_, '_>) -> Result<()> {
        let mut inputs = Vec::new();
        let mut ended = false;
        while self.window.len() + inputs.len() < WINDOW {
            match self.source.next() {
                Some(frame) => inputs.push(frame?),
                None => {
                    ended = true;
                    break;
                }
            }
        }
        self.push_window(stages, inputs)?;
        if ended {
            self.surfaces.finish();
        }
        Ok(())
    }

    /// Preprocess, solve and flow `inputs` and add them to the window and the surface stream.
    fn push_window(&mut self, stages: &mut Stages<'_, '_>, inputs: Vec<Frame>) -> Result<()> {
        if inputs.is_empty() {
            return Ok(());
        }
        let (cols, rows) = (inputs[0].width, inputs[0].height);
        ensure!(
            self.next_index + inputs.len() <= self.n,
            "the input holds more frames than on the first pass"
        );
        let dx = self.config.width / cols as f32;
        let pre: Vec<Frame> = stages.timed("preprocess", || {
            inputs
                .par_iter()
                .map(|f| self.shading.preprocessor.apply(f))
                .collect()
        });
        let (solutions, pre) = match self.config.parallax_rectification() {
            None => {
                let solutions = stages.timed("shape from shading", || {
                    self.shading.heights_of_preprocessed(&pre)
                });
                (solutions.context("shape from shading")?, pre)
            }
            Some(rect) => {
                // An oblique camera sees a crest displaced along its ray: the frame's shading
                // is moved to where the first solve's surface reflected it and solved again
                // (ARCHITECTURE.md, "Frames filmed at an angle"); the optical flow reads the
                // moved frames too.
                let solved = stages.timed("shape from shading", || {
                    pre.par_iter()
                        .map(|f| self.shading.heights_with_parallax(rect, f))
                        .collect::<Result<Vec<_>, _>>()
                });
                solved.context("shape from shading")?.into_iter().unzip()
            }
        };
        let first = self.next_index;
        let heights: Vec<HeightField> = solutions
            .into_iter()
            .enumerate()
            .map(|(k, s)| {
                if self.written.contains(&(first + k)) {
                    self.albedo_sum += s.albedo;
                }
                s.height
            })
            .collect();
        for (k, h) in heights.iter().enumerate() {
            crate::limits::check_heights(h, self.config.depth)
                .with_context(|| format!("frame {}", self.next_index + k))?;
        }
        // The written frames of this window, numbered from the pass's first written one.
        let from = self.written.start.clamp(first, first + heights.len());
        let to = self.written.end.clamp(from, first + heights.len());
        if to > from {
            write_grids(
                self.dir,
                "heights",
                from - self.written.start,
                (cols, rows),
                &heights[from - first..to - first],
            )?;
        }
        let mut images: Vec<Image> = pre
            .into_iter()
            .map(|f| Image::new(f.width, f.height, f.data))
            .collect::<Result<_, _>>()
            .context("optical flow input")?;
        // The pairs of this window, and the pair from the last frame held to the first new one.
        let held = self.window.back().map(|w| w.image.clone());
        let held_exists = held.is_some();
        let with_held: Vec<Image> = held.into_iter().chain(images.iter().cloned()).collect();
        let flows = stages.timed("optical flow", || {
            optflow::flow_sequence(&with_held, &self.flow)
        });
        let mut velocities = flows
            .context("optical flow")?
            .iter()
            .map(|f| {
                let vel = f.to_domain_velocity(self.config.width, self.config.kept_frame_rate())?;
                Ok(Grid2::velocity_pair(cols, rows, dx, vel.vx, vel.vy)?)
            })
            .collect::<Result<Vec<_>>>()
            .context("optical flow")?
            .into_iter();
        // The flow into each new frame: from the held frame for the first (none at the very
        // start), then from its predecessor in this window.
        self.next_index += inputs.len();
        for (i, ((input, height), image)) in inputs
            .into_iter()
            .zip(heights)
            .zip(images.drain(..))
            .enumerate()
        {
            let flow = if held_exists || i > 0 {
                velocities.next()
            } else {
                None
            };
            self.surfaces
                .push(Grid2::new(cols, rows, dx, height.data)?, flow)?;
            self.window.push_back(WindowFrame { input, image });
        }
        Ok(())
    }

    /// A sample of the heights of the frames in the window (the previews' colour scale).
    pub(super) fn height_sample(&self) -> Vec<f32> {
        let sampled: Vec<f32> = self
            .surfaces
            .pending_heights()
            .flat_map(|h| h.data.iter().step_by(7).copied())
            .collect();
        sampled
    }

    /// The next frame's index, input and guiding input, or `None` at the end.
    pub(super) fn next_frame(
        &mut self,
        stages: &mut Stages<'_, '_>,
    ) -> Result<Option<(usize, Frame, SurfaceFrame)>> {
        if self.window.len() < 2 {
            self.fill(stages)?;
        }
        let Some(frame) = self.surfaces.next_frame().context("velocity source")? else {
            return Ok(None);
        };
        let current = self
            .window
            .pop_front()
            .context("the frame window and the surface stream disagree")?;
        let k = self.emitted;
        self.emitted += 1;
        Ok(Some((k, current.input, frame)))
    }
}

/// Write one `.npy` grid per frame into `dir/kind/`, numbered from `first`.
pub(super) fn write_grids(
    dir: &Path,
    kind: &str,
    first: usize,
    (cols, rows): (usize, usize),
    grids: &[HeightField],
) -> Result<()> {
    crate::output::create_subdir(&dir.join(kind), 1)?;
    grids.par_iter().enumerate().try_for_each(|(k, g)| {
        write_npy_f32(
            &frame_path(dir, kind, first + k, "npy"),
            rows,
            cols,
            &g.data,
        )?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscale_refusals_name_the_flag() {
        let f = Frame::filled(40, 30, 0.5);
        assert_eq!(downscaled(f.clone(), 1).unwrap(), f);
        assert_eq!(downscaled(f.clone(), 10).unwrap(), f.downscaled(10));
        let e = downscaled(f.clone(), 11).unwrap_err().to_string();
        assert!(
            e.contains("--downscale 11") && e.contains("leaves 3×2 of 40×30 frames"),
            "{e}"
        );
        for bad in [0, sfs::MAX_DOWNSCALE + 1] {
            let e = downscaled(f.clone(), bad).unwrap_err().to_string();
            assert!(e.contains("--downscale") && e.contains("1..=16"), "{e}");
        }
    }
}
