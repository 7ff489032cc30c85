//! Hostile input through every command: random and adversarial frames, PLY files, `run.json`
//! files, configs, obstacle files and parameter values. Every run must end with exit code 0,
//! 1 or 2 — never a panic (101), an abort (134) or a signal — with a message on stderr when
//! it fails, change no file outside its own output folder, stay under an address-space cap
//! (`prlimit --as`) and a wall-time cap.
//!
//! The fixtures are one tiny result folder made once (`targets` + `reconstruct` of a 40×32 ×
//! 3-frame rendered video); every case works on its own copy.

use proptest::prelude::*;
use sph_core::Vec3;
use sph_core::ply::{PlyParticles, read_ply, write_ply};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Address-space cap of every run (bytes). Virtual, not resident: thread stacks and malloc
/// arenas count, so it is well above what the runs touch, and far below the 16 GB an
/// unchecked allocation asked for.
const MEMORY_CAP: u64 = 3 << 30;

/// `simulate` of the fixture's targets with the obstacles of `o.toml`.
pub(crate) const SIMULATE_WITH_OBSTACLES: &[&str] = &[
    "simulate",
    "--targets",
    "targets",
    "--out",
    "out",
    "--obstacles",
    "o.toml",
    "--no-previews",
];

/// Wall-time cap of every run.
const TIME_CAP: Duration = Duration::from_secs(90);

/// How a run ended.
#[derive(Debug)]
pub(crate) struct Outcome {
    pub(crate) code: Option<i32>,
    pub(crate) stderr: String,
    pub(crate) elapsed: Duration,
}

/// Run the binary under `prlimit --as` in `cwd` with a time cap.
pub(crate) fn run_in(cwd: &Path, args: &[&str]) -> Outcome {
    let start = Instant::now();
    let mut child = Command::new("prlimit")
        .arg(format!("--as={MEMORY_CAP}"))
        .arg("--")
        .arg(env!("CARGO_BIN_EXE_fluidrec"))
        .args(args)
        .arg("--quiet")
        .current_dir(cwd)
        // Two malloc arenas: the address-space cap then measures allocations, not the 64 MiB
        // reservation glibc makes per thread.
        .env("MALLOC_ARENA_MAX", "2")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("prlimit (util-linux) runs the binary");
    let mut stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stderr, &mut s).ok();
        s
    });
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > TIME_CAP {
            child.kill().ok();
            child.wait().ok();
            panic!("fluidrec {args:?} ran longer than {TIME_CAP:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Outcome {
        code: status.code(),
        stderr: reader.join().unwrap(),
        elapsed: start.elapsed(),
    }
}

/// Every file under `root` except under `skip` (the run's own output), with a hash of its
/// bytes.
pub(crate) fn tree(root: &Path, skip: &[PathBuf]) -> BTreeMap<PathBuf, u64> {
    use std::hash::{Hash, Hasher};
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let path = e.unwrap().path();
            if skip.iter().any(|s| path.starts_with(s)) {
                continue;
            }
            let meta = std::fs::symlink_metadata(&path).unwrap();
            if meta.is_dir() {
                stack.push(path.clone());
                out.insert(path, 0);
            } else {
                let mut h = std::collections::hash_map::DefaultHasher::new();
                std::fs::read(&path).unwrap_or_default().hash(&mut h);
                out.insert(path, h.finish());
            }
        }
    }
    out
}

/// Run `args` in `world` and check the contract: no crash, a message when it fails, nothing
/// outside `outputs` changed, within the caps. Returns the outcome.
pub(crate) fn hostile(world: &Path, outputs: &[&str], args: &[&str]) -> Outcome {
    let skip: Vec<PathBuf> = outputs.iter().map(|o| world.join(o)).collect();
    let before = tree(world, &skip);
    let o = run_in(world, args);
    assert!(
        matches!(o.code, Some(0..=2)),
        "fluidrec {args:?} crashed: exit {:?} (signal or abort) after {:?}\n{}",
        o.code,
        o.elapsed,
        o.stderr
    );
    if o.code != Some(0) {
        assert!(
            o.stderr.trim().len() > 8,
            "fluidrec {args:?} failed without a message"
        );
        assert!(
            !o.stderr.contains("panicked"),
            "fluidrec {args:?} panicked:\n{}",
            o.stderr
        );
    }
    let after = tree(world, &skip);
    assert_eq!(
        before, after,
        "fluidrec {args:?} changed files outside {outputs:?}"
    );
    o
}

/// Like [`hostile`], and the run must fail (exit 1 or 2) with `needle` in its message.
pub(crate) fn refused(world: &Path, outputs: &[&str], args: &[&str], needle: &str) {
    let o = hostile(world, outputs, args);
    assert!(
        matches!(o.code, Some(1 | 2)),
        "fluidrec {args:?} was accepted"
    );
    assert!(
        o.stderr.contains(needle),
        "fluidrec {args:?}: expected {needle:?} in\n{}",
        o.stderr
    );
}

/// The fixture's parameters (the light is the rendered video's) and the run length.
pub(crate) const BASE_CONFIG: &str = "width = 0.3\ndepth = 0.06\nspacing = 0.02\n";
pub(crate) const RUN_CONFIG: &str = "settle_max_time = 0.1\niterations_per_frame = 2\n";

/// The fixture: `frames/` (3 rendered PNGs), `scene.toml`, `targets/` (a `targets` result)
/// and `result/` (a `reconstruct` result), made once.
pub(crate) fn fixture() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap().keep();
        let video = sfs::synthetic::SyntheticVideo {
            cols: 40,
            rows: 32,
            frames: 3,
            width: 0.3,
            depth: 0.06,
            amplitude: 0.003,
            ..Default::default()
        };
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).unwrap();
        for k in 0..video.frames {
            sfs::save_png(&video.frame(k), &frames.join(format!("f{k}.png"))).unwrap();
        }
        let l = video.light.direction();
        let light = format!("light = [{}, {}, {}]\n", l[0], l[1], l[2]);
        std::fs::write(dir.join("light.toml"), format!("{BASE_CONFIG}{light}")).unwrap();
        std::fs::write(
            dir.join("scene.toml"),
            format!("{BASE_CONFIG}{light}{RUN_CONFIG}"),
        )
        .unwrap();
        for (cmd, out) in [("targets", "targets"), ("reconstruct", "result")] {
            let o = run_in(
                &dir,
                &[
                    cmd,
                    "frames",
                    "--out",
                    out,
                    "--config",
                    "scene.toml",
                    "--no-previews",
                ],
            );
            assert_eq!(o.code, Some(0), "fixture {cmd}: {}", o.stderr);
        }
        dir
    })
}

/// A fresh world with copies of the fixture's folders.
pub(crate) fn world() -> tempfile::TempDir {
    let w = tempfile::tempdir().unwrap();
    copy_dir(fixture(), w.path());
    w
}

pub(crate) fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

pub(crate) fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// A PNG whose header declares `width × height` (the IHDR chunk patched, CRC recomputed).
pub(crate) fn png_declaring(width: u32, height: u32) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::GrayImage::new(4, 4)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    // 8-byte signature, 4-byte length, "IHDR", then width and height.
    bytes[16..20].copy_from_slice(&width.to_be_bytes());
    bytes[20..24].copy_from_slice(&height.to_be_bytes());
    let crc = crc32(&bytes[12..29]);
    bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    bytes
}

fn crc32(data: &[u8]) -> u32 {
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

fn ply_header(n: &str, props: &[(&str, &str)]) -> Vec<u8> {
    let mut h = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\n");
    for (ty, name) in props {
        h += &format!("property {ty} {name}\n");
    }
    h += "end_header\n";
    h.into_bytes()
}

const TARGET_PROPS: [(&str, &str); 8] = [
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("uint", "id"),
    ("uint", "layer"),
];

#[test]
fn adversarial_frames_are_refused() {
    let w = world();
    let p = w.path();
    let bad = p.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "corrupt.png",
            b"\x89PNG\r\n\x1a\nnot really".to_vec(),
            "bad",
        ),
        ("empty.png", Vec::new(), "bad"),
        ("huge.png", png_declaring(100_000, 100_000), "bad"),
        ("wide.png", png_declaring(1 << 30, 1), "bad"),
        ("zero.png", png_declaring(0, 0), "bad"),
        ("text.jpg", b"hello".to_vec(), "bad"),
    ];
    for (name, bytes, _) in &cases {
        std::fs::write(bad.join(name), bytes).unwrap();
        for cmd in ["reconstruct", "targets"] {
            hostile(
                p,
                &["out"],
                &[
                    cmd,
                    &format!("bad/{name}"),
                    "--out",
                    "out",
                    "--config",
                    "scene.toml",
                ],
            );
        }
        std::fs::remove_file(bad.join(name)).unwrap();
    }
    // A 4000×3000 frame is refused by the estimate (SfS alone needs ~13 GB), not by the
    // memory cap: the file exists and decodes, and nothing is allocated for it.
    let big = p.join("big.png");
    image::GrayImage::from_pixel(4000, 3000, image::Luma([128]))
        .save(&big)
        .unwrap();
    refused(
        p,
        &["out"],
        &[
            "reconstruct",
            "big.png",
            "--out",
            "out",
            "--light",
            "0.5,0,0.86",
        ],
        "estimate",
    );
    // Frames of different sizes in one folder.
    let mixed = p.join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    std::fs::copy(p.join("frames/f0.png"), mixed.join("a.png")).unwrap();
    image::GrayImage::new(20, 20)
        .save(mixed.join("b.png"))
        .unwrap();
    refused(
        p,
        &["out"],
        &[
            "reconstruct",
            "mixed",
            "--out",
            "out",
            "--config",
            "scene.toml",
        ],
        "error",
    );
}

#[test]
fn absurd_parameters_are_refused_with_their_name() {
    let w = world();
    let p = w.path();
    let base = [
        "targets",
        "frames",
        "--out",
        "out",
        "--config",
        "scene.toml",
    ];
    for (flag, value, needle) in [
        ("--albedo", "1e-30", "error"),
        ("--albedo", "2", "albedo"),
        ("--albedo", "0", "albedo"),
        ("--albedo", "NaN", "albedo"),
        ("--fps", "1e30", "fps"),
        ("--fps", "1e-30", "fps"),
        ("--fps", "inf", "fps"),
        ("--stride", "18446744073709551615", "stride"),
        ("--stride", "0", "stride"),
        ("--max-step", "0", "max_step"),
        ("--max-step", "NaN", "max_step"),
        ("--downscale", "0", "downscale"),
        ("--downscale", "17", "downscale"),
        ("--lowpass", "1e9", "lowpass"),
        ("--threads", "10000", "threads"),
        ("--threads", "0", "threads"),
        ("--spacing", "1e-9", "error"),
        ("--spacing", "1e30", "spacing"),
        ("--width", "1e30", "error"),
        ("--depth", "1e30", "error"),
        ("--depth", "-1", "depth"),
        ("--light", "0,0,0", "light"),
        ("--light", "1e38,1e38,-1e38", "light"),
        ("--frames", "5..2", "empty"),
        ("--stride", "0", "stride"),
        ("--ambient", "-1", "ambient"),
        ("--ambient", "2", "ambient"),
        ("--ambient", "NaN", "ambient"),
        ("--sun-elevation", "95", "sun-elevation"),
        ("--sun-elevation", "95", "elevation"),
        ("--sun-azimuth", "30", "needs --sun-elevation"),
        ("--sun-azimuth", "inf", "sun-azimuth"),
    ] {
        let mut args = base.to_vec();
        args.extend([flag, value]);
        refused(p, &["out"], &args, needle);
    }
    // The estimate is shown (on stderr) before the run, and refuses what cannot fit: a
    // spacing of about a pixel (0.008 m) over 1000 m of depth is ~2·10^8 particles. (A spacing
    // finer than a pixel is refused as such first.)
    refused(
        p,
        &["out"],
        &[
            "targets",
            "frames",
            "--out",
            "out",
            "--config",
            "scene.toml",
            "--spacing",
            "0.008",
            "--depth",
            "1000",
        ],
        "estimate",
    );
}

#[test]
fn configs_are_read_with_a_size_cap() {
    let w = world();
    let p = w.path();
    let big = "# padding\n".repeat(200_000);
    std::fs::write(p.join("big.toml"), big).unwrap();
    for (text, needle) in [
        ("fps = 1e30\n", "fps"),
        ("delta = 3\n", "unknown field"),
        ("depth = \"deep\"\n", "invalid"),
        ("settle_max_time = 1e30\n", "settle_max_time"),
        ("iterations_per_frame = 100000000\n", "iterations_per_frame"),
        ("iterations_per_frame = 0\n", "iterations_per_frame"),
        // Each in range, their product (the iterations of a kept frame) beyond guiding's limit.
        ("iterations_per_frame = 600\nstride = 2\n", "--stride 2"),
        ("viscosity_factor = 11\n", "viscosity_factor"),
        ("viscosity_factor = -1\n", "viscosity_factor"),
        ("max_step = 5\n", "max_step"),
        ("max_step = -0.01\n", "max_step"),
        (
            "max_particles = 18446744073709551615\nspacing = 0.0001\n",
            "error",
        ),
        ("method = { nie2019 = { delta_h = 1e30 } }\n", "error"),
        ("\u{0}\u{1}\u{2}", "invalid"),
    ] {
        let base = std::fs::read_to_string(p.join("light.toml")).unwrap();
        std::fs::write(p.join("c.toml"), format!("{base}{text}")).unwrap();
        refused(
            p,
            &["out"],
            &["targets", "frames", "--out", "out", "--config", "c.toml"],
            needle,
        );
    }
    for config in ["/dev/zero", "big.toml", "missing.toml", "frames"] {
        refused(
            p,
            &["out"],
            &["targets", "frames", "--out", "out", "--config", config],
            "error",
        );
    }
}

#[test]
fn damaged_target_files_are_refused_by_every_reader() {
    let w = world();
    let p = w.path();
    let target = p.join("targets/targets/0000.ply");
    let original = std::fs::read(&target).unwrap();
    let mut cases: Vec<(&str, Vec<u8>)> = vec![
        // 2^59 vertices: used to abort on the allocation.
        (
            "huge count",
            ply_header("576460752303423488", &TARGET_PROPS),
        ),
        (
            "overflowing count",
            ply_header("18446744073709551615", &TARGET_PROPS),
        ),
        ("truncated", original[..original.len() - 3].to_vec()),
        ("trailing bytes", [&original[..], &[0u8; 5][..]].concat()),
        (
            "no header end",
            b"ply\nformat binary_little_endian 1.0\n".to_vec(),
        ),
        ("garbage", vec![0xAB; 1000]),
    ];
    // Coordinates of ±1e38 and NaN: used to overflow the neighbour grid.
    for (name, value) in [("1e38", 1e38f32), ("nan", f32::NAN), ("-1e38", -1e38)] {
        let pos = vec![Vec3::new(0.1, 0.1, 0.05), Vec3::new(value, -value, 0.05)];
        let path = p.join("tmp.ply");
        write_ply(
            &path,
            &PlyParticles {
                positions: &pos,
                velocities: &[Vec3::zeros(); 2],
                densities: None,
                ids: &[0, 1],
                layers: Some(&[0, 0]),
            },
        )
        .unwrap();
        cases.push((name, std::fs::read(&path).unwrap()));
        std::fs::remove_file(path).unwrap();
    }
    for (name, bytes) in cases {
        std::fs::write(&target, &bytes).unwrap();
        let o = hostile(
            p,
            &["out"],
            &[
                "simulate",
                "--targets",
                "targets",
                "--out",
                "out",
                "--no-previews",
            ],
        );
        assert_ne!(o.code, Some(0), "simulate accepted a {name} target file");
        let o = hostile(
            p,
            &["out"],
            &[
                "edit",
                "select",
                "--scene",
                "targets",
                "--click",
                "0.1,0.1,0.05",
                "--out",
                "out",
            ],
        );
        assert_ne!(o.code, Some(0), "edit select accepted a {name} target file");
    }
    std::fs::write(&target, &original).unwrap();
    // The same damage in a fluid file stops `mesh`.
    let fluid = p.join("result/fluid/0001.ply");
    let mut bytes = std::fs::read(&fluid).unwrap();
    let header_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    bytes[header_end..header_end + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&fluid, &bytes).unwrap();
    refused(
        p,
        &["result/mesh", "result/fluid.pvd"],
        &["mesh", "result"],
        "non-finite",
    );
}

#[test]
fn target_files_of_another_layout_are_read_by_their_header() {
    let w = world();
    let p = w.path();
    // Rewrite every target file without the `layer` property and with doubles for the
    // positions: read by the declared types, the run is the same as before.
    for k in 0..3 {
        let path = p.join(format!("targets/targets/{k:04}.ply"));
        let t = read_ply(&path).unwrap();
        let mut bytes = ply_header(
            &t.positions.len().to_string(),
            &[
                ("double", "x"),
                ("double", "y"),
                ("double", "z"),
                ("float", "vx"),
                ("float", "vy"),
                ("float", "vz"),
                ("uint", "id"),
            ],
        );
        for i in 0..t.positions.len() {
            for c in t.positions[i].iter() {
                bytes.extend_from_slice(&f64::from(*c).to_le_bytes());
            }
            for c in t.velocities[i].iter() {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
            bytes.extend_from_slice(&t.ids[i].to_le_bytes());
        }
        std::fs::write(&path, bytes).unwrap();
        let back = read_ply(&path).unwrap();
        assert_eq!((back.positions, back.layers), (t.positions, None));
    }
    let o = hostile(
        p,
        &["out"],
        &[
            "edit",
            "select",
            "--scene",
            "targets",
            "--click",
            "0.15,0.1,0.05",
            "--out",
            "out",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
}

#[test]
fn damaged_manifests_are_refused() {
    let w = world();
    let p = w.path();
    let manifest = p.join("result/run.json");
    let original = std::fs::read(&manifest).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit); 8] = [
        ("particles.spacing", |v| {
            v["particles"]["spacing"] = 0.0.into()
        }),
        ("particles.spacing", |v| {
            v["particles"]["spacing"] = (-1.0).into()
        }),
        ("particles.delta_h", |v| {
            v["particles"]["delta_h"] = 1e30.into()
        }),
        ("input size", |v| {
            v["input"]["cols"] = 1_000_000_000_000u64.into()
        }),
        ("domain.dx", |v| v["domain"]["dx"] = 0.0.into()),
        ("not valid", |v| v["frames"] = "many".into()),
        ("not valid", |v| v["particles"]["spacing"] = "1e999".into()),
        ("particles.sites", |v| {
            v["particles"]["sites"] = serde_json::json!([1u64 << 40, 1u64 << 40])
        }),
    ];
    for (needle, edit) in cases {
        std::fs::write(&manifest, &original).unwrap();
        edit_json(&manifest, edit);
        refused(
            p,
            &["out"],
            &[
                "simulate",
                "--targets",
                "result",
                "--out",
                "out",
                "--no-previews",
            ],
            needle,
        );
        refused(
            p,
            &["result/mesh", "result/fluid.pvd"],
            &["mesh", "result"],
            needle,
        );
        refused(
            p,
            &["out"],
            &[
                "edit",
                "select",
                "--scene",
                "result",
                "--click",
                "0.1,0.1,0.05",
                "--out",
                "out",
            ],
            needle,
        );
    }
    std::fs::write(&manifest, "{").unwrap();
    refused(
        p,
        &["result/mesh", "result/fluid.pvd"],
        &["mesh", "result"],
        "not valid",
    );
    // A 20 MiB run.json is not read.
    std::fs::write(&manifest, vec![b' '; 20 << 20]).unwrap();
    refused(
        p,
        &["result/mesh", "result/fluid.pvd"],
        &["mesh", "result"],
        "larger than",
    );
}

#[test]
fn obstacles_that_cannot_fit_or_leave_nothing_are_refused() {
    let w = world();
    let p = w.path();
    for (toml, needle) in [
        // A ball of radius 1000 m at a 2 cm spacing: ~10^10 boundary samples.
        (
            "shape = \"ball\"\ncentre = [0.1, 0.1, 0.03]\nradius = 1000.0\n",
            "estimate",
        ),
        (
            "shape = \"box\"\ncentre = [0.1, 0.1, 0.03]\nhalf_extents = [1e6, 1e6, 1e6]\n",
            "estimate",
        ),
        // Covers the whole domain (with its bands) but is small enough to sample: no water.
        (
            "shape = \"box\"\ncentre = [0.15, 0.12, 0.5]\nhalf_extents = [1.0, 1.0, 1.0]\n",
            "obstacles",
        ),
        (
            "shape = \"ball\"\ncentre = [nan, 0.1, 0.03]\nradius = 0.05\n",
            "finite",
        ),
        (
            "shape = \"ball\"\ncentre = [0.1, 0.1, 0.03]\nradius = 0.0\n",
            "radius",
        ),
        (
            "shape = \"mesh\"\ncentre = [0.1, 0.1, 0.03]\npath = \"frames/f0.png\"\n",
            "f0.png",
        ),
    ] {
        std::fs::write(p.join("o.toml"), format!("[[obstacle]]\n{toml}")).unwrap();
        refused(p, &["out"], SIMULATE_WITH_OBSTACLES, needle);
    }
    refused(
        p,
        &["out"],
        &[
            "simulate",
            "--targets",
            "targets",
            "--out",
            "out",
            "--obstacles",
            "/dev/zero",
        ],
        "larger than",
    );
    refused(
        p,
        &["out"],
        &[
            "simulate",
            "--targets",
            "targets",
            "--out",
            "out",
            "--depth",
            "1e9",
        ],
        "depth",
    );
    refused(
        p,
        &["out"],
        &[
            "simulate",
            "--targets",
            "targets",
            "--out",
            "out",
            "--threads",
            "10000",
        ],
        "threads",
    );
}

#[test]
fn mesh_and_edit_parameters_are_bounded() {
    let w = world();
    let p = w.path();
    for size in ["1e30", "0", "NaN", "-1", "1e-6"] {
        refused(
            p,
            &["result/mesh", "result/fluid.pvd"],
            &["mesh", "result", "--cube-size", size],
            "cube",
        );
    }
    extract_feature(p);
    for (flag, value) in [
        ("--height-scale", "1e30"),
        ("--scale", "1e30"),
        ("--at", "1e38,1e38"),
        ("--rotate", "inf"),
    ] {
        hostile(
            p,
            &["fused", "feat"],
            &[
                "edit",
                "fuse",
                "--scene",
                "targets",
                "--feature",
                "feat",
                "--click",
                "0.15,0.12,0.06",
                flag,
                value,
                "--out",
                "fused",
            ],
        );
    }
    refused(
        p,
        &["fused", "feat"],
        &[
            "edit",
            "fuse",
            "--scene",
            "targets",
            "--feature",
            "feat",
            "--click",
            "0.15,0.12,0.06",
            "--height-scale",
            "1e30",
            "--out",
            "fused",
        ],
        "height_scale",
    );
    for click in ["1e38,1e38,1e38", "0.1,0.1,1e30", "nan,0,0.1", "0.1,0.1,-1"] {
        hostile(
            p,
            &["out"],
            &[
                "edit", "select", "--scene", "targets", "--click", click, "--out", "out",
            ],
        );
    }
}

/// `edit extract` of the fixture's feature into `feat/`, which must succeed.
pub(crate) fn extract_feature(p: &Path) {
    let o = hostile(
        p,
        &["feat"],
        &[
            "edit",
            "extract",
            "--scene",
            "targets",
            "--click",
            "0.15,0.12,0.06",
            "--out",
            "feat",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
}

/// A random little-endian PLY: a header with some of the properties (random types, random
/// order, maybe an extra element) and a random body.
fn random_ply() -> impl Strategy<Value = Vec<u8>> {
    let ty = prop::sample::select(vec![
        "float", "double", "uchar", "char", "short", "ushort", "int", "uint", "int64", "list",
    ]);
    let name = prop::sample::select(vec![
        "x", "y", "z", "vx", "vy", "vz", "id", "layer", "density", "q",
    ]);
    let count = prop_oneof![
        0u64..40,
        Just(u64::MAX),
        Just(1 << 59),
        Just(u32::MAX as u64),
    ];
    (
        count,
        prop::collection::vec((ty, name), 0..10),
        prop::collection::vec(any::<u8>(), 0..600),
        any::<bool>(),
    )
        .prop_map(|(n, props, body, face)| {
            let mut h = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\n");
            for (t, p) in props {
                h += &format!("property {t} {p}\n");
            }
            if face {
                h += "element face 1\nproperty list uchar int vertex_indices\n";
            }
            h += "end_header\n";
            let mut bytes = h.into_bytes();
            bytes.extend(body);
            bytes
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// The reader itself (in process, so many cases): an error or finite particles, never a
    /// panic or an allocation beyond the file.
    #[test]
    fn random_ply_files_read_or_fail(bytes in random_ply()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.ply");
        std::fs::write(&path, &bytes).unwrap();
        if let Ok(d) = read_ply(&path) {
            prop_assert!(d.positions.iter().all(|p| p.iter().all(|c| c.is_finite())));
            prop_assert_eq!(d.positions.len() * 7 <= bytes.len(), true);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, failure_persistence: None, ..ProptestConfig::default() })]

    /// Random PLY files as a scene's first target frame, through `edit select`.
    #[test]
    fn random_target_files_through_edit_select(bytes in random_ply()) {
        let w = world();
        std::fs::write(w.path().join("targets/targets/0000.ply"), &bytes).unwrap();
        hostile(w.path(), &["out"], &["edit", "select", "--scene", "targets", "--click", "0.1,0.1,0.05", "--out", "out"]);
    }

    /// Random bytes (after a PNG signature or not) as a frame.
    #[test]
    fn random_frames_through_reconstruct(body in prop::collection::vec(any::<u8>(), 0..2000), signature in any::<bool>(), dims in (0u32..100_000, 0u32..100_000)) {
        let w = world();
        let mut bytes = if signature { png_declaring(dims.0, dims.1) } else { Vec::new() };
        bytes.extend(body);
        std::fs::write(w.path().join("x.png"), &bytes).unwrap();
        hostile(w.path(), &["out"], &["reconstruct", "x.png", "--out", "out", "--config", "scene.toml"]);
    }

    /// Random values for the numbers of run.json that later stages compute with, through
    /// `mesh` (which reads the spacing) and `simulate` (spacing, ΔH, frame size).
    #[test]
    fn random_manifest_values(
        field in prop::sample::select(vec![
            ("particles", "spacing"), ("particles", "delta_h"), ("domain", "dx"),
            ("domain", "depth"), ("input", "cols"), ("input", "rows"),
        ]),
        value in prop_oneof![
            Just(0.0f64), Just(-1.0), Just(1e30), Just(1e-30), Just(1e15), Just(f64::MAX),
            -10.0f64..10.0,
        ],
    ) {
        let w = world();
        let manifest = w.path().join("result/run.json");
        edit_json(&manifest, |v| v[field.0][field.1] = value.into());
        hostile(w.path(), &["result/mesh", "result/fluid.pvd"], &["mesh", "result"]);
        hostile(w.path(), &["out"], &["simulate", "--targets", "result", "--out", "out", "--no-previews"]);
    }

    /// Random numeric flags of `targets`.
    #[test]
    fn random_parameters_through_targets(
        flag in prop::sample::select(vec![
            "--fps", "--width", "--depth", "--albedo", "--spacing", "--lowpass", "--baseline-offset",
        ]),
        value in prop_oneof![
            Just(0.0f64), Just(-1.0), Just(1e30), Just(1e-30), Just(f64::NAN), Just(1e38),
            -5.0f64..5.0,
        ],
    ) {
        let w = world();
        let v = value.to_string();
        let mut args = vec!["targets", "frames", "--out", "out", "--config", "scene.toml", flag, v.as_str()];
        if flag == "--baseline-offset" {
            args.extend(["--method", "nie2019"]);
        }
        hostile(w.path(), &["out"], &args);
    }

    /// Random obstacle files.
    #[test]
    fn random_obstacles_through_simulate(
        shape in prop::sample::select(vec!["box", "ball", "mesh", "cone"]),
        centre in prop::array::uniform3(prop_oneof![Just(1e38f64), -1.0f64..1.0]),
        size in prop_oneof![Just(1e6f64), Just(0.0), Just(-1.0), Just(1e-9), 0.001f64..2.0],
    ) {
        let w = world();
        let toml = format!(
            "[[obstacle]]\nshape = \"{shape}\"\ncentre = [{}, {}, {}]\nradius = {size}\n\
             half_extents = [{size}, {size}, {size}]\npath = \"none.obj\"\n",
            centre[0], centre[1], centre[2]
        );
        std::fs::write(w.path().join("o.toml"), toml).unwrap();
        hostile(w.path(), &["out"], SIMULATE_WITH_OBSTACLES);
    }
}

/// The case CI's proptest found (a ball that covers the fluid's box from below): it ran past
/// the time cap before it was refused or finished.
#[test]
fn a_ball_over_most_of_the_box_ends_in_time() {
    let w = world();
    let size = 1.2749424712400832;
    let toml = format!(
        "[[obstacle]]\nshape = \"ball\"\ncentre = [0.0, -0.8691225180128278, -0.7076729536966296]\n\
         radius = {size}\nhalf_extents = [{size}, {size}, {size}]\npath = \"none.obj\"\n"
    );
    std::fs::write(w.path().join("o.toml"), toml).unwrap();
    hostile(w.path(), &["out"], SIMULATE_WITH_OBSTACLES);
}

#[test]
fn demo_sizes_are_bounded_before_anything_is_rendered() {
    let w = tempfile::tempdir().unwrap();
    let p = w.path();
    for (args, needle) in [
        (vec!["--size", "100000x100000", "--frames", "2"], "size"),
        (
            vec!["--size", "8192x8192", "--frames", "2"],
            "memory estimate",
        ),
        (vec!["--frames", "0"], "frames"),
        (vec!["--frames", "100000000"], "frames"),
        (vec!["--size", "0x0"], "size"),
        (vec!["--threads", "0"], "threads"),
        (vec!["--spacing", "1e-30"], "error"),
    ] {
        let mut all = vec!["demo", "--out", "out"];
        all.extend(args);
        refused(p, &["out"], &all, needle);
    }
}

#[test]
fn edit_files_are_read_with_a_cap_and_checked() {
    let w = world();
    let p = w.path();
    std::fs::write(p.join("garbage.toml"), [0xffu8, 0xfe, 0x00, 0x41]).unwrap();
    std::fs::write(p.join("big.toml"), "# pad\n".repeat(300_000)).unwrap();
    for (file, needle) in [
        ("/dev/zero", "larger than"),
        ("big.toml", "larger than"),
        ("garbage.toml", "UTF-8"),
        ("missing.toml", "cannot read"),
    ] {
        refused(p, &[], &["edit", "batch", file], needle);
    }
    extract_feature(p);
    std::fs::write(p.join("feat/feature.json"), "{").unwrap();
    refused(
        p,
        &["fused"],
        &[
            "edit",
            "fuse",
            "--scene",
            "targets",
            "--feature",
            "feat",
            "--click",
            "0.15,0.12,0.06",
            "--out",
            "fused",
        ],
        "not valid",
    );
}
