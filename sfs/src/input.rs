//! What an input path is, decided before any file is opened, and which files of a folder are
//! frames.
//!
//! - [`input_kind`]: a folder, an image or a video, by the path's metadata and extension. A
//!   FIFO, socket or device is refused by its kind: opening a FIFO for reading waits for a
//!   writer that may never come (`fluidrec reconstruct lone.png` on a FIFO hung), and a device
//!   such as `/dev/zero` never ends.
//! - [`scan_folder`]: the frames of a folder (PNG/JPEG in natural order of file name), the
//!   files that look like images or videos but are not read (named, so that a `0002.bmp`
//!   between PNG frames does not vanish without a word), and the gaps and repeats in the
//!   frame numbers of the names (frames on either side of a gap are read as consecutive, one
//!   frame interval apart).
//!
//! The facts are returned, not printed: [`FolderListing::warnings`] words them for a caller
//! that shows them.

use std::path::{Path, PathBuf};

use crate::frame::{FrameError, IMAGE_EXTENSIONS, VIDEO_EXTENSIONS, extension_of, natural_cmp};

/// What an input path holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// A folder of image frames.
    Folder,
    /// One PNG/JPEG image (a single frame).
    Image,
    /// A video file, decoded by `ffmpeg`.
    Video,
}

/// Image formats that are not decoded as frames but that a folder of frames may hold by
/// mistake (an export in another format, a camera's raw files): a folder file with one of these
/// extensions is named in [`FolderListing::skipped`] instead of being left out silently.
pub const UNREAD_IMAGE_EXTENSIONS: &[&str] = &[
    "bmp", "dib", "tif", "tiff", "webp", "avif", "heic", "heif", "jxl", "jp2", "j2k", "jpx", "jpe",
    "jfif", "exr", "hdr", "tga", "ppm", "pgm", "pbm", "pnm", "pam", "pfm", "qoi", "ico", "dds",
    "psd", "xcf", "svg", "dng", "raw", "cr2", "cr3", "nef", "arw", "orf", "rw2", "raf", "srw",
    "pef",
];

/// The kind of a special file (not a regular file, not a folder), as a message names it.
fn special_kind(file_type: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if file_type.is_fifo() {
            return "named pipe (FIFO)";
        }
        if file_type.is_socket() {
            return "socket";
        }
        if file_type.is_char_device() {
            return "character device";
        }
        if file_type.is_block_device() {
            return "block device";
        }
    }
    let _ = file_type;
    "special file"
}

/// Refuse `path` unless it is a regular file (symbolic links followed), by its metadata alone:
/// nothing is opened. Every loader calls this before it opens a user's file, and before it
/// hands a video's path to `ffmpeg`.
pub fn check_regular_file(path: &Path) -> Result<(), FrameError> {
    let meta = metadata(path)?;
    if meta.is_file() {
        Ok(())
    } else if meta.is_dir() {
        Err(FrameError::Unreadable {
            path: path.to_path_buf(),
            reason: "is a folder, not a file".to_string(),
        })
    } else {
        Err(FrameError::SpecialFile {
            path: path.to_path_buf(),
            kind: special_kind(&meta.file_type()),
        })
    }
}

fn metadata(path: &Path) -> Result<std::fs::Metadata, FrameError> {
    std::fs::metadata(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            FrameError::NotFound(path.to_path_buf())
        } else {
            FrameError::Unreadable {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        }
    })
}

/// What `path` is: a folder, an image or a video (by its extension), decided from its metadata
/// without opening it. A path that is neither a folder nor a regular file is refused
/// ([`FrameError::SpecialFile`]), as is a regular file of another kind
/// ([`FrameError::UnsupportedFile`]).
pub fn input_kind(path: &Path) -> Result<InputKind, FrameError> {
    let meta = metadata(path)?;
    if meta.is_dir() {
        return Ok(InputKind::Folder);
    }
    check_regular_file(path)?;
    let ext = extension_of(path);
    match ext.as_deref() {
        Some(e) if IMAGE_EXTENSIONS.contains(&e) => Ok(InputKind::Image),
        Some(e) if VIDEO_EXTENSIONS.contains(&e) => Ok(InputKind::Video),
        _ => Err(FrameError::UnsupportedFile(path.to_path_buf())),
    }
}

/// Why a file of a folder is not read as a frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SkipReason {
    /// An image format that is not decoded (the lower-case extension, e.g. `bmp`).
    UnreadFormat(String),
    /// A video or animation (the extension): a folder's frames are still images.
    Video(String),
    /// Not a regular file: a FIFO, socket or device (its kind), which could block.
    NotRegular(&'static str),
    /// Its metadata cannot be read, e.g. a broken symbolic link (the error).
    Unreadable(String),
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SkipReason::UnreadFormat(ext) => match ext.as_str() {
                "tif" | "tiff" => write!(f, "TIFF is not read"),
                "jpe" | "jfif" => write!(f, "JPEG is read only as .jpg or .jpeg"),
                "dng" | "raw" | "cr2" | "cr3" | "nef" | "arw" | "orf" | "rw2" | "raf" | "srw"
                | "pef" => write!(f, "camera raw is not read"),
                _ => write!(f, "{} is not read", ext.to_uppercase()),
            },
            SkipReason::Video(_) => write!(f, "a video, not a frame"),
            SkipReason::NotRegular(kind) => write!(f, "a {kind}"),
            SkipReason::Unreadable(e) => write!(f, "unreadable: {e}"),
        }
    }
}

/// A file of a folder that looks like an image or video but is not read as a frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedFile {
    /// The file.
    pub path: PathBuf,
    /// Why it is not read.
    pub reason: SkipReason,
}

/// A jump in the frame numbers of consecutive frame files (same name apart from the number):
/// the files between are missing, yet the two frames are read one frame interval apart.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NumberGap {
    /// The frame before the gap.
    pub before: PathBuf,
    /// The frame after the gap.
    pub after: PathBuf,
    /// The number in the first name, as written (e.g. `0001`).
    pub from: String,
    /// The number in the second name, as written (e.g. `0004`).
    pub to: String,
    /// How many numbers are missing between them, at the folder's usual step.
    pub missing: u64,
}

/// The frames of a folder and what was left out of them ([`scan_folder`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FolderListing {
    /// The folder.
    pub dir: PathBuf,
    /// The frame files (PNG/JPEG, regular files, not hidden), in natural order of file name.
    pub frames: Vec<PathBuf>,
    /// Files with an image or video extension that are not read, in natural order. Hidden
    /// files (names starting with `.`, such as the `._name` files macOS writes beside every
    /// file it copies), folders and files with other extensions (`notes.txt`) are left out
    /// without a word: they are plainly not frames.
    pub skipped: Vec<SkippedFile>,
    /// The usual step between the frame numbers of consecutive frames (1 for `0001, 0002,
    /// …`); `None` when fewer than two consecutive frames share a name pattern.
    pub step: Option<u64>,
    /// Jumps larger than [`Self::step`] between consecutive frames.
    pub gaps: Vec<NumberGap>,
    /// Consecutive frames with the same number (`f1.png` and `f01.png`, `0001.png` and
    /// `0001.jpg`): both are read, one after the other.
    pub repeats: Vec<(PathBuf, PathBuf)>,
}

/// At most this many files or gaps are named in one warning; the rest are counted.
const NAMED_IN_WARNING: usize = 8;

impl FolderListing {
    /// The warnings a user should read about this folder (none for a clean one): the files not
    /// read, named with the reason and counted; the gaps and repeats in the frame numbers.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        let dir = self.dir.display();
        if !self.skipped.is_empty() {
            let n = self.skipped.len();
            let named: Vec<String> = self
                .skipped
                .iter()
                .take(NAMED_IN_WARNING)
                .map(|s| format!("{} ({})", file_name(&s.path), s.reason))
                .collect();
            out.push(format!(
                "warning: {n} file{s} of {dir} {are} not read as frames (only PNG and JPEG \
                 images are): {}{}; convert {them} to PNG or move {them} out of the folder",
                named.join(", "),
                more(n),
                s = plural(n),
                are = if n == 1 { "is" } else { "are" },
                them = if n == 1 { "it" } else { "them" },
            ));
        }
        if !self.gaps.is_empty() {
            let n = self.gaps.len();
            let missing: u64 = self.gaps.iter().map(|g| g.missing).sum();
            let named: Vec<String> = self
                .gaps
                .iter()
                .take(NAMED_IN_WARNING)
                .map(|g| {
                    format!(
                        "from {} to {} ({} missing)",
                        file_name(&g.before),
                        file_name(&g.after),
                        g.missing
                    )
                })
                .collect();
            out.push(format!(
                "warning: the frame numbers in {dir} have {n} gap{s} ({missing} frame{ms} \
                 missing): they jump {}{}; the frames on either side of a gap are read as \
                 consecutive, one frame interval apart",
                named.join(", "),
                more(n),
                s = plural(n),
                ms = plural(missing as usize),
            ));
        }
        if !self.repeats.is_empty() {
            let n = self.repeats.len();
            let named: Vec<String> = self
                .repeats
                .iter()
                .take(NAMED_IN_WARNING)
                .map(|(a, b)| format!("{} and {}", file_name(a), file_name(b)))
                .collect();
            out.push(format!(
                "warning: {n} frame number{s} of {dir} appear{v} twice: {}{}; both files are \
                 read, as consecutive frames",
                named.join(", "),
                more(n),
                s = plural(n),
                v = if n == 1 { "s" } else { "" },
            ));
        }
        out
    }
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

fn more(n: usize) -> String {
    if n > NAMED_IN_WARNING {
        format!(" and {} more", n - NAMED_IN_WARNING)
    } else {
        String::new()
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// List the frames of the folder `dir` (not recursing), the image-like files it does not read
/// and the gaps in the frame numbers ([`FolderListing`]). A folder without any frame is
/// [`FrameError::EmptyFolder`]; special files inside are never opened.
pub fn scan_folder(dir: &Path) -> Result<FolderListing, FrameError> {
    let unreadable = |e: std::io::Error| FrameError::Unreadable {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    };
    let mut frames = Vec::new();
    let mut skipped = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(unreadable)? {
        let entry = entry.map_err(unreadable)?;
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        let Some(ext) = extension_of(&path) else {
            continue;
        };
        let frame_like = IMAGE_EXTENSIONS.contains(&ext.as_str());
        let reason = if VIDEO_EXTENSIONS.contains(&ext.as_str()) {
            SkipReason::Video(ext)
        } else if UNREAD_IMAGE_EXTENSIONS.contains(&ext.as_str()) {
            SkipReason::UnreadFormat(ext)
        } else if !frame_like {
            continue;
        } else {
            // `metadata` follows links; `entry.file_type` would not.
            match std::fs::metadata(&path) {
                Ok(m) if m.is_file() => {
                    frames.push(path);
                    continue;
                }
                // A folder named `x.png` is not a file of the folder.
                Ok(m) if m.is_dir() => continue,
                Ok(m) => SkipReason::NotRegular(special_kind(&m.file_type())),
                Err(e) => SkipReason::Unreadable(e.to_string()),
            }
        };
        if std::fs::metadata(&path).is_ok_and(|m| m.is_dir()) {
            continue;
        }
        skipped.push(SkippedFile { path, reason });
    }
    if frames.is_empty() {
        return Err(FrameError::EmptyFolder(dir.to_path_buf()));
    }
    frames.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)));
    skipped.sort_by(|a, b| natural_cmp(&file_name(&a.path), &file_name(&b.path)));
    let numbering = numbering(&frames);
    Ok(FolderListing {
        dir: dir.to_path_buf(),
        frames,
        skipped,
        step: numbering.step,
        gaps: numbering.gaps,
        repeats: numbering.repeats,
    })
}

/// A file name split around its frame number: the last run of ASCII digits of the stem.
#[derive(Debug, PartialEq, Eq)]
struct Numbered<'a> {
    prefix: &'a str,
    digits: &'a str,
    suffix: &'a str,
    value: u64,
}

/// The frame number of a file name: its stem's last run of digits (`take2_0017.png` → 17 with
/// prefix `take2_`), or `None` when the stem has no digits or too many for a `u64`.
fn numbered(name: &str) -> Option<Numbered<'_>> {
    let stem = name.rsplit_once('.').map_or(name, |(s, _)| s);
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(u8::is_ascii_digit)? + 1;
    let start = bytes[..end]
        .iter()
        .rposition(|b| !b.is_ascii_digit())
        .map_or(0, |k| k + 1);
    let digits = &stem[start..end];
    Some(Numbered {
        prefix: &stem[..start],
        digits,
        suffix: &stem[end..],
        value: digits.parse().ok()?,
    })
}

struct Numbering {
    step: Option<u64>,
    gaps: Vec<NumberGap>,
    repeats: Vec<(PathBuf, PathBuf)>,
}

/// The gaps and repeats in the numbers of consecutive frames (natural order). Only neighbours
/// with the same name pattern (prefix and suffix around the number; the extension may differ)
/// are compared: `left_0009.png` then `right_0000.png` are two sequences, not a jump. The usual
/// step is the most common difference (the smaller on a tie), so frames exported as `0000,
/// 0002, 0004` have step 2 and no gaps; a jump is a difference larger than the step.
fn numbering(frames: &[PathBuf]) -> Numbering {
    let names: Vec<String> = frames.iter().map(|p| file_name(p)).collect();
    let numbers: Vec<Option<Numbered<'_>>> = names.iter().map(|n| numbered(n)).collect();
    // (index of the first of the pair, difference)
    let mut pairs = Vec::new();
    for (k, w) in numbers.windows(2).enumerate() {
        if let (Some(a), Some(b)) = (&w[0], &w[1])
            && a.prefix == b.prefix
            && a.suffix == b.suffix
            && b.value >= a.value
        {
            pairs.push((k, b.value - a.value));
        }
    }
    let mut counts = std::collections::BTreeMap::<u64, usize>::new();
    for &(_, d) in &pairs {
        if d > 0 {
            *counts.entry(d).or_default() += 1;
        }
    }
    // Most common difference; BTreeMap order makes the smaller win a tie.
    let step = counts
        .iter()
        .fold(None::<(u64, usize)>, |best, (&d, &c)| match best {
            Some((_, bc)) if bc >= c => best,
            _ => Some((d, c)),
        })
        .map(|(d, _)| d);
    let mut gaps = Vec::new();
    let mut repeats = Vec::new();
    for (k, d) in pairs {
        let (a, b) = (
            numbers[k].as_ref().map_or("", |n| n.digits),
            numbers[k + 1].as_ref().map_or("", |n| n.digits),
        );
        if d == 0 {
            repeats.push((frames[k].clone(), frames[k + 1].clone()));
        } else if let Some(s) = step
            && d > s
        {
            gaps.push(NumberGap {
                before: frames[k].clone(),
                after: frames[k + 1].clone(),
                from: a.to_string(),
                to: b.to_string(),
                missing: (d - 1) / s,
            });
        }
    }
    Numbering {
        step,
        gaps,
        repeats,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(paths: &[PathBuf]) -> Vec<String> {
        paths.iter().map(|p| file_name(p)).collect()
    }

    #[test]
    fn frame_numbers_are_the_last_digit_run_of_the_stem() {
        let n = numbered("take2_0017.png").unwrap();
        assert_eq!(
            (n.prefix, n.digits, n.suffix, n.value),
            ("take2_", "0017", "", 17)
        );
        let n = numbered("f12b.jpg").unwrap();
        assert_eq!(
            (n.prefix, n.digits, n.suffix, n.value),
            ("f", "12", "b", 12)
        );
        assert_eq!(numbered("frame.png"), None);
        // More digits than a u64 holds: no number, no gap check.
        assert_eq!(numbered("123456789012345678901234.png"), None);
    }

    #[test]
    fn gaps_and_repeats_are_found_at_the_usual_step() {
        let p = |names: &[&str]| -> Vec<PathBuf> { names.iter().map(PathBuf::from).collect() };
        let n = numbering(&p(&["0000.png", "0001.jpg", "0004.png", "0005.png"]));
        assert_eq!(n.step, Some(1));
        assert_eq!(n.gaps.len(), 1);
        let g = &n.gaps[0];
        assert_eq!(
            (g.from.as_str(), g.to.as_str(), g.missing),
            ("0001", "0004", 2)
        );
        // Exported every other frame: step 2, no gap; one jump of 6 misses two.
        let n = numbering(&p(&["f0.png", "f2.png", "f4.png", "f10.png", "f12.png"]));
        assert_eq!(n.step, Some(2));
        assert_eq!(n.gaps.len(), 1);
        assert_eq!(n.gaps[0].missing, 2);
        // Two sequences one after the other are not a jump; a repeat is named.
        let n = numbering(&p(&["a_0009.png", "b_0000.png", "b_0001.png", "b_01.jpg"]));
        assert!(n.gaps.is_empty());
        assert_eq!(n.repeats.len(), 1);
        // Names without numbers: nothing to say.
        let n = numbering(&p(&["sea.png", "sky.png"]));
        assert_eq!((n.step, n.gaps.len(), n.repeats.len()), (None, 0, 0));
    }

    #[test]
    fn a_folder_names_what_it_does_not_read() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "0000.png",
            "0001.jpg",
            "0002.bmp",
            "0003.TIF",
            "0004.png",
            "._0002.png",
            "notes.txt",
            "clip.mp4",
        ] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        std::fs::create_dir(dir.path().join("sub.png")).unwrap();
        let l = scan_folder(dir.path()).unwrap();
        assert_eq!(names(&l.frames), ["0000.png", "0001.jpg", "0004.png"]);
        let skipped: Vec<String> = l.skipped.iter().map(|s| file_name(&s.path)).collect();
        assert_eq!(skipped, ["0002.bmp", "0003.TIF", "clip.mp4"]);
        assert_eq!(l.skipped[1].reason, SkipReason::UnreadFormat("tif".into()));
        assert_eq!(l.gaps.len(), 1);
        let w = l.warnings().join("\n");
        assert!(
            w.contains("3 files of") && w.contains("0002.bmp (BMP is not read)"),
            "{w}"
        );
        assert!(
            w.contains("0003.TIF") && w.contains("clip.mp4 (a video"),
            "{w}"
        );
        assert!(w.contains("1 gap (2 frames missing)"), "{w}");
        assert!(w.contains("from 0001.jpg to 0004.png (2 missing)"), "{w}");
        assert!(!w.contains("notes.txt") && !w.contains("._0002"), "{w}");
    }

    #[test]
    fn gaps_follow_natural_order_and_a_clean_folder_says_nothing() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["f1.png", "f2.png", "f3.png", "f10.png", "readme.md"] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        let l = scan_folder(dir.path()).unwrap();
        assert_eq!(names(&l.frames), ["f1.png", "f2.png", "f3.png", "f10.png"]);
        assert_eq!(l.gaps.len(), 1, "3 → 10 is a jump");
        let clean = tempfile::tempdir().unwrap();
        for name in ["f1.png", "f2.png", "f3.png", "readme.md", ".DS_Store"] {
            std::fs::write(clean.path().join(name), b"x").unwrap();
        }
        assert!(scan_folder(clean.path()).unwrap().warnings().is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn special_files_are_refused_by_kind_without_opening() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("lone.png");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if !made.is_ok_and(|s| s.success()) {
            println!("SKIPPED: mkfifo did not run");
            return;
        }
        // Opening the FIFO would block this test forever: it must be refused first.
        let e = input_kind(&fifo).unwrap_err();
        assert!(matches!(e, FrameError::SpecialFile { .. }), "{e}");
        assert!(e.to_string().contains("named pipe (FIFO)"), "{e}");
        let e = input_kind(Path::new("/dev/null")).unwrap_err();
        assert!(e.to_string().contains("character device"), "{e}");
        // Inside a folder it is skipped and named.
        std::fs::write(dir.path().join("f0.png"), b"x").unwrap();
        let l = scan_folder(dir.path()).unwrap();
        assert_eq!(names(&l.frames), ["f0.png"]);
        assert_eq!(
            l.skipped[0].reason,
            SkipReason::NotRegular("named pipe (FIFO)")
        );
        assert!(matches!(
            input_kind(&dir.path().join("nope.png")),
            Err(FrameError::NotFound(_))
        ));
        assert_eq!(input_kind(dir.path()).unwrap(), InputKind::Folder);
    }
}
