//! Camera geometry: frames filmed at an angle, resampled onto a metric top view of the water.
//!
//! Every other part of `sfs` reads a frame as an orthographic view straight down, one pixel one
//! square of water. Water is mostly filmed from a bank or a bridge, tilted 30–70° from
//! vertical through a perspective lens, so the far side of the frame covers many times the
//! ground of the near side. As coastal imaging stations do, a [`Homography`] maps the image
//! onto the water plane, from either
//! - four or more [`GroundPoint`]s, image positions with their positions on the water plane in
//!   metres ([`Homography::from_ground_points`], [`parse_ground_points`] reads them from CSV), or
//! - a [`CameraPose`]: height above the water, tilt from vertical, heading and field of view
//!   ([`Homography::from_camera`]).
//!
//! A [`Rectification`] then fixes the metric grid (the domain, its cell size from the ground
//! footprint of the pixels, a validity mask for ground the camera does not see or sees too
//! coarsely) and resamples each linear frame onto it ([`Rectification::apply`]), before the
//! illumination fit. Shape from shading and optical flow run on the rectified grid as on any
//! top view; [`Rectification::undo_parallax`] moves the heights to where the rays met the
//! surface (a crest seen at an angle appears displaced towards the camera's far side).
//!
//! # Conventions
//! - Image positions are in pixels of the input frame as image editors show them: `u` to the
//!   right, `v` down, from the top-left corner of the image (pixel `(col, row)` has its centre
//!   at `(col + 0.5, row + 0.5)`).
//! - Ground positions are metres on the water plane, `x` and `y` a right-handed pair seen from
//!   above (`z` up). For a [`CameraPose`], the origin is below the camera, `x` east and `y` north
//!   (heading 0 looks north). The rectified frame has row 0 at the largest `y`, as every `sfs`
//!   frame, so a light's tilt is measured from the ground's `+x` towards `+y`.
//!
//! # Example
//! ```
//! use sfs::geometry::{CameraPose, Homography, Rectification, RectifyParams};
//! use sfs::Frame;
//!
//! // A camera 3 m above a pond, tilted 45° from vertical, 60° horizontal field of view.
//! let pose = CameraPose { height: 3.0, tilt_deg: 45.0, heading_deg: 0.0, fov_deg: Some(60.0), focal_px: None };
//! let h = Homography::from_camera(&pose, 320, 240)?;
//! let rect = Rectification::new(&h, (320, 240), &RectifyParams::default())?;
//! let frame = Frame::filled(320, 240, 0.4);
//! let top = rect.apply(&frame)?;
//! assert_eq!((top.width, top.height), (rect.cols, rect.rows));
//! assert!(rect.coarsest_footprint <= 2.0 * rect.finest_footprint + 1e-9);
//! # Ok::<(), sfs::geometry::GeometryError>(())
//! ```

use nalgebra::{Matrix3, SMatrix, Vector3};
use rayon::prelude::*;

use crate::frame::Frame;
use crate::height::HeightField;

/// Why a camera geometry was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    /// Fewer than four ground points.
    #[error("{given} ground point(s) given: a homography needs at least 4")]
    TooFewPoints {
        /// How many were given.
        given: usize,
    },
    /// A value that is not a finite number, or out of its range.
    #[error("{what} = {value} is outside {range}")]
    OutOfRange {
        /// Which value.
        what: String,
        /// The value given.
        value: f64,
        /// The accepted range, in words.
        range: &'static str,
    },
    /// The points do not fix a homography (three on one line, two the same).
    #[error("ground points {0}")]
    Degenerate(String),
    /// The ground axes are mirrored as seen from above.
    #[error(
        "the ground points' axes are mirrored as seen from above (x, y and z up must be \
         right-handed): swap x and y, or negate one of them"
    )]
    Mirrored,
    /// Part of what must be on the water is above the horizon.
    #[error("{0}")]
    Horizon(String),
    /// A points file that cannot be read.
    #[error("ground points, line {line}: {message}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The rectified grid cannot be made.
    #[error("rectified grid: {0}")]
    Grid(String),
    /// A frame of another size than the geometry was made for.
    #[error("frame is {width}×{height} pixels, the camera geometry is for {cols}×{rows}")]
    FrameSize {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Expected width.
        cols: usize,
        /// Expected height.
        rows: usize,
    },
}

/// An image position and the ground position it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPoint {
    /// Image position `[u, v]` in pixels (`u` right, `v` down, from the top-left corner).
    pub pixel: [f64; 2],
    /// Position on the water plane `[x, y]` in metres.
    pub ground: [f64; 2],
}

/// Read ground points from CSV text: one point per line, `u, v, x, y` (image pixels, then
/// metres on the water plane); an optional header line (any line whose first field is not a
/// number, before the first point), blank lines and `#` comments are skipped.
pub fn parse_ground_points(text: &str) -> Result<Vec<GroundPoint>, GeometryError> {
    let mut points = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line
            .split([',', ';', '\t'])
            .map(str::trim)
            .filter(|f| !f.is_empty())
            .collect();
        let first_is_number = fields.first().is_some_and(|f| f.parse::<f64>().is_ok());
        if points.is_empty() && !first_is_number {
            continue; // the header
        }
        let err = |message: String| GeometryError::Parse {
            line: i + 1,
            message,
        };
        if fields.len() != 4 {
            return Err(err(format!(
                "{} fields, expected 4 (u, v, x, y: image pixels, then metres)",
                fields.len()
            )));
        }
        let mut v = [0.0f64; 4];
        for (k, f) in fields.iter().enumerate() {
            v[k] = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{f:?} is not a finite number")))?;
        }
        points.push(GroundPoint {
            pixel: [v[0], v[1]],
            ground: [v[2], v[3]],
        });
    }
    Ok(points)
}

/// Where the camera is and how it looks at the water.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Height of the camera above the water (m), in `(0, 10000]`.
    pub height: f64,
    /// Angle of the view axis from straight down (degrees), in `[0, 89]`.
    pub tilt_deg: f64,
    /// Compass heading of the view (degrees clockwise from the ground's `+y`, north).
    pub heading_deg: f64,
    /// Horizontal field of view (degrees, in `(0, 170]`); or give `focal_px`.
    pub fov_deg: Option<f64>,
    /// Focal length in pixels of the input frame; or give `fov_deg`.
    pub focal_px: Option<f64>,
}

impl std::str::FromStr for CameraPose {
    type Err = GeometryError;

    /// `height=H,tilt=T[,heading=A][,fov=F | focal=PX]`, e.g. `height=4,tilt=50,fov=62`.
    fn from_str(s: &str) -> Result<Self, GeometryError> {
        let mut pose = CameraPose {
            height: f64::NAN,
            tilt_deg: f64::NAN,
            heading_deg: 0.0,
            fov_deg: None,
            focal_px: None,
        };
        let bad = |message: String| GeometryError::Parse { line: 1, message };
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("{part:?} is not key=value")))?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| bad(format!("{key}: {value:?} is not a number")))?;
            match key.trim() {
                "height" => pose.height = value,
                "tilt" => pose.tilt_deg = value,
                "heading" => pose.heading_deg = value,
                "fov" => pose.fov_deg = Some(value),
                "focal" => pose.focal_px = Some(value),
                other => {
                    return Err(bad(format!(
                        "unknown key {other:?} (height, tilt, heading, fov, focal)"
                    )));
                }
            }
        }
        if pose.height.is_nan() || pose.tilt_deg.is_nan() {
            return Err(bad("height= and tilt= are required".into()));
        }
        Ok(pose)
    }
}

impl CameraPose {
    /// Refuse values that no camera over water has.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let range = |what: &str, value: f64, ok: bool, range: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(GeometryError::OutOfRange {
                    what: what.into(),
                    value,
                    range,
                })
            }
        };
        range(
            "camera height (m)",
            self.height,
            self.height > 0.0 && self.height <= 1e4,
            "(0, 10000]",
        )?;
        range(
            "camera tilt (degrees from vertical)",
            self.tilt_deg,
            (0.0..=89.0).contains(&self.tilt_deg),
            "[0, 89]: at 90° and beyond the camera looks at the horizon or the sky",
        )?;
        range(
            "camera heading (degrees)",
            self.heading_deg,
            self.heading_deg.abs() <= 720.0,
            "[-720, 720]",
        )?;
        match (self.fov_deg, self.focal_px) {
            (Some(f), None) => range(
                "camera field of view (degrees)",
                f,
                f > 0.0 && f <= 170.0,
                "(0, 170]",
            ),
            (None, Some(f)) => range(
                "camera focal length (pixels)",
                f,
                f > 0.0 && f <= 1e6,
                "(0, 1e6]",
            ),
            _ => Err(GeometryError::Parse {
                line: 1,
                message: "give exactly one of fov= (degrees) and focal= (pixels)".into(),
            }),
        }
    }

    /// Focal length in pixels for frames `image_width` pixels wide.
    pub fn focal_for(&self, image_width: usize) -> f64 {
        match (self.fov_deg, self.focal_px) {
            (_, Some(f)) => f,
            (Some(fov), None) => 0.5 * image_width as f64 / (0.5 * fov.to_radians()).tan(),
            (None, None) => f64::NAN,
        }
    }
}

/// A projective map from image positions to ground positions (and back).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography {
    /// Image `(u, v, 1)` → ground `(x, y, w)` (homogeneous), normalised so that `w > 0` for the
    /// image positions that see the water.
    pub to_ground: Matrix3<f64>,
    /// The inverse: ground → image.
    pub to_image: Matrix3<f64>,
    /// Where the camera is (`[x, y, height]` in metres), when known: given by a
    /// [`CameraPose`], or recovered from ground points under a centred principal point and
    /// square pixels (not for a view straight down, where it is not observable).
    pub camera: Option<[f64; 3]>,
}

fn apply_h(m: &Matrix3<f64>, p: [f64; 2]) -> Option<[f64; 2]> {
    let r = m * Vector3::new(p[0], p[1], 1.0);
    (r.z > 1e-12 && r.x.is_finite() && r.y.is_finite()).then(|| [r.x / r.z, r.y / r.z])
}

/// The similarity that moves `pts` to their centroid and scales them to mean distance √2
/// (Hartley's normalisation), as a matrix.
fn normalising(pts: &[[f64; 2]]) -> Matrix3<f64> {
    let n = pts.len() as f64;
    let (cx, cy) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let mean_d = pts
        .iter()
        .map(|p| (p[0] - cx).hypot(p[1] - cy))
        .sum::<f64>()
        / n;
    let s = if mean_d > 0.0 {
        std::f64::consts::SQRT_2 / mean_d
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0)
}

/// Why `pts` (three or more) cannot fix a plane map: all on one line, or two the same.
fn spread_problem(pts: &[[f64; 2]], what: &str) -> Option<String> {
    let n = pts.len() as f64;
    let (cx, cy) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let (big, small) = (0.5 * tr + disc, 0.5 * tr - disc);
    if big <= 0.0 {
        return Some(format!("all at one {what} position"));
    }
    if small / big < 1e-6 {
        return Some(format!("on one line in the {what}"));
    }
    if pts.len() == 4 {
        let scale = big;
        for skip in 0..4 {
            let t: Vec<[f64; 2]> = (0..4).filter(|&k| k != skip).map(|k| pts[k]).collect();
            let area = ((t[1][0] - t[0][0]) * (t[2][1] - t[0][1])
                - (t[2][0] - t[0][0]) * (t[1][1] - t[0][1]))
                .abs();
            if area * area < 1e-8 * scale * scale {
                let ids: Vec<String> = (0..4)
                    .filter(|&k| k != skip)
                    .map(|k| (k + 1).to_string())
                    .collect();
                return Some(format!(
                    "{} lie on one line in the {what}: with four points no three may",
                    ids.join(", ")
                ));
            }
        }
    }
    None
}

impl Homography {
    /// The homography that maps each point's image position to its ground position (least
    /// squares for more than four, by the normalised direct linear transform).
    ///
    /// Errors: fewer than four points, non-finite values, points on one line (in the image or
    /// on the ground) or coinciding, a mirrored ground frame, or points the map sends beyond
    /// the horizon (inconsistent points).
    pub fn from_ground_points(points: &[GroundPoint]) -> Result<Self, GeometryError> {
        if points.len() < 4 {
            return Err(GeometryError::TooFewPoints {
                given: points.len(),
            });
        }
        for (k, p) in points.iter().enumerate() {
            for (what, v) in [
                ("u", p.pixel[0]),
                ("v", p.pixel[1]),
                ("x", p.ground[0]),
                ("y", p.ground[1]),
            ] {
                if !v.is_finite() || v.abs() > 1e7 {
                    return Err(GeometryError::OutOfRange {
                        what: format!("point {} {what}", k + 1),
                        value: v,
                        range: "finite, at most 1e7 in size",
                    });
                }
            }
        }
        let img: Vec<[f64; 2]> = points.iter().map(|p| p.pixel).collect();
        let gnd: Vec<[f64; 2]> = points.iter().map(|p| p.ground).collect();
        if let Some(p) = spread_problem(&img, "image") {
            return Err(GeometryError::Degenerate(p));
        }
        if let Some(p) = spread_problem(&gnd, "ground") {
            return Err(GeometryError::Degenerate(p));
        }
        let (ti, tg) = (normalising(&img), normalising(&gnd));
        let mut ata = SMatrix::<f64, 9, 9>::zeros();
        for (a, b) in img.iter().zip(&gnd) {
            let p = ti * Vector3::new(a[0], a[1], 1.0);
            let q = tg * Vector3::new(b[0], b[1], 1.0);
            let (u, v, x, y) = (p.x, p.y, q.x, q.y);
            let rows = [
                [-u, -v, -1.0, 0.0, 0.0, 0.0, x * u, x * v, x],
                [0.0, 0.0, 0.0, -u, -v, -1.0, y * u, y * v, y],
            ];
            for r in rows {
                let r = SMatrix::<f64, 9, 1>::from_row_slice(&r);
                ata += r * r.transpose();
            }
        }
        let eig = ata.symmetric_eigen();
        let mut order: Vec<usize> = (0..9).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (e0, e1) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
        let e_max = eig.eigenvalues[order[8]];
        if e1 <= 1e-10 * e_max || e0 > 1e-3 * e1 && points.len() == 4 {
            return Err(GeometryError::Degenerate(
                "do not fix a plane map (check that each image position belongs to its ground \
                 position)"
                    .into(),
            ));
        }
        let h = eig.eigenvectors.column(order[0]);
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let tg_inv = tg
            .try_inverse()
            .ok_or_else(|| GeometryError::Degenerate("are not finite".into()))?;
        let mut to_ground = tg_inv * hn * ti;
        // w > 0 at the points: the sign that sees them in front of the camera.
        let c = points.iter().fold([0.0, 0.0], |a, p| {
            [
                a[0] + p.pixel[0] / points.len() as f64,
                a[1] + p.pixel[1] / points.len() as f64,
            ]
        });
        if (to_ground * Vector3::new(c[0], c[1], 1.0)).z < 0.0 {
            to_ground = -to_ground;
        }
        let scale = to_ground.abs().max();
        to_ground /= scale;
        for (k, p) in points.iter().enumerate() {
            let w = (to_ground * Vector3::new(p.pixel[0], p.pixel[1], 1.0)).z;
            if w <= 0.0 {
                return Err(GeometryError::Horizon(format!(
                    "ground point {} would lie beyond the horizon of the others: the points \
                     are inconsistent",
                    k + 1
                )));
            }
        }
        let mut hom = Self::from_matrix(to_ground)?;
        if hom.jacobian_det(c) > 0.0 {
            return Err(GeometryError::Mirrored);
        }
        hom.camera = None;
        Ok(hom)
    }

    /// Like [`Homography::from_ground_points`], and the camera's position recovered for frames
    /// of `image_size` (principal point at the centre, square pixels), when it is observable.
    pub fn from_ground_points_in(
        points: &[GroundPoint],
        image_size: (usize, usize),
    ) -> Result<Self, GeometryError> {
        let mut h = Self::from_ground_points(points)?;
        h.camera = h.recover_camera(image_size);
        Ok(h)
    }

    /// The homography of a camera at `pose` for frames `width × height` pixels (principal point
    /// at the centre, square pixels, no lens distortion). The camera is above the ground's
    /// origin.
    pub fn from_camera(
        pose: &CameraPose,
        width: usize,
        height: usize,
    ) -> Result<Self, GeometryError> {
        pose.validate()?;
        if width < 2 || height < 2 {
            return Err(GeometryError::Grid(format!(
                "frames of {width}×{height} pixels are too small"
            )));
        }
        let f = pose.focal_for(width);
        let (cx, cy) = (0.5 * width as f64, 0.5 * height as f64);
        let t = pose.tilt_deg.to_radians();
        let right = Vector3::new(1.0, 0.0, 0.0);
        let down = Vector3::new(0.0, -t.cos(), -t.sin());
        let fwd = Vector3::new(0.0, t.sin(), -t.cos());
        let last = fwd * f - right * cx - down * cy;
        // Ray direction (world) = m · (u, v, 1).
        let m = Matrix3::from_columns(&[right, down, last]);
        let hgt = pose.height;
        let plane = Matrix3::new(hgt, 0.0, 0.0, 0.0, hgt, 0.0, 0.0, 0.0, -1.0) * m;
        let a = pose.heading_deg.to_radians();
        let rot = Matrix3::new(a.cos(), a.sin(), 0.0, -a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0);
        let mut h = Self::from_matrix(rot * plane)?;
        h.camera = Some([0.0, 0.0, hgt]);
        Ok(h)
    }

    fn from_matrix(to_ground: Matrix3<f64>) -> Result<Self, GeometryError> {
        let to_image = to_ground.try_inverse().ok_or_else(|| {
            GeometryError::Degenerate("give a singular map (no plane view)".into())
        })?;
        if !to_image.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::Degenerate("give a non-finite map".into()));
        }
        Ok(Self {
            to_ground,
            to_image,
            camera: None,
        })
    }

    /// The ground position an image position shows, or `None` beyond the horizon.
    pub fn ground(&self, pixel: [f64; 2]) -> Option<[f64; 2]> {
        apply_h(&self.to_ground, pixel)
    }

    /// The image position of a ground position, or `None` when it is behind the camera.
    pub fn image(&self, ground: [f64; 2]) -> Option<[f64; 2]> {
        // `to_ground` has w > 0 where the image sees water, so a ground point in front of the
        // camera maps back with a positive third coordinate.
        let r = self.to_image * Vector3::new(ground[0], ground[1], 1.0);
        (r.z > 1e-15 && r.x.is_finite() && r.y.is_finite()).then(|| [r.x / r.z, r.y / r.z])
    }

    /// The Jacobian `∂(x, y)/∂(u, v)` at an image position.
    fn jacobian(&self, p: [f64; 2]) -> [[f64; 2]; 2] {
        let m = &self.to_ground;
        let q = m * Vector3::new(p[0], p[1], 1.0);
        let w2 = q.z * q.z;
        let d = |row: usize, col: usize, val: f64| (m[(row, col)] * q.z - val * m[(2, col)]) / w2;
        [[d(0, 0, q.x), d(0, 1, q.x)], [d(1, 0, q.y), d(1, 1, q.y)]]
    }

    fn jacobian_det(&self, p: [f64; 2]) -> f64 {
        let j = self.jacobian(p);
        j[0][0] * j[1][1] - j[0][1] * j[1][0]
    }

    /// The ground footprint of one pixel at an image position: the length (m) on the ground of
    /// a pixel step along the direction it is longest in (the larger singular value of the
    /// Jacobian), or `None` beyond the horizon.
    pub fn footprint(&self, pixel: [f64; 2]) -> Option<f64> {
        self.singular_values(pixel).map(|s| s[0])
    }

    /// The larger and the smaller singular value of the Jacobian (m per pixel).
    fn singular_values(&self, pixel: [f64; 2]) -> Option<[f64; 2]> {
        self.ground(pixel)?;
        let j = self.jacobian(pixel);
        let (a, b, c, d) = (j[0][0], j[0][1], j[1][0], j[1][1]);
        let s1 = a * a + c * c;
        let s2 = b * b + d * d;
        let s12 = a * b + c * d;
        let tr = s1 + s2;
        let det = s1 * s2 - s12 * s12;
        let big = 0.5 * tr + (0.25 * tr * tr - det).max(0.0).sqrt();
        let area = (a * d - b * c).abs();
        Some([big.sqrt(), area / big.sqrt().max(1e-300)])
    }

    /// The camera centre from the homography, for frames of `image_size` pixels, assuming the
    /// principal point at the centre and square pixels; `None` when it is not observable (a
    /// view nearly straight down, with the ground axes along the image's) or inconsistent.
    pub fn recover_camera(&self, image_size: (usize, usize)) -> Option<[f64; 3]> {
        let (cx, cy) = (0.5 * image_size.0 as f64, 0.5 * image_size.1 as f64);
        let shift = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
        let g = shift * self.to_image;
        let (g1, g2, g3) = (g.column(0), g.column(1), g.column(2));
        let ortho = -(g1.x * g2.x + g1.y * g2.y) / (g1.z * g2.z);
        let equal =
            (g1.x * g1.x + g1.y * g1.y - g2.x * g2.x - g2.y * g2.y) / (g2.z * g2.z - g1.z * g1.z);
        let scale = (g1.x.hypot(g1.y)).max(g2.x.hypot(g2.y));
        let cz = g1.z.abs().max(g2.z.abs());
        // A view nearly straight down leaves both conditions without a focal length.
        if cz * 1e3 < scale / image_size.0.max(image_size.1) as f64 {
            return None;
        }
        let f2 = if ortho.is_finite() && ortho > 0.0 && (g1.z * g2.z).abs() > 1e-3 * cz * cz {
            ortho
        } else if equal.is_finite() && equal > 0.0 {
            equal
        } else {
            return None;
        };
        let f = f2.sqrt();
        let kinv = Matrix3::new(1.0 / f, 0.0, 0.0, 0.0, 1.0 / f, 0.0, 0.0, 0.0, 1.0);
        let (r1, r2, t) = (kinv * g1, kinv * g2, kinv * g3);
        let lambda = 1.0 / (0.5 * (r1.norm() + r2.norm()));
        let (r1, r2, t) = (r1 * lambda, r2 * lambda, t * lambda);
        let r3 = r1.cross(&r2);
        let rot = Matrix3::from_columns(&[r1, r2, r3]);
        let mut c = -(rot.transpose() * t);
        if c.z < 0.0 {
            // The other sign of λ: r1, r2, t flip, r3 does not.
            c = Vector3::new(c.x, c.y, -c.z);
        }
        (c.iter().all(|v| v.is_finite()) && c.z > 0.0).then_some([c.x, c.y, c.z])
    }
}

/// An axis-aligned rectangle on the water plane (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundRect {
    /// Smallest x.
    pub x0: f64,
    /// Smallest y.
    pub y0: f64,
    /// Largest x.
    pub x1: f64,
    /// Largest y.
    pub y1: f64,
}

impl GroundRect {
    /// Width (m).
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    /// Height (extent in y, m).
    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }
}

impl std::str::FromStr for GroundRect {
    type Err = GeometryError;

    /// `x0,y0,x1,y1` in metres.
    fn from_str(s: &str) -> Result<Self, GeometryError> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| GeometryError::Parse {
                line: 1,
                message: format!("{s:?} is not x0,y0,x1,y1 in metres"),
            })?;
        if v.len() != 4 {
            return Err(GeometryError::Parse {
                line: 1,
                message: format!("{s:?}: expected 4 numbers x0,y0,x1,y1"),
            });
        }
        Ok(Self {
            x0: v[0],
            y0: v[1],
            x1: v[2],
            y1: v[3],
        })
    }
}

/// How [`Rectification::new`] lays out the metric grid.
#[derive(Debug, Clone, PartialEq)]
pub struct RectifyParams {
    /// The ground rectangle to reconstruct; `None` (default): the largest rectangle the camera
    /// sees whose pixels' footprints are within `max_coarsening` of the finest one.
    pub domain: Option<GroundRect>,
    /// Coarsest pixel footprint allowed relative to the finest (automatic domain) and to the
    /// grid cell (the validity mask). Default 2.
    pub max_coarsening: f64,
    /// Grid cell (m); `None` (default): the mean footprint of the pixels over the domain times
    /// `coarsening`, so the grid has about as many cells as the domain has pixels (over
    /// `coarsening²`).
    pub cell: Option<f64>,
    /// Factor on the automatic cell (a downscale of the rectified grid, e.g. 2 for 4K frames).
    /// Default 1.
    pub coarsening: usize,
    /// Most cells the grid may have (a memory guard: the resampling keeps up to 16 image
    /// positions of 8 bytes per cell). Default 8 million.
    pub max_cells: usize,
}

impl Default for RectifyParams {
    fn default() -> Self {
        Self {
            domain: None,
            max_coarsening: 2.0,
            cell: None,
            coarsening: 1,
            max_cells: 8 << 20,
        }
    }
}

/// The metric top-view grid of an oblique camera, and the resampling onto it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rectification {
    /// The camera geometry.
    pub homography: Homography,
    /// Size `(width, height)` of the input frames (pixels).
    pub image_size: (usize, usize),
    /// The ground rectangle the grid covers.
    pub domain: GroundRect,
    /// Grid columns.
    pub cols: usize,
    /// Grid rows (row 0 at `domain.y1`).
    pub rows: usize,
    /// Grid cell (m).
    pub cell: f64,
    /// Per grid cell (row-major): the camera sees it at a footprint the grid honours.
    pub valid: Vec<bool>,
    /// Finest pixel footprint over the valid cells (m).
    pub finest_footprint: f64,
    /// Coarsest pixel footprint over the valid cells (m).
    pub coarsest_footprint: f64,
    /// Mean pixel footprint over the valid cells (m).
    pub mean_footprint: f64,
    /// Image positions sampled per cell, `starts[k]..starts[k + 1]` into `samples`.
    starts: Vec<u32>,
    samples: Vec<[f32; 2]>,
}

/// Largest axis-aligned rectangle of `true` cells in a row-major `cols × rows` grid, as
/// `(col0, row0, col1, row1)` inclusive (the histogram-stack method).
fn largest_rectangle(
    ok: &[bool],
    cols: usize,
    rows: usize,
) -> Option<(usize, usize, usize, usize)> {
    let mut heights = vec![0usize; cols];
    let mut best: Option<(usize, (usize, usize, usize, usize))> = None;
    for r in 0..rows {
        for c in 0..cols {
            heights[c] = if ok[r * cols + c] { heights[c] + 1 } else { 0 };
        }
        let mut stack: Vec<usize> = Vec::new();
        for c in 0..=cols {
            let h = if c < cols { heights[c] } else { 0 };
            while let Some(&top) = stack.last() {
                if heights[top] <= h {
                    break;
                }
                stack.pop();
                let left = stack.last().map_or(0, |&s| s + 1);
                let area = heights[top] * (c - left);
                if best.is_none_or(|(a, _)| area > a) {
                    best = Some((area, (left, r + 1 - heights[top], c - 1, r)));
                }
            }
            stack.push(c);
        }
    }
    best.filter(|(a, _)| *a > 0).map(|(_, rect)| rect)
}

impl Rectification {
    /// The grid of `params` for frames of `image_size` pixels seen through `homography`.
    ///
    /// Errors: a given domain that the camera does not see at all or that crosses the
    /// horizon, a grid smaller than 8×8 or larger than `params.max_cells`, bad parameters.
    pub fn new(
        homography: &Homography,
        image_size: (usize, usize),
        params: &RectifyParams,
    ) -> Result<Self, GeometryError> {
        let (iw, ih) = image_size;
        if iw < 2 || ih < 2 {
            return Err(GeometryError::Grid(format!(
                "frames of {iw}×{ih} pixels are too small"
            )));
        }
        if !(params.max_coarsening.is_finite() && (1.0..=100.0).contains(&params.max_coarsening)) {
            return Err(GeometryError::OutOfRange {
                what: "max coarsening".into(),
                value: params.max_coarsening,
                range: "[1, 100]",
            });
        }
        let inside =
            |p: [f64; 2]| p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= iw as f64 && p[1] <= ih as f64;
        // The finest footprint the image has, over a raster of its visible pixels.
        let step = (iw.max(ih) / 64).max(1);
        let mut finest = f64::INFINITY;
        let mut seen: Vec<[f64; 2]> = Vec::new();
        for r in (0..ih).step_by(step).chain([ih - 1]) {
            for c in (0..iw).step_by(step).chain([iw - 1]) {
                let p = [c as f64 + 0.5, r as f64 + 0.5];
                if let (Some(g), Some(f)) = (homography.ground(p), homography.footprint(p)) {
                    finest = finest.min(f);
                    seen.push(g);
                }
            }
        }
        if seen.is_empty() || !finest.is_finite() || finest <= 0.0 {
            return Err(GeometryError::Horizon(
                "the camera sees no water: every pixel looks above the horizon".into(),
            ));
        }
        let fine_ok = |g: [f64; 2], limit: f64| -> bool {
            homography
                .image(g)
                .filter(|&p| inside(p))
                .and_then(|p| homography.footprint(p))
                .is_some_and(|f| f <= limit)
        };
        let domain = match params.domain {
            Some(d) => {
                let ok = [d.x0, d.y0, d.x1, d.y1].iter().all(|v| v.is_finite())
                    && d.x1 > d.x0
                    && d.y1 > d.y0;
                if !ok {
                    return Err(GeometryError::Grid(format!(
                        "domain {d:?} is not a rectangle x0 < x1, y0 < y1"
                    )));
                }
                for (x, y) in [(d.x0, d.y0), (d.x1, d.y0), (d.x0, d.y1), (d.x1, d.y1)] {
                    if homography.image([x, y]).is_none() {
                        return Err(GeometryError::Horizon(format!(
                            "the domain's corner ({x}, {y}) m is beyond the camera's horizon: \
                             choose a smaller domain"
                        )));
                    }
                }
                d
            }
            None => {
                // Raster the seen ground and keep the largest rectangle seen finely enough.
                let limit = finest * params.max_coarsening;
                let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
                for g in &seen {
                    x0 = x0.min(g[0]);
                    y0 = y0.min(g[1]);
                    x1 = x1.max(g[0]);
                    y1 = y1.max(g[1]);
                }
                // Far ground beyond the limit is dropped by the raster; cap its extent so the
                // first raster is not all sky-facing far field, then raster again over the
                // part found fine enough, for a tight rectangle.
                let reach = finest * 64.0 * iw.max(ih) as f64;
                let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
                let mut bounds = GroundRect {
                    x0: x0.max(cx - reach),
                    x1: x1.min(cx + reach),
                    y0: y0.max(cy - reach),
                    y1: y1.min(cy + reach),
                };
                const N: usize = 256;
                let mut found = None;
                for pass in 0..2 {
                    let b = bounds;
                    let (sx, sy) = (b.width() / N as f64, b.height() / N as f64);
                    let ok: Vec<bool> = (0..N * N)
                        .into_par_iter()
                        .map(|k| {
                            let (c, r) = (k % N, k / N);
                            // All four corners of the raster cell must be fine.
                            [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].iter().all(
                                |&(a, b2)| {
                                    let g =
                                        [b.x0 + (c as f64 + a) * sx, b.y1 - (r as f64 + b2) * sy];
                                    fine_ok(g, limit)
                                },
                            )
                        })
                        .collect();
                    if pass == 0 {
                        // The bounding box of the fine cells, one raster cell wider.
                        let (mut c0, mut r0, mut c1, mut r1) = (N, N, 0, 0);
                        for (k, _) in ok.iter().enumerate().filter(|(_, v)| **v) {
                            c0 = c0.min(k % N);
                            c1 = c1.max(k % N);
                            r0 = r0.min(k / N);
                            r1 = r1.max(k / N);
                        }
                        if c0 <= c1 {
                            bounds = GroundRect {
                                x0: b.x0 + c0.saturating_sub(1) as f64 * sx,
                                x1: b.x0 + (c1 + 2).min(N) as f64 * sx,
                                y1: b.y1 - r0.saturating_sub(1) as f64 * sy,
                                y0: b.y1 - (r1 + 2).min(N) as f64 * sy,
                            };
                            continue;
                        }
                    }
                    found = largest_rectangle(&ok, N, N).map(|(c0, r0, c1, r1)| GroundRect {
                        x0: b.x0 + c0 as f64 * sx,
                        x1: b.x0 + (c1 + 1) as f64 * sx,
                        y1: b.y1 - r0 as f64 * sy,
                        y0: b.y1 - (r1 + 1) as f64 * sy,
                    });
                    break;
                }
                found.ok_or_else(|| {
                    GeometryError::Grid(
                        "the camera sees no rectangle of water at an even enough resolution".into(),
                    )
                })?
            }
        };
        // Footprints over the domain (a 64×64 raster), for the cell size and the report.
        let mut fsum = 0.0;
        let mut fcount = 0usize;
        for r in 0..64 {
            for c in 0..64 {
                let g = [
                    domain.x0 + (c as f64 + 0.5) / 64.0 * domain.width(),
                    domain.y0 + (r as f64 + 0.5) / 64.0 * domain.height(),
                ];
                if let Some(p) = homography.image(g).filter(|&p| inside(p)) {
                    // The side of the pixel's ground area: as many cells as pixels.
                    if let Some([big, small]) = homography.singular_values(p) {
                        fsum += (big * small).sqrt();
                        fcount += 1;
                    }
                }
            }
        }
        if fcount == 0 {
            return Err(GeometryError::Horizon(format!(
                "the camera does not see the domain {domain:?}"
            )));
        }
        let cell = match params.cell {
            Some(c) if c.is_finite() && c > 0.0 => c,
            Some(c) => {
                return Err(GeometryError::OutOfRange {
                    what: "grid cell (m)".into(),
                    value: c,
                    range: "positive",
                });
            }
            None if (1..=16).contains(&params.coarsening) => {
                fsum / fcount as f64 * params.coarsening as f64
            }
            None => {
                return Err(GeometryError::OutOfRange {
                    what: "grid coarsening".into(),
                    value: params.coarsening as f64,
                    range: "1..=16",
                });
            }
        };
        let cols = (domain.width() / cell).round() as usize;
        let rows = (domain.height() / cell).round() as usize;
        if cols < 8 || rows < 8 {
            return Err(GeometryError::Grid(format!(
                "{cols}×{rows} cells of {cell:.4} m: at least 8×8 needed (a larger domain or a \
                 smaller cell)"
            )));
        }
        if cols.saturating_mul(rows) > params.max_cells {
            return Err(GeometryError::Grid(format!(
                "{cols}×{rows} cells of {cell:.4} m exceed {} cells (a smaller domain or a \
                 coarser cell)",
                params.max_cells
            )));
        }
        // The cell is the domain width over the columns; the rows follow it.
        let cell = domain.width() / cols as f64;
        let domain = GroundRect {
            y0: domain.y1 - rows as f64 * cell,
            ..domain
        };
        let limit = params.max_coarsening * cell;
        let per_cell: Vec<(bool, f64, Vec<[f32; 2]>)> = (0..cols * rows)
            .into_par_iter()
            .map(|k| {
                let (c, r) = (k % cols, k / cols);
                let g = [
                    domain.x0 + (c as f64 + 0.5) * cell,
                    domain.y1 - (r as f64 + 0.5) * cell,
                ];
                let Some(p) = homography.image(g).filter(|&p| inside(p)) else {
                    return (false, 0.0, Vec::new());
                };
                let Some([f, finest_axis]) = homography.singular_values(p) else {
                    return (false, 0.0, Vec::new());
                };
                // Enough samples per cell that none is further apart than a pixel along the
                // pixel's finer axis (area averaging where the grid is coarser than the
                // pixels), at most 4×4.
                let n = ((cell / finest_axis.max(1e-12)).ceil() as usize).clamp(1, 4);
                let mut s = Vec::with_capacity(n * n);
                for a in 0..n {
                    for b in 0..n {
                        let gs = [
                            g[0] + ((b as f64 + 0.5) / n as f64 - 0.5) * cell,
                            g[1] - ((a as f64 + 0.5) / n as f64 - 0.5) * cell,
                        ];
                        if let Some(q) = homography.image(gs).filter(|&q| inside(q)) {
                            s.push([q[0] as f32, q[1] as f32]);
                        }
                    }
                }
                if s.is_empty() {
                    s.push([p[0] as f32, p[1] as f32]);
                }
                (f <= limit, f, s)
            })
            .collect();
        let mut valid = Vec::with_capacity(cols * rows);
        let mut starts = Vec::with_capacity(cols * rows + 1);
        let mut samples = Vec::new();
        let (mut lo, mut hi, mut sum, mut n) = (f64::INFINITY, 0.0f64, 0.0, 0usize);
        for (ok, f, s) in per_cell {
            starts.push(samples.len() as u32);
            valid.push(ok);
            if ok {
                lo = lo.min(f);
                hi = hi.max(f);
                sum += f;
                n += 1;
                samples.extend(s);
            }
        }
        starts.push(samples.len() as u32);
        if n == 0 {
            return Err(GeometryError::Horizon(format!(
                "the camera sees none of the domain {domain:?} at a footprint within {} of the \
                 {cell:.4} m cell",
                params.max_coarsening
            )));
        }
        Ok(Self {
            homography: *homography,
            image_size,
            domain,
            cols,
            rows,
            cell,
            valid,
            finest_footprint: lo,
            coarsest_footprint: hi,
            mean_footprint: sum / n as f64,
            starts,
            samples,
        })
    }

    /// The share of grid cells the camera sees (valid).
    pub fn valid_fraction(&self) -> f64 {
        self.valid.iter().filter(|&&v| v).count() as f64 / self.valid.len() as f64
    }

    /// Resample one linear frame of `image_size` onto the grid (bilinear, area-averaged where
    /// the grid is coarser than the pixels). Invalid cells get the mean of the valid ones, a
    /// constant that carries no shading and no motion.
    pub fn apply(&self, frame: &Frame) -> Result<Frame, GeometryError> {
        let (iw, ih) = self.image_size;
        if frame.width != iw || frame.height != ih || frame.data.len() != iw * ih {
            return Err(GeometryError::FrameSize {
                width: frame.width,
                height: frame.height,
                cols: iw,
                rows: ih,
            });
        }
        let d = &frame.data;
        let sample = |u: f32, v: f32| -> f32 {
            let x = (u - 0.5).clamp(0.0, (iw - 1) as f32);
            let y = (v - 0.5).clamp(0.0, (ih - 1) as f32);
            let (c0, r0) = (x.floor() as usize, y.floor() as usize);
            let (c1, r1) = ((c0 + 1).min(iw - 1), (r0 + 1).min(ih - 1));
            let (fx, fy) = (x - c0 as f32, y - r0 as f32);
            let top = d[r0 * iw + c0] * (1.0 - fx) + d[r0 * iw + c1] * fx;
            let bot = d[r1 * iw + c0] * (1.0 - fx) + d[r1 * iw + c1] * fx;
            top * (1.0 - fy) + bot * fy
        };
        let mut data: Vec<f32> = (0..self.cols * self.rows)
            .into_par_iter()
            .map(|k| {
                let s = &self.samples[self.starts[k] as usize..self.starts[k + 1] as usize];
                if s.is_empty() {
                    return f32::NAN;
                }
                s.iter().map(|q| sample(q[0], q[1])).sum::<f32>() / s.len() as f32
            })
            .collect();
        let (sum, n) = data
            .iter()
            .zip(&self.valid)
            .filter(|(_, v)| **v)
            .fold((0.0f64, 0usize), |a, (x, _)| (a.0 + f64::from(*x), a.1 + 1));
        let fill = (sum / n.max(1) as f64) as f32;
        for (x, v) in data.iter_mut().zip(&self.valid) {
            if !*v {
                *x = fill;
            }
        }
        Ok(Frame {
            width: self.cols,
            height: self.rows,
            data,
        })
    }

    /// Ground position of the centre of grid cell `(col, row)`.
    pub fn cell_centre(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.domain.x0 + (col as f64 + 0.5) * self.cell,
            self.domain.y1 - (row as f64 + 0.5) * self.cell,
        ]
    }

    /// The outline of the domain in the input image (its four corners, pixels), for drawing.
    pub fn outline_in_image(&self) -> Option<[[f64; 2]; 4]> {
        let d = self.domain;
        Some([
            self.homography.image([d.x0, d.y1])?,
            self.homography.image([d.x1, d.y1])?,
            self.homography.image([d.x1, d.y0])?,
            self.homography.image([d.x0, d.y0])?,
        ])
    }

    /// Move heights measured on the grid to where the camera's rays met the surface: a surface
    /// point `η` above the water plane, seen along the ray to the camera at `C`, is imaged at
    /// the plane point `p` with `p + η (C_xy − p) / C_z` its true position. Each cell `q` takes
    /// the height of the `p` solving `p + η(p) (C_xy − p)/C_z = q` (fixed point, bilinear).
    /// `heights` covers the domain from its top-left corner on the grid or a coarser one (the
    /// grid downscaled: its cell is `domain width / heights.cols`). Returns `None` when the
    /// camera position is unknown ([`Homography::camera`]) or the grid is smaller than 2×2.
    pub fn undo_parallax(&self, heights: &HeightField, level: f32) -> Option<HeightField> {
        let sources = self.parallax_sources(heights, level)?;
        Some(HeightField {
            data: resample_at(&heights.data, heights.cols, heights.rows, &sources),
            ..heights.clone()
        })
    }

    /// [`Rectification::undo_parallax`] of a frame on the same grid as `heights` (the heights
    /// say where each cell's ray met the surface): the shading moved to where it was
    /// reflected, so that a second shape-from-shading pass sees the surface where it is.
    pub fn undo_parallax_frame(
        &self,
        frame: &Frame,
        heights: &HeightField,
        level: f32,
    ) -> Option<Frame> {
        if frame.width != heights.cols || frame.height != heights.rows {
            return None;
        }
        let sources = self.parallax_sources(heights, level)?;
        Some(Frame {
            data: resample_at(&frame.data, frame.width, frame.height, &sources),
            ..frame.clone()
        })
    }

    /// Shape from shading of a rectified frame with the camera's parallax undone: solve, move
    /// the frame's shading to where that surface reflected it
    /// ([`Rectification::undo_parallax_frame`]), solve again. Returns the second solution and
    /// the moved frame (what optical flow should read). Without a known camera position, one
    /// solve and the frame unchanged. `level` is the water plane's height (the solver's depth).
    ///
    /// Measured (`cargo run -p sfs --release --example oblique_eval`, camera-like frames 45°
    /// from vertical): SfS error 0.407σ with one solve, 0.424σ with the heights moved instead
    /// of the frame, 0.358σ with this, against 0.306σ for the top view of the same waves.
    pub fn solve_with_parallax(
        &self,
        solver: &crate::SfsSolver,
        frame: &Frame,
        level: f32,
    ) -> Result<(crate::SfsSolution, Frame), crate::SfsError> {
        let first = solver.solve_detailed(frame)?;
        match self.undo_parallax_frame(frame, &first.height, level) {
            Some(moved) => Ok((solver.solve_detailed(&moved)?, moved)),
            None => Ok((first, frame.clone())),
        }
    }

    /// For each cell `q` of `heights`' grid, the fractional grid position `(col, row)` of the
    /// point `p` whose ray meets the surface above `q`.
    fn parallax_sources(&self, heights: &HeightField, level: f32) -> Option<Vec<[f64; 2]>> {
        let cam = self.homography.camera?;
        let (cols, rows) = (heights.cols, heights.rows);
        if cols < 2 || rows < 2 || heights.data.len() != cols * rows {
            return None;
        }
        let cell = self.domain.width() / cols as f64;
        let to_grid = |g: [f64; 2]| {
            [
                (g[0] - self.domain.x0) / cell - 0.5,
                (self.domain.y1 - g[1]) / cell - 0.5,
            ]
        };
        Some(
            (0..cols * rows)
                .into_par_iter()
                .map(|k| {
                    let q = [
                        self.domain.x0 + ((k % cols) as f64 + 0.5) * cell,
                        self.domain.y1 - ((k / cols) as f64 + 0.5) * cell,
                    ];
                    let mut p = q;
                    for _ in 0..5 {
                        let z = bilinear(&heights.data, cols, rows, to_grid(p));
                        let eta = f64::from(z - level);
                        p = [
                            q[0] - eta * (cam[0] - p[0]) / cam[2],
                            q[1] - eta * (cam[1] - p[1]) / cam[2],
                        ];
                    }
                    to_grid(p)
                })
                .collect(),
        )
    }
}

/// Bilinear sample of a row-major `cols × rows` grid at fractional `(col, row)`, clamped.
fn bilinear(data: &[f32], cols: usize, rows: usize, at: [f64; 2]) -> f32 {
    let fc = at[0].clamp(0.0, (cols - 1) as f64);
    let fr = at[1].clamp(0.0, (rows - 1) as f64);
    let (c0, r0) = (fc.floor() as usize, fr.floor() as usize);
    let (c1, r1) = ((c0 + 1).min(cols - 1), (r0 + 1).min(rows - 1));
    let (ax, ay) = ((fc - c0 as f64) as f32, (fr - r0 as f64) as f32);
    let top = data[r0 * cols + c0] * (1.0 - ax) + data[r0 * cols + c1] * ax;
    let bot = data[r1 * cols + c0] * (1.0 - ax) + data[r1 * cols + c1] * ax;
    top * (1.0 - ay) + bot * ay
}

fn resample_at(data: &[f32], cols: usize, rows: usize, at: &[[f64; 2]]) -> Vec<f32> {
    at.par_iter()
        .map(|&p| bilinear(data, cols, rows, p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(tilt: f64, heading: f64) -> CameraPose {
        CameraPose {
            height: 2.0,
            tilt_deg: tilt,
            heading_deg: heading,
            fov_deg: Some(50.0),
            focal_px: None,
        }
    }

    #[test]
    fn a_view_straight_down_is_a_scaled_flip() {
        let h = Homography::from_camera(&pose(0.0, 0.0), 200, 100).unwrap();
        let c = h.ground([100.0, 50.0]).unwrap();
        assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12);
        let right = h.ground([200.0, 50.0]).unwrap();
        let top = h.ground([100.0, 0.0]).unwrap();
        // Half the width at 25° off axis, 2 m below.
        assert!((right[0] - 2.0 * 25f64.to_radians().tan()).abs() < 1e-9);
        assert!(
            top[1] > 0.0 && top[0].abs() < 1e-12,
            "image up is ground +y"
        );
        let fp = h.footprint([100.0, 50.0]).unwrap();
        assert!((fp - 2.0 / h_focal(200)).abs() < 1e-9);
    }

    fn h_focal(width: usize) -> f64 {
        pose(0.0, 0.0).focal_for(width)
    }

    #[test]
    fn heading_turns_the_ground_axes() {
        let h = Homography::from_camera(&pose(40.0, 90.0), 200, 100).unwrap();
        let centre = h.ground([100.0, 50.0]).unwrap();
        assert!(
            centre[0] > 1.0 && centre[1].abs() < 1e-9,
            "looks east: {centre:?}"
        );
    }

    #[test]
    fn points_from_a_pose_give_back_the_pose_and_its_map() {
        for (tilt, heading) in [(45.0, 0.0), (60.0, 30.0), (30.0, -120.0)] {
            let p = pose(tilt, heading);
            let h = Homography::from_camera(&p, 320, 240).unwrap();
            let pixels = [
                [20.0, 230.0],
                [300.0, 225.0],
                [250.0, 60.0],
                [60.0, 70.0],
                [160.0, 140.0],
            ];
            let pts: Vec<GroundPoint> = pixels
                .iter()
                .map(|&px| GroundPoint {
                    pixel: px,
                    ground: h.ground(px).unwrap(),
                })
                .collect();
            let g = Homography::from_ground_points_in(&pts, (320, 240)).unwrap();
            for px in [[0.0, 240.0], [320.0, 120.0], [160.0, 30.0]] {
                let (a, b) = (h.ground(px).unwrap(), g.ground(px).unwrap());
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-6, "{a:?} {b:?}");
            }
            let cam = g.camera.expect("camera recovered");
            assert!(cam[0].abs() < 1e-5 && cam[1].abs() < 1e-5, "{cam:?}");
            assert!((cam[2] - 2.0).abs() < 1e-5, "{cam:?}");
        }
    }

    #[test]
    fn degenerate_and_mirrored_points_are_refused() {
        let pt = |u, v, x, y| GroundPoint {
            pixel: [u, v],
            ground: [x, y],
        };
        let three = [
            pt(0.0, 0.0, 0.0, 1.0),
            pt(10.0, 0.0, 1.0, 1.0),
            pt(0.0, 10.0, 0.0, 0.0),
        ];
        assert!(matches!(
            Homography::from_ground_points(&three),
            Err(GeometryError::TooFewPoints { given: 3 })
        ));
        let line = [
            pt(0.0, 0.0, 0.0, 1.0),
            pt(10.0, 0.0, 1.0, 1.0),
            pt(20.0, 0.0, 2.0, 1.0),
            pt(0.0, 10.0, 0.0, 0.0),
        ];
        let e = Homography::from_ground_points(&line)
            .unwrap_err()
            .to_string();
        assert!(e.contains("1, 2, 3") && e.contains("one line"), "{e}");
        let square = [
            pt(0.0, 0.0, 0.0, 1.0),
            pt(10.0, 0.0, 1.0, 1.0),
            pt(10.0, 10.0, 1.0, 0.0),
            pt(0.0, 10.0, 0.0, 0.0),
        ];
        assert!(Homography::from_ground_points(&square).is_ok());
        let mirrored: Vec<GroundPoint> = square
            .iter()
            .map(|p| pt(p.pixel[0], p.pixel[1], p.ground[0], 1.0 - p.ground[1]))
            .collect();
        assert!(matches!(
            Homography::from_ground_points(&mirrored),
            Err(GeometryError::Mirrored)
        ));
        let mut nan = square;
        nan[2].ground[0] = f64::NAN;
        assert!(Homography::from_ground_points(&nan).is_err());
    }

    #[test]
    fn bad_poses_are_refused_with_the_value() {
        for (text, needle) in [
            ("height=2,tilt=90,fov=50", "tilt"),
            ("height=-1,tilt=40,fov=50", "height"),
            ("height=2,tilt=40", "fov"),
            ("height=2,tilt=40,fov=50,focal=300", "exactly one"),
            ("height=2,tilt=40,zoom=3", "unknown key"),
        ] {
            let e = text
                .parse::<CameraPose>()
                .and_then(|p| p.validate())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
        // A view whose horizon is inside the frame still rectifies the water below it…
        let steep = pose(75.0, 0.0);
        let h = Homography::from_camera(&steep, 320, 240).unwrap();
        assert!(h.ground([160.0, 0.0]).is_none(), "top row looks at the sky");
        let r = Rectification::new(&h, (320, 240), &RectifyParams::default()).unwrap();
        assert!(r.coarsest_footprint <= 2.0 * r.finest_footprint * 1.01);
        // …but a domain reaching behind the camera is refused.
        let far = RectifyParams {
            domain: Some(GroundRect {
                x0: -1.0,
                y0: -5.0,
                x1: 1.0,
                y1: 10.0,
            }),
            ..RectifyParams::default()
        };
        let e = Rectification::new(&h, (320, 240), &far)
            .unwrap_err()
            .to_string();
        assert!(e.contains("horizon"), "{e}");
    }

    #[test]
    fn csv_points_parse_with_header_and_comments() {
        let text = "u,v,x,y\n# corners of the pool\n10, 200, 0, 0\n300,210,4,0\n250;40;4;6\n\n60\t35\t0\t6\n";
        let pts = parse_ground_points(text).unwrap();
        assert_eq!(pts.len(), 4);
        assert_eq!(pts[2].pixel, [250.0, 40.0]);
        let e = parse_ground_points("1,2,3\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("3 fields"), "{e}");
        let e = parse_ground_points("1,2,3,4\n1,2,x,4\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2"), "{e}");
    }

    #[test]
    fn rectifying_a_rendered_ground_pattern_recovers_it() {
        // A ground pattern I(x, y) imaged by a tilted camera, then rectified: the grid's values
        // are the pattern at the cell centres.
        let p = pose(45.0, 20.0);
        let (w, hgt) = (320, 240);
        let h = Homography::from_camera(&p, w, hgt).unwrap();
        let pattern = |g: [f64; 2]| 0.5 + 0.2 * (3.0 * g[0]).sin() * (2.0 * g[1]).cos();
        let data = (0..w * hgt)
            .map(|k| {
                let px = [(k % w) as f64 + 0.5, (k / w) as f64 + 0.5];
                h.ground(px).map_or(0.0, pattern) as f32
            })
            .collect();
        let frame = Frame {
            width: w,
            height: hgt,
            data,
        };
        let r = Rectification::new(&h, (w, hgt), &RectifyParams::default()).unwrap();
        assert!(r.valid_fraction() > 0.99, "{}", r.valid_fraction());
        assert!(r.cols >= 40 && r.rows >= 20, "{}×{}", r.cols, r.rows);
        let top = r.apply(&frame).unwrap();
        let mut worst = 0.0f64;
        for row in 0..r.rows {
            for col in 0..r.cols {
                let e = (f64::from(top.data[row * r.cols + col])
                    - pattern(r.cell_centre(col, row)))
                .abs();
                worst = worst.max(e);
            }
        }
        assert!(worst < 0.01, "worst {worst}");
        let outline = r.outline_in_image().unwrap();
        assert!(
            outline
                .iter()
                .all(|q| q[0] >= -1e-6 && q[0] <= w as f64 + 1e-6)
        );
    }

    #[test]
    fn parallax_moves_a_crest_back_to_where_it_is() {
        // Heights as seen: the truth shifted towards the far side by η·(C − p)/C_z.
        let p = pose(45.0, 0.0);
        let h = Homography::from_camera(&p, 320, 240).unwrap();
        let r = Rectification::new(&h, (320, 240), &RectifyParams::default()).unwrap();
        let truth = |g: [f64; 2]| 0.05 * (8.0 * g[1]).sin();
        let seen = |q: [f64; 2]| {
            // The surface point imaged at the plane point q lies at s = q + η(s)(C − q)/C_z.
            let mut s = q;
            for _ in 0..30 {
                let e = truth(s);
                s = [q[0] + e * (0.0 - q[0]) / 2.0, q[1] + e * (0.0 - q[1]) / 2.0];
            }
            truth(s) as f32
        };
        let (cols, rows) = (r.cols, r.rows);
        let data = (0..cols * rows)
            .map(|k| seen(r.cell_centre(k % cols, k / cols)))
            .collect();
        let hf = HeightField {
            cols,
            rows,
            dx: r.cell as f32,
            data,
        };
        let fixed = r.undo_parallax(&hf, 0.0).unwrap();
        let err = |f: &HeightField| {
            let mut s = 0.0;
            for k in 0..cols * rows {
                s += (f64::from(f.data[k]) - truth(r.cell_centre(k % cols, k / cols))).powi(2);
            }
            (s / (cols * rows) as f64).sqrt()
        };
        let (before, after) = (err(&hf), err(&fixed));
        assert!(after < 0.3 * before, "before {before} after {after}");
    }

    #[test]
    fn four_clicked_corners_and_the_pose_agree_to_one_percent_of_the_domain() {
        // The validation's oblique scene (xtask validate, scenes::oblique_pose): 45° from
        // vertical, 50° field of view, 240×180 frames, domain about 0.64 m wide.
        let pose = CameraPose {
            height: 0.64 * 1.2 / 1.167,
            tilt_deg: 45.0,
            heading_deg: 0.0,
            fov_deg: Some(50.0),
            focal_px: None,
        };
        let size = (240, 180);
        let from_pose = Homography::from_camera(&pose, size.0, size.1).unwrap();
        let rect = Rectification::new(&from_pose, size, &RectifyParams::default()).unwrap();
        let d = rect.domain;
        // A user marks the domain's corners in the image to the nearest pixel centre.
        let points: Vec<GroundPoint> = [(d.x0, d.y0), (d.x1, d.y0), (d.x1, d.y1), (d.x0, d.y1)]
            .iter()
            .map(|&(x, y)| {
                let px = from_pose.image([x, y]).unwrap();
                let clicked = [px[0].floor() + 0.5, px[1].floor() + 0.5];
                GroundPoint {
                    pixel: clicked,
                    ground: [x, y],
                }
            })
            .collect();
        let from_points = Homography::from_ground_points_in(&points, size).unwrap();
        let mut worst = 0.0f64;
        for r in 0..rect.rows {
            for c in 0..rect.cols {
                let g = rect.cell_centre(c, r);
                let px = from_pose.image(g).unwrap();
                let h = from_points.ground(px).unwrap();
                worst = worst.max((h[0] - g[0]).hypot(h[1] - g[1]));
            }
        }
        let size_m = d.width().max(d.height());
        eprintln!("points vs pose: worst {worst:.5} m over a {size_m:.3} m domain");
        assert!(worst < 0.01 * size_m, "worst {worst} m of {size_m} m");
        let cam = from_points.camera.expect("camera recovered");
        assert!((cam[2] - pose.height).abs() < 0.05 * pose.height, "{cam:?}");
    }
}
