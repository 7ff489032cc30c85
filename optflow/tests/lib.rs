//! Scenario tests of `optflow`: one integration-test binary with modules.

mod accuracy;
mod errors;
mod outputs;
mod properties;
mod strategies;
mod symmetry;
mod synthetic;
