use sph_core::{
    Domain, Isometry3, Obstacle, Real, SideWalls, Simulation, Vec3, WcsphParams, lattice_block,
};

/// The release-size scenarios: in release builds, and in any build with
/// `FLUIDREC_RELEASE_SIZES` set (CI runs them so in the dev profile, where this crate is
/// optimised like a release build).
fn release() -> bool {
    !cfg!(debug_assertions) || std::env::var_os("FLUIDREC_RELEASE_SIZES").is_some()
}

/// A closed tank filled with a lattice block, `n × n × layers` particles.
fn tank(n: usize, layers: usize, spacing: Real) -> Simulation {
    let depth = layers as Real * spacing;
    let params = WcsphParams::for_spacing(spacing, depth);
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

#[test]
fn hydrostatic_tank_settles_at_rest_density() {
    let (n, layers) = if release() { (20, 20) } else { (10, 12) };
    let spacing = 0.05;
    let mut sim = tank(n, layers, spacing);
    let depth = layers as Real * spacing;
    let v_scale = (2.0 * 9.81 * depth).sqrt();
    // Settle with velocity damping (the paper settles before guiding), then run free: an
    // equilibrium must stay at rest without the damping.
    let rms = |sim: &Simulation| {
        (2.0 * sim.kinetic_energy() / (sim.particle_mass() as f64 * sim.fluid.len() as f64)).sqrt()
            as Real
    };
    let mut early_speed: Real = 0.0;
    let mut early_rms: Real = 0.0;
    while sim.time() < 0.3 {
        early_speed = early_speed.max(sim.step(0.01, None).unwrap().max_speed);
        early_rms = early_rms.max(rms(&sim));
    }
    sim.settle(2.0, 0.01, 5.0, 1e-9).unwrap();
    let mut max_clamped = 0;
    let mut late_speed: Real = 0.0;
    let mut late_rms: Real = 0.0;
    let t_free = sim.time() + 1.0;
    while sim.time() < t_free {
        let info = sim.step(0.01, None).unwrap();
        max_clamped = max_clamped.max(info.clamped);
        late_speed = late_speed.max(info.max_speed);
        late_rms = late_rms.max(rms(&sim));
    }
    let rho0 = sim.params().rest_density;
    let f = &sim.fluid;
    // Interior particles (away from the free surface, whose kernel support is cut off).
    let top = f.positions.iter().map(|p| p.z).fold(0.0, Real::max);
    let interior: Vec<usize> = (0..f.len())
        .filter(|&i| f.positions[i].z < top - sim.params().support_radius)
        .collect();
    let mean_err: Real = interior
        .iter()
        .map(|&i| (f.densities[i] / rho0 - 1.0).abs())
        .sum::<Real>()
        / interior.len() as Real;
    // Compression error over all particles (the incompressible-SPH literature's measure).
    let compression: Real = f
        .densities
        .iter()
        .map(|&r| (r / rho0 - 1.0).max(0.0))
        .sum::<Real>()
        / f.len() as Real;
    let mean_all: Real = f
        .densities
        .iter()
        .map(|&r| (r / rho0 - 1.0).abs())
        .sum::<Real>()
        / f.len() as Real;
    eprintln!("mean |ρ/ρ0−1| over all particles {mean_all:.4}");
    assert!(
        mean_all < 0.01,
        "density error over all particles {mean_all}"
    );
    eprintln!(
        "tank {n}x{n}x{layers}: mean |ρ/ρ0−1| interior {mean_err:.4}, compression {compression:.4}, \
         max speed early {early_speed:.3} late {late_speed:.4}, RMS speed early {early_rms:.4} late {late_rms:.4}, \
         clamped {max_clamped}"
    );
    assert!(mean_err < 0.01, "interior density error {mean_err}");
    assert!(compression < 0.01, "compression {compression}");
    // At rest: the bulk (RMS speed) below 1 % of the free-fall speed and a tenth of what the
    // filling stirred up; single surface particles jitter more, so the maximum gets 5 %.
    assert!(
        late_rms < 0.01 * v_scale,
        "still moving: RMS {late_rms} m/s"
    );
    assert!(
        late_rms < 0.1 * early_rms,
        "RMS speed did not decay: {early_rms} → {late_rms}"
    );
    assert!(
        late_speed < 0.05 * v_scale,
        "a particle still moves at {late_speed} m/s"
    );
    assert_eq!(max_clamped, 0, "the floor/walls needed the safety clamp");
    assert!(f.positions.iter().all(|p| p.z >= 0.0));

    // Pressure increases with depth: compare bands of height.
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
    eprintln!("pressure by band (bottom first): {bands:?}");
    assert!(
        bands.windows(2).all(|w| w[0] > w[1]),
        "pressure not decreasing with height: {bands:?}"
    );
    // Hydrostatic gradient between the interior bands (the floor band carries the wall's
    // extra compression): dp/dz ≈ ρ₀ g within SPH's gradient error.
    let gradient = (bands[1] - bands[3]) / (top / 2.0);
    let expect = rho0 * 9.81;
    assert!(
        (gradient - expect).abs() < 0.3 * expect,
        "dp/dz {gradient} vs ρ₀g {expect}"
    );
}

#[test]
fn dam_break_stays_in_the_box_and_loses_energy() {
    let spacing = 0.05;
    let (block, length, t_end) = if release() {
        ([10, 10, 20], 1.0, 1.5)
    } else {
        ([6, 6, 12], 0.6, 0.8)
    };
    let height = block[2] as Real * spacing;
    let params = WcsphParams::for_spacing(spacing, height);
    let width = block[1] as Real * spacing;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(length, width, 2.0 * height),
        SideWalls::CLOSED,
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::zeros(), block, spacing) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    let n0 = sim.fluid.len();
    let e0 = sim.kinetic_energy() + sim.potential_energy();
    let mut e_max = e0;
    let mut clamped = 0;
    while sim.time() < t_end {
        let info = sim.step(0.01, None).unwrap();
        clamped += info.clamped;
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
        "dam break: E0 {e0:.3} J, max {e_max:.3} J, end {e1:.3} J, front at {front:.2} m, clamps {clamped}"
    );
    assert_eq!(sim.fluid.len(), n0);
    assert!(e_max <= e0 * 1.005, "energy grew: {e0} → {e_max}");
    assert!(e1 < e0, "no dissipation: {e0} → {e1}");
    // The water did flow: the front reached the far half of the tank.
    assert!(front > 0.6 * length, "front only at {front}");
}

#[test]
fn fluid_does_not_enter_obstacles() {
    let spacing = 0.05;
    let params = WcsphParams::for_spacing(spacing, 0.5);
    let domain = Domain::new(Vec3::zeros(), Vec3::new(0.8, 0.8, 1.2), SideWalls::CLOSED).unwrap();
    let ball = Obstacle::ball(0.15, Isometry3::translation(0.4, 0.4, 0.2)).unwrap();
    let cube = Obstacle::cuboid(
        Vec3::new(0.1, 0.1, 0.1),
        Isometry3::translation(0.15, 0.15, 0.1),
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![ball, cube]).unwrap();
    let block = if release() { [16, 16, 8] } else { [12, 12, 6] };
    for p in lattice_block(Vec3::new(0.0, 0.0, 0.5), block, spacing) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    let mut clamped = 0;
    while sim.time() < 0.6 {
        clamped += sim.step(0.01, None).unwrap().clamped;
        for p in &sim.fluid.positions {
            assert!(
                !sim.obstacles().iter().any(|o| o.contains(p)),
                "particle inside an obstacle at {p:?}"
            );
        }
    }
    eprintln!("obstacles: {} clamps over {} steps", clamped, sim.steps());
    // The boundary particles do the work; the clamp is a rare safety net.
    let rate = clamped as f64 / (sim.fluid.len() as f64 * sim.steps() as f64);
    assert!(
        rate < 0.01,
        "clamped in {:.2} % of particle-steps",
        100.0 * rate
    );
}

#[test]
fn open_sides_let_particles_leave() {
    let spacing = 0.05;
    let params = WcsphParams::for_spacing(spacing, 0.5);
    let domain = Domain::new(Vec3::zeros(), Vec3::new(0.5, 0.5, 1.0), SideWalls::OPEN).unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::new(0.0, 0.0, 0.0), [10, 10, 6], spacing) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    sim.advance(0.5, 0.01).unwrap();
    let outside = sim
        .fluid
        .positions
        .iter()
        .filter(|p| p.x < 0.0 || p.x > 0.5 || p.y < 0.0 || p.y > 0.5)
        .count();
    assert!(outside > 0, "nothing flowed out of the open sides");
}

#[test]
fn invalid_parameters_are_typed_errors() {
    let domain = Domain::new(Vec3::zeros(), Vec3::repeat(1.0), SideWalls::CLOSED).unwrap();
    for edit in [
        (|p: &mut WcsphParams| p.spacing = 0.0) as fn(&mut WcsphParams),
        |p| p.support_radius = -1.0,
        |p| p.rest_density = -1000.0,
        |p| p.speed_of_sound = Real::NAN,
        |p| p.viscosity = -1.0,
        |p| p.gravity.x = Real::INFINITY,
    ] {
        let mut p = WcsphParams::default();
        edit(&mut p);
        assert!(Simulation::new(p, domain, vec![]).is_err(), "{p:?}");
    }
    let mut sim = Simulation::new(WcsphParams::default(), domain, vec![]).unwrap();
    assert!(
        sim.add_particle(Vec3::new(Real::NAN, 0.0, 0.0), Vec3::zeros())
            .is_err()
    );
    sim.add_particle(Vec3::repeat(0.5), Vec3::zeros()).unwrap();
    assert!(sim.step(0.0, None).is_err());
    assert!(sim.step(0.01, Some(&[])).is_err());
    assert!(
        sim.step(0.01, Some(&[Vec3::new(Real::NAN, 0.0, 0.0)]))
            .is_err()
    );
    sim.fluid.positions[0].x = Real::NAN;
    assert!(sim.step(0.01, None).is_err());
}

/// A fluid pushed far beyond anything gravity does (10⁵ m/s² on every particle) is stopped
/// with `SphError::Unstable` within a few steps, by either solver, instead of stepping on in
/// ever shorter CFL steps.
#[test]
fn a_blown_up_fluid_is_stopped_not_stepped_forever() {
    for solver in [
        sph_core::PressureSolver::Wcsph,
        sph_core::PressureSolver::Dfsph(sph_core::DfsphParams::default()),
    ] {
        let spacing = 0.02;
        let mut params = WcsphParams::for_spacing(spacing, 4.0 * spacing);
        params.pressure_solver = solver;
        let extent = 8.0 * spacing;
        let domain = Domain::new(Vec3::zeros(), Vec3::repeat(extent), SideWalls::CLOSED).unwrap();
        let mut sim = Simulation::new(params, domain, vec![]).unwrap();
        for p in lattice_block(Vec3::zeros(), [4, 4, 4], spacing) {
            sim.add_particle(p, Vec3::zeros()).unwrap();
        }
        let push = vec![Vec3::new(1e5, 0.0, 0.0); sim.fluid.len()];
        let limit = sim.params().unstable_speed;
        let mut outcome = None;
        for _ in 0..1000 {
            match sim.step(0.01, Some(&push)) {
                Ok(info) => assert!(info.max_speed <= limit, "{solver:?}: {info:?}"),
                Err(e) => {
                    outcome = Some(e);
                    break;
                }
            }
        }
        match outcome {
            Some(sph_core::SphError::Unstable {
                speed, limit: l, ..
            }) => {
                assert!(speed > l && l == limit, "{solver:?}: {speed} vs {l}");
            }
            other => panic!(
                "{solver:?}: expected Unstable, got {other:?} after {} steps",
                sim.steps()
            ),
        }
        assert!(sim.steps() < 100, "{solver:?}: {} steps", sim.steps());
    }
}
