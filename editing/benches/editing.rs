//! Editing on frames of realistic size.
//!
//! `cargo bench -p editing`: the id buffer of a 100k-particle surface frame (316 × 316 sites,
//! pixels of d/2, splats of d/√2) and a click selection on it; the fusion of a 100 × 100-site
//! feature into a 200 × 200-site scene (one frame: placement, dynamic weight, eq. 12).

use criterion::{Criterion, criterion_group, criterion_main};
use editing::{ExtractParams, FuseParams, IdBuffer, Selection, View, extract, fuse, select_click};
use guiding::TargetParticles;
use sph_core::{Real, Vec3};
use std::hint::black_box;

fn lattice(n: usize, d: Real, z: impl Fn(Real, Real) -> Real) -> TargetParticles {
    let mut t = TargetParticles::default();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = ((i as Real + 0.5) * d, (j as Real + 0.5) * d);
            t.positions.push(Vec3::new(x, y, z(x, y)));
            t.velocities.push(Vec3::new(0.1, 0.0, 0.0));
            t.ids.push((j * n + i) as u32);
            t.layers.push(0);
        }
    }
    t
}

fn bench(c: &mut Criterion) {
    let d = 0.01;
    let n = 316;
    let frame = lattice(n, d, |x, y| {
        0.2 + 0.01 * (20.0 * x).sin() * (13.0 * y).cos()
    });
    let side = n as Real * d;
    let view = View::covering([0.0, 0.0], [side, side], d / 2.0).unwrap();
    let splat = d * std::f32::consts::FRAC_1_SQRT_2;
    let mut group = c.benchmark_group("editing");
    group.bench_function("id buffer 100k particles", |b| {
        b.iter(|| IdBuffer::render(black_box(&frame), view, splat).unwrap())
    });
    let buffer = IdBuffer::render(&frame, view, splat).unwrap();
    group.bench_function("click selection r = 30 d", |b| {
        b.iter(|| select_click(black_box(&buffer), 1.5, 1.5, 30.0 * d))
    });

    // A 100 × 100 feature (a bump) fused into a wavy 200 × 200 scene.
    let source = lattice(100, d, |x, y| {
        0.2 + 0.05 * (-((x - 0.5).powi(2) + (y - 0.5).powi(2)) / 0.05).exp()
    });
    let all: Selection = source.ids.iter().copied().collect();
    let feature = extract(&[source], d, &all, &ExtractParams::default()).unwrap();
    let scene = vec![lattice(200, d, |x, y| {
        0.2 + 0.01 * (20.0 * x).sin() * (13.0 * y).cos()
    })];
    let area: Selection = scene[0].ids.iter().copied().collect();
    let mut params = FuseParams::default();
    params.placement.position = Some([1.0, 1.0]);
    group.bench_function("fuse 100x100 feature", |b| {
        b.iter(|| fuse(black_box(&scene), d, &area, &feature, &params).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
