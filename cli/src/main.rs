//! `fluidrec`: monocular water video → guided 3D SPH fluid volume.

use anyhow::Result;
use clap::{Parser, Subcommand};
use fluidrec::pipeline::{DamBreakConfig, dam_break};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "fluidrec",
    version,
    about = "Monocular water video to a guided 3D SPH fluid volume"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// No progress bars.
    #[arg(long, global = true)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in demo scene (a dam break) and write PLY frames.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Replace an existing output folder.
        #[arg(long)]
        force: bool,
        /// Frames to write (25 per simulated second).
        #[arg(long, default_value_t = 50)]
        frames: usize,
        /// Particle spacing in metres.
        #[arg(long, default_value_t = 0.03)]
        spacing: f32,
    },
}

fn progress_bar(quiet: bool, total: usize, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>10} [{bar:30}] {pos}/{len} frames, {per_sec}, ETA {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo {
            out,
            force,
            frames,
            spacing,
        } => {
            let config = DamBreakConfig {
                frames,
                spacing,
                ..DamBreakConfig::default()
            };
            config.validate()?;
            let bar = progress_bar(cli.quiet, frames, "simulate");
            let summary = dam_break(&config, &out, force, |done, _| {
                bar.set_position(done as u64)
            })?;
            bar.finish_and_clear();
            if !cli.quiet {
                println!(
                    "dam break: {} particles, {} frames in {:.1} s",
                    summary.particle_counts.first().copied().unwrap_or(0),
                    frames,
                    summary.simulate_seconds
                );
                println!(
                    "results: {} (fluid/NNNN.ply, run.json)",
                    summary.out.display()
                );
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
