//! `fluidrec mesh DIR`: surface meshes of the fluid per frame with splashsurf_lib (marching
//! cubes over the SPH density), as OBJ, PLY and VTK (`.vtu`), the particles as VTK, a
//! ParaView collection `fluid.pvd` over both, and optionally the particles as BGEO for
//! Houdini. Each format is written in the axes of the tool it is made for ([`Up`]), and
//! `mesh/mesh.json` records them.

use crate::export::{FileAxes, Up};
use crate::manifest::{RunManifest, frame_path};
use crate::output::OutputDir;
use crate::pipeline::Progress;
use anyhow::{Context, Result, ensure};
use rayon::prelude::*;
use serde::Serialize;
use sph_core::Vec3;
use sph_core::ply::read_ply;
use sph_core::vtk::{PvdStep, pvd_text, write_mesh_vtu, write_particles_vtu};
use splashsurf_lib::io::{bgeo_format, obj_format, ply_format};
use splashsurf_lib::mesh::{MeshWithData, TriMesh3d};
use splashsurf_lib::{Parameters, reconstruct_surface};
use std::collections::BTreeMap;
use std::path::Path;

/// The file name of the mesh folder's manifest.
pub const MESH_MANIFEST: &str = "mesh.json";

/// The ParaView collection written beside `run.json`.
pub const PVD_FILE: &str = "fluid.pvd";

/// Mesh parameters, relative to the fluid particle spacing `d` of the result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshParams {
    /// Marching-cubes cell size, in spacings. Default 0.5.
    pub cube_size: f32,
    /// Kernel support radius, in spacings. Default 2 (the simulation's `h`).
    pub support: f32,
    /// Iso-surface density threshold, relative to the rest density. Default 0.6.
    pub iso_threshold: f32,
    /// Also write the particles as BGEO.
    pub bgeo: bool,
    /// Up axis of the OBJ meshes. Default y (OBJ's convention; Blender converts OBJ from it).
    pub obj_up: Up,
    /// Up axis of the PLY meshes. Default z (PLY has no convention; Blender imports as is).
    pub ply_up: Up,
    /// Up axis of the BGEO particles. Default y (Houdini is y-up).
    pub bgeo_up: Up,
}

impl MeshParams {
    /// Every format with the same up axis (`--up`).
    pub fn with_up(self, up: Up) -> Self {
        Self {
            obj_up: up,
            ply_up: up,
            bgeo_up: up,
            ..self
        }
    }
}

impl Default for MeshParams {
    fn default() -> Self {
        Self {
            cube_size: 0.5,
            support: 2.0,
            iso_threshold: 0.6,
            bgeo: false,
            obj_up: Up::Y,
            ply_up: Up::Z,
            bgeo_up: Up::Y,
        }
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshSummary {
    /// Frames meshed.
    pub frames: usize,
    /// Triangles per frame.
    pub triangles: Vec<usize>,
}

/// `mesh/mesh.json`: what `fluidrec mesh` wrote and in which axes.
#[derive(Debug, Clone, Serialize)]
struct MeshManifest<'a> {
    version: &'static str,
    /// File pattern → its axes.
    files: BTreeMap<&'static str, FileAxes>,
    /// The ParaView collection (relative to the result folder) and its frame rate.
    collection: &'static str,
    fps: f64,
    cube_size: f32,
    support: f32,
    iso_threshold: f32,
    triangles: &'a [usize],
}

/// The frame rate recorded in `run.json` (the guided run's, else the configuration's).
/// Refuse particles far outside the result's domain (farther than its largest size): the
/// mesher's grid spans every particle, so one at 1e38 m asks for more cells than it can index.
fn check_inside_domain(positions: &[Vec3], manifest: &RunManifest, path: &Path) -> Result<()> {
    let d = &manifest.domain;
    let margin = d.width.max(d.height).max(d.depth);
    crate::limits::check_inside(
        positions,
        [d.origin[0] - margin, d.origin[1] - margin, -margin],
        [
            d.origin[0] + d.extent[0] + margin,
            d.origin[1] + d.extent[1] + margin,
            d.extent[2].max(d.depth) + margin,
        ],
        &path.display().to_string(),
    )
}

fn manifest_fps(manifest: &RunManifest) -> Result<f64> {
    let p = &manifest.parameters;
    p.pointer("/run/fps")
        .or_else(|| p.pointer("/config/fps"))
        .and_then(serde_json::Value::as_f64)
        .filter(|f| crate::limits::FPS_RANGE.contains(&(*f as f32)))
        .context("run.json records no frame rate in 0.1..=1000 (parameters.run.fps)")
}

/// The first line of every collection [`pvd_text`] writes after the XML declaration: how a
/// `fluid.pvd` of ours is told from a file of the user's.
const PVD_SIGNATURE: &str = "<VTKFile type=\"Collection\"";

/// `fluid.pvd` is replaced only when it is absent or a collection fluidrec wrote; checked
/// before any mesh is written, so a folder or a user's file of that name stops the command
/// with nothing written (it once failed after writing `mesh/`).
fn check_pvd_replaceable(pvd: &Path) -> Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(pvd) else {
        return Ok(());
    };
    ensure!(
        meta.is_file(),
        "{} exists and is not a file; move it away, then run mesh again",
        pvd.display()
    );
    let head = crate::limits::read_text_capped(pvd, 64 << 20).unwrap_or_default();
    ensure!(
        head.lines()
            .nth(1)
            .is_some_and(|l| l.starts_with(PVD_SIGNATURE)),
        "{} exists and is not a collection fluidrec wrote, so it is not replaced; move it \
         away, then run mesh again",
        pvd.display()
    );
    Ok(())
}

/// Mesh every `fluid/NNNN.ply` of the result folder `dir` into `dir/mesh/NNNN.{obj,ply,vtu}`
/// and `dir/mesh/particles_NNNN.vtu` (and `dir/bgeo/NNNN.bgeo`), each folder written
/// atomically, then `dir/fluid.pvd` over the VTK files (frame k at k / fps).
pub fn mesh_folder(
    dir: &Path,
    params: &MeshParams,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<MeshSummary> {
    ensure!(
        params.cube_size.is_finite() && (0.1..=4.0).contains(&params.cube_size),
        "--cube-size {} is outside 0.1..=4 particle spacings",
        params.cube_size
    );
    ensure!(
        params.support.is_finite()
            && (1.0..=10.0).contains(&params.support)
            && params.iso_threshold.is_finite()
            && params.iso_threshold > 0.0,
        "mesh parameters: the kernel support must lie in 1..=10 spacings and the iso threshold \
         be > 0"
    );
    let manifest = RunManifest::read(dir)?;
    let n = manifest.frames.len();
    let first = frame_path(dir, "fluid", 0, "ply");
    ensure!(
        n > 0 && first.exists(),
        "{} has no fluid particles (run reconstruct or simulate first)",
        dir.display()
    );
    let d = manifest.particles.spacing;
    let fps = manifest_fps(&manifest)?;
    let inputs = [dir.join("fluid"), dir.join(crate::manifest::MANIFEST_FILE)];
    let inputs = [inputs[0].as_path(), inputs[1].as_path()];
    let pvd = dir.join(PVD_FILE);
    check_pvd_replaceable(&pvd)?;
    let mesh_dir = OutputDir::create(&dir.join("mesh"), force, &inputs)?;
    mesh_dir.mark("mesh")?;
    let bgeo_dir = if params.bgeo {
        let b = OutputDir::create(&dir.join("bgeo"), force, &inputs)?;
        b.mark("mesh")?;
        Some(b)
    } else {
        None
    };
    let mut sp = Parameters::new(0.5 * d, params.support * d, params.cube_size * d);
    sp.iso_surface_threshold = params.iso_threshold;
    // Measured: with splashsurf's own threads, cube sizes of 0.9 spacings and more wrote
    // different meshes from run to run and for 1 and 2 threads; single-threaded, every mesh
    // is the same for the same particles.
    sp.enable_multi_threading = false;
    progress(Progress::Stage {
        name: "mesh",
        total: n,
    });
    // One frame's files; its triangle count.
    let (m, b) = (mesh_dir.path(), bgeo_dir.as_ref().map(|b| b.path()));
    let mesh_frame = |k: usize| -> Result<usize> {
        let path = frame_path(dir, "fluid", k, "ply");
        let fluid = read_ply(&path)?;
        check_inside_domain(&fluid.positions, &manifest, &path)?;
        let surface = reconstruct_surface::<i64, f32>(&fluid.positions, &sp)
            .map_err(|e| anyhow::anyhow!("frame {k}: surface reconstruction failed: {e}"))?;
        let mesh = surface.mesh;
        let name = format!("{k:04}");
        write_mesh_vtu(
            &m.join(format!("{name}.vtu")),
            &mesh.vertices,
            &mesh.triangles,
        )?;
        write_particles_vtu(
            &m.join(format!("particles_{name}.vtu")),
            &fluid.positions,
            &fluid.velocities,
            fluid.densities.as_deref(),
            &fluid.ids,
        )?;
        let in_axes = |up: Up| {
            MeshWithData::new(TriMesh3d {
                vertices: mesh.vertices.iter().map(|p| up.apply(p)).collect(),
                triangles: mesh.triangles.clone(),
            })
        };
        obj_format::mesh_to_obj(&in_axes(params.obj_up), m.join(format!("{name}.obj")))
            .with_context(|| format!("cannot write mesh/{name}.obj"))?;
        ply_format::mesh_to_ply(&in_axes(params.ply_up), m.join(format!("{name}.ply")))
            .with_context(|| format!("cannot write mesh/{name}.ply"))?;
        if let Some(b) = b {
            let positions: Vec<_> = fluid
                .positions
                .iter()
                .map(|p| params.bgeo_up.apply(p))
                .collect();
            bgeo_format::particles_to_bgeo(&positions, b.join(format!("{name}.bgeo")), true)
                .with_context(|| format!("cannot write bgeo/{name}.bgeo"))?;
        }
        Ok(mesh.triangles.len())
    };
    // Frames in parallel, a batch of one per thread at a time (splashsurf runs single-threaded
    // within a frame, above), in frame order.
    let mut triangles = Vec::with_capacity(n);
    let batch = rayon::current_num_threads().max(1);
    for first in (0..n).step_by(batch) {
        let counts: Vec<Result<usize>> = (first..(first + batch).min(n))
            .into_par_iter()
            .map(mesh_frame)
            .collect();
        for count in counts {
            triangles.push(count?);
        }
        progress(Progress::Advance {
            done: triangles.len(),
        });
    }
    let mut files = BTreeMap::from([
        ("mesh/NNNN.obj", params.obj_up.into()),
        ("mesh/NNNN.ply", params.ply_up.into()),
        ("mesh/NNNN.vtu", Up::Z.into()),
        ("mesh/particles_NNNN.vtu", Up::Z.into()),
    ]);
    if params.bgeo {
        files.insert("bgeo/NNNN.bgeo", params.bgeo_up.into());
    }
    let record = MeshManifest {
        version: env!("CARGO_PKG_VERSION"),
        files,
        collection: PVD_FILE,
        fps,
        cube_size: params.cube_size,
        support: params.support,
        iso_threshold: params.iso_threshold,
        triangles: &triangles,
    };
    std::fs::write(
        mesh_dir.path().join(MESH_MANIFEST),
        serde_json::to_string_pretty(&record)?,
    )
    .context("cannot write mesh/mesh.json")?;
    mesh_dir.commit()?;
    if let Some(b) = bgeo_dir {
        b.commit()?;
    }
    let steps: Vec<PvdStep> = (0..n)
        .map(|k| PvdStep {
            time: k as f64 / fps,
            files: vec![
                format!("mesh/{k:04}.vtu"),
                format!("mesh/particles_{k:04}.vtu"),
            ],
        })
        .collect();
    // Written beside run.json through a temporary name, so a reader never sees half a file.
    let tmp = dir.join(format!(".{PVD_FILE}.partial-{}", std::process::id()));
    let written = std::fs::write(&tmp, pvd_text(&steps)).and_then(|()| std::fs::rename(&tmp, &pvd));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot write {}", pvd.display()));
    }
    Ok(MeshSummary {
        frames: n,
        triangles,
    })
}
