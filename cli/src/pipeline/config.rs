//! The parameters of a reconstruction ([`ReconstructConfig`], a `--config` TOML file) and their
//! resolution into the library parameter structs.

use crate::limits::{
    ALBEDO_RANGE, DETAIL_RANGE, FPS_RANGE, MAX_DOWNSCALE, MAX_ITERATIONS_PER_FRAME, MAX_LOWPASS_PX,
    MAX_SETTLE_TIME, MAX_TEXT_FILE, MemoryEstimate, VISCOSITY_FACTOR_RANGE, check_length,
    check_range, check_threads, read_text_capped,
};
use anyhow::{Context, Result, ensure};
use guiding::{RunParams, Scene, target_sites};
use serde::{Deserialize, Serialize};
use sfs::{
    FrameSelection, IlluminationCorrection, Light, PreprocessParams, SfsParams, TransferChoice,
};
use std::path::Path;

/// The guiding model: the library's [`guiding::GuidingModel`] (`multilayer`, or the
/// `nie2019` baseline with its layer offset from `ΔH`).
pub use guiding::GuidingModel as Method;

/// The pressure solver of the guided run (see [`sph_core::PressureSolver`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// Weakly compressible SPH, the paper's (eqs. 8–10); steps limited by the speed of sound.
    Wcsph,
    /// Divergence-free SPH (implicit pressure, Bender & Koschier); steps limited by the flow
    /// speed, so one guiding iteration (0.002 s) takes about one step. The default: equal or
    /// better fidelity than WCSPH on the validation scenes at about a third of the guided
    /// time (ARCHITECTURE.md, "Pressure solver of the guided run").
    #[default]
    Dfsph,
}

impl Solver {
    /// sph-core's solver with its default parameters.
    pub fn pressure_solver(self) -> sph_core::PressureSolver {
        match self {
            Self::Wcsph => sph_core::PressureSolver::Wcsph,
            Self::Dfsph => sph_core::PressureSolver::Dfsph(sph_core::DfsphParams::default()),
        }
    }
}

/// Whether shape from shading allows for the sun's specular lobe (glossy water), when the sun
/// is given: `sfs::estimate_glossy` reads the lobe from the frames' moments and the solver
/// takes its effective Lambertian light ([`sfs::GlossyEstimate::effective`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Specular {
    /// Only when the frames show a lobe beyond doubt ([`sfs::GlossyEstimate::lobe_evident`]).
    #[default]
    Auto,
    /// Always the lobe's estimate.
    On,
    /// A Lambertian body only (the paper's model).
    Off,
}

/// The frame rate when neither `--fps` nor the input (a video file's own rate) gives one.
pub const DEFAULT_FPS: f32 = 25.0;

/// Longest `--overlap` (kept frames guided before a chunk and dropped).
pub const MAX_OVERLAP: usize = 1000;

/// The frames of a run in kept frames (after `stride`) of the video its sequence passes read:
/// the whole selected range for an ordinary run, the whole video for a chunk
/// ([`ReconstructConfig::overlap`]). Indices are those of the single run's output frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChunkRange {
    /// First frame written.
    pub start: usize,
    /// One past the last frame written.
    pub end: usize,
    /// First frame guided: `start − overlap`, at least 0. The frames before `start` warm the
    /// fluid up and are dropped.
    pub guided_from: usize,
    /// One past the last frame read: `end + 1` while the video goes on, so that the last
    /// frame's velocity comes from the flow to its successor, as in the single run.
    pub read_end: usize,
    /// Kept frames the sequence passes read.
    pub sequence_frames: usize,
}

impl ChunkRange {
    /// Frames written.
    pub fn kept(&self) -> usize {
        self.end - self.start
    }

    /// Frames read by the main pass.
    pub fn read(&self) -> usize {
        self.read_end - self.guided_from
    }

    /// The main pass's frames that are written, as indices into that pass.
    pub fn written(&self) -> std::ops::Range<usize> {
        self.start - self.guided_from..self.end - self.guided_from
    }
}

/// Every parameter of a reconstruction. The defaults are the paper's; the user's options
/// ([`super::ReconstructOptions`]: a `--config` TOML file, the command line's flags, each key
/// named as a field here) are laid over them with [`Self::apply`]. Serialised, it is the
/// record of a run (`run.json`'s `parameters.config`), which reads back as options.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReconstructConfig {
    /// Frames per second of the video, before `stride`. Default: a video file's own rate
    /// (`ffprobe`'s `avg_frame_rate`), else [`DEFAULT_FPS`].
    pub fps: Option<f32>,
    /// Domain width of a frame (m). Default 1.0.
    pub width: f32,
    /// Still-water depth (m). Default 0.1.
    pub depth: f32,
    /// Direction towards the light `(lx, ly, lz)`, z up (need not be unit). Estimated from
    /// the frames when absent.
    pub light: Option<[f32; 3]>,
    /// The sun's azimuth in the image (degrees; 0 = from the right, 90 = from the top of the
    /// image), with [`Self::sun_elevation`]: the light given the friendly way, instead of
    /// [`Self::light`].
    pub sun_azimuth: Option<f32>,
    /// The sun's elevation above the horizon (degrees, 1–90), with [`Self::sun_azimuth`]; or
    /// alone, when only it is known (from the time and place of filming): the azimuth is then
    /// estimated from the frames at this elevation, and the specular lobe read as with the
    /// sun given (`sfs::SequenceParams::sun_elevation`).
    pub sun_elevation: Option<f32>,
    /// Surface albedo: the shading's gain, with the video's static offset fitted
    /// (`sfs::static_offset`). Calibrated per frame when absent.
    pub albedo: Option<f32>,
    /// Remove each frame's best-fit plane from its shape-from-shading heights (see
    /// `sfs::SfsParams::level`): for a frame much wider than its waves, when a ramp along the
    /// light's tilt appears. Default false.
    pub level_heights: bool,
    /// Remove the static part of the plane of the time-mean SfS heights
    /// (`sfs::TimeMeanPlane::of_sample` over up to 32 frames spread over the video) from every
    /// frame: water cannot hold a tilt, so a plane that stays in every frame is the solver's.
    /// Default false: on clips shorter than their long waves' periods the time-mean holds
    /// their passing planes (ARCHITECTURE.md, "A level time-mean").
    pub remove_static_tilt: bool,
    /// Glossy water: `auto` (default), `on` or `off` ([`Specular`]); used when the sun is
    /// given (an estimated light already is the frames' effective one).
    pub specular: Specular,
    /// GGX roughness α of the water's specular lobe, for `specular` (0.01–1). Default 0.45
    /// (measured: assuming it on frames of roughness 0.7 was as good as knowing it).
    pub roughness: f32,
    /// Ambient (sky) radiance `a` of the shading model `I = a + ρ·(n·l)`, in linear image
    /// units (0–1), subtracted before shape from shading. Default 0: on camera-like frames
    /// (ambient 0.06, Oren–Nayar, sheen) 0 gave SfS amplitude ratios of 0.93–0.95 and the
    /// true ambient 1.09–1.10 (ARCHITECTURE.md, camera-real frames).
    pub ambient: f32,
    /// First frame (0-based).
    pub start: usize,
    /// One past the last frame; all when absent.
    pub end: Option<usize>,
    /// Keep every `stride`-th frame. Default 1.
    pub stride: usize,
    /// This run is one chunk of a longer video ([`ChunkRange`]): `start..end` are the frames it
    /// writes, the fluid is guided from this many kept frames before `start` (dropped from the
    /// output), and the sequence passes read the whole video, so that the chunk's heights are
    /// the single run's. Absent: `start..end` is the whole run. Default absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlap: Option<usize>,
    /// Average `downscale × downscale` pixel blocks of every frame (in linear radiance) before
    /// anything else, for frames much finer than the fluid can carry (shape from shading's
    /// memory and time grow with the pixel count). Default 1 (full size).
    pub downscale: usize,
    /// Fluid particle spacing (m); default `min(width / 48, depth / 5)` (see [`default_spacing`]).
    pub spacing: Option<f32>,
    /// Particles across the frame width instead of a spacing: the spacing is then
    /// `min(width / detail, depth / 5)` (the default is 48). Not together with `spacing`.
    pub detail: Option<f32>,
    /// Guiding model. Default multilayer.
    pub method: Method,
    /// The factor α of the SPH viscosity μ = ρ₀ α c d / 10 (eq. 9's artificial viscosity, also
    /// the wall friction). Default 0.2, the guided runs' ([`guiding::RunParams::for_scene`]).
    /// Config file only.
    pub viscosity_factor: f32,
    /// Step of the multilayer target copies (eq. 4): `support_radius` (h, the paper's,
    /// default) or `spacing` (d). Config file only.
    pub layer_step: guiding::LayerStep,
    /// The box the guided fluid is in: `model` (default: the open box with generation and
    /// extinction for the multilayer model, a closed one for the baseline), `open` or
    /// `closed`, whatever the model. Config file only.
    pub fluid_box: guiding::FluidBox,
    /// How the targets move within a frame: `interpolated` (default: from the previous
    /// frame's positions to this frame's over its steps) or `held` (the paper's). Config file
    /// only ([`guiding::TargetMotion`]).
    pub target_motion: guiding::TargetMotion,
    /// Pressure solver of the guided SPH run: `dfsph` (default) or `wcsph` (the paper's).
    pub solver: Solver,
    /// The targets' horizontal velocity: `flow` (the optical flow, the paper's),
    /// `mass-conserving` (the linear potential flow of the height change,
    /// [`guiding::WaveVelocity`]: the water's orbital velocity under waves, blind to a uniform
    /// current) or `auto` (default: `mass-conserving` when the first frames move as linear
    /// waves over still water, [`guiding::choose_velocity_source`], else `flow`).
    pub velocity: guiding::VelocitySource,
    /// Correct uneven illumination (applied only to frames that need it). Default true.
    pub illumination: bool,
    /// σ (px) of the Gaussian low-pass against foam and specks; 0 disables. Default 1.5.
    pub lowpass_sigma_px: f32,
    /// Replace isolated outliers (foam specks, glints, dead pixels) by their 5×5 median
    /// before the illumination correction and the low-pass (`sfs::preprocess::despeckle`).
    /// Default true.
    pub despeckle: bool,
    /// Worker threads (all cores when absent). Results do not depend on it.
    pub threads: Option<usize>,
    /// Write `preview/` (PNGs, plots, index.html). Default true.
    pub previews: bool,
    /// Largest number of fluid particles a run may create (a memory guard). Default 5 million.
    pub max_particles: usize,
    /// Longest settling time before guidance (simulated seconds). Default 3.
    pub settle_max_time: f32,
    /// Longest SPH step of the guided run (s); steps are otherwise as long as the flow's CFL
    /// condition allows ([`guiding::StepSchedule::Adaptive`]). Default 0.01 s.
    pub max_step: f32,
    /// The paper's fixed schedule instead (§7.4): this many guiding iterations per video
    /// frame (the paper's 20 is 0.002 s at 25 fps). A frame kept by `stride` N is guided
    /// through N times as many, so the iteration's length `1 / (fps · iterations_per_frame)`
    /// does not depend on the stride. Default: absent (adaptive steps).
    pub iterations_per_frame: Option<usize>,
    /// Time constant (s) of the far-field flow the open sides' absorbing layer relaxes to
    /// ([`guiding::RunParams::far_field_time`]); 0 = each frame's mean target velocity.
    /// Default 0.25 s.
    pub far_field_time: f32,
    /// The frames' transfer curve: `auto` (from the file: PNG chunks, the video's `color_trc`;
    /// untagged 8-bit frames are sRGB), `srgb`, `bt709`, `linear` or `gamma=G`. Frames are
    /// decoded to linear radiance with it before preprocessing. Default `auto`.
    pub transfer: String,
    /// Run even when the memory estimate exceeds what the machine has available.
    /// Default false.
    pub allow_large: bool,
    /// Image points with their positions on the water plane, for frames filmed at an angle: a
    /// CSV file of `u, v, x, y` lines (pixels from the frame's top-left corner, then metres;
    /// [`sfs::geometry::parse_ground_points`]) or a TOML file of `[[point]]` tables with
    /// `pixel = [u, v]` and `ground = [x, y]`. The frames are then rectified onto a metric top
    /// view ([`sfs::geometry`]) and the domain's width follows from it. Not with `camera`.
    pub ground_points: Option<std::path::PathBuf>,
    /// The camera's pose instead of ground points: `height=H,tilt=T[,heading=A],fov=F` (or
    /// `focal=PX`): metres above the water, degrees from vertical, compass degrees of the view
    /// (0 = the ground's +y), horizontal field of view in degrees.
    pub camera: Option<String>,
    /// With a camera geometry: the ground rectangle `x0,y0,x1,y1` (m) to reconstruct; ground
    /// the camera does not see there is missing data. Default: the largest rectangle the
    /// camera sees with pixel footprints within 2× of the finest.
    pub ground_domain: Option<String>,
    /// With a camera geometry whose camera position is known: move each frame's heights to
    /// where the camera's rays met the surface ([`sfs::geometry::Rectification::undo_parallax`]).
    /// Default true.
    pub parallax: bool,
    /// The rectification of the frames, made from the geometry above and the frames' size by
    /// the run ([`Self::rectification_for`]). Not a parameter.
    #[serde(skip)]
    pub rectification: Option<std::sync::Arc<sfs::geometry::Rectification>>,
    /// The TOML file these parameters were read from ([`Self::from_toml_file`]), an input the
    /// output folder may never overlap. Not a parameter: neither read from TOML nor stored.
    #[serde(skip)]
    pub config_file: Option<std::path::PathBuf>,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        Self {
            fps: None,
            width: 1.0,
            depth: 0.1,
            light: None,
            sun_azimuth: None,
            sun_elevation: None,
            albedo: None,
            ambient: 0.0,
            level_heights: false,
            remove_static_tilt: false,
            specular: Specular::Auto,
            roughness: sfs::passes::DEFAULT_ROUGHNESS,
            start: 0,
            end: None,
            stride: 1,
            overlap: None,
            downscale: 1,
            spacing: None,
            detail: None,
            method: Method::Multilayer,
            layer_step: guiding::LayerStep::SupportRadius,
            fluid_box: guiding::FluidBox::Model,
            target_motion: guiding::TargetMotion::Interpolated,
            viscosity_factor: 0.2,
            solver: Solver::default(),
            velocity: guiding::VelocitySource::Auto,
            illumination: true,
            lowpass_sigma_px: 1.5,
            despeckle: true,
            threads: None,
            previews: true,
            max_particles: 5_000_000,
            settle_max_time: 3.0,
            max_step: guiding::StepSchedule::DEFAULT_MAX_STEP,
            iterations_per_frame: None,
            // RunParams::for_scene's (measured there).
            far_field_time: 0.25,
            transfer: "auto".into(),
            allow_large: false,
            ground_points: None,
            camera: None,
            ground_domain: None,
            parallax: true,
            rectification: None,
            config_file: None,
        }
    }
}

/// The ground points of a CSV or (by its `.toml` extension) TOML file.
fn read_ground_points(path: &Path) -> Result<Vec<sfs::geometry::GroundPoint>> {
    let text = read_text_capped(path, MAX_TEXT_FILE)
        .with_context(|| format!("cannot read --ground-points {}", path.display()))?;
    let is_toml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"));
    if is_toml {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Point {
            pixel: [f64; 2],
            ground: [f64; 2],
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Points {
            point: Vec<Point>,
        }
        let points: Points =
            toml::from_str(&text).with_context(|| format!("--ground-points {}", path.display()))?;
        Ok(points
            .point
            .into_iter()
            .map(|p| sfs::geometry::GroundPoint {
                pixel: p.pixel,
                ground: p.ground,
            })
            .collect())
    } else {
        sfs::geometry::parse_ground_points(&text)
            .with_context(|| format!("--ground-points {}", path.display()))
    }
}

/// The default particle spacing (the library's rule, [`guiding::default_spacing`]).
pub use guiding::default_spacing;

impl ReconstructConfig {
    /// The defaults under a TOML file of options ([`super::ReconstructOptions`]; unknown keys
    /// are errors).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let mut config = Self::default();
        config.apply(&super::ReconstructOptions::from_toml_file(path)?)?;
        config.config_file = Some(path.to_path_buf());
        Ok(config)
    }

    /// The defaults under a TOML text of options (unknown keys are errors).
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let mut config = Self::default();
        config.apply(&super::ReconstructOptions::from_toml_str(text)?)?;
        Ok(config)
    }

    /// Give the light over what this configuration holds (e.g. the command line's over a
    /// config file's): a light in either form, a direction or the sun's angles, replaces both
    /// forms held, so a direction over a file's sun angles is no conflict; both forms at once
    /// stay, for [`Self::given_light`] to refuse. Nothing given changes nothing.
    pub fn give_light(
        &mut self,
        direction: Option<[f32; 3]>,
        sun_azimuth: Option<f32>,
        sun_elevation: Option<f32>,
    ) {
        let sun = sun_azimuth.is_some() || sun_elevation.is_some();
        if direction.is_none() && !sun {
            return;
        }
        self.light = direction;
        (self.sun_azimuth, self.sun_elevation) = if sun {
            (sun_azimuth, sun_elevation)
        } else {
            (None, None)
        };
    }

    /// Give the particle size over what this configuration holds, as a spacing (m) or as a
    /// detail (particles across the width): either replaces both held.
    pub fn give_particle_size(&mut self, spacing: Option<f32>, detail: Option<f32>) {
        if spacing.is_some() || detail.is_some() {
            (self.spacing, self.detail) = (spacing, detail);
        }
    }

    /// Give the guided run's schedule over what this configuration holds: adaptive steps of
    /// at most `max_step` (which drops a held fixed schedule), or the paper's fixed
    /// `iterations_per_frame`.
    pub fn give_schedule(&mut self, max_step: Option<f32>, iterations_per_frame: Option<usize>) {
        if let Some(max_step) = max_step {
            self.max_step = max_step;
            self.iterations_per_frame = None;
        }
        if iterations_per_frame.is_some() {
            self.iterations_per_frame = iterations_per_frame;
        }
    }

    /// Give the camera geometry over what this configuration holds: ground points or a
    /// camera pose, either of which replaces the other; both at once stay, for
    /// [`Self::validate`] to refuse.
    pub fn give_camera_geometry(
        &mut self,
        ground_points: Option<std::path::PathBuf>,
        camera: Option<String>,
    ) {
        if ground_points.is_some() || camera.is_some() {
            (self.ground_points, self.camera) = (ground_points, camera);
        }
    }

    /// The particle spacing in use: [`Self::spacing`], the library's rule for
    /// [`Self::detail`] ([`guiding::spacing_for_detail`]) or [`default_spacing`]. NaN for a
    /// detail outside [`DETAIL_RANGE`] (which [`Self::validate`] refuses first).
    pub fn resolved_spacing(&self) -> f32 {
        match (self.spacing, self.detail) {
            (Some(d), _) => d,
            (None, Some(n)) => {
                guiding::spacing_for_detail(self.width, self.depth, n).unwrap_or(f32::NAN)
            }
            (None, None) => default_spacing(self.width, self.depth),
        }
    }

    /// The light the user gave: [`Self::light`], or the sun's azimuth and elevation; `None`
    /// when it is to be estimated from the frames (at the sun's elevation when only that is
    /// given, [`Self::sun_elevation_only`]).
    pub fn given_light(&self) -> Result<Option<Light>> {
        match (self.light, self.sun_azimuth, self.sun_elevation) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                anyhow::bail!(
                    "give the light either as --light or as --sun-azimuth/--sun-elevation"
                )
            }
            (Some(l), None, None) => Ok(Some(Light::from_direction(l))),
            (None, Some(az), Some(el)) => Ok(Some(
                Light::from_sun(az, el).context("--sun-azimuth/--sun-elevation")?,
            )),
            (None, Some(_), None) => {
                anyhow::bail!(
                    "--sun-azimuth needs --sun-elevation (the elevation alone is enough: the \
                     azimuth is then estimated from the frames)"
                )
            }
            (None, None, Some(el)) => {
                // Checked here, before any frame is read; the azimuth comes from the frames
                // (`sfs::SequenceParams::sun_elevation`).
                Light::from_sun(0.0, el).context("--sun-elevation")?;
                Ok(None)
            }
            (None, None, None) => Ok(None),
        }
    }

    /// The sun's elevation when it is the only part of the light given.
    pub fn sun_elevation_only(&self) -> Option<f32> {
        self.sun_elevation
            .filter(|_| self.light.is_none() && self.sun_azimuth.is_none())
    }

    /// Frames per second of the video: [`Self::fps`] or [`DEFAULT_FPS`].
    pub fn fps(&self) -> f32 {
        self.fps.unwrap_or(DEFAULT_FPS)
    }

    /// The guided run's step schedule of one video frame: [`Self::iterations_per_frame`] when
    /// given, else adaptive steps of at most [`Self::max_step`].
    pub fn schedule(&self) -> guiding::StepSchedule {
        match self.iterations_per_frame {
            Some(iterations_per_frame) => guiding::StepSchedule::Fixed {
                iterations_per_frame,
            },
            None => guiding::StepSchedule::Adaptive {
                max_step: self.max_step,
            },
        }
    }

    /// The rate of the frames the run keeps: `fps / stride` (their time step is what the
    /// optical flow, the height rate and the guided run measure over).
    pub fn kept_frame_rate(&self) -> f32 {
        self.fps() / self.stride.max(1) as f32
    }

    /// The transfer curve choice of [`Self::transfer`].
    pub fn transfer_choice(&self) -> Result<TransferChoice> {
        self.transfer
            .parse()
            .with_context(|| format!("--transfer {}", self.transfer))
    }

    /// The rectification whose parallax the run undoes: a camera geometry with a known camera
    /// position, and `parallax` on.
    pub fn parallax_rectification(&self) -> Option<&sfs::geometry::Rectification> {
        let rect = self.rectification.as_deref()?;
        (self.parallax && rect.homography.camera.is_some()).then_some(rect)
    }

    /// The frames these parameters read: `start..end`, every `stride`-th.
    pub fn frame_selection(&self) -> FrameSelection {
        FrameSelection {
            start: self.start,
            end: self.end,
            step: self.stride,
        }
    }

    /// These parameters for the sequence passes (the mean frame, the light, the spread
    /// samples): the whole video for a chunk, else the run's own range.
    pub fn sequence_pass(&self) -> Self {
        match self.overlap {
            Some(_) => Self {
                start: 0,
                end: None,
                ..self.clone()
            },
            None => self.clone(),
        }
    }

    /// The run's frames, given the `sequence_frames` its sequence passes read
    /// ([`Self::sequence_pass`]); a chunk that starts past the video's end is refused.
    pub fn chunk_range(&self, sequence_frames: usize) -> Result<ChunkRange> {
        let Some(overlap) = self.overlap else {
            return Ok(ChunkRange {
                start: 0,
                end: sequence_frames,
                guided_from: 0,
                read_end: sequence_frames,
                sequence_frames,
            });
        };
        let stride = self.stride.max(1);
        let start = self.start / stride;
        ensure!(
            start < sequence_frames,
            "--frames {}..: the video has {sequence_frames} frames{}",
            self.start,
            if stride > 1 {
                format!(" at --stride {stride}")
            } else {
                String::new()
            }
        );
        let end = self
            .end
            .map_or(sequence_frames, |e| e.div_ceil(stride))
            .min(sequence_frames);
        Ok(ChunkRange {
            start,
            end,
            guided_from: start.saturating_sub(overlap),
            read_end: (end + 1).min(sequence_frames),
            sequence_frames,
        })
    }

    /// These parameters for the main pass over `range` (the run's own for an ordinary run).
    pub fn main_pass(&self, range: &ChunkRange) -> Self {
        match self.overlap {
            Some(_) => {
                let stride = self.stride.max(1);
                Self {
                    start: range.guided_from * stride,
                    end: Some((range.read_end - 1) * stride + 1),
                    ..self.clone()
                }
            }
            None => self.clone(),
        }
    }

    /// These parameters for reading the frames as the input holds them: no rectification, no
    /// downscaling (the camera geometry's image size, the camera preview).
    pub fn as_read(&self) -> Self {
        Self {
            downscale: 1,
            rectification: None,
            ..self.clone()
        }
    }

    /// The block size the frames are averaged over after reading: `downscale`, or 1 with a
    /// camera geometry, whose grid `downscale` coarsens instead ([`Self::rectification_for`]).
    pub fn frame_downscale(&self) -> usize {
        if self.rectification.is_some() {
            1
        } else {
            self.downscale
        }
    }

    /// The camera geometry's homography for frames of `image_size` pixels (as read, before
    /// `downscale`), from [`Self::ground_points`] or [`Self::camera`]; `None` without either.
    pub fn homography_for(
        &self,
        image_size: (usize, usize),
    ) -> Result<Option<sfs::geometry::Homography>> {
        use sfs::geometry::{CameraPose, Homography};
        match (&self.ground_points, &self.camera) {
            (Some(_), Some(_)) => {
                anyhow::bail!("give the camera geometry either as --ground-points or as --camera")
            }
            (Some(path), None) => {
                let points = read_ground_points(path)?;
                Ok(Some(
                    Homography::from_ground_points_in(&points, image_size)
                        .with_context(|| format!("--ground-points {}", path.display()))?,
                ))
            }
            (None, Some(spec)) => {
                let pose: CameraPose = spec.parse().with_context(|| format!("--camera {spec}"))?;
                Ok(Some(
                    Homography::from_camera(&pose, image_size.0, image_size.1)
                        .with_context(|| format!("--camera {spec}"))?,
                ))
            }
            (None, None) => Ok(None),
        }
    }

    /// The rectification of frames of `image_size` pixels onto the metric grid of the camera
    /// geometry, or `None` without one.
    pub fn rectification_for(
        &self,
        image_size: (usize, usize),
    ) -> Result<Option<sfs::geometry::Rectification>> {
        let Some(h) = self.homography_for(image_size)? else {
            return Ok(None);
        };
        let params = sfs::geometry::RectifyParams {
            domain: self
                .ground_domain
                .as_deref()
                .map(str::parse)
                .transpose()
                .context("--ground-domain")?,
            // With a camera geometry `--downscale` coarsens the rectified grid instead of the
            // frames (they are resampled once, from full resolution).
            coarsening: self.downscale,
            ..Default::default()
        };
        Ok(Some(
            sfs::geometry::Rectification::new(&h, image_size, &params).context(
                "camera geometry (--ground-domain chooses the domain, --downscale N coarsens \
                 its grid)",
            )?,
        ))
    }

    /// Check every parameter before any work.
    pub fn validate(&self) -> Result<()> {
        self.transfer_choice()?;
        if let Some(spec) = &self.camera {
            ensure!(
                self.ground_points.is_none(),
                "give the camera geometry either as --ground-points or as --camera"
            );
            let pose: sfs::geometry::CameraPose =
                spec.parse().with_context(|| format!("--camera {spec}"))?;
            pose.validate()
                .with_context(|| format!("--camera {spec}"))?;
        }
        if let Some(d) = &self.ground_domain {
            ensure!(
                self.ground_points.is_some() || self.camera.is_some(),
                "--ground-domain needs a camera geometry (--ground-points or --camera)"
            );
            d.parse::<sfs::geometry::GroundRect>()
                .context("--ground-domain")?;
        }
        self.given_light()?;
        let positive = |name: &str, v: f32| {
            ensure!(v.is_finite() && v > 0.0, "{name} must be > 0 (got {v})");
            Ok(())
        };
        if let Some(fps) = self.fps {
            check_range("--fps", fps, FPS_RANGE)?;
        }
        check_length("--width", self.width)?;
        check_length("--depth", self.depth)?;
        if let Some(n) = self.detail {
            ensure!(
                self.spacing.is_none(),
                "give either --spacing or --detail, not both (--detail {n} sets the spacing to \
                 width / {n})"
            );
            check_range("--detail", n, DETAIL_RANGE)?;
        }
        positive("--spacing", self.resolved_spacing())?;
        if let Some(l) = self.light {
            ensure!(
                l.iter().all(|c| c.is_finite()),
                "--light must be three finite numbers"
            );
            let norm = l.iter().map(|c| f64::from(*c).powi(2)).sum::<f64>().sqrt();
            ensure!(
                norm.is_finite() && norm > 1e-6,
                "--light {},{},{} has no direction",
                l[0],
                l[1],
                l[2]
            );
            ensure!(
                f64::from(l[2]) / norm > 1e-3,
                "--light {},{},{} points down or along the surface: its z component must be > 0 \
                 (the light shines from above)",
                l[0],
                l[1],
                l[2]
            );
        }
        if let Some(a) = self.albedo {
            check_range("--albedo", a, ALBEDO_RANGE)?;
        }
        check_range("--ambient", self.ambient, 0.0..=0.9)?;
        check_range("--roughness", self.roughness, 0.01..=1.0)?;
        ensure!(
            self.lowpass_sigma_px.is_finite()
                && (0.0..=MAX_LOWPASS_PX).contains(&self.lowpass_sigma_px),
            "--lowpass {} px is outside 0..={MAX_LOWPASS_PX} px",
            self.lowpass_sigma_px
        );
        // The libraries' own guards (one home for each range); the checks above only name the
        // flags.
        self.preprocess_params()
            .validate()
            .context("preprocessing parameters")?;
        ensure!(self.stride >= 1, "--stride must be at least 1");
        ensure!(
            (1..=MAX_DOWNSCALE).contains(&self.downscale),
            "--downscale {} is outside 1..={MAX_DOWNSCALE}",
            self.downscale
        );
        check_range(
            "settle_max_time",
            self.settle_max_time,
            0.0..=MAX_SETTLE_TIME,
        )?;
        check_range("far_field_time", self.far_field_time, 0.0..=MAX_SETTLE_TIME)?;
        check_range(
            "viscosity_factor",
            self.viscosity_factor,
            VISCOSITY_FACTOR_RANGE,
        )?;
        self.schedule()
            .validate()
            .context("the guided run's step schedule")?;
        // A kept frame gets `stride` times the iterations of a video frame (see
        // `iterations_per_frame`), and the library's limit is per frame it guides.
        if let Some(n) = self.iterations_per_frame {
            ensure!(
                self.stride.saturating_mul(n) <= MAX_ITERATIONS_PER_FRAME,
                "--stride {} with iterations_per_frame = {n} makes {} guiding iterations per \
                 kept frame, more than {MAX_ITERATIONS_PER_FRAME}: use a smaller stride or fewer \
                 iterations per frame",
                self.stride,
                self.stride.saturating_mul(n)
            );
        }
        if let Some(end) = self.end {
            ensure!(end > self.start, "--frames {}..{end} is empty", self.start);
        }
        if let Some(overlap) = self.overlap {
            ensure!(
                overlap <= MAX_OVERLAP,
                "--overlap {overlap} is more than {MAX_OVERLAP} frames"
            );
            // The chunk keeps the single run's frames: 0, stride, 2·stride, …
            ensure!(
                self.start.is_multiple_of(self.stride),
                "--frames {}.. with --overlap and --stride {}: a chunk must start on a kept \
                 frame of the whole video (a multiple of the stride)",
                self.start,
                self.stride
            );
        }
        check_threads(self.threads)?;
        if let Method::Nie2019 { delta_h } = self.method {
            ensure!(
                delta_h.is_finite() && delta_h.abs() < self.depth,
                "the baseline's ΔH offset must be smaller than the depth"
            );
        }
        let d = self.resolved_spacing();
        ensure!(
            d <= 0.5 * self.depth,
            "--spacing {d} leaves fewer than two particle layers in depth {}",
            self.depth
        );
        Ok(())
    }

    /// Resolve the configuration for `cols × rows` frames into the library parameters of the
    /// run: the scene and the guided run's [`RunParams`] (spacing, schedule, model). Refuses a
    /// spacing finer than a pixel, a frame of fewer than 4×4 particle sites, and runs whose
    /// particle count will not fit in memory.
    pub fn resolve(&self, cols: usize, rows: usize) -> Result<(Scene, RunParams)> {
        self.validate()?;
        ensure!(cols > 0 && rows > 0, "the frames are empty ({cols}×{rows})");
        let d = self.resolved_spacing();
        let scene = Scene::of_frames(self.width, self.depth, cols, rows);
        let dx = self.width / cols as f32;
        let mut params = RunParams::for_scene(&scene, d);
        // The guided run sees the kept frames: `stride` video frames apart, each guided through
        // `stride` video frames' worth of iterations, so an iteration keeps its length.
        params.fps = self.kept_frame_rate();
        params.schedule = self.schedule().for_stride(self.stride);
        params.settle_max_time = self.settle_max_time;
        params.far_field_time = self.far_field_time;
        params.settle_min_time = params.settle_min_time.min(self.settle_max_time);
        params.guiding.model = self.method;
        params.guiding.layer_step = self.layer_step;
        params.fluid_box = self.fluid_box;
        params.target_motion = self.target_motion;
        params
            .sph
            .try_set_viscosity_factor(self.viscosity_factor)
            .context("viscosity_factor")?;
        params.sph.pressure_solver = self.solver.pressure_solver();
        // The pixel check first: it holds with --allow-large too, which the memory check's
        // message offers.
        ensure!(
            d >= dx,
            "--spacing {d} is finer than a pixel ({dx}): the height field cannot guide it"
        );
        self.check_size(&scene, &params, cols * rows)?;
        let (ni, nj) = target_sites(scene.width, scene.height, d);
        ensure!(
            ni >= 4 && nj >= 4,
            "the frame is only {ni}×{nj} particle spacings: use a smaller --spacing"
        );
        Ok((scene, params))
    }

    /// The memory a run of `scene` with `params` holds: its fluid particles (the estimate of
    /// [`RunParams::estimate_fluid_particles`]) and one frame's shape from shading
    /// (`sfs_pixels`; 0 when the command runs none).
    pub fn memory_estimate(
        &self,
        scene: &Scene,
        params: &RunParams,
        sfs_pixels: usize,
    ) -> MemoryEstimate {
        MemoryEstimate {
            fluid_particles: params.estimate_fluid_particles(scene) as u64,
            boundary_samples: 0,
            sfs_pixels: sfs_pixels as u64,
            held_frame_bytes: 0,
        }
    }

    /// Refuse runs that will not fit ([`Self::memory_estimate`]): more fluid particles than
    /// `max_particles`, or more memory than the machine has, unless `allow_large`.
    pub fn check_size(&self, scene: &Scene, params: &RunParams, sfs_pixels: usize) -> Result<()> {
        let estimate = self.memory_estimate(scene, params, sfs_pixels);
        let particles = estimate.fluid_particles;
        ensure!(
            self.allow_large || particles <= self.max_particles as u64,
            "this run would need about {} fluid particles ({}); the limit is {} \
             (max_particles) — use a larger --spacing, or pass --allow-large",
            crate::limits::count(particles),
            estimate.describe(),
            self.max_particles
        );
        estimate.check(self.allow_large)
    }

    /// The shape-from-shading parameters with the run's light.
    pub fn sfs_params(&self, light: Light) -> SfsParams {
        SfsParams {
            light,
            albedo: self.albedo,
            ambient: self.ambient,
            level: self.level_heights,
            width: self.width,
            depth: self.depth,
            ..SfsParams::default()
        }
    }

    /// The parameters of shape from shading over the video ([`sfs::passes`]), with the light
    /// given (`None`: estimated) and the pixels the camera sees (`None`: all).
    pub fn sequence_params(
        &self,
        light: Option<Light>,
        mask: Option<Vec<bool>>,
    ) -> sfs::SequenceParams {
        sfs::SequenceParams {
            preprocess: self.preprocess_params(),
            sfs: self.sfs_params(light.unwrap_or_default()),
            light,
            sun_elevation: self.sun_elevation_only(),
            specular: match self.specular {
                Specular::Auto => sfs::SpecularMode::Auto,
                Specular::On => sfs::SpecularMode::On,
                Specular::Off => sfs::SpecularMode::Off,
            },
            roughness: self.roughness,
            remove_static_tilt: self.remove_static_tilt,
            mask,
        }
    }

    /// The preprocessing parameters (illumination correction on or off, the low-pass).
    pub fn preprocess_params(&self) -> PreprocessParams {
        PreprocessParams {
            illumination: if self.illumination {
                IlluminationCorrection::Polynomial
            } else {
                IlluminationCorrection::None
            },
            lowpass_sigma_px: self.lowpass_sigma_px,
            despeckle: self.despeckle,
            ..PreprocessParams::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detail_sets_the_spacing_and_is_checked() {
        let c = ReconstructConfig {
            width: 0.96,
            depth: 0.2,
            detail: Some(96.0),
            ..ReconstructConfig::default()
        };
        c.validate().unwrap();
        assert!((c.resolved_spacing() - 0.01).abs() < 1e-7);
        // Depth still gets five layers at least.
        let shallow = ReconstructConfig {
            depth: 0.02,
            ..c.clone()
        };
        assert!((shallow.resolved_spacing() - 0.004).abs() < 1e-7);
        for bad in [0.0, -3.0, 1.0, f32::NAN, f32::INFINITY, 1e9] {
            let e = ReconstructConfig {
                detail: Some(bad),
                ..c.clone()
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains("--detail"), "{bad}: {e}");
        }
        let both = ReconstructConfig {
            spacing: Some(0.02),
            ..c
        };
        assert!(
            both.validate()
                .unwrap_err()
                .to_string()
                .contains("not both")
        );
    }

    #[test]
    fn the_spacing_rules_are_the_librarys() {
        let c = ReconstructConfig::default();
        assert_eq!(
            c.resolved_spacing(),
            guiding::default_spacing(c.width, c.depth)
        );
        for n in [4.0, 48.0, 96.0, 2000.0] {
            let d = ReconstructConfig {
                detail: Some(n),
                ..c.clone()
            };
            d.validate().unwrap();
            assert_eq!(
                d.resolved_spacing(),
                guiding::spacing_for_detail(c.width, c.depth, n).unwrap()
            );
        }
        assert!(
            ReconstructConfig {
                detail: Some(3.0),
                ..c
            }
            .resolved_spacing()
            .is_nan()
        );
    }

    #[test]
    fn stride_times_iterations_is_held_to_the_librarys_limit() {
        let c = ReconstructConfig {
            iterations_per_frame: Some(500),
            stride: 2,
            ..ReconstructConfig::default()
        };
        c.validate().unwrap();
        let (_, params) = c.resolve(64, 48).unwrap();
        assert_eq!(
            params.schedule,
            guiding::StepSchedule::Fixed {
                iterations_per_frame: MAX_ITERATIONS_PER_FRAME
            }
        );
        params.schedule.validate().unwrap();
        for (stride, n) in [(3, 500), (2, 501), (usize::MAX, 2)] {
            let e = ReconstructConfig {
                iterations_per_frame: Some(n),
                stride,
                ..c.clone()
            }
            .validate()
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("--stride") && e.contains("iterations_per_frame"),
                "{stride} × {n}: {e}"
            );
        }
        // Adaptive steps do not depend on the stride.
        ReconstructConfig {
            stride: 1000,
            ..ReconstructConfig::default()
        }
        .validate()
        .unwrap();
    }

    #[test]
    fn the_viscosity_factor_is_held_to_sph_cores_range() {
        for edge in [0.0, 10.0] {
            let c = ReconstructConfig {
                viscosity_factor: edge,
                ..ReconstructConfig::default()
            };
            let (_, params) = c.resolve(64, 48).unwrap();
            let mut expected = params.sph;
            expected.set_viscosity_factor(edge);
            assert_eq!(params.sph, expected);
        }
        for bad in [-0.1, 10.5, f32::NAN, f32::INFINITY] {
            let e = ReconstructConfig {
                viscosity_factor: bad,
                ..ReconstructConfig::default()
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains("viscosity_factor"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_velocity_key_names_the_source_and_defaults_to_auto() {
        let c = ReconstructConfig::from_toml_str("velocity = \"mass-conserving\"\n").unwrap();
        assert_eq!(c.velocity, guiding::VelocitySource::MassConserving);
        assert_eq!(
            ReconstructConfig::default().velocity,
            guiding::VelocitySource::default()
        );
        assert_eq!(
            guiding::VelocitySource::default(),
            guiding::VelocitySource::Auto
        );
        let c = ReconstructConfig::from_toml_str("velocity = \"flow\"\n").unwrap();
        assert_eq!(c.velocity, guiding::VelocitySource::Flow);
        assert!(ReconstructConfig::from_toml_str("velocity = \"orbital\"\n").is_err());
    }

    /// The rules for values with two forms, as the command line lays them over a file.
    #[test]
    fn a_value_given_in_one_form_replaces_both_forms_held() {
        let file = ReconstructConfig::from_toml_str(
            "sun_azimuth = 30.0\nsun_elevation = 40.0\ndetail = 60.0\niterations_per_frame = 20\n\
             camera = \"height=5,tilt=30,fov=60\"\n",
        )
        .unwrap();
        let mut c = file.clone();
        c.give_light(None, None, None);
        c.give_particle_size(None, None);
        c.give_schedule(None, None);
        c.give_camera_geometry(None, None);
        assert_eq!(c, file, "nothing given changes nothing");
        c.give_light(Some([0.5, 0.0, 0.8]), None, None);
        assert_eq!(
            (c.light, c.sun_azimuth, c.sun_elevation),
            (Some([0.5, 0.0, 0.8]), None, None)
        );
        assert!(c.given_light().unwrap().is_some());
        c.give_light(None, Some(10.0), Some(50.0));
        assert_eq!(
            (c.light, c.sun_azimuth, c.sun_elevation),
            (None, Some(10.0), Some(50.0))
        );
        let mut both = file.clone();
        both.give_light(Some([0.5, 0.0, 0.8]), Some(10.0), None);
        assert!(
            both.given_light().is_err(),
            "both forms in one layer are refused"
        );
        c.give_particle_size(Some(0.01), None);
        assert_eq!((c.spacing, c.detail), (Some(0.01), None));
        assert_eq!(c.resolved_spacing(), 0.01);
        c.give_schedule(Some(0.005), None);
        assert_eq!((c.max_step, c.iterations_per_frame), (0.005, None));
        c.give_camera_geometry(Some("g.csv".into()), None);
        assert_eq!(
            (c.ground_points.is_some(), c.camera.is_none()),
            (true, true)
        );
    }

    #[test]
    fn the_far_field_and_layer_step_keys_reach_the_run_parameters() {
        let c =
            ReconstructConfig::from_toml_str("far_field_time = 1.5\nlayer_step = \"spacing\"\n")
                .unwrap();
        c.validate().unwrap();
        let (_, params) = c.resolve(64, 48).unwrap();
        assert_eq!(params.far_field_time, 1.5);
        assert_eq!(params.guiding.layer_step, guiding::LayerStep::Spacing);
        let (_, defaults) = ReconstructConfig::default().resolve(64, 48).unwrap();
        assert_eq!(defaults.far_field_time, 0.25);
        // The config's defaults are the library's.
        assert_eq!(
            defaults.guiding.layer_step,
            guiding::LayerStep::SupportRadius
        );
        let (scene, _) = ReconstructConfig::default().resolve(64, 48).unwrap();
        let library = RunParams::for_scene(&scene, defaults.sph.spacing);
        assert_eq!(defaults.sph.viscosity, library.sph.viscosity);
        assert_eq!(defaults.far_field_time, library.far_field_time);
        assert_eq!(defaults.guiding.layer_step, library.guiding.layer_step);
        assert_eq!(defaults.sph.pressure_solver, library.sph.pressure_solver);
        assert!(ReconstructConfig::from_toml_str("layer_step = \"h\"\n").is_err());
        assert_eq!(defaults.fluid_box, library.fluid_box);
        let c = ReconstructConfig::from_toml_str("fluid_box = \"closed\"\n").unwrap();
        assert_eq!(
            c.resolve(64, 48).unwrap().1.fluid_box,
            guiding::FluidBox::Closed
        );
        assert!(ReconstructConfig::from_toml_str("fluid_box = \"half\"\n").is_err());
        assert_eq!(defaults.target_motion, library.target_motion);
        let c = ReconstructConfig::from_toml_str("target_motion = \"held\"\n").unwrap();
        assert_eq!(
            c.resolve(64, 48).unwrap().1.target_motion,
            guiding::TargetMotion::Held
        );
        for bad in [-1.0, f32::NAN, 1e6] {
            let e = ReconstructConfig {
                far_field_time: bad,
                ..ReconstructConfig::default()
            }
            .validate()
            .unwrap_err();
            assert!(e.to_string().contains("far_field_time"), "{bad}: {e}");
        }
    }

    proptest::proptest! {
        /// A chunk's main pass reads exactly the kept frames `guided_from..read_end` of the
        /// whole video, its written frames are `start..end` of them, and the range is possible.
        #[test]
        fn a_chunk_reads_its_frames_the_overlap_and_one_after(
            video in 1usize..200,
            stride in 1usize..4,
            start_kept in 0usize..220,
            length in 1usize..60,
            open_end in proptest::bool::ANY,
            overlap in 0usize..20,
        ) {
            let c = ReconstructConfig {
                start: start_kept * stride,
                end: (!open_end).then_some((start_kept + length) * stride),
                stride,
                overlap: Some(overlap),
                ..ReconstructConfig::default()
            };
            c.validate().unwrap();
            let kept_in_video = video.div_ceil(stride);
            let Ok(r) = c.chunk_range(kept_in_video) else {
                proptest::prop_assert!(start_kept >= kept_in_video);
                return Ok(());
            };
            proptest::prop_assert!(r.guided_from <= r.start && r.start < r.end);
            proptest::prop_assert!(r.end <= r.read_end && r.read_end <= kept_in_video);
            proptest::prop_assert_eq!(r.start, start_kept);
            proptest::prop_assert_eq!(r.guided_from, start_kept.saturating_sub(overlap));
            proptest::prop_assert_eq!(r.read_end, (r.end + 1).min(kept_in_video));
            let main = c.main_pass(&r);
            let selection = main.frame_selection();
            let read: Vec<usize> = (0..video).filter(|&k| selection.contains(k)).collect();
            let expected: Vec<usize> = (r.guided_from..r.read_end).map(|j| j * stride).collect();
            proptest::prop_assert_eq!(read, expected);
            let whole = c.sequence_pass();
            proptest::prop_assert_eq!((whole.start, whole.end), (0, None));
        }
    }
}
