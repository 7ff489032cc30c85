//! Hostile input, round two (issue 34): obstacle meshes, outputs, signals, messages.

use crate::hostile::{SIMULATE_WITH_OBSTACLES, extract_feature, hostile, refused, world};
use proptest::prelude::*;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `simulate` of the fixture's targets with one mesh obstacle whose OBJ text is `obj`, placed
/// inside the 0.3 × 0.24 m domain.
fn simulate_with_mesh(p: &Path, obj: &str) -> crate::hostile::Outcome {
    std::fs::write(p.join("m.obj"), obj).unwrap();
    std::fs::write(
        p.join("o.toml"),
        "[[obstacle]]\nshape = \"mesh\"\npath = \"m.obj\"\ncentre = [0.12, 0.1, 0.0]\nscale = 0.05\n",
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(p.join("out"));
    hostile(p, &["out"], SIMULATE_WITH_OBSTACLES)
}

/// An OBJ of `faces` triangles over `vertices` pseudo-random vertices (a fixed LCG), with
/// every seventh face degenerate (`f a b b`), as a damaged export looks.
fn soup(vertices: usize, faces: usize, seed: u64) -> String {
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as usize
    };
    let mut obj = String::new();
    for _ in 0..vertices {
        let c = [next() % 100, next() % 100, next() % 100];
        obj += &format!(
            "v {} {} {}\n",
            c[0] as f32 / 50.0,
            c[1] as f32 / 50.0,
            c[2] as f32 / 50.0
        );
    }
    for k in 0..faces {
        let a = 1 + next() % vertices;
        let b = 1 + next() % vertices;
        let c = if k % 7 == 0 { b } else { 1 + next() % vertices };
        obj += &format!("f {a} {b} {c}\n");
    }
    obj
}

const TETRA_VERTICES: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n";

#[test]
fn damaged_and_inside_out_meshes_are_repaired_or_refused_without_a_panic() {
    let w = world();
    let p = w.path();
    for (name, obj) in [
        ("20-face soup", soup(15, 20, 1)),
        ("5-face soup", soup(6, 5, 2)),
        ("2000-face soup", soup(400, 2000, 3)),
        (
            "open square",
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n".to_string(),
        ),
    ] {
        let o = simulate_with_mesh(p, &obj);
        assert_eq!(o.code, Some(1), "{name}: {}", o.stderr);
        assert!(
            o.stderr.contains("invalid obstacle mesh"),
            "{name}: {}",
            o.stderr
        );
        assert!(o.stderr.lines().count() < 5, "{name}: {}", o.stderr);
        assert!(!p.join("out").exists(), "{name}");
    }
    // A closed tetrahedron wound inwards is turned outwards and runs like the outward one.
    let inward = format!("{TETRA_VERTICES}f 1 2 3\nf 1 4 2\nf 1 3 4\nf 2 4 3\n");
    let o = simulate_with_mesh(p, &inward);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(o.stderr.contains("4 triangles re-wound"), "{}", o.stderr);
    // With a degenerate face and a duplicate added, it is cleaned and runs too.
    let dirty = format!("{TETRA_VERTICES}f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\nf 2 3 4\nf 4 2 2\n");
    let o = simulate_with_mesh(p, &dirty);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(o.stderr.contains("1 degenerate"), "{}", o.stderr);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(6))]
    /// Any soup through the whole `simulate`: a result or a refusal, never a panic or a hang
    /// (the caps of `hostile`).
    #[test]
    fn mesh_soups_never_panic_or_hang(vertices in 3usize..10, faces in 1usize..30, seed in any::<u64>()) {
        let w = world();
        let o = simulate_with_mesh(w.path(), &soup(vertices, faces, seed));
        prop_assert!(matches!(o.code, Some(0 | 1)), "{}", o.stderr);
    }
}

#[test]
fn a_panic_in_parallel_jobs_prints_one_message() {
    let w = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(["demo", "--out", "never"])
        .current_dir(w.path())
        .env("FLUIDREC_PANIC_IN_WORKERS", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(101), "{stderr}");
    assert_eq!(stderr.matches("internal error").count(), 1, "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn output_paths_are_normalised_and_long_names_fit() {
    let w = world();
    let p = w.path();
    // `out/.` is the folder `out`: refused or written up front, never failing at the end.
    let o = hostile(
        p,
        &["dotted"],
        &[
            "simulate",
            "--targets",
            "targets",
            "--out",
            "dotted/.",
            "--no-previews",
        ],
    );
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(p.join("dotted/run.json").is_file());
    // Names up to the file system's 255 bytes, which mkdir accepts.
    for len in [241, 255] {
        let name = "n".repeat(len);
        let o = hostile(
            p,
            &[&name],
            &[
                "simulate",
                "--targets",
                "targets",
                "--out",
                &name,
                "--no-previews",
            ],
        );
        assert_eq!(o.code, Some(0), "{len}: {}", o.stderr);
        assert!(p.join(&name).join("run.json").is_file());
    }
    let hidden = hidden_entries(p);
    assert!(hidden.is_empty(), "{hidden:?}");
}

/// The entries of `dir` whose names start with `.` (the working names of outputs).
fn hidden_entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with('.'))
        .collect()
}

/// Start `args` in `cwd`, wait until `ready` holds (at most 60 s), send `signal` and return
/// the exit code.
fn interrupt(
    cwd: &Path,
    args: &[&str],
    tmp: &Path,
    ready: impl Fn() -> bool,
    signal: &str,
) -> (Option<i32>, String) {
    // The child's stderr goes to a file outside `cwd` (whose entries the tests list), so that a
    // failure shows what the run said.
    let log = tempfile::NamedTempFile::new().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(args)
        .current_dir(cwd)
        .env("TMPDIR", tmp)
        .stdout(Stdio::null())
        .stderr(log.reopen().unwrap())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "{args:?} ended before it was interrupted"
        );
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "{args:?} never got ready"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = child.wait().unwrap();
    (
        status.code(),
        std::fs::read_to_string(log.path()).unwrap_or_default(),
    )
}

#[test]
fn signals_remove_partial_results_and_the_servers_socket_folder() {
    let w = world();
    let p = w.path();
    let tmp = p.join("tmp");
    std::fs::create_dir(&tmp).unwrap();
    // A run long enough to be caught mid-way: 3 frames × 400 iterations.
    std::fs::write(
        p.join("long.toml"),
        format!(
            "{}iterations_per_frame = 400\n",
            std::fs::read_to_string(p.join("light.toml")).unwrap()
        ),
    )
    .unwrap();
    for signal in ["-TERM", "-INT"] {
        let (code, stderr) = interrupt(
            p,
            &[
                "reconstruct",
                "frames",
                "--out",
                "sig",
                "--config",
                "long.toml",
                "--no-previews",
                "--quiet",
            ],
            &tmp,
            || {
                hidden_entries(p)
                    .iter()
                    .any(|n| n.starts_with(".sig.partial-"))
            },
            signal,
        );
        assert_eq!(code, Some(130), "{signal}; stderr: {stderr}");
        assert!(
            hidden_entries(p).is_empty(),
            "{signal}: {:?}",
            hidden_entries(p)
        );
        assert!(!p.join("sig").exists());
    }
    // The editor server: its socket folder lives under TMPDIR while it runs.
    let (code, stderr) = interrupt(
        p,
        &["edit", "serve", "--port", "0", "--out", "edits", "result"],
        &tmp,
        || {
            std::fs::read_dir(&tmp)
                .unwrap()
                .any(|e| e.unwrap().path().join("http.sock").exists())
        },
        "-INT",
    );
    assert_eq!(code, Some(130), "stderr: {stderr}");
    let left: Vec<_> = std::fs::read_dir(&tmp).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn commands_refuse_what_would_fail_later_and_name_only_their_own_flags() {
    let w = world();
    let p = w.path();
    // mesh: a folder named fluid.pvd stops it before anything is written.
    std::fs::create_dir(p.join("result/fluid.pvd")).unwrap();
    refused(p, &["result/mesh"], &["mesh", "result"], "fluid.pvd");
    assert!(!p.join("result/mesh").exists());
    assert!(hidden_entries(&p.join("result")).is_empty());
    std::fs::remove_dir(p.join("result/fluid.pvd")).unwrap();
    // …and so does a file of that name it did not write.
    std::fs::write(p.join("result/fluid.pvd"), "my notes\n").unwrap();
    refused(
        p,
        &["result/mesh"],
        &["mesh", "result"],
        "not a collection fluidrec wrote",
    );
    std::fs::remove_file(p.join("result/fluid.pvd")).unwrap();
    // mesh names no --out (it has none).
    std::fs::create_dir(p.join("result/mesh")).unwrap();
    std::fs::write(p.join("result/mesh/mine.txt"), "x").unwrap();
    let o = hostile(
        p,
        &["result/mesh", "result/fluid.pvd"],
        &["mesh", "result", "--force"],
    );
    assert_eq!(o.code, Some(1));
    assert!(!o.stderr.contains("--out"), "{}", o.stderr);
    // simulate --depth names the targets' spacing, not reconstruct's --spacing.
    let o = hostile(
        p,
        &["out"],
        &[
            "simulate",
            "--targets",
            "targets",
            "--out",
            "out",
            "--depth",
            "0.001",
        ],
    );
    assert_eq!(o.code, Some(1));
    assert!(o.stderr.contains("--depth"), "{}", o.stderr);
    assert!(!o.stderr.contains("--spacing"), "{}", o.stderr);
    // A spacing finer than a pixel is refused as such, with no overflowed particle count
    // and no --allow-large hint that cannot help.
    for extra in [&[][..], &["--allow-large"][..]] {
        let mut args = vec![
            "targets",
            "frames",
            "--out",
            "out",
            "--config",
            "light.toml",
            "--spacing",
            "1e-9",
        ];
        args.extend_from_slice(extra);
        let o = hostile(p, &["out"], &args);
        assert_eq!(o.code, Some(1));
        assert!(o.stderr.contains("finer than a pixel"), "{}", o.stderr);
        assert!(!o.stderr.contains("18446744073709551615"), "{}", o.stderr);
    }
    // Frame selections are checked against the frames there are (3 in the fixture): a stride
    // longer than the input kept one frame and guided it through the stride's time.
    for (flag, value, needle) in [
        ("--stride", "8", "a stride of 8"),
        ("--stride", "3", "a stride of 3"),
        ("--frames", "0..50", "ends at frame 50"),
        ("--frames", "7..", "keeps no frame"),
    ] {
        refused(
            p,
            &["out"],
            &[
                "reconstruct",
                "frames",
                "--out",
                "out",
                "--config",
                "scene.toml",
                flag,
                value,
            ],
            needle,
        );
    }
    refused(
        p,
        &["out"],
        &[
            "reconstruct",
            "frames/f0.png",
            "--out",
            "out",
            "--config",
            "scene.toml",
            "--stride",
            "2",
        ],
        "numbered 0 to 0 (1 in all)",
    );
    // A fuse whose weights are all zero is refused instead of reporting particles fused.
    extract_feature(p);
    for (flag, needle) in [("--tau", "tau"), ("--varpi", "varpi")] {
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
                flag,
                "0",
                "--out",
                "fused",
            ],
            needle,
        );
    }
    // The editor's --out may be neither a scene nor a file.
    std::fs::write(p.join("a-file"), "x").unwrap();
    for (out, needle) in [
        ("result", "is the scene"),
        ("result/edits", "is inside the scene"),
        ("a-file", "is a file"),
    ] {
        refused(
            p,
            &[],
            &["edit", "serve", "--port", "0", "--out", out, "result"],
            needle,
        );
    }
}
