//! Height fields, the light source and the Lambertian renderer.

use crate::frame::Frame;
use crate::solver::SfsError;

/// A distant light source, given by its slant (angle from the vertical) and tilt (azimuth of
/// its horizontal direction, measured from the image's +x axis (right) towards +y (up)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Angle between the light direction and the vertical, in degrees (0 = overhead). Default 45.
    pub slant_deg: f32,
    /// Azimuth of the light's horizontal direction in degrees, counter-clockwise from +x (right)
    /// towards +y (image up). Default 0 (light from the right).
    pub tilt_deg: f32,
}

impl Default for Light {
    fn default() -> Self {
        Self {
            slant_deg: 45.0,
            tilt_deg: 0.0,
        }
    }
}

impl Light {
    /// A light with the given slant and tilt in degrees.
    pub fn new(slant_deg: f32, tilt_deg: f32) -> Self {
        Self {
            slant_deg,
            tilt_deg,
        }
    }

    /// The light of a sun at `azimuth_deg` in the image (0 = towards +x, the right; 90 = towards
    /// +y, up the image) and `elevation_deg` above the horizon: tilt = azimuth, slant =
    /// 90° − elevation.
    ///
    /// Errors when the azimuth is not finite or the elevation is outside `(1°, 90°]` (a sun at
    /// the horizon lights nothing a top view can use).
    pub fn from_sun(azimuth_deg: f32, elevation_deg: f32) -> Result<Self, SfsError> {
        if !azimuth_deg.is_finite() {
            return Err(SfsError::InvalidParams(format!(
                "sun azimuth {azimuth_deg} is not a finite angle in degrees"
            )));
        }
        if !(elevation_deg.is_finite() && elevation_deg > 1.0 && elevation_deg <= 90.0) {
            return Err(SfsError::InvalidParams(format!(
                "sun elevation {elevation_deg}° must be above 1° and at most 90° (overhead)"
            )));
        }
        Ok(Self {
            slant_deg: 90.0 - elevation_deg,
            tilt_deg: (azimuth_deg + 180.0).rem_euclid(360.0) - 180.0,
        })
    }

    /// The sun's azimuth in the image (degrees, 0 = right, 90 = up), in `(−180, 180]`.
    pub fn azimuth_deg(&self) -> f32 {
        self.tilt_deg
    }

    /// The sun's elevation above the horizon in degrees (90° − slant).
    pub fn elevation_deg(&self) -> f32 {
        90.0 - self.slant_deg
    }

    /// Unit vector towards the light `(lx, ly, lz)`, z up.
    pub fn direction(&self) -> [f32; 3] {
        let s = self.slant_deg.to_radians();
        let t = self.tilt_deg.to_radians();
        [s.sin() * t.cos(), s.sin() * t.sin(), s.cos()]
    }

    /// The light from a direction vector (need not be normalised; must have `z > 0`).
    pub fn from_direction(d: [f32; 3]) -> Self {
        let h = d[0].hypot(d[1]);
        Self {
            slant_deg: h.atan2(d[2]).to_degrees(),
            tilt_deg: d[1].atan2(d[0]).to_degrees(),
        }
    }
}

/// A water-surface height field on a regular grid, in domain units.
///
/// Row 0 is the top of the image; pixel `(col, row)` has its centre at
/// `x = (col + 0.5)·dx`, `y = (rows − row − 0.5)·dx`, and `data[row * cols + col]` is its
/// absolute height `z` (z up).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeightField {
    /// Number of columns.
    pub cols: usize,
    /// Number of rows.
    pub rows: usize,
    /// Grid spacing in domain units (`width / cols`).
    pub dx: f32,
    /// Row-major heights, `data[row * cols + col]`.
    pub data: Vec<f32>,
}

impl HeightField {
    /// Refuse heights no water has: not finite, or farther from the still `depth` than twice
    /// the larger of the frame's width (`cols · dx`) and the depth. Waves taller than the
    /// frame is wide come from a wrong light or albedo, not from water.
    pub fn check_plausible(&self, depth: f32) -> Result<(), crate::SfsError> {
        let width = self.cols as f32 * self.dx;
        if self.data.iter().any(|h| !h.is_finite()) {
            return Err(crate::SfsError::ImplausibleHeights(
                "some heights are not finite".into(),
            ));
        }
        let limit = width.max(depth) * 2.0;
        let (lo, hi) = self
            .data
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            });
        if self.data.is_empty() || ((lo - depth).abs() <= limit && (hi - depth).abs() <= limit) {
            Ok(())
        } else {
            Err(crate::SfsError::ImplausibleHeights(format!(
                "heights from {lo:.3e} to {hi:.3e} m for a still depth of {depth} m and a \
                 {width} m wide frame"
            )))
        }
    }

    /// A height field whose value at the centre `(x, y)` of each pixel is `f(x, y)`.
    pub fn from_fn(cols: usize, rows: usize, dx: f32, mut f: impl FnMut(f32, f32) -> f32) -> Self {
        let mut data = Vec::with_capacity(cols * rows);
        for row in 0..rows {
            for col in 0..cols {
                let (x, y) = pixel_centre(col, row, rows, dx);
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

    /// Slopes `[a, b]` (height per pixel) of the least-squares plane `a (c − c̄) + b (r − r̄)`
    /// through the heights (the pixel coordinates centred, so the two decouple).
    pub fn plane_slopes(&self) -> [f64; 2] {
        plane_slopes(&self.data, self.cols, self.rows)
    }

    /// Subtract the plane of `slopes` (as [`HeightField::plane_slopes`] gives them); the mean
    /// height is kept.
    pub fn subtract_plane(&mut self, slopes: [f64; 2]) {
        let (cols, rows) = (self.cols, self.rows);
        for (k, z) in self.data.iter_mut().enumerate() {
            *z = (f64::from(*z) - plane_at(k % cols, k / cols, cols, rows, slopes)) as f32;
        }
    }

    /// Mean height.
    pub fn mean(&self) -> f32 {
        if self.data.is_empty() {
            return 0.0;
        }
        (self.data.iter().map(|&v| f64::from(v)).sum::<f64>() / self.data.len() as f64) as f32
    }

    /// Height at `(col, row)`.
    ///
    /// # Panics
    /// When `(col, row)` is outside the grid.
    pub fn get(&self, col: usize, row: usize) -> f32 {
        assert!(col < self.cols && row < self.rows, "cell outside grid");
        self.data[row * self.cols + col]
    }

    /// Root-mean-square difference to another height field of the same grid (the paper's
    /// depth error `e = √(Σ (z_gt − z)² / n)`, §7.2); `None` when the grids differ.
    pub fn rmse(&self, other: &HeightField) -> Option<f32> {
        if self.cols != other.cols || self.rows != other.rows || self.data.len() != other.data.len()
        {
            return None;
        }
        if self.data.is_empty() {
            return Some(0.0);
        }
        let ss: f64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
            .sum();
        Some((ss / self.data.len() as f64).sqrt() as f32)
    }

    /// Surface gradient `(∂z/∂x, ∂z/∂y)` at every pixel by central differences (one-sided at the
    /// border), with y up (so `∂z/∂y` is taken towards row − 1).
    ///
    /// # Panics
    /// When `data.len() < cols * rows`.
    pub fn gradients(&self) -> Vec<[f32; 2]> {
        let (c, r) = (self.cols, self.rows);
        let mut out = Vec::with_capacity(c * r);
        let z = |col: usize, row: usize| self.data[row * c + col];
        for row in 0..r {
            for col in 0..c {
                let p = if c < 2 {
                    0.0
                } else if col == 0 {
                    (z(1, row) - z(0, row)) / self.dx
                } else if col == c - 1 {
                    (z(col, row) - z(col - 1, row)) / self.dx
                } else {
                    (z(col + 1, row) - z(col - 1, row)) / (2.0 * self.dx)
                };
                // y grows towards row 0.
                let q = if r < 2 {
                    0.0
                } else if row == 0 {
                    (z(col, 0) - z(col, 1)) / self.dx
                } else if row == r - 1 {
                    (z(col, row - 1) - z(col, row)) / self.dx
                } else {
                    (z(col, row - 1) - z(col, row + 1)) / (2.0 * self.dx)
                };
                out.push([p, q]);
            }
        }
        out
    }
}

/// Centre `(x, y)` of pixel `(col, row)` in domain units (y up, row 0 at the top).
pub fn pixel_centre(col: usize, row: usize, rows: usize, dx: f32) -> (f32, f32) {
    (
        (col as f32 + 0.5) * dx,
        (rows as f32 - row as f32 - 0.5) * dx,
    )
}

/// Lambertian reflectance of a surface with gradient `(p, q)`:
/// `max(0, n·l)` with `n = (−p, −q, 1)/√(1 + p² + q²)`.
pub fn lambertian(p: f32, q: f32, light: [f32; 3]) -> f32 {
    let ndotl = (light[2] - light[0] * p - light[1] * q) / (1.0 + p * p + q * q).sqrt();
    ndotl.max(0.0)
}

/// Render a height field as an orthographic top view under a distant light:
/// `I = clamp(ρ · max(0, n·l), 0, 1)`, normals from central differences.
///
/// # Panics
/// When `height.data.len() < cols * rows`.
pub fn render_lambertian(height: &HeightField, light: &Light, albedo: f32) -> Frame {
    let l = light.direction();
    let data = height
        .gradients()
        .into_iter()
        .map(|[p, q]| (albedo * lambertian(p, q, l)).clamp(0.0, 1.0))
        .collect();
    Frame {
        width: height.cols,
        height: height.rows,
        data,
    }
}

/// Slopes of the least-squares plane `a (c − c̄) + b (r − r̄)` of a row-major `cols × rows`
/// grid (the one home of the plane fit: [`HeightField::plane_slopes`], the solver's `level`).
pub(crate) fn plane_slopes<T: Copy + Into<f64>>(u: &[T], cols: usize, rows: usize) -> [f64; 2] {
    let (cm, rm) = ((cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0);
    let (mut sxz, mut syz, mut sxx, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for r in 0..rows {
        for c in 0..cols {
            let (x, y) = (c as f64 - cm, r as f64 - rm);
            let z: f64 = u[r * cols + c].into();
            sxz += x * z;
            syz += y * z;
            sxx += x * x;
            syy += y * y;
        }
    }
    [
        if sxx > 0.0 { sxz / sxx } else { 0.0 },
        if syy > 0.0 { syz / syy } else { 0.0 },
    ]
}

/// The plane of `slopes` at pixel `(c, r)` of a `cols × rows` grid (0 at the grid's centre).
pub(crate) fn plane_at(c: usize, r: usize, cols: usize, rows: usize, slopes: [f64; 2]) -> f64 {
    let (cm, rm) = ((cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0);
    slopes[0] * (c as f64 - cm) + slopes[1] * (r as f64 - rm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_direction_round_trips() {
        let l = Light::new(30.0, 120.0);
        let d = l.direction();
        assert!((d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - 1.0).abs() < 1e-6);
        let back = Light::from_direction(d);
        assert!((back.slant_deg - 30.0).abs() < 1e-4);
        assert!((back.tilt_deg - 120.0).abs() < 1e-4);
    }

    #[test]
    fn sun_angles_map_to_slant_and_tilt() {
        let l = Light::from_sun(90.0, 60.0).unwrap();
        assert!((l.slant_deg - 30.0).abs() < 1e-5 && (l.tilt_deg - 90.0).abs() < 1e-5);
        let d = l.direction();
        assert!(d[0].abs() < 1e-6 && d[1] > 0.0, "{d:?}");
        let l = Light::from_sun(270.0, 45.0).unwrap();
        assert!((l.azimuth_deg() + 90.0).abs() < 1e-4 && (l.elevation_deg() - 45.0).abs() < 1e-5);
        for (az, el) in [
            (0.0, 0.5),
            (0.0, 91.0),
            (f32::NAN, 30.0),
            (0.0, f32::INFINITY),
        ] {
            let e = Light::from_sun(az, el).unwrap_err().to_string();
            assert!(e.contains("sun"), "{e}");
        }
    }

    #[test]
    fn gradients_of_a_plane_are_exact_with_y_up() {
        let h = HeightField::from_fn(7, 5, 0.1, |x, y| 0.3 * x - 0.2 * y + 1.0);
        for g in h.gradients() {
            assert!((g[0] - 0.3).abs() < 1e-4, "{g:?}");
            assert!((g[1] + 0.2).abs() < 1e-4, "{g:?}");
        }
        // Row 0 is the top: it has the largest y.
        assert!(h.get(0, 0) < h.get(0, 4));
    }

    #[test]
    fn rmse_of_a_shift_is_the_shift() {
        let a = HeightField::from_fn(4, 3, 0.1, |x, y| x + y);
        let mut b = a.clone();
        b.data.iter_mut().for_each(|v| *v += 0.25);
        assert!((a.rmse(&b).unwrap() - 0.25).abs() < 1e-6);
        let c = HeightField::from_fn(3, 3, 0.1, |_, _| 0.0);
        assert!(a.rmse(&c).is_none());
    }

    #[test]
    fn flat_surface_renders_albedo_times_cos_slant() {
        let h = HeightField::from_fn(5, 4, 0.2, |_, _| 0.1);
        let f = render_lambertian(&h, &Light::new(60.0, 10.0), 0.8);
        for v in f.data {
            assert!((v - 0.4).abs() < 1e-6);
        }
    }

    #[test]
    fn slope_facing_the_light_is_brighter() {
        // Light from +x; a surface rising towards −x faces it.
        let h = HeightField::from_fn(8, 8, 0.1, |x, _| -0.2 * x);
        let f = render_lambertian(&h, &Light::new(30.0, 0.0), 1.0);
        assert!(f.data[10] > 30f32.to_radians().cos());
    }
}
