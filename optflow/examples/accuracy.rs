//! Prints the average endpoint error and run time of the solver on the synthetic scenarios of
//! the test suite (352×288, 16 px border excluded).
//!
//! ```text
//! cargo run --release -p optflow --example accuracy [alpha tolerance max_iterations warps parallel presmoothing_sigma sor_omega texture_sigma]
//! ```
//!
//! The optional arguments override the defaults of the multiscale solver.

#[path = "../tests/synthetic.rs"]
mod synthetic;

use std::time::Instant;

use optflow::{HornSchunckParams, horn_schunck};
use synthetic::{CIF, Motion, default_texture, pair};

fn main() -> Result<(), optflow::FlowError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let texture = match args.get(7) {
        Some(sigma) => {
            synthetic::Texture::smoothed_noise(4, sigma.parse().expect("texture_sigma"), 300)
        }
        None => default_texture(),
    };
    let cases = [
        ("translation (0.3, 0)", Motion::translation(0.3, 0.0)),
        ("translation (0.5, -0.25)", Motion::translation(0.5, -0.25)),
        ("translation (0.7, 0.7)", Motion::translation(0.7, 0.7)),
        ("translation (1, 0)", Motion::translation(1.0, 0.0)),
        ("translation (3, 0)", Motion::translation(3.0, 0.0)),
        ("translation (-2, 2.2)", Motion::translation(-2.0, 2.2)),
        ("translation (6, -4)", Motion::translation(6.0, -4.0)),
        ("translation (10, 0)", Motion::translation(10.0, 0.0)),
        (
            "rotation 0.25°",
            Motion::rotation(0.25f64.to_radians(), CIF),
        ),
        ("expansion 1.004", Motion::expansion(1.004, CIF)),
    ];
    let mut tuned = HornSchunckParams::default();
    let arg = |i: usize| args.get(i).map(String::as_str);
    if let Some(a) = arg(0) {
        tuned.alpha = a.parse().expect("alpha");
    }
    if let Some(a) = arg(1) {
        tuned.tolerance = a.parse().expect("tolerance");
    }
    if let Some(a) = arg(2) {
        tuned.max_iterations = a.parse().expect("max_iterations");
    }
    if let Some(a) = arg(3) {
        tuned.warps = a.parse().expect("warps");
    }
    if let Some(a) = arg(4) {
        tuned.parallel = a.parse().expect("parallel");
    }
    if let Some(a) = arg(5) {
        tuned.presmoothing_sigma = a.parse().expect("presmoothing_sigma");
    }
    if let Some(a) = arg(6) {
        tuned.sor_omega = a.parse().expect("sor_omega");
    }
    let configs = [
        ("pyramid", tuned),
        ("single scale", HornSchunckParams::single_scale()),
    ];
    for (name, motion) in cases {
        let (a, b, truth) = pair(&texture, motion, CIF);
        for (cname, params) in &configs {
            let t = Instant::now();
            let flow = horn_schunck(&a, &b, params)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let epe = flow.average_endpoint_error(&truth, 16)?;
            println!("{name:<26} {cname:<18} EPE {epe:.4} px  {ms:7.1} ms");
        }
    }
    Ok(())
}
