//! Triangle meshes as people have them, made into closed, outward-wound solids (or refused with
//! the reason) before an [`crate::Obstacle`] is built from them.
//!
//! parry's inside test and projection need a closed, consistently wound mesh with no
//! zero-area triangle: a degenerate face (`f 14 6 6`) made its projection panic, and an inward
//! or open mesh reports the whole domain as inside, so every fluid particle was clamped onto
//! the surface each step and the run never finished. [`repair_mesh`] therefore
//! - merges vertices with identical coordinates,
//! - drops degenerate triangles (a repeated vertex, or no area in `f32`) and duplicate faces,
//! - refuses an open surface (an edge with one triangle) and a non-manifold one (an edge with
//!   more than two), which have no inside,
//! - winds every connected piece consistently and outwards (positive enclosed volume),
//!   refusing a non-orientable piece and one that encloses no volume.

use crate::error::SphError;
use crate::math::{Point3, Real};
use std::collections::HashMap;

/// What [`repair_mesh`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MeshRepair {
    /// Vertices merged into another with the same coordinates.
    pub merged_vertices: usize,
    /// Triangles dropped for a repeated vertex or a zero area.
    pub degenerate_triangles: usize,
    /// Triangles dropped because another has the same three vertices.
    pub duplicate_triangles: usize,
    /// Triangles whose winding was reversed (to agree with their neighbours, or because their
    /// piece was wound inwards).
    pub flipped_triangles: usize,
}

impl MeshRepair {
    /// True when the mesh was used as it was given.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

impl std::fmt::Display for MeshRepair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = [
            (self.merged_vertices, "duplicate vertices merged"),
            (self.degenerate_triangles, "degenerate triangles dropped"),
            (self.duplicate_triangles, "duplicate triangles dropped"),
            (self.flipped_triangles, "triangles re-wound"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        if parts.is_empty() {
            write!(f, "used as given")
        } else {
            write!(f, "{}", parts.join(", "))
        }
    }
}

/// A mesh made fit for an obstacle by [`repair_mesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct RepairedMesh {
    /// The vertices, identical ones merged.
    pub vertices: Vec<Point3>,
    /// The triangles, wound outwards.
    pub indices: Vec<[u32; 3]>,
    /// What was changed.
    pub repair: MeshRepair,
}

/// A closed, outward-wound version of the mesh `(vertices, indices)`, and what was changed.
/// The vertices are assumed finite and the indices in range (checked by the caller).
pub fn repair_mesh(vertices: &[Point3], indices: &[[u32; 3]]) -> Result<RepairedMesh, SphError> {
    let invalid = |why: String| SphError::InvalidMesh(why);
    let mut report = MeshRepair::default();

    // Merge vertices with identical coordinates (-0.0 and 0.0 alike).
    let key = |p: &Point3| p.coords.map(|c| (c + 0.0).to_bits());
    let mut first_of: HashMap<_, u32> = HashMap::with_capacity(vertices.len());
    let mut merged: Vec<Point3> = Vec::with_capacity(vertices.len());
    let remap: Vec<u32> = vertices
        .iter()
        .map(|p| {
            *first_of.entry(key(p)).or_insert_with(|| {
                merged.push(*p);
                (merged.len() - 1) as u32
            })
        })
        .collect();
    report.merged_vertices = vertices.len() - merged.len();

    // Drop degenerate and duplicate triangles.
    let mut seen: HashMap<[u32; 3], ()> = HashMap::with_capacity(indices.len());
    let mut tris: Vec<[u32; 3]> = Vec::with_capacity(indices.len());
    for t in indices {
        let t = t.map(|i| remap[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || area_is_zero(&merged, t) {
            report.degenerate_triangles += 1;
            continue;
        }
        let mut sorted = t;
        sorted.sort_unstable();
        if seen.insert(sorted, ()).is_some() {
            report.duplicate_triangles += 1;
            continue;
        }
        tris.push(t);
    }
    if tris.is_empty() {
        return Err(invalid(format!(
            "none of its {} triangles has an area",
            indices.len()
        )));
    }

    // Every edge must border exactly two triangles: then the surface is closed and has an
    // inside.
    let mut edges: HashMap<(u32, u32), Vec<usize>> = HashMap::with_capacity(3 * tris.len());
    for (k, t) in tris.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push(k);
        }
    }
    let open = edges.values().filter(|f| f.len() == 1).count();
    let branching = edges.values().filter(|f| f.len() > 2).count();
    if open > 0 {
        return Err(invalid(format!(
            "it is not closed: {open} of its {} edges border only one triangle (an open \
             surface has no inside; close it, or use a box or a ball)",
            edges.len()
        )));
    }
    if branching > 0 {
        return Err(invalid(format!(
            "it is not a manifold: {branching} edges are shared by more than two triangles"
        )));
    }

    // Wind each connected piece like its first triangle, breadth first: two neighbours agree
    // when they run along their shared edge in opposite directions.
    let runs_along =
        |t: &[u32; 3], a: u32, b: u32| (0..3).any(|e| t[e] == a && t[(e + 1) % 3] == b);
    let mut piece = vec![usize::MAX; tris.len()];
    let mut pieces = 0;
    for seed in 0..tris.len() {
        if piece[seed] != usize::MAX {
            continue;
        }
        piece[seed] = pieces;
        let mut queue = std::collections::VecDeque::from([seed]);
        while let Some(k) = queue.pop_front() {
            let t = tris[k];
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                for &j in &edges[&(a.min(b), a.max(b))] {
                    if j == k {
                        continue;
                    }
                    let agrees = runs_along(&tris[j], b, a);
                    if piece[j] == usize::MAX {
                        if !agrees {
                            tris[j].swap(1, 2);
                            report.flipped_triangles += 1;
                        }
                        piece[j] = pieces;
                        queue.push_back(j);
                    } else if !agrees {
                        return Err(invalid(
                            "it cannot be wound consistently (a one-sided surface such as a \
                             Möbius strip or a Klein bottle)"
                                .into(),
                        ));
                    }
                }
            }
        }
        pieces += 1;
    }

    // Each piece outwards: the volume it encloses (divergence theorem) must be positive.
    let mut volume = vec![0.0f64; pieces];
    let mut extent = vec![0.0f64; pieces];
    for (k, t) in tris.iter().enumerate() {
        let [a, b, c] = t.map(|i| merged[i as usize].coords.cast::<f64>());
        volume[piece[k]] += a.dot(&b.cross(&c)) / 6.0;
        let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
        extent[piece[k]] = extent[piece[k]].max(longest);
    }
    for (p, (&v, &l)) in volume.iter().zip(&extent).enumerate() {
        if v.abs() <= 1e-9 * l * l * l {
            return Err(invalid(format!(
                "piece {} of {pieces} encloses no volume (a flat or folded surface)",
                p + 1
            )));
        }
    }
    for (k, t) in tris.iter_mut().enumerate() {
        if volume[piece[k]] < 0.0 {
            t.swap(1, 2);
            report.flipped_triangles += 1;
        }
    }
    Ok(RepairedMesh {
        vertices: merged,
        indices: tris,
        repair: report,
    })
}

/// True when the triangle `t` of `vertices` has no area at `f32` precision (its three corners
/// on a line): its normal is undefined.
fn area_is_zero(vertices: &[Point3], t: [u32; 3]) -> bool {
    let [a, b, c] = t.map(|i| vertices[i as usize].coords);
    let cross = (b - a).cross(&(c - a)).norm();
    let longest: Real = (b - a)
        .norm_squared()
        .max((c - b).norm_squared())
        .max((a - c).norm_squared());
    // Written so that a NaN area counts as zero.
    cross.partial_cmp(&(1e-6 * longest)) != Some(std::cmp::Ordering::Greater)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> (Vec<Point3>, Vec<[u32; 3]>) {
        (
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    fn signed_volume(v: &[Point3], t: &[[u32; 3]]) -> f64 {
        t.iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| v[i as usize].coords.cast::<f64>());
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn an_outward_tetrahedron_is_used_as_given() {
        let (v, t) = tetra();
        let m = repair_mesh(&v, &t).unwrap();
        assert!(m.repair.is_empty(), "{}", m.repair);
        assert_eq!((m.vertices, m.indices), (v, t));
    }

    #[test]
    fn inward_and_mixed_windings_are_made_outward() {
        let (v, t) = tetra();
        let inward: Vec<[u32; 3]> = t.iter().map(|&[a, b, c]| [a, c, b]).collect();
        let m = repair_mesh(&v, &inward).unwrap();
        assert_eq!(m.repair.flipped_triangles, 4);
        assert!((signed_volume(&m.vertices, &m.indices) - 1.0 / 6.0).abs() < 1e-9);
        let mut mixed = t.clone();
        mixed[2] = [0, 2, 3];
        let m = repair_mesh(&v, &mixed).unwrap();
        assert_eq!(m.repair.flipped_triangles, 1);
        assert!((signed_volume(&m.vertices, &m.indices) - 1.0 / 6.0).abs() < 1e-9);
    }

    #[test]
    fn degenerate_duplicate_and_split_vertices_are_cleaned() {
        let (mut v, mut t) = tetra();
        // A copy of vertex 3 used by the last face, a repeated face and two degenerate ones.
        v.push(Point3::new(0.0, 0.0, 1.0));
        v.push(Point3::new(0.5, 0.5, 0.0));
        t[3] = [1, 2, 4];
        t.push([1, 2, 4]);
        t.push([2, 2, 0]);
        t.push([1, 5, 2]);
        let m = repair_mesh(&v, &t).unwrap();
        assert_eq!(m.repair.merged_vertices, 1);
        assert_eq!(m.repair.duplicate_triangles, 1);
        assert_eq!(m.repair.degenerate_triangles, 2);
        assert_eq!(m.indices.len(), 4);
    }

    #[test]
    fn open_flat_and_branching_surfaces_are_refused_with_the_reason() {
        let square = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let e = repair_mesh(&square, &[[0, 1, 2], [0, 2, 3]]).unwrap_err();
        assert!(e.to_string().contains("not closed"), "{e}");
        // Both sides of a square are one face twice: open once the copy is dropped.
        let e = repair_mesh(&square, &[[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]]).unwrap_err();
        assert!(e.to_string().contains("not closed"), "{e}");
        // A tetrahedron flattened into the square: closed, every face has an area, no volume.
        let e = repair_mesh(&square, &tetra().1).unwrap_err();
        assert!(e.to_string().contains("no volume"), "{e}");
        let e = repair_mesh(&square, &[[0, 1, 1]]).unwrap_err();
        assert!(e.to_string().contains("area"), "{e}");
        // Three triangles on one edge.
        let (mut v, mut t) = tetra();
        v.push(Point3::new(1.0, 1.0, 1.0));
        t.push([1, 2, 4]);
        let e = repair_mesh(&v, &t).unwrap_err();
        assert!(
            e.to_string().contains("manifold") || e.to_string().contains("closed"),
            "{e}"
        );
    }
}
