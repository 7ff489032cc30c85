//! `fluidrec`: monocular water video → guided 3D SPH fluid volume.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use fluidrec::pipeline::{
    Method, Progress, ReconstructConfig, SimulateConfig, demo, reconstruct, simulate, targets_only,
};
use indicatif::{ProgressBar, ProgressStyle};
use sfs::synthetic::SyntheticVideo;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod edit_command;
mod parse;

#[derive(Parser)]
#[command(
    name = "fluidrec",
    version,
    about = "Monocular water video to a guided 3D SPH fluid volume"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// No progress bars and no summary (memory estimates and warnings are still shown).
    #[arg(long, global = true, help_heading = "Output")]
    quiet: bool,
    /// Run even when the memory estimate printed before the heavy part exceeds the memory
    /// this machine has available (the run may then be killed by the system).
    #[arg(long, global = true, help_heading = "Output")]
    allow_large: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Video (file, folder of frames or one image) → heights, target particles and guided
    /// fluid, with previews.
    Reconstruct {
        /// A video file (needs a system ffmpeg), a folder of images or one image.
        input: PathBuf,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Render the built-in synthetic wave video, reconstruct it and report the accuracy.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
        /// Frames to render.
        #[arg(long, default_value_t = 50)]
        frames: usize,
        /// Frame size in pixels, COLSxROWS.
        #[arg(long, default_value = "176x144", value_parser = parse::size)]
        size: (usize, usize),
        /// Fluid particle spacing (m); default from the frame size.
        #[arg(long)]
        spacing: Option<f32>,
        /// Worker threads (all cores by default).
        #[arg(long)]
        threads: Option<usize>,
        /// Estimate the light from the frames instead of using the one they were rendered
        /// with (the estimate's tilt sign is a prior that a few-wave scene can defeat).
        #[arg(long)]
        estimate_light: bool,
    },
    /// Video → target particles only (no fluid); `simulate --targets` makes the fluid.
    Targets {
        /// A video file, a folder of images or one image.
        input: PathBuf,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Select, extract and fuse features of target particles (paper §6).
    Edit {
        #[command(subcommand)]
        cmd: edit_command::EditCommand,
    },
    /// Surface meshes of a result's fluid (OBJ and PLY per frame, splashsurf_lib).
    Mesh {
        /// Result folder with fluid/NNNN.ply.
        dir: PathBuf,
        /// Also write the particles as BGEO (Houdini).
        #[arg(long)]
        bgeo: bool,
        /// Marching-cubes cell size in particle spacings (0.1 to 4).
        #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
        cube_size: f32,
        /// Up axis of every written file (default: each format in its tool's convention,
        /// OBJ and BGEO y-up, PLY and VTK z-up).
        #[arg(long, value_name = "z|y")]
        up: Option<fluidrec::export::Up>,
        /// Replace existing mesh/ (and bgeo/) folders.
        #[arg(long)]
        force: bool,
    },
    /// Target particles of a result folder (e.g. an edited one) → guided fluid.
    Simulate {
        /// Result folder with run.json and targets/NNNN.ply.
        #[arg(long)]
        targets: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
        /// TOML file listing obstacles (`[[obstacle]]` with `shape = "box" | "ball" | "mesh"`).
        #[arg(long)]
        obstacles: Option<PathBuf>,
        /// A different still-water depth (m).
        #[arg(long)]
        depth: Option<f32>,
        /// Worker threads.
        #[arg(long)]
        threads: Option<usize>,
        /// Skip the preview images.
        #[arg(long)]
        no_previews: bool,
    },
    /// Join the chunks of one long video (`reconstruct --frames A..B --overlap K`) into one
    /// result folder in the usual layout, frames numbered as in the video.
    Stitch {
        /// The chunks' result folders, in any order.
        #[arg(required = true)]
        chunks: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output folder (only once the new result is complete).
        #[arg(long)]
        force: bool,
    },
}

#[derive(Copy, Clone, PartialEq, Eq, ValueEnum)]
enum MethodArg {
    /// The paper's adaptive multilayer model (open box, generation and extinction).
    Multilayer,
    /// The single-layer baseline of Nie et al. 2019.
    Nie2019,
}

/// `--velocity` (the library's [`guiding::VelocitySource`]).
#[derive(Clone, Copy, ValueEnum)]
enum VelocityArg {
    /// The optical flow (the paper's).
    Flow,
    /// The linear-wave potential flow of the height change.
    MassConserving,
    /// mass-conserving when the first frames move as linear waves over still water, else flow.
    Auto,
}

/// Options shared by `reconstruct` and `targets`; each can also be set in `--config`.
#[derive(Args)]
struct CommonArgs {
    /// Frames per second of the video, before --stride [default: a video file's own rate,
    /// else 25].
    #[arg(long, allow_negative_numbers = true, help_heading = "Input")]
    fps: Option<f32>,
    /// Frame range START..END (0-based, END exclusive; either side may be empty).
    #[arg(long, value_parser = parse::frame_range, help_heading = "Input")]
    frames: Option<(usize, Option<usize>)>,
    /// Keep every N-th frame [default: 1].
    #[arg(long, help_heading = "Input")]
    stride: Option<usize>,
    /// With --frames A..B: this run is one chunk of a longer video, for `fluidrec stitch`. The
    /// fluid is guided from K kept frames before A (dropped from the output), and the passes
    /// over the whole sequence (illumination, light, albedo offset, velocity choice) read the
    /// whole video, so the chunk's heights are the single run's.
    #[arg(long, value_name = "K", help_heading = "Input")]
    overlap: Option<usize>,
    /// Average N×N pixel blocks of every frame before anything else (linear light), e.g. 2
    /// for 1080p or 4 for 4K video: shape from shading's memory and time grow with the pixel
    /// count, while the fluid carries ~48 particles across [default: 1].
    #[arg(long, value_name = "N", help_heading = "Input")]
    downscale: Option<usize>,
    /// Do not correct uneven illumination.
    #[arg(long, help_heading = "Input")]
    no_illumination: bool,
    /// Keep isolated outliers (foam specks, glints, dead pixels) instead of replacing them by
    /// their 5×5 median.
    #[arg(long, help_heading = "Input")]
    no_despeckle: bool,
    /// σ in pixels of the Gaussian low-pass (0 = off) [default: 1.5].
    #[arg(long, allow_negative_numbers = true, help_heading = "Input")]
    lowpass: Option<f32>,
    /// Transfer curve of the frames: auto (from the file; untagged 8-bit is sRGB), srgb,
    /// bt709, hlg, linear or gamma=G [default: auto].
    #[arg(long, value_name = "CURVE", help_heading = "Input")]
    transfer: Option<String>,
    /// Frames filmed at an angle: a CSV (u,v,x,y per line: pixels from the top-left corner,
    /// then metres on the water) or TOML file of 4+ image points and their ground positions;
    /// the frames are rectified onto a metric top view.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "camera",
        help_heading = "Light and camera"
    )]
    ground_points: Option<PathBuf>,
    /// Frames filmed at an angle, from the camera's pose:
    /// height=M,tilt=DEG[,heading=DEG],fov=DEG (or focal=PX); tilt from vertical, heading a
    /// compass bearing (0 = the ground's +y), fov horizontal.
    #[arg(long, value_name = "SPEC", help_heading = "Light and camera")]
    camera: Option<String>,
    /// With a camera geometry, the ground rectangle X0,Y0,X1,Y1 in metres to reconstruct
    /// [default: the largest the camera sees with pixel footprints within 2× of the finest].
    #[arg(
        long,
        value_name = "X0,Y0,X1,Y1",
        allow_hyphen_values = true,
        help_heading = "Light and camera"
    )]
    ground_domain: Option<String>,
    /// With a camera geometry, keep the heights where the rectified frame shows them instead
    /// of moving them to where the camera's rays met the surface.
    #[arg(long, help_heading = "Light and camera")]
    no_parallax: bool,
    /// Direction towards the light, LX,LY,LZ (z up); estimated when absent.
    #[arg(long, value_parser = parse::floats::<3>, allow_hyphen_values = true, help_heading = "Light and camera")]
    light: Option<[f32; 3]>,
    /// Sun azimuth in the image, degrees (0 = light from the right, 90 = from the top of the
    /// image; with a camera geometry, from the ground's +x towards +y, e.g. east and north);
    /// with --sun-elevation, instead of --light.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "DEG",
        help_heading = "Light and camera"
    )]
    sun_azimuth: Option<f32>,
    /// Sun elevation above the horizon, degrees (1–90); with --sun-azimuth, or alone when only
    /// it is known (from the time and place of filming): the azimuth is then estimated from
    /// the frames, and glossy water's specular lobe read as with the sun given.
    #[arg(long, value_name = "DEG", help_heading = "Light and camera")]
    sun_elevation: Option<f32>,
    /// Surface albedo (the shading's gain; the video's static offset is fitted with it);
    /// calibrated per frame when absent.
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    albedo: Option<f32>,
    /// Remove each frame's best-fit plane from its heights (for frames much wider than their
    /// waves that show a ramp along the light's direction).
    #[arg(long, help_heading = "Light and camera")]
    level_heights: bool,
    /// Remove a plane that stays the same in every frame's heights (the static part of the
    /// time-mean heights' plane: water cannot hold a tilt), for clips of several wave
    /// periods.
    #[arg(long, help_heading = "Light and camera")]
    remove_static_tilt: bool,
    /// Glossy water reflecting the sun (with the sun given): auto reads the specular lobe from
    /// the frames when they show one and solves under its effective light, on always, off
    /// never (a matte body) [default: auto].
    #[arg(long, value_enum, help_heading = "Light and camera")]
    specular: Option<fluidrec::pipeline::Specular>,
    /// GGX roughness of the water's specular lobe, 0.01–1 [default: 0.45].
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    roughness: Option<f32>,
    /// Ambient (sky) light in linear image units (0–0.9), subtracted before shape from
    /// shading [default: 0].
    #[arg(long, allow_negative_numbers = true, help_heading = "Light and camera")]
    ambient: Option<f32>,
    /// Domain width of a frame in metres [default: 1.0; with a camera geometry, set by it].
    #[arg(long, allow_negative_numbers = true, help_heading = "Fluid")]
    width: Option<f32>,
    /// Still-water depth in metres [default: 0.1].
    #[arg(long, allow_negative_numbers = true, help_heading = "Fluid")]
    depth: Option<f32>,
    /// Fluid particle spacing in metres [default: min(width/48, depth/5)].
    #[arg(
        long,
        allow_negative_numbers = true,
        conflicts_with = "detail",
        help_heading = "Fluid"
    )]
    spacing: Option<f32>,
    /// Particles across the frame width instead of --spacing: the spacing becomes
    /// min(width/N, depth/5) [default: 48]. The memory and work estimates are printed first;
    /// the guided run's cost grows about with N⁴.
    #[arg(
        long,
        value_name = "N",
        allow_negative_numbers = true,
        help_heading = "Fluid"
    )]
    detail: Option<f32>,
    /// Guiding model [default: multilayer].
    #[arg(long, value_enum, help_heading = "Fluid")]
    method: Option<MethodArg>,
    /// Pressure solver of the guided fluid: dfsph, or wcsph (the paper's) [default: dfsph].
    #[arg(long, value_enum, help_heading = "Fluid")]
    solver: Option<fluidrec::pipeline::Solver>,
    /// Longest SPH step of the guided fluid in seconds; steps are otherwise as long as the
    /// flow's CFL condition allows [default: 0.01].
    #[arg(
        long,
        value_name = "S",
        allow_negative_numbers = true,
        conflicts_with = "iterations_per_frame",
        help_heading = "Fluid"
    )]
    max_step: Option<f32>,
    /// The paper's fixed schedule instead of adaptive steps: N guiding iterations per video
    /// frame (the paper's 20 is 0.002 s at 25 fps).
    #[arg(long, value_name = "N", help_heading = "Fluid")]
    iterations_per_frame: Option<usize>,
    /// The targets' horizontal velocity: flow (the optical flow, the paper's),
    /// mass-conserving (the linear-wave potential flow of the height change: the water's
    /// orbital velocity under waves, blind to a uniform current) or auto (mass-conserving
    /// when the first frames move as linear waves over still water, else flow) [default: auto].
    #[arg(long, value_enum, help_heading = "Fluid")]
    velocity: Option<VelocityArg>,
    /// Offset of the baseline's single layer from ΔH, in metres (with --method nie2019).
    #[arg(long, allow_hyphen_values = true, help_heading = "Fluid")]
    baseline_offset: Option<f32>,
    /// Output folder.
    #[arg(long, required_unless_present = "plan", help_heading = "Output")]
    out: Option<PathBuf>,
    /// Print what the run would do as one JSON object (frames, frame size, memory estimate in
    /// bytes, threads, particle-steps) and exit without writing anything: for a scheduler
    /// reserving a job's memory and cores.
    #[arg(long, help_heading = "Output")]
    plan: bool,
    /// Replace an existing output folder (only once the new result is complete).
    #[arg(long, help_heading = "Output")]
    force: bool,
    /// TOML file with any of the parameters below (flags win).
    #[arg(long, help_heading = "Output")]
    config: Option<PathBuf>,
    /// Worker threads (all cores by default; results do not depend on it).
    #[arg(long, help_heading = "Output")]
    threads: Option<usize>,
    /// Skip the preview images.
    #[arg(long, help_heading = "Output")]
    no_previews: bool,
}

impl CommonArgs {
    /// `--out`, which clap requires unless `--plan` is given.
    fn out(&self) -> Result<&Path> {
        self.out.as_deref().context("--out is required")
    }

    fn config(&self, allow_large: bool) -> Result<ReconstructConfig> {
        let mut c = match &self.config {
            Some(path) => ReconstructConfig::from_toml_file(path)?,
            None => ReconstructConfig::default(),
        };
        macro_rules! set {
            ($($field:ident),*) => { $( if let Some(v) = self.$field { c.$field = v; } )* };
        }
        set!(width, depth, stride, downscale);
        c.give_camera_geometry(self.ground_points.clone(), self.camera.clone());
        if self.ground_domain.is_some() {
            c.ground_domain = self.ground_domain.clone();
        }
        if self.no_parallax {
            c.parallax = false;
        }
        if self.fps.is_some() {
            c.fps = self.fps;
        }
        if self.albedo.is_some() {
            c.albedo = self.albedo;
        }
        if let Some(a) = self.ambient {
            c.ambient = a;
        }
        if self.level_heights {
            c.level_heights = true;
        }
        if self.remove_static_tilt {
            c.remove_static_tilt = true;
        }
        if let Some(sp) = self.specular {
            c.specular = sp;
        }
        if let Some(r) = self.roughness {
            c.roughness = r;
        }
        c.give_light(self.light, self.sun_azimuth, self.sun_elevation);
        c.give_particle_size(self.spacing, self.detail);
        if let Some((start, end)) = self.frames {
            c.start = start;
            c.end = end;
        }
        if self.overlap.is_some() {
            c.overlap = self.overlap;
        }
        match self.method {
            Some(MethodArg::Multilayer) => c.method = Method::Multilayer,
            Some(MethodArg::Nie2019) => {
                c.method = Method::Nie2019 {
                    delta_h: self.baseline_offset.unwrap_or(0.0),
                }
            }
            None => {}
        }
        if let (Some(off), Method::Nie2019 { delta_h }) = (self.baseline_offset, &mut c.method) {
            *delta_h = off;
        } else if self.baseline_offset.is_some() {
            anyhow::bail!("--baseline-offset needs --method nie2019");
        }
        if let Some(solver) = self.solver {
            c.solver = solver;
        }
        c.give_schedule(self.max_step, self.iterations_per_frame);
        match self.velocity {
            Some(VelocityArg::Flow) => c.velocity = guiding::VelocitySource::Flow,
            Some(VelocityArg::MassConserving) => {
                c.velocity = guiding::VelocitySource::MassConserving
            }
            Some(VelocityArg::Auto) => c.velocity = guiding::VelocitySource::Auto,
            None => {}
        }
        if self.no_illumination {
            c.illumination = false;
        }
        if self.no_despeckle {
            c.despeckle = false;
        }
        if let Some(s) = self.lowpass {
            c.lowpass_sigma_px = s;
        }
        if let Some(t) = &self.transfer {
            c.transfer = t.clone();
        }
        if self.threads.is_some() {
            c.threads = self.threads;
        }
        if self.no_previews {
            c.previews = false;
        }
        c.allow_large |= allow_large;
        c.validate()?;
        Ok(c)
    }
}

/// Progress bars, one per stage.
struct Bars {
    quiet: bool,
    bar: Option<ProgressBar>,
}

impl Bars {
    fn new(quiet: bool) -> Self {
        Self { quiet, bar: None }
    }

    fn update(&mut self, p: Progress<'_>) {
        if let Progress::Note(text) = &p {
            // Estimates and warnings are shown even with --quiet: they are what a script's
            // log needs when a run is refused or its light is a guess.
            match &self.bar {
                Some(b) => b.suspend(|| eprintln!("{text}")),
                None => eprintln!("{text}"),
            }
            return;
        }
        if self.quiet {
            return;
        }
        match p {
            Progress::Stage { name, total } => {
                if let Some(b) = self.bar.take() {
                    b.finish();
                }
                let bar = if total > 1 {
                    let b = ProgressBar::new(total as u64);
                    b.set_style(
                        ProgressStyle::with_template(
                            "{msg:>18} [{bar:30}] {pos}/{len} frames, {per_sec}, ETA {eta}",
                        )
                        .expect("valid template")
                        .progress_chars("=> "),
                    );
                    b
                } else {
                    let b = ProgressBar::new_spinner();
                    b.set_style(
                        ProgressStyle::with_template("{msg:>18} {spinner} {elapsed}")
                            .expect("valid template"),
                    );
                    b.enable_steady_tick(std::time::Duration::from_millis(200));
                    b
                };
                bar.set_message(name.to_string());
                self.bar = Some(bar);
            }
            Progress::Advance { done } => {
                if let Some(b) = &self.bar {
                    b.set_position(done as u64);
                }
            }
            Progress::Note(_) => {}
        }
    }

    fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
    }
}

fn summary(quiet: bool, out: &Path, m: &fluidrec::manifest::RunManifest) {
    if quiet {
        return;
    }
    let total: f64 = m.timings.values().sum();
    println!(
        "{} frames of {}×{} in {total:.1} s; {} fluid particles at the end (spacing {} m)",
        m.input.frames,
        m.input.cols,
        m.input.rows,
        m.frames.last().map_or(0, |f| f.fluid_particles),
        m.particles.spacing
    );
    for (stage, s) in &m.timings {
        println!("  {stage:>18}: {s:7.2} s");
    }
    if let Some(l) = &m.light {
        println!(
            "light: slant {:.1}°, tilt {:.1}° ({}), albedo {:.3}",
            l.slant_deg,
            l.tilt_deg,
            if l.estimated { "estimated" } else { "given" },
            l.albedo
        );
    }
    println!("results: {}", out.display());
    if m.outputs.contains_key("preview") {
        println!(
            "preview: {}",
            out.join("preview").join("index.html").display()
        );
    }
}

fn run(cli: Cli) -> Result<()> {
    let quiet = cli.quiet;
    let mut bars = Bars::new(quiet);
    match cli.command {
        Command::Reconstruct { input, common } | Command::Targets { input, common }
            if common.plan =>
        {
            let plan = fluidrec::pipeline::plan(&input, &common.config(cli.allow_large)?)?;
            println!("{}", serde_json::to_string(&plan)?);
        }
        Command::Reconstruct { input, common } => {
            let (config, out) = (common.config(cli.allow_large)?, common.out()?);
            let m = reconstruct(&input, &config, out, common.force, &mut |p| bars.update(p))?;
            bars.finish();
            summary(quiet, out, &m);
        }
        Command::Stitch { chunks, out, force } => {
            let s = fluidrec::stitch::stitch(&chunks, &out, force)?;
            if !quiet {
                println!(
                    "{} frames from {} chunks; the first frame after each seam: {}",
                    s.manifest.input.frames,
                    chunks.len(),
                    if s.seams.is_empty() {
                        "none".to_string()
                    } else {
                        s.seams
                            .iter()
                            .map(|k| k.to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    }
                );
                println!("results: {}", out.display());
            }
        }
        Command::Targets { input, common } => {
            let (config, out) = (common.config(cli.allow_large)?, common.out()?);
            let m = targets_only(&input, &config, out, common.force, &mut |p| bars.update(p))?;
            bars.finish();
            summary(quiet, out, &m);
        }
        Command::Demo {
            out,
            force,
            frames,
            size,
            spacing,
            threads,
            estimate_light,
        } => {
            let video = SyntheticVideo {
                cols: size.0,
                rows: size.1,
                frames,
                ..SyntheticVideo::default()
            };
            let config = ReconstructConfig {
                spacing,
                threads,
                light: (!estimate_light).then(|| video.light.direction()),
                albedo: (!estimate_light).then_some(video.albedo),
                allow_large: cli.allow_large,
                ..ReconstructConfig::default()
            };
            let (m, acc) = demo(&video, &config, &out, force, &mut |p| bars.update(p))?;
            bars.finish();
            summary(quiet, &out, &m);
            if !quiet {
                println!(
                    "accuracy against the true heights (wave std {:.4} m): SfS RMSE {:.4} m \
                     ({:.2} std); fluid surface RMSE {:.4} m ({:.4} m = {:.2} std with the \
                     settled level's offset {:+.4} m removed; frames after the first {}); {} pixels without fluid",
                    acc.wave_std,
                    acc.sfs_rmse,
                    acc.sfs_rmse / acc.wave_std,
                    acc.surface_rmse,
                    acc.surface_rmse_offset_removed,
                    acc.surface_rmse_offset_removed / acc.wave_std,
                    acc.surface_offset,
                    acc.warmup_frames,
                    acc.surface_holes
                );
            }
        }
        Command::Edit { cmd } => edit_command::run_edit(&cmd, quiet)?,
        Command::Mesh {
            dir,
            bgeo,
            cube_size,
            up,
            force,
        } => {
            let mut params = fluidrec::mesh::MeshParams {
                bgeo,
                cube_size,
                ..Default::default()
            };
            if let Some(up) = up {
                params = params.with_up(up);
            }
            let summary =
                fluidrec::mesh::mesh_folder(&dir, &params, force, &mut |p| bars.update(p))?;
            bars.finish();
            if !quiet {
                let total: usize = summary.triangles.iter().sum();
                println!(
                    "{} meshes ({} triangles on average) in {}",
                    summary.frames,
                    total / summary.frames.max(1),
                    dir.join("mesh").display()
                );
            }
        }
        Command::Simulate {
            targets,
            out,
            force,
            obstacles,
            depth,
            threads,
            no_previews,
        } => {
            let input_files = obstacles
                .as_deref()
                .map(fluidrec::obstacles::obstacle_files);
            let obstacles = match &obstacles {
                Some(path) => fluidrec::obstacles::load_obstacles(path)
                    .with_context(|| format!("cannot load obstacles from {}", path.display()))?,
                None => Vec::new(),
            };
            for (k, o) in obstacles.iter().enumerate() {
                if let Some(repair) = o.mesh_repair().filter(|r| !r.is_empty()) {
                    eprintln!("note: obstacle {} (a mesh) repaired: {repair}", k + 1);
                }
            }
            let config = SimulateConfig {
                obstacles,
                depth,
                threads,
                previews: !no_previews,
                allow_large: cli.allow_large,
                input_files: input_files.transpose()?.unwrap_or_default(),
            };
            let m = simulate(&targets, &config, &out, force, &mut |p| bars.update(p))?;
            bars.finish();
            summary(quiet, &out, &m);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    fluidrec::cleanup::install();
    let cli = Cli::parse();
    if std::env::var_os(fluidrec::cleanup::PANIC_VAR).is_some() {
        fluidrec::cleanup::panic_in_every_worker();
    }
    // A panic is a bug; the hook has printed it once. Unwinding here runs the output folders'
    // drops, so an unfinished result is removed as on any error.
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli)));
    fluidrec::cleanup::wait_if_interrupted();
    match outcome {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
        Err(_) => ExitCode::from(101),
    }
}
