//! The stage crates alone give what the binary gives (issue 30): guiding's example `targets`
//! (built with these tests as `crate_targets`) against `fluidrec targets` on the same frames,
//! byte for byte.

use sfs::synthetic::SyntheticVideo;
use std::path::Path;
use std::process::Command;

/// Every file under `a/kind` and `b/kind`: the same names and the same bytes.
fn assert_same_files(a: &Path, b: &Path, kind: &str, count: usize) {
    let names = |dir: &Path| {
        let mut n: Vec<_> = std::fs::read_dir(dir.join(kind))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        n.sort();
        n
    };
    let (na, nb) = (names(a), names(b));
    assert_eq!(na, nb, "{kind}/ holds different files");
    assert_eq!(na.len(), count, "{kind}/ holds {} files", na.len());
    for name in &na {
        let (fa, fb) = (a.join(kind).join(name), b.join(kind).join(name));
        assert!(
            std::fs::read(&fa).unwrap() == std::fs::read(&fb).unwrap(),
            "{} and {} differ",
            fa.display(),
            fb.display()
        );
    }
}

/// guiding's example `targets`, built with these tests as `crate_targets`, checked to be newer
/// than its source.
fn example() -> std::path::PathBuf {
    let bin = Path::new(env!("CARGO_BIN_EXE_fluidrec"));
    let example = bin
        .parent()
        .unwrap()
        .join("examples")
        .join(format!("crate_targets{}", std::env::consts::EXE_SUFFIX));
    // `cargo test` builds the package's examples unless a target filter (`--test lib`) is
    // given; a binary older than its source would compare yesterday's example.
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../guiding/examples/targets.rs");
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    assert!(
        example.exists() && modified(&example) >= modified(&source),
        "{} is missing or older than {}: `cargo test -p fluidrec` (no --test filter) builds it",
        example.display(),
        source.display()
    );
    example
}

/// `fluidrec COMMAND` and the example (with `mode`, if any) on the same `frames` of 64×48:
/// the same files under each of `kinds`.
fn compare(command: &str, mode: Option<&str>, frames: usize, kinds: &[&str]) {
    let (bin, example) = (Path::new(env!("CARGO_BIN_EXE_fluidrec")), example());
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("frames");
    std::fs::create_dir(&dir).unwrap();
    let video = SyntheticVideo {
        cols: 64,
        rows: 48,
        frames,
        ..SyntheticVideo::default()
    };
    for k in 0..video.frames {
        sfs::save_png(&video.frame(k), &dir.join(format!("{k:04}.png"))).unwrap();
    }
    let l = video.light.direction();
    let light = format!("{},{},{}", l[0], l[1], l[2]);
    let (cli, lib) = (root.path().join("cli"), root.path().join("lib"));
    let status = Command::new(bin)
        .arg(command)
        .arg(&dir)
        .args(["--light", &light, "--no-previews", "--quiet", "--out"])
        .arg(&cli)
        .status()
        .unwrap();
    assert!(status.success());
    let status = Command::new(&example)
        .arg(&dir)
        .arg(&lib)
        .arg(&light)
        .args(mode)
        .status()
        .unwrap();
    assert!(status.success());
    for kind in kinds {
        assert_same_files(&cli, &lib, kind, video.frames);
    }
}

/// The example is short enough to read as the crates' documentation (issue 30: under 60
/// lines, so that the crates' own calls carry the pipeline's rules).
#[test]
fn the_guiding_example_is_under_60_lines() {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../guiding/examples/targets.rs");
    let lines = std::fs::read_to_string(&source).unwrap().lines().count();
    assert!(lines < 60, "{} has {lines} lines", source.display());
}

#[test]
fn the_guiding_example_reproduces_fluidrec_targets_byte_for_byte() {
    // More frames than the pipeline's window (16), so that the window's seam is crossed.
    compare("targets", None, 20, &["heights", "targets"]);
}

#[test]
fn the_guiding_example_reproduces_the_guided_fluid_of_fluidrec_reconstruct_byte_for_byte() {
    compare(
        "reconstruct",
        Some("fluid"),
        4,
        &["heights", "targets", "fluid", "surface"],
    );
}
