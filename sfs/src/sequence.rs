//! Sequence-level preprocessing: the illumination is fitted once on the temporal mean of a
//! video's frames, then every frame is divided by it and low-passed.
//!
//! Fixed lighting stays in the mean frame while the shading of moving waves averages out, so
//! genuine large-scale wave shading is not mistaken for lighting (a per-frame fit took the
//! 0.11–0.17 frame-scale variation of the demo's 2 cm waves for lighting and raised the SfS
//! error from 0.23σ to 0.46–0.61σ).
//!
//! The fit needs one pass over the frames ([`MeanFrame`]); the correction is then applied frame
//! by frame ([`SequencePreprocessor::apply`]), so a long video never has to be held in memory.

use crate::frame::Frame;
use crate::height::HeightField;
use crate::light::{LightEstimate, estimate_light_frames, estimate_light_frames_at_slant};
use crate::preprocess::{
    IlluminationCorrection, PreprocessParams, divide_illumination, illumination_variation,
    polynomial_illumination, preprocess,
};
use crate::solver::{SfsError, SfsSolver};
use rayon::prelude::*;

/// The plane of a sequence's time-mean heights, for removing a static tilt.
///
/// Water cannot hold a tilt: over seconds of video its mean surface is level, while each
/// frame's own plane may be a real long wave. Shape from shading, though, turns any bias of the
/// mean intensity (the `1/√(1 + p² + q²)` darkening of a rough surface that a linear model
/// misses, the smoothness term's shrinking of the slopes, a given albedo a little off) into a
/// frame-wide ramp along the light's tilt that stays the same in every frame. Its plane is that
/// of the time-mean heights, which is the mean of the frames' planes (the fit is linear), so
/// only two numbers per frame are kept. Measured with `cargo run -p sfs --release --example
/// static_tilt` (three travelling waves of 0.13–0.35 m across a 1 m, 176×144 frame, 12 frames
/// at 25 fps, Lambertian, light and albedo given): the time-mean plane carries 0.10σ (light
/// slant 45°) to 0.36σ (slant 20°) of the waves against the truth's 0.002σ, the boundary rows
/// do not cause it (0.100σ fitted inside a 10 px border), and the full Gauss–Newton model makes
/// it larger (0.75σ); removing its static part ([`TimeMeanPlane::level`]) takes the error from
/// 0.276 to 0.265σ and from 0.518 to 0.375σ, where removing each frame's own plane gives 0.260
/// and 0.379σ.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TimeMeanPlane {
    sum: [f64; 2],
    /// Σ |slopes|², for the spread of the frames' planes about their mean.
    sum_squares: f64,
    frames: usize,
    size: Option<(usize, usize)>,
}

impl TimeMeanPlane {
    /// Add a frame's heights to the mean. Heights of another grid size than the first are
    /// refused.
    pub fn add(&mut self, heights: &HeightField) -> Result<(), SfsError> {
        let (width, height) = (heights.cols, heights.rows);
        let (cols, rows) = *self.size.get_or_insert((width, height));
        if (cols, rows) != (width, height) {
            return Err(SfsError::FrameSize {
                width,
                height,
                cols,
                rows,
            });
        }
        let [a, b] = heights.plane_slopes();
        if a.is_finite() && b.is_finite() {
            self.sum[0] += a;
            self.sum[1] += b;
            self.sum_squares += a * a + b * b;
            self.frames += 1;
        }
        Ok(())
    }

    /// Frames added.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The time-mean plane's slopes (height per pixel along columns and rows), zero before any
    /// frame.
    pub fn slopes(&self) -> [f64; 2] {
        if self.frames == 0 {
            return [0.0; 2];
        }
        let n = self.frames as f64;
        [self.sum[0] / n, self.sum[1] / n]
    }

    /// The static part of the time-mean plane: the mean shrunk by `max(0, 1 − s² / |m|²)`,
    /// with `s²` the spread of the frames' planes about their mean `m`. A tilt that stays the
    /// same in every frame (the solver's) has a small spread and is removed whole; the mean
    /// of passing long waves' planes, which vary from frame to frame, is shrunk. That is not
    /// enough on a clip shorter than the waves' periods (measured with `cargo xtask validate
    /// --quick --remove-static-tilt`: 16 frames, 0.64 s, of the analytic scene, whose 0.32 m
    /// wave takes 2 s: SfS error 0.211 → 0.291σ, 0.383σ with the plain mean).
    pub fn static_slopes(&self) -> [f64; 2] {
        let m = self.slopes();
        let mean_squared = m[0] * m[0] + m[1] * m[1];
        if self.frames < 2 || mean_squared == 0.0 {
            return [0.0; 2];
        }
        let spread = (self.sum_squares / self.frames as f64 - mean_squared).max(0.0);
        let keep = (1.0 - spread / mean_squared).max(0.0);
        [keep * m[0], keep * m[1]]
    }

    /// Remove the static part of the time-mean plane ([`Self::static_slopes`]) from
    /// `heights` (their mean is kept).
    pub fn level(&self, heights: &mut HeightField) {
        heights.subtract_plane(self.static_slopes());
    }

    /// The plane of the SfS heights of `sample`'s frames (spread over the whole video,
    /// [`SpreadSample::for_static_tilt`]), each preprocessed by `preprocessor` and solved by
    /// `solver` (in parallel); heights that are not water's at `depth` are refused.
    pub fn of_sample(
        sample: &SpreadSample,
        preprocessor: &SequencePreprocessor,
        solver: &SfsSolver,
        depth: f32,
    ) -> Result<Self, SfsError> {
        let mut plane = Self::default();
        for solution in solve_sample(sample, preprocessor, solver)? {
            solution.height.check_plausible(depth)?;
            plane.add(&solution.height)?;
        }
        Ok(plane)
    }
}

/// The sample's frames preprocessed and solved, eight at a time as the pipeline's windows
/// solve them (a solve's workspace is large).
fn solve_sample(
    sample: &SpreadSample,
    preprocessor: &SequencePreprocessor,
    solver: &SfsSolver,
) -> Result<Vec<crate::SfsSolution>, SfsError> {
    let frames = sample.preprocessed(preprocessor);
    let mut out = Vec::with_capacity(frames.len());
    for chunk in frames.chunks(8) {
        out.extend(solver.solve_batch(chunk, true)?);
    }
    Ok(out)
}

/// The static offset of a video's data term with a given albedo: the mean over the sample's
/// (preprocessed) frames of the offsets `solver` fits per frame (its params: the albedo given,
/// [`SfsParams::offset`](crate::SfsParams::offset) `None`). Give it as `offset` for the whole
/// video: a mismatched albedo (an ambient term, a sheen) is the same in every frame and is
/// absorbed, while a real tilt of the surface, which changes from frame to frame (a sloshing
/// tank's first mode), stays in the data.
///
/// Measured (`target/release/xtask validate --only analytic,camera,degraded,sea,sloshing
/// --no-baselines --give-albedo`, SfS e/σ, no offset / per frame / static): sloshing tank
/// 0.436 / 0.913 / 0.497; camera-like with its true albedo 3.673 / 0.147 / 0.156 (calibrated
/// 0.227); linear random sea 1.230 / 0.461 / 0.471 (ARCHITECTURE.md, "A given albedo with a
/// fitted offset").
///
/// Errors: a solver without a given albedo or with a fixed offset, a failing solve.
pub fn static_offset(
    sample: &SpreadSample,
    preprocessor: &SequencePreprocessor,
    solver: &SfsSolver,
) -> Result<f32, SfsError> {
    let p = solver.params();
    if p.albedo.is_none() || p.offset.is_some() {
        return Err(SfsError::InvalidParams(
            "the static offset needs a solver with the albedo given and the offset fitted per \
             frame"
                .into(),
        ));
    }
    let solutions = solve_sample(sample, preprocessor, solver)?;
    let sum: f64 = solutions.iter().map(|s| f64::from(s.offset)).sum();
    Ok((sum / solutions.len().max(1) as f64) as f32)
}

/// Frames spread evenly over a stream of unknown length, at most `capacity` of them: every
/// `step`-th frame is kept, and the step doubles (dropping every other kept frame) whenever
/// more than `capacity` are held. For a sequence pass that needs a sample of the whole video
/// while the first pass reads it once ([`TimeMeanPlane`] of the SfS heights).
#[derive(Debug, Clone)]
pub struct SpreadSample {
    capacity: usize,
    step: usize,
    seen: usize,
    kept: Vec<(usize, Frame)>,
}

impl SpreadSample {
    /// The sample of [`TimeMeanPlane::of_sample`] for a video of frames like `first`: up to
    /// 32 frames, and at most 128 MiB of them (8 frames of 2160p).
    pub fn for_static_tilt(first: &Frame) -> Self {
        let bytes = (first.data.len() * std::mem::size_of::<f32>()).max(1);
        Self::new(32.min((128 << 20) / bytes))
    }

    /// Keep at most `capacity` frames (at least 2).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(2),
            step: 1,
            seen: 0,
            kept: Vec::new(),
        }
    }

    /// Offer the stream's next frame.
    pub fn offer(&mut self, frame: &Frame) {
        if self.seen.is_multiple_of(self.step) {
            self.kept.push((self.seen, frame.clone()));
            if self.kept.len() > self.capacity {
                self.step *= 2;
                let step = self.step;
                self.kept.retain(|(k, _)| k.is_multiple_of(step));
            }
        }
        self.seen += 1;
    }

    /// The kept frames through `preprocessor`, in order (what the sequence passes solve).
    pub fn preprocessed(&self, preprocessor: &SequencePreprocessor) -> Vec<Frame> {
        self.frames()
            .par_iter()
            .map(|(_, f)| preprocessor.apply(f))
            .collect()
    }

    /// The kept frames with their indices in the stream, in order.
    pub fn frames(&self) -> &[(usize, Frame)] {
        &self.kept
    }
}

/// The pixel-wise running mean of equally sized frames (one pass, `f64` sums).
#[derive(Debug, Clone, Default)]
pub struct MeanFrame {
    width: usize,
    height: usize,
    sum: Vec<f64>,
    count: usize,
}

impl MeanFrame {
    /// Add a frame. Frames of another size than the first are ignored and reported by the
    /// `false` return (the caller refuses mixed sizes before this matters).
    pub fn add(&mut self, frame: &Frame) -> bool {
        if self.count == 0 {
            self.width = frame.width;
            self.height = frame.height;
            self.sum = vec![0.0; frame.data.len()];
        } else if (frame.width, frame.height) != (self.width, self.height)
            || frame.data.len() != self.sum.len()
        {
            return false;
        }
        for (s, &v) in self.sum.iter_mut().zip(&frame.data) {
            *s += f64::from(v);
        }
        self.count += 1;
        true
    }

    /// Frames added so far.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The mean frame (`None` before the first frame).
    pub fn mean(&self) -> Option<Frame> {
        if self.count == 0 {
            return None;
        }
        let n = self.count as f64;
        Some(Frame {
            width: self.width,
            height: self.height,
            data: self.sum.iter().map(|&s| (s / n) as f32).collect(),
        })
    }
}

/// The preprocessing of one video: the illumination fitted on its mean frame (when the
/// correction is on and the mean frame's illumination varies by more than
/// [`PreprocessParams::illumination_threshold`]) and the per-frame low-pass.
#[derive(Debug, Clone)]
pub struct SequencePreprocessor {
    /// The fitted smooth illumination every frame is divided by (`None`: left alone).
    pub illumination: Option<Frame>,
    /// Relative range of the mean frame's smooth illumination
    /// ([`illumination_variation`]).
    pub variation: f32,
    lowpass_only: PreprocessParams,
}

impl SequencePreprocessor {
    /// Fit on the mean frame of a video. Only [`IlluminationCorrection::None`] and the
    /// polynomial division are sequence-level corrections; any other mode is treated as
    /// [`IlluminationCorrection::Polynomial`] here.
    pub fn fit(mean: &Frame, params: &PreprocessParams) -> Self {
        let variation = illumination_variation(mean);
        let illumination = if params.illumination != IlluminationCorrection::None
            && variation > params.illumination_threshold
        {
            polynomial_illumination(mean, params.polynomial_degree)
        } else {
            None
        };
        Self {
            illumination,
            variation,
            lowpass_only: PreprocessParams {
                illumination: IlluminationCorrection::None,
                ..params.clone()
            },
        }
    }

    /// Fit on frames held in memory (their mean).
    pub fn from_frames(frames: &[Frame], params: &PreprocessParams) -> Option<Self> {
        let mut mean = MeanFrame::default();
        for f in frames {
            mean.add(f);
        }
        Some(Self::fit(&mean.mean()?, params))
    }

    /// Preprocess one frame of the sequence: divide by the fitted illumination, then low-pass.
    pub fn apply(&self, frame: &Frame) -> Frame {
        match &self.illumination {
            Some(l) => preprocess(&divide_illumination(frame, l), &self.lowpass_only),
            None => preprocess(frame, &self.lowpass_only),
        }
    }
}

/// The frames a light estimate of an `n`-frame video pools: up to 32 spread over the video
/// (every `light_sample_step(n)`-th frame from the first).
pub fn light_sample_step(n: usize) -> usize {
    n.div_ceil(32).max(1)
}

/// The light direction and albedo of a video from its preprocessed frames: the pooled
/// estimate of [`estimate_light_frames`] over the frames [`light_sample_step`] picks.
pub fn estimate_light_sequence(frames: &[Frame]) -> Result<LightEstimate, SfsError> {
    let mut sample = LightSample::new(frames.len());
    for frame in frames {
        sample.offer(frame, None);
    }
    sample.estimate()
}

/// [`estimate_light_sequence`] streamed: the frames of an `n`-frame video are offered in order
/// and only those [`light_sample_step`] picks are kept (preprocessed), so a long video is
/// never held in memory. `fluidrec reconstruct`'s light pass.
///
/// ```
/// use sfs::{Frame, LightSample};
/// let mut sample = LightSample::new(100);
/// for k in 0..100 {
///     sample.offer(&Frame::filled(8, 8, 0.5 + 0.001 * k as f32), None);
/// }
/// assert_eq!(sample.len(), 25); // every 4th frame of 100
/// ```
#[derive(Debug, Clone)]
pub struct LightSample {
    step: usize,
    offered: usize,
    frames: Vec<Frame>,
}

impl LightSample {
    /// A sample of an `n`-frame video.
    pub fn new(n: usize) -> Self {
        Self {
            step: light_sample_step(n),
            offered: 0,
            frames: Vec::new(),
        }
    }

    /// Offer the video's next frame, raw; `preprocessor` (when given) is applied to the frames
    /// kept. Returns whether it was kept.
    pub fn offer(&mut self, frame: &Frame, preprocessor: Option<&SequencePreprocessor>) -> bool {
        let keep = self.offered.is_multiple_of(self.step);
        self.offered += 1;
        if keep {
            self.frames.push(match preprocessor {
                Some(p) => p.apply(frame),
                None => frame.clone(),
            });
        }
        keep
    }

    /// Frames kept so far.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when no frame has been kept.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The pooled estimate over the kept frames ([`estimate_light_frames`]).
    pub fn estimate(&self) -> Result<LightEstimate, SfsError> {
        estimate_light_frames(&self.frames)
    }

    /// The kept frames (preprocessed when offered with a preprocessor).
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The pooled estimate at a known slant ([`estimate_light_frames_at_slant`]).
    pub fn estimate_at_slant(&self, slant_deg: f32) -> Result<LightEstimate, SfsError> {
        estimate_light_frames_at_slant(&self.frames, slant_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A static tilt under travelling waves is found and removed; the waves, whose own
        /// planes average out over whole periods, stay, and so does the mean.
        #[test]
        fn the_time_mean_plane_is_the_static_tilt(
            a in -0.01f64..0.01, b in -0.01f64..0.01, k in 0.2f64..0.8, phase in 0.0f64..6.3,
        ) {
            let (cols, rows, frames) = (24, 16, 8);
            let field = |t: usize, tilt: bool| {
                HeightField::from_fn(cols, rows, 1.0, |x, y| {
                    let (c, r) = (x as f64 - 0.5, rows as f64 - 0.5 - y as f64);
                    let wave = 0.05 * (k * c + phase + std::f64::consts::TAU * t as f64
                        / frames as f64).sin();
                    let plane = if tilt {
                        a * (c - 11.5) + b * (r - 7.5)
                    } else {
                        0.0
                    };
                    (1.0 + wave + plane) as f32
                })
            };
            let mut mean = TimeMeanPlane::default();
            for t in 0..frames {
                mean.add(&field(t, true)).unwrap();
            }
            prop_assert_eq!(mean.frames(), frames);
            let [sa, sb] = mean.slopes();
            prop_assert!((sa - a).abs() < 1e-5 && (sb - b).abs() < 1e-5, "{sa} {sb}");
            // The waves' planes vary from frame to frame, so only a share of a small tilt
            // counts as static, never more than the mean.
            let [ka, kb] = mean.static_slopes();
            prop_assert!(ka.abs() <= sa.abs() + 1e-12 && kb.abs() <= sb.abs() + 1e-12);
            prop_assert!(ka * sa >= 0.0 && kb * sb >= 0.0);
        }
    }

    #[test]
    fn a_tilt_in_every_frame_is_removed_and_a_passing_long_wave_kept() {
        let (cols, rows) = (24, 16);
        let field = |f: &dyn Fn(f32, f32) -> f32| HeightField::from_fn(cols, rows, 1.0, f);
        // The same tilt in every frame, with a short ripple: removed whole.
        let mut tilted = TimeMeanPlane::default();
        let frames: Vec<HeightField> = (0..8)
            .map(|t| field(&|x, y| 1.0 + 0.01 * x - 0.02 * y + 0.001 * (3.0 * x + t as f32).sin()))
            .collect();
        frames.iter().for_each(|h| tilted.add(h).unwrap());
        let mut h = frames[3].clone();
        tilted.level(&mut h);
        let [a, b] = h.plane_slopes();
        assert!(a.abs() < 2e-4 && b.abs() < 2e-4, "{a} {b}");
        // A frame-scale wave passing over half its period: its planes sweep, so only part of
        // their mean counts as static (53 %; over a quarter period 65 %: a clip shorter than
        // its long waves' periods cannot tell them from a tilt, which is why the pipeline
        // leaves the removal off by default).
        let mut passing = TimeMeanPlane::default();
        for t in 0..8 {
            let phase = 0.45 * t as f32;
            passing
                .add(&field(&|x, _| 1.0 + 0.05 * (0.13 * x + phase).sin()))
                .unwrap();
        }
        let (m, k) = (passing.slopes(), passing.static_slopes());
        assert!(m[0].abs() > 1e-3, "{m:?}");
        assert!(k[0].abs() < 0.6 * m[0].abs(), "{k:?} of {m:?}");
    }

    #[test]
    fn a_spread_sample_covers_the_whole_stream_evenly() {
        for n in [1usize, 5, 31, 32, 33, 100, 1000] {
            let mut sample = SpreadSample::new(16);
            for k in 0..n {
                sample.offer(&Frame::filled(2, 2, k as f32));
            }
            let kept = sample.frames();
            assert!(kept.len() <= 16 && !kept.is_empty(), "{n}: {}", kept.len());
            // Evenly spaced from the first frame, reaching the last half of the stream.
            let step = if kept.len() > 1 { kept[1].0 } else { 1 };
            assert!(
                kept.iter()
                    .enumerate()
                    .all(|(i, (k, f))| *k == i * step && f.data[0] == *k as f32)
            );
            assert!(kept.len() >= 8.min(n), "{n}: {}", kept.len());
            assert!(2 * (kept.last().unwrap().0 + step) >= n, "{n}");
        }
    }

    #[test]
    fn the_time_mean_plane_refuses_another_size_and_starts_level() {
        let mut mean = TimeMeanPlane::default();
        assert_eq!(mean.slopes(), [0.0, 0.0]);
        mean.add(&HeightField::from_fn(4, 3, 1.0, |x, _| x))
            .unwrap();
        assert!(
            mean.add(&HeightField::from_fn(3, 4, 1.0, |x, _| x))
                .is_err()
        );
        assert_eq!(mean.frames(), 1);
        assert!((mean.slopes()[0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn the_mean_of_two_frames_and_mixed_sizes() {
        let mut m = MeanFrame::default();
        assert!(m.mean().is_none());
        assert!(m.add(&Frame::filled(3, 2, 1.0)));
        assert!(m.add(&Frame::filled(3, 2, 3.0)));
        assert!(!m.add(&Frame::filled(2, 3, 3.0)));
        let mean = m.mean().unwrap();
        assert_eq!(m.count(), 2);
        assert!(mean.data.iter().all(|&v| v == 2.0));
    }

    #[test]
    fn fixed_lighting_is_divided_out_and_even_frames_are_left_alone() {
        let (w, h) = (48, 40);
        let ramp = |x: usize| 0.6 + 0.8 * x as f32 / w as f32;
        let lit: Vec<Frame> = (0..4)
            .map(|k| {
                let mut f = Frame::filled(w, h, 0.0);
                for r in 0..h {
                    for c in 0..w {
                        let wave = 0.5 + 0.05 * ((c + 3 * k) as f32 * 0.7).sin();
                        f.data[r * w + c] = wave * ramp(c);
                    }
                }
                f
            })
            .collect();
        let params = PreprocessParams::default();
        let pre = SequencePreprocessor::from_frames(&lit, &params).unwrap();
        assert!(pre.variation > params.illumination_threshold);
        assert!(pre.illumination.is_some());
        let out = pre.apply(&lit[0]);
        // The ramp is gone: left and right thirds have the same mean.
        let third = |range: std::ops::Range<usize>| {
            let mut s = 0.0;
            let mut n = 0;
            for r in 0..h {
                for c in range.clone() {
                    s += out.data[r * w + c];
                    n += 1;
                }
            }
            s / n as f32
        };
        let (left, right) = (third(0..w / 3), third(2 * w / 3..w));
        assert!((left - right).abs() < 0.05 * left, "{left} vs {right}");

        let even = vec![Frame::filled(w, h, 0.5); 3];
        let pre = SequencePreprocessor::from_frames(&even, &params).unwrap();
        assert!(pre.illumination.is_none());
    }

    #[test]
    fn light_samples_are_at_most_32() {
        for n in [1, 5, 32, 33, 250, 3000] {
            let step = light_sample_step(n);
            assert!((0..n).step_by(step).count() <= 32, "{n}");
        }
    }
}
