//! Diagnostic: how the settled level (ΔH of eq. 3) evolves with the settling time.
//! `cargo run --release -p guiding --example settle_trace` (env: D = spacing, SPONGE = rate).
use guiding::*;
fn main() {
    let scene = Scene {
        width: 1.0,
        height: 0.8,
        depth: 0.1,
    };
    let d: f32 = std::env::var("D")
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.02);
    let mut rp = RunParams::for_scene(&scene, d);
    rp.sponge_rate = std::env::var("SPONGE")
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.0);
    for t in [0.25f32, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0] {
        rp.settle_min_time = t;
        rp.settle_max_time = t;
        let mut run = GuidedRun::new(scene, rp).unwrap();
        let s = run.settle().unwrap();
        println!(
            "t {t} dH {:.4} n {} e {:.2e} steps {}",
            s.delta_h, s.particles, s.energy_per_particle, s.steps
        );
    }
}
