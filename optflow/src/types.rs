//! Plain data: grey-level frames, flow fields and velocities in domain units.

use crate::FlowError;

/// A grey-level frame: `width × height` intensities in row-major order.
///
/// Row 0 is the **top** of the image and column 0 its left edge; the value of the pixel at
/// column `x`, row `y` is `data[y * width + x]`. Intensities may be in any range (0–1, 0–255,
/// raw sensor counts, …): [`horn_schunck`](crate::horn_schunck) maps both frames jointly to
/// `[0, 1]` before solving, so the smoothness weight does not depend on the range.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels (number of columns).
    pub width: usize,
    /// Height in pixels (number of rows).
    pub height: usize,
    /// `width * height` intensities, row-major, row 0 at the top.
    pub data: Vec<f32>,
}

impl Image {
    /// Wraps a row-major buffer, checking that it holds `width * height` values.
    ///
    /// # Errors
    /// [`FlowError::DataLength`] if `data.len() != width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self, FlowError> {
        check_len(width, height, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Wraps 8-bit grey levels (e.g. raw `gray` frames piped from `ffmpeg`), row-major, row 0
    /// at the top.
    ///
    /// # Errors
    /// [`FlowError::DataLength`] if `bytes.len() != width * height`.
    pub fn from_gray8(width: usize, height: usize, bytes: &[u8]) -> Result<Self, FlowError> {
        check_len(width, height, bytes.len())?;
        Ok(Self {
            width,
            height,
            data: bytes.iter().map(|&b| f32::from(b)).collect(),
        })
    }

    /// Builds an image from a function of `(column, row)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// The intensity at column `x`, row `y`, or `None` outside the image.
    pub fn get(&self, x: usize, y: usize) -> Option<f32> {
        (x < self.width && y < self.height)
            .then(|| self.data.get(y * self.width + x).copied())
            .flatten()
    }
}

pub(crate) fn check_len(width: usize, height: usize, len: usize) -> Result<(), FlowError> {
    if width.checked_mul(height) == Some(len) {
        Ok(())
    } else {
        Err(FlowError::DataLength { width, height, len })
    }
}

/// A dense flow field in **pixels per frame**, one vector per pixel of the first frame.
///
/// `u` is the displacement along **+column (to the right)** and `v` along **+row (down the
/// image)**: the pixel at column `x`, row `y` of the first frame is seen at
/// `(x + u, y + v)` in the second, i.e. `first(x, y) ≈ second(x + u, y + v)`.
/// Both buffers are row-major with row 0 at the top, like [`Image::data`].
/// Use [`Flow::to_domain_velocity`] for domain units per second with y pointing up.
#[derive(Debug, Clone, PartialEq)]
pub struct Flow {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Horizontal displacement in pixels per frame, positive to the right.
    pub u: Vec<f32>,
    /// Vertical displacement in pixels per frame, positive **down** the image.
    pub v: Vec<f32>,
}

impl Flow {
    /// A zero flow field.
    pub fn zeros(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            u: vec![0.0; width * height],
            v: vec![0.0; width * height],
        }
    }

    /// Builds a flow field from a function of `(column, row)` returning `(u, v)`.
    pub fn from_fn(
        width: usize,
        height: usize,
        mut f: impl FnMut(usize, usize) -> (f32, f32),
    ) -> Self {
        let mut flow = Self::zeros(width, height);
        for y in 0..height {
            for x in 0..width {
                let (u, v) = f(x, y);
                flow.u[y * width + x] = u;
                flow.v[y * width + x] = v;
            }
        }
        flow
    }

    /// Average endpoint error `mean(|(u, v) − (u_ref, v_ref)|)` in pixels, over the pixels at
    /// least `border` pixels away from every image edge.
    ///
    /// # Errors
    /// [`FlowError::SizeMismatch`] if the fields differ in size, [`FlowError::DataLength`] if a
    /// buffer does not match its size, and [`FlowError::InvalidParameter`] if the border leaves
    /// no pixel.
    pub fn average_endpoint_error(
        &self,
        reference: &Flow,
        border: usize,
    ) -> Result<f32, FlowError> {
        self.check()?;
        reference.check()?;
        if (self.width, self.height) != (reference.width, reference.height) {
            return Err(FlowError::SizeMismatch {
                first_width: self.width,
                first_height: self.height,
                second_width: reference.width,
                second_height: reference.height,
            });
        }
        let (w, h) = (self.width, self.height);
        if border.checked_mul(2).is_none_or(|b| b >= w || b >= h) {
            return Err(FlowError::InvalidParameter {
                name: "border",
                reason: format!("a border of {border} px leaves no pixel of a {w}×{h} field"),
            });
        }
        let mut sum = 0.0f64;
        for y in border..h - border {
            for x in border..w - border {
                let i = y * w + x;
                let du = f64::from(self.u[i] - reference.u[i]);
                let dv = f64::from(self.v[i] - reference.v[i]);
                sum += (du * du + dv * dv).sqrt();
            }
        }
        let n = ((w - 2 * border) * (h - 2 * border)) as f64;
        Ok((sum / n) as f32)
    }

    /// Converts pixels per frame into domain units per second, with domain **y pointing up**.
    ///
    /// The frame spans `domain_width` domain units horizontally, so one pixel is
    /// `dx = domain_width / width` units (pixels are square) and
    /// `vx = u · dx · fps`, `vy = −v · dx · fps`: the sign of the vertical component flips
    /// because image rows grow downwards while domain y grows upwards. The buffers keep the
    /// image's row-major order (row 0 = top of the image = largest domain y).
    ///
    /// # Errors
    /// [`FlowError::InvalidParameter`] unless `domain_width` and `fps` are finite and
    /// positive; [`FlowError::DataLength`] if a buffer does not match the size.
    pub fn to_domain_velocity(
        &self,
        domain_width: f32,
        fps: f32,
    ) -> Result<DomainVelocity, FlowError> {
        self.check()?;
        positive("domain_width", domain_width)?;
        positive("fps", fps)?;
        if self.width == 0 {
            return Err(FlowError::InvalidParameter {
                name: "width",
                reason: "a flow field of width 0 has no pixel size".into(),
            });
        }
        let scale = domain_width / self.width as f32 * fps;
        Ok(DomainVelocity {
            width: self.width,
            height: self.height,
            vx: self.u.iter().map(|&u| u * scale).collect(),
            vy: self.v.iter().map(|&v| -v * scale).collect(),
        })
    }

    /// The largest vector length of the field, ignoring non-finite vectors (0 if empty).
    pub fn max_magnitude(&self) -> f32 {
        self.u
            .iter()
            .zip(&self.v)
            .map(|(u, v)| u.hypot(*v))
            .filter(|m| m.is_finite())
            .fold(0.0, f32::max)
    }

    pub(crate) fn check(&self) -> Result<(), FlowError> {
        check_len(self.width, self.height, self.u.len())?;
        check_len(self.width, self.height, self.v.len())
    }
}

pub(crate) fn positive(name: &'static str, x: f32) -> Result<(), FlowError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(FlowError::InvalidParameter {
            name,
            reason: format!("must be finite and positive, got {x}"),
        })
    }
}

/// A velocity field in domain units per second, x to the right and **y up**.
///
/// Produced by [`Flow::to_domain_velocity`]. The buffers are in the image's row-major order:
/// index `row * width + column`, with row 0 the **top** row of the frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DomainVelocity {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Velocity along domain x (to the right), domain units per second.
    pub vx: Vec<f32>,
    /// Velocity along domain y (**up** the image), domain units per second.
    pub vy: Vec<f32>,
}
