//! `fluidrec mesh DIR`: surface meshes of the fluid per frame with splashsurf_lib (marching
//! cubes over the SPH density), as OBJ and PLY, and optionally the particles as BGEO for
//! Houdini.

use crate::manifest::{RunManifest, frame_path};
use crate::output::OutputDir;
use crate::pipeline::Progress;
use crate::ply::read_ply;
use anyhow::{Context, Result, ensure};
use splashsurf_lib::io::{bgeo_format, obj_format, ply_format};
use splashsurf_lib::mesh::MeshWithData;
use splashsurf_lib::{Parameters, reconstruct_surface};
use std::path::Path;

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
}

impl Default for MeshParams {
    fn default() -> Self {
        Self {
            cube_size: 0.5,
            support: 2.0,
            iso_threshold: 0.6,
            bgeo: false,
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

/// Mesh every `fluid/NNNN.ply` of the result folder `dir` into `dir/mesh/NNNN.{obj,ply}`
/// (and `dir/bgeo/NNNN.bgeo`), each folder written atomically.
pub fn mesh_folder(
    dir: &Path,
    params: &MeshParams,
    force: bool,
    progress: &mut (dyn FnMut(Progress<'_>) + Send),
) -> Result<MeshSummary> {
    ensure!(
        params.cube_size > 0.0 && params.support > 0.0 && params.iso_threshold > 0.0,
        "mesh parameters must be > 0"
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
    let inputs = [dir.join("fluid"), dir.join(crate::manifest::MANIFEST_FILE)];
    let inputs = [inputs[0].as_path(), inputs[1].as_path()];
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
    progress(Progress::Stage {
        name: "mesh",
        total: n,
    });
    let mut triangles = Vec::with_capacity(n);
    for k in 0..n {
        let fluid = read_ply(&frame_path(dir, "fluid", k, "ply"))?;
        let surface = reconstruct_surface::<i64, f32>(&fluid.positions, &sp)
            .map_err(|e| anyhow::anyhow!("frame {k}: surface reconstruction failed: {e}"))?;
        triangles.push(surface.mesh.triangles.len());
        let mesh = MeshWithData::new(surface.mesh);
        let name = format!("{k:04}");
        obj_format::mesh_to_obj(&mesh, mesh_dir.path().join(format!("{name}.obj")))
            .with_context(|| format!("cannot write mesh/{name}.obj"))?;
        ply_format::mesh_to_ply(&mesh, mesh_dir.path().join(format!("{name}.ply")))
            .with_context(|| format!("cannot write mesh/{name}.ply"))?;
        if let Some(b) = &bgeo_dir {
            bgeo_format::particles_to_bgeo(
                &fluid.positions,
                b.path().join(format!("{name}.bgeo")),
                true,
            )
            .with_context(|| format!("cannot write bgeo/{name}.bgeo"))?;
        }
        progress(Progress::Advance { done: k + 1 });
    }
    mesh_dir.commit()?;
    if let Some(b) = bgeo_dir {
        b.commit()?;
    }
    Ok(MeshSummary {
        frames: n,
        triangles,
    })
}
