//! The DFSPH pressure solver and the Verlet neighbour lists, tested as physics.

use proptest::prelude::*;
use sph_core::dfsph::{
    DfsphGeometry, PairGradients, divergences, non_pressure_accelerations, pressure_accelerations,
};
use sph_core::{
    BoundaryParticles, DfsphParams, Domain, Kernels, NeighbourGrid, PressureSolver, Real,
    SideWalls, Simulation, Vec3, WcsphParams, lattice_block,
};

/// The release-size scenarios: in release builds, and in any build with
/// `FLUIDREC_RELEASE_SIZES` set (CI runs them so in the dev profile, where this crate is
/// optimised like a release build).
fn release() -> bool {
    !cfg!(debug_assertions) || std::env::var_os("FLUIDREC_RELEASE_SIZES").is_some()
}

fn dfsph(mut params: WcsphParams) -> WcsphParams {
    params.pressure_solver = PressureSolver::Dfsph(DfsphParams::default());
    params
}

/// A closed tank filled with a lattice block, `n × n × layers` particles.
fn tank(params: WcsphParams, n: usize, layers: usize) -> Simulation {
    let spacing = params.spacing;
    let depth = layers as Real * spacing;
    let extent = n as Real * spacing;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(extent, extent, 2.0 * depth),
        SideWalls::CLOSED,
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::zeros(), [n, n, layers], spacing) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    sim
}

/// A dam break: a `block` in the corner of a closed tank twice its length.
fn dam_break(params: WcsphParams, block: [usize; 3]) -> Simulation {
    let d = params.spacing;
    let height = block[2] as Real * d;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(
            2.0 * block[0] as Real * d,
            block[1] as Real * d,
            1.5 * height,
        ),
        SideWalls::CLOSED,
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::zeros(), block, d) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    sim
}

#[test]
fn dfsph_tank_settles_at_rest_density_with_large_steps() {
    let (n, layers) = if release() { (20, 20) } else { (10, 12) };
    let spacing = 0.05;
    let depth = layers as Real * spacing;
    let params = dfsph(WcsphParams::for_spacing(spacing, depth));
    let DfsphParams {
        max_density_error,
        max_divergence_error,
        max_iterations,
        ..
    } = DfsphParams::default();
    let mut sim = tank(params, n, layers);
    let max_dt = 0.005;
    sim.settle(2.0, max_dt, 5.0, 1e-9).unwrap();
    let (mut clamped, mut late_speed, mut min_dt) = (0, 0.0 as Real, Real::INFINITY);
    let (mut worst_density, mut worst_divergence) = (0.0 as Real, 0.0 as Real);
    let t_free = sim.time() + 1.0;
    while sim.time() < t_free {
        let info = sim.step(max_dt, None).unwrap();
        clamped += info.clamped;
        late_speed = late_speed.max(info.max_speed);
        min_dt = min_dt.min(info.dt);
        // Both solves converged within the iteration budget.
        assert!(info.density_solve.iterations < max_iterations, "{info:?}");
        assert!(
            info.divergence_solve.iterations < max_iterations,
            "{info:?}"
        );
        worst_density = worst_density.max(info.density_solve.error);
        worst_divergence = worst_divergence.max(info.divergence_solve.error);
    }
    let rho0 = sim.params().rest_density;
    let f = &sim.fluid;
    let errors: Vec<Real> = f.densities.iter().map(|&r| r / rho0 - 1.0).collect();
    let mean_abs = errors.iter().map(|e| e.abs()).sum::<Real>() / f.len() as Real;
    let max_compression = errors.iter().copied().fold(0.0, Real::max);
    eprintln!(
        "DFSPH tank {n}x{n}x{layers}: mean |ρ/ρ0−1| {mean_abs:.4}, max compression \
         {max_compression:.4}, solver errors density {worst_density:.2e} divergence \
         {worst_divergence:.2e}, dt ≥ {min_dt}, max speed {late_speed:.4}, clamped {clamped}"
    );
    assert!(mean_abs < 0.01, "mean density error {mean_abs}");
    assert!(max_compression < 0.02, "max compression {max_compression}");
    assert!(worst_density <= max_density_error, "{worst_density}");
    assert!(
        worst_divergence <= max_divergence_error,
        "{worst_divergence}"
    );
    // At rest, the step is the caller's, not an acoustic one (WCSPH: 0.4 d / c ≈ 0.6 ms here).
    assert_eq!(min_dt, max_dt);
    let v_scale = (2.0 * 9.81 * depth).sqrt();
    assert!(
        late_speed < 0.05 * v_scale,
        "still moving at {late_speed} m/s"
    );
    // A surface particle that reached a wall plane during the fill can rest there at ρ₀ (the
    // ghost lattice replaces its missing fluid neighbours) and lean on the clamp; bounded to a
    // rare event, and nothing below the floor.
    let rate = clamped as f64 / (f.len() as f64 * 200.0);
    assert!(
        rate < 1e-3,
        "clamped in {:.3} % of particle-steps",
        100.0 * rate
    );
    assert!(f.positions.iter().all(|p| p.z >= 0.0));

    // Pressure from the constant-density solve's accumulated stiffness (`p = κ ρ²/ρ₀`) rises
    // with depth. Its gradient is only roughly hydrostatic: the clamped Jacobi iterations
    // overshoot (measured 1.41 ρ₀g on the debug tank), so the bound is a factor of 2.
    let top = f.positions.iter().map(|p| p.z).fold(0.0, Real::max);
    let band = |lo: Real, hi: Real| {
        let v: Vec<Real> = (0..f.len())
            .filter(|&i| f.positions[i].z >= lo && f.positions[i].z < hi)
            .map(|i| f.pressures[i])
            .collect();
        v.iter().sum::<Real>() / v.len().max(1) as Real
    };
    let bands: Vec<Real> = (0..4)
        .map(|k| band(k as Real * top / 4.0, (k + 1) as Real * top / 4.0))
        .collect();
    eprintln!("DFSPH pressure by band (bottom first): {bands:?}");
    assert!(bands.windows(2).all(|w| w[0] > w[1]), "{bands:?}");
    let gradient = (bands[1] - bands[3]) / (top / 2.0);
    let expect = rho0 * 9.81;
    assert!(
        gradient > 0.5 * expect && gradient < 2.0 * expect,
        "dp/dz {gradient} vs ρ₀g {expect}"
    );
}

/// A caller that ends a time interval exactly (the guided run's iterations) can be left a tiny
/// last step. The constant-density solve must not remove the whole remaining density error
/// within it: over 10 µs that takes velocities of metres per second, which the next steps
/// carry on (a guided run exploded this way). The correction velocity stays that of a
/// regular step.
#[test]
fn a_tiny_step_does_not_kick_a_settled_tank() {
    let (n, layers) = (8, 10);
    let spacing = 0.05;
    let params = dfsph(WcsphParams::for_spacing(spacing, layers as Real * spacing));
    let mut sim = tank(params, n, layers);
    sim.settle(1.0, 0.005, 5.0, 1e-9).unwrap();
    for _ in 0..20 {
        sim.step(0.005, None).unwrap();
    }
    let before = sim
        .fluid
        .velocities
        .iter()
        .map(|v| v.norm())
        .fold(0.0, Real::max);
    let mut after = 0.0 as Real;
    for max_dt in [1e-5, 0.005, 2e-6, 0.005] {
        let info = sim.step(max_dt, None).unwrap();
        after = after.max(info.max_speed);
    }
    eprintln!("settled tank: max speed {before} m/s, after tiny steps {after} m/s");
    assert!(
        after < 0.05 + 2.0 * before,
        "kicked to {after} m/s from {before}"
    );
}

#[test]
fn dfsph_dam_break_stays_in_the_box_and_loses_energy() {
    let spacing = 0.05;
    let (block, t_end) = if release() {
        ([10, 10, 20], 1.5)
    } else {
        ([6, 6, 12], 0.8)
    };
    let height = block[2] as Real * spacing;
    let params = dfsph(WcsphParams::for_spacing(spacing, height));
    let mut sim = dam_break(params, block);
    let domain = *sim.domain();
    let n0 = sim.fluid.len();
    let e0 = sim.kinetic_energy() + sim.potential_energy();
    let (mut e_max, mut clamped, mut worst) = (e0, 0, 0.0 as Real);
    while sim.time() < t_end {
        let info = sim.step(0.005, None).unwrap();
        clamped += info.clamped;
        worst = worst.max(info.density_solve.error);
        e_max = e_max.max(sim.kinetic_energy() + sim.potential_energy());
        let (lo, hi) = (domain.min, domain.max);
        for p in &sim.fluid.positions {
            assert!(
                p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y && p.z >= lo.z,
                "escaped: {p:?}"
            );
        }
    }
    let e1 = sim.kinetic_energy() + sim.potential_energy();
    let front = sim.fluid.positions.iter().map(|p| p.x).fold(0.0, Real::max);
    eprintln!(
        "DFSPH dam break: {} steps, E0 {e0:.3} J, max {e_max:.3} J, end {e1:.3} J, front \
         {front:.2} m, clamps {clamped}, worst density error {worst:.2e}",
        sim.steps()
    );
    assert_eq!(sim.fluid.len(), n0);
    assert!(e_max <= e0 * 1.005, "energy grew: {e0} → {e_max}");
    assert!(e1 < e0, "no dissipation: {e0} → {e1}");
    assert!(front > 0.6 * domain.max.x, "front only at {front}");
    // The clamp is a rare safety net, not the boundary.
    let rate = clamped as f64 / (n0 as f64 * sim.steps() as f64);
    assert!(
        rate < 1e-3,
        "clamped in {:.3} % of particle-steps",
        100.0 * rate
    );
}

/// Runs `steps` steps of a dam break with the given switches, external accelerations on.
fn trajectory(params: WcsphParams, steps: usize) -> (Vec<Vec3>, Vec<Vec3>, Vec<u32>, usize) {
    let mut sim = dam_break(params, [5, 4, 8]);
    let mut rebuilds = 0;
    let mut ext: Vec<Vec3> = (0..sim.fluid.len())
        .map(|i| Vec3::new(0.5 * (i % 7) as Real, 0.0, 0.1))
        .collect();
    for _ in 0..steps {
        let info = sim.step(0.004, Some(&ext)).unwrap();
        rebuilds += usize::from(info.neighbours_rebuilt);
        if info.reordered {
            let order = sim.last_reorder();
            ext = order.iter().map(|&i| ext[i as usize]).collect();
        }
    }
    let f = sim.fluid;
    (f.positions, f.velocities, f.ids, rebuilds)
}

#[test]
fn serial_and_parallel_steps_are_bitwise_identical() {
    let steps = if release() { 60 } else { 25 };
    for (solver, skin) in [
        (PressureSolver::Dfsph(DfsphParams::default()), 0.0),
        (PressureSolver::Dfsph(DfsphParams::default()), 0.01),
        (PressureSolver::Wcsph, 0.01),
    ] {
        let mut params = WcsphParams::for_spacing(0.05, 0.4);
        params.pressure_solver = solver;
        params.neighbour_skin = skin;
        params.reorder_interval = 3;
        params.parallel = false;
        let serial = trajectory(params, steps);
        params.parallel = true;
        let parallel = trajectory(params, steps);
        let one_thread = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| trajectory(params, steps));
        assert_eq!(serial, parallel, "{solver:?}, skin {skin}");
        assert_eq!(parallel, one_thread, "{solver:?}, skin {skin}");
        if skin > 0.0 {
            assert!(serial.3 < steps, "the skin never saved a rebuild");
        }
    }
}

/// A dam break that loses and gains particles between steps (as generation and extinction
/// do): every step's lists must hold every pair closer than the support radius. Returns the
/// final positions and how many steps rebuilt the lists.
fn churning_dam_break(params: WcsphParams, steps: usize) -> (Vec<Vec3>, usize) {
    let mut sim = dam_break(params, [5, 4, 8]);
    let d = params.spacing;
    let mut rebuilds = 0;
    for step in 0..steps {
        // Extinction: a few particles by id. Emission: a short row above the water.
        sim.fluid
            .retain(|_, _, id| !(id as usize + step).is_multiple_of(23));
        if step % 3 == 0 {
            for k in 0..4 {
                let x = Vec3::new(
                    (1.0 + 2.0 * k as Real) * d,
                    (1.0 + ((step / 3) % 3) as Real) * d,
                    9.5 * d,
                );
                sim.add_particle(x, Vec3::new(0.0, 0.0, -0.5)).unwrap();
            }
        }
        let before = sim.fluid.positions.clone();
        let info = sim.step(0.004, None).unwrap();
        rebuilds += usize::from(info.neighbours_rebuilt);
        assert_eq!(
            missing_pairs(&sim, &before),
            0,
            "step {step}: pairs missing"
        );
    }
    (sim.fluid.positions, rebuilds)
}

/// DFSPH without a skin builds no lists (its fused pass scans the grids); the lists it hands
/// out on demand are every step's exact pairs, through extinction and emission.
#[test]
fn lists_on_demand_are_the_exact_lists_of_the_step() {
    let mut params = dfsph(WcsphParams::for_spacing(0.05, 0.4));
    params.neighbour_skin = 0.0;
    params.reorder_interval = 3;
    let h = params.support_radius;
    let mut sim = dam_break(params, [5, 4, 8]);
    for step in 0..8 {
        sim.fluid
            .retain(|_, _, id| !(id as usize + step).is_multiple_of(17));
        if step % 2 == 0 {
            let x = Vec3::new(0.05, 0.05 + 0.01 * step as Real, 0.45);
            sim.add_particle(x, Vec3::zeros()).unwrap();
        }
        let before = sim.fluid.positions.clone();
        sim.step(0.004, None).unwrap();
        let (fluid, boundary) = sim.neighbour_lists();
        assert_eq!(
            fluid.sorted(),
            sph_core::brute_force_neighbours(&before, &before, h),
            "step {step}"
        );
        assert_eq!(
            boundary.sorted(),
            sph_core::brute_force_neighbours(&before, &sim.boundary().positions, h),
            "step {step}"
        );
    }
}

/// The largest distance between corresponding positions of two runs (m).
fn largest_difference(a: &[Vec3], b: &[Vec3]) -> Real {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, Real::max)
}

#[test]
fn verlet_lists_follow_generation_and_extinction() {
    let steps = if release() { 60 } else { 24 };
    for solver in [
        PressureSolver::Wcsph,
        PressureSolver::Dfsph(DfsphParams::default()),
    ] {
        let mut params = WcsphParams::for_spacing(0.05, 0.4);
        params.pressure_solver = solver;
        params.reorder_interval = 0;
        let plain = churning_dam_break(params, steps);
        params.neighbour_skin = 0.2 * params.support_radius;
        let verlet = churning_dam_break(params, steps);
        eprintln!(
            "{solver:?}: {} of {steps} steps rebuilt the lists",
            verlet.1
        );
        // DFSPH's 4 ms steps move the falling rows by more than half the skin in a few
        // steps; WCSPH's acoustic steps are ~10× shorter.
        let most = if solver == PressureSolver::Wcsph {
            steps / 2
        } else {
            steps - 1
        };
        assert!(verlet.1 < most, "rebuilt {} times", verlet.1);
        assert_eq!(plain.0.len(), verlet.0.len());
        if solver == PressureSolver::Wcsph {
            // Only the order of the neighbour sums differs: round-off.
            let worst = largest_difference(&plain.0, &verlet.0);
            assert!(worst < 1e-4 * params.spacing, "positions differ by {worst}");
        }
    }
}

/// The pairs closer than the support radius that `sim`'s lists (built or kept at the start
/// of its last step, from `before`) miss.
fn missing_pairs(sim: &Simulation, before: &[Vec3]) -> usize {
    let h = sim.params().support_radius;
    let (fluid, boundary) = sim.neighbour_lists();
    let exact = sph_core::brute_force_neighbours(before, before, h);
    let walls = sph_core::brute_force_neighbours(before, &sim.boundary().positions, h);
    (0..before.len())
        .map(|i| {
            [(fluid, &exact), (boundary, &walls)]
                .iter()
                .map(|(list, truth)| {
                    let row = list.neighbours(i);
                    truth
                        .neighbours(i)
                        .iter()
                        .filter(|j| !row.contains(j))
                        .count()
                })
                .sum::<usize>()
        })
        .sum()
}

fn centre_of_mass(x: &[Vec3]) -> Vec3 {
    x.iter().sum::<Vec3>() / x.len() as Real
}

fn kinetic_energy(v: &[Vec3]) -> Real {
    0.5 * v.iter().map(|v| v.norm_squared()).sum::<Real>()
}

#[test]
fn verlet_lists_do_not_change_the_physics() {
    // The same forced dam break with and without a skin, stepped side by side. The kernels
    // vanish beyond the support radius, so a skin list that holds every pair within it sums
    // the same forces in another order: round-off. That is the invariant, checked on every
    // step: no pair closer than the support radius is missing from the kept lists.
    //
    // How far the runs then drift apart depends on the solver. WCSPH's explicit forces carry
    // the round-off unchanged: the positions agree to ~1e-7 m. DFSPH's solves stop at a
    // tolerance, and a round-off difference that changes one iteration count changes every
    // later step by the order of that tolerance; the forced dam break is chaotic, so these
    // differences grow until the particles' paths are no longer comparable (measured: a few
    // 1e-2 m after 80 release-size steps). For DFSPH the test therefore compares the first
    // steps, where the difference is still of the solver's tolerance, and then the flow as a
    // whole: its centre of mass and kinetic energy, which a missing neighbour (particles
    // overlapping by ~d, a burst of pressure) would change.
    let steps = if release() { 80 } else { 30 };
    for solver in [
        PressureSolver::Wcsph,
        PressureSolver::Dfsph(DfsphParams::default()),
    ] {
        let mut params = WcsphParams::for_spacing(0.05, 0.4);
        params.pressure_solver = solver;
        params.reorder_interval = 0;
        let d = params.spacing;
        let mut plain = dam_break(params, [5, 4, 8]);
        params.neighbour_skin = 0.2 * params.support_radius;
        let mut verlet = dam_break(params, [5, 4, 8]);
        let ext: Vec<Vec3> = (0..plain.fluid.len())
            .map(|i| Vec3::new(0.5 * (i % 7) as Real, 0.0, 0.1))
            .collect();
        let (mut rebuilds, mut early, mut worst_com, mut worst_energy) = (0, 0.0, 0.0, 0.0);
        for step in 0..steps {
            let before = verlet.fluid.positions.clone();
            plain.step(0.004, Some(&ext)).unwrap();
            let info = verlet.step(0.004, Some(&ext)).unwrap();
            rebuilds += usize::from(info.neighbours_rebuilt);
            assert_eq!(
                missing_pairs(&verlet, &before),
                0,
                "step {step}: pairs missing"
            );
            assert_eq!(plain.fluid.ids, verlet.fluid.ids);
            let (a, b) = (&plain.fluid, &verlet.fluid);
            if step < 5 {
                early = largest_difference(&a.positions, &b.positions).max(early);
            }
            worst_com = (centre_of_mass(&a.positions) - centre_of_mass(&b.positions))
                .norm()
                .max(worst_com);
            let (ea, eb) = (kinetic_energy(&a.velocities), kinetic_energy(&b.velocities));
            worst_energy = ((ea - eb).abs() / ea.max(1e-6)).max(worst_energy);
        }
        let worst = largest_difference(&plain.fluid.positions, &verlet.fluid.positions);
        eprintln!(
            "{solver:?}: {rebuilds} of {steps} steps rebuilt the lists; position difference \
             {early:.2e} m in the first 5 steps, {worst:.2e} m at the end; centre of mass \
             within {worst_com:.2e} m, kinetic energy within {:.2} %",
            100.0 * worst_energy
        );
        assert!(rebuilds < steps / 2, "rebuilt {rebuilds} times");
        match solver {
            PressureSolver::Wcsph => assert!(worst < 1e-4 * d, "positions differ by {worst}"),
            _ => {
                assert!(early < 1e-3 * d, "first steps differ by {early}");
                assert!(
                    worst_com < 0.02 * d,
                    "centres of mass differ by {worst_com}"
                );
                assert!(
                    worst_energy < 0.05,
                    "kinetic energies differ by {worst_energy}"
                );
            }
        }
    }
}

/// Runs `f` on the DFSPH geometry of `positions` (fluid and boundary lists within the support
/// radius of `params`).
fn with_geometry<R>(
    positions: &[Vec3],
    boundary: &BoundaryParticles,
    params: &WcsphParams,
    parallel: bool,
    f: impl FnOnce(&DfsphGeometry<'_>) -> R,
) -> R {
    with_geometry_reach(positions, boundary, params, parallel, 1.0, f)
}

/// [`with_geometry`] with the fluid list built `reach` times the support radius wide (a
/// Verlet list's skin).
fn with_geometry_reach<R>(
    positions: &[Vec3],
    boundary: &BoundaryParticles,
    params: &WcsphParams,
    parallel: bool,
    reach: Real,
    f: impl FnOnce(&DfsphGeometry<'_>) -> R,
) -> R {
    let h = params.support_radius;
    let kernels = Kernels::new(h);
    let grid = NeighbourGrid::build(positions, h, parallel).unwrap();
    let fluid_neighbours = grid.query(positions, h * reach, parallel);
    let boundary_neighbours = boundary.grid().query(positions, h, parallel);
    f(&DfsphGeometry {
        positions,
        fluid_neighbours: &fluid_neighbours,
        fluid_grid: None,
        boundary,
        boundary_neighbours: &boundary_neighbours,
        kernels: &kernels,
        volume: params.particle_mass() / params.rest_density,
        parallel,
    })
}

fn random_cloud() -> impl Strategy<Value = (Vec<Vec3>, Vec<Real>)> {
    (2usize..300).prop_flat_map(|n| {
        (
            prop::collection::vec(
                (0.0f32..0.4, 0.0f32..0.4, 0.0f32..0.4).prop_map(|(x, y, z)| Vec3::new(x, y, z)),
                n,
            ),
            prop::collection::vec(0.0f32..50.0, n),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// The DFSPH pressure update is a pair force: on an isolated cluster (no boundary) the
    /// momentum change of any stiffness field sums to zero.
    #[test]
    fn dfsph_pressure_conserves_momentum((positions, kappa) in random_cloud(), parallel in any::<bool>()) {
        let params = WcsphParams::for_spacing(0.05, 1.0);
        let boundary = BoundaryParticles::default();
        let mut acc = vec![Vec3::zeros(); positions.len()];
        with_geometry(&positions, &boundary, &params, parallel, |g| {
            pressure_accelerations(g, &PairGradients::new(g), &kappa, &mut acc)
        });
        let total: Vec3 = acc.iter().sum();
        let scale: Real = acc.iter().map(|a| a.norm()).sum::<Real>().max(1e-20);
        prop_assert!(total.norm() <= 1e-4 * scale, "net {} vs {}", total.norm(), scale);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// The Jacobi passes read the gradients stored once per step; they must equal the
    /// formulas with every kernel gradient evaluated afresh (fluid and boundary pairs).
    #[test]
    fn stored_gradients_give_the_direct_divergence_and_pressure(
        (positions, kappa) in random_cloud(),
        speeds in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 300),
        parallel in any::<bool>(),
    ) {
        let params = WcsphParams::for_spacing(0.05, 1.0);
        let h = params.support_radius;
        let kernels = Kernels::new(h);
        let w = &kernels.cubic;
        let n = positions.len();
        let velocities: Vec<Vec3> = speeds[..n].iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
        let wall: Vec<Vec3> = lattice_block(Vec3::new(0.0, 0.0, -0.1), [9, 9, 2], 0.05);
        let volumes: Vec<Real> = (0..wall.len()).map(|k| 1e-4 * (1.0 + (k % 3) as Real)).collect();
        let boundary = BoundaryParticles::new(wall, volumes, h).unwrap();
        let grid = NeighbourGrid::build(&positions, h, parallel).unwrap();
        let fluid_neighbours = grid.query(&positions, h, parallel);
        let boundary_neighbours = boundary.grid().query(&positions, h, parallel);
        let volume = params.particle_mass() / params.rest_density;
        let mut div = vec![0.0; n];
        let mut acc = vec![Vec3::zeros(); n];
        with_geometry(&positions, &boundary, &params, parallel, |g| {
            let gradients = PairGradients::new(g);
            divergences(g, &gradients, &velocities, &mut div);
            pressure_accelerations(g, &gradients, &kappa, &mut acc);
        });
        for i in 0..n {
            let (xi, vi) = (positions[i], velocities[i]);
            let (mut d, mut a) = (0.0, Vec3::zeros());
            let mut scale = 0.0;
            for &j in fluid_neighbours.neighbours(i) {
                let gw = w.gradient(&(xi - positions[j as usize]));
                d += volume * (vi - velocities[j as usize]).dot(&gw);
                a -= gw * (volume * (kappa[i] + kappa[j as usize]));
                scale += volume * gw.norm() * (1.0 + kappa[i] + kappa[j as usize]);
            }
            for &b in boundary_neighbours.neighbours(i) {
                let b = b as usize;
                let gw = w.gradient(&(xi - boundary.positions[b])) * boundary.volumes[b];
                d += vi.dot(&gw);
                a -= gw * kappa[i];
                scale += gw.norm() * (1.0 + kappa[i]);
            }
            let tol = 1e-4 * scale.max(1e-6);
            prop_assert!((div[i] - d).abs() <= tol, "divergence {} vs {}", div[i], d);
            prop_assert!((acc[i] - a).norm() <= tol, "pressure {} vs {}", acc[i], a);
        }
    }
}

/// The DFSPH passes of one geometry: divergence, pressure and non-pressure accelerations.
type Passes = (Vec<Real>, Vec<Vec3>, Vec<Vec3>);

fn passes(
    g: &DfsphGeometry<'_>,
    v: &[Vec3],
    kappa: &[Real],
    rho: &[Real],
    p: &WcsphParams,
) -> Passes {
    let n = v.len();
    let gradients = PairGradients::new(g);
    let (mut div, mut acc, mut other) =
        (vec![0.0; n], vec![Vec3::zeros(); n], vec![Vec3::zeros(); n]);
    divergences(g, &gradients, v, &mut div);
    pressure_accelerations(g, &gradients, kappa, &mut acc);
    non_pressure_accelerations(
        g,
        &gradients,
        v,
        rho,
        p.particle_mass(),
        p.viscosity,
        p.boundary_viscosity,
        p.gravity,
        None,
        &mut other,
    );
    (div, acc, other)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    /// The passes read only the compacted pairs inside the support radius: a list with a
    /// Verlet skin's extra entries gives the same values, and the non-pressure accelerations
    /// equal WCSPH's force loop with the pressure switched off.
    #[test]
    fn skin_entries_change_nothing_and_viscosity_matches_the_force_loop(
        (positions, kappa) in random_cloud(),
        speeds in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 300),
        reach in 1.05f32..1.6,
        parallel in any::<bool>(),
    ) {
        let mut params = WcsphParams::for_spacing(0.05, 1.0);
        params.boundary_viscosity = 0.7 * params.viscosity;
        let h = params.support_radius;
        let n = positions.len();
        let velocities: Vec<Vec3> = speeds[..n].iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
        let densities: Vec<Real> = (0..n).map(|k| 950.0 + (k % 7) as Real * 15.0).collect();
        let wall: Vec<Vec3> = lattice_block(Vec3::new(0.0, 0.0, -0.1), [9, 9, 2], 0.05);
        let volumes: Vec<Real> = (0..wall.len()).map(|k| 1e-4 * (1.0 + (k % 3) as Real)).collect();
        let boundary = BoundaryParticles::new(wall, volumes, h).unwrap();
        let exact = with_geometry(&positions, &boundary, &params, parallel, |g| {
            passes(g, &velocities, &kappa, &densities, &params)
        });
        let skinned = with_geometry_reach(&positions, &boundary, &params, parallel, reach, |g| {
            passes(g, &velocities, &kappa, &densities, &params)
        });
        for i in 0..n {
            prop_assert!((exact.0[i] - skinned.0[i]).abs() <= 1e-5 * (1.0 + exact.0[i].abs()));
            prop_assert!((exact.1[i] - skinned.1[i]).norm() <= 1e-5 * (1.0 + exact.1[i].norm()));
            prop_assert!((exact.2[i] - skinned.2[i]).norm() <= 1e-5 * (1.0 + exact.2[i].norm()));
        }
        // WCSPH's loop with zero pressures is viscosity, friction and gravity alone.
        let mut fluid = sph_core::FluidParticles::new();
        for (x, v) in positions.iter().zip(&velocities) {
            fluid.push(*x, *v, 1000.0).unwrap();
        }
        fluid.densities.clone_from(&densities);
        let grid = NeighbourGrid::build(&positions, h, parallel).unwrap();
        let fl = grid.query(&positions, h, parallel);
        let bl = boundary.grid().query(&positions, h, parallel);
        let mut reference = vec![Vec3::zeros(); n];
        sph_core::wcsph::compute_accelerations(
            &fluid, &fl, &boundary, &bl, &Kernels::new(h), params.particle_mass(), &params, None,
            &mut reference,
        );
        for (ours, theirs) in exact.2.iter().zip(&reference) {
            let tol = 1e-4 * (1.0 + theirs.norm());
            prop_assert!((ours - theirs).norm() <= tol, "{} vs {}", ours, theirs);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// The fused pass scanning the grid (no fluid–fluid list) stores the list's pairs in the
    /// list's order: every output and every pass is bit for bit the list path's, for any cell
    /// size of the grid, serial or parallel, and across several pair chunks.
    #[test]
    fn the_grid_scan_equals_the_list_bit_for_bit(
        (positions, kappa) in random_cloud(),
        speeds in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 1200),
        copies in 1usize..5,
        cell in prop::sample::select(vec![0.5f32, 1.0]),
        parallel in any::<bool>(),
    ) {
        // Up to 1200 particles: more than two chunks of `PAIR_CHUNK`.
        let positions: Vec<Vec3> = (0..copies)
            .flat_map(|c| positions.iter().map(move |x| x + Vec3::new(0.37 * c as Real, 0.0, 0.0)))
            .collect();
        let kappa: Vec<Real> = (0..copies).flat_map(|_| kappa.iter().copied()).collect();
        let params = WcsphParams::for_spacing(0.05, 1.0);
        let h = params.support_radius;
        let n = positions.len();
        let velocities: Vec<Vec3> = speeds[..n].iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
        let densities: Vec<Real> = (0..n).map(|k| 950.0 + (k % 7) as Real * 15.0).collect();
        let wall: Vec<Vec3> = lattice_block(Vec3::new(0.0, 0.0, -0.1), [9, 9, 2], 0.05);
        let volumes: Vec<Real> = (0..wall.len()).map(|k| 1e-4 * (1.0 + (k % 3) as Real)).collect();
        let boundary = BoundaryParticles::new(wall, volumes, h).unwrap();
        let kernels = Kernels::new(h);
        let grid = NeighbourGrid::build(&positions, cell * h, parallel).unwrap();
        let fluid_neighbours = grid.query(&positions, h, parallel);
        let boundary_neighbours = boundary.grid().query(&positions, h, parallel);
        let mut g = DfsphGeometry {
            positions: &positions,
            fluid_neighbours: &fluid_neighbours,
            fluid_grid: None,
            boundary: &boundary,
            boundary_neighbours: &boundary_neighbours,
            kernels: &kernels,
            volume: params.particle_mass() / params.rest_density,
            parallel,
        };
        let fused = |g: &DfsphGeometry<'_>| {
            let (mut rho, mut alpha, mut div, mut count) =
                (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0; n]);
            let mut gradients = PairGradients::default();
            sph_core::dfsph::density_factor_divergence(
                g, params.particle_mass(), params.rest_density, &velocities, &mut rho,
                &mut alpha, &mut div, &mut count, &mut gradients,
            );
            (rho, alpha, div, count, gradients.pair_count())
        };
        let by_list = (fused(&g), passes(&g, &velocities, &kappa, &densities, &params));
        let empty = sph_core::NeighbourList::default();
        g.fluid_neighbours = &empty;
        g.fluid_grid = Some(&grid);
        let by_grid = (fused(&g), passes(&g, &velocities, &kappa, &densities, &params));
        prop_assert_eq!(by_list, by_grid);
    }
}

#[test]
fn invalid_dfsph_parameters_are_typed_errors() {
    let domain = Domain::new(Vec3::zeros(), Vec3::repeat(1.0), SideWalls::CLOSED).unwrap();
    for edit in [
        (|d: &mut DfsphParams| d.max_density_error = 0.0) as fn(&mut DfsphParams),
        |d| d.max_divergence_error = Real::NAN,
        |d| d.max_iterations = 0,
        |d| d.min_iterations = d.max_iterations + 1,
    ] {
        let mut d = DfsphParams::default();
        edit(&mut d);
        let p = WcsphParams {
            pressure_solver: PressureSolver::Dfsph(d),
            ..WcsphParams::default()
        };
        assert!(Simulation::new(p, domain, vec![]).is_err(), "{d:?}");
    }
    let p = WcsphParams {
        neighbour_skin: -0.01,
        ..WcsphParams::default()
    };
    assert!(Simulation::new(p, domain, vec![]).is_err());
}
