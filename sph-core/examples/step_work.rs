//! Work per step and per simulated second of one dam break, for instruction counts.
//!
//! `cargo run --release -p sph-core --example step_work -- SOLVER PARTICLES SECONDS SKIN`
//! with SOLVER `wcsph` or `dfsph`, SKIN in units of the support radius; prints the steps, the
//! simulated time, neighbour-list rebuilds, solver iterations and the density error. Wall
//! time on a shared machine is noisy: count instructions with
//! `valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/step_work …`
//! and subtract a run with SECONDS = 0 (the set-up).

use sph_core::{
    DfsphParams, Domain, PressureSolver, Real, SideWalls, Simulation, Vec3, WcsphParams,
    lattice_block,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.into());
    let solver = arg(0, "wcsph");
    let n: usize = arg(1, "8000").parse()?;
    let seconds: f64 = arg(2, "0.05").parse()?;
    let skin: Real = arg(3, "0").parse()?;
    let max_dt: Real = arg(4, "0.005").parse()?;
    let spacing = 0.05;
    let side = ((n as f64 / 2.0).cbrt().round() as usize).max(2);
    let block = [side, side, 2 * side];
    let height = block[2] as Real * spacing;
    let mut params = WcsphParams::for_spacing(spacing, height);
    params.pressure_solver = match solver.as_str() {
        "wcsph" => PressureSolver::Wcsph,
        "dfsph" => PressureSolver::Dfsph(DfsphParams::default()),
        other => return Err(format!("unknown solver {other}").into()),
    };
    params.neighbour_skin = skin * params.support_radius;
    let width = side as Real * spacing;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(2.0 * width, width, 1.5 * height),
        SideWalls::CLOSED,
    )?;
    let mut sim = Simulation::new(params, domain, vec![])?;
    for p in lattice_block(Vec3::zeros(), block, spacing) {
        sim.add_particle(p, Vec3::zeros())?;
    }
    let (mut steps, mut rebuilds, mut iterations, mut worst) = (0u64, 0u64, 0u64, 0.0 as Real);
    let mut compression_sum = 0.0f64;
    while sim.time() < seconds {
        let info = sim.step(max_dt, None)?;
        steps += 1;
        rebuilds += u64::from(info.neighbours_rebuilt);
        iterations += u64::from(info.density_solve.iterations + info.divergence_solve.iterations);
        let rho0 = sim.params().rest_density;
        let c: f64 = sim
            .fluid
            .densities
            .iter()
            .map(|&r| f64::from((r / rho0 - 1.0).max(0.0)))
            .sum::<f64>()
            / sim.fluid.len() as f64;
        compression_sum += c;
        worst = worst.max(
            sim.fluid
                .densities
                .iter()
                .fold(0.0, |m: Real, &r| m.max(r / rho0 - 1.0)),
        );
    }
    println!(
        "{solver} {} particles, skin {skin} h: {steps} steps over {:.4} s, {rebuilds} list \
         builds, {iterations} solver iterations, mean compression {:.3} %, max ρ/ρ₀−1 {:.2} %",
        sim.fluid.len(),
        sim.time(),
        100.0 * compression_sum / steps.max(1) as f64,
        100.0 * worst
    );
    Ok(())
}
