//! Plain 2D grids over the video frame (heights, velocity components).

use crate::GuidingError;
use sph_core::Real;

/// A scalar field on the frame's pixel grid, row-major, row 0 at the top of the image.
///
/// Pixel `(col, row)` is centred at `x = (col + 0.5)·dx`, `y = (rows − row − 0.5)·dx`: x to
/// the right, y up the image, in domain units.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid2 {
    /// Columns (image width in pixels).
    pub cols: usize,
    /// Rows (image height in pixels).
    pub rows: usize,
    /// Pixel size in domain units.
    pub dx: Real,
    /// Values, `rows × cols`, row 0 first.
    pub data: Vec<Real>,
}

impl Grid2 {
    /// A grid from its values.
    pub fn new(cols: usize, rows: usize, dx: Real, data: Vec<Real>) -> Result<Self, GuidingError> {
        if cols == 0 || rows == 0 {
            return Err(GuidingError::InvalidGrid(format!(
                "empty grid {cols}×{rows}"
            )));
        }
        if !(dx.is_finite() && dx > 0.0) {
            return Err(GuidingError::InvalidGrid(format!(
                "pixel size {dx} must be > 0"
            )));
        }
        if data.len() != cols * rows {
            return Err(GuidingError::InvalidGrid(format!(
                "{} values for a {cols}×{rows} grid",
                data.len()
            )));
        }
        Ok(Self {
            cols,
            rows,
            dx,
            data,
        })
    }

    /// The `(u, v)` grids of a horizontal velocity field from its x and y components,
    /// row-major with row 0 at the top and y up the image, in domain units per second: the
    /// form of the optical flow's `optflow::DomainVelocity` (`vx`, `vy`), which
    /// [`surface_frames`](crate::surface_frames) takes one pair per frame pair of.
    ///
    /// ```
    /// let (u, v) = guiding::Grid2::velocity_pair(2, 1, 0.1, vec![0.5, 0.5], vec![0.0, -0.1])?;
    /// assert_eq!((u.get(1, 0), v.get(1, 0)), (0.5, -0.1));
    /// # Ok::<(), guiding::GuidingError>(())
    /// ```
    ///
    /// # Errors
    /// As [`Grid2::new`], for either component.
    pub fn velocity_pair(
        cols: usize,
        rows: usize,
        dx: Real,
        vx: Vec<Real>,
        vy: Vec<Real>,
    ) -> Result<(Self, Self), GuidingError> {
        Ok((
            Self::new(cols, rows, dx, vx)?,
            Self::new(cols, rows, dx, vy)?,
        ))
    }

    /// A grid with `f(x, y)` at every pixel centre.
    pub fn from_fn(
        cols: usize,
        rows: usize,
        dx: Real,
        mut f: impl FnMut(Real, Real) -> Real,
    ) -> Self {
        let mut data = Vec::with_capacity(cols * rows);
        for r in 0..rows {
            for c in 0..cols {
                let (x, y) = Self::centre_of(c, r, rows, dx);
                data.push(f(x, y));
            }
        }
        Self {
            cols,
            rows,
            dx,
            data,
        }
    }

    /// A grid of one value.
    pub fn constant(cols: usize, rows: usize, dx: Real, value: Real) -> Self {
        Self {
            cols,
            rows,
            dx,
            data: vec![value; cols * rows],
        }
    }

    /// Centre of pixel `(col, row)`.
    #[inline]
    pub fn centre_of(col: usize, row: usize, rows: usize, dx: Real) -> (Real, Real) {
        (
            (col as Real + 0.5) * dx,
            (rows as Real - row as Real - 0.5) * dx,
        )
    }

    /// Width of the frame in domain units.
    pub fn width(&self) -> Real {
        self.cols as Real * self.dx
    }

    /// Height (y extent) of the frame in domain units.
    pub fn height(&self) -> Real {
        self.rows as Real * self.dx
    }

    /// Value at pixel `(col, row)`.
    #[inline]
    pub fn get(&self, col: usize, row: usize) -> Real {
        self.data[row * self.cols + col]
    }

    /// Bilinear sample at domain position `(x, y)`, clamped at the frame's edge.
    pub fn sample(&self, x: Real, y: Real) -> Real {
        let fc = (x / self.dx - 0.5).clamp(0.0, (self.cols - 1) as Real);
        let fr = (self.rows as Real - y / self.dx - 0.5).clamp(0.0, (self.rows - 1) as Real);
        let (c0, r0) = (fc.floor() as usize, fr.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(self.cols - 1), (r0 + 1).min(self.rows - 1));
        let (tc, tr) = (fc - c0 as Real, fr - r0 as Real);
        let top = self.get(c0, r0) * (1.0 - tc) + self.get(c1, r0) * tc;
        let bottom = self.get(c0, r1) * (1.0 - tc) + self.get(c1, r1) * tc;
        top * (1.0 - tr) + bottom * tr
    }

    /// Mean of the finite values (NaN if there are none).
    pub fn mean(&self) -> Real {
        let (s, n) = self
            .data
            .iter()
            .filter(|v| v.is_finite())
            .fold((0.0f64, 0usize), |(s, n), &v| (s + v as f64, n + 1));
        if n == 0 {
            Real::NAN
        } else {
            (s / n as f64) as Real
        }
    }

    /// Standard deviation of the finite values.
    pub fn std(&self) -> Real {
        let m = self.mean() as f64;
        let (s, n) = self
            .data
            .iter()
            .filter(|v| v.is_finite())
            .fold((0.0f64, 0usize), |(s, n), &v| {
                (s + (v as f64 - m).powi(2), n + 1)
            });
        if n == 0 {
            Real::NAN
        } else {
            (s / n as f64).sqrt() as Real
        }
    }

    /// Check that the values are finite, naming the first bad pixel.
    pub fn check_finite(&self, what: &'static str) -> Result<(), GuidingError> {
        match self.data.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => Err(GuidingError::NonFinite {
                what,
                col: i % self.cols,
                row: i / self.cols,
            }),
        }
    }

    /// True when `other` has the same size and pixel size.
    pub fn same_shape(&self, other: &Self) -> bool {
        self.cols == other.cols
            && self.rows == other.rows
            && (self.dx - other.dx).abs() <= 1e-6 * self.dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_follows_the_pixel_convention() {
        let g = Grid2::from_fn(8, 6, 0.5, |x, y| 2.0 * x + 3.0 * y);
        // Bottom-left pixel centre is (0.25, 0.25).
        assert_eq!(g.get(0, 5), 2.0 * 0.25 + 3.0 * 0.25);
        for (x, y) in [(0.3, 0.4), (1.7, 2.2), (3.7, 2.75)] {
            assert!((g.sample(x, y) - (2.0 * x + 3.0 * y)).abs() < 1e-4);
        }
        assert!(Grid2::new(2, 2, 1.0, vec![0.0; 3]).is_err());
        assert!(Grid2::new(2, 2, 0.0, vec![0.0; 4]).is_err());
    }
}
