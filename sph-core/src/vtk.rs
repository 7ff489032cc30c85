//! VTK XML files for ParaView: particles and triangle meshes as unstructured grids (`.vtu`)
//! and time-step collections (`.pvd`). Behind the `vtk` feature (it brings `vtkio`).

use crate::Vec3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version,
    VertexNumbers, Vtk,
};

/// A `.vtu` file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}")]
pub struct VtkError {
    /// The file.
    pub path: PathBuf,
    /// vtkio's error.
    #[source]
    pub source: vtkio::Error,
}

/// Particles as a VTK XML unstructured grid (`.vtu`) of vertex cells, with `velocity`
/// (3 components), `density` (when given) and `id` point arrays; coordinates as given.
pub fn write_particles_vtu(
    path: &Path,
    positions: &[Vec3],
    velocities: &[Vec3],
    densities: Option<&[f32]>,
    ids: &[u32],
) -> Result<(), VtkError> {
    let n = positions.len();
    let flat = |v: &[Vec3]| -> Vec<f32> { v.iter().flat_map(|p| [p.x, p.y, p.z]).collect() };
    let mut point = vec![
        Attribute::generic("velocity", 3).with_data(flat(velocities)),
        Attribute::generic("id", 1).with_data(ids.to_vec()),
    ];
    if let Some(d) = densities {
        point.push(Attribute::scalars("density", 1).with_data(d.to_vec()));
    }
    let piece = UnstructuredGridPiece {
        points: flat(positions).into(),
        cells: Cells {
            cell_verts: VertexNumbers::Legacy {
                num_cells: n as u32,
                vertices: (0..n as u32).flat_map(|i| [1, i]).collect(),
            },
            types: vec![CellType::Vertex; n],
        },
        data: Attributes {
            point,
            cell: Vec::new(),
        },
    };
    write_vtu(path, piece, "fluidrec particles")
}

/// A triangle mesh as a VTK XML unstructured grid (`.vtu`), coordinates as given.
pub fn write_mesh_vtu(
    path: &Path,
    vertices: &[Vec3],
    triangles: &[[usize; 3]],
) -> Result<(), VtkError> {
    let piece = UnstructuredGridPiece {
        points: vertices
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect::<Vec<f32>>()
            .into(),
        cells: Cells {
            cell_verts: VertexNumbers::Legacy {
                num_cells: triangles.len() as u32,
                vertices: triangles
                    .iter()
                    .flat_map(|t| [3, t[0] as u32, t[1] as u32, t[2] as u32])
                    .collect(),
            },
            types: vec![CellType::Triangle; triangles.len()],
        },
        data: Attributes::new(),
    };
    write_vtu(path, piece, "fluidrec surface")
}

fn write_vtu(path: &Path, piece: UnstructuredGridPiece, title: &str) -> Result<(), VtkError> {
    Vtk {
        version: Version::new_xml(1, 0),
        byte_order: ByteOrder::LittleEndian,
        title: title.into(),
        file_path: None,
        data: DataSet::inline(piece),
    }
    .export(path)
    .map_err(|source| VtkError {
        path: path.to_path_buf(),
        source,
    })
}

/// One time step of a `.pvd` collection: its time (s) and its files (one part each),
/// relative to the `.pvd` file.
#[derive(Debug, Clone, PartialEq)]
pub struct PvdStep {
    /// Time of the step in seconds.
    pub time: f64,
    /// Files of the step, one `part` each.
    pub files: Vec<String>,
}

/// The text of a ParaView collection (`.pvd`) over `steps`.
pub fn pvd_text(steps: &[PvdStep]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for step in steps {
        for (part, file) in step.files.iter().enumerate() {
            // Time with enough digits that frames stay distinct at any frame rate.
            let _ = writeln!(
                s,
                "    <DataSet timestep=\"{:.9}\" group=\"\" part=\"{part}\" file=\"{file}\"/>",
                step.time
            );
        }
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vtu_files_round_trip_through_vtkio() {
        let dir = tempfile::tempdir().unwrap();
        let pos = vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.5, 0.25)];
        let vel = vec![Vec3::zeros(), Vec3::new(0.1, 0.0, 0.0)];
        let p = dir.path().join("p.vtu");
        write_particles_vtu(&p, &pos, &vel, Some(&[1000.0, 999.0]), &[7, 8]).unwrap();
        let mut back = Vtk::import(&p).unwrap();
        back.load_all_pieces().unwrap();
        let DataSet::UnstructuredGrid { pieces, .. } = back.data else {
            panic!("not an unstructured grid")
        };
        let vtkio::model::Piece::Inline(piece) = &pieces[0] else {
            panic!("not inline")
        };
        assert_eq!(piece.num_points(), 2);
        let pts: Vec<f32> = piece.points.cast_into().unwrap();
        assert_eq!(pts, vec![0.0, 0.0, 0.0, 1.0, 0.5, 0.25]);
        let names: Vec<&str> = piece.data.point.iter().map(|a| a.name()).collect();
        assert_eq!(names, ["velocity", "id", "density"]);

        let m = dir.path().join("m.vtu");
        write_mesh_vtu(&m, &pos[..], &[]).unwrap();
        assert!(Vtk::import(&m).is_ok());
    }

    #[test]
    fn pvd_lists_every_part_of_every_step_at_its_time() {
        let steps: Vec<PvdStep> = (0..3)
            .map(|k| PvdStep {
                time: k as f64 / 25.0,
                files: vec![format!("mesh/{k:04}.vtu"), format!("p/{k:04}.vtu")],
            })
            .collect();
        let text = pvd_text(&steps);
        assert_eq!(text.matches("<DataSet ").count(), 6);
        assert!(
            text.contains("timestep=\"0.080000000\" group=\"\" part=\"1\" file=\"p/0002.vtu\"")
        );
    }
}
