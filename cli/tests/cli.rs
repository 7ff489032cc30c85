//! End-to-end tests of the `fluidrec` binary on a small rendered video: the output contract,
//! the agreement of `surface/` with the fluid particles, determinism across thread counts,
//! `targets` + `simulate`, and every bad input's message (with no output folder left).

use crate::common::s;
use fluidrec::manifest::RunManifest;
use sfs::npy::read_npy_f32;
use sfs::synthetic::SyntheticVideo;
use sph_core::ply::read_ply;
use std::path::{Path, PathBuf};
use std::process::Command;

fn video() -> SyntheticVideo {
    SyntheticVideo {
        cols: 60,
        rows: 48,
        frames: 5,
        width: 0.4,
        depth: 0.06,
        amplitude: 0.004,
        ..SyntheticVideo::default()
    }
}

/// Render the test video into `dir/frames/` and write a config that keeps the run small.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let v = video();
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for k in 0..v.frames {
        sfs::save_png(&v.frame(k), &frames.join(format!("f{k}.png"))).unwrap();
    }
    let l = v.light.direction();
    let config = dir.join("scene.toml");
    std::fs::write(
        &config,
        format!(
            "width = {}\ndepth = {}\nspacing = 0.02\nlight = [{}, {}, {}]\n\
             settle_max_time = 0.2\niterations_per_frame = 4\n",
            v.width, v.depth, l[0], l[1], l[2]
        ),
    )
    .unwrap();
    (frames, config)
}

fn fluidrec(args: &[&str]) -> (bool, String) {
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    crate::common::fluidrec_output(&quiet)
}

/// `fluidrec targets INPUT --out OUT --config CONFIG EXTRA…`.
fn targets(input: &Path, out: &Path, config: &Path, extra: &[&str]) -> (bool, String) {
    let mut args = vec!["targets", s(input), "--out", s(out), "--config", s(config)];
    args.extend_from_slice(extra);
    fluidrec(&args)
}

/// No folder and no leftover temporary folder beside it.
fn assert_nothing_written(out: &Path) {
    assert!(!out.exists(), "{} was created", out.display());
    let parent = out.parent().unwrap();
    if parent.exists() {
        for e in std::fs::read_dir(parent).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".partial-"), "left {name}");
        }
    }
}

#[test]
fn reconstruct_writes_the_whole_contract_and_is_thread_independent() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let out1 = tmp.path().join("one");
    let out2 = tmp.path().join("two");
    let (ok, text) = fluidrec(&[
        "reconstruct",
        s(&frames),
        "--out",
        s(&out1),
        "--config",
        s(&config),
        "--threads",
        "1",
    ]);
    assert!(ok, "{text}");
    let (ok, text) = fluidrec(&[
        "reconstruct",
        s(&frames),
        "--out",
        s(&out2),
        "--config",
        s(&config),
        "--threads",
        "2",
        "--no-previews",
    ]);
    assert!(ok, "{text}");

    let m = RunManifest::read(&out1).unwrap();
    let v = video();
    assert_eq!(m.command, "reconstruct");
    assert_eq!((m.input.cols, m.input.rows, m.input.frames), (60, 48, 5));
    assert_eq!(m.frames.len(), 5);
    assert!(m.timings.contains_key("shape from shading") && m.timings.contains_key("guide"));
    assert!(!m.light.as_ref().unwrap().estimated);
    // The frames were written by `sfs::save_png`, which tags them linear (gAMA 1).
    assert_eq!(
        m.parameters["transfer"]["curve"], "linear",
        "{}",
        m.parameters
    );
    let d = m.particles.spacing;
    assert_eq!(d, 0.02);
    for k in 0..5 {
        let name = format!("{k:04}");
        let (r, c, h) = read_npy_f32(&out1.join(format!("heights/{name}.npy"))).unwrap();
        assert_eq!((r, c), (48, 60));
        let mean = h.iter().sum::<f32>() / h.len() as f32;
        assert!((mean - v.depth).abs() < 1e-4, "mean height {mean}");
        let (r, c, surf) = read_npy_f32(&out1.join(format!("surface/{name}.npy"))).unwrap();
        assert_eq!((r, c), (48, 60));
        let targets = read_ply(&out1.join(format!("targets/{name}.ply"))).unwrap();
        assert!(targets.layers.as_ref().unwrap().contains(&0));
        assert_eq!(targets.positions.len(), m.frames[k].target_particles);
        let fluid = read_ply(&out1.join(format!("fluid/{name}.ply"))).unwrap();
        assert_eq!(fluid.positions.len(), m.frames[k].fluid_particles);
        let mut densities = fluid.densities.clone().unwrap();
        assert!(densities.iter().all(|&r| r.is_finite() && r > 0.0));
        densities.sort_by(f32::total_cmp);
        let median = densities[densities.len() / 2];
        // A third of the particles of this shallow test (3 layers) sit at the free surface,
        // where SPH density is deficient by design.
        assert!((850.0..1050.0).contains(&median), "median density {median}");

        // surface/ agrees with the highest fluid particle of each pixel column (the top of
        // that particle: its centre + its radius d/2).
        let dx = m.domain.dx;
        let (mut checked, mut worst) = (0, 0.0f32);
        // Away from the frame's edge (three spacings), where the water of this short, barely
        // settled run still spreads into the generator strips.
        for row in (9..39).step_by(3) {
            for col in (9..51).step_by(3) {
                let (x, y) = ((col as f32 + 0.5) * dx, (48.0 - row as f32 - 0.5) * dx);
                let top = fluid
                    .positions
                    .iter()
                    .filter(|p| (p.x - x).hypot(p.y - y) < d)
                    .map(|p| p.z)
                    .fold(f32::NEG_INFINITY, f32::max);
                let z = surf[row * 60 + col];
                if top.is_finite() && z.is_finite() {
                    worst = worst.max((z - top - 0.5 * d).abs());
                    checked += 1;
                }
            }
        }
        assert!(checked > 80, "only {checked} columns compared");
        assert!(
            worst <= d,
            "surface and top particle differ by {worst} > {d}"
        );

        // Byte-identical particles whatever --threads says.
        for kind in ["fluid", "targets"] {
            let a = std::fs::read(out1.join(format!("{kind}/{name}.ply"))).unwrap();
            let b = std::fs::read(out2.join(format!("{kind}/{name}.ply"))).unwrap();
            assert!(a == b, "{kind}/{name}.ply differs between 1 and 2 threads");
        }
        for kind in ["maps", "view"] {
            let p = out1.join(format!("preview/{kind}/{name}.png"));
            assert!(image::open(&p).is_ok(), "{}", p.display());
        }
    }
    for f in ["index.html", "particles.png", "time.png"] {
        assert!(out1.join("preview").join(f).exists(), "preview/{f}");
    }
    assert!(!out2.join("preview").exists());

    // The targets can be re-simulated, here around a box standing in the water.
    let obstacles = tmp.path().join("obstacles.toml");
    std::fs::write(
        &obstacles,
        "[[obstacle]]\nshape = \"box\"\ncentre = [0.2, 0.16, 0.05]\nhalf_extents = [0.04, 0.04, 0.06]\n",
    )
    .unwrap();
    let sim = tmp.path().join("sim");
    let (ok, text) = fluidrec(&[
        "simulate",
        "--targets",
        s(&out1),
        "--out",
        s(&sim),
        "--obstacles",
        s(&obstacles),
        "--no-previews",
    ]);
    assert!(ok, "{text}");
    let ms = RunManifest::read(&sim).unwrap();
    assert_eq!(ms.command, "simulate");
    assert_eq!(ms.frames.len(), 5);
    let fluid = read_ply(&sim.join("fluid/0004.ply")).unwrap();
    let inside = fluid
        .positions
        .iter()
        .filter(|p| (p.x - 0.2).abs() < 0.03 && (p.y - 0.16).abs() < 0.03 && p.z < 0.1)
        .count();
    assert_eq!(inside, 0, "fluid inside the obstacle");

    // Surface meshes of the fluid, and the particles for Houdini.
    let (ok, text) = fluidrec(&["mesh", s(&out1), "--bgeo"]);
    assert!(ok, "{text}");
    let obj = std::fs::read_to_string(out1.join("mesh/0004.obj")).unwrap();
    let faces = obj.lines().filter(|l| l.starts_with("f ")).count();
    assert!(faces > 100, "only {faces} triangles");
    assert!(out1.join("mesh/0004.ply").exists() && out1.join("bgeo/0004.bgeo").exists());
    let (ok, text) = fluidrec(&["mesh", s(&out1)]);
    assert!(!ok && text.contains("already exists"), "{text}");
    // The same particles give the same meshes on 1 and 2 threads, also at a coarse cube size
    // (splashsurf's own threads once made those differ from run to run).
    for (out, threads) in [(&out1, "1"), (&out2, "2")] {
        let status = Command::new(env!("CARGO_BIN_EXE_fluidrec"))
            .args(["mesh", s(out), "--cube-size", "1.5", "--force", "--quiet"])
            .env("RAYON_NUM_THREADS", threads)
            .status()
            .unwrap();
        assert!(status.success());
    }
    for k in 0..5 {
        let name = format!("mesh/{k:04}.obj");
        assert!(
            std::fs::read(out1.join(&name)).unwrap() == std::fs::read(out2.join(&name)).unwrap(),
            "{name} differs between 1 and 2 threads"
        );
    }

    // Without --force an existing folder is refused and kept as it was.
    let before = std::fs::read(out1.join("run.json")).unwrap();
    let (ok, text) = fluidrec(&[
        "reconstruct",
        s(&frames),
        "--out",
        s(&out1),
        "--config",
        s(&config),
    ]);
    assert!(!ok && text.contains("already exists"), "{text}");
    assert_eq!(std::fs::read(out1.join("run.json")).unwrap(), before);
}

#[test]
fn targets_then_simulate() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let t = tmp.path().join("t");
    // The particle size given as a detail: simulate then takes the targets' spacing in its
    // place, not beside it.
    let detail = (video().width / 0.02).to_string();
    let (ok, text) = targets(
        &frames,
        &t,
        &config,
        &["--frames", "1..4", "--detail", &detail],
    );
    assert!(ok, "{text}");
    let m = RunManifest::read(&t).unwrap();
    assert_eq!((m.command.as_str(), m.frames.len()), ("targets", 3));
    assert!(t.join("targets/0002.ply").exists() && !t.join("fluid").exists());
    let (ok, text) = fluidrec(&["mesh", s(&t)]);
    assert!(!ok && text.contains("no fluid particles"), "{text}");
    assert!(!t.join("mesh").exists());
    let f = tmp.path().join("f");
    let (ok, text) = fluidrec(&["simulate", "--targets", s(&t), "--out", s(&f)]);
    assert!(ok, "{text}");
    assert!(f.join("fluid/0002.ply").exists() && f.join("preview/index.html").exists());
}

#[test]
fn bad_inputs_are_refused_with_a_message_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let out = tmp.path().join("results").join("out");
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let mixed = tmp.path().join("mixed");
    std::fs::create_dir(&mixed).unwrap();
    sfs::save_png(&video().frame(0), &mixed.join("a.png")).unwrap();
    sfs::save_png(&sfs::Frame::filled(30, 20, 0.5), &mixed.join("b.png")).unwrap();
    let nope = tmp.path().join("nope");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec![s(&nope)], "nope"),
        (vec![s(&empty)], "no PNG"),
        (vec![s(&mixed)], "b.png"),
        (vec![s(&frames), "--spacing", "-0.1"], "spacing"),
        (vec![s(&frames), "--light", "0.3,0.2,-0.9"], "points down"),
        // Finer than a pixel is said first: the memory check's --allow-large cannot help it.
        (
            vec![s(&frames), "--spacing", "0.0005"],
            "finer than a pixel",
        ),
        (vec![s(&frames), "--fps", "0"], "fps"),
        (vec![s(&frames), "--transfer", "gamma=9"], "transfer"),
        (vec![s(&frames), "--frames", "4..2"], "empty"),
        (vec![s(&frames), "--frames", "50.."], "no frames"),
    ];
    for (args, needle) in cases {
        let mut all = vec!["reconstruct"];
        all.extend(&args);
        all.extend(["--out", s(&out), "--config", s(&config)]);
        let (ok, text) = fluidrec(&all);
        assert!(!ok, "{args:?} succeeded");
        assert!(
            text.to_lowercase().contains(&needle.to_lowercase()),
            "{args:?}: {text}"
        );
        assert!(!text.contains("panicked"), "{args:?}: {text}");
        assert_nothing_written(&out);
    }
    let (ok, text) = fluidrec(&["simulate", "--targets", s(&empty), "--out", s(&out)]);
    assert!(!ok && text.contains("run.json"), "{text}");
    assert_nothing_written(&out);
    let bad_config = tmp.path().join("bad.toml");
    std::fs::write(&bad_config, "widht = 2\n").unwrap();
    let (ok, text) = fluidrec(&[
        "reconstruct",
        s(&frames),
        "--out",
        s(&out),
        "--config",
        s(&bad_config),
    ]);
    assert!(!ok && text.contains("widht"), "{text}");
    assert_nothing_written(&out);
}

#[test]
fn demo_runs_at_a_small_size() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let (ok, text) = fluidrec(&[
        "demo",
        "--out",
        s(&out),
        "--frames",
        "3",
        "--size",
        "40x32",
        "--spacing",
        "0.05",
    ]);
    assert!(ok, "{text}");
    for f in [
        "run.json",
        "accuracy.json",
        "input/0002.png",
        "truth/0002.npy",
        "fluid/0002.ply",
        "preview/index.html",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
}

/// The whole pipeline against the rendered ground truth: the SfS heights and the guided
/// fluid's surface are compared with the true heights of the synthetic video.
#[test]
fn reconstruction_is_accurate_against_the_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let video = SyntheticVideo {
        cols: 128,
        rows: 96,
        frames: 40,
        width: 0.64,
        amplitude: 0.016,
        ..SyntheticVideo::default()
    };
    let config = fluidrec::pipeline::ReconstructConfig {
        light: Some(video.light.direction()),
        albedo: Some(video.albedo),
        spacing: Some(0.02),
        previews: false,
        ..Default::default()
    };
    let out = tmp.path().join("acc");
    let (m, acc) = fluidrec::pipeline::demo(&video, &config, &out, false, &mut |_| {}).unwrap();
    eprintln!(
        "wave σ {:.4} m: SfS {:.3}σ, fluid surface {:.3}σ raw, {:.3}σ with the level offset \
         {:+.4} m removed; {} holes; {} particles",
        acc.wave_std,
        acc.sfs_rmse / acc.wave_std,
        acc.surface_rmse / acc.wave_std,
        acc.surface_rmse_offset_removed / acc.wave_std,
        acc.surface_offset,
        acc.surface_holes,
        m.frames.last().unwrap().fluid_particles
    );
    // The bounds of the crates' own tests: sfs at 45° slant, guiding's wave test. With the
    // albedo given the run fits the video's static offset with it (no ramp from a mismatched
    // albedo; a per-frame offset would take the waves' true mean slope, 0.293σ here).
    assert!(acc.sfs_rmse / acc.wave_std <= 0.25);
    assert!(acc.surface_rmse_offset_removed / acc.wave_std <= 0.35);
    assert!(
        acc.surface_offset.abs() < 0.02,
        "level offset {}",
        acc.surface_offset
    );
    assert_eq!(acc.surface_holes, 0);
}

/// A complete `targets` result of `frames` frames at `dir`.
fn assert_complete_targets(dir: &Path, frames: usize, what: &str) {
    let m = RunManifest::read(dir).unwrap_or_else(|e| panic!("{what}: {e:#}"));
    assert_eq!(m.frames.len(), frames, "{what}");
    for k in 0..frames {
        let p = dir.join(format!("targets/{k:04}.ply"));
        let t = read_ply(&p).unwrap_or_else(|e| panic!("{what}: {e:#}"));
        assert!(!t.positions.is_empty(), "{what}: {} is empty", p.display());
    }
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_crash_at_any_step_of_the_output_swap_loses_no_result() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let out = tmp.path().join("out");
    let targets = |crash: Option<&str>, force: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_fluidrec"));
        cmd.args([
            "targets",
            s(&frames),
            "--out",
            s(&out),
            "--config",
            s(&config),
        ])
        .args(["--frames", "0..2", "--no-previews", "--quiet"]);
        if force {
            cmd.arg("--force");
        }
        match crash {
            Some(step) => cmd.env(fluidrec::output::CRASH_VAR, step),
            None => cmd.env_remove(fluidrec::output::CRASH_VAR),
        };
        let o = cmd.output().unwrap();
        let text = String::from_utf8_lossy(&o.stderr).into_owned();
        (o.status.success(), o.status.code(), text)
    };
    let clean = || vec!["frames".to_string(), "out".into(), "scene.toml".into()];

    // A fresh target: killed once the new result is complete and journaled, the next run
    // (even without --force) finds the result in place and refuses to replace it.
    let (ok, _, text) = targets(Some("journal-written"), false);
    assert!(!ok, "{text}");
    assert!(!out.exists() && text.contains("aborting"), "{text}");
    let (ok, _, text) = targets(None, false);
    assert!(!ok && text.contains("already exists"), "{text}");
    assert_complete_targets(&out, 2, "recovered fresh result");
    assert_eq!(names(tmp.path()), clean());

    for step in fluidrec::output::STEPS {
        let before = std::fs::read(out.join("run.json")).unwrap();
        let (ok, code, text) = targets(Some(step), true);
        assert!(!ok && code != Some(0), "{step}: {text}");
        assert!(text.contains(step), "{step}: {text}");
        // Right after the crash a complete result is at the target, or (between the two
        // renames) beside it under the names the journal records.
        if step == "old-moved" {
            assert!(!out.exists(), "{step}");
            let beside: Vec<String> = names(tmp.path())
                .into_iter()
                .filter(|n| n.starts_with(".out."))
                .collect();
            assert_eq!(beside.len(), 3, "{step}: {beside:?}");
            for n in beside.iter().filter(|n| !n.contains(".swap-")) {
                assert_complete_targets(&tmp.path().join(n), 2, &format!("{step}: {n}"));
            }
        } else {
            assert_complete_targets(&out, 2, step);
        }
        if step == "partial-written" || step == "journal-written" {
            assert_eq!(
                std::fs::read(out.join("run.json")).unwrap(),
                before,
                "{step}"
            );
        }
        // Any next run on the same --out finishes the swap first, even one that then refuses.
        let (ok, _, text) = targets(None, false);
        assert!(!ok && text.contains("already exists"), "{step}: {text}");
        assert_complete_targets(&out, 2, step);
        assert_eq!(names(tmp.path()), clean(), "{step}");
        let (ok, _, text) = targets(None, true);
        assert!(ok, "{step}: {text}");
        assert_complete_targets(&out, 2, step);
        assert_eq!(names(tmp.path()), clean(), "{step}");
    }
}

#[test]
fn force_never_replaces_inputs_files_or_foreign_folders() {
    let tmp = tempfile::tempdir().unwrap();
    let proj = tmp.path().join("proj");
    std::fs::create_dir_all(proj.join("notes")).unwrap();
    std::fs::write(proj.join("notes/thesis.txt"), "years of work").unwrap();
    let (frames, config) = setup(&proj);
    let file = tmp.path().join("file.txt");
    std::fs::write(&file, "keep").unwrap();
    let link = tmp.path().join("link");
    std::os::unix::fs::symlink(&proj, &link).unwrap();
    let run = |out: &Path| {
        fluidrec(&[
            "targets",
            s(&frames),
            "--out",
            s(out),
            "--config",
            s(&config),
            "--force",
            "--frames",
            "0..2",
        ])
    };
    for (out, needle) in [
        (proj.clone(), "contains the input"),
        (frames.clone(), "is the input"),
        (frames.join("out"), "is inside the input"),
        (proj.join("notes"), "not a fluidrec result"),
        (file.clone(), "is a file"),
        (link.clone(), "symbolic link"),
    ] {
        let (ok, text) = run(&out);
        assert!(!ok && text.contains(needle), "{}: {text}", out.display());
        assert!(!text.contains("panicked"), "{text}");
    }
    // The config file is an input too.
    let cfg = tmp.path().join("cfg");
    std::fs::create_dir(&cfg).unwrap();
    std::fs::copy(&config, cfg.join("scene.toml")).unwrap();
    let (ok, text) = fluidrec(&[
        "targets",
        s(&frames),
        "--out",
        s(&cfg),
        "--config",
        s(&cfg.join("scene.toml")),
        "--force",
    ]);
    assert!(!ok && text.contains("contains the input"), "{text}");
    assert_eq!(names(&cfg), ["scene.toml"]);
    assert_eq!(
        std::fs::read_to_string(proj.join("notes/thesis.txt")).unwrap(),
        "years of work"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    assert_eq!(names(&frames).len(), 5);
    assert_eq!(names(tmp.path()), ["cfg", "file.txt", "link", "proj"]);
    assert_eq!(names(&proj), ["frames", "notes", "scene.toml"]);

    // A result is replaced; simulate never writes over its targets.
    let t = tmp.path().join("t");
    assert!(run(&t).0 && run(&t).0);
    let (ok, text) = fluidrec(&["simulate", "--targets", s(&t), "--out", s(&t), "--force"]);
    assert!(!ok && text.contains("is the input"), "{text}");
    assert_complete_targets(&t, 2, "targets after refused simulate");
}

#[test]
fn the_sun_flags_give_the_light_and_an_ambiguous_estimate_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, _) = setup(tmp.path());
    let v = video();
    // The same scene without a light: `targets` only, a short settle.
    let config = tmp.path().join("nolight.toml");
    std::fs::write(
        &config,
        format!(
            "width = {}\ndepth = {}\nspacing = 0.02\nsettle_max_time = 0.1\n",
            v.width, v.depth
        ),
    )
    .unwrap();
    let light = |dir: &Path| RunManifest::read(dir).unwrap().light.unwrap();
    let sun = tmp.path().join("sun");
    let (az, el) = (v.light.tilt_deg, 90.0 - v.light.slant_deg);
    let (ok, text) = fluidrec(&[
        "targets",
        s(&frames),
        "--out",
        s(&sun),
        "--config",
        s(&config),
        "--sun-azimuth",
        &az.to_string(),
        "--sun-elevation",
        &el.to_string(),
        "--no-previews",
    ]);
    assert!(ok, "{text}");
    let given = light(&sun);
    assert!(!given.estimated && !given.ambiguous);
    for (a, b) in given.direction.iter().zip(v.light.direction()) {
        assert!(
            (a - b).abs() < 1e-4,
            "{:?} vs {:?}",
            given.direction,
            v.light.direction()
        );
    }
    for (extra, needle) in [
        (vec!["--sun-azimuth", "30"], "needs --sun-elevation"),
        (
            vec![
                "--sun-azimuth",
                "30",
                "--sun-elevation",
                "40",
                "--light",
                "0,0,1",
            ],
            "either",
        ),
        (
            vec!["--sun-azimuth", "30", "--sun-elevation", "0.5"],
            "elevation",
        ),
    ] {
        let out = tmp.path().join("bad");
        let mut args = vec![
            "targets",
            s(&frames),
            "--out",
            s(&out),
            "--config",
            s(&config),
        ];
        args.extend(extra);
        let (ok, text) = fluidrec(&args);
        assert!(!ok && text.contains(needle), "{args:?}: {text}");
        assert_nothing_written(&out);
    }
    // The built-in waves are a sum of sines, symmetric in height: the tilt sign cannot be
    // told, and the run says so on stderr, in run.json and on the preview page.
    let est = tmp.path().join("estimated");
    let (ok, text) = targets(&frames, &est, &config, &[]);
    assert!(ok, "{text}");
    let l = light(&est);
    assert!(l.estimated);
    let alternative = l
        .alternative
        .expect("an estimate records the other candidate");
    assert!((alternative[0] + l.direction[0]).abs() < 1e-4);
    assert!(l.ambiguous, "{l:?}");
    assert!(l.sign_confidence.unwrap() < sfs::AMBIGUITY_THRESHOLD);
    assert!(
        text.contains("warning: the light's direction is ambiguous"),
        "{text}"
    );
    assert!(text.contains("--sun-azimuth"), "{text}");
    let index = std::fs::read_to_string(est.join("preview/index.html")).unwrap();
    assert!(index.contains("class=\"warn\""));
    // A given light is never called ambiguous.
    assert!(
        !fluidrec(&[
            "targets",
            s(&frames),
            "--out",
            s(&tmp.path().join("again")),
            "--config",
            s(&config),
            "--light",
            "0.5,0,0.86",
            "--no-previews"
        ])
        .1
        .contains("ambiguous")
    );
    assert!(text.contains("memory estimate: about"), "{text}");
}

#[test]
fn the_mass_conserving_velocity_is_recorded_and_carries_no_pattern_speed() {
    // The test video's mounds move at 0.1 m/s along x: the optical flow gives the targets
    // that pattern speed (spread over the still regions by eq. 11), the mass-conserving
    // velocity the water's own motion under them, which has no such drift.
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let mut mean_vx = Vec::new();
    for source in ["flow", "mass-conserving", "auto"] {
        let out = tmp.path().join(source);
        let (ok, text) = fluidrec(&[
            "targets",
            s(&frames),
            "--out",
            s(&out),
            "--config",
            s(&config),
            "--velocity",
            source,
        ]);
        assert!(ok, "{text}");
        let m = RunManifest::read(&out).unwrap();
        assert_eq!(m.parameters["config"]["velocity"], source);
        let used = &m.parameters["velocity"];
        if source == "auto" {
            // Mounds carried along are no still-water waves: auto keeps the flow.
            assert_eq!(used["used"], "flow", "{used}");
            let misfit = used["dispersion_misfit"].as_f64().expect("misfit recorded");
            assert!(misfit > guiding::AUTO_DISPERSION_MISFIT, "{used}");
            assert!(text.contains("velocity auto: flow"), "{text}");
        } else {
            assert_eq!(used["used"], source, "{used}");
            assert!(used["dispersion_misfit"].is_null(), "{used}");
        }
        let t = read_ply(&out.join("targets/0002.ply")).unwrap();
        let layers = t.layers.expect("target layers");
        let surface: Vec<f32> = t
            .velocities
            .iter()
            .zip(&layers)
            .filter(|(_, l)| **l == 0)
            .map(|(v, _)| v.x)
            .collect();
        mean_vx.push(surface.iter().sum::<f32>() / surface.len() as f32);
    }
    eprintln!(
        "mean target vx: flow {:.4}, mass-conserving {:.4}",
        mean_vx[0], mean_vx[1]
    );
    assert!(mean_vx[0] > 0.05, "flow {}", mean_vx[0]);
    assert!(mean_vx[1].abs() < 0.3 * mean_vx[0], "{mean_vx:?}");
    assert_eq!(mean_vx[2], mean_vx[0], "auto ran the flow");
}

#[test]
fn the_frame_rate_is_the_videos_own_and_a_stride_keeps_the_time() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let rates = |dir: &Path| {
        let m = RunManifest::read(dir).unwrap();
        let p = &m.parameters;
        (
            p["config"]["fps"].as_f64().unwrap(),
            p["run"]["fps"].as_f64().unwrap(),
            p["run"]["schedule"]["fixed"]["iterations_per_frame"]
                .as_u64()
                .unwrap(),
        )
    };
    // Frames carry no rate: the default, and with a stride the kept frames are 2/25 s apart,
    // each guided through two frames' iterations.
    let a = tmp.path().join("a");
    let (ok, text) = targets(&frames, &a, &config, &["--stride", "2"]);
    assert!(ok, "{text}");
    assert_eq!(rates(&a), (25.0, 12.5, 8));

    let clip = tmp.path().join("clip.mp4");
    let pattern = frames.join("f%d.png");
    let encode = [
        "-framerate",
        "30",
        "-i",
        s(&pattern),
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        s(&clip),
    ];
    // `.ci/run` installs ffmpeg; elsewhere the video half is skipped loudly.
    if !crate::common::ffmpeg(&encode) {
        return;
    }
    let b = tmp.path().join("b");
    let (ok, text) = targets(&clip, &b, &config, &[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("frame rate 30.000 fps, the video's own"),
        "{text}"
    );
    assert_eq!(rates(&b), (30.0, 30.0, 4));
    let c = tmp.path().join("c");
    let (ok, text) = targets(&clip, &c, &config, &["--fps", "50"]);
    assert!(ok && !text.contains("the video's own"), "{text}");
    assert_eq!(rates(&c), (50.0, 50.0, 4));
}

#[test]
fn downscaling_averages_the_frames_before_anything_else() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let out = tmp.path().join("half");
    let (ok, text) = targets(&frames, &out, &config, &["--downscale", "2"]);
    assert!(ok, "{text}");
    let m = RunManifest::read(&out).unwrap();
    let v = video();
    assert_eq!((m.input.cols, m.input.rows), (v.cols / 2, v.rows / 2));
    let (rows, cols, _) = read_npy_f32(&out.join("heights/0000.npy")).unwrap();
    assert_eq!((rows, cols), (v.rows / 2, v.cols / 2));
    assert_eq!(m.parameters["config"]["downscale"], 2);
}

#[test]
fn a_given_albedo_makes_no_ramp_and_removing_the_static_tilt_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    let (plain, levelled) = (tmp.path().join("plain"), tmp.path().join("levelled"));
    // A given albedo a little off: its brightness bias used to become a ramp in every frame;
    // the run now fits the video's static offset with it (`sfs::static_offset`).
    let (ok, text) = targets(&frames, &plain, &config, &["--albedo", "0.75"]);
    assert!(ok, "{text}");
    let extra = ["--albedo", "0.75", "--remove-static-tilt"];
    let (ok, text) = targets(&frames, &levelled, &config, &extra);
    assert!(ok, "{text}");
    let flag = |dir: &Path| {
        RunManifest::read(dir).unwrap().parameters["config"]["remove_static_tilt"]
            .as_bool()
            .unwrap()
    };
    assert!(!flag(&plain) && flag(&levelled));
    let v = video();
    let slope_of = |fields: Vec<sfs::HeightField>| {
        let mut plane = sfs::TimeMeanPlane::default();
        for h in &fields {
            plane.add(h).unwrap();
        }
        let [a, b] = plane.slopes();
        a.hypot(b)
    };
    let read = |dir: &Path| {
        (0..v.frames)
            .map(|k| {
                let (rows, cols, data) =
                    sfs::npy::read_npy_f32(&dir.join(format!("heights/{k:04}.npy"))).unwrap();
                sfs::HeightField {
                    cols,
                    rows,
                    dx: v.width / cols as f32,
                    data,
                }
            })
            .collect::<Vec<_>>()
    };
    let truth = slope_of((0..v.frames).map(|k| v.heights(k)).collect());
    let (before, after) = (slope_of(read(&plain)), slope_of(read(&levelled)));
    eprintln!("time-mean plane slope: truth {truth:.3e}, {before:.3e} kept, {after:.3e} levelled");
    // Without the offset this ramp measured 9.5e-4 (the truth's 5.7e-6); with it 1.5e-5.
    assert!(
        before < 1e-4 && after <= before + 1e-5,
        "{before} {after} (truth {truth})"
    );
}

#[test]
fn frames_brighter_than_a_matte_surface_can_be_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, config) = setup(tmp.path());
    // The same waves 1.6 times as bright (a glossy or overexposed video): under the given
    // light a flat matte surface would need an albedo above 1.
    for entry in std::fs::read_dir(&frames).unwrap() {
        let path = entry.unwrap().path();
        let mut frame = sfs::load_image(&path).unwrap();
        frame.data.iter_mut().for_each(|v| *v = (*v * 1.6).min(1.0));
        sfs::save_png(&frame, &path).unwrap();
    }
    let out = tmp.path().join("bright");
    let (ok, text) = targets(&frames, &out, &config, &[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("the frames' calibration came out at albedo") && text.contains("above 1"),
        "{text}"
    );
    // Not for the frames as rendered.
    let (ok, text) = targets(
        &setup(&tmp.path().join("plain")).0,
        &tmp.path().join("p"),
        &config,
        &[],
    );
    assert!(ok && !text.contains("above 1"), "{text}");
}
