//! The SPlisHSPlasH 2.19 run of `cargo xtask bench sph`: the same dam break through
//! pysplishsplash, in a virtual environment the bench creates.
//!
//! - The environment is `<bench dir>/splishsplash-venv`, made with `python3 -m venv` and
//!   `pip install pysplishsplash==2.19.0` on first use. When either fails (no Python, no
//!   network), the run is skipped and the report says why.
//! - The scene: DFSPH (`simulationMethod` 4) with its density and divergence tolerances at
//!   sph-core's (0.1 %), minimum 2 density iterations, the standard CFL with factor 1
//!   (`Δt = 0.4 · 2r / v_max`, as sph-core's DFSPH) capped at `--max-dt`, particle radius half
//!   the spacing (SPlisHSPlasH's cubic kernel then has sph-core's support, 4r = 0.1 m), the
//!   standard viscosity 0.01, gravity −z. The block is sampled by SPlisHSPlasH itself: a
//!   box from −r to side·d + r holds `side` particles per axis, centred, at the positions of
//!   sph-core's lattice.
//! - The tank is SPlisHSPlasH's `UnitBox.obj` as a wall with its Akinci particle boundary
//!   (`boundaryHandlingMethod` 0, one layer sampled on the box's faces), the box `r` larger
//!   than sph-core's tank on every side: its samples then lie in the plane of sph-core's
//!   first boundary layer, half a spacing behind the faces, and the fluid starts a spacing
//!   from them in both. With the box at the faces (samples half a spacing from the first fluid
//!   layer) the block blew up within the first steps (21 % mean compression after one 1 ms
//!   step), and so it did with its volume-map boundary (Bender et al. 2019) at either size
//!   (median speed 6.5 m/s after 0.3 s), measured 2026-12-17.
//! - Threads: OpenMP with as many threads as rayon uses.
//! - Timing: a time-step callback records the wall clock after every step of the simulator's
//!   own loop (`splishsplash_driver.py`); the peak speed is not recorded (reading every
//!   particle each step from Python would dominate the step).

use super::{Args, EndState, Outcome, Scene, Timing, mean_compression};
use anyhow::{Context, Result, bail, ensure};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The pysplishsplash release the bench installs.
pub(super) const VERSION: &str = "2.19.0";

/// The driver script, written next to each scene.
const DRIVER: &str = include_str!("splishsplash_driver.py");

/// The system's libGLdispatch. The wheel bundles its own, but its extension module also pulls
/// in the system's libGLX, and the two together crash at import (seen on Debian 12 with
/// libglvnd installed); preloading the system's own dispatcher keeps the pair consistent.
const SYSTEM_GL_DISPATCH: &str = "/lib/x86_64-linux-gnu/libGLdispatch.so.0";

/// The Python of the virtual environment in `dir`, with pysplishsplash installed.
pub(super) fn environment(dir: &Path) -> Result<PathBuf> {
    let python = dir.join("bin").join("python");
    if !(python.exists() && imports(&python)) {
        let made = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(dir)
            .output()
            .context("cannot run python3 (needed for the SPlisHSPlasH comparison)")?;
        ensure!(
            made.status.success(),
            "python3 -m venv {} failed: {}",
            dir.display(),
            tail(&made.stderr)
        );
        eprintln!(
            "bench sph: installing pysplishsplash=={VERSION} into {} …",
            dir.display()
        );
        let pip = Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .arg(format!("pysplishsplash=={VERSION}"))
            .output()
            .context("cannot run the environment's pip")?;
        ensure!(
            pip.status.success(),
            "pip could not install pysplishsplash=={VERSION} (is PyPI reachable?): {}",
            tail(&pip.stderr)
        );
        ensure!(
            imports(&python),
            "pysplishsplash=={VERSION} is installed but does not import"
        );
    }
    Ok(python)
}

/// True when `python` imports pysplishsplash (with or without the GL preload).
fn imports(python: &Path) -> bool {
    [false, true].into_iter().any(|preload| {
        let mut c = Command::new(python);
        c.args(["-c", "import pysplishsplash"]);
        if preload {
            c.env("LD_PRELOAD", SYSTEM_GL_DISPATCH);
        }
        c.output().is_ok_and(|o| o.status.success())
    })
}

fn tail(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(3)..].join(" / ")
}

/// What the driver writes.
#[derive(serde::Deserialize)]
struct DriverResult {
    /// Per step: start time, wall seconds, step length.
    steps: Vec<[f64; 3]>,
    positions: Vec<[f32; 3]>,
    velocities: Vec<[f32; 3]>,
    densities: Vec<f64>,
    rest_density: f64,
    boundary_particles: usize,
}

/// Run the dam break of `scene` in SPlisHSPlasH with the environment's `python`.
pub(super) fn run(
    scene: &Scene,
    args: &Args,
    python: &Path,
    threads: usize,
    dir: &Path,
) -> Result<Outcome> {
    let side = scene.block[0];
    let count: usize = scene.block.iter().product();
    let work = dir.join(format!("dam-break-{count}"));
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let models = python
        .parent()
        .map(|bin| bin.join("data").join("models").join("UnitBox.obj"))
        .context("no bin folder")?;
    ensure!(
        models.exists(),
        "the wheel's UnitBox.obj is not at {}",
        models.display()
    );
    let (lo, hi) = (scene.domain.min, scene.domain.max);
    let d = f64::from(super::SPACING);
    let r = 0.5 * d;
    let centre = (lo + hi) * 0.5;
    let size = (hi - lo).map(|e| f64::from(e) + d);
    let block_end = |n: usize, origin: f32| f64::from(origin) + n as f64 * d + r;
    let json = serde_json::json!({
        "Configuration": {
            "particleRadius": r,
            "simulationMethod": 4,
            "gravitation": [0.0, 0.0, -sph_core::math::GRAVITY],
            "cflMethod": 1,
            "cflFactor": 1.0,
            "cflMaxTimeStepSize": args.max_dt,
            "boundaryHandlingMethod": 0,
            "stopAt": args.seconds,
            "enablePartioExport": false,
            "enableVTKExport": false,
            "DFSPH": {
                "minIterations": 2,
                "maxIterations": 100,
                "maxError": 0.1,
                "maxIterationsV": 100,
                "maxErrorV": 0.1,
                "enableDivergenceSolver": true
            }
        },
        "Materials": [{
            "id": "Fluid",
            "density0": super::REST_DENSITY,
            "viscosityMethod": 1,
            "viscosity": 0.01
        }],
        "RigidBodies": [{
            "geometryFile": models,
            "translation": [centre.x, centre.y, centre.z],
            "scale": [size.x, size.y, size.z],
            "isDynamic": false,
            "isWall": true
        }],
        "FluidBlocks": [{
            "denseMode": 0,
            "start": [f64::from(lo.x) - r, f64::from(lo.y) - r, f64::from(lo.z) - r],
            "end": [
                block_end(side, lo.x),
                block_end(scene.block[1], lo.y),
                block_end(scene.block[2], lo.z)
            ]
        }]
    });
    let scene_file = work.join("scene.json");
    std::fs::write(&scene_file, serde_json::to_string_pretty(&json)?)?;
    let driver = work.join("driver.py");
    std::fs::write(&driver, DRIVER)?;
    let result_file = work.join("result.json");
    let _ = std::fs::remove_file(&result_file);
    let config = work.join("config.json");
    std::fs::write(
        &config,
        serde_json::to_string(&serde_json::json!({
            "scene": scene_file,
            "output_dir": work.join("output"),
            "seconds": args.seconds,
            "result": result_file,
        }))?,
    )?;
    let launch = |preload: bool| {
        let mut c = Command::new(python);
        c.arg(&driver)
            .arg(&config)
            .env("OMP_NUM_THREADS", threads.to_string());
        if preload {
            c.env("LD_PRELOAD", SYSTEM_GL_DISPATCH);
        }
        c.output()
    };
    let mut out = launch(false).context("cannot start the SPlisHSPlasH driver")?;
    if out.status.code().is_none() && Path::new(SYSTEM_GL_DISPATCH).exists() {
        // Killed by a signal: the GL libraries' clash (see SYSTEM_GL_DISPATCH).
        out = launch(true).context("cannot start the SPlisHSPlasH driver")?;
    }
    if !out.status.success() {
        bail!(
            "the SPlisHSPlasH driver failed ({}): {}",
            out.status,
            tail(&out.stderr)
        );
    }
    let text = std::fs::read_to_string(&result_file)
        .with_context(|| format!("reading {}", result_file.display()))?;
    let result: DriverResult = serde_json::from_str(&text).context("the driver's result")?;
    let mut walls = Vec::new();
    let mut dts = Vec::new();
    for &[t, wall, dt] in &result.steps {
        ensure!(dt.is_finite() && dt > 0.0, "a SPlisHSPlasH step of {dt} s");
        if t >= args.warmup {
            walls.push(wall);
            dts.push(dt);
        }
    }
    let timing = Timing::from_steps(walls, dts, result.steps.len(), f64::NAN)?;
    let end = EndState::new(scene, &result.positions, &result.velocities);
    Ok(Outcome {
        solver: "SPlisHSPlasH 2.19 DFSPH",
        particles: result.positions.len(),
        boundary_particles: result.boundary_particles,
        timing,
        end,
        others_cpu: None,
        clamped: None,
        compression: Some(mean_compression(
            result.densities.iter().copied(),
            result.rest_density,
        )),
    })
}
