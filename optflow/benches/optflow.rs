//! Criterion benchmark: one 352×288 frame pair with the default multiscale solver.
//!
//! ```text
//! cargo bench -p optflow
//! ```

#[path = "../tests/synthetic.rs"]
mod synthetic;

use criterion::{Criterion, criterion_group, criterion_main};
use optflow::{HornSchunckParams, horn_schunck};
use std::hint::black_box;
use synthetic::{CIF, Motion, default_texture, pair};

fn bench_cif(c: &mut Criterion) {
    let (a, b, _) = pair(&default_texture(), Motion::translation(3.0, 0.0), CIF);
    let mut group = c.benchmark_group("horn_schunck_352x288");
    group.sample_size(30);
    let parallel = HornSchunckParams::default();
    group.bench_function("pyramid_parallel", |bench| {
        bench.iter(|| horn_schunck(black_box(&a), black_box(&b), &parallel).unwrap())
    });
    let serial = HornSchunckParams {
        parallel: false,
        ..HornSchunckParams::default()
    };
    group.bench_function("pyramid_serial", |bench| {
        bench.iter(|| horn_schunck(black_box(&a), black_box(&b), &serial).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_cif);
criterion_main!(benches);
