//! The flow of a video one frame at a time, in domain units.

use crate::types::positive;
use crate::{DomainVelocity, FlowError, HornSchunckParams, Image, horn_schunck};

/// The domain velocity into each frame of a video from the frame before it, one frame at a
/// time: Horn–Schunck ([`horn_schunck`]) converted by [`crate::Flow::to_domain_velocity`],
/// with the pyramid that [`HornSchunckParams::for_size`] chooses (fluidrec's choice).
///
/// ```
/// use optflow::{Image, VelocityStream};
/// let (w, h) = (48, 40);
/// let frame = |shift: f32| {
///     let data = (0..w * h)
///         .map(|i| (((i % w) as f32 - shift) * 0.4).sin() + ((i / w) as f32 * 0.3).cos())
///         .collect();
///     Image::new(w, h, data)
/// };
/// // 1 m across 48 pixels at 25 fps: a pixel per frame to the right is 0.52 m/s.
/// let mut stream = VelocityStream::new(w, h, 1.0, 25.0)?;
/// assert!(stream.push(frame(0.0)?)?.is_none());
/// let v = stream.push(frame(1.0)?)?.expect("the second frame has a flow");
/// let centre = (h / 2) * w + w / 2;
/// assert!((v.vx[centre] - 25.0 / 48.0).abs() < 0.05, "{}", v.vx[centre]);
/// # Ok::<(), optflow::FlowError>(())
/// ```
#[derive(Debug, Clone)]
pub struct VelocityStream {
    /// The solver's parameters.
    pub params: HornSchunckParams,
    domain_width: f32,
    fps: f32,
    previous: Option<Image>,
}

impl VelocityStream {
    /// A stream of `width × height` frames spanning `domain_width` (m) at `fps` frames per
    /// second, with [`HornSchunckParams::for_size`].
    ///
    /// # Errors
    /// [`FlowError::InvalidParameter`] unless `domain_width` and `fps` are finite and positive.
    pub fn new(
        width: usize,
        height: usize,
        domain_width: f32,
        fps: f32,
    ) -> Result<Self, FlowError> {
        positive("domain_width", domain_width)?;
        positive("fps", fps)?;
        Ok(Self {
            params: HornSchunckParams::for_size(width, height),
            domain_width,
            fps,
            previous: None,
        })
    }

    /// Add the next frame; returns the velocity from the frame pushed before it (`None` for
    /// the first).
    ///
    /// # Errors
    /// As [`horn_schunck`] (e.g. a frame of another size) and
    /// [`crate::Flow::to_domain_velocity`].
    pub fn push(&mut self, frame: Image) -> Result<Option<DomainVelocity>, FlowError> {
        let velocity = match &self.previous {
            Some(previous) => Some(
                horn_schunck(previous, &frame, &self.params)?
                    .to_domain_velocity(self.domain_width, self.fps)?,
            ),
            None => None,
        };
        self.previous = Some(frame);
        Ok(velocity)
    }
}
