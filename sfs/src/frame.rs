//! Frames in: luminance images from a folder, a single image or a video file.
//!
//! Folders are read in natural order of file name (`f2.png` before `f10.png`), without hidden
//! files (names starting with `.`, e.g. the `._f1.png` that macOS leaves on other disks); PNG
//! and JPEG files are decoded with the `image` crate, turned upright by their EXIF orientation,
//! after their header's declared size is checked against [`IMAGE_DECODE_LIMIT`].
//! Video files are decoded by the system `ffmpeg` (`ffprobe` for the size, the display
//! rotation and the transfer curve, then raw 8-bit gray frames piped from
//! `ffmpeg -v error -nostdin -i IN -fps_mode passthrough -f rawvideo -pix_fmt gray -`), so
//! nothing is linked. `passthrough` hands on each decoded frame once: ffmpeg's default for raw
//! output would pad a variable-rate video to a constant rate with copies. Such a video is
//! refused before it is decoded, from its packets' timestamps ([`check_video_timing`]).
//!
//! What the input is (folder, image, video; FIFOs and devices refused unopened) and which files
//! of a folder are frames is [`crate::input`]'s.
//!
//! Every frame is decoded to **linear radiance** with the input's transfer curve (sRGB for
//! plain PNG/JPEG, what the PNG chunks or the video's `color_trc` say otherwise; see
//! [`crate::transfer`]); colour images are decoded per channel, then reduced to the luminance
//! `Y = 0.2126 R + 0.7152 G + 0.0722 B`. [`FrameReader::transfer`] tells which curve was used
//! and why. [`save_png`] writes linear frames with a `gAMA` 1.0 chunk, so they load back
//! unchanged.

use std::cmp::Ordering;
use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use crate::input::InputKind;
use crate::transfer::{
    Transfer, TransferChoice, TransferDecision, detect_jpeg, detect_png, transfer_from_color_trc,
};

/// File extensions (lower case) decoded as still images.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

/// File extensions (lower case) handed to `ffmpeg` as videos.
pub const VIDEO_EXTENSIONS: &[&str] = &[
    "mp4", "m4v", "mov", "avi", "mkv", "webm", "mpg", "mpeg", "ogv", "flv", "wmv", "gif", "y4m",
];

/// One luminance frame: `width × height` values in `[0, 1]`, row-major, row 0 = top of the image.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Number of columns (pixels per row).
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// Row-major luminance, `data[row * width + col]`, nominally in `[0, 1]`.
    pub data: Vec<f32>,
}

impl Frame {
    /// A frame filled with one value.
    pub fn filled(width: usize, height: usize, value: f32) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// A frame whose pixel `(col, row)` is `f(col, row)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for row in 0..height {
            for col in 0..width {
                data.push(f(col, row));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// The value at `(col, row)`.
    ///
    /// # Panics
    /// When `(col, row)` is outside the frame.
    pub fn get(&self, col: usize, row: usize) -> f32 {
        assert!(col < self.width && row < self.height, "pixel outside frame");
        self.data[row * self.width + col]
    }

    /// Mean luminance (0 for an empty frame).
    pub fn mean(&self) -> f32 {
        if self.data.is_empty() {
            return 0.0;
        }
        (self.data.iter().map(|&v| f64::from(v)).sum::<f64>() / self.data.len() as f64) as f32
    }

    /// Whether `data.len() == width * height`.
    pub fn is_consistent(&self) -> bool {
        self.data.len() == self.width * self.height
    }

    /// The frame averaged over `factor × factor` pixel blocks: the mean radiance of each block,
    /// i.e. what a camera with `factor` times coarser pixels would record. Columns and rows
    /// beyond the last whole block are left out; a factor of 0 or 1 gives a copy.
    pub fn downscaled(&self, factor: usize) -> Frame {
        let n = factor.max(1);
        if n == 1 || !self.is_consistent() {
            return self.clone();
        }
        let (w, h) = (self.width / n, self.height / n);
        Frame::from_fn(w, h, |col, row| {
            let mut sum = 0.0;
            for r in row * n..(row + 1) * n {
                for &v in &self.data[r * self.width + col * n..r * self.width + (col + 1) * n] {
                    sum += v;
                }
            }
            sum / (n * n) as f32
        })
    }

    /// [`Frame::downscaled`] for a factor from the user: refuses a factor of 0 or above
    /// [`MAX_DOWNSCALE`] ([`FrameError::DownscaleFactor`]), and one that leaves fewer than
    /// [`MIN_FRAME_SIZE`] pixels in either direction ([`FrameError::DownscaledTooSmall`]).
    /// A factor of 1 gives a copy (the frame's own size is the loaders' to check,
    /// [`FrameError::TooSmall`]).
    pub fn try_downscaled(&self, factor: usize) -> Result<Frame, FrameError> {
        if !(1..=MAX_DOWNSCALE).contains(&factor) {
            return Err(FrameError::DownscaleFactor { factor });
        }
        if factor == 1 {
            return Ok(self.clone());
        }
        let small = self.downscaled(factor);
        if small.width < MIN_FRAME_SIZE || small.height < MIN_FRAME_SIZE {
            return Err(FrameError::DownscaledTooSmall {
                factor,
                width: self.width,
                height: self.height,
                small_width: small.width,
                small_height: small.height,
            });
        }
        Ok(small)
    }
}

/// Largest factor of [`Frame::try_downscaled`]. Downscaling is for frames much finer than the
/// fluid carries: a 4K frame (3840 × 2160) at 16 is 240 × 135 pixels, still 5 pixels per
/// particle of a default run (48 particles across), and a 1920 × 1080 frame 120 × 67 pixels,
/// 2.5 per particle; larger factors head for a particle spacing finer than a pixel, which a
/// run refuses.
pub const MAX_DOWNSCALE: usize = 16;

/// Which frames of a sequence to keep: indices `start, start + step, …` below `end`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameSelection {
    /// First frame index kept (0-based). Default 0.
    pub start: usize,
    /// One past the last frame index considered; `None` reads to the end. Default `None`.
    pub end: Option<usize>,
    /// Keep every `step`-th frame from `start`; 0 is treated as 1. Default 1.
    pub step: usize,
}

impl Default for FrameSelection {
    fn default() -> Self {
        Self {
            start: 0,
            end: None,
            step: 1,
        }
    }
}

impl FrameSelection {
    /// Whether frame `index` of the sequence is selected.
    pub fn contains(&self, index: usize) -> bool {
        let step = self.step.max(1);
        index >= self.start
            && self.end.is_none_or(|e| index < e)
            && (index - self.start).is_multiple_of(step)
    }

    /// Whether no frame at or after `index` can be selected.
    pub fn is_past_end(&self, index: usize) -> bool {
        self.end.is_some_and(|e| index >= e)
    }

    /// Check the selection against an input of `frames` frames: the start must be one of
    /// them, the end at most one past the last, and a stride above 1 must keep a second
    /// frame. A stride longer than the input kept one frame and guided it through the
    /// stride's frames of time (a 1-frame input at stride 8000 asked for 20 000 SPH steps).
    pub fn check(&self, frames: usize) -> Result<(), FrameError> {
        let bad = |reason: String| Err(FrameError::Selection { frames, reason });
        let step = self.step.max(1);
        let end = self.end.unwrap_or(frames);
        if self.start >= frames {
            return bad(format!(
                "the selection keeps no frame (no frames from frame {} on)",
                self.start
            ));
        }
        if end > frames {
            return bad(format!("the selection ends at frame {end} (exclusive)"));
        }
        if step > 1 && self.start.saturating_add(step) >= end {
            return bad(format!(
                "a stride of {step} from frame {} keeps only that one frame before frame {end}",
                self.start
            ));
        }
        Ok(())
    }
}

/// Why frames could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The input path does not exist.
    #[error("input path {} does not exist", .0.display())]
    NotFound(PathBuf),
    /// A frame selection (`start`, `end`, `step`) that does not fit the input's frames.
    #[error(
        "{reason}, but the input's frames are numbered 0 to {} ({frames} in all)",
        .frames.saturating_sub(1)
    )]
    Selection {
        /// Frames of the input.
        frames: usize,
        /// What does not fit.
        reason: String,
    },
    /// A folder without any PNG/JPEG image.
    #[error("folder {} holds no PNG or JPEG image (extensions png, jpg, jpeg)", .0.display())]
    EmptyFolder(PathBuf),
    /// A file with an extension that is neither an image nor a video we know.
    #[error(
        "{} is not a supported input: expected a folder, a PNG/JPEG image or a video file",
        .0.display()
    )]
    UnsupportedFile(PathBuf),
    /// A file that could not be read or decoded.
    #[error("cannot read frame {}: {reason}", path.display())]
    Unreadable {
        /// The offending file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A frame whose size differs from the first frame's.
    #[error(
        "frame {} is {found_width}×{found_height} but the first frame is {width}×{height}",
        path.display()
    )]
    SizeMismatch {
        /// The first offending file (or video with frame index).
        path: PathBuf,
        /// Width of the first frame.
        width: usize,
        /// Height of the first frame.
        height: usize,
        /// Width of the offending frame.
        found_width: usize,
        /// Height of the offending frame.
        found_height: usize,
    },
    /// A frame smaller than [`MIN_FRAME_SIZE`] in either direction.
    #[error(
        "frame {} is {width}×{height}, too small to solve (at least {min}×{min} pixels)",
        path.display(),
        min = MIN_FRAME_SIZE
    )]
    TooSmall {
        /// The offending file.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
    },
    /// A downscale factor outside `1..=`[`MAX_DOWNSCALE`] ([`Frame::try_downscaled`]).
    #[error("downscale factor {factor} is outside 1..={MAX_DOWNSCALE}")]
    DownscaleFactor {
        /// The factor asked for.
        factor: usize,
    },
    /// A downscale factor that leaves fewer than [`MIN_FRAME_SIZE`] pixels in either
    /// direction ([`Frame::try_downscaled`]).
    #[error(
        "downscaling by {factor} leaves {small_width}×{small_height} of {width}×{height} \
         frames, fewer than {min}×{min} pixels",
        min = MIN_FRAME_SIZE
    )]
    DownscaledTooSmall {
        /// The factor asked for.
        factor: usize,
        /// Width of the frame.
        width: usize,
        /// Height of the frame.
        height: usize,
        /// Width it would have.
        small_width: usize,
        /// Height it would have.
        small_height: usize,
    },
    /// `ffmpeg`/`ffprobe` is not installed but a video was given.
    #[error(
        "decoding video {} needs the `{program}` program, which is not installed \
         (Debian/Ubuntu: `apt-get install ffmpeg`)",
        path.display()
    )]
    FfmpegMissing {
        /// The video file.
        path: PathBuf,
        /// `ffmpeg` or `ffprobe`.
        program: String,
    },
    /// `ffmpeg`/`ffprobe` ran but failed.
    #[error("ffmpeg could not decode video {}: {reason}", path.display())]
    Video {
        /// The video file.
        path: PathBuf,
        /// What ffmpeg said.
        reason: String,
    },
    /// An input that is neither a regular file nor a folder (see [`crate::input`]), refused
    /// before it is opened.
    #[error(
        "{} is a {kind}, not a regular file or folder: frames are read only from files and \
         folders (opening a {kind} may wait forever or never end)",
        path.display()
    )]
    SpecialFile {
        /// The input.
        path: PathBuf,
        /// Its kind, e.g. `named pipe (FIFO)`.
        kind: &'static str,
    },
    /// An image whose header declares more pixels than can be decoded.
    #[error(
        "cannot read frame {}: it declares {width}×{height} pixels ({}), {} to decode, more \
         than the decoder's limit of {} MiB: the file is damaged (a corrupt header) or too \
         large; scale it down before reading it",
        path.display(),
        pixel_count(*width, *height),
        byte_count(*bytes),
        IMAGE_DECODE_LIMIT >> 20
    )]
    ImageTooLarge {
        /// The image file.
        path: PathBuf,
        /// Width its header declares.
        width: u32,
        /// Height its header declares.
        height: u32,
        /// Bytes its decoded pixels would take.
        bytes: u64,
    },
    /// A video whose frames are not equally spaced in time.
    #[error(
        "video {} has a variable frame rate: its {} frame intervals range from {:.1} to \
         {:.1} ms (median {:.1} ms; {} of them differ from it by more than {:.0} % plus one \
         time-base tick), but the reconstruction needs equally spaced frames. Convert it to a \
         constant rate first, e.g. `ffmpeg -i {} -fps_mode cfr -r {} constant.mp4` (older \
         ffmpeg: `-vsync cfr`), then pass constant.mp4",
        path.display(),
        timing.intervals,
        timing.min * 1e3,
        timing.max * 1e3,
        timing.median * 1e3,
        timing.irregular,
        FRAME_INTERVAL_TOLERANCE * 100.0,
        path.display(),
        timing.suggested_rate()
    )]
    VariableFrameRate {
        /// The video file.
        path: PathBuf,
        /// The measured intervals.
        timing: FrameTiming,
    },
    /// The selection keeps no frame of a non-empty sequence.
    #[error("the frame selection (start {start}, end {end:?}, step {step}) keeps no frame of {}", path.display())]
    NothingSelected {
        /// The input.
        path: PathBuf,
        /// Selection start.
        start: usize,
        /// Selection end.
        end: Option<usize>,
        /// Selection step.
        step: usize,
    },
}

/// Smallest width and height of a frame accepted by the loaders (the solver needs a few pixels
/// in each direction to form gradients).
pub const MIN_FRAME_SIZE: usize = 3;

/// Most bytes an image's decoded pixels may take: the `image` crate's default limit
/// (`image::Limits::default().max_alloc`), 512 MiB, a 180-megapixel RGB or 512-megapixel gray
/// 8-bit image. Checked against the size the header declares before anything is allocated.
pub const IMAGE_DECODE_LIMIT: u64 = 512 << 20;

/// `w × h` as a message gives it: `10.0 Gpx`, `12.3 Mpx`, `4.8 kpx` or `12 px`.
fn pixel_count(w: u32, h: u32) -> String {
    let n = f64::from(w) * f64::from(h);
    match n {
        n if n >= 1e9 => format!("{:.1} Gpx", n / 1e9),
        n if n >= 1e6 => format!("{:.1} Mpx", n / 1e6),
        n if n >= 1e3 => format!("{:.1} kpx", n / 1e3),
        n => format!("{n} px"),
    }
}

/// A byte count as a message gives it: `9.3 GiB`, `12.0 MiB`, `512 bytes`.
fn byte_count(b: u64) -> String {
    let b = b as f64;
    if b >= f64::from(1u32 << 30) {
        format!("{:.1} GiB", b / f64::from(1u32 << 30))
    } else if b >= f64::from(1u32 << 20) {
        format!("{:.1} MiB", b / f64::from(1u32 << 20))
    } else {
        format!("{b} bytes")
    }
}

/// Compare two strings in natural order: runs of ASCII digits compare by value.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i].is_ascii_digit() && b[j].is_ascii_digit() {
            let si = i;
            while i < a.len() && a[i].is_ascii_digit() {
                i += 1;
            }
            let sj = j;
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            let da = trim_zeros(&a[si..i]);
            let db = trim_zeros(&b[sj..j]);
            let ord = da.len().cmp(&db.len()).then_with(|| da.cmp(db));
            if ord != Ordering::Equal {
                return ord;
            }
        } else {
            let ord = a[i].cmp(&b[j]);
            if ord != Ordering::Equal {
                return ord;
            }
            i += 1;
            j += 1;
        }
    }
    (a.len() - i).cmp(&(b.len() - j)).then_with(|| a.cmp(b))
}

fn trim_zeros(d: &[u8]) -> &[u8] {
    let k = d.iter().position(|&c| c != b'0').unwrap_or(d.len());
    &d[k..]
}

pub(crate) fn extension_of(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// Write a linear frame as an 8-bit grayscale PNG (values clamped to `[0, 1]`) tagged linear
/// (`gAMA` 1.0), e.g. to store a rendered synthetic sequence that [`load_frames`] reads back
/// unchanged.
pub fn save_png(frame: &Frame, path: &Path) -> Result<(), FrameError> {
    save_png_encoded(frame, path, Some(Transfer::Linear))
}

/// Encode a linear frame with `transfer` and write it as an 8-bit grayscale PNG tagged with
/// that curve (sRGB: an `sRGB` chunk; linear and powers: `gAMA`; BT.709: `cICP`).
pub fn save_png_with(frame: &Frame, path: &Path, transfer: Transfer) -> Result<(), FrameError> {
    let encoded = Frame {
        data: frame.data.iter().map(|&v| transfer.encode(v)).collect(),
        ..frame.clone()
    };
    save_png_encoded(&encoded, path, Some(transfer))
}

/// Write already-encoded values (e.g. a [`crate::render_camera`] frame) as an 8-bit grayscale
/// PNG as they are, with the colour chunk of `tag` or none (`None`, as many cameras write;
/// such a file loads as sRGB).
pub fn save_png_encoded(
    frame: &Frame,
    path: &Path,
    tag: Option<Transfer>,
) -> Result<(), FrameError> {
    let bad = |reason: String| FrameError::Unreadable {
        path: path.to_path_buf(),
        reason,
    };
    if !frame.is_consistent() || frame.width == 0 || frame.height == 0 {
        return Err(bad(format!(
            "frame data holds {} values for {}×{} pixels",
            frame.data.len(),
            frame.width,
            frame.height
        )));
    }
    let (w, h) = (
        u32::try_from(frame.width).map_err(|e| bad(e.to_string()))?,
        u32::try_from(frame.height).map_err(|e| bad(e.to_string()))?,
    );
    let bytes: Vec<u8> = frame
        .data
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let file = std::fs::File::create(path).map_err(|e| bad(e.to_string()))?;
    let mut enc = png::Encoder::new(io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    match tag {
        Some(Transfer::Srgb) => enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual),
        Some(Transfer::Linear) => enc.set_source_gamma(png::ScaledFloat::from_scaled(100_000)),
        Some(Transfer::Gamma(g)) => enc.set_source_gamma(png::ScaledFloat::new(1.0 / g)),
        Some(Transfer::Bt709 | Transfer::Hlg) | None => {}
    }
    let mut writer = enc.write_header().map_err(|e| bad(e.to_string()))?;
    // cICP: BT.709 primaries with the BT.709 transfer (1), or BT.2020 with HLG (18); RGB
    // matrix, full range.
    let cicp = match tag {
        Some(Transfer::Bt709) => Some([1, 1, 0, 1]),
        Some(Transfer::Hlg) => Some([9, 18, 0, 1]),
        _ => None,
    };
    if let Some(cicp) = cicp {
        writer
            .write_chunk(png::chunk::ChunkType(*b"cICP"), &cicp)
            .map_err(|e| bad(e.to_string()))?;
    }
    writer
        .write_image_data(&bytes)
        .map_err(|e| bad(e.to_string()))?;
    writer.finish().map_err(|e| bad(e.to_string()))
}

/// The transfer curve of an image file for `choice` (detected from the file for `Auto`).
pub fn image_transfer(path: &Path, choice: TransferChoice) -> Result<TransferDecision, FrameError> {
    crate::input::check_regular_file(path)?;
    match choice {
        TransferChoice::Fixed(t) => Ok(TransferDecision::given(t)),
        TransferChoice::Auto => {
            if extension_of(path).as_deref() == Some("png") {
                detect_png(path).map_err(|reason| FrameError::Unreadable {
                    path: path.to_path_buf(),
                    reason,
                })
            } else {
                Ok(detect_jpeg())
            }
        }
    }
}

/// Decode an image the way a viewer shows it: a camera held on its side stores the sensor's
/// pixels and an EXIF orientation tag, so the pixels are turned by the tag (the light's
/// direction and the frame's x/y are given in the picture as seen).
///
/// The header is read first: a header may claim any size (a damaged PNG declaring
/// 100000×100000 pixels), so that size is checked against [`IMAGE_DECODE_LIMIT`] before any
/// pixel is allocated, and every later failure names it, since a file that decodes short of
/// its declared size is damaged.
fn decode_upright(path: &Path) -> Result<image::DynamicImage, FrameError> {
    use image::ImageDecoder;
    crate::input::check_regular_file(path)?;
    let unreadable = |reason: String| FrameError::Unreadable {
        path: path.to_path_buf(),
        reason,
    };
    let header = |e: image::ImageError| {
        unreadable(format!(
            "{e} (its header cannot be read: the file is damaged or not a PNG/JPEG image)"
        ))
    };
    // The content decides the format (a JPEG saved as `.png` still reads); the extension is
    // the fallback.
    let mut decoder = image::ImageReader::open(path)
        .map_err(|e| unreadable(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| unreadable(e.to_string()))?
        .into_decoder()
        .map_err(header)?;
    let (width, height) = decoder.dimensions();
    let bytes = decoder.total_bytes();
    // `ImageReader::decode` makes this check itself; `from_decoder` does not.
    if bytes > IMAGE_DECODE_LIMIT {
        return Err(FrameError::ImageTooLarge {
            path: path.to_path_buf(),
            width,
            height,
            bytes,
        });
    }
    let declared = |e: image::ImageError| {
        unreadable(format!(
            "{e} (it declares {width}×{height} pixels, {}: the file is damaged or truncated)",
            pixel_count(width, height)
        ))
    };
    let orientation = decoder.orientation().map_err(declared)?;
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(declared)?;
    img.apply_orientation(orientation);
    Ok(img)
}

/// Decode one PNG/JPEG file to a linear luminance frame, detecting its transfer curve.
pub fn load_image(path: &Path) -> Result<Frame, FrameError> {
    let decision = image_transfer(path, TransferChoice::Auto)?;
    load_image_with(path, decision.transfer)
}

/// Decode one PNG/JPEG file to a luminance frame, decoding the stored values with `transfer`
/// (per channel for colour images, then `Y = 0.2126 R + 0.7152 G + 0.0722 B`).
pub fn load_image_with(path: &Path, transfer: Transfer) -> Result<Frame, FrameError> {
    let img = decode_upright(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = if img.color().has_color() {
        img.to_rgb32f()
            .into_raw()
            .chunks_exact(3)
            .map(|c| {
                0.2126 * transfer.decode(c[0])
                    + 0.7152 * transfer.decode(c[1])
                    + 0.0722 * transfer.decode(c[2])
            })
            .collect()
    } else {
        let mut d = img.to_luma32f().into_raw();
        d.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        transfer.decode_in_place(&mut d);
        d
    };
    let frame = Frame {
        width: w,
        height: h,
        data,
    };
    check_min_size(path, &frame)?;
    Ok(frame)
}

fn check_min_size(path: &Path, frame: &Frame) -> Result<(), FrameError> {
    if frame.width < MIN_FRAME_SIZE || frame.height < MIN_FRAME_SIZE {
        return Err(FrameError::TooSmall {
            path: path.to_path_buf(),
            width: frame.width,
            height: frame.height,
        });
    }
    Ok(())
}

/// The images of a folder (PNG/JPEG, not recursing), sorted in natural order of file name:
/// the frames of [`crate::input::scan_folder`], which also tells what it left out.
/// Hidden files (names starting with `.`) are not frames: macOS writes a `._name` resource
/// file beside every file it copies to a foreign disk, with the same extension.
pub fn list_folder_images(dir: &Path) -> Result<Vec<PathBuf>, FrameError> {
    crate::input::scan_folder(dir).map(|listing| listing.frames)
}

/// A streaming source of frames: yields one selected frame at a time, so long videos need not
/// fit in memory. Every frame has the size of the first one (else [`FrameError::SizeMismatch`]).
pub struct FrameReader {
    path: PathBuf,
    selection: FrameSelection,
    transfer: TransferDecision,
    kind: ReaderKind,
    index: usize,
    size: Option<(usize, usize)>,
    done: bool,
}

enum ReaderKind {
    Files(Vec<PathBuf>),
    Video(VideoPipe),
}

struct VideoPipe {
    child: Child,
    stdout: ChildStdout,
    width: usize,
    height: usize,
    buf: Vec<u8>,
}

impl Drop for VideoPipe {
    fn drop(&mut self) {
        // Stop ffmpeg if we leave early (selection end reached, or an error); ignore failures
        // because the process may already have exited.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl std::fmt::Debug for FrameReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameReader")
            .field("path", &self.path)
            .field("selection", &self.selection)
            .field("transfer", &self.transfer)
            .field("index", &self.index)
            .field("size", &self.size)
            .finish_non_exhaustive()
    }
}

impl FrameReader {
    /// Open a folder of images, a single image or a video file, detecting the transfer curve
    /// ([`TransferChoice::Auto`]).
    pub fn open(path: &Path, selection: &FrameSelection) -> Result<Self, FrameError> {
        Self::open_with(path, selection, TransferChoice::Auto)
    }

    /// [`FrameReader::open`] with a choice of transfer curve. A folder's curve is detected on
    /// its first image (in natural order) and used for all of them.
    pub fn open_with(
        path: &Path,
        selection: &FrameSelection,
        transfer: TransferChoice,
    ) -> Result<Self, FrameError> {
        // By metadata first: a FIFO or device given as the input is refused unopened.
        let (kind, decision) = match crate::input::input_kind(path)? {
            InputKind::Folder | InputKind::Image => {
                let files = if path.is_dir() {
                    list_folder_images(path)?
                } else {
                    vec![path.to_path_buf()]
                };
                selection.check(files.len())?;
                let decision = image_transfer(&files[0], transfer)?;
                (ReaderKind::Files(files), decision)
            }
            InputKind::Video => {
                let (pipe, trc, timing) = VideoPipe::spawn(path)?;
                // The packet count of the timing probe is the frame count (a video of fewer
                // than three frames is not timed, and not checked).
                if let Some(t) = timing {
                    selection.check(t.intervals + 1)?;
                }
                let decision = match transfer {
                    TransferChoice::Fixed(t) => TransferDecision::given(t),
                    TransferChoice::Auto => transfer_from_color_trc(trc.as_deref()),
                };
                (ReaderKind::Video(pipe), decision)
            }
        };
        let size = match &kind {
            ReaderKind::Video(v) => Some((v.width, v.height)),
            ReaderKind::Files(_) => None,
        };
        Ok(Self {
            path: path.to_path_buf(),
            selection: selection.clone(),
            transfer: decision,
            kind,
            index: 0,
            size,
            done: false,
        })
    }

    /// The transfer curve frames are decoded with, and why.
    pub fn transfer(&self) -> &TransferDecision {
        &self.transfer
    }

    /// Frame size `(width, height)` once known (videos: at once; folders: after the first frame).
    pub fn size(&self) -> Option<(usize, usize)> {
        self.size
    }

    fn check_size(&mut self, label: PathBuf, frame: &Frame) -> Result<(), FrameError> {
        match self.size {
            None => {
                self.size = Some((frame.width, frame.height));
                Ok(())
            }
            Some((w, h)) if (w, h) != (frame.width, frame.height) => {
                Err(FrameError::SizeMismatch {
                    path: label,
                    width: w,
                    height: h,
                    found_width: frame.width,
                    found_height: frame.height,
                })
            }
            Some(_) => Ok(()),
        }
    }

    fn next_frame(&mut self) -> Option<Result<Frame, FrameError>> {
        loop {
            if self.done || self.selection.is_past_end(self.index) {
                self.done = true;
                return None;
            }
            let index = self.index;
            self.index += 1;
            let wanted = self.selection.contains(index);
            match &mut self.kind {
                ReaderKind::Files(files) => {
                    let Some(file) = files.get(index).cloned() else {
                        self.done = true;
                        return None;
                    };
                    if !wanted {
                        continue;
                    }
                    let frame = match load_image_with(&file, self.transfer.transfer) {
                        Ok(f) => f,
                        Err(e) => return Some(Err(e)),
                    };
                    if let Err(e) = self.check_size(file, &frame) {
                        return Some(Err(e));
                    }
                    return Some(Ok(frame));
                }
                ReaderKind::Video(pipe) => {
                    match pipe.read_frame(&self.path, self.transfer.transfer) {
                        Ok(None) => {
                            self.done = true;
                            return None;
                        }
                        Ok(Some(frame)) => {
                            if wanted {
                                return Some(Ok(frame));
                            }
                        }
                        Err(e) => {
                            self.done = true;
                            return Some(Err(e));
                        }
                    }
                }
            }
        }
    }
}

impl Iterator for FrameReader {
    type Item = Result<Frame, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        let item = self.next_frame();
        if matches!(item, Some(Err(_))) {
            self.done = true;
        }
        item
    }
}

fn run_program(program: &str, path: &Path) -> Result<Command, FrameError> {
    // Probe for the program first so that a missing install gives the dedicated error.
    match Command::new(program)
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(_) => Ok(Command::new(program)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Err(FrameError::FfmpegMissing {
            path: path.to_path_buf(),
            program: program.to_string(),
        }),
        Err(e) => Err(FrameError::Video {
            path: path.to_path_buf(),
            reason: format!("cannot run {program}: {e}"),
        }),
    }
}

/// The first line of `ffmpeg -version` (e.g. `ffmpeg version 5.1.9-0+deb12u1 …`).
fn ffmpeg_version(path: &Path) -> Result<String, FrameError> {
    let out = run_program("ffmpeg", path)?
        .arg("-version")
        .stdin(Stdio::null())
        .output()
        .map_err(|e| FrameError::Video {
            path: path.to_path_buf(),
            reason: format!("cannot run ffmpeg: {e}"),
        })?;
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()
        .unwrap_or_default()
        .to_string())
}

/// The options that make `ffmpeg` hand on every decoded frame once, as it is. Without them the
/// raw-video output runs at a constant rate (the stream's `r_frame_rate`), padding a
/// variable-rate video with copies: an 8-frame video with irregular timestamps came out as 98
/// frames. `-fps_mode` arrived in ffmpeg 5.0 (and `-vsync` is deprecated since 5.1); older
/// versions take `-vsync passthrough`. A version that does not parse (a git build, `N-…`) is
/// taken as new.
fn passthrough_args(version_line: &str) -> [&'static str; 2] {
    let major = version_line
        .strip_prefix("ffmpeg version ")
        .map(|v| v.trim_start_matches(['n', 'N']))
        .and_then(|v| v.split(['.', '-', ' ']).next())
        .and_then(|m| m.parse::<u32>().ok());
    match major {
        Some(m) if m < 5 => ["-vsync", "passthrough"],
        _ => ["-fps_mode", "passthrough"],
    }
}

/// Size `(width, height)` of the first video stream, from `ffprobe`.
pub fn probe_video_size(path: &Path) -> Result<(usize, usize), FrameError> {
    probe_video_with("ffprobe", path).map(|p| (p.width, p.height))
}

/// What `ffprobe` says about the first video stream.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoProbe {
    /// Frame width in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// The stream's transfer characteristics (`color_transfer` in `ffprobe`'s output, the
    /// `color_trc` of ffmpeg's API, e.g. `bt709`), when it reports a known one.
    pub color_trc: Option<String>,
    /// Frames per second (`avg_frame_rate`, else `r_frame_rate`), when `ffprobe` reports a
    /// finite positive one.
    pub frame_rate: Option<f64>,
}

/// The own frame rate of `path` when it is a video file (by its extension) and `ffprobe`
/// reports a finite positive one; `None` for folders and images, which carry none.
///
/// A video's frame timestamps are checked on the way ([`check_video_timing`]): a
/// variable-frame-rate video has no rate of its own to report (its `avg_frame_rate` is a mean
/// over unequal intervals) and is refused with [`FrameError::VariableFrameRate`]. A special file
/// is refused unopened ([`FrameError::SpecialFile`]).
pub fn video_frame_rate(path: &Path) -> Result<Option<f64>, FrameError> {
    if crate::input::input_kind(path)? != InputKind::Video {
        return Ok(None);
    }
    check_video_timing(path)?;
    Ok(probe_video(path)?.frame_rate)
}

/// How far a frame interval may lie from the video's median interval before the video counts
/// as variable-rate: 10 %, plus one tick of the stream's time base. A constant-rate stream
/// varies only by the rounding of its timestamps to the time base (29.97 fps in Matroska's
/// 1 ms base alternates 33 and 34 ms intervals, 3 % apart; 240 fps alternates 4 and 5 ms,
/// which the tick covers), while variable-rate footage (phones, screen recordings) changes
/// its interval by a dropped or held frame at least, a whole interval (100 %). In between, a
/// pair of frames taken 10 % further apart than assumed has its optical-flow velocities 10 %
/// off; that is the largest error accepted without a word.
pub const FRAME_INTERVAL_TOLERANCE: f64 = 0.10;

/// The intervals between a video's frame timestamps ([`video_timing`]), in seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTiming {
    /// Number of intervals (timestamps − 1).
    pub intervals: usize,
    /// Shortest interval.
    pub min: f64,
    /// Longest interval.
    pub max: f64,
    /// Median interval.
    pub median: f64,
    /// One tick of the stream's time base (the timestamps' resolution).
    pub tick: f64,
    /// Intervals further than [`FRAME_INTERVAL_TOLERANCE`] × median + one tick from the
    /// median.
    pub irregular: usize,
}

impl FrameTiming {
    /// The intervals of sorted-or-not timestamps `stamps` (in ticks of `tick` seconds); `None`
    /// with fewer than two intervals, which cannot be irregular.
    pub fn from_timestamps(stamps: &[i64], tick: f64) -> Option<Self> {
        let mut sorted = stamps.to_vec();
        sorted.sort_unstable();
        let mut intervals: Vec<f64> = sorted
            .windows(2)
            .map(|w| (w[1] - w[0]) as f64 * tick)
            .collect();
        if intervals.len() < 2 || !tick.is_finite() || tick <= 0.0 {
            return None;
        }
        intervals.sort_by(f64::total_cmp);
        let n = intervals.len();
        let median = if n % 2 == 1 {
            intervals[n / 2]
        } else {
            0.5 * (intervals[n / 2 - 1] + intervals[n / 2])
        };
        let allowed = FRAME_INTERVAL_TOLERANCE * median + tick;
        Some(Self {
            intervals: n,
            min: intervals[0],
            max: intervals[n - 1],
            median,
            tick,
            irregular: intervals
                .iter()
                .filter(|&&d| (d - median).abs() > allowed)
                .count(),
        })
    }

    /// Whether every interval lies within the tolerance of the median.
    pub fn is_regular(&self) -> bool {
        self.irregular == 0
    }

    /// A constant rate to convert to: the median interval's, in whole frames per second.
    pub fn suggested_rate(&self) -> u32 {
        if self.median > 0.0 {
            (1.0 / self.median).round().clamp(1.0, 1000.0) as u32
        } else {
            25
        }
    }
}

/// The frame timestamps of a video's first stream, from its packets (`ffprobe -show_entries
/// packet=pts,dts,flags`: the container's index, nothing decoded): presentation times, else
/// decode times, without packets flagged to be discarded. `None` when the stream reports too few
/// timestamps to judge (or no time base).
pub fn video_timing(path: &Path) -> Result<Option<FrameTiming>, FrameError> {
    crate::input::check_regular_file(path)?;
    let out = probe_first_video_stream(
        "ffprobe",
        path,
        "stream=time_base:packet=pts,dts,flags",
        "compact",
    )?;
    if !out.status.success() {
        return Err(FrameError::Video {
            path: path.to_path_buf(),
            reason: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let (stamps, tick) = parse_packet_times(&String::from_utf8_lossy(&out.stdout));
    Ok(tick.and_then(|tick| FrameTiming::from_timestamps(&stamps, tick)))
}

/// [`video_timing`], refusing a video whose intervals are irregular
/// ([`FrameError::VariableFrameRate`]).
pub fn check_video_timing(path: &Path) -> Result<Option<FrameTiming>, FrameError> {
    match video_timing(path)? {
        Some(timing) if !timing.is_regular() => Err(FrameError::VariableFrameRate {
            path: path.to_path_buf(),
            timing,
        }),
        timing => Ok(timing),
    }
}

/// The packet timestamps (ticks) and the time base (seconds per tick) of `ffprobe -of compact`
/// output: `packet|pts=0|dts=-2048|flags=K_` lines and a `stream|time_base=1/12800` line.
fn parse_packet_times(text: &str) -> (Vec<i64>, Option<f64>) {
    let (mut stamps, mut tick) = (Vec::new(), None);
    for line in text.lines() {
        let mut fields = line.trim().split('|');
        let section = fields.next().unwrap_or_default();
        let (mut pts, mut dts, mut discard) = (None, None, false);
        for field in fields {
            let Some((key, value)) = field.split_once('=') else {
                continue;
            };
            match key {
                "pts" => pts = value.parse::<i64>().ok(),
                "dts" => dts = value.parse::<i64>().ok(),
                "flags" => discard = value.contains('D'),
                "time_base" if section == "stream" && tick.is_none() => tick = parse_rate(value),
                _ => {}
            }
        }
        if section == "packet"
            && !discard
            && let Some(t) = pts.or(dts)
        {
            stamps.push(t);
        }
    }
    (stamps, tick)
}

/// Size and transfer characteristics of the first video stream, from `ffprobe`.
pub fn probe_video(path: &Path) -> Result<VideoProbe, FrameError> {
    probe_video_with("ffprobe", path)
}

/// Parse `ffprobe -show_entries stream=width,height,color_transfer,avg_frame_rate,r_frame_rate:
/// stream_tags=rotate:stream_side_data=rotation -of default=nw=1` output. The size is the frames' as `ffmpeg`
/// delivers them: a phone video filmed upright stores its frames on their side with a
/// rotation of ±90°, which `ffmpeg` applies (autorotate) while `ffprobe` reports the stored
/// width and height.
fn parse_probe(text: &str) -> Option<VideoProbe> {
    let (mut width, mut height, mut trc, mut rotation) = (None, None, None, None);
    let (mut average_rate, mut base_rate) = (None, None);
    for line in text.lines() {
        let Some((key, value)) = line.trim().split_once('=') else {
            continue;
        };
        let value = value.trim();
        match key.trim() {
            "width" if width.is_none() => width = value.parse::<usize>().ok(),
            "height" if height.is_none() => height = value.parse::<usize>().ok(),
            // ffprobe names the field `color_transfer`; asking for `color_trc` prints nothing.
            "color_transfer" | "color_trc" if trc.is_none() => {
                trc = Some(value.to_string()).filter(|v| !v.is_empty() && v != "unknown");
            }
            "avg_frame_rate" if average_rate.is_none() => average_rate = parse_rate(value),
            "r_frame_rate" if base_rate.is_none() => base_rate = parse_rate(value),
            // The display matrix (side data) wins over the older `rotate` tag.
            "rotation" => rotation = value.parse::<f64>().ok().or(rotation),
            "TAG:rotate" if rotation.is_none() => rotation = value.parse::<f64>().ok(),
            _ => {}
        }
    }
    let (mut width, mut height) = (width?, height?);
    let quarter_turns = rotation.map_or(0, |r| (r / 90.0).round() as i64);
    if quarter_turns.rem_euclid(2) == 1 {
        std::mem::swap(&mut width, &mut height);
    }
    Some(VideoProbe {
        width,
        height,
        color_trc: trc,
        frame_rate: average_rate.or(base_rate),
    })
}

/// A rate as `ffprobe` writes it (`30000/1001`, `25/1`, `0/0` for unknown, or a decimal).
fn parse_rate(value: &str) -> Option<f64> {
    let rate = match value.split_once('/') {
        Some((num, den)) => num.trim().parse::<f64>().ok()? / den.trim().parse::<f64>().ok()?,
        None => value.parse::<f64>().ok()?,
    };
    (rate.is_finite() && rate > 0.0).then_some(rate)
}

/// `program` (ffprobe) asked for `entries` of the first video stream of `path`, printed in
/// the writer `format`; its whole output, whatever its exit status.
fn probe_first_video_stream(
    program: &str,
    path: &Path,
    entries: &str,
    format: &str,
) -> Result<std::process::Output, FrameError> {
    run_program(program, path)?
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            entries,
        ])
        .args(["-of", format])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| FrameError::Video {
            path: path.to_path_buf(),
            reason: format!("cannot run {program}: {e}"),
        })
}

fn probe_video_with(program: &str, path: &Path) -> Result<VideoProbe, FrameError> {
    let out = probe_first_video_stream(
        program,
        path,
        "stream=width,height,color_transfer,avg_frame_rate,r_frame_rate:stream_tags=rotate:\
         stream_side_data=rotation",
        "default=nw=1",
    )?;
    match parse_probe(&String::from_utf8_lossy(&out.stdout)) {
        Some(probe) if out.status.success() => Ok(probe),
        _ => {
            let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
            Err(FrameError::Video {
                path: path.to_path_buf(),
                reason: if err.is_empty() {
                    "ffprobe found no video stream".to_string()
                } else {
                    err
                },
            })
        }
    }
}

impl VideoPipe {
    /// Start ffmpeg; also returns the stream's `color_trc`.
    fn spawn(path: &Path) -> Result<(Self, Option<String>, Option<FrameTiming>), FrameError> {
        crate::input::check_regular_file(path)?;
        // Before any decoding: a variable-rate video is refused, not padded.
        let timing = check_video_timing(path)?;
        let VideoProbe {
            width,
            height,
            color_trc,
            ..
        } = probe_video(path)?;
        if width < MIN_FRAME_SIZE || height < MIN_FRAME_SIZE {
            return Err(FrameError::TooSmall {
                path: path.to_path_buf(),
                width,
                height,
            });
        }
        let passthrough = passthrough_args(&ffmpeg_version(path)?);
        let mut child = run_program("ffmpeg", path)?
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(passthrough)
            .args(["-f", "rawvideo", "-pix_fmt", "gray", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| FrameError::Video {
                path: path.to_path_buf(),
                reason: format!("cannot start ffmpeg: {e}"),
            })?;
        let stdout = child.stdout.take().ok_or_else(|| FrameError::Video {
            path: path.to_path_buf(),
            reason: "ffmpeg gave no output pipe".to_string(),
        })?;
        Ok((
            Self {
                child,
                stdout,
                width,
                height,
                buf: vec![0; width * height],
            },
            color_trc,
            timing,
        ))
    }

    /// Read the next frame; `Ok(None)` at a clean end of stream.
    fn read_frame(&mut self, path: &Path, transfer: Transfer) -> Result<Option<Frame>, FrameError> {
        let n = self.buf.len();
        let mut filled = 0;
        while filled < n {
            match self.stdout.read(&mut self.buf[filled..]) {
                Ok(0) => break,
                Ok(k) => filled += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(FrameError::Video {
                        path: path.to_path_buf(),
                        reason: e.to_string(),
                    });
                }
            }
        }
        if filled == n {
            return Ok(Some(Frame {
                width: self.width,
                height: self.height,
                data: self
                    .buf
                    .iter()
                    .map(|&b| transfer.decode(f32::from(b) / 255.0))
                    .collect(),
            }));
        }
        // End of stream: a clean end only if ffmpeg exited successfully and no partial frame.
        let status = self.child.wait().map_err(|e| FrameError::Video {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let mut err = String::new();
        if let Some(mut stderr) = self.child.stderr.take() {
            let _ = stderr.read_to_string(&mut err);
        }
        if !status.success() {
            return Err(FrameError::Video {
                path: path.to_path_buf(),
                reason: format!("ffmpeg exited with {status}: {}", err.trim()),
            });
        }
        if filled != 0 {
            return Err(FrameError::Video {
                path: path.to_path_buf(),
                reason: format!("stream ended inside a frame ({filled} of {n} bytes)"),
            });
        }
        Ok(None)
    }
}

/// Load the selected frames of a folder, a single image or a video into memory.
///
/// Errors name the offending file: missing path, empty folder, unreadable file, a frame whose
/// size differs from the first, a frame smaller than [`MIN_FRAME_SIZE`], a video without
/// `ffmpeg`, and a selection that keeps no frame.
pub fn load_frames(path: &Path, selection: &FrameSelection) -> Result<Vec<Frame>, FrameError> {
    load_frames_with(path, selection, TransferChoice::Auto).map(|(frames, _)| frames)
}

/// [`load_frames`] with a choice of transfer curve; also returns the curve used and why.
pub fn load_frames_with(
    path: &Path,
    selection: &FrameSelection,
    transfer: TransferChoice,
) -> Result<(Vec<Frame>, TransferDecision), FrameError> {
    let mut reader = FrameReader::open_with(path, selection, transfer)?;
    let frames = reader.by_ref().collect::<Result<Vec<_>, _>>()?;
    if frames.is_empty() {
        return Err(FrameError::NothingSelected {
            path: path.to_path_buf(),
            start: selection.start,
            end: selection.end,
            step: selection.step,
        });
    }
    Ok((frames, reader.transfer.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_sorts_numbers_by_value() {
        let mut names = vec!["f10.png", "f2.png", "f1.png", "f02b.png", "g.png", "f.png"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            vec!["f.png", "f1.png", "f2.png", "f02b.png", "f10.png", "g.png"]
        );
    }

    #[test]
    fn a_folder_lists_its_images_without_hidden_files() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["f10.png", "f2.jpg", "._f2.jpg", ".f1.png", "notes.txt"] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        std::fs::create_dir(dir.path().join("sub.png")).unwrap();
        let names: Vec<String> = list_folder_images(dir.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["f2.jpg", "f10.png"]);
        let only_hidden = tempfile::tempdir().unwrap();
        std::fs::write(only_hidden.path().join("._f1.png"), b"x").unwrap();
        assert!(matches!(
            list_folder_images(only_hidden.path()),
            Err(FrameError::EmptyFolder(_))
        ));
    }

    #[test]
    fn a_camera_held_on_its_side_gives_an_upright_frame() {
        // 40 × 30 stored pixels, dark on the left, bright on the right; EXIF orientation 6
        // ("turn 90° clockwise to view"): seen upright it is 30 × 40, dark at the top.
        let stored = image::GrayImage::from_fn(40, 30, |x, _| image::Luma([40 + 4 * x as u8]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&stored)
            .unwrap();
        let tiff: [u8; 26] = [
            b'I', b'I', 0x2A, 0, 8, 0, 0, 0, // little-endian TIFF, first IFD at 8
            1, 0, // one entry
            0x12, 0x01, 3, 0, 1, 0, 0, 0, 6, 0, 0, 0, // Orientation, SHORT, 1, value 6
            0, 0, 0, 0, // no next IFD
        ];
        let mut app1 = vec![0xFF, 0xE1, 0, (2 + 6 + tiff.len()) as u8];
        app1.extend_from_slice(b"Exif\0\0");
        app1.extend_from_slice(&tiff);
        jpeg.splice(2..2, app1);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("portrait.jpg");
        std::fs::write(&path, &jpeg).unwrap();
        let frame = load_image(&path).unwrap();
        assert_eq!((frame.width, frame.height), (30, 40));
        let row_mean = |y: usize| frame.data[y * 30..(y + 1) * 30].iter().sum::<f32>() / 30.0;
        assert!(
            row_mean(0) < 0.5 * row_mean(39),
            "{} {}",
            row_mean(0),
            row_mean(39)
        );
        // Without the tag the same pixels stay as stored.
        std::fs::write(&path, {
            let mut plain = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut plain, 95)
                .encode_image(&stored)
                .unwrap();
            plain
        })
        .unwrap();
        let frame = load_image(&path).unwrap();
        assert_eq!((frame.width, frame.height), (40, 30));
    }

    #[test]
    fn downscaling_averages_whole_blocks() {
        let f = Frame::from_fn(5, 4, |c, r| (c + 10 * r) as f32);
        let d = f.downscaled(2);
        assert_eq!((d.width, d.height), (2, 2));
        // Block (0, 0) holds 0, 1, 10, 11; column 4 is beyond the last whole block.
        assert_eq!(d.data, vec![5.5, 7.5, 25.5, 27.5]);
        assert_eq!(f.downscaled(1), f);
        assert_eq!(f.downscaled(0), f);
        // The mean radiance of whole blocks is kept.
        let even = Frame::from_fn(8, 6, |c, r| ((c * 7 + r * 3) % 5) as f32);
        assert!((even.downscaled(2).mean() - even.mean()).abs() < 1e-6);
    }

    #[test]
    fn checked_downscaling_refuses_bad_factors_and_too_small_results() {
        let f = Frame::from_fn(40, 30, |c, r| (c + 3 * r) as f32 / 200.0);
        for bad in [0, MAX_DOWNSCALE + 1, usize::MAX] {
            let e = f.try_downscaled(bad).unwrap_err();
            assert!(matches!(e, FrameError::DownscaleFactor { factor } if factor == bad));
            assert!(e.to_string().contains("1..=16"), "{e}");
        }
        // 30 / 10 = 3 rows: the least accepted; 30 / 11 = 2 is refused.
        assert_eq!(f.try_downscaled(10).unwrap(), f.downscaled(10));
        let e = f.try_downscaled(11).unwrap_err();
        assert!(
            matches!(
                e,
                FrameError::DownscaledTooSmall {
                    factor: 11,
                    width: 40,
                    height: 30,
                    small_width: 3,
                    small_height: 2,
                }
            ),
            "{e}"
        );
        assert!(
            e.to_string()
                .contains("leaves 3×2 of 40×30 frames, fewer than 3×3 pixels"),
            "{e}"
        );
        assert_eq!(f.try_downscaled(1).unwrap(), f);
        let big = Frame::filled(3 * MAX_DOWNSCALE, 3 * MAX_DOWNSCALE, 0.5);
        let d = big.try_downscaled(MAX_DOWNSCALE).unwrap();
        assert_eq!((d.width, d.height), (3, 3));
        assert_eq!(d, big.downscaled(MAX_DOWNSCALE));
    }

    proptest::proptest! {
        #[test]
        fn checked_downscaling_is_downscaling_or_a_refusal(
            width in 1usize..80,
            height in 1usize..80,
            factor in 0usize..24,
        ) {
            let f = Frame::from_fn(width, height, |c, r| ((c * 5 + r * 3) % 7) as f32 / 7.0);
            match f.try_downscaled(factor) {
                Ok(d) => {
                    proptest::prop_assert!((1..=MAX_DOWNSCALE).contains(&factor));
                    proptest::prop_assert_eq!(&d, &f.downscaled(factor));
                    proptest::prop_assert!(
                        factor == 1
                            || (d.width >= MIN_FRAME_SIZE && d.height >= MIN_FRAME_SIZE)
                    );
                }
                Err(FrameError::DownscaleFactor { .. }) => {
                    proptest::prop_assert!(!(1..=MAX_DOWNSCALE).contains(&factor));
                }
                Err(FrameError::DownscaledTooSmall { .. }) => {
                    proptest::prop_assert!(
                        width / factor < MIN_FRAME_SIZE || height / factor < MIN_FRAME_SIZE
                    );
                }
                Err(e) => proptest::prop_assert!(false, "{e}"),
            }
        }
    }

    #[test]
    fn selection_keeps_start_step_end() {
        let s = FrameSelection {
            start: 2,
            end: Some(9),
            step: 3,
        };
        let kept: Vec<usize> = (0..20).filter(|&i| s.contains(i)).collect();
        assert_eq!(kept, vec![2, 5, 8]);
        assert!(s.is_past_end(9));
        assert!(!s.is_past_end(8));
        let zero_step = FrameSelection {
            step: 0,
            ..FrameSelection::default()
        };
        assert!((0..5).all(|i| zero_step.contains(i)));
    }

    #[test]
    fn missing_ffmpeg_names_the_package() {
        let dir = tempfile::tempdir().unwrap();
        let video = dir.path().join("clip.mp4");
        std::fs::write(&video, b"not really a video").unwrap();
        let e = probe_video_with("ffprobe-that-is-not-installed", &video).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, FrameError::FfmpegMissing { .. }), "{msg}");
        assert!(
            msg.contains("clip.mp4") && msg.contains("apt-get install ffmpeg"),
            "{msg}"
        );
    }

    #[test]
    fn probe_output_is_parsed() {
        let p = parse_probe("width=640\nheight=480\ncolor_transfer=bt709\n").unwrap();
        assert_eq!((p.width, p.height), (640, 480));
        assert_eq!(p.color_trc.as_deref(), Some("bt709"));
        let p = parse_probe("width=64\nheight=48\ncolor_transfer=unknown\n").unwrap();
        assert_eq!(p.color_trc, None);
        assert!(parse_probe("height=48\n").is_none());
        // A stored-sideways phone video: ffmpeg delivers it turned, so the size swaps.
        let p = parse_probe("width=1920\nheight=1080\nrotation=-90\n").unwrap();
        assert_eq!((p.width, p.height), (1080, 1920));
        let p = parse_probe("width=1920\nheight=1080\nTAG:rotate=270\n").unwrap();
        assert_eq!((p.width, p.height), (1080, 1920));
        let p = parse_probe("width=1920\nheight=1080\nrotation=180\n").unwrap();
        assert_eq!((p.width, p.height), (1920, 1080));
        // Rates: the average wins; unknown (0/0) and nonsense give none.
        let p = parse_probe("width=8\nheight=8\nr_frame_rate=60/1\navg_frame_rate=30000/1001\n");
        assert!((p.unwrap().frame_rate.unwrap() - 29.97).abs() < 0.01);
        let p = parse_probe("width=8\nheight=8\nr_frame_rate=25/1\navg_frame_rate=0/0\n");
        assert_eq!(p.unwrap().frame_rate, Some(25.0));
        for bad in ["0/0", "1/0", "-5/1", "abc", "inf"] {
            let p = parse_probe(&format!("width=8\nheight=8\navg_frame_rate={bad}\n"));
            assert_eq!(p.unwrap().frame_rate, None, "{bad}");
        }
    }

    #[test]
    fn packet_timestamps_are_parsed_and_judged() {
        // ffprobe's output for a 25 fps mp4 with B-frames (decode order, pts out of order).
        let text = "packet|pts=0|dts=-1024|flags=K_\npacket|pts=2048|dts=-512|flags=__\n\
                    packet|pts=1024|dts=0|flags=__\npacket|pts=512|dts=512|flags=__\n\
                    packet|pts=1536|dts=1024|flags=__\nstream|time_base=1/12800\n";
        let (stamps, tick) = parse_packet_times(text);
        assert_eq!(stamps, [0, 2048, 1024, 512, 1536]);
        assert_eq!(tick, Some(1.0 / 12800.0));
        let t = FrameTiming::from_timestamps(&stamps, tick.unwrap()).unwrap();
        assert!(t.is_regular() && (t.median - 0.04).abs() < 1e-12, "{t:?}");
        assert_eq!(t.suggested_rate(), 25);
        // Discarded packets and missing timestamps are left out; dts stands in for pts.
        let (stamps, _) = parse_packet_times(
            "packet|pts=-512|dts=-512|flags=KD\npacket|pts=N/A|dts=7|flags=__\n\
             packet|pts=N/A|dts=N/A|flags=__\n",
        );
        assert_eq!(stamps, [7]);
        // 29.97 fps in a 1 ms base alternates 33 and 34 ms: regular.
        let ms: Vec<i64> = (0..100)
            .map(|k| (k as f64 * 1001.0 / 30.0).round() as i64)
            .collect();
        assert!(
            FrameTiming::from_timestamps(&ms, 1e-3)
                .unwrap()
                .is_regular()
        );
        // 240 fps in a 1 ms base: 4 and 5 ms, within one tick.
        let fast: Vec<i64> = (0..100).map(|k| (k as f64 / 0.24).round() as i64).collect();
        assert!(
            FrameTiming::from_timestamps(&fast, 1e-3)
                .unwrap()
                .is_regular()
        );
        // One dropped frame at 25 fps: one 80 ms interval among 40 ms ones.
        let mut dropped: Vec<i64> = (0..50).map(|k| k * 40).collect();
        dropped.remove(20);
        let t = FrameTiming::from_timestamps(&dropped, 1e-3).unwrap();
        assert_eq!((t.irregular, t.max), (1, 0.08));
        // 12 % off the median is irregular, 8 % is not.
        for (off, regular) in [(112, false), (108, true)] {
            let stamps = [0, 1000, 2000, 3000, 3000 + off * 10, 4000 + off * 10];
            let t = FrameTiming::from_timestamps(&stamps, 1e-4).unwrap();
            assert_eq!(t.is_regular(), regular, "{off}: {t:?}");
        }
        // Too few timestamps to judge.
        assert!(FrameTiming::from_timestamps(&[0, 40], 1e-3).is_none());
        assert!(FrameTiming::from_timestamps(&[0, 40, 80], 0.0).is_none());
    }

    #[test]
    fn ffmpeg_versions_pick_the_passthrough_option() {
        let new = ["-fps_mode", "passthrough"];
        let old = ["-vsync", "passthrough"];
        for (line, args) in [
            (
                "ffmpeg version 5.1.9-0+deb12u1 Copyright (c) 2000-2026",
                new,
            ),
            ("ffmpeg version 7.1.1-1+b1 Copyright", new),
            ("ffmpeg version 4.4.2-0ubuntu0.22.04.1 Copyright", old),
            ("ffmpeg version n4.3.1 Copyright", old),
            ("ffmpeg version N-112233-gabcdef Copyright", new),
            ("", new),
        ] {
            assert_eq!(passthrough_args(line), args, "{line}");
        }
    }

    #[test]
    fn sizes_in_messages() {
        assert_eq!(pixel_count(100_000, 100_000), "10.0 Gpx");
        assert_eq!(pixel_count(4000, 3000), "12.0 Mpx");
        assert_eq!(pixel_count(40, 32), "1.3 kpx");
        assert_eq!(pixel_count(3, 3), "9 px");
        assert_eq!(byte_count(10_000_000_000), "9.3 GiB");
        assert_eq!(byte_count(512), "512 bytes");
    }

    #[test]
    fn frame_helpers() {
        let f = Frame::from_fn(4, 3, |c, r| (c + 10 * r) as f32);
        assert_eq!(f.get(3, 2), 23.0);
        assert!(f.is_consistent());
        assert_eq!(Frame::filled(2, 2, 0.5).mean(), 0.5);
    }
}
