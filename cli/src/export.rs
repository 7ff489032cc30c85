//! Axis conventions of exported files: [`sph_core::axes`], re-exported where the result
//! folder's writers use them (the VTK writers are `sph_core::vtk`).

pub use sph_core::axes::{FileAxes, Up};
