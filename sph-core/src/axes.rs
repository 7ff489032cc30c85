//! Axis conventions of exported files.
//!
//! fluidrec's own axes (and every writer of this crate's: [`crate::ply`], [`crate::vtk`]) are
//! x right, y up the image, z up (floor at z = 0). Tools differ in which axis they take as
//! up: Blender is z-up and imports PLY as it is, but converts OBJ from the OBJ convention (y
//! up); Houdini is y-up. [`Up`] maps our coordinates into the convention a file is written
//! for, so each file lands upright in the tool it is made for.

use crate::Vec3;

/// Which axis of a written file points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Up {
    /// z up: the file holds fluidrec's own coordinates (Blender, ParaView).
    #[default]
    Z,
    /// y up: the file's `(x, y, z)` is fluidrec's `(x, z, −y)` (the OBJ and Houdini
    /// convention; a rotation, so triangle orientation is kept).
    Y,
}

impl Up {
    /// Our point `p` in this convention.
    pub fn apply(self, p: &Vec3) -> Vec3 {
        match self {
            Up::Z => *p,
            Up::Y => Vec3::new(p.x, p.z, -p.y),
        }
    }

    /// Every convention, in the order of [`Up::name`]'s names.
    pub const ALL: [Up; 2] = [Up::Z, Up::Y];

    /// The convention's name: `z` or `y`.
    pub fn name(self) -> &'static str {
        match self {
            Up::Z => "z",
            Up::Y => "y",
        }
    }

    /// How the file's coordinates relate to fluidrec's, for manifests.
    pub fn mapping(self) -> &'static str {
        match self {
            Up::Z => "(x, y, z) = fluidrec (x, y, z): z up",
            Up::Y => "(x, y, z) = fluidrec (x, z, -y): y up",
        }
    }
}

/// The axes of one kind of written file, as recorded in a manifest.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FileAxes {
    /// Which axis is up in the file.
    pub up: Up,
    /// The file's coordinates in terms of fluidrec's.
    pub mapping: String,
}

impl std::str::FromStr for Up {
    type Err = crate::SphError;

    /// `z` or `y` (either case).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|up| up.name().eq_ignore_ascii_case(s))
            .ok_or(crate::SphError::InvalidName {
                what: "up axis",
                expected: "z or y",
            })
    }
}

impl From<Up> for FileAxes {
    fn from(up: Up) -> Self {
        Self {
            up,
            mapping: up.mapping().into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y_up_is_a_rotation_that_puts_our_z_on_y() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        assert_eq!(Up::Y.apply(&p), Vec3::new(1.0, 3.0, -2.0));
        assert_eq!(Up::Z.apply(&p), p);
        // Orientation is kept: the image of a right-handed frame is right-handed.
        let (ex, ey, ez) = (Vec3::x(), Vec3::y(), Vec3::z());
        let det = Up::Y
            .apply(&ex)
            .cross(&Up::Y.apply(&ey))
            .dot(&Up::Y.apply(&ez));
        assert!((det - 1.0).abs() < 1e-6);
    }

    #[test]
    fn names_parse_back() {
        for up in Up::ALL {
            assert_eq!(up.name().parse::<Up>(), Ok(up));
            assert_eq!(up.name().to_uppercase().parse::<Up>(), Ok(up));
        }
        assert!("x".parse::<Up>().is_err() && "".parse::<Up>().is_err());
    }
}
