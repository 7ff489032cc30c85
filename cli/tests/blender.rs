//! The exports land upright in Blender: a small demo result is meshed with the default axes,
//! then the surface OBJ, the surface PLY and the particle PLY are imported into Blender
//! headless (`blender -b`, Debian package `blender`) and their bounding boxes compared.
//! Without Blender the test prints a loud SKIPPED banner; with `FLUIDREC_REQUIRE_BLENDER=1`
//! (CI sets it) it fails instead.

use fluidrec::manifest::RunManifest;
use sfs::npy::read_npy_f32;
use std::path::{Path, PathBuf};
use std::process::Command;

fn blender() -> Option<PathBuf> {
    let path = std::env::var_os("FLUIDREC_BLENDER")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("blender"));
    Command::new(&path)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
        .then_some(path)
}

/// Missing Blender: SKIPPED loudly, or a failure when FLUIDREC_REQUIRE_BLENDER=1.
fn skip_or_fail(why: &str) {
    if std::env::var("FLUIDREC_REQUIRE_BLENDER").is_ok_and(|v| v == "1") {
        panic!("FLUIDREC_REQUIRE_BLENDER=1 but {why}");
    }
    eprintln!(
        "\n==================================================================\n\
         SKIPPED exports_land_upright_in_blender: {why}\n\
         (install: apt-get install -y blender, or set FLUIDREC_BLENDER)\n\
         ==================================================================\n"
    );
}

fn fluidrec(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(args)
        .arg("--quiet")
        .output()
        .expect("run fluidrec");
    assert!(
        out.status.success(),
        "fluidrec {args:?}: {}{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
}

#[derive(Debug)]
struct Bbox {
    file: String,
    importer: String,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Bbox {
    fn extent(&self, k: usize) -> f64 {
        self.hi[k] - self.lo[k]
    }
}

#[test]
fn exports_land_upright_in_blender() {
    let Some(blender) = blender() else {
        return skip_or_fail("blender is not on PATH (or FLUIDREC_BLENDER)");
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    fluidrec(&[
        "demo",
        "--out",
        &s(&out),
        "--frames",
        "2",
        "--size",
        "40x32",
        "--spacing",
        "0.025",
    ]);
    fluidrec(&["mesh", &s(&out)]);
    let m = RunManifest::read(&out).unwrap();
    let (width, height, depth, d) = (
        f64::from(m.domain.width),
        f64::from(m.domain.height),
        f64::from(m.domain.depth),
        f64::from(m.particles.spacing),
    );
    let files = [
        out.join("mesh/0001.obj"),
        out.join("mesh/0001.ply"),
        out.join("fluid/0001.ply"),
    ];
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/blender/import_bbox.py");
    let run = Command::new(&blender)
        .args([
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
        ])
        .arg(&script)
        .arg("--")
        .args(&files)
        .output()
        .expect("run blender");
    let text = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "blender failed:\n{text}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let boxes: Vec<Bbox> = text
        .lines()
        .filter_map(|l| l.strip_prefix("BBOX "))
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            let c: Vec<f64> = w[2..8].iter().map(|v| v.parse().unwrap()).collect();
            Bbox {
                file: w[0].into(),
                importer: w[1].into(),
                lo: [c[0], c[1], c[2]],
                hi: [c[3], c[4], c[5]],
            }
        })
        .collect();
    for l in text.lines().filter(|l| l.starts_with("BLENDER")) {
        eprintln!("{l}");
    }
    for b in &boxes {
        eprintln!(
            "{} via {}: x [{:.3}, {:.3}] y [{:.3}, {:.3}] z [{:.3}, {:.3}]",
            b.file, b.importer, b.lo[0], b.hi[0], b.lo[1], b.hi[1], b.lo[2], b.hi[2]
        );
    }
    for f in &files {
        assert!(
            boxes.iter().any(|b| Path::new(&b.file) == f),
            "{} was not imported:\n{text}",
            f.display()
        );
    }
    // Upright: z spans the water from the floor to the highest crest of the fluid's surface
    // map (within two spacings: the iso-surface wraps the particles), x and y span the frame
    // and at most the generator and extinction bands around it (the box is open at its sides).
    let (_, _, surface) = read_npy_f32(&out.join("surface/0001.npy")).unwrap();
    let crest = f64::from(
        surface
            .iter()
            .copied()
            .filter(|z| z.is_finite())
            .fold(f32::MIN, f32::max),
    );
    assert!(
        crest > depth,
        "surface map max {crest} below the depth {depth}"
    );
    let band = 10.0 * d;
    for b in &boxes {
        let what = format!("{} via {}: {b:?}", b.file, b.importer);
        assert!(
            b.extent(2) > depth - d && (b.extent(2) - crest).abs() < 2.0 * d,
            "z extent {:.3} is not floor to crest ({crest:.3}, depth {depth}): {what}",
            b.extent(2)
        );
        assert!(b.lo[2] > -d && b.lo[2] < d, "floor not at z = 0: {what}");
        for (k, frame) in [(0, width), (1, height)] {
            assert!(
                b.extent(k) > frame - d && b.extent(k) < frame + 2.0 * band,
                "extent {k} {:.3} is not the frame's {frame}: {what}",
                b.extent(k)
            );
        }
    }
    // All three imports agree within a spacing.
    for b in &boxes[1..] {
        for k in 0..3 {
            assert!(
                (b.lo[k] - boxes[0].lo[k]).abs() < d && (b.hi[k] - boxes[0].hi[k]).abs() < d,
                "{} via {} differs from {} via {} on axis {k}: {b:?} vs {:?}",
                b.file,
                b.importer,
                boxes[0].file,
                boxes[0].importer,
                boxes[0]
            );
        }
    }
}
