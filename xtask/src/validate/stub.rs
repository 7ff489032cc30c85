//! TEMPORARY stand-in for fluidrec::pipeline until it lands on main.
#![allow(dead_code, unused_variables)]
use anyhow::{Result, bail};
use std::path::Path;
#[derive(Debug, Clone)]
pub enum Method { Multilayer, Nie2019 { delta_h: f32 } }
#[derive(Debug, Clone)]
pub struct ReconstructConfig { pub fps: f32, pub width: f32, pub depth: f32, pub light: Option<[f32;3]>, pub albedo: Option<f32>, pub spacing: Option<f32>, pub method: Method, pub previews: bool, pub threads: Option<usize> }
impl Default for ReconstructConfig { fn default() -> Self { Self { fps: 25.0, width: 1.0, depth: 0.1, light: None, albedo: None, spacing: None, method: Method::Multilayer, previews: true, threads: None } } }
#[derive(Debug)]
pub struct Progress;
pub fn reconstruct_frames(name: &str, frames: Vec<sfs::Frame>, config: &ReconstructConfig, out: &Path, force: bool, progress: &mut dyn FnMut(Progress)) -> Result<fluidrec::manifest::RunManifest> { bail!("pipeline not merged yet") }
pub fn read_npy_f32(p: &Path) -> Result<(usize, usize, Vec<f32>)> { bail!("npy not merged yet") }
