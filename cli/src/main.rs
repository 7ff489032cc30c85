//! `fluidrec`: monocular water video → guided 3D SPH fluid volume.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use fluidrec::pipeline::{
    Progress, ReconstructConfig, ReconstructOptions, SimulateConfig, demo, reconstruct, simulate,
    targets_only,
};
use indicatif::{ProgressBar, ProgressStyle};
use sfs::synthetic::SyntheticVideo;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod edit_command;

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
        common: ReconstructOptions,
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
        #[arg(long, default_value = "176x144", value_parser = fluidrec::parse::size)]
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
        common: ReconstructOptions,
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

/// The configuration of `reconstruct` and `targets`: their options with the global
/// `--allow-large` (which only turns it on: a config file's `allow_large = true` stays).
fn config_of(options: &ReconstructOptions, allow_large: bool) -> Result<ReconstructConfig> {
    let mut config = options.config()?;
    config.allow_large |= allow_large;
    Ok(config)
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
            let plan = fluidrec::pipeline::plan(&input, &config_of(&common, cli.allow_large)?)?;
            println!("{}", serde_json::to_string(&plan)?);
        }
        Command::Reconstruct { input, common } => {
            let (config, out) = (config_of(&common, cli.allow_large)?, common.out()?);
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
            let (config, out) = (config_of(&common, cli.allow_large)?, common.out()?);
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
