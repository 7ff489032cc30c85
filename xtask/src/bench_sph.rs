//! `cargo xtask bench sph`: sph-core's WCSPH and DFSPH against salva3d 0.11's DFSPH and
//! SPlisHSPlasH 2.19's DFSPH on one dam break.
//!
//! sph-core and salva run the same scene in the same process, one after the other;
//! SPlisHSPlasH runs it after them in a Python child process ([`splishsplash`], skipped with
//! the reason printed when Python or PyPI is not reachable, or with `--no-splishsplash`): a
//! block of
//! `side × side × 2·side` particles on the simple cubic lattice of spacing 0.05 m (kernel support
//! 0.1 m, ρ₀ = 1000 kg/m³) in the corner of a closed tank twice the block's length, as wide as the
//! block and 1.5 × its height, gravity −z. Each run simulates `--seconds` of the collapse; the
//! steps after `--warmup` simulated seconds are timed one by one.
//!
//! Each library is used as its own documentation and examples use it:
//! - **sph-core**: [`WcsphParams::for_spacing`] for the block's depth (speed of sound from it),
//!   `Simulation::step(max_dt, None)`, which takes one CFL-limited step; rayon on; run once with
//!   each `PressureSolver` (DFSPH with its default tolerances: 0.1 % mean density error).
//! - **salva3d**: `LiquidWorld` with its default `DFSPHSolver` (cubic spline kernels, default
//!   tolerances), particle radius = spacing / 2 and smoothing factor 2 (so the kernel radius is
//!   0.1), `ArtificialViscosity::new(1.0, 0.0)` as in salva's examples, the tank as one static
//!   `Boundary` of particles (salva computes their Akinci volumes itself), its `parallel` feature
//!   on. salva 0.11 does no time-step control of its own (`TimestepManager` returns the step it
//!   is given; the CFL code is disabled with a FIXME), so we choose each step as that disabled
//!   code would: `dt = min(max_dt, cfl · 2r / v_max)` with salva's CFL number 0.4.
//!
//! "Left the tank" counts particles beyond the centre plane of the first boundary layer (half a
//! spacing behind the floor or a wall) or with a non-finite position at the end. sph-core's
//! walls also clamp positions as a safety net; how often that fired is reported ("clamped",
//! particle-steps), since a clamp keeps a particle in that would otherwise have left.
//!
//! Fairness notes (measured on the 2-core development machine):
//! - sph-core samples its static walls once, in `Simulation::new`, outside the timing; salva
//!   re-inserts its boundary particles into its grid and recomputes their contacts and volumes
//!   every step (it is built for moving boundaries), which is inside the timing. That is why
//!   salva gets one boundary layer by default, the sampling salva's own helpers produce: three
//!   layers made its 8k step ~1.7× slower and kept no more particles in.
//! - `--max-dt 0.01` let salva take larger early steps, but the block then overshot (peak speed
//!   ~18 m/s, one particle out) and the CFL cut its steps to ~1 ms: slower per simulated second
//!   than the default 0.005.
//! - salva's particle mass is `0.8 ρ₀ d³` (its choice, after SPlisHSPlasH), sph-core's is the
//!   mass that gives `ρ₀` on the lattice; the collapsed heights differ partly because of that.
//! - Both run on rayon's global pool (`RAYON_NUM_THREADS` sets its size). Each run reports the
//!   CPU share other processes took meanwhile; `--retries N` repeats disturbed runs.

use anyhow::{Context, Result, ensure};
#[cfg(feature = "salva")]
use salva3d::LiquidWorld;
#[cfg(feature = "salva")]
use salva3d::math::Vector as SalvaVec;
#[cfg(feature = "salva")]
use salva3d::object::interaction_groups::InteractionGroups;
#[cfg(feature = "salva")]
use salva3d::object::{Boundary, Fluid};
#[cfg(feature = "salva")]
use salva3d::solver::{ArtificialViscosity, DFSPHSolver};
use sph_core::{
    DfsphParams, Domain, PressureSolver, Real, SideWalls, Simulation, Vec3, WcsphParams,
    lattice_block,
};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

mod splishsplash;

/// Particle spacing (m).
const SPACING: Real = 0.05;
/// Kernel support radius (m).
const SUPPORT: Real = 0.1;
/// Rest density (kg/m³).
const REST_DENSITY: Real = 1000.0;
/// salva's CFL number (its `TimestepManager`'s `cfl_coeff`).
const SALVA_CFL: Real = 0.4;

/// Options of `cargo xtask bench sph`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Particle count of a run, rounded to a side × side × 2·side block; repeat the flag or
    /// separate with commas for several sizes.
    #[arg(long = "particles", value_name = "N", value_delimiter = ',',
          default_values_t = [8_000usize, 32_000])]
    pub particles: Vec<usize>,
    /// Simulated time of each run (s).
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub seconds: f64,
    /// Simulated time before the timed window starts (s).
    #[arg(long, value_name = "S", default_value_t = 0.05)]
    pub warmup: f64,
    /// Largest time step either solver may take (s). sph-core's acoustic CFL limit is far below
    /// it; salva's steps reach it while the block is still slow.
    #[arg(long, value_name = "S", default_value_t = 0.005)]
    pub max_dt: Real,
    /// Layers of boundary particles behind each face of salva's tank (sph-core always uses
    /// its own: enough layers to fill the kernel support, i.e. 3 here).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub salva_layers: usize,
    /// Re-run a measurement up to this many times while other processes took more than 5 % of
    /// the machine's CPU during it, beyond the cores the solvers leave idle (a shared
    /// machine); the least disturbed run is kept.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub retries: usize,
    /// Leave out the SPlisHSPlasH 2.19 run (otherwise made in a Python virtual environment the
    /// bench creates under the bench folder, and skipped with the reason printed when Python
    /// or PyPI is not reachable).
    #[arg(long)]
    pub no_splishsplash: bool,
}

/// Other processes' CPU share, beyond the idle cores' share, above which a run is disturbed.
const DISTURBED: f64 = 0.05;

/// The dam break of one run.
struct Scene {
    block: [usize; 3],
    domain: Domain,
}

impl Scene {
    fn new(target: usize) -> Result<Self> {
        let side = ((target as f64 / 2.0).cbrt().round() as usize).max(2);
        let block = [side, side, 2 * side];
        let width = side as Real * SPACING;
        let height = block[2] as Real * SPACING;
        let domain = Domain::new(
            Vec3::zeros(),
            Vec3::new(2.0 * width, width, 1.5 * height),
            SideWalls::CLOSED,
        )?;
        Ok(Self { block, domain })
    }

    fn height(&self) -> Real {
        self.block[2] as Real * SPACING
    }

    fn fluid(&self) -> Vec<Vec3> {
        lattice_block(self.domain.min, self.block, SPACING)
    }

    /// True if a particle has left the tank through the floor or a wall, or is not finite.
    fn outside(&self, p: [Real; 3]) -> bool {
        let (lo, hi, tol) = (self.domain.min, self.domain.max, 0.5 * SPACING);
        !p.iter().all(|c| c.is_finite())
            || p[0] < lo.x - tol
            || p[0] > hi.x + tol
            || p[1] < lo.y - tol
            || p[1] > hi.y + tol
            || p[2] < lo.z - tol
    }
}

/// Step times over the timed window of one run.
#[derive(Debug, Clone)]
struct Timing {
    /// Steps in the timed window.
    steps: usize,
    /// Steps in the whole run, warm-up included.
    total_steps: usize,
    /// Simulated time covered by the timed window (s).
    sim_time: f64,
    /// Wall time of the timed window (s).
    wall: f64,
    /// Median wall time of one step (s).
    median: f64,
    dt_min: f64,
    dt_max: f64,
    /// Largest particle speed seen after any step (m/s).
    peak_speed: f64,
}

impl Timing {
    fn dt_mean(&self) -> f64 {
        self.sim_time / self.steps as f64
    }
    fn steps_per_sim_second(&self) -> f64 {
        self.steps as f64 / self.sim_time
    }
    fn wall_per_sim_second(&self) -> f64 {
        self.wall / self.sim_time
    }
}

/// Step until `seconds` of simulated time have passed, timing every step that starts after
/// `warmup`. `step` takes one step and returns its `dt` and the largest speed after it.
fn timed_run(
    seconds: f64,
    warmup: f64,
    mut step: impl FnMut() -> Result<(Real, Real)>,
) -> Result<Timing> {
    let (mut t, mut total_steps, mut peak) = (0.0f64, 0usize, 0.0f64);
    let (mut walls, mut dts) = (Vec::new(), Vec::new());
    while t < seconds {
        let start = Instant::now();
        let (dt, speed) = step()?;
        let wall = start.elapsed().as_secs_f64();
        ensure!(
            dt.is_finite() && dt > 0.0,
            "step {total_steps} returned dt = {dt}"
        );
        if t >= warmup {
            walls.push(wall);
            dts.push(dt as f64);
        }
        t += dt as f64;
        total_steps += 1;
        peak = peak.max(speed as f64);
    }
    Timing::from_steps(walls, dts, total_steps, peak)
}

impl Timing {
    /// The timing of the steps in the timed window (`walls[k]` s of wall time for a step of
    /// `dts[k]` s), in a run of `total_steps` steps whose largest speed was `peak`.
    fn from_steps(
        mut walls: Vec<f64>,
        dts: Vec<f64>,
        total_steps: usize,
        peak: f64,
    ) -> Result<Timing> {
        ensure!(!walls.is_empty(), "no step after the warm-up");
        let wall = walls.iter().sum();
        let sim_time = dts.iter().sum();
        walls.sort_by(f64::total_cmp);
        let n = walls.len();
        let median = if n % 2 == 1 {
            walls[n / 2]
        } else {
            0.5 * (walls[n / 2 - 1] + walls[n / 2])
        };
        Ok(Timing {
            steps: n,
            total_steps,
            sim_time,
            wall,
            median,
            dt_min: dts.iter().copied().fold(f64::INFINITY, f64::min),
            dt_max: dts.iter().copied().fold(0.0, f64::max),
            peak_speed: peak,
        })
    }
}

/// One solver's run of one scene.
#[derive(Debug, Clone)]
struct Outcome {
    solver: &'static str,
    particles: usize,
    boundary_particles: usize,
    timing: Timing,
    end: EndState,
    /// Share of the machine's CPU time that other processes used during the run.
    others_cpu: Option<f64>,
    /// sph-core only: particle-steps in which a wall clamp fired.
    clamped: Option<u64>,
    /// Mean compression `⟨max(ρ/ρ₀ − 1, 0)⟩` at the end, from the solver's own densities
    /// (sph-core and SPlisHSPlasH; salva does not expose them).
    compression: Option<f64>,
}

/// Mean compression `⟨max(ρ/ρ₀ − 1, 0)⟩` of `densities`.
fn mean_compression(densities: impl ExactSizeIterator<Item = f64>, rest: f64) -> f64 {
    let n = densities.len().max(1) as f64;
    densities
        .map(|rho| (rho / rest - 1.0).max(0.0))
        .sum::<f64>()
        / n
}

/// Sanity figures of the fluid at the end of a run.
#[derive(Debug, Clone, Copy)]
struct EndState {
    /// Particles outside the tank ([`Scene::outside`]).
    left: usize,
    /// 99th percentile of the particle speeds (m/s): the bulk flow, free of single splashes.
    p99_speed: f64,
    /// Height of the centre of mass (m), over the finite particles.
    com_z: f64,
}

impl EndState {
    fn new(scene: &Scene, positions: &[[Real; 3]], velocities: &[[Real; 3]]) -> Self {
        let left = positions.iter().filter(|p| scene.outside(**p)).count();
        let finite: Vec<f64> = positions
            .iter()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .map(|p| p[2] as f64)
            .collect();
        let com_z = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
        let mut speeds: Vec<f64> = velocities
            .iter()
            .map(|v| v.iter().map(|c| (*c as f64).powi(2)).sum::<f64>().sqrt())
            .collect();
        speeds.sort_by(f64::total_cmp);
        let p99_speed = speeds
            .get((speeds.len() as f64 * 0.99) as usize)
            .or(speeds.last())
            .copied()
            .unwrap_or(0.0);
        Self {
            left,
            p99_speed,
            com_z,
        }
    }
}

impl Outcome {
    fn particle_steps_per_second(&self) -> f64 {
        self.particles as f64 / self.timing.median
    }
}

/// One solver's run of a scene.
type Runner = fn(&Scene, &Args) -> Result<Outcome>;

/// The solvers, in the order they run on each block size: salva3d, the reference, last.
const RUNNERS: [(&str, Runner); 3] = [
    ("sph-core WCSPH", run_sph_core),
    ("sph-core DFSPH", run_sph_core_dfsph),
    ("salva3d", run_salva),
];

fn run_sph_core(scene: &Scene, args: &Args) -> Result<Outcome> {
    run_sph_core_with(scene, args, PressureSolver::Wcsph, "sph-core WCSPH")
}

fn run_sph_core_dfsph(scene: &Scene, args: &Args) -> Result<Outcome> {
    let dfsph = PressureSolver::Dfsph(DfsphParams::default());
    run_sph_core_with(scene, args, dfsph, "sph-core DFSPH")
}

fn run_sph_core_with(
    scene: &Scene,
    args: &Args,
    solver: PressureSolver,
    name: &'static str,
) -> Result<Outcome> {
    let mut params = WcsphParams::for_spacing(SPACING, scene.height());
    params.pressure_solver = solver;
    ensure!(
        params.support_radius == SUPPORT && params.rest_density == REST_DENSITY,
        "WcsphParams::for_spacing no longer gives support {SUPPORT} and ρ₀ {REST_DENSITY}"
    );
    let mut sim = Simulation::new(params, scene.domain, vec![])?;
    for p in scene.fluid() {
        sim.add_particle(p, Vec3::zeros())?;
    }
    let mut clamped = 0u64;
    let timing = timed_run(args.seconds, args.warmup, || {
        let info = sim.step(args.max_dt, None)?;
        clamped += info.clamped as u64;
        Ok((info.dt, info.max_speed))
    })?;
    let arrays = |v: &[Vec3]| v.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>();
    let end = EndState::new(
        scene,
        &arrays(&sim.fluid.positions),
        &arrays(&sim.fluid.velocities),
    );
    Ok(Outcome {
        solver: name,
        particles: sim.fluid.len(),
        boundary_particles: sim.boundary().len(),
        timing,
        end,
        others_cpu: None,
        clamped: Some(clamped),
        compression: Some(mean_compression(
            sim.fluid.densities.iter().map(|&r| f64::from(r)),
            f64::from(REST_DENSITY),
        )),
    })
}

/// Without the `salva` feature (the `cargo xtask` alias turns it on; CI's test build leaves
/// the second nalgebra out) the peer cannot run.
#[cfg(not(feature = "salva"))]
fn run_salva(_: &Scene, _: &Args) -> Result<Outcome> {
    anyhow::bail!(
        "this xtask was built without its `salva` feature: run `cargo xtask bench sph` (the \
         alias turns it on) or `cargo run -p xtask --release --features salva -- bench sph`"
    )
}

#[cfg(feature = "salva")]
fn run_salva(scene: &Scene, args: &Args) -> Result<Outcome> {
    let radius = 0.5 * SPACING;
    let solver: DFSPHSolver = DFSPHSolver::new();
    // Kernel radius = particle radius × smoothing factor × 2.
    let mut world = LiquidWorld::new(solver, radius, SUPPORT / (2.0 * radius), 1.0);
    ensure!(
        (world.h() - SUPPORT).abs() < 1e-6,
        "salva kernel radius {}",
        world.h()
    );
    let to_salva = |p: &Vec3| SalvaVec::new(p.x, p.y, p.z);
    let walls: Vec<_> = scene
        .domain
        .sample(SPACING, args.salva_layers)
        .iter()
        .map(to_salva)
        .collect();
    let boundary_particles = walls.len();
    let _tank = world.add_boundary(Boundary::new(walls, InteractionGroups::default()));
    let positions = scene.fluid().iter().map(to_salva).collect();
    let mut fluid = Fluid::new(
        positions,
        radius,
        REST_DENSITY,
        InteractionGroups::default(),
    );
    fluid
        .nonpressure_forces
        .push(Box::new(ArtificialViscosity::new(1.0, 0.0)));
    let handle = world.add_fluid(fluid);
    let gravity = SalvaVec::new(0.0, 0.0, -sph_core::math::GRAVITY);

    let max_speed = |world: &LiquidWorld| -> Result<Real> {
        let fluid = world.fluids().get(handle).context("salva lost the fluid")?;
        let v2 = fluid
            .velocities
            .iter()
            .fold(0.0, |m: Real, v| m.max(v.norm_squared()));
        Ok(v2.sqrt())
    };
    let mut speed = 0.0;
    let timing = timed_run(args.seconds, args.warmup, || {
        let mut dt = args.max_dt;
        if speed > 0.0 {
            dt = dt.min(SALVA_CFL * 2.0 * radius / speed);
        }
        world.step(dt, &gravity);
        speed = max_speed(&world)?;
        Ok((dt, speed))
    })?;
    let fluid = world.fluids().get(handle).context("salva lost the fluid")?;
    let arrays = |v: &[SalvaVec<Real>]| v.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>();
    let end = EndState::new(scene, &arrays(&fluid.positions), &arrays(&fluid.velocities));
    Ok(Outcome {
        solver: "salva3d DFSPH",
        particles: fluid.num_particles(),
        boundary_particles,
        timing,
        end,
        others_cpu: None,
        clamped: None,
        compression: None,
    })
}

/// Run the benchmark and write `sph.md` and `sph.csv` into `out_dir`.
pub fn run(args: &Args, out_dir: &Path) -> Result<()> {
    ensure!(!args.particles.is_empty(), "no --particles given");
    ensure!(
        args.seconds > args.warmup && args.warmup >= 0.0,
        "--seconds must exceed --warmup ≥ 0"
    );
    ensure!(args.max_dt > 0.0, "--max-dt must be positive");
    ensure!(args.salva_layers >= 1, "--salva-layers must be at least 1");
    // Both solvers run on rayon's global pool, which honours RAYON_NUM_THREADS.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|t| t.parse::<usize>().ok())
        .filter(|&t| t > 0)
        .unwrap_or(cores);
    let idle_share = cores.saturating_sub(threads) as f64 / cores as f64;
    let load_before = load_average();
    let mut outcomes = Vec::new();
    let reference_dir = out_dir.join("splishsplash");
    let mut reference = Vec::new();
    let mut skipped = args
        .no_splishsplash
        .then(|| "left out (--no-splishsplash)".to_string());
    let python = if skipped.is_none() {
        splishsplash::environment(&out_dir.join("splishsplash-venv"))
    } else {
        Err(anyhow::anyhow!("not set up"))
    };
    for &n in &args.particles {
        let scene = Scene::new(n)?;
        for (name, run) in RUNNERS {
            let count: usize = scene.block.iter().product();
            eprintln!(
                "bench sph: {name}, {count} particles, {} s simulated …",
                args.seconds
            );
            let mut best: Option<Outcome> = None;
            for attempt in 0..=args.retries {
                let start = Instant::now();
                let ticks = CpuTicks::now();
                let mut outcome =
                    run(&scene, args).with_context(|| format!("{name} at {count}"))?;
                outcome.others_cpu = ticks.zip(CpuTicks::now()).map(|(a, b)| b.others_share(&a));
                let others = outcome.others_cpu.unwrap_or(0.0);
                eprintln!(
                    "  {:.1} s wall, {} steps, {:.2} ms/step median, other processes {:.0} % CPU",
                    start.elapsed().as_secs_f64(),
                    outcome.timing.total_steps,
                    1e3 * outcome.timing.median,
                    100.0 * others
                );
                let better = best
                    .as_ref()
                    .is_none_or(|b| others < b.others_cpu.unwrap_or(0.0));
                if better {
                    best = Some(outcome);
                }
                if others <= idle_share + DISTURBED {
                    break;
                }
                if attempt < args.retries {
                    eprintln!("  disturbed; again ({} of {})", attempt + 1, args.retries);
                }
            }
            let outcome = best.context("no run")?;
            outcomes.push(outcome);
        }
        if skipped.is_none() {
            let count: usize = scene.block.iter().product();
            eprintln!(
                "bench sph: SPlisHSPlasH 2.19 DFSPH, {count} particles, {} s simulated …",
                args.seconds
            );
            let start = Instant::now();
            let ticks = CpuTicks::now();
            match python
                .as_ref()
                .map_err(|e| anyhow::anyhow!("{e:#}"))
                .and_then(|py| splishsplash::run(&scene, args, py, threads, &reference_dir))
            {
                Ok(mut o) => {
                    o.others_cpu = ticks.zip(CpuTicks::now()).map(|(a, b)| b.others_share(&a));
                    eprintln!(
                        "  {:.1} s wall, {} steps, {:.2} ms/step median",
                        start.elapsed().as_secs_f64(),
                        o.timing.total_steps,
                        1e3 * o.timing.median
                    );
                    reference.push(o);
                }
                Err(e) => {
                    eprintln!("SKIPPED SPlisHSPlasH: {e:#}");
                    skipped = Some(format!("{e:#}"));
                }
            }
        }
    }
    let load_after = load_average();

    let mut md = markdown(args, &outcomes, (threads, cores), &load_before, &load_after);
    md.push_str(&reference_markdown(
        &outcomes,
        &reference,
        skipped.as_deref(),
    ));
    outcomes.extend(reference);
    print!("{md}");
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let md_path = out_dir.join("sph.md");
    std::fs::write(&md_path, &md).with_context(|| format!("writing {}", md_path.display()))?;
    let csv_path = out_dir.join("sph.csv");
    std::fs::write(&csv_path, csv(&outcomes))
        .with_context(|| format!("writing {}", csv_path.display()))?;
    eprintln!("wrote {} and {}", md_path.display(), csv_path.display());
    Ok(())
}

/// CPU time used so far, in clock ticks, from `/proc` (Linux only).
#[derive(Debug, Clone, Copy)]
struct CpuTicks {
    /// Busy time of all CPUs together.
    busy: u64,
    /// Busy and idle time of all CPUs together.
    total: u64,
    /// User and system time of this process.
    own: u64,
}

impl CpuTicks {
    fn now() -> Option<Self> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let cpu: Vec<u64> = stat
            .lines()
            .next()?
            .split_whitespace()
            .skip(1)
            .map(|f| f.parse().ok())
            .collect::<Option<_>>()?;
        // user nice system idle iowait irq softirq steal (guest time is inside user).
        let field = |i: usize| cpu.get(i).copied().unwrap_or(0);
        let idle = field(3) + field(4);
        let busy = field(0) + field(1) + field(2) + field(5) + field(6) + field(7);
        let own_stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        // Fields after the parenthesised command name start with the state (field 3);
        // utime and stime are fields 14 and 15.
        let rest: Vec<&str> = own_stat.rsplit_once(')')?.1.split_whitespace().collect();
        // utime + stime, and cutime + cstime: the SPlisHSPlasH run is a waited-for child.
        let own = (11..=14)
            .map(|i| rest.get(i)?.parse::<u64>().ok())
            .sum::<Option<u64>>()?;
        Some(Self {
            busy,
            total: busy + idle,
            own,
        })
    }

    /// The share of all CPU time since `earlier` that other processes used.
    fn others_share(&self, earlier: &Self) -> f64 {
        let total = self.total.saturating_sub(earlier.total).max(1) as f64;
        let busy = self.busy.saturating_sub(earlier.busy);
        let own = self.own.saturating_sub(earlier.own);
        busy.saturating_sub(own) as f64 / total
    }
}

/// The 1/5/15-minute load averages, where the system tells them.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn markdown(
    args: &Args,
    outcomes: &[Outcome],
    (threads, cores): (usize, usize),
    load_before: &str,
    load_after: &str,
) -> String {
    let mut s = String::new();
    let command: Vec<String> = std::env::args().skip(1).collect();
    let _ = writeln!(
        s,
        "# SPH: sph-core WCSPH and DFSPH vs salva3d 0.11 DFSPH and SPlisHSPlasH 2.19 DFSPH\n"
    );
    let _ = writeln!(s, "Command: `cargo xtask {}`\n", command.join(" "));
    let _ = writeln!(
        s,
        "Dam break: side × side × 2·side block, spacing {SPACING} m, support {SUPPORT} m, \
         ρ₀ = {REST_DENSITY} kg/m³, in a closed tank twice the block's length. {} s simulated per \
         run, steps after the first {} s timed; max dt {} s for both; salva: CFL {SALVA_CFL}, {} \
         boundary layer(s). {threads} rayon threads on {cores} cores; load average {load_before} before, {load_after} \
         after.\n",
        args.seconds, args.warmup, args.max_dt, args.salva_layers
    );
    let _ = writeln!(
        s,
        "| solver | particles | ms/step (median) | dt mean (ms) | dt range (ms) | steps / sim s \
         | wall s / sim s | particle-steps/s | other processes' CPU |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for o in outcomes {
        let t = &o.timing;
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.3} | {:.3}–{:.3} | {:.0} | {:.1} | {:.2e} | {} |",
            o.solver,
            o.particles,
            1e3 * t.median,
            1e3 * t.dt_mean(),
            1e3 * t.dt_min,
            1e3 * t.dt_max,
            t.steps_per_sim_second(),
            t.wall_per_sim_second(),
            o.particle_steps_per_second(),
            o.others_cpu
                .map_or("?".to_string(), |c| format!("{:.0} %", 100.0 * c)),
        );
    }
    let _ = writeln!(
        s,
        "\nms/step: median wall time of one step in the timed window. wall s / sim s: the \
         window's total wall time over the simulated time it covered. particle-steps/s: \
         particles / median step. other processes' CPU: share of the machine's CPU time that \
         other processes used during the run (from /proc); a quiet machine shows ~0 %; a run was \
         disturbed when it exceeds the share of the cores left idle (1 − threads/cores) by more \
         than a few %.\n"
    );
    let _ = writeln!(
        s,
        "Speed-up of sph-core over salva3d (salva's time / ours; > 1: sph-core is faster):\n"
    );
    let _ = writeln!(
        s,
        "| sph-core solver | particles | per step | per simulated second |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|");
    // The runs of one block size come together, salva's last.
    for group in outcomes.chunks(RUNNERS.len()) {
        let Some((salva, ours)) = group.split_last() else {
            continue;
        };
        for o in ours {
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} | {:.2} |",
                o.solver,
                o.particles,
                salva.timing.median / o.timing.median,
                salva.timing.wall_per_sim_second() / o.timing.wall_per_sim_second(),
            );
        }
    }
    let _ = writeln!(s, "\nSanity, at the end of each run:\n");
    let _ = writeln!(
        s,
        "| solver | particles | boundary particles | left tank | clamped | peak speed (m/s) \
         | p99 speed (m/s) | centre of mass z (m) |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|");
    for o in outcomes {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.3} |",
            o.solver,
            o.particles,
            o.boundary_particles,
            o.end.left,
            o.clamped.map_or("–".to_string(), |c| c.to_string()),
            o.timing.peak_speed,
            o.end.p99_speed,
            o.end.com_z,
        );
    }
    let _ = writeln!(
        s,
        "\nleft tank: particles beyond the first boundary layer (half a spacing behind the floor \
         or a wall) or not finite. clamped: particle-steps in which sph-core's wall clamp, its \
         safety net behind the boundary particles, fired (salva has none). peak speed: the \
         largest particle speed after any step; p99 speed: 99th percentile of the final speeds. \
         The block's centre of mass starts at half its height."
    );
    s
}

fn csv(outcomes: &[Outcome]) -> String {
    let mut s = String::from(
        "solver,particles,boundary_particles,timed_steps,total_steps,timed_sim_s,timed_wall_s,\
         median_step_ms,dt_mean_ms,dt_min_ms,dt_max_ms,steps_per_sim_s,wall_s_per_sim_s,\
         particle_steps_per_s,others_cpu_share,left_tank,clamped,peak_speed_m_s,p99_speed_m_s,com_z_m,\
         mean_compression\n",
    );
    for o in outcomes {
        let t = &o.timing;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.6},{:.6},{:.4},{:.5},{:.5},{:.5},{:.2},{:.4},{:.1},{},{},{},{:.4},{:.4},{:.4},{}",
            o.solver,
            o.particles,
            o.boundary_particles,
            t.steps,
            t.total_steps,
            t.sim_time,
            t.wall,
            1e3 * t.median,
            1e3 * t.dt_mean(),
            1e3 * t.dt_min,
            1e3 * t.dt_max,
            t.steps_per_sim_second(),
            t.wall_per_sim_second(),
            o.particle_steps_per_second(),
            o.others_cpu.map_or(String::new(), |c| format!("{c:.3}")),
            o.end.left,
            o.clamped.map_or(String::new(), |c| c.to_string()),
            t.peak_speed,
            o.end.p99_speed,
            o.end.com_z,
            o.compression.map_or(String::new(), |c| format!("{c:.6}")),
        );
    }
    s
}

/// The SPlisHSPlasH section of the report: its runs, and sph-core's solvers against it on
/// each block size, per step and per simulated second, with each solver's compression.
fn reference_markdown(ours: &[Outcome], reference: &[Outcome], skipped: Option<&str>) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "\n\n## Against SPlisHSPlasH 2.19 DFSPH\n");
    if let Some(why) = skipped {
        let _ = writeln!(s, "SKIPPED: {why}\n");
    }
    if reference.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "The same block through pysplishsplash {} (module docs of `bench_sph::splishsplash`: \
         its Akinci boundary in the plane of sph-core's first boundary layer, its own sampling \
         of the block at sph-core's positions, tolerances and CFL as sph-core's DFSPH, its \
         standard viscosity 0.01). Speed-up > 1: sph-core is faster. Compression: mean \
         max(ρ/ρ₀ − 1, 0) at the end, from each solver's own densities.\n",
        splishsplash::VERSION
    );
    let _ = writeln!(
        s,
        "| solver | particles | ms/step (median) | wall s / sim s | speed-up per step | \
         speed-up per simulated second | dt mean (ms) | compression at the end | left tank | \
         p99 speed (m/s) | centre of mass z (m) | other processes' CPU |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for (group, theirs) in ours.chunks(RUNNERS.len()).zip(reference) {
        for o in group
            .iter()
            .filter(|o| o.solver.starts_with("sph-core"))
            .chain([theirs])
        {
            let t = &o.timing;
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} | {:.1} | {:.2} | {:.2} | {:.2} | {} | {} | {:.2} | {:.3} | {} |",
                o.solver,
                o.particles,
                1e3 * t.median,
                t.wall_per_sim_second(),
                theirs.timing.median / t.median,
                theirs.timing.wall_per_sim_second() / t.wall_per_sim_second(),
                1e3 * t.dt_mean(),
                o.compression
                    .map_or("–".to_string(), |c| format!("{:.3} %", 100.0 * c)),
                o.end.left,
                o.end.p99_speed,
                o.end.com_z,
                o.others_cpu
                    .map_or("?".to_string(), |c| format!("{:.0} %", 100.0 * c)),
            );
        }
    }
    s
}
