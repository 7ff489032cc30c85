//! Neighbour search and full WCSPH steps at 10k, 50k and 200k particles.
//!
//! `cargo bench -p sph-core`. The neighbour search is timed as the solver runs it (cells of
//! half the support radius). The scene is a dam-break block (spacing 0.05, support 0.1,
//! ρ₀ = 1000) in a closed tank twice the block's length, advanced 20 steps before timing so the
//! particles are no longer on a lattice.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use sph_core::{
    Domain, NeighbourGrid, Real, SideWalls, Simulation, Vec3, WcsphParams, lattice_block,
};
use std::hint::black_box;

/// A dam-break block of about `n` particles: square footprint, twice as tall as wide.
pub fn dam_break(n: usize) -> Simulation {
    let spacing = 0.05;
    let side = ((n as f64 / 2.0).cbrt().round() as usize).max(2);
    let block = [side, side, 2 * side];
    let height = block[2] as Real * spacing;
    let params = WcsphParams::for_spacing(spacing, height);
    let len = 2.0 * side as Real * spacing;
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(len, side as Real * spacing, 1.5 * height),
        SideWalls::CLOSED,
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::zeros(), block, spacing) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    for _ in 0..20 {
        sim.step(0.002, None).unwrap();
    }
    sim
}

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("sph");
    group.sample_size(10);
    for n in [10_000usize, 50_000, 200_000] {
        let mut sim = dam_break(n);
        let count = sim.fluid.len() as u64;
        group.throughput(Throughput::Elements(count));
        let h = sim.params().support_radius;
        group.bench_with_input(BenchmarkId::new("neighbour_search", count), &n, |b, _| {
            let mut grid = NeighbourGrid::default();
            let mut list = Default::default();
            b.iter(|| {
                grid.rebuild(&sim.fluid.positions, 0.5 * h, true).unwrap();
                grid.query_into(&sim.fluid.positions, h, true, &mut list);
                black_box(list.pair_count())
            })
        });
        group.bench_with_input(BenchmarkId::new("wcsph_step", count), &n, |b, _| {
            b.iter(|| black_box(sim.step(0.002, None).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(sph, benches);
criterion_main!(sph);
