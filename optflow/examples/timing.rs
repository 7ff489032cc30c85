//! Wall-clock time of one 352×288 pair (3-px shift) with the default multiscale solver,
//! serial and parallel: minimum and median over many runs (the minimum is the figure least
//! disturbed by other load on the machine).
//!
//! ```text
//! cargo run --release -p optflow --example timing [runs]
//! ```

#[path = "../tests/synthetic.rs"]
mod synthetic;

use std::time::Instant;

use optflow::{HornSchunckParams, horn_schunck};
use synthetic::{CIF, Motion, default_texture, pair};

fn main() -> Result<(), optflow::FlowError> {
    let runs: usize = std::env::args()
        .nth(1)
        .map_or(40, |a| a.parse().expect("runs"));
    let (a, b, _) = pair(&default_texture(), Motion::translation(3.0, 0.0), CIF);
    for parallel in [false, true] {
        let params = HornSchunckParams {
            parallel,
            ..HornSchunckParams::default()
        };
        let mut times: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                horn_schunck(&a, &b, &params).map(|_| t.elapsed().as_secs_f64() * 1e3)
            })
            .collect::<Result<_, _>>()?;
        times.sort_by(f64::total_cmp);
        println!(
            "parallel = {parallel:<5}  min {:6.1} ms  median {:6.1} ms  ({runs} runs, {} rayon threads)",
            times[0],
            times[runs / 2],
            rayon::current_num_threads()
        );
    }
    Ok(())
}
