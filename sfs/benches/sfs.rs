//! Shape-from-shading cost at the paper's video size (352×288): the one-off factorisation and
//! the per-frame solve (linear solve + default Gauss–Newton refinement) reported separately,
//! plus preprocessing.
//! Run: `cargo bench -p sfs`

use criterion::{Criterion, criterion_group, criterion_main};
use sfs::{
    HeightField, Light, PreprocessParams, SfsParams, SfsSolver, preprocess, render_lambertian,
};
use std::hint::black_box;

const COLS: usize = 352;
const ROWS: usize = 288;

fn frame() -> sfs::Frame {
    let dx = 1.0 / COLS as f32;
    let h = HeightField::from_fn(COLS, ROWS, dx, |x, y| {
        0.1 + 0.004 * (22.0 * x + 6.0 * y).sin() + 0.003 * (-9.0 * x + 25.0 * y + 1.0).sin()
    });
    render_lambertian(&h, &Light::new(45.0, 20.0), 0.8)
}

fn bench(c: &mut Criterion) {
    let params = SfsParams {
        light: Light::new(45.0, 20.0),
        ..SfsParams::default()
    };
    let img = frame();
    let mut g = c.benchmark_group("sfs_352x288");
    g.sample_size(10);
    g.bench_function("factorise", |b| {
        b.iter(|| black_box(SfsSolver::new(COLS, ROWS, &params).unwrap()))
    });
    let solver = SfsSolver::new(COLS, ROWS, &params).unwrap();
    g.sample_size(30);
    g.bench_function("solve_frame", |b| {
        b.iter(|| black_box(solver.solve(black_box(&img)).unwrap()))
    });
    let linear = SfsSolver::new(
        COLS,
        ROWS,
        &SfsParams {
            refinement_iterations: 0,
            ..params.clone()
        },
    )
    .unwrap();
    g.bench_function("solve_frame_linear_only", |b| {
        b.iter(|| black_box(linear.solve(black_box(&img)).unwrap()))
    });
    let pre = PreprocessParams {
        illumination_threshold: 0.0,
        ..PreprocessParams::default()
    };
    g.bench_function("preprocess_default", |b| {
        b.iter(|| black_box(preprocess(black_box(&img), &pre)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
