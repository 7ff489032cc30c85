use crate::math::Real;

/// Everything that can go wrong in `sph-core`: invalid parameters and invalid particle data.
///
/// A panic in this crate is a bug; bad input is one of these variants.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SphError {
    /// A parameter is outside its valid range (`name` says which, `reason` says why).
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Field name as in the parameter struct.
        name: &'static str,
        /// The offending value.
        value: Real,
        /// What the valid range is.
        reason: &'static str,
    },
    /// A particle position or velocity is NaN or infinite.
    #[error("particle {index} has a non-finite {what}")]
    NonFinite {
        /// Index of the particle in its set.
        index: usize,
        /// "position" or "velocity".
        what: &'static str,
    },
    /// An array passed alongside the particles has the wrong length.
    #[error("{what} has {actual} entries but there are {expected} particles")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        actual: usize,
        /// The particle count.
        expected: usize,
    },
    /// A triangle mesh obstacle could not be built.
    #[error("invalid obstacle mesh: {0}")]
    InvalidMesh(String),
    /// A point set spans more cells of the requested size than a neighbour grid can index
    /// ([`crate::neighbours::MAX_CELLS_PER_AXIS`] along one axis), or its extent is not
    /// representable: the coordinates are far outside any physical domain.
    #[error(
        "particles span {extent:.3e} m, more than a neighbour grid of {cell_size} m cells can index \
         (coordinates far outside the domain)"
    )]
    DomainTooLarge {
        /// Widest extent of the point set (m).
        extent: f64,
        /// The requested cell size (m).
        cell_size: Real,
    },
    /// A step left a particle faster than [`crate::WcsphParams::unstable_speed`]: the fluid
    /// has blown up (e.g. squeezed into a gap thinner than a spacing between obstacles and the
    /// domain). The simulation's state after that step is not physical; stop or start again.
    #[error(
        "the fluid became unstable at t = {time:.4} s: a particle moves at {speed:.3e} m/s, \
         faster than any water of this scene ({limit:.3} m/s); obstacles that leave gaps \
         thinner than a spacing, or forces far beyond gravity, cause this"
    )]
    Unstable {
        /// Simulated time at the end of the step (s).
        time: f64,
        /// The fastest particle's speed (m/s).
        speed: Real,
        /// [`crate::WcsphParams::unstable_speed`] (m/s).
        limit: Real,
    },
    /// A name (e.g. of an axis convention) is none of the known ones.
    #[error("unknown {what}: expected {expected}")]
    InvalidName {
        /// What was named.
        what: &'static str,
        /// The names that are known.
        expected: &'static str,
    },
    /// The 32-bit particle id space is exhausted.
    #[error("particle ids exhausted (more than u32::MAX particles created)")]
    IdsExhausted,
}

/// Check that `value` is finite and strictly positive.
pub(crate) fn positive(name: &'static str, value: Real) -> Result<(), SphError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Check that `value` is finite and not negative.
pub(crate) fn non_negative(name: &'static str, value: Real) -> Result<(), SphError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}
