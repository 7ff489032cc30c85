//! Hostile input, round two (issue 34): frame inputs — special files, variable-rate video,
//! folders with skipped files or numbering gaps, damaged image headers.

#[allow(unused_imports)]
use crate::hostile::{BASE_CONFIG, RUN_CONFIG, hostile, refused, world};
use crate::hostile::{png_declaring, run_in};
use fluidrec::manifest::RunManifest;
use std::path::Path;
use std::process::Command;

/// Make a FIFO at `path`; false (and a SKIPPED line) when `mkfifo` does not run.
fn mkfifo(path: &Path) -> bool {
    let made = Command::new("mkfifo")
        .arg(path)
        .status()
        .is_ok_and(|s| s.success());
    if !made {
        println!("SKIPPED: mkfifo (coreutils) did not run");
    }
    made
}

use crate::common::ffmpeg;

#[test]
fn a_special_file_given_as_the_input_is_refused_unopened() {
    let w = world();
    // The FIFOs live under an output path of the contract, whose files it does not read
    // (reading a FIFO would block the check itself).
    let special = w.path().join("special");
    std::fs::create_dir(&special).unwrap();
    for name in ["lone.png", "lone.mp4"] {
        if !mkfifo(&special.join(name)) {
            return;
        }
        let input = format!("special/{name}");
        for cmd in ["reconstruct", "targets"] {
            // Before the fix this waited forever for a writer (the run's time cap fails it).
            refused(
                w.path(),
                &["o", "special"],
                &[cmd, &input, "--out", "o", "--config", "scene.toml"],
                &format!("{name} is a named pipe (FIFO), not a regular file"),
            );
            assert!(!w.path().join("o").exists());
        }
    }
    refused(
        w.path(),
        &["o", "special"],
        &[
            "targets",
            "/dev/zero",
            "--out",
            "o",
            "--config",
            "scene.toml",
        ],
        "/dev/zero is a character device",
    );
    // A FIFO among a folder's frames is skipped, and named.
    let frames = special.join("frames");
    crate::hostile::copy_dir(&w.path().join("frames"), &frames);
    assert!(mkfifo(&frames.join("f3.png")));
    let o = hostile(
        w.path(),
        &["o", "special"],
        &[
            "targets",
            "special/frames",
            "--out",
            "o",
            "--config",
            "scene.toml",
            "--no-previews",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(
        o.stderr.contains("f3.png (a named pipe (FIFO))"),
        "{}",
        o.stderr
    );
    assert_eq!(
        RunManifest::read(&w.path().join("o")).unwrap().frames.len(),
        3
    );
}

#[test]
fn a_variable_rate_video_is_refused_with_its_intervals() {
    let w = world();
    let vfr = w.path().join("vfr.mp4");
    // 8 frames at irregular times (intervals 40–280 ms, average 3.08 fps): ffmpeg's default
    // raw output made 98 frames of them, 90 copies at 25 fps.
    if !ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=40x32:rate=25",
        "-frames:v",
        "8",
        "-vf",
        "setpts='(N+N*N*0.5)/25/TB'",
        "-fps_mode",
        "passthrough",
        "-pix_fmt",
        "yuv420p",
        vfr.to_str().unwrap(),
    ]) {
        return;
    }
    for extra in [&[][..], &["--fps", "25"]] {
        let mut args = vec!["targets", "vfr.mp4", "--out", "o", "--config", "scene.toml"];
        args.extend_from_slice(extra);
        refused(w.path(), &["o"], &args, "vfr.mp4 has a variable frame rate");
        let o = run_in(w.path(), &args);
        for needle in ["frame intervals range from", "ms", "-fps_mode cfr -r"] {
            assert!(o.stderr.contains(needle), "{needle}: {}", o.stderr);
        }
        // Refused before any work: no memory estimate, no output.
        assert!(!o.stderr.contains("memory estimate"), "{}", o.stderr);
        assert!(!w.path().join("o").exists());
    }
    // The conversion the message proposes gives a video that is read.
    let cfr = w.path().join("cfr.mp4");
    assert!(ffmpeg(&[
        "-i",
        vfr.to_str().unwrap(),
        "-fps_mode",
        "cfr",
        "-r",
        "5",
        cfr.to_str().unwrap()
    ]));
    let o = hostile(
        w.path(),
        &["o"],
        &[
            "targets",
            "cfr.mp4",
            "--out",
            "o",
            "--config",
            "scene.toml",
            "--no-previews",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let m = RunManifest::read(&w.path().join("o")).unwrap();
    assert!(m.frames.iter().all(|f| f.input_file.is_none()));
}

/// `frames/` copied as `mixed/0000.png, 0001.png, 0002.bmp, 0003.tif, 0004.png` (the BMP and
/// TIFF are stand-ins: they are never decoded).
fn mixed_folder(world: &Path) {
    let mixed = world.join("mixed");
    std::fs::create_dir(&mixed).unwrap();
    let frames = world.join("frames");
    for (from, to) in [("f0", "0000"), ("f1", "0001"), ("f2", "0004")] {
        std::fs::copy(
            frames.join(format!("{from}.png")),
            mixed.join(format!("{to}.png")),
        )
        .unwrap();
    }
    std::fs::write(mixed.join("0002.bmp"), b"BM: not read").unwrap();
    std::fs::write(mixed.join("0003.tif"), b"II*: not read").unwrap();
    // Not frames, and plainly so: no word about them.
    std::fs::write(mixed.join("notes.txt"), b"shot at noon").unwrap();
    std::fs::write(mixed.join("._0000.png"), b"macOS resource fork").unwrap();
}

#[test]
fn a_folder_names_its_unread_files_and_numbering_gaps_and_records_its_frames() {
    let w = world();
    mixed_folder(w.path());
    let o = hostile(
        w.path(),
        &["o"],
        &[
            "targets",
            "mixed",
            "--out",
            "o",
            "--config",
            "scene.toml",
            "--no-previews",
        ],
    );
    // With --quiet (every hostile run has it) the warnings are still on stderr.
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    for needle in [
        "warning: 2 files of mixed are not read as frames",
        "0002.bmp (BMP is not read)",
        "0003.tif (TIFF is not read)",
        "frame numbers in mixed have 1 gap (2 frames missing)",
        "from 0001.png to 0004.png (2 missing)",
    ] {
        assert!(o.stderr.contains(needle), "{needle}: {}", o.stderr);
    }
    assert!(
        !o.stderr.contains("notes.txt") && !o.stderr.contains("._0000"),
        "{}",
        o.stderr
    );
    let files = |dir: &str| -> Vec<Option<String>> {
        RunManifest::read(&w.path().join(dir))
            .unwrap()
            .frames
            .into_iter()
            .map(|f| f.input_file)
            .collect()
    };
    let some = |names: &[&str]| -> Vec<Option<String>> {
        names.iter().map(|n| Some(n.to_string())).collect()
    };
    assert_eq!(files("o"), some(&["0000.png", "0001.png", "0004.png"]));
    // With a stride, the files actually read.
    let o = hostile(
        w.path(),
        &["s"],
        &[
            "targets",
            "mixed",
            "--out",
            "s",
            "--config",
            "scene.toml",
            "--no-previews",
            "--stride",
            "2",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert_eq!(files("s"), some(&["0000.png", "0004.png"]));
    // A single image records its name; a clean folder gives no warning.
    let o = hostile(
        w.path(),
        &["i"],
        &[
            "targets",
            "frames/f1.png",
            "--out",
            "i",
            "--config",
            "scene.toml",
            "--no-previews",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert_eq!(files("i"), some(&["f1.png"]));
    let o = hostile(
        w.path(),
        &["c"],
        &[
            "targets",
            "frames",
            "--out",
            "c",
            "--config",
            "scene.toml",
            "--no-previews",
        ],
    );
    assert!(!o.stderr.contains("warning: "), "{}", o.stderr);
    assert_eq!(files("c"), some(&["f0.png", "f1.png", "f2.png"]));
}

#[test]
fn a_folders_warnings_reach_the_preview_page() {
    let w = world();
    mixed_folder(w.path());
    let o = hostile(
        w.path(),
        &["o"],
        &[
            "reconstruct",
            "mixed",
            "--out",
            "o",
            "--config",
            "scene.toml",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let page = std::fs::read_to_string(w.path().join("o/preview/index.html")).unwrap();
    assert!(
        page.contains("0002.bmp") && page.contains("from 0001.png to 0004.png"),
        "the preview page does not show the folder's warnings"
    );
}

#[test]
fn older_run_json_without_frame_files_still_reads() {
    let w = world();
    let result = w.path().join("result");
    let path = result.join("run.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(v["frames"][2]["input_file"], "f2.png");
    for f in v["frames"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("input_file");
    }
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let m = RunManifest::read(&result).unwrap();
    assert!(m.frames.iter().all(|f| f.input_file.is_none()));
}

#[test]
fn an_image_header_declaring_a_huge_size_is_named() {
    let w = world();
    std::fs::write(w.path().join("big.png"), png_declaring(100_000, 100_000)).unwrap();
    for extra in [&[][..], &["--allow-large", "--downscale", "16"]] {
        let mut args = vec![
            "reconstruct",
            "big.png",
            "--out",
            "o",
            "--config",
            "scene.toml",
        ];
        args.extend_from_slice(extra);
        refused(
            w.path(),
            &["o"],
            &args,
            "big.png: it declares 100000×100000 pixels (10.0 Gpx)",
        );
        let o = run_in(w.path(), &args);
        assert!(
            o.stderr.contains("damaged") && o.stderr.contains("too large"),
            "{}",
            o.stderr
        );
        assert!(!o.stderr.contains("Memory limit exceeded"), "{}", o.stderr);
    }
    // Within the decoder's limit, but with the data of a 4×4 image: damaged, with its size.
    std::fs::write(w.path().join("short.png"), png_declaring(2000, 1500)).unwrap();
    refused(
        w.path(),
        &["o"],
        &[
            "targets",
            "short.png",
            "--out",
            "o",
            "--config",
            "scene.toml",
        ],
        "declares 2000×1500 pixels, 3.0 Mpx: the file is damaged or truncated",
    );
    // Among a folder's frames: the frame is named.
    std::fs::write(
        w.path().join("frames/f3.png"),
        png_declaring(100_000, 100_000),
    )
    .unwrap();
    refused(
        w.path(),
        &["o"],
        &["targets", "frames", "--out", "o", "--config", "scene.toml"],
        "f3.png: it declares 100000×100000 pixels",
    );
}
