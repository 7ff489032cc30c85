//! Scalar and vector types shared by every fluidrec crate.
//!
//! One scalar type for the whole workspace: particle data is `f32` (half the memory traffic of
//! `f64`, and SPH's own discretisation error is far above `f32` round-off).

/// The scalar type of all particle data.
pub type Real = f32;
/// A 3D vector (position, velocity, acceleration) in domain units.
pub type Vec3 = nalgebra::Vector3<Real>;
/// A 3D point.
pub type Point3 = nalgebra::Point3<Real>;
/// A rigid transformation (rotation + translation), as parry3d uses for shape poses.
pub type Isometry3 = nalgebra::Isometry3<Real>;

/// Standard gravity in m/s², pointing down the z axis in fluidrec's convention (z up).
pub const GRAVITY: Real = 9.81;

/// Serialise a [`Vec3`] as `[x, y, z]` (the `serde` feature), without nalgebra's own serde.
#[cfg(feature = "serde")]
pub(crate) fn serialize_vec3<S: serde::Serializer>(v: &Vec3, s: S) -> Result<S::Ok, S::Error> {
    serde::Serialize::serialize(&[v.x, v.y, v.z], s)
}
