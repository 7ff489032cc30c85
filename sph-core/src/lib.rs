//! `sph-core`: SPH kernels, neighbour search and a weakly compressible SPH solver.
//!
//! The foundation of fluidrec. It knows nothing of videos or guiding; the crates above it
//! add their forces through [`Simulation::step`]'s per-particle external acceleration.
//!
//! - [`math`]: `Real = f32` and the nalgebra aliases every fluidrec crate uses.
//! - [`kernels`]: cubic spline (density, target kernel), spiky gradient (pressure), viscosity
//!   Laplacian, all with compact support `h` = the paper's smooth radius = 2 × particle spacing.
//! - [`neighbours`]: counting-sorted uniform grid, CSR neighbour lists, cross-set queries, and
//!   the brute-force oracle.
//! - [`FluidParticles`]: struct-of-arrays particles with stable `u32` ids.
//! - [`ply`]: binary particle files (positions, velocities, densities, ids) that Blender,
//!   Houdini and ParaView open, and a reader that checks them; `vtk` (feature `vtk`): the
//!   same particles, and triangle meshes, as ParaView `.vtu` files and `.pvd` collections.
//! - [`Domain`], [`Obstacle`]: floor at `z = 0`, optional side walls, parry3d obstacles, all
//!   sampled with Akinci boundary particles; [`obstacle_spec`]: obstacles as data (box, ball,
//!   OBJ mesh with the `obj` feature); [`repair_mesh`]: a triangle mesh as people have it made
//!   closed and outward-wound, or refused with the reason.
//! - [`Simulation`], [`WcsphParams`]: Tait EOS, eqs. 8–10, CFL step, symplectic Euler.
//! - [`dfsph`]: the divergence-free SPH pressure solver (Bender & Koschier), chosen with
//!   [`WcsphParams::pressure_solver`] = [`PressureSolver::Dfsph`]; same boundaries, same
//!   external-acceleration interface, steps limited by the particle speed.
//!
//! Coordinates: x, y horizontal, z up, floor at `z = min.z` of the domain (0 in fluidrec).
//!
//! # Example: a small dam break
//! ```
//! use sph_core::{Domain, SideWalls, Simulation, Vec3, WcsphParams, lattice_block};
//!
//! let params = WcsphParams::for_spacing(0.05, 0.4);
//! let domain = Domain::new(Vec3::zeros(), Vec3::new(0.8, 0.4, 0.6), SideWalls::CLOSED)?;
//! let mut sim = Simulation::new(params, domain, vec![])?;
//! for p in lattice_block(Vec3::zeros(), [6, 8, 8], params.spacing) {
//!     sim.add_particle(p, Vec3::zeros())?;
//! }
//! let steps = sim.advance(0.02, 0.005)?;
//! assert!(!steps.is_empty());
//! assert!(sim.fluid.positions.iter().all(|p| p.z >= 0.0));
//! # Ok::<(), sph_core::SphError>(())
//! ```
#![warn(missing_docs)]

pub mod axes;
pub mod boundary;
pub mod dfsph;
mod error;
pub mod kernels;
pub mod math;
pub mod mesh_repair;
pub mod neighbours;
pub mod obstacle_spec;
mod particles;
pub mod ply;
#[cfg(feature = "vtk")]
pub mod vtk;
pub mod wcsph;

pub use boundary::{BoundaryParticles, Domain, Obstacle, SideWalls};
pub use dfsph::{DfsphParams, PressureSolver};
pub use error::SphError;
pub use kernels::{CubicSpline, Kernels, Spiky, ViscosityLaplacian};
pub use math::{Isometry3, Point3, Real, Vec3};
pub use mesh_repair::{MeshRepair, RepairedMesh, repair_mesh};
pub use neighbours::{NeighbourGrid, NeighbourList, brute_force_neighbours};
pub use particles::{FluidParticles, lattice_block};
pub use wcsph::{PressureForm, Simulation, StepInfo, VISCOSITY_FACTOR_RANGE, WcsphParams};
