//! Hostile input, round two (issue 34): obstacle meshes, outputs, signals, messages.

#[allow(unused_imports)]
use crate::hostile::{BASE_CONFIG, RUN_CONFIG, hostile, refused, world};
