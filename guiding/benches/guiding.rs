//! One guided step at 50k fluid and 50k target particles: the guiding accelerations
//! (coverage factors, cross-set search, eqs. 6–7) plus one WCSPH step that applies them.
//!
//! `cargo bench -p guiding`. Also times the plain WCSPH step on the same fluid for reference.

use criterion::{Criterion, criterion_group, criterion_main};
use guiding::{GuidingParams, GuidingWorkspace, TargetParticles, guiding_accelerations};
use sph_core::{Domain, Real, SideWalls, Simulation, Vec3, WcsphParams, lattice_block};
use std::hint::black_box;

fn setup() -> (Simulation, TargetParticles) {
    let d = 0.02;
    let (nx, ny, nz) = (50usize, 50usize, 20usize);
    let depth = nz as Real * d;
    let params = WcsphParams::for_spacing(d, depth);
    let domain = Domain::new(
        Vec3::zeros(),
        Vec3::new(nx as Real * d, ny as Real * d, 2.0 * depth),
        SideWalls::CLOSED,
    )
    .unwrap();
    let mut sim = Simulation::new(params, domain, vec![]).unwrap();
    for p in lattice_block(Vec3::zeros(), [nx, ny, nz], d) {
        sim.add_particle(p, Vec3::zeros()).unwrap();
    }
    // Leave the lattice first, as the other benches do (and the arrays get cell-reordered).
    for _ in 0..20 {
        sim.step(0.002, None).unwrap();
    }
    // 50k targets: a wavy surface layer over the 50 × 50 sites and copies every spacing below.
    let mut targets = TargetParticles::default();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = ((i as Real + 0.5) * d, (j as Real + 0.5) * d);
                let top = depth + 0.01 * (8.0 * x).sin() * (5.0 * y).cos();
                targets.positions.push(Vec3::new(x, y, top - k as Real * d));
                targets.velocities.push(Vec3::new(0.1, 0.0, 0.0));
                targets.ids.push(targets.ids.len() as u32);
                targets.layers.push(k as u16);
            }
        }
    }
    (sim, targets)
}

fn bench(c: &mut Criterion) {
    let (mut sim, targets) = setup();
    let params = GuidingParams::default();
    let mut ws = GuidingWorkspace::default();
    let mut ext = Vec::new();
    let mut group = c.benchmark_group("guiding");
    group.sample_size(10);
    group.bench_function(
        format!("accelerations/{}f_{}t", sim.fluid.len(), targets.len()),
        |b| {
            b.iter(|| {
                guiding_accelerations(
                    &sim.fluid,
                    &targets,
                    sim.params(),
                    &params,
                    &mut ws,
                    &mut ext,
                )
                .unwrap();
                black_box(ext.len())
            })
        },
    );
    group.bench_function(format!("wcsph_step_only/{}f", sim.fluid.len()), |b| {
        b.iter(|| black_box(sim.step(0.002, None).unwrap()))
    });
    group.bench_function(
        format!("guided_step/{}f_{}t", sim.fluid.len(), targets.len()),
        |b| {
            b.iter(|| {
                guiding_accelerations(
                    &sim.fluid,
                    &targets,
                    sim.params(),
                    &params,
                    &mut ws,
                    &mut ext,
                )
                .unwrap();
                black_box(sim.step(0.002, Some(&ext)).unwrap())
            })
        },
    );
    group.finish();
}

criterion_group!(guided, bench);
criterion_main!(guided);
