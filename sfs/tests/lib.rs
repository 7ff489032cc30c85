//! Cross-module scenarios for `sfs` (one integration-test binary).

mod accuracy;
mod camera;
mod frames_io;
mod light_estimation;
mod preprocessing;
mod properties;
mod scenes;
