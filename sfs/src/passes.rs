//! Shape from shading over a whole video, in the passes the caller drives: the frames are
//! read as often as the rules need (each pass is a loop of `offer` calls), never held.
//!
//! 1. [`FirstPass`]: the mean frame (for the uneven illumination) and, when a rule needs one,
//!    a sample of frames spread over the video ([`SpreadSample`]).
//! 2. [`LightPass`]: the light pooled over up to 32 frames when it is not given
//!    ([`LightPass::needs_frames`]); nothing to read when it is.
//! 3. [`SequenceShading`]: the decisions made once for the video: the light, the specular
//!    lobe (`SpecularMode`: with the sun given, glossy frames are solved under the lobe's
//!    effective light), a given albedo's static offset ([`static_offset`]), the static tilt
//!    ([`TimeMeanPlane`]), and the factorised solver; then each frame's heights.
//!
//! This is what `fluidrec reconstruct` does before its per-frame stages.
//!
//! ```
//! use sfs::passes::{FirstPass, SequenceParams};
//! use sfs::synthetic::SyntheticVideo;
//!
//! let video = SyntheticVideo { cols: 48, rows: 36, frames: 4, ..SyntheticVideo::default() };
//! let frames: Vec<sfs::Frame> = (0..video.frames).map(|k| video.frame(k)).collect();
//! let params = SequenceParams { light: Some(video.light), ..SequenceParams::default() };
//! let mut first = FirstPass::new(params);
//! for f in &frames {
//!     first.offer(f)?;
//! }
//! let mut light = first.finish()?;
//! if light.needs_frames() {
//!     frames.iter().for_each(|f| light.offer(f)); // a second pass, only when estimating
//! }
//! let shading = light.finish()?;
//! let heights = shading.heights(&frames[0])?.height;
//! assert_eq!((heights.cols, heights.rows), (48, 36));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::geometry::Rectification;
use crate::glossy::{GlossyEstimate, WATER_F0, estimate_glossy, infer_glossy_sun};
use crate::sequence::{
    LightSample, MeanFrame, SequencePreprocessor, SpreadSample, TimeMeanPlane, static_offset,
};
use crate::{Frame, HeightField, Light, LightEstimate, PreprocessParams, SfsError, SfsParams};
use crate::{SfsSolution, SfsSolver};

/// Sun elevations from this one (degrees) are overhead: the light is then known without its
/// azimuth ([`SequenceParams::sun_elevation`]).
const OVERHEAD_ELEVATION: f32 = 89.5;

/// Whether shape from shading reads a specular lobe from the frames (with the sun given).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpecularMode {
    /// Only when the frames show a lobe beyond doubt ([`GlossyEstimate::lobe_evident`]).
    #[default]
    Auto,
    /// Always the lobe's estimate.
    On,
    /// A Lambertian body only (the paper's model).
    Off,
}

/// The GGX roughness assumed for the lobe when none is given (measured: assuming it on
/// frames of roughness 0.7 was as good as knowing it).
pub const DEFAULT_ROUGHNESS: f32 = 0.45;

/// What shape from shading over a video needs besides the frames. The default is
/// `fluidrec reconstruct`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceParams {
    /// Preprocessing of every frame (the illumination is fitted on the mean frame).
    pub preprocess: PreprocessParams,
    /// The per-frame solve; its `light` is replaced by the video's (given or estimated, or
    /// the lobe's effective light), its `offset` by the static one of a given albedo.
    pub sfs: SfsParams,
    /// The light, when known; estimated from the frames when `None`.
    pub light: Option<Light>,
    /// With `light` `None`: the sun's elevation above the horizon in degrees, when only it is
    /// known (e.g. from the time and place of filming). The light's azimuth is then
    /// estimated from the frames at the slant `90° − elevation`
    /// ([`crate::estimate_light_frames_at_slant`]), and the estimate is the sun's, so the
    /// specular lobe is read as with the light given; a sun within half a degree of overhead
    /// is a light given in full. Default `None`.
    pub sun_elevation: Option<f32>,
    /// The specular lobe (only with the sun known: `light` or `sun_elevation`).
    pub specular: SpecularMode,
    /// The lobe's GGX roughness.
    pub roughness: f32,
    /// Remove the plane of the time-mean heights that stays in every frame.
    pub remove_static_tilt: bool,
    /// The pixels the camera sees (`None`: all), for frames rectified from an oblique view.
    pub mask: Option<Vec<bool>>,
}

impl Default for SequenceParams {
    fn default() -> Self {
        Self {
            preprocess: PreprocessParams::default(),
            sfs: SfsParams::default(),
            light: None,
            sun_elevation: None,
            specular: SpecularMode::Auto,
            roughness: DEFAULT_ROUGHNESS,
            remove_static_tilt: false,
            mask: None,
        }
    }
}

impl SequenceParams {
    /// Whether the lobe is estimated: the sun known (given, or its elevation given) and
    /// `specular` not off.
    pub fn wants_specular(&self) -> bool {
        self.specular != SpecularMode::Off && (self.light.is_some() || self.sun_slant().is_some())
    }

    /// The sun's slant from [`Self::sun_elevation`], when the light is not given and the sun
    /// is not overhead ([`Self::given_light`]).
    fn sun_slant(&self) -> Option<f32> {
        self.sun_elevation
            .filter(|&e| self.light.is_none() && e < OVERHEAD_ELEVATION)
            .map(|e| 90.0 - e)
    }

    /// The light known in full: [`Self::light`], or a sun within half a degree of overhead
    /// from [`Self::sun_elevation`] (its azimuth then does not matter). Errors for an
    /// elevation out of range ([`Light::from_sun`]).
    fn given_light(&self) -> Result<Option<Light>, SfsError> {
        match (self.light, self.sun_elevation) {
            (Some(l), _) => Ok(Some(l)),
            (None, Some(e)) => {
                let overhead = Light::from_sun(0.0, e)?;
                Ok((e >= OVERHEAD_ELEVATION).then_some(overhead))
            }
            (None, None) => Ok(None),
        }
    }

    /// Whether the first pass keeps a spread sample of frames: for the static tilt, the
    /// lobe's estimate and a given albedo's offset.
    fn wants_sample(&self) -> bool {
        self.remove_static_tilt || self.wants_specular() || self.sfs.albedo.is_some()
    }
}

/// Why the passes over a video failed.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// A frame of another size than the first.
    #[error(
        "frame {index} is {width}×{height} but the first frame is {first_width}×{first_height}"
    )]
    MixedSizes {
        /// The frame's index in the pass.
        index: usize,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The first frame's width.
        first_width: usize,
        /// The first frame's height.
        first_height: usize,
    },
    /// The first pass saw no frame.
    #[error("no frames")]
    NoFrames,
    /// The light could not be estimated from the frames.
    #[error("cannot estimate the light from the frames: {0}")]
    Light(#[source] SfsError),
    /// [`SequenceParams::sun_elevation`] is not an elevation of a sun above the horizon.
    #[error("the sun's elevation: {0}")]
    SunElevation(#[source] SfsError),
    /// `SpecularMode::On` and the lobe could not be read.
    #[error("the specular lobe's estimate: {0}")]
    Specular(#[source] SfsError),
    /// A given albedo's static offset could not be fitted.
    #[error("the given albedo's offset: {0}")]
    Offset(#[source] SfsError),
    /// The static tilt's sample could not be solved.
    #[error("the static tilt's sample of frames: {0}")]
    StaticTilt(#[source] SfsError),
    /// The solver could not be built.
    #[error("shape from shading: {0}")]
    Solver(#[source] SfsError),
}

/// The first pass over a video: every frame, once.
#[derive(Debug)]
pub struct FirstPass {
    params: SequenceParams,
    mean: MeanFrame,
    sample: Option<SpreadSample>,
}

impl FirstPass {
    /// A first pass for `params`.
    pub fn new(params: SequenceParams) -> Self {
        Self {
            params,
            mean: MeanFrame::default(),
            sample: None,
        }
    }

    /// Take the next frame; a frame of another size than the first is refused.
    pub fn offer(&mut self, frame: &Frame) -> Result<(), SequenceError> {
        if self.params.wants_sample() {
            self.sample
                .get_or_insert_with(|| SpreadSample::for_static_tilt(frame))
                .offer(frame);
        }
        if !self.mean.add(frame) {
            let (first_width, first_height) = self
                .mean
                .mean()
                .map_or((0, 0), |first| (first.width, first.height));
            return Err(SequenceError::MixedSizes {
                index: self.mean.count(),
                width: frame.width,
                height: frame.height,
                first_width,
                first_height,
            });
        }
        Ok(())
    }

    /// Frames taken so far.
    pub fn frames(&self) -> usize {
        self.mean.count()
    }

    /// The mean frame so far (`None` before the first frame).
    pub fn mean(&self) -> Option<Frame> {
        self.mean.mean()
    }

    /// The illumination fitted on the mean frame; the light pass next.
    pub fn finish(self) -> Result<LightPass, SequenceError> {
        let mean = self.mean.mean().ok_or(SequenceError::NoFrames)?;
        let preprocessor = SequencePreprocessor::fit(&mean, &self.params.preprocess);
        let frames = self.mean.count();
        Ok(LightPass {
            light: match self
                .params
                .given_light()
                .map_err(SequenceError::SunElevation)?
            {
                Some(l) => LightSource::Given(l),
                None => LightSource::Pooled(LightSample::new(frames)),
            },
            params: self.params,
            preprocessor,
            sample: self.sample,
            size: (mean.width, mean.height),
            frames,
        })
    }
}

/// The light of a [`LightPass`]: given, or pooled over its frames.
#[derive(Debug)]
enum LightSource {
    Given(Light),
    Pooled(LightSample),
}

/// After the first pass: the light, given or pooled over a second pass.
#[derive(Debug)]
pub struct LightPass {
    params: SequenceParams,
    preprocessor: SequencePreprocessor,
    sample: Option<SpreadSample>,
    light: LightSource,
    size: (usize, usize),
    frames: usize,
}

impl LightPass {
    /// The illumination correction every frame gets.
    pub fn preprocessor(&self) -> &SequencePreprocessor {
        &self.preprocessor
    }

    /// Frames of the first pass.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The frames' size `(cols, rows)`.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Whether the light is estimated: then every frame is offered again.
    pub fn needs_frames(&self) -> bool {
        matches!(self.light, LightSource::Pooled(_))
    }

    /// Take the next frame of the second pass (ignored when the light is given).
    pub fn offer(&mut self, frame: &Frame) {
        if let LightSource::Pooled(sample) = &mut self.light {
            sample.offer(frame, Some(&self.preprocessor));
        }
    }

    /// The video's decisions and its solver.
    pub fn finish(self) -> Result<SequenceShading, SequenceError> {
        let Self {
            params,
            preprocessor,
            sample,
            light,
            size: (cols, rows),
            frames,
        } = self;
        let (mut light, mut estimate, pooled) = match light {
            LightSource::Given(l) => (l, None, None),
            LightSource::Pooled(s) => {
                let e = match params.sun_slant() {
                    Some(slant) => s.estimate_at_slant(slant),
                    None => s.estimate(),
                }
                .map_err(SequenceError::Light)?;
                (e.light, Some(e), Some(s))
            }
        };
        let specular = match sample.as_ref().filter(|_| params.wants_specular()) {
            None => None,
            Some(sample) => {
                let frames = sample.preprocessed(&preprocessor);
                match estimate_glossy(
                    &frames,
                    light,
                    params.roughness,
                    WATER_F0,
                    params.sfs.ambient,
                ) {
                    Ok(estimate) => Some(SpecularChoice {
                        applied: match params.specular {
                            SpecularMode::On => true,
                            SpecularMode::Auto => estimate.lobe_evident(),
                            SpecularMode::Off => false,
                        },
                        estimate,
                        sun_inferred: false,
                    }),
                    // Frames the estimator cannot read (no contrast, too dark) are the
                    // solver's to refuse: the lobe is then not applied.
                    Err(_) if params.specular == SpecularMode::Auto => None,
                    Err(e) => return Err(SequenceError::Specular(e)),
                }
            }
        };
        // Nothing known of the sun and an estimate no Lambertian slant explains: glitter may
        // be why. Its lobe then gives the sun's slant as well ([`infer_glossy_sun`]).
        let specular = match (specular, pooled, &estimate) {
            (None, Some(pooled), Some(free))
                if params.specular != SpecularMode::Off
                    && params.sun_slant().is_none()
                    && free.is_uncertain() =>
            {
                infer_sun(&pooled, free, &params)
                    .map_err(SequenceError::Light)?
                    .map(|(at_slant, lobe)| {
                        light = at_slant.light;
                        estimate = Some(at_slant);
                        SpecularChoice {
                            estimate: lobe,
                            applied: true,
                            sun_inferred: true,
                        }
                    })
            }
            (specular, _, _) => specular,
        };
        let mut sfs = params.sfs.clone();
        sfs.light = light;
        if let Some(SpecularChoice {
            estimate,
            applied: true,
            ..
        }) = &specular
        {
            // The lobe's effective light; a given albedo describes the body, not the
            // effective shading, and is calibrated instead.
            sfs.light = estimate.effective.light;
            sfs.albedo = None;
        }
        let make_solver = |p: &SfsParams| match &params.mask {
            None => SfsSolver::new(cols, rows, p),
            Some(valid) => SfsSolver::with_mask(cols, rows, p, valid),
        };
        if sfs.albedo.is_some()
            && let Some(sample) = &sample
        {
            // A given albedo's offset is the video's static one (a mismatched albedo is the
            // same in every frame; a tilt of the water is not).
            let per_frame = make_solver(&sfs).map_err(SequenceError::Solver)?;
            sfs.offset = Some(
                static_offset(sample, &preprocessor, &per_frame).map_err(SequenceError::Offset)?,
            );
        }
        let solver = make_solver(&sfs).map_err(SequenceError::Solver)?;
        let static_tilt = match sample.filter(|_| params.remove_static_tilt) {
            // Water holds no tilt over seconds: a plane that stays in every frame is the
            // solver's.
            Some(sample) => Some(
                TimeMeanPlane::of_sample(&sample, &preprocessor, &solver, sfs.depth)
                    .map_err(SequenceError::StaticTilt)?,
            ),
            None => None,
        };
        Ok(SequenceShading {
            preprocessor,
            solver,
            light,
            estimate,
            specular,
            static_tilt,
            frames,
        })
    }
}

/// The sun of glossy frames whose light was estimated and doubtful (`free`): the sun's slant
/// from the glitter ([`infer_glossy_sun`] at `free`'s tilt), then the tilt and its sign
/// estimated again at that slant, and the lobe read under that sun. `None` when the frames
/// show no lobe.
fn infer_sun(
    pooled: &LightSample,
    free: &LightEstimate,
    params: &SequenceParams,
) -> Result<Option<(LightEstimate, GlossyEstimate)>, SfsError> {
    let (roughness, ambient) = (params.roughness, params.sfs.ambient);
    let frames = pooled.frames();
    let Some(lobe) = infer_glossy_sun(frames, free.light.tilt_deg, roughness, WATER_F0, ambient)
    else {
        return Ok(None);
    };
    let at_slant = pooled.estimate_at_slant(lobe.model.light.slant_deg)?;
    let lobe = estimate_glossy(frames, at_slant.light, roughness, WATER_F0, ambient)?;
    Ok(Some((at_slant, lobe)))
}

/// The specular lobe read from the frames, and whether the solve takes its effective light.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecularChoice {
    /// What the frames showed.
    pub estimate: GlossyEstimate,
    /// Whether the sun's slant was inferred from the glitter (the light estimated, nothing
    /// given of the sun, and the estimate doubtful): the least steep effective light that
    /// matches the frames' skewness ([`infer_glossy_sun`]), a reading to confirm with the sun's
    /// elevation.
    pub sun_inferred: bool,
    /// Whether shape from shading solves under the lobe's effective light.
    pub applied: bool,
}

/// Shape from shading for every frame of a video, with the decisions made once for it.
#[derive(Debug)]
pub struct SequenceShading {
    /// The illumination correction every frame gets.
    pub preprocessor: SequencePreprocessor,
    /// The factorised solver, under the light it solves with ([`Self::solve_light`]) and the
    /// static offset of a given albedo.
    pub solver: SfsSolver,
    /// The sun: given, or estimated.
    pub light: Light,
    /// The estimate, when the light was not given.
    pub estimate: Option<LightEstimate>,
    /// The specular lobe's estimate, when one was made.
    pub specular: Option<SpecularChoice>,
    /// The static plane removed from every frame's heights (`remove_static_tilt`).
    pub static_tilt: Option<TimeMeanPlane>,
    /// Frames of the first pass.
    pub frames: usize,
}

impl SequenceShading {
    /// All passes over a video: `frames` opens a new pass over its frames each time it is
    /// called (once, or twice when the light is estimated).
    pub fn from_frames<I, E>(
        params: SequenceParams,
        mut frames: impl FnMut() -> Result<I, E>,
    ) -> Result<Self, Box<dyn std::error::Error + Send + Sync>>
    where
        I: Iterator<Item = Result<Frame, E>>,
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        let mut first = FirstPass::new(params);
        for frame in frames().map_err(Into::into)? {
            first.offer(&frame.map_err(Into::into)?)?;
        }
        let mut light = first.finish()?;
        if light.needs_frames() {
            for frame in frames().map_err(Into::into)? {
                light.offer(&frame.map_err(Into::into)?);
            }
        }
        Ok(light.finish()?)
    }

    /// The light shape from shading solves under: the sun's, or the lobe's effective one.
    pub fn solve_light(&self) -> Light {
        self.solver.params().light
    }

    /// The heights of one frame as read: preprocessed, solved and levelled.
    pub fn heights(&self, frame: &Frame) -> Result<SfsSolution, SfsError> {
        self.heights_of_preprocessed_frame(&self.preprocessor.apply(frame))
    }

    /// The heights of one frame already preprocessed (`self.preprocessor.apply`), levelled.
    pub fn heights_of_preprocessed_frame(&self, frame: &Frame) -> Result<SfsSolution, SfsError> {
        let mut solution = self.solver.solve_detailed(frame)?;
        self.level(&mut solution.height);
        Ok(solution)
    }

    /// The heights of frames already preprocessed (`self.preprocessor.apply`), with the one
    /// factorisation, in parallel over the frames; levelled.
    pub fn heights_of_preprocessed(&self, frames: &[Frame]) -> Result<Vec<SfsSolution>, SfsError> {
        let mut solutions = Vec::with_capacity(frames.len());
        // Batches of 8 bound the workspaces held at once.
        for chunk in frames.chunks(8) {
            solutions.extend(self.solver.solve_batch(chunk, true)?);
        }
        for s in &mut solutions {
            self.level(&mut s.height);
        }
        Ok(solutions)
    }

    /// The heights of one preprocessed frame filmed at an angle, with the camera's parallax
    /// undone ([`Rectification::solve_with_parallax`]), levelled; and the frame as moved.
    pub fn heights_with_parallax(
        &self,
        rect: &Rectification,
        frame: &Frame,
    ) -> Result<(SfsSolution, Frame), SfsError> {
        let (mut solution, moved) =
            rect.solve_with_parallax(&self.solver, frame, self.solver.params().depth)?;
        self.level(&mut solution.height);
        Ok((solution, moved))
    }

    /// Remove the static tilt, if any, from `heights`.
    pub fn level(&self, heights: &mut HeightField) {
        if let Some(plane) = &self.static_tilt {
            plane.level(heights);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_pass(sun_elevation: f32) -> Result<LightPass, SequenceError> {
        let mut pass = FirstPass::new(SequenceParams {
            sun_elevation: Some(sun_elevation),
            ..SequenceParams::default()
        });
        let frame = Frame::from_fn(16, 12, |c, r| 0.4 + 0.01 * ((c * 7 + r * 3) % 5) as f32);
        pass.offer(&frame)?;
        pass.finish()
    }

    #[test]
    fn a_suns_elevation_alone_is_checked_and_an_overhead_sun_is_a_light() {
        // Below the zenith the light is estimated at the sun's slant; within half a degree
        // of it the light is known; an elevation off the sky is refused before any estimate.
        assert!(first_pass(40.0).unwrap().needs_frames());
        assert!(!first_pass(89.8).unwrap().needs_frames());
        for bad in [95.0, 0.5, f32::NAN] {
            assert!(matches!(
                first_pass(bad),
                Err(SequenceError::SunElevation(_))
            ));
        }
    }
}
