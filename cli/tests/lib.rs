//! End-to-end tests of the `fluidrec` binary and library, one test binary (one link, one
//! process whose tests share the cores) instead of five.

mod blender;
mod chunks;
mod cli;
mod common;
mod crate_examples;
mod edit;
mod glossy;
mod hostile;
mod hostile_frames;
mod hostile_round2;
mod oblique;
mod readme_options;
mod serve;
