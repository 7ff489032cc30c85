//! Solid boundaries: the floor, optional side walls and static obstacles.
//!
//! Boundaries are sampled with boundary particles (Akinci et al. 2012): each boundary particle
//! `b` carries a volume `V_b = 1 / Σ_k W(x_b − x_k)` over its boundary neighbours, so that a
//! fluid particle next to a wall sees the density it would see inside the fluid
//! (`ρ_i = Σ_j m_j W_ij + ρ₀ Σ_b V_b W_ib`) and is pushed back by the wall's pressure. A
//! position clamp after each step is kept as a safety net and counted ([`crate::StepInfo`]),
//! so tests can assert the particles never needed it.

use crate::error::{SphError, positive};
use crate::kernels::CubicSpline;
use crate::math::{Isometry3, Point3, Real, Vec3};
use crate::mesh_repair::{MeshRepair, RepairedMesh, repair_mesh};
use crate::neighbours::NeighbourGrid;
use parry3d::shape::{Ball, Cuboid, SharedShape, TriMeshFlags};

/// Which vertical side walls a [`Domain`] has. A missing wall is an open side: particles may
/// leave through it (and fall off the floor's edge unless something removes them first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SideWalls {
    /// Wall in the plane `x = min.x`.
    pub x_min: bool,
    /// Wall in the plane `x = max.x`.
    pub x_max: bool,
    /// Wall in the plane `y = min.y`.
    pub y_min: bool,
    /// Wall in the plane `y = max.y`.
    pub y_max: bool,
}

impl SideWalls {
    /// All four walls: a closed tank.
    pub const CLOSED: Self = Self {
        x_min: true,
        x_max: true,
        y_min: true,
        y_max: true,
    };
    /// No walls: the open-sided box of the paper's generation and extinction model.
    pub const OPEN: Self = Self {
        x_min: false,
        x_max: false,
        y_min: false,
        y_max: false,
    };
}

/// The solid container: a floor over `[min.x, max.x] × [min.y, max.y]` at `z = min.z`, and
/// the chosen side walls up to `z = max.z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// Lower corner; the floor is the plane `z = min.z` (fluidrec uses `z = 0`).
    pub min: Vec3,
    /// Upper corner; walls reach up to `max.z`.
    pub max: Vec3,
    /// Which side walls exist.
    pub walls: SideWalls,
}

impl Domain {
    /// A domain with the floor at `z = 0`.
    pub fn new(min: Vec3, max: Vec3, walls: SideWalls) -> Result<Self, SphError> {
        let d = Self { min, max, walls };
        d.validate()?;
        Ok(d)
    }

    /// Check that the box is finite and not empty.
    pub fn validate(&self) -> Result<(), SphError> {
        for a in 0..3 {
            let name = ["domain extent x", "domain extent y", "domain extent z"][a];
            positive(name, self.max[a] - self.min[a])?;
        }
        Ok(())
    }

    /// Boundary particle positions for the floor and walls: `layers` layers of a simple
    /// cubic lattice of the given spacing just outside the solid faces, offset by half a
    /// spacing, so that they continue the lattice of a fluid block placed with
    /// [`crate::lattice_block`] from `min`. A fluid particle next to a wall then sees exactly the
    /// neighbourhood it would see inside the fluid; each boundary particle has the fluid
    /// particle's volume `m / ρ₀`. Open sides get no layers (the floor ends at their edge).
    pub fn sample(&self, spacing: Real, layers: usize) -> Vec<Vec3> {
        let ext = self.max - self.min;
        let cells = |len: Real| ((len / spacing).round() as i64).max(1);
        let (nx, ny, nz) = (cells(ext.x), cells(ext.y), cells(ext.z));
        let l = layers as i64;
        let w = self.walls;
        let (x0, x1) = (
            if w.x_min { -l } else { 0 },
            if w.x_max { nx + l } else { nx },
        );
        let (y0, y1) = (
            if w.y_min { -l } else { 0 },
            if w.y_max { ny + l } else { ny },
        );
        let mut out = Vec::new();
        for k in -l..nz {
            for j in y0..y1 {
                for i in x0..x1 {
                    let inside = i >= 0 && i < nx && j >= 0 && j < ny && k >= 0;
                    if !inside {
                        out.push(
                            self.min
                                + Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5)
                                    * spacing,
                        );
                    }
                }
            }
        }
        out
    }

    /// Push a particle that went through the floor or a wall back onto it and remove the
    /// velocity component into the solid. Returns true if it had to.
    #[inline]
    pub fn clamp(&self, p: &mut Vec3, v: &mut Vec3) -> bool {
        let mut hit = false;
        // Walls first: a particle that slipped through a wall just above the floor is moved
        // back over the floor before the floor test.
        if p.z <= self.max.z {
            let w = self.walls;
            if w.x_min && p.x < self.min.x {
                p.x = self.min.x;
                v.x = v.x.max(0.0);
                hit = true;
            }
            if w.x_max && p.x > self.max.x {
                p.x = self.max.x;
                v.x = v.x.min(0.0);
                hit = true;
            }
            if w.y_min && p.y < self.min.y {
                p.y = self.min.y;
                v.y = v.y.max(0.0);
                hit = true;
            }
            if w.y_max && p.y > self.max.y {
                p.y = self.max.y;
                v.y = v.y.min(0.0);
                hit = true;
            }
        }
        let over_floor =
            p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y;
        if over_floor && p.z < self.min.z {
            p.z = self.min.z;
            v.z = v.z.max(0.0);
            hit = true;
        }
        hit
    }
}

/// A static solid the fluid cannot enter: a cuboid, a ball or a closed triangle mesh, placed
/// by a pose. Sampled with boundary particles on its surface.
#[derive(Clone)]
pub struct Obstacle {
    shape: SharedShape,
    pose: Isometry3,
    surface: (Vec<Point3>, Vec<[u32; 3]>),
    aabb_min: Vec3,
    aabb_max: Vec3,
    repair: Option<MeshRepair>,
}

impl std::fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacle")
            .field("shape", &self.shape.shape_type())
            .field("pose", &self.pose)
            .finish()
    }
}

impl Obstacle {
    /// A box with the given half extents, centred at the pose's origin.
    pub fn cuboid(half_extents: Vec3, pose: Isometry3) -> Result<Self, SphError> {
        for a in 0..3 {
            positive("half_extents", half_extents[a])?;
        }
        finite_pose(&pose)?;
        let c = Cuboid::new(half_extents);
        let surface = c.to_trimesh();
        Ok(Self::from_parts(SharedShape::new(c), pose, surface))
    }

    /// A ball of the given radius, centred at the pose's origin.
    pub fn ball(radius: Real, pose: Isometry3) -> Result<Self, SphError> {
        positive("radius", radius)?;
        finite_pose(&pose)?;
        let b = Ball::new(radius);
        let surface = b.to_trimesh(48, 24);
        Ok(Self::from_parts(SharedShape::new(b), pose, surface))
    }

    /// A solid bounded by a triangle mesh (e.g. loaded from an OBJ file), repaired first by
    /// [`repair_mesh`]: duplicate vertices merged, degenerate and duplicate triangles dropped,
    /// every piece wound outwards; an open, non-manifold or flat mesh is refused with the
    /// reason ([`Obstacle::mesh_repair`] says what was changed).
    pub fn trimesh(
        vertices: Vec<Point3>,
        indices: Vec<[u32; 3]>,
        pose: Isometry3,
    ) -> Result<Self, SphError> {
        if let Some(i) = vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(SphError::InvalidMesh(format!("vertex {i} is not finite")));
        }
        finite_pose(&pose)?;
        if let Some(t) = indices
            .iter()
            .position(|t| t.iter().any(|&i| i as usize >= vertices.len()))
        {
            return Err(SphError::InvalidMesh(format!(
                "triangle {t} refers to a vertex beyond the {} given",
                vertices.len()
            )));
        }
        let RepairedMesh {
            vertices,
            indices,
            repair,
        } = repair_mesh(&vertices, &indices)?;
        // ORIENTED computes the pseudo-normals that `contains_point` needs on a mesh; without
        // them parry never reports a point inside a TriMesh.
        let shape = SharedShape::trimesh_with_flags(
            vertices.clone(),
            indices.clone(),
            TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES,
        )
        .map_err(|e| SphError::InvalidMesh(format!("{e:?}")))?;
        let mut obstacle = Self::from_parts(shape, pose, (vertices, indices));
        obstacle.repair = Some(repair);
        Ok(obstacle)
    }

    /// What [`Obstacle::trimesh`] changed in the given mesh (`None` for a box or a ball).
    pub fn mesh_repair(&self) -> Option<&MeshRepair> {
        self.repair.as_ref()
    }

    fn from_parts(
        shape: SharedShape,
        pose: Isometry3,
        surface: (Vec<Point3>, Vec<[u32; 3]>),
    ) -> Self {
        let aabb = shape.compute_aabb(&pose);
        Self {
            shape,
            pose,
            surface,
            aabb_min: aabb.mins.coords,
            aabb_max: aabb.maxs.coords,
            repair: None,
        }
    }

    /// The pose of the shape.
    pub fn pose(&self) -> &Isometry3 {
        &self.pose
    }

    /// The world-space axis-aligned bounding box `(min, max)`.
    pub fn aabb(&self) -> (Vec3, Vec3) {
        (self.aabb_min, self.aabb_max)
    }

    /// True when `p` lies inside the solid.
    #[inline]
    pub fn contains(&self, p: &Vec3) -> bool {
        if (0..3).any(|a| p[a] < self.aabb_min[a] || p[a] > self.aabb_max[a]) {
            return false;
        }
        self.shape.contains_point(&self.pose, &Point3::from(*p))
    }

    /// Move a point that is inside the solid to its surface and remove the velocity component
    /// pointing into it. Returns true if it had to.
    #[inline]
    pub fn clamp(&self, p: &mut Vec3, v: &mut Vec3) -> bool {
        if !self.contains(p) {
            return false;
        }
        let proj = self
            .shape
            .project_point(&self.pose, &Point3::from(*p), false);
        let out = proj.point.coords - *p;
        let len = out.norm();
        *p = proj.point.coords;
        if len > 1e-12 {
            let n = out / len;
            let vn = v.dot(&n);
            if vn < 0.0 {
                *v -= n * vn;
            }
        }
        true
    }

    /// How many points [`Obstacle::sample_surface`] generates at `spacing` before it drops
    /// the duplicates: the size of its working memory, computed without allocating. Callers
    /// use it to refuse an obstacle whose surface needs more boundary particles than the
    /// machine holds (a ball of radius 1000 m at a 2 cm spacing needs about 10¹⁰).
    /// Saturates at `u64::MAX`; a non-positive or non-finite spacing gives `u64::MAX`.
    pub fn surface_sample_count(&self, spacing: Real) -> u64 {
        if !(spacing.is_finite() && spacing > 0.0) {
            return u64::MAX;
        }
        let (verts, tris) = &self.surface;
        let mut total = 0.0f64;
        for t in tris {
            let [a, b, c] = t.map(|i| self.pose * verts[i as usize]);
            let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
            let n = (f64::from(longest) / f64::from(spacing)).ceil().max(1.0);
            total += (n + 1.0) * (n + 2.0) / 2.0;
        }
        if total.is_finite() && total < u64::MAX as f64 {
            total as u64
        } else {
            u64::MAX
        }
    }

    /// Boundary particle positions on the surface, about `spacing` apart.
    pub fn sample_surface(&self, spacing: Real) -> Vec<Vec3> {
        let (verts, tris) = &self.surface;
        let mut out = Vec::new();
        for t in tris {
            let [a, b, c] = t.map(|i| self.pose * verts[i as usize]);
            let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
            let n = (longest / spacing).ceil().max(1.0) as usize;
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (u, w) = (i as Real / n as Real, j as Real / n as Real);
                    out.push((a.coords * (1.0 - u - w)) + b.coords * u + c.coords * w);
                }
            }
        }
        dedup_close(out, spacing * 0.6)
    }
}

/// A pose with a NaN or infinite translation or rotation would place every boundary particle
/// at NaN.
fn finite_pose(pose: &Isometry3) -> Result<(), SphError> {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    if t.iter().chain(q.iter()).all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name: "pose",
            value: t.norm(),
            reason: "translation and rotation must be finite",
        })
    }
}

/// Greedily drop points closer than `tol` to a kept one: shared triangle edges sample twice
/// and sliver triangles (a tessellated ball's poles) oversample.
fn dedup_close(points: Vec<Vec3>, tol: Real) -> Vec<Vec3> {
    let Ok(grid) = NeighbourGrid::build(&points, tol.max(1e-9), false) else {
        return points;
    };
    let mut keep = vec![true; points.len()];
    for (i, p) in points.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        grid.for_each_neighbour(p, tol, |j, _| {
            if j as usize > i {
                keep[j as usize] = false;
            }
        });
    }
    points
        .into_iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(p))
        .collect()
}

/// Static boundary particles with their volumes and a neighbour grid. A fluid particle `i`
/// sees boundary particle `b` as a particle of mass `ρ₀ V_b` whose pressure mirrors its own
/// (Akinci et al. 2012).
#[derive(Debug, Clone, Default)]
pub struct BoundaryParticles {
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Volumes `V_b` (m³).
    pub volumes: Vec<Real>,
    grid: NeighbourGrid,
}

/// Akinci volumes `V_b = 1 / Σ_k W(x_b − x_k)` of a one-layer surface sampling: each sample
/// gets the share of the surface's "density" it covers, so uneven sampling averages out.
pub fn akinci_volumes(positions: &[Vec3], support_radius: Real) -> Result<Vec<Real>, SphError> {
    positive("support_radius", support_radius)?;
    let grid = NeighbourGrid::build(positions, support_radius, true)?;
    let kernel = CubicSpline::new(support_radius);
    Ok(positions
        .iter()
        .map(|p| {
            let mut sum = 0.0;
            grid.for_each_neighbour(p, support_radius, |_, q| {
                sum += kernel.value((p - q).norm())
            });
            1.0 / sum
        })
        .collect())
}

impl BoundaryParticles {
    /// Boundary particles at `positions` with the given volumes, for a kernel of support
    /// `support_radius`.
    pub fn new(
        positions: Vec<Vec3>,
        volumes: Vec<Real>,
        support_radius: Real,
    ) -> Result<Self, SphError> {
        positive("support_radius", support_radius)?;
        if volumes.len() != positions.len() {
            return Err(SphError::LengthMismatch {
                what: "boundary volumes",
                actual: volumes.len(),
                expected: positions.len(),
            });
        }
        if let Some(index) = volumes.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(SphError::NonFinite {
                index,
                what: "boundary volume",
            });
        }
        let grid = NeighbourGrid::build(&positions, support_radius, true)?;
        Ok(Self {
            positions,
            volumes,
            grid,
        })
    }

    /// Number of boundary particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The grid over the boundary particles (for cross-set queries from the fluid).
    pub fn grid(&self) -> &NeighbourGrid {
        &self.grid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube_mesh() -> (Vec<Point3>, Vec<[u32; 3]>) {
        Cuboid::new(Vec3::repeat(0.5)).to_trimesh()
    }

    #[test]
    fn surface_sample_count_bounds_the_samples_and_flags_huge_obstacles() {
        let pose = Isometry3::translation(0.5, 0.5, 0.1);
        let ball = Obstacle::ball(0.1, pose).unwrap();
        let cube = Obstacle::cuboid(Vec3::new(0.1, 0.2, 0.05), pose).unwrap();
        for o in [&ball, &cube] {
            let raw = o.surface_sample_count(0.02);
            let kept = o.sample_surface(0.02).len() as u64;
            assert!(kept > 0 && kept <= raw, "{kept} samples, estimate {raw}");
            // Halving the spacing quadruples the count of large triangles (the box) and at
            // least doubles it for triangles shorter than a spacing (the tessellated ball,
            // whose every triangle gets its corners and one more point per edge).
            let fine = o.surface_sample_count(0.01) as f64 / raw as f64;
            assert!((1.9..5.0).contains(&fine), "ratio {fine}");
        }
        let huge = Obstacle::ball(1000.0, pose).unwrap();
        assert!(huge.surface_sample_count(0.02) > 1_000_000_000);
        assert_eq!(ball.surface_sample_count(0.0), u64::MAX);
    }

    #[test]
    fn non_finite_poses_are_refused() {
        let bad = Isometry3::translation(Real::NAN, 0.0, 0.0);
        assert!(Obstacle::ball(0.1, bad).is_err());
        assert!(Obstacle::cuboid(Vec3::repeat(0.1), bad).is_err());
        let (v, i) = unit_cube_mesh();
        assert!(Obstacle::trimesh(v, i, bad).is_err());
    }

    #[test]
    fn obstacles_know_their_inside() {
        let pose = Isometry3::translation(1.0, 0.0, 0.5);
        let ball = Obstacle::ball(0.3, pose).unwrap();
        let cube = Obstacle::cuboid(Vec3::repeat(0.5), pose).unwrap();
        let (v, i) = unit_cube_mesh();
        let mesh = Obstacle::trimesh(v, i, pose).unwrap();
        for o in [&ball, &cube, &mesh] {
            assert!(o.contains(&Vec3::new(1.0, 0.1, 0.6)));
            assert!(!o.contains(&Vec3::new(2.0, 0.0, 0.5)));
        }
        // The mesh and the analytic cuboid agree on random points.
        for k in 0..500 {
            let f = k as Real * 0.618_034;
            let p = Vec3::new(
                0.3 + (f * 7.0).fract() * 1.4,
                -0.7 + (f * 3.0).fract() * 1.4,
                -0.2 + f.fract() * 1.4,
            );
            assert_eq!(mesh.contains(&p), cube.contains(&p), "at {p:?}");
        }
    }

    #[test]
    fn clamp_moves_inside_points_to_the_surface() {
        let cube = Obstacle::cuboid(Vec3::repeat(0.5), Isometry3::identity()).unwrap();
        let mut p = Vec3::new(0.0, 0.0, 0.45);
        let mut v = Vec3::new(0.3, 0.0, -1.0);
        assert!(cube.clamp(&mut p, &mut v));
        assert!((p.z - 0.5).abs() < 1e-5);
        assert!(v.z.abs() < 1e-6 && (v.x - 0.3).abs() < 1e-6);
        assert!(!cube.clamp(&mut Vec3::new(0.0, 0.0, 0.8), &mut v));
    }

    #[test]
    fn bad_obstacles_are_errors() {
        assert!(Obstacle::ball(-1.0, Isometry3::identity()).is_err());
        assert!(Obstacle::cuboid(Vec3::new(1.0, 0.0, 1.0), Isometry3::identity()).is_err());
        let (v, _) = unit_cube_mesh();
        assert!(Obstacle::trimesh(v.clone(), vec![[0, 1, 99]], Isometry3::identity()).is_err());
        assert!(Obstacle::trimesh(v, vec![], Isometry3::identity()).is_err());
    }

    #[test]
    fn surface_samples_cover_the_surface_evenly() {
        let ball = Obstacle::ball(0.5, Isometry3::identity()).unwrap();
        let s = ball.sample_surface(0.05);
        assert!(s.iter().all(|p| (p.norm() - 0.5).abs() < 0.01));
        // About area / spacing² samples.
        let expect = 4.0 * std::f32::consts::PI * 0.25 / 0.0025;
        assert!(
            (s.len() as Real) > 0.7 * expect && (s.len() as Real) < 2.5 * expect,
            "{}",
            s.len()
        );
    }

    #[test]
    fn domain_layers_continue_the_fluid_lattice() {
        let d = Domain::new(
            Vec3::zeros(),
            Vec3::new(1.0, 0.5, 0.5),
            SideWalls {
                x_min: true,
                ..SideWalls::OPEN
            },
        )
        .unwrap();
        let pts = d.sample(0.05, 3);
        // Floor: 20 × 10 sites × 3 layers (+ the x_min wall's columns below the floor), wall:
        // 3 layers × 10 × 10, plus the corner block under the wall.
        assert_eq!(pts.len(), 3 * 23 * 10 + 3 * 10 * 10);
        assert!(pts.iter().all(|p| p.z < 0.0 || p.x < 0.0));
        let fluid = crate::lattice_block(Vec3::zeros(), [20, 10, 10], 0.05);
        // The union is one lattice: every site is a multiple of the spacing away from another.
        let all: Vec<Vec3> = pts.iter().chain(&fluid).copied().collect();
        let grid = NeighbourGrid::build(&all, 0.051, false).unwrap();
        let n = grid.query(&fluid[..1], 0.051, false).pair_count();
        // Itself, three fluid neighbours (+x, +y, +z), the x_min wall (−x) and the floor (−z);
        // the y_min side is open, so nothing at −y.
        assert_eq!(
            n, 6,
            "a corner fluid particle sees the lattice continued through the walls"
        );
        assert!(Domain::new(Vec3::zeros(), Vec3::new(1.0, 0.0, 1.0), SideWalls::OPEN).is_err());
    }

    #[test]
    fn akinci_volumes_of_a_plane_are_about_one_spacing_squared() {
        let pts: Vec<Vec3> = (0..400)
            .map(|k| Vec3::new((k % 20) as Real * 0.05, (k / 20) as Real * 0.05, 0.0))
            .collect();
        let v = akinci_volumes(&pts, 0.1).unwrap();
        let centre = v[10 * 20 + 10];
        assert!(
            centre > 0.05f32.powi(3) * 0.5 && centre < 0.05f32.powi(3) * 3.0,
            "{centre}"
        );
        assert!(
            v.iter().all(|&x| x >= centre * 0.999),
            "edge samples cover more"
        );
        assert!(BoundaryParticles::new(pts.clone(), vec![1.0; 3], 0.1).is_err());
        assert!(BoundaryParticles::new(pts, v, 0.1).is_ok());
    }
}
