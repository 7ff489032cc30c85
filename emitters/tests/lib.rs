//! Generation and extinction scenarios.

use emitters::{EmitterParams, Emitters};
use sph_core::{NeighbourGrid, Real, Simulation, Vec3, WcsphParams};

/// The release-size scenarios: in release builds, and in any build with
/// `FLUIDREC_RELEASE_SIZES` set (CI runs them so in the dev profile, where this crate is
/// optimised like a release build).
fn release() -> bool {
    !cfg!(debug_assertions) || std::env::var_os("FLUIDREC_RELEASE_SIZES").is_some()
}

fn scene(spacing: Real) -> (Simulation, Emitters) {
    let size = if release() { [0.6, 0.4] } else { [0.3, 0.2] };
    let p = EmitterParams::for_region([0.0, 0.0], size, 0.08, spacing);
    let e = Emitters::new(p).unwrap();
    let sph = WcsphParams::for_spacing(spacing, 0.08);
    let sim = Simulation::new(sph, e.domain(), vec![]).unwrap();
    (sim, e)
}

#[test]
fn particle_count_settles_and_births_have_room() {
    let spacing = 0.02;
    let (mut sim, mut e) = scene(spacing);
    e.fill(&mut sim).unwrap();
    let mut counts = Vec::new();
    let mut born_total = 0;
    let mut died_total = 0;
    let extinction = e.params().extinction_distance;
    for step in 0..2000 {
        sim.step(0.002, None).unwrap();
        let before: Vec<Vec3> = sim.fluid.positions.clone();
        let n_before = before.len();
        let added = e.emit(&mut sim).unwrap();
        born_total += added;
        if added > 0 {
            // Every new particle has at least half a spacing of room.
            let grid = NeighbourGrid::build(&before, 0.5 * spacing, false).unwrap();
            for x in &sim.fluid.positions[n_before..] {
                let mut close = 0;
                grid.for_each_neighbour(x, 0.5 * spacing, |_, _| close += 1);
                assert_eq!(close, 0, "particle born on top of another at {x:?}");
            }
        }
        // Extinction removes exactly the particles beyond the distance.
        let beyond = sim
            .fluid
            .positions
            .iter()
            .filter(|x| e.params().distance_outside(x) > extinction || x.z <= -spacing)
            .count();
        let died = e.extinguish(&mut sim);
        assert_eq!(died, beyond);
        died_total += died;
        assert!(
            sim.fluid
                .positions
                .iter()
                .all(|x| e.params().distance_outside(x) <= extinction)
        );
        if step % 100 == 99 {
            counts.push(sim.fluid.len());
        }
    }
    eprintln!("counts every 100 steps: {counts:?}; born {born_total}, died {died_total}");
    assert!(
        born_total > 0 && died_total > 0,
        "no inflow/outflow happened"
    );
    // The last 1000 steps stay within ±5 % of their mean.
    let tail = &counts[counts.len() / 2..];
    let mean = tail.iter().sum::<usize>() as f64 / tail.len() as f64;
    for &c in tail {
        assert!(
            (c as f64 - mean).abs() <= 0.05 * mean,
            "count {c} vs mean {mean}: {counts:?}"
        );
    }
}

#[test]
fn emission_respects_the_period() {
    let (mut sim, mut e) = scene(0.02);
    assert!(
        e.emit(&mut sim).unwrap() > 0,
        "an empty scene gets particles"
    );
    // Right after, nothing (the period has not passed), even though there is room.
    sim.fluid.retain(|_, _, _| false);
    sim.step(0.001, None).unwrap();
    assert_eq!(e.emit(&mut sim).unwrap(), 0);
    while sim.time() < 0.021 {
        sim.step(0.005, None).unwrap();
    }
    assert!(e.emit(&mut sim).unwrap() > 0);
}
