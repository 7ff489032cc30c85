//! fluidrec's developer tasks, run as `cargo xtask <task>` (the alias in `.cargo/config.toml`
//! builds this crate in release).
//!
//! - `cargo xtask bench sph [--particles N]... [--seconds S]`: our WCSPH against salva3d's
//!   DFSPH on the same dam break ([`bench_sph`]); writes `target/bench/sph.{md,csv}`.
//! - `cargo xtask validate [--quick] [--out DIR]`: the reconstruction against synthetic
//!   ground truth, the paper's Table 1 and Figs. 9–11 as a report ([`validate`]); writes
//!   `target/validation/report.md` with CSV files and PNG plots. `--quick` is CI's gate.
//! - `cargo xtask bench pipeline [--size 352x288] [--frames 250]`: the whole `reconstruct`
//!   on a rendered video, seconds per stage ([`bench_pipeline`]); writes `target/bench/pipeline-<solver>.md`.

mod bench_pipeline;
mod bench_sph;
mod validate;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "xtask", about = "fluidrec's developer tasks")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Benchmarks; results go to target/bench/.
    Bench {
        #[command(subcommand)]
        which: Bench,
    },
    /// Reconstruct synthetic ground-truth videos and report the errors (paper §7.2–7.3).
    Validate(validate::Args),
}

#[derive(Debug, Subcommand)]
enum Bench {
    /// sph-core WCSPH vs salva3d 0.11 DFSPH on one dam-break block, side by side.
    Sph(bench_sph::Args),
    /// `fluidrec reconstruct` on a rendered 352×288 × 250-frame video, seconds per stage.
    Pipeline(bench_pipeline::Args),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.task {
        Task::Bench { which } => match which {
            Bench::Sph(args) => bench_sph::run(&args, &bench_dir()),
            Bench::Pipeline(args) => bench_pipeline::run(&args, &bench_dir()),
        },
        Task::Validate(args) => validate::run(&args, &target_dir().join("validation")),
    }
}

/// `<target dir>/bench`.
fn bench_dir() -> PathBuf {
    target_dir().join("bench")
}

/// `CARGO_TARGET_DIR` when set, else the workspace's `target/`.
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"))
}

fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}
