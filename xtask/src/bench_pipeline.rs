//! `cargo xtask bench pipeline`: time `fluidrec reconstruct` on a rendered video of the
//! paper's DynTex size (352×288, 250 frames) and report seconds per stage.
//!
//! The frames are the built-in synthetic waves (`sfs::synthetic`), written as PNGs into a
//! folder first (not timed); the timed run reads them back like any user input, with every
//! default (light estimated, default spacing, previews on).

use anyhow::{Context, Result};
use fluidrec::pipeline::{Progress, ReconstructConfig, reconstruct};
use sfs::synthetic::SyntheticVideo;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// Options of `bench pipeline`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Frame size COLSxROWS.
    #[arg(long, default_value = "352x288")]
    size: String,
    /// Number of frames.
    #[arg(long, default_value_t = 250)]
    frames: usize,
    /// Particle spacing (m); the pipeline's default when absent.
    #[arg(long)]
    spacing: Option<f32>,
    /// Pressure solver of the guided run: dfsph (default, the pipeline's) or wcsph.
    #[arg(long, value_enum, default_value = "dfsph")]
    solver: fluidrec::pipeline::Solver,
    /// Another `fluidrec` binary (e.g. the previous commit's) to run on the same frames with
    /// the same options, right after this tree's run, so both are timed on the same day.
    #[arg(long, value_name = "BINARY")]
    against: Option<std::path::PathBuf>,
}

/// Run the benchmark; writes `<dir>/pipeline-<solver>.md`.
pub fn run(args: &Args, dir: &Path) -> Result<()> {
    let (cols, rows) = args
        .size
        .split_once('x')
        .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        .context("--size must be COLSxROWS")?;
    let video = SyntheticVideo {
        cols,
        rows,
        frames: args.frames,
        ..SyntheticVideo::default()
    };
    std::fs::create_dir_all(dir)?;
    let frames_dir = dir.join(format!("pipeline-frames-{cols}x{rows}-{}", args.frames));
    if !frames_dir
        .join(format!("{:04}.png", args.frames - 1))
        .exists()
    {
        std::fs::create_dir_all(&frames_dir)?;
        println!("rendering {} frames of {cols}×{rows}…", args.frames);
        for k in 0..args.frames {
            sfs::save_png(&video.frame(k), &frames_dir.join(format!("{k:04}.png")))?;
        }
    }
    let config = ReconstructConfig {
        fps: Some(video.fps),
        width: video.width,
        depth: video.depth,
        spacing: args.spacing,
        solver: args.solver,
        ..ReconstructConfig::default()
    };
    let out = dir.join(format!("pipeline-run-{:?}", args.solver).to_lowercase());
    let start = Instant::now();
    let mut last_stage = String::new();
    let manifest = reconstruct(&frames_dir, &config, &out, true, &mut |p| {
        if let Progress::Stage { name, .. } = p
            && name != last_stage
        {
            println!("  {:>7.1} s  {name}", start.elapsed().as_secs_f64());
            last_stage = name.to_string();
        }
    })?;
    let total = start.elapsed().as_secs_f64();
    let mut md = String::new();
    writeln!(
        md,
        "# `fluidrec reconstruct` on {cols}×{rows} × {} frames\n",
        args.frames
    )?;
    writeln!(
        md,
        "spacing {} m, {} target sites, {} fluid particles at the end; {} threads; solver {:?}\n",
        manifest.particles.spacing,
        manifest.particles.sites[0] * manifest.particles.sites[1],
        manifest.frames.last().map_or(0, |f| f.fluid_particles),
        rayon::current_num_threads(),
        args.solver
    )?;
    writeln!(md, "| stage | seconds |\n|---|---|")?;
    for (stage, s) in &manifest.timings {
        writeln!(md, "| {stage} | {s:.1} |")?;
    }
    writeln!(
        md,
        "| **total (wall clock, with reading)** | **{total:.1}** |"
    )?;
    writeln!(
        md,
        "\nThe paper: 220 s per DynTex video (C++ and CUDA). Floor here: 300 s."
    )?;
    if let Some(other) = &args.against {
        let other_out = dir.join("pipeline-run-against");
        let mut command = std::process::Command::new(other);
        command
            .arg("reconstruct")
            .arg(&frames_dir)
            .arg("--out")
            .arg(&other_out)
            .args(["--force", "--quiet"])
            .args(["--fps", &video.fps.to_string()])
            .args(["--width", &video.width.to_string()])
            .args(["--depth", &video.depth.to_string()])
            .args(["--solver", &format!("{:?}", args.solver).to_lowercase()]);
        if let Some(d) = args.spacing {
            command.args(["--spacing", &d.to_string()]);
        }
        let started = Instant::now();
        let status = command
            .status()
            .with_context(|| format!("cannot run {}", other.display()))?;
        let other_total = started.elapsed().as_secs_f64();
        anyhow::ensure!(status.success(), "{} failed: {status}", other.display());
        let other_manifest = fluidrec::manifest::RunManifest::read(&other_out)?;
        let guide = |m: &fluidrec::manifest::RunManifest| {
            let steps: usize = m.frames.iter().map(|f| f.steps).sum();
            (
                m.timings.get("guide").copied().unwrap_or(f64::NAN),
                steps as f64 / m.frames.len().max(1) as f64,
            )
        };
        let ((g_this, s_this), (g_other, s_other)) = (guide(&manifest), guide(&other_manifest));
        writeln!(
            md,
            "\n## Side by side, one after the other\n\n| binary | total (s) | guide (s) | SPH \
             steps per frame |\n|---|---|---|---|\n| this tree | {total:.1} | {g_this:.1} | \
             {s_this:.1} |\n| `{}` | {other_total:.1} | {g_other:.1} | {s_other:.1} |\n\n\
             Speed-up, end to end: {:.2}×.",
            other.display(),
            other_total / total
        )?;
    }
    std::fs::write(
        dir.join(format!("pipeline-{:?}.md", args.solver).to_lowercase()),
        &md,
    )?;
    print!("{md}");
    Ok(())
}
