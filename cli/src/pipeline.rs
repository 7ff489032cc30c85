//! The runs behind the subcommands, as library calls with a progress callback.

use crate::output::OutputDir;
use crate::ply::{PlyParticles, write_ply};
use anyhow::{Context, Result, ensure};
use serde::Serialize;
use sph_core::{Domain, Real, SideWalls, Simulation, Vec3, WcsphParams, lattice_block};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The built-in dam-break scene: a water block at one end of a closed tank.
#[derive(Debug, Clone, Serialize)]
pub struct DamBreakConfig {
    /// Particle spacing (m).
    pub spacing: Real,
    /// Block size in particles (x, y, z).
    pub block: [usize; 3],
    /// Tank length as a multiple of the block's length.
    pub tank_length_factor: Real,
    /// Frames to write.
    pub frames: usize,
    /// Frames per second of simulated time.
    pub fps: Real,
    /// Largest time step (s).
    pub max_dt: Real,
}

impl Default for DamBreakConfig {
    fn default() -> Self {
        Self {
            spacing: 0.03,
            block: [15, 20, 30],
            tank_length_factor: 3.0,
            frames: 50,
            fps: 25.0,
            max_dt: 0.002,
        }
    }
}

impl DamBreakConfig {
    /// Check the configuration before any work.
    pub fn validate(&self) -> Result<()> {
        ensure!(
            self.spacing.is_finite() && self.spacing > 0.0,
            "spacing must be > 0 (got {})",
            self.spacing
        );
        ensure!(
            self.block.iter().all(|&n| n > 0),
            "block size must be positive"
        );
        ensure!(self.frames > 0, "at least one frame is needed");
        ensure!(self.fps.is_finite() && self.fps > 0.0, "fps must be > 0");
        ensure!(
            self.tank_length_factor.is_finite() && self.tank_length_factor >= 1.0,
            "the tank must be at least as long as the block"
        );
        let n: usize = self.block.iter().product();
        // ~200 bytes per particle with neighbour lists; refuse what will not fit.
        ensure!(
            n <= 20_000_000,
            "{n} particles would need about {} GiB of memory",
            n * 200 / (1 << 30)
        );
        Ok(())
    }
}

/// What a run wrote, for `run.json` and for the caller.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Tool version.
    pub version: &'static str,
    /// The scene.
    pub scene: DamBreakConfig,
    /// Particles per frame.
    pub particle_counts: Vec<usize>,
    /// Simulation steps per frame.
    pub steps_per_frame: Vec<usize>,
    /// Wall-clock seconds of the simulation.
    pub simulate_seconds: f64,
    /// Where the results are.
    pub out: PathBuf,
}

/// Run the dam break and write `fluid/NNNN.ply` and `run.json` into `out` atomically.
/// `progress(done, total)` is called after each frame.
pub fn dam_break(
    config: &DamBreakConfig,
    out: &Path,
    force: bool,
    mut progress: impl FnMut(usize, usize),
) -> Result<RunSummary> {
    config.validate()?;
    let dir = OutputDir::create(out, force)?;
    let fluid_dir = dir.path().join("fluid");
    std::fs::create_dir(&fluid_dir).context("cannot create fluid/")?;

    let d = config.spacing;
    let height = config.block[2] as Real * d;
    let params = WcsphParams::for_spacing(d, height);
    let extent = Vec3::new(
        config.block[0] as Real * d * config.tank_length_factor,
        config.block[1] as Real * d,
        1.5 * height,
    );
    let domain = Domain::new(Vec3::zeros(), extent, SideWalls::CLOSED)?;
    let mut sim = Simulation::new(params, domain, vec![])?;
    for p in lattice_block(Vec3::zeros(), config.block, d) {
        sim.add_particle(p, Vec3::zeros())?;
    }

    let start = Instant::now();
    let mut counts = Vec::with_capacity(config.frames);
    let mut steps = Vec::with_capacity(config.frames);
    let frame_dt = 1.0 / config.fps;
    for frame in 0..config.frames {
        if frame > 0 {
            let n = sim.advance(frame_dt, config.max_dt)?.len();
            steps.push(n);
        } else {
            steps.push(0);
        }
        let f = &sim.fluid;
        write_ply(
            &fluid_dir.join(format!("{frame:04}.ply")),
            &PlyParticles {
                positions: &f.positions,
                velocities: &f.velocities,
                densities: Some(&f.densities),
                ids: &f.ids,
                layers: None,
            },
        )?;
        counts.push(f.len());
        progress(frame + 1, config.frames);
    }
    let summary = RunSummary {
        version: env!("CARGO_PKG_VERSION"),
        scene: config.clone(),
        particle_counts: counts,
        steps_per_frame: steps,
        simulate_seconds: start.elapsed().as_secs_f64(),
        out: out.to_path_buf(),
    };
    std::fs::write(
        dir.path().join("run.json"),
        serde_json::to_string_pretty(&summary)?,
    )
    .context("cannot write run.json")?;
    dir.commit()?;
    Ok(summary)
}
