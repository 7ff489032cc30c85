//! The options of a reconstruction as a user gives them: one schema
//! ([`ReconstructOptions`]) from which come the command line's flags (`clap::Args`), the
//! `--config` TOML file's keys (`serde`) and, checked against `--help` by a test, the README's
//! option tables.
//!
//! Every field is optional: absent means "not given here", so a configuration is built in
//! layers, [`ReconstructConfig::default`] under a config file under the command line
//! ([`ReconstructConfig::apply`]). A key's name is that of the [`ReconstructConfig`] field it
//! sets, so a run's recorded configuration (`run.json`'s `parameters.config`) reads back as
//! options too.

use super::config::{Method, ReconstructConfig, Solver, Specular};
use crate::limits::{MAX_TEXT_FILE, read_text_capped};
use crate::parse;
use anyhow::{Context, Result};
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The options shared by `fluidrec reconstruct` and `fluidrec targets`; each can also be set
/// in `--config` (keys as [`ReconstructConfig`]'s fields). A field marked `arg(skip)` is a
/// config key only, one marked `serde(skip)` a flag only.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReconstructOptions {
    /// Frames per second of the video, before --stride [default: a video file's own rate,
    /// else 25].
    #[arg(long, allow_negative_numbers = true, help_heading = "Input")]
    pub fps: Option<f32>,
    /// Frame range START..END (0-based, END exclusive; either side may be empty).
    #[arg(long, value_parser = parse::frame_range, help_heading = "Input")]
    #[serde(skip)]
    pub frames: Option<(usize, Option<usize>)>,
    /// First frame (0-based); `--frames` on the command line.
    #[arg(skip)]
    pub start: Option<usize>,
    /// One past the last frame; `--frames` on the command line.
    #[arg(skip)]
    pub end: Option<usize>,
    /// Keep every N-th frame [default: 1].
    #[arg(long, help_heading = "Input")]
    pub stride: Option<usize>,
    /// With --frames A..B: this run is one chunk of a longer video, for `fluidrec stitch`. The
    /// fluid is guided from K kept frames before A (dropped from the output), and the passes
    /// over the whole sequence (illumination, light, albedo offset, velocity choice) read the
    /// whole video, so the chunk's heights are the single run's.
    #[arg(long, value_name = "K", help_heading = "Input")]
    pub overlap: Option<usize>,
    /// Average N×N pixel blocks of every frame before anything else (linear light), e.g. 2
    /// for 1080p or 4 for 4K video: shape from shading's memory and time grow with the pixel
    /// count, while the fluid carries ~48 particles across [default: 1].
    #[arg(long, value_name = "N", help_heading = "Input")]
    pub downscale: Option<usize>,
    /// Do not correct uneven illumination.
    #[arg(
        long = "no-illumination",
        num_args = 0,
        default_missing_value = "false",
        help_heading = "Input"
    )]
    pub illumination: Option<bool>,
    /// Keep isolated outliers (foam specks, glints, dead pixels) instead of replacing them by
    /// their 5×5 median.
    #[arg(
        long = "no-despeckle",
        num_args = 0,
        default_missing_value = "false",
        help_heading = "Input"
    )]
    pub despeckle: Option<bool>,
    /// σ in pixels of the Gaussian low-pass (0 = off) [default: 1.5].
    #[arg(
        long = "lowpass",
        value_name = "LOWPASS",
        allow_negative_numbers = true,
        help_heading = "Input"
    )]
    pub lowpass_sigma_px: Option<f32>,
    /// Transfer curve of the frames: auto (from the file; untagged 8-bit is sRGB), srgb,
    /// bt709, hlg, linear or gamma=G [default: auto].
    #[arg(long, value_name = "CURVE", help_heading = "Input")]
    pub transfer: Option<String>,
    /// Frames filmed at an angle: a CSV (u,v,x,y per line: pixels from the top-left corner,
    /// then metres on the water) or TOML file of 4+ image points and their ground positions;
    /// the frames are rectified onto a metric top view.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "camera",
        help_heading = "Light and camera"
    )]
    pub ground_points: Option<PathBuf>,
    /// Frames filmed at an angle, from the camera's pose:
    /// height=M,tilt=DEG[,heading=DEG],fov=DEG (or focal=PX); tilt from vertical, heading a
    /// compass bearing (0 = the ground's +y), fov horizontal.
    #[arg(long, value_name = "SPEC", help_heading = "Light and camera")]
    pub camera: Option<String>,
    /// With a camera geometry, the ground rectangle X0,Y0,X1,Y1 in metres to reconstruct
    /// [default: the largest the camera sees with pixel footprints within 2× of the finest].
    #[arg(
        long,
        value_name = "X0,Y0,X1,Y1",
        allow_hyphen_values = true,
        help_heading = "Light and camera"
    )]
    pub ground_domain: Option<String>,
    /// With a camera geometry, keep the heights where the rectified frame shows them instead
    /// of moving them to where the camera's rays met the surface.
    #[arg(
        long = "no-parallax",
        num_args = 0,
        default_missing_value = "false",
        help_heading = "Light and camera"
    )]
    pub parallax: Option<bool>,
    /// Direction towards the light, LX,LY,LZ (z up); estimated when absent.
    #[arg(long, value_parser = parse::floats::<3>, allow_hyphen_values = true, help_heading = "Light and camera")]
    pub light: Option<[f32; 3]>,
    /// Sun azimuth in the image, degrees (0 = light from the right, 90 = from the top of the
    /// image; with a camera geometry, from the ground's +x towards +y, e.g. east and north);
    /// with --sun-elevation, instead of --light.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "DEG",
        help_heading = "Light and camera"
    )]
    pub sun_azimuth: Option<f32>,
    /// Sun elevation above the horizon, degrees (1–90); with --sun-azimuth, or alone when only
    /// it is known (from the time and place of filming): the azimuth is then estimated from
    /// the frames, and glossy water's specular lobe read as with the sun given.
    #[arg(long, value_name = "DEG", help_heading = "Light and camera")]
    pub sun_elevation: Option<f32>,
    /// Surface albedo (the shading's gain; the video's static offset is fitted with it);
    /// calibrated per frame when absent.
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    pub albedo: Option<f32>,
    /// Remove each frame's best-fit plane from its heights (for frames much wider than their
    /// waves that show a ramp along the light's direction).
    #[arg(
        long,
        num_args = 0,
        default_missing_value = "true",
        help_heading = "Light and camera"
    )]
    pub level_heights: Option<bool>,
    /// Remove a plane that stays the same in every frame's heights (the static part of the
    /// time-mean heights' plane: water cannot hold a tilt), for clips of several wave
    /// periods.
    #[arg(
        long,
        num_args = 0,
        default_missing_value = "true",
        help_heading = "Light and camera"
    )]
    pub remove_static_tilt: Option<bool>,
    /// Glossy water reflecting the sun (with the sun given): auto reads the specular lobe from
    /// the frames when they show one and solves under its effective light, on always, off
    /// never (a matte body) [default: auto].
    #[arg(long, value_enum, help_heading = "Light and camera")]
    pub specular: Option<Specular>,
    /// GGX roughness of the water's specular lobe, 0.01–1 [default: 0.45].
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    pub roughness: Option<f32>,
    /// Ambient (sky) light in linear image units (0–0.9), subtracted before shape from
    /// shading [default: 0].
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    pub ambient: Option<f32>,
    /// Domain width of a frame in metres [default: 1.0; with a camera geometry, set by it].
    #[arg(long, allow_negative_numbers = true, help_heading = "Fluid")]
    pub width: Option<f32>,
    /// Still-water depth in metres [default: 0.1].
    #[arg(long, allow_negative_numbers = true, help_heading = "Fluid")]
    pub depth: Option<f32>,
    /// Fluid particle spacing in metres [default: min(width/48, depth/5)].
    #[arg(
        long,
        allow_negative_numbers = true,
        conflicts_with = "detail",
        help_heading = "Fluid"
    )]
    pub spacing: Option<f32>,
    /// Particles across the frame width instead of --spacing: the spacing becomes
    /// min(width/N, depth/5) [default: 48]. The memory and work estimates are printed first;
    /// the guided run's cost grows about with N⁴.
    #[arg(
        long,
        value_name = "N",
        allow_negative_numbers = true,
        help_heading = "Fluid"
    )]
    pub detail: Option<f32>,
    /// Guiding model [default: multilayer].
    #[arg(long, value_parser = method_parser(), help_heading = "Fluid")]
    pub method: Option<Method>,
    /// The factor α of the SPH viscosity μ = ρ₀ α c d / 10 [default: 0.2].
    #[arg(skip)]
    pub viscosity_factor: Option<f32>,
    /// Step of the multilayer target copies: `support_radius` (the paper's) or `spacing`.
    #[arg(skip)]
    pub layer_step: Option<guiding::LayerStep>,
    /// The guided fluid's box: `model` (each model's own), `open` or `closed`.
    #[arg(skip)]
    pub fluid_box: Option<guiding::FluidBox>,
    /// How the targets move within a frame: `interpolated` or `held` (the paper's).
    #[arg(skip)]
    pub target_motion: Option<guiding::TargetMotion>,
    /// Pressure solver of the guided fluid: dfsph, or wcsph (the paper's) [default: dfsph].
    #[arg(long, value_enum, help_heading = "Fluid")]
    pub solver: Option<Solver>,
    /// Longest SPH step of the guided fluid in seconds; steps are otherwise as long as the
    /// flow's CFL condition allows [default: 0.01].
    #[arg(
        long,
        value_name = "S",
        allow_negative_numbers = true,
        conflicts_with = "iterations_per_frame",
        help_heading = "Fluid"
    )]
    pub max_step: Option<f32>,
    /// The paper's fixed schedule instead of adaptive steps: N guiding iterations per video
    /// frame (the paper's 20 is 0.002 s at 25 fps).
    #[arg(long, value_name = "N", help_heading = "Fluid")]
    pub iterations_per_frame: Option<usize>,
    /// The targets' horizontal velocity: flow (the optical flow, the paper's),
    /// mass-conserving (the linear-wave potential flow of the height change: the water's
    /// orbital velocity under waves, blind to a uniform current) or auto (mass-conserving
    /// when the first frames move as linear waves over still water, else flow) [default: auto].
    #[arg(long, value_parser = velocity_parser(), help_heading = "Fluid")]
    pub velocity: Option<guiding::VelocitySource>,
    /// Offset of the baseline's single layer from ΔH, in metres (with --method nie2019).
    #[arg(long, allow_hyphen_values = true, help_heading = "Fluid")]
    #[serde(skip)]
    pub baseline_offset: Option<f32>,
    /// Time constant (s) of the far field the open sides relax to [default: 0.25].
    #[arg(skip)]
    pub far_field_time: Option<f32>,
    /// Largest number of fluid particles a run may create [default: 5 million].
    #[arg(skip)]
    pub max_particles: Option<usize>,
    /// Longest settling time before guidance, simulated seconds [default: 3].
    #[arg(skip)]
    pub settle_max_time: Option<f32>,
    /// Output folder.
    #[arg(long, required_unless_present = "plan", help_heading = "Output")]
    #[serde(skip)]
    pub out: Option<PathBuf>,
    /// Print what the run would do as one JSON object (frames, frame size, memory estimate in
    /// bytes, threads, particle-steps) and exit without writing anything: for a scheduler
    /// reserving a job's memory and cores.
    #[arg(long, help_heading = "Output")]
    #[serde(skip)]
    pub plan: bool,
    /// Replace an existing output folder (only once the new result is complete).
    #[arg(long, help_heading = "Output")]
    #[serde(skip)]
    pub force: bool,
    /// TOML file with any of the parameters below (flags win).
    #[arg(long, help_heading = "Output")]
    #[serde(skip)]
    pub config: Option<PathBuf>,
    /// Worker threads (all cores by default; results do not depend on it).
    #[arg(long, help_heading = "Output")]
    pub threads: Option<usize>,
    /// Skip the preview images.
    #[arg(
        long = "no-previews",
        num_args = 0,
        default_missing_value = "false",
        help_heading = "Output"
    )]
    pub previews: Option<bool>,
    /// Run even when the memory estimate exceeds what the machine has available (the
    /// command line's global `--allow-large`).
    #[arg(skip)]
    pub allow_large: Option<bool>,
}

/// `--method`: the model's name; the baseline's offset comes from `--baseline-offset`.
fn method_parser() -> impl TypedValueParser<Value = Method> {
    PossibleValuesParser::new([
        PossibleValue::new("multilayer")
            .help("The paper's adaptive multilayer model (open box, generation and extinction)"),
        PossibleValue::new("nie2019").help("The single-layer baseline of Nie et al. 2019"),
    ])
    .map(|name| match name.as_str() {
        "nie2019" => Method::Nie2019 { delta_h: 0.0 },
        _ => Method::Multilayer,
    })
}

/// `--velocity` (the library's [`guiding::VelocitySource`], named as in a config file).
fn velocity_parser() -> impl TypedValueParser<Value = guiding::VelocitySource> {
    use guiding::VelocitySource as V;
    PossibleValuesParser::new([
        PossibleValue::new("flow").help("The optical flow (the paper's)"),
        PossibleValue::new("mass-conserving")
            .help("The linear-wave potential flow of the height change"),
        PossibleValue::new("auto").help(
            "mass-conserving when the first frames move as linear waves over still water, else flow",
        ),
    ])
    .map(|name| match name.as_str() {
        "flow" => V::Flow,
        "mass-conserving" => V::MassConserving,
        _ => V::Auto,
    })
}

impl ReconstructOptions {
    /// The options of a TOML text (unknown keys are errors).
    pub fn from_toml_str(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }

    /// The options of a TOML file, read with the size cap of every text input.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = read_text_capped(path, MAX_TEXT_FILE)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::from_toml_str(&text).with_context(|| format!("invalid config {}", path.display()))
    }

    /// `--out`, which the command line requires unless `--plan` is given.
    pub fn out(&self) -> Result<&Path> {
        self.out.as_deref().context("--out is required")
    }

    /// The configuration these options give, as `fluidrec reconstruct` builds it: the
    /// defaults, under the `--config` file when one is named, under these options; checked.
    pub fn config(&self) -> Result<ReconstructConfig> {
        let mut config = match &self.config {
            Some(path) => ReconstructConfig::from_toml_file(path)?,
            None => ReconstructConfig::default(),
        };
        config.apply(self)?;
        config.validate()?;
        Ok(config)
    }
}

impl ReconstructConfig {
    /// Set what `options` give over what this configuration holds (e.g. the command line's
    /// over a config file's); what they leave absent stays. A value given in one of its two
    /// forms replaces both forms held ([`Self::give_light`] and the other `give_*`).
    pub fn apply(&mut self, options: &ReconstructOptions) -> Result<()> {
        let o = options;
        macro_rules! set {
            ($($field:ident),*) => { $( if let Some(v) = o.$field.clone() { self.$field = v; } )* };
        }
        macro_rules! set_option {
            ($($field:ident),*) => { $( if o.$field.is_some() { self.$field = o.$field.clone(); } )* };
        }
        set!(
            width,
            depth,
            stride,
            downscale,
            parallax,
            ambient,
            level_heights,
            remove_static_tilt,
            specular,
            roughness,
            start,
            solver,
            velocity,
            illumination,
            despeckle,
            lowpass_sigma_px,
            transfer,
            previews,
            viscosity_factor,
            layer_step,
            fluid_box,
            target_motion,
            far_field_time,
            max_particles,
            settle_max_time,
            allow_large
        );
        set_option!(fps, albedo, end, overlap, ground_domain, threads);
        self.give_camera_geometry(o.ground_points.clone(), o.camera.clone());
        self.give_light(o.light, o.sun_azimuth, o.sun_elevation);
        self.give_particle_size(o.spacing, o.detail);
        if let Some((start, end)) = o.frames {
            self.start = start;
            self.end = end;
        }
        if let Some(method) = o.method {
            self.method = match (method, o.baseline_offset) {
                (Method::Nie2019 { .. }, Some(delta_h)) => Method::Nie2019 { delta_h },
                _ => method,
            };
        }
        match (o.baseline_offset, &mut self.method) {
            (Some(off), Method::Nie2019 { delta_h }) => *delta_h = off,
            (Some(_), _) => anyhow::bail!("--baseline-offset needs --method nie2019"),
            (None, _) => {}
        }
        self.give_schedule(o.max_step, o.iterations_per_frame);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        options: ReconstructOptions,
    }

    fn flags(args: &[&str]) -> ReconstructOptions {
        let argv = ["fluidrec", "--out", "o"].iter().chain(args);
        Flags::try_parse_from(argv).unwrap().options
    }

    /// A run's record (`run.json`'s `parameters.config`) reads back as options and gives the
    /// same configuration: the options name every parameter, under its field's name.
    #[test]
    fn a_recorded_configuration_reads_back_as_options() {
        let changed = ReconstructConfig {
            fps: Some(30.0),
            width: 2.5,
            depth: 0.3,
            sun_azimuth: Some(40.0),
            sun_elevation: Some(55.0),
            albedo: Some(0.7),
            level_heights: true,
            remove_static_tilt: true,
            specular: Specular::Off,
            roughness: 0.2,
            ambient: 0.05,
            start: 3,
            end: Some(40),
            stride: 2,
            overlap: Some(4),
            downscale: 2,
            detail: Some(60.0),
            method: Method::Nie2019 { delta_h: -0.015 },
            viscosity_factor: 0.3,
            layer_step: guiding::LayerStep::Spacing,
            fluid_box: guiding::FluidBox::Closed,
            target_motion: guiding::TargetMotion::Held,
            solver: Solver::Wcsph,
            velocity: guiding::VelocitySource::Flow,
            illumination: false,
            lowpass_sigma_px: 0.5,
            despeckle: false,
            threads: Some(2),
            previews: false,
            max_particles: 1000,
            settle_max_time: 1.0,
            iterations_per_frame: Some(20),
            far_field_time: 0.5,
            transfer: "gamma=2.2".into(),
            allow_large: true,
            camera: Some("height=5,tilt=30,fov=60".into()),
            ground_domain: Some("0,0,1,1".into()),
            parallax: false,
            ..ReconstructConfig::default()
        };
        let light_and_points = ReconstructConfig {
            light: Some([0.3, -0.2, 0.9]),
            ground_points: Some("points.csv".into()),
            spacing: Some(0.02),
            max_step: 0.004,
            ..ReconstructConfig::default()
        };
        for config in [ReconstructConfig::default(), changed, light_and_points] {
            let recorded = serde_json::to_value(&config).unwrap();
            let options: ReconstructOptions = serde_json::from_value(recorded).unwrap();
            let mut read = ReconstructConfig::default();
            read.apply(&options).unwrap();
            assert_eq!(read, config);
        }
    }

    /// A flag left out is no value: the file's stays, switches included.
    #[test]
    fn flags_given_win_and_flags_left_out_keep_the_files_values() {
        let file = ReconstructOptions::from_toml_str(
            "illumination = false\nlevel_heights = true\nsun_azimuth = 30.0\n\
             sun_elevation = 40.0\nmethod = { nie2019 = { delta_h = -0.01 } }\n",
        )
        .unwrap();
        let mut c = ReconstructConfig::default();
        c.apply(&file).unwrap();
        let unchanged = c.clone();
        c.apply(&flags(&[])).unwrap();
        assert_eq!(c, unchanged, "no flags change nothing");

        c.apply(&flags(&[
            "--light",
            "0.5,0,0.8",
            "--baseline-offset",
            "-0.02",
        ]))
        .unwrap();
        assert_eq!(
            (c.light, c.sun_azimuth, c.sun_elevation),
            (Some([0.5, 0.0, 0.8]), None, None)
        );
        assert_eq!(c.method, Method::Nie2019 { delta_h: -0.02 });
        assert!(!c.illumination && c.level_heights);

        let mut d = ReconstructConfig::default();
        d.apply(&flags(&[
            "--no-illumination",
            "--no-despeckle",
            "--no-parallax",
            "--no-previews",
            "--level-heights",
            "--remove-static-tilt",
            "--lowpass",
            "0.7",
            "--frames",
            "2..9",
            "--method",
            "nie2019",
            "--velocity",
            "mass-conserving",
        ]))
        .unwrap();
        assert!(!d.illumination && !d.despeckle && !d.parallax && !d.previews);
        assert!(d.level_heights && d.remove_static_tilt);
        assert_eq!((d.lowpass_sigma_px, d.start, d.end), (0.7, 2, Some(9)));
        assert_eq!(d.method, Method::Nie2019 { delta_h: 0.0 });
        assert_eq!(d.velocity, guiding::VelocitySource::MassConserving);

        let e = ReconstructConfig::default()
            .apply(&flags(&["--baseline-offset", "0.01"]))
            .unwrap_err();
        assert!(e.to_string().contains("needs --method nie2019"), "{e}");
        assert!(ReconstructOptions::from_toml_str("frames = \"1..2\"\n").is_err());
        assert!(ReconstructOptions::from_toml_str("lowpass = 1.0\n").is_err());
    }

    /// Both forms of a camera geometry in one file are refused, not one silently kept.
    #[test]
    fn both_camera_geometries_in_one_layer_are_refused() {
        let c = ReconstructConfig::from_toml_str(
            "ground_points = \"g.csv\"\ncamera = \"height=5,tilt=30,fov=60\"\n",
        )
        .unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains("either as --ground-points"), "{e}");
    }
}
