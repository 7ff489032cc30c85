//! Cross-module scenarios for sph-core: physics tested as physics.
//!
//! Sizes depend on the build: small in debug (the default `cargo test`), larger in release.

mod dfsph;
mod meshes;
mod momentum;
mod scenarios;
