//! The error type of the crate.

/// Everything that can go wrong when computing, converting or writing a flow field.
///
/// Every variant describes bad input; none of the public functions panics on user input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FlowError {
    /// The two frames do not have the same width and height.
    #[error(
        "frame sizes differ: the first frame is {first_width}×{first_height}, \
         the second {second_width}×{second_height}"
    )]
    SizeMismatch {
        /// Width of the first frame in pixels.
        first_width: usize,
        /// Height of the first frame in pixels.
        first_height: usize,
        /// Width of the second frame in pixels.
        second_width: usize,
        /// Height of the second frame in pixels.
        second_height: usize,
    },
    /// A buffer's length is not `width * height`.
    #[error("buffer of {len} values does not match a {width}×{height} image")]
    DataLength {
        /// Declared width in pixels.
        width: usize,
        /// Declared height in pixels.
        height: usize,
        /// Actual number of values.
        len: usize,
    },
    /// The frames are too small for the requested number of pyramid levels.
    #[error(
        "a {width}×{height} frame is too small for {levels} pyramid level(s) at zoom {zoom}: \
         the coarsest level would be {coarsest_width}×{coarsest_height}, \
         but every level needs at least {min_size}×{min_size} pixels"
    )]
    TooSmall {
        /// Frame width in pixels.
        width: usize,
        /// Frame height in pixels.
        height: usize,
        /// Requested number of pyramid levels.
        levels: usize,
        /// Requested zoom factor between levels.
        zoom: f32,
        /// Width the coarsest level would have.
        coarsest_width: usize,
        /// Height the coarsest level would have.
        coarsest_height: usize,
        /// The minimum side length of a level ([`crate::MIN_LEVEL_SIZE`]).
        min_size: usize,
    },
    /// A frame holds a NaN or infinite intensity.
    #[error("frame {frame} has a non-finite intensity at column {x}, row {y}")]
    NonFinite {
        /// 0 for the first frame, 1 for the second.
        frame: usize,
        /// Column of the first offending pixel.
        x: usize,
        /// Row of the first offending pixel (row 0 is the top of the image).
        y: usize,
    },
    /// A parameter is outside its valid range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Name of the parameter (field or argument).
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Encoding or writing a PNG failed.
    #[error("cannot write the flow image: {0}")]
    Image(#[from] image::ImageError),
}
