//! Obstacles for `fluidrec simulate --obstacles scene.toml`: boxes, balls and OBJ meshes
//! placed in the domain (the paper's application scenes, Fig. 17).
//!
//! ```toml
//! [[obstacle]]
//! shape = "box"
//! centre = [0.5, 0.4, 0.05]
//! half_extents = [0.05, 0.2, 0.1]
//!
//! [[obstacle]]
//! shape = "ball"
//! centre = [0.2, 0.2, 0.08]
//! radius = 0.05
//!
//! [[obstacle]]
//! shape = "mesh"
//! path = "rock.obj"        # relative to the TOML file
//! centre = [0.7, 0.3, 0.0] # where the mesh's origin goes
//! scale = 0.1
//! ```

use anyhow::{Context, Result, ensure};
use serde::Deserialize;
use sph_core::Obstacle;
use sph_core::obstacle_spec::ObstacleSpec;
use std::path::{Path, PathBuf};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleFile {
    #[serde(default)]
    obstacle: Vec<ObstacleSpec>,
}

/// Read the obstacles listed in a TOML file.
pub fn load_obstacles(path: &Path) -> Result<Vec<Obstacle>> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE)?;
    let file: ObstacleFile =
        toml::from_str(&text).with_context(|| format!("invalid {}", path.display()))?;
    ensure!(
        !file.obstacle.is_empty(),
        "{} lists no [[obstacle]]",
        path.display()
    );
    let base = path.parent().unwrap_or(Path::new("."));
    file.obstacle
        .iter()
        .enumerate()
        .map(|(k, spec)| {
            spec.build(base)
                .with_context(|| format!("obstacle {}", k + 1))
        })
        .collect()
}

/// The files an obstacle list reads: the TOML file and the OBJ meshes it names (inputs that an
/// output folder must never overlap).
pub fn obstacle_files(path: &Path) -> Result<Vec<PathBuf>> {
    let text = crate::limits::read_text_capped(path, crate::limits::MAX_TEXT_FILE)?;
    let file: ObstacleFile =
        toml::from_str(&text).with_context(|| format!("invalid {}", path.display()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    Ok(std::iter::once(path.to_path_buf())
        .chain(
            file.obstacle
                .iter()
                .filter_map(|o| o.path.as_ref().map(|p| base.join(p))),
        )
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sph_core::Vec3;

    #[test]
    fn boxes_balls_and_meshes_load() {
        let dir = tempfile::tempdir().unwrap();
        // A unit tetrahedron, outward oriented.
        std::fs::write(
            dir.path().join("t.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
        )
        .unwrap();
        let toml = r#"
[[obstacle]]
shape = "box"
centre = [0.5, 0.4, 0.05]
half_extents = [0.05, 0.2, 0.1]
[[obstacle]]
shape = "ball"
centre = [0.2, 0.2, 0.08]
radius = 0.05
[[obstacle]]
shape = "mesh"
path = "t.obj"
centre = [0.7, 0.3, 0.0]
scale = 0.1
"#;
        let p = dir.path().join("o.toml");
        std::fs::write(&p, toml).unwrap();
        let obs = load_obstacles(&p).unwrap();
        assert_eq!(obs.len(), 3);
        assert_eq!(
            obstacle_files(&p).unwrap(),
            [p.clone(), dir.path().join("t.obj")]
        );
        assert!(obs[0].contains(&Vec3::new(0.5, 0.4, 0.05)));
        assert!(!obs[0].contains(&Vec3::new(0.6, 0.4, 0.05)));
        assert!(obs[1].contains(&Vec3::new(0.2, 0.2, 0.1)));
        assert!(obs[2].contains(&Vec3::new(0.72, 0.32, 0.02)));
        assert!(!obs[2].contains(&Vec3::new(0.78, 0.38, 0.05)));
    }

    #[test]
    fn bad_specs_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("o.toml");
        for (text, needle) in [
            (
                "[[obstacle]]\nshape = \"cone\"\ncentre = [0,0,0]\n",
                "unknown shape",
            ),
            (
                "[[obstacle]]\nshape = \"box\"\ncentre = [0,0,0]\n",
                "half_extents",
            ),
            (
                "[[obstacle]]\nshape = \"mesh\"\ncentre = [0,0,0]\npath = \"none.obj\"\n",
                "none.obj",
            ),
            ("", "no [[obstacle]]"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = format!("{:#}", load_obstacles(&p).unwrap_err());
            assert!(e.contains(needle), "{e}");
        }
    }
}
