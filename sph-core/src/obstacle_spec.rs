//! Obstacles described as data: a box, a ball or an OBJ triangle mesh placed in the domain
//! ([`ObstacleSpec`], deserialisable with the `serde` feature, e.g. from a TOML list), and an
//! OBJ reader ([`load_obj`], feature `obj`).

use crate::{Isometry3, Obstacle, Point3, SphError, Vec3};
use std::path::{Path, PathBuf};

/// Why an obstacle could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObstacleError {
    /// The description is incomplete or names an unknown shape.
    #[error("{0}")]
    Spec(String),
    /// An OBJ file could not be read.
    #[error("cannot load {path}: {reason}")]
    Obj {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The shape itself is invalid (e.g. a negative radius).
    #[error(transparent)]
    Sph(#[from] SphError),
}

/// One obstacle: `shape` is `"box"` (with `half_extents`), `"ball"` (with `radius`) or
/// `"mesh"` (an OBJ file at `path`, scaled by `scale`), its origin placed at `centre` and
/// turned by `rotation_deg` about z.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ObstacleSpec {
    /// `"box"`, `"ball"` or `"mesh"`.
    pub shape: String,
    /// Where the shape's origin goes (domain units).
    pub centre: [f32; 3],
    /// A box's half extents.
    pub half_extents: Option<[f32; 3]>,
    /// A ball's radius.
    pub radius: Option<f32>,
    /// A mesh's OBJ file, relative to the folder given to [`ObstacleSpec::build`].
    pub path: Option<String>,
    /// A mesh's scale (1 when not given).
    pub scale: Option<f32>,
    /// Rotation about z, degrees.
    #[cfg_attr(feature = "serde", serde(default))]
    pub rotation_deg: f32,
}

impl ObstacleSpec {
    /// The obstacle this describes; a mesh's `path` is taken relative to `base`.
    pub fn build(&self, base: &Path) -> Result<Obstacle, ObstacleError> {
        let spec = |m: &str| ObstacleError::Spec(m.into());
        let pose = Isometry3::new(
            Vec3::from(self.centre),
            Vec3::z() * self.rotation_deg.to_radians(),
        );
        Ok(match self.shape.as_str() {
            "box" => {
                let h = self
                    .half_extents
                    .ok_or_else(|| spec("a box needs half_extents = [hx, hy, hz]"))?;
                Obstacle::cuboid(Vec3::from(h), pose)?
            }
            "ball" => Obstacle::ball(
                self.radius.ok_or_else(|| spec("a ball needs a radius"))?,
                pose,
            )?,
            "mesh" => {
                let rel = self
                    .path
                    .as_deref()
                    .ok_or_else(|| spec("a mesh needs a path"))?;
                let (vertices, indices) = load_mesh(&base.join(rel), self.scale.unwrap_or(1.0))?;
                Obstacle::trimesh(vertices, indices, pose)?
            }
            other => {
                return Err(ObstacleError::Spec(format!(
                    "unknown shape {other:?} (expected \"box\", \"ball\" or \"mesh\")"
                )));
            }
        })
    }
}

#[cfg(feature = "obj")]
use load_obj as load_mesh;

#[cfg(not(feature = "obj"))]
fn load_mesh(path: &Path, _: f32) -> Result<(Vec<Point3>, Vec<[u32; 3]>), ObstacleError> {
    Err(ObstacleError::Obj {
        path: path.to_path_buf(),
        reason: "sph-core was built without its `obj` feature".into(),
    })
}

/// Largest OBJ file read (256 MiB, some million triangles).
pub const MAX_OBJ_FILE: u64 = 256 << 20;

/// All triangles of an OBJ file (faces triangulated), scaled; files over [`MAX_OBJ_FILE`]
/// are refused before they are read.
#[cfg(feature = "obj")]
pub fn load_obj(path: &Path, scale: f32) -> Result<(Vec<Point3>, Vec<[u32; 3]>), ObstacleError> {
    let fail = |reason: String| ObstacleError::Obj {
        path: path.to_path_buf(),
        reason,
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(ObstacleError::Spec(format!(
            "scale must be > 0, not {scale}"
        )));
    }
    let meta = std::fs::metadata(path).map_err(|e| fail(e.to_string()))?;
    if !(meta.is_file() && meta.len() <= MAX_OBJ_FILE) {
        return Err(fail(format!(
            "not an OBJ file of at most {} MiB",
            MAX_OBJ_FILE >> 20
        )));
    }
    let (models, _) = tobj::load_obj(
        path,
        &tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        },
    )
    .map_err(|e| fail(e.to_string()))?;
    let (mut vertices, mut indices) = (Vec::new(), Vec::new());
    for m in &models {
        let offset = vertices.len() as u32;
        vertices.extend(
            m.mesh
                .positions
                .chunks_exact(3)
                .map(|p| Point3::new(p[0] * scale, p[1] * scale, p[2] * scale)),
        );
        indices.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|t| [t[0] + offset, t[1] + offset, t[2] + offset]),
        );
    }
    if indices.is_empty() {
        return Err(fail("no triangles".into()));
    }
    Ok((vertices, indices))
}

#[cfg(all(test, feature = "obj"))]
mod tests {
    use super::*;

    #[test]
    fn boxes_balls_and_meshes_build() {
        let dir = tempfile::tempdir().unwrap();
        // A unit tetrahedron, outward oriented.
        std::fs::write(
            dir.path().join("t.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
        )
        .unwrap();
        let specs = [
            ObstacleSpec {
                shape: "box".into(),
                centre: [0.5, 0.4, 0.05],
                half_extents: Some([0.05, 0.2, 0.1]),
                ..Default::default()
            },
            ObstacleSpec {
                shape: "ball".into(),
                centre: [0.2, 0.2, 0.08],
                radius: Some(0.05),
                ..Default::default()
            },
            ObstacleSpec {
                shape: "mesh".into(),
                centre: [0.7, 0.3, 0.0],
                path: Some("t.obj".into()),
                scale: Some(0.1),
                ..Default::default()
            },
        ];
        let obs: Vec<Obstacle> = specs.iter().map(|s| s.build(dir.path()).unwrap()).collect();
        assert!(obs[0].contains(&Vec3::new(0.5, 0.4, 0.05)));
        assert!(!obs[0].contains(&Vec3::new(0.6, 0.4, 0.05)));
        assert!(obs[1].contains(&Vec3::new(0.2, 0.2, 0.1)));
        assert!(obs[2].contains(&Vec3::new(0.72, 0.32, 0.02)));
        assert!(!obs[2].contains(&Vec3::new(0.78, 0.38, 0.05)));
        for (spec, needle) in [
            (
                ObstacleSpec {
                    shape: "cone".into(),
                    ..Default::default()
                },
                "unknown shape",
            ),
            (
                ObstacleSpec {
                    shape: "box".into(),
                    ..Default::default()
                },
                "half_extents",
            ),
            (
                ObstacleSpec {
                    shape: "mesh".into(),
                    path: Some("none.obj".into()),
                    ..Default::default()
                },
                "none.obj",
            ),
        ] {
            let e = spec.build(dir.path()).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }
}
