//! Cross-module scenarios for `sfs` (one integration-test binary).

mod accuracy;
mod camera;
mod few_waves;
mod frames_io;
mod light_estimation;
mod oracle;
mod preprocessing;
mod properties;
mod scenes;
mod static_tilt;
