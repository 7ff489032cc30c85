//! Frames in: folders in natural order, single images, videos through ffmpeg, and every error
//! path naming its problem.

use std::path::Path;
use std::process::Command;

use image::{GrayImage, Luma, Rgb, RgbImage};
use sfs::transfer::TransferSource;
use sfs::{FrameError, FrameSelection, Transfer, TransferChoice, load_frames, load_frames_with};

/// Load with the stored values taken as linear (the codes themselves).
fn load_codes(path: &Path, sel: &FrameSelection) -> Vec<sfs::Frame> {
    load_frames_with(path, sel, TransferChoice::Fixed(Transfer::Linear))
        .unwrap()
        .0
}

fn write_gray(path: &Path, w: u32, h: u32, value: u8) {
    GrayImage::from_pixel(w, h, Luma([value]))
        .save(path)
        .unwrap();
}

#[test]
fn folder_is_read_in_natural_order_with_selection() {
    let dir = tempfile::tempdir().unwrap();
    // Values encode the frame number; names sort wrongly in plain lexical order.
    for i in [1u8, 2, 10, 11, 3] {
        write_gray(&dir.path().join(format!("frame{i}.png")), 8, 6, i * 10);
    }
    std::fs::write(dir.path().join("notes.txt"), "ignored").unwrap();
    let frames = load_codes(dir.path(), &FrameSelection::default());
    let values: Vec<u8> = frames
        .iter()
        .map(|f| (f.data[0] * 255.0).round() as u8)
        .collect();
    assert_eq!(values, vec![10, 20, 30, 100, 110]);
    assert!(
        frames
            .iter()
            .all(|f| f.width == 8 && f.height == 6 && f.is_consistent())
    );
    let sel = FrameSelection {
        start: 1,
        end: Some(5),
        step: 2,
    };
    let values: Vec<u8> = load_codes(dir.path(), &sel)
        .iter()
        .map(|f| (f.data[0] * 255.0).round() as u8)
        .collect();
    assert_eq!(values, vec![20, 100]);
}

#[test]
fn single_colour_jpeg_becomes_luminance() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("one.JPG");
    RgbImage::from_pixel(16, 12, Rgb([255, 0, 0]))
        .save_with_format(&path, image::ImageFormat::Jpeg)
        .unwrap();
    let frames = load_frames(&path, &FrameSelection::default()).unwrap();
    assert_eq!(frames.len(), 1);
    let f = &frames[0];
    assert_eq!((f.width, f.height), (16, 12));
    // Pure red has a luminance well below white and above black (Rec. 709: 0.2126).
    let m = f.mean();
    assert!((0.1..0.4).contains(&m), "{m}");
}

#[test]
fn error_paths_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let e = load_frames(&missing, &FrameSelection::default()).unwrap_err();
    assert!(
        matches!(e, FrameError::NotFound(_)) && e.to_string().contains("nope"),
        "{e}"
    );

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    std::fs::write(empty.join("readme.txt"), "no images").unwrap();
    let e = load_frames(&empty, &FrameSelection::default()).unwrap_err();
    assert!(
        e.to_string().contains("empty") && e.to_string().contains("no PNG"),
        "{e}"
    );

    let bad = dir.path().join("bad");
    std::fs::create_dir(&bad).unwrap();
    write_gray(&bad.join("a1.png"), 8, 6, 10);
    std::fs::write(bad.join("a2.png"), b"this is not a png").unwrap();
    let e = load_frames(&bad, &FrameSelection::default()).unwrap_err();
    assert!(matches!(e, FrameError::Unreadable { .. }), "{e}");
    assert!(e.to_string().contains("a2.png"), "{e}");

    let mixed = dir.path().join("mixed");
    std::fs::create_dir(&mixed).unwrap();
    write_gray(&mixed.join("f1.png"), 8, 6, 10);
    write_gray(&mixed.join("f2.png"), 8, 6, 10);
    write_gray(&mixed.join("f3.png"), 9, 6, 10);
    write_gray(&mixed.join("f4.png"), 7, 6, 10);
    let e = load_frames(&mixed, &FrameSelection::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("f3.png") && msg.contains("9×6") && msg.contains("8×6"),
        "{msg}"
    );

    let tiny = dir.path().join("tiny.png");
    write_gray(&tiny, 2, 5, 10);
    let e = load_frames(&tiny, &FrameSelection::default()).unwrap_err();
    assert!(
        e.to_string().contains("tiny.png") && e.to_string().contains("too small"),
        "{e}"
    );

    let other = dir.path().join("data.csv");
    std::fs::write(&other, "1,2").unwrap();
    let e = load_frames(&other, &FrameSelection::default()).unwrap_err();
    assert!(
        e.to_string().contains("data.csv") && e.to_string().contains("not a supported"),
        "{e}"
    );

    let one = dir.path().join("one.png");
    write_gray(&one, 8, 6, 10);
    let sel = FrameSelection {
        start: 3,
        ..FrameSelection::default()
    };
    let e = load_frames(&one, &sel).unwrap_err();
    assert!(e.to_string().contains("keeps no frame"), "{e}");
}

/// Whether ffmpeg and ffprobe run; without them a video test prints SKIPPED, or fails when
/// `FLUIDREC_REQUIRE_FFMPEG=1` (as `.ci/run` sets).
fn ffmpeg_available() -> bool {
    let ok = |p: &str| {
        Command::new(p)
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let available = ok("ffmpeg") && ok("ffprobe");
    if !available {
        assert!(
            std::env::var("FLUIDREC_REQUIRE_FFMPEG").is_err(),
            "FLUIDREC_REQUIRE_FFMPEG is set but ffmpeg or ffprobe does not run"
        );
        println!("SKIPPED: ffmpeg not installed (apt-get install ffmpeg)");
    }
    available
}

#[test]
fn video_frames_come_through_ffmpeg() {
    if !ffmpeg_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip.mp4");
    let status = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-nostdin",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=64x48:rate=10",
        ])
        .args(["-t", "1", "-pix_fmt", "yuv420p"])
        .arg(&clip)
        .status()
        .unwrap();
    assert!(status.success());
    let frames = load_frames(&clip, &FrameSelection::default()).unwrap();
    assert_eq!(frames.len(), 10);
    assert!(
        frames
            .iter()
            .all(|f| f.width == 64 && f.height == 48 && f.is_consistent())
    );
    // testsrc moves: consecutive frames differ; values are luminance in [0, 1].
    assert_ne!(frames[0].data, frames[1].data);
    assert!(frames[0].data.iter().all(|v| (0.0..=1.0).contains(v)));
    let sel = FrameSelection {
        start: 2,
        end: Some(9),
        step: 3,
    };
    let picked = load_frames(&clip, &sel).unwrap();
    assert_eq!(picked.len(), 3);
    assert_eq!(picked[0].data, frames[2].data);
    assert_eq!(picked[2].data, frames[8].data);
    // Streaming: stop after the first frame without reading the rest.
    let mut reader = sfs::FrameReader::open(&clip, &FrameSelection::default()).unwrap();
    assert_eq!(reader.size(), Some((64, 48)));
    assert_eq!(reader.next().unwrap().unwrap().data, frames[0].data);
}

#[test]
fn a_phone_video_filmed_upright_comes_out_upright() {
    if !ffmpeg_available() {
        return;
    }
    // A phone stores a portrait video's frames on their side with a ±90° display rotation,
    // which ffmpeg applies: the frames are 48 × 64, the stored ones turned a quarter. (The
    // `rotate=90` tag becomes a display matrix of +90°, counter-clockwise; an upright iPhone
    // video has −90°, clockwise.)
    let dir = tempfile::tempdir().unwrap();
    let (plain, turned) = (dir.path().join("plain.mp4"), dir.path().join("turned.mp4"));
    let ffmpeg = |args: &[&str]| {
        let status = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin"])
            .args(args)
            .status()
            .unwrap();
        assert!(status.success(), "ffmpeg {args:?}");
    };
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=10",
        "-t",
        "0.3",
        "-pix_fmt",
        "yuv420p",
        plain.to_str().unwrap(),
    ]);
    ffmpeg(&[
        "-i",
        plain.to_str().unwrap(),
        "-c",
        "copy",
        "-metadata:s:v:0",
        "rotate=90",
        turned.to_str().unwrap(),
    ]);
    let stored = load_frames(&plain, &FrameSelection::default()).unwrap();
    let upright = load_frames(&turned, &FrameSelection::default()).unwrap();
    assert_eq!(upright.len(), stored.len());
    let reader = sfs::FrameReader::open(&turned, &FrameSelection::default()).unwrap();
    assert_eq!(reader.size(), Some((48, 64)));
    for (u, s) in upright.iter().zip(&stored) {
        assert_eq!((u.width, u.height), (48, 64));
        let (mut clockwise, mut counter) = (0.0f32, 0.0f32);
        for r in 0..64 {
            for c in 0..48 {
                clockwise = clockwise.max((u.get(c, r) - s.get(r, 47 - c)).abs());
                counter = counter.max((u.get(c, r) - s.get(63 - r, c)).abs());
            }
        }
        assert!(
            counter < 1e-6,
            "counter-clockwise {counter}, clockwise {clockwise}"
        );
    }
}

#[test]
fn a_video_is_decoded_with_the_transfer_its_stream_declares() {
    if !ffmpeg_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let encode = |name: &str, args: &[&str]| {
        let path = dir.path().join(name);
        let status = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-f", "lavfi", "-i"])
            .args(["testsrc=size=64x48:rate=10", "-t", "0.3", "-c:v", "libx264"])
            .args(args)
            .arg(&path)
            .status()
            .unwrap();
        assert!(status.success(), "{name}");
        path
    };
    let sdr = encode("sdr.mp4", &["-pix_fmt", "yuv420p", "-color_trc", "bt709"]);
    let hlg = encode(
        "hlg.mp4",
        &[
            "-pix_fmt",
            "yuv420p10le",
            "-x264-params",
            "transfer=arib-std-b67:colorprim=bt2020:colormatrix=bt2020nc",
        ],
    );
    let untagged = encode("untagged.mp4", &["-pix_fmt", "yuv420p"]);
    for (path, curve, source) in [
        (&sdr, Transfer::Bt709, TransferSource::Metadata),
        (&hlg, Transfer::Hlg, TransferSource::Metadata),
        (&untagged, Transfer::Srgb, TransferSource::Default),
    ] {
        let reader = sfs::FrameReader::open(path, &FrameSelection::default()).unwrap();
        let d = reader.transfer();
        assert_eq!(
            (d.transfer, d.source),
            (curve, source),
            "{}: {d:?}",
            path.display()
        );
        assert_eq!(sfs::video_frame_rate(path).unwrap(), Some(10.0));
    }
    // Folders and images carry no rate.
    assert_eq!(sfs::video_frame_rate(dir.path()).unwrap(), None);
    let still = dir.path().join("still.png");
    sfs::save_png(&sfs::Frame::filled(8, 8, 0.5), &still).unwrap();
    assert_eq!(sfs::video_frame_rate(&still).unwrap(), None);
}

#[test]
fn broken_video_names_the_file() {
    if !ffmpeg_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("broken.mp4");
    std::fs::write(&clip, b"definitely not an mp4 file").unwrap();
    let e = load_frames(&clip, &FrameSelection::default()).unwrap_err();
    assert!(matches!(e, FrameError::Video { .. }), "{e}");
    assert!(e.to_string().contains("broken.mp4"), "{e}");
}

#[test]
fn saved_frames_read_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..12 {
        let f = sfs::Frame::from_fn(10, 7, |c, r| ((c + r + i) % 5) as f32 / 4.0);
        sfs::save_png(&f, &dir.path().join(format!("render_{i}.png"))).unwrap();
    }
    let frames = load_frames(dir.path(), &FrameSelection::default()).unwrap();
    assert_eq!(frames.len(), 12);
    for (i, f) in frames.iter().enumerate() {
        let expected = sfs::Frame::from_fn(10, 7, |c, r| ((c + r + i) % 5) as f32 / 4.0);
        assert_eq!((f.width, f.height), (10, 7));
        // 8-bit quantisation: within half a grey level.
        for (a, b) in f.data.iter().zip(&expected.data) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6, "frame {i}: {a} vs {b}");
        }
    }
}

/// Run ffmpeg with `args` after `-v error -nostdin -y`, asserting success.
fn ffmpeg(args: &[&str]) {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y"])
        .args(args)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg {args:?}");
}

/// The 8-bit gray bytes ffmpeg's default command (no `-fps_mode`) gives for `path`: what the
/// reader delivered before it passed every frame through.
fn default_ffmpeg_gray(path: &Path) -> Vec<u8> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-f", "rawvideo", "-pix_fmt", "gray", "-"])
        .output()
        .unwrap();
    assert!(out.status.success());
    out.stdout
}

#[test]
fn a_variable_rate_video_is_refused_with_its_intervals() {
    if !ffmpeg_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("vfr.mp4");
    // 8 frames at t ≈ (k + k²/2) / 25 s (the muxer rounds them: intervals of 40 to 280 ms,
    // avg rate ≈ 3 fps); ffmpeg's default raw output pads them to 25 fps with copies.
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=64x48:rate=25",
        "-frames:v",
        "8",
        "-vf",
        "setpts='(N+N*N*0.5)/25/TB'",
        "-fps_mode",
        "passthrough",
        "-pix_fmt",
        "yuv420p",
        clip.to_str().unwrap(),
    ]);
    assert!(
        default_ffmpeg_gray(&clip).len() > 8 * 64 * 48,
        "ffmpeg pads by default"
    );
    let timing = sfs::frame::video_timing(&clip).unwrap().unwrap();
    assert_eq!(timing.intervals, 7);
    assert!(!timing.is_regular(), "{timing:?}");
    assert!(timing.min < 0.05 && timing.max > 0.25, "{timing:?}");
    for e in [
        load_frames(&clip, &FrameSelection::default()).unwrap_err(),
        sfs::video_frame_rate(&clip).unwrap_err(),
    ] {
        let msg = e.to_string();
        assert!(matches!(e, FrameError::VariableFrameRate { .. }), "{msg}");
        assert!(
            msg.contains("vfr.mp4")
                && msg.contains("variable frame rate")
                && msg.contains(&format!(
                    "range from {:.1} to {:.1} ms",
                    timing.min * 1e3,
                    timing.max * 1e3
                ))
                && msg.contains("-fps_mode cfr -r"),
            "{msg}"
        );
    }
}

#[test]
fn constant_rate_videos_read_the_same_frames_as_before() {
    if !ffmpeg_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Containers with different time bases: mp4 (1/12800 at 25 fps, B-frames), Matroska
    // (1 ms: 29.97 fps alternates 33 and 34 ms), GIF (10 ms), AVI (one frame per tick).
    for (name, rate) in [
        ("c.mp4", "25"),
        ("c.mkv", "30000/1001"),
        ("c.gif", "10"),
        ("c.avi", "24"),
    ] {
        let clip = dir.path().join(name);
        ffmpeg(&[
            "-f",
            "lavfi",
            "-i",
            &format!("testsrc=size=32x24:rate={rate}"),
            "-frames:v",
            "30",
            "-pix_fmt",
            if name.ends_with("gif") {
                "rgb8"
            } else {
                "yuv420p"
            },
            clip.to_str().unwrap(),
        ]);
        let timing = sfs::frame::video_timing(&clip).unwrap().unwrap();
        assert!(timing.is_regular(), "{name}: {timing:?}");
        let frames = load_codes(&clip, &FrameSelection::default());
        let before = default_ffmpeg_gray(&clip);
        assert_eq!(frames.len(), 30, "{name}");
        assert_eq!(frames.len() * 32 * 24, before.len(), "{name}");
        let codes: Vec<u8> = frames
            .iter()
            .flat_map(|f| f.data.iter().map(|&v| (v * 255.0).round() as u8))
            .collect();
        assert_eq!(codes, before, "{name}");
    }
}

#[cfg(unix)]
#[test]
fn special_files_given_as_input_are_refused_unopened() {
    // Opening a FIFO blocks until a writer comes (none does): a regression fails here after
    // 30 s instead of hanging the test run.
    let (done, finished) = std::sync::mpsc::channel();
    let check = std::thread::spawn(move || {
        refuse_special_files();
        let _ = done.send(());
    });
    if let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
        finished.recv_timeout(std::time::Duration::from_secs(30))
    {
        panic!("a loader opened a FIFO and blocked");
    }
    if let Err(panic) = check.join() {
        std::panic::resume_unwind(panic);
    }
}

#[cfg(unix)]
fn refuse_special_files() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["lone.png", "lone.mp4"] {
        let fifo = dir.path().join(name);
        if !Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success())
        {
            println!("SKIPPED: mkfifo did not run");
            return;
        }
        // Each would block forever if it opened the FIFO (no writer ever comes).
        let e = load_frames(&fifo, &FrameSelection::default()).unwrap_err();
        assert!(matches!(e, FrameError::SpecialFile { .. }), "{e}");
        assert!(
            e.to_string().contains(name) && e.to_string().contains("named pipe (FIFO)"),
            "{e}"
        );
        for e in [
            sfs::load_image(&fifo).map(|_| ()).unwrap_err(),
            sfs::video_frame_rate(&fifo).map(|_| ()).unwrap_err(),
            sfs::frame::video_timing(&fifo).map(|_| ()).unwrap_err(),
            sfs::frame::image_transfer(&fifo, TransferChoice::Auto)
                .map(|_| ())
                .unwrap_err(),
        ] {
            assert!(matches!(e, FrameError::SpecialFile { .. }), "{e}");
        }
    }
    let e = load_frames(Path::new("/dev/zero"), &FrameSelection::default()).unwrap_err();
    assert!(e.to_string().contains("character device"), "{e}");
}

#[test]
fn an_image_header_declaring_a_huge_size_is_named() {
    let dir = tempfile::tempdir().unwrap();
    // A valid 4×4 PNG with its IHDR patched to 100000×100000, CRC recomputed.
    let mut bytes = Vec::new();
    GrayImage::new(4, 4)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    let patch = |bytes: &mut Vec<u8>, w: u32, h: u32| {
        bytes[16..20].copy_from_slice(&w.to_be_bytes());
        bytes[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = png_crc(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    };
    let big = dir.path().join("big.png");
    patch(&mut bytes, 100_000, 100_000);
    std::fs::write(&big, &bytes).unwrap();
    let e = load_frames(&big, &FrameSelection::default()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FrameError::ImageTooLarge { .. }), "{msg}");
    assert!(
        msg.contains("big.png")
            && msg.contains("declares 100000×100000 pixels (10.0 Gpx)")
            && msg.contains("damaged")
            && msg.contains("too large"),
        "{msg}"
    );
    // Within the limit but its data is that of 4×4: damaged, with the declared size.
    let short = dir.path().join("short.png");
    patch(&mut bytes, 2000, 1500);
    std::fs::write(&short, &bytes).unwrap();
    let e = load_frames(&short, &FrameSelection::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("short.png")
            && msg.contains("declares 2000×1500 pixels, 3.0 Mpx")
            && msg.contains("damaged or truncated"),
        "{msg}"
    );
    // In a folder the same: the frame is named.
    let folder = dir.path().join("frames");
    std::fs::create_dir(&folder).unwrap();
    write_gray(&folder.join("f0.png"), 8, 6, 10);
    std::fs::copy(&big, folder.join("f1.png")).unwrap();
    let e = load_frames(&folder, &FrameSelection::default()).unwrap_err();
    assert!(
        e.to_string().contains("f1.png") && e.to_string().contains("10.0 Gpx"),
        "{e}"
    );
}

/// The CRC-32 of a PNG chunk (type and data).
fn png_crc(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn a_folder_reports_skipped_files_and_numbering_gaps() {
    let dir = tempfile::tempdir().unwrap();
    for (k, name) in ["0000.png", "0001.jpg", "0002.bmp", "0003.tif", "0004.png"]
        .iter()
        .enumerate()
    {
        let path = dir.path().join(name);
        if name.ends_with("png") || name.ends_with("jpg") {
            write_gray(&path, 8, 6, 10 * k as u8 + 10);
        } else {
            // Never decoded (this build of `image` has no BMP or TIFF decoder).
            std::fs::write(&path, b"BM or II*: not read").unwrap();
        }
    }
    let listing = sfs::scan_folder(dir.path()).unwrap();
    let names: Vec<String> = listing
        .frames
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["0000.png", "0001.jpg", "0004.png"]);
    assert_eq!(listing.skipped.len(), 2);
    assert_eq!(listing.gaps.len(), 1);
    assert_eq!(listing.gaps[0].missing, 2);
    let warnings = listing.warnings().join("\n");
    assert!(
        warnings.contains("2 files of")
            && warnings.contains("0002.bmp (BMP is not read)")
            && warnings.contains("0003.tif (TIFF is not read)")
            && warnings.contains("from 0001.jpg to 0004.png (2 missing)"),
        "{warnings}"
    );
    // The reader reads exactly the listed frames.
    assert_eq!(load_codes(dir.path(), &FrameSelection::default()).len(), 3);
}
