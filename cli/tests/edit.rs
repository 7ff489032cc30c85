//! `fluidrec edit …` end to end on small scene folders built here: select, extract, fuse,
//! batch, the error messages, and that failed runs leave no output folder.

use fluidrec::edit::{FEATURE_FILE, SELECTION_FILE, parse_batch};
use fluidrec::manifest::{
    DomainInfo, FrameRecord, InputInfo, ParticleInfo, RunManifest, frame_path,
};
use fluidrec::pipeline::{SimulateConfig, simulate};
use guiding::{Grid2, TargetParticles, multilayer, surface_targets};
use sph_core::ply::read_ply;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// Run `fluidrec --quiet edit <args>`; an error carries the binary's stderr.
fn edit(args: &[&str]) -> anyhow::Result<()> {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(["--quiet", "edit"])
        .args(args)
        .output()?;
    if out.status.success() {
        Ok(())
    } else {
        anyhow::bail!(
            "exit {:?}: {}",
            out.status.code(),
            String::from_utf8_lossy(&out.stderr)
        )
    }
}

const W: f32 = 0.3;
const H: f32 = 0.2;
const DEPTH: f32 = 0.1;

/// A scene folder like `fluidrec targets` writes: run.json and targets/NNNN.ply (all layers),
/// heights `h(frame, x, y)` on a pixel grid of `d/2`, velocities (0.1, 0, w = 0).
fn write_scene(dir: &Path, d: f32, frames: usize, h: impl Fn(usize, f32, f32) -> f32) {
    let dx = d / 2.0;
    // Half a site more than W × H, so that ⌊width / d⌋ is the intended site count whatever
    // the rounding of W / d.
    let (cols, rows) = ((W / dx).round() as usize + 1, (H / dx).round() as usize + 1);
    let (width, height) = (cols as f32 * dx, rows as f32 * dx);
    std::fs::create_dir_all(dir.join("targets")).unwrap();
    let mut records = vec![];
    let mut sites = [0, 0];
    for k in 0..frames {
        let heights = Grid2::from_fn(cols, rows, dx, |x, y| h(k, x, y));
        let u = Grid2::constant(cols, rows, dx, 0.1);
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let surface = surface_targets(&heights, &u, &zero, &zero, d, DEPTH).unwrap();
        let (ni, nj) = guiding::target_sites(width, height, d);
        assert_eq!(
            (ni, nj),
            ((W / d).round() as usize, (H / d).round() as usize)
        );
        sites = [ni, nj];
        let all = multilayer(&surface, 2.0 * d, 0.5 * d, (ni * nj) as u32);
        write_targets(&frame_path(dir, "targets", k, "ply"), &all);
        records.push(FrameRecord {
            index: k,
            fluid_particles: 0,
            target_particles: all.len(),
            born: 0,
            died: 0,
            steps: 0,
            simulate_seconds: 0.0,
            ..Default::default()
        });
    }
    let manifest = RunManifest {
        version: "test".into(),
        command: "targets".into(),
        input: InputInfo {
            name: "synthetic".into(),
            cols,
            rows,
            frames,
        },
        domain: DomainInfo {
            width,
            height,
            depth: DEPTH,
            dx,
            origin: [0.0; 3],
            extent: [width, height, 2.0 * DEPTH],
            units: "m".into(),
            axes: fluidrec::manifest::FOLDER_AXES.into(),
        },
        light: None,
        particles: ParticleInfo {
            support_radius: None,
            layer_step: None,
            spacing: d,
            sites,
            delta_h: DEPTH,
            method: "multilayer".into(),
        },
        // What `simulate` reads back: the domain and spacing of the reconstruction.
        parameters: serde_json::json!({ "config": {
            "fps": 25.0, "width": width, "depth": DEPTH, "spacing": d, "previews": false
        } }),
        timings: BTreeMap::new(),
        frames: records,
        outputs: BTreeMap::from([("targets".into(), "targets/NNNN.ply".into())]),
        chunk: None,
    };
    manifest.write(dir).unwrap();
}

fn write_targets(path: &Path, t: &TargetParticles) {
    t.write_ply(path).unwrap();
}

fn read_targets(path: &Path) -> TargetParticles {
    let p = read_ply(path).unwrap();
    TargetParticles {
        positions: p.positions,
        velocities: p.velocities,
        ids: p.ids,
        layers: p.layers.expect("targets carry their layer"),
    }
}

fn fountain(k: usize, x: f32, y: f32) -> f32 {
    let amp = 0.03 + 0.005 * k as f32;
    DEPTH + amp * (-((x - 0.08).powi(2) + (y - 0.1).powi(2)) / 0.0008).exp()
}

fn calm(k: usize, x: f32, y: f32) -> f32 {
    DEPTH + 0.002 * (30.0 * x + 0.5 * k as f32).sin() * (20.0 * y).cos()
}

struct Scenes {
    root: tempfile::TempDir,
}

impl Scenes {
    /// `fountain` (3 frames, a bump at (0.08, 0.1)), `calm` (4 frames of small waves) at
    /// d = 0.01 and `coarse` (calm at d = 0.02).
    fn new() -> Self {
        let root = tempfile::tempdir().unwrap();
        write_scene(&root.path().join("fountain"), 0.01, 3, fountain);
        write_scene(&root.path().join("calm"), 0.01, 4, calm);
        write_scene(&root.path().join("coarse"), 0.02, 2, calm);
        Self { root }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.root.path().join(name)
    }

    fn arg(&self, name: &str) -> String {
        self.path(name).display().to_string()
    }

    /// Everything in the root folder (to see that failed runs left nothing).
    fn entries(&self) -> HashSet<String> {
        std::fs::read_dir(self.root.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    }
}

/// Surface height of site `(i, j)` in a targets file of the 30 × 20-site scenes.
fn surface_z(t: &TargetParticles, i: usize, j: usize) -> f32 {
    let id = (j * 30 + i) as u32;
    let k = (0..t.len())
        .find(|&k| t.ids[k] == id && t.layers[k] == 0)
        .unwrap();
    t.positions[k].z
}

#[test]
fn select_extract_fuse_make_a_valid_scene_folder() {
    let s = Scenes::new();
    edit(&[
        "select",
        "--scene",
        &s.arg("fountain"),
        "--click",
        "0.08,0.1,0.05",
        "--out",
        &s.arg("sel"),
    ])
    .unwrap();
    let sel: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.path("sel").join(SELECTION_FILE)).unwrap())
            .unwrap();
    let ids = sel["ids"].as_array().unwrap().len();
    // A disc of radius 5 d: about π·25 ≈ 78 sites (plus the splat rims).
    assert!((70..=110).contains(&ids), "{ids}");
    assert_eq!(
        read_ply(&s.path("sel").join("selected.ply"))
            .unwrap()
            .ids
            .len(),
        ids
    );

    edit(&[
        "extract",
        "--scene",
        &s.arg("fountain"),
        "--selection",
        &s.arg("sel"),
        "--out",
        &s.arg("feature"),
    ])
    .unwrap();
    let feature: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(s.path("feature").join(FEATURE_FILE)).unwrap(),
    )
    .unwrap();
    assert_eq!(feature["frames"].as_array().unwrap().len(), 3);
    let f0 = read_ply(&frame_path(&s.path("feature"), "frames", 0, "ply")).unwrap();
    assert_eq!(f0.ids.len(), ids);
    let top = f0.positions.iter().map(|p| p.z).fold(f32::MIN, f32::max);
    assert!(
        (top - 0.03).abs() < 0.003,
        "the bump's top above its ring: {top}"
    );

    edit(&[
        "fuse",
        "--scene",
        &s.arg("calm"),
        "--feature",
        &s.arg("feature"),
        "--click",
        "0.2,0.1,0.07",
        "--at",
        "0.2,0.1",
        "--out",
        &s.arg("edited"),
    ])
    .unwrap();
    let out = s.path("edited");
    let manifest = RunManifest::read(&out).unwrap();
    assert_eq!(manifest.command, "edit fuse");
    assert_eq!(manifest.frames.len(), 4);
    assert_eq!(manifest.particles.spacing, 0.01);
    assert_eq!(
        manifest.parameters["config"]["fps"], 25.0,
        "the source parameters stay"
    );
    let edits = manifest.parameters["edits"].as_array().unwrap();
    assert_eq!(edits.len(), 1);
    let report = edits[0]["report"].as_array().unwrap();
    let used: Vec<u64> = report
        .iter()
        .map(|r| r["feature_frame"].as_u64().unwrap())
        .collect();
    assert_eq!(
        used,
        vec![0, 1, 2, 0],
        "the 3 feature frames loop over 4 scene frames"
    );

    for k in 0..4 {
        let t = read_targets(&frame_path(&out, "targets", k, "ply"));
        let original = read_targets(&frame_path(&s.path("calm"), "targets", k, "ply"));
        assert_eq!(manifest.frames[k].target_particles, t.len());
        // Ids unique; every lower layer sits λ·2d under its surface target.
        let unique: HashSet<u32> = t.ids.iter().copied().collect();
        assert_eq!(unique.len(), t.len());
        let tops: HashMap<u32, f32> = (0..t.len())
            .filter(|&i| t.layers[i] == 0)
            .map(|i| (t.ids[i], t.positions[i].z))
            .collect();
        assert_eq!(tops.len(), 600);
        for i in 0..t.len() {
            let top = tops[&(t.ids[i] % 600)];
            assert!((t.positions[i].z - (top - 0.02 * t.layers[i] as f32)).abs() < 1e-5);
        }
        // The bump now stands at (0.2, 0.1) (sites 19..20, 9..10); far away nothing changed.
        let amp = 0.03 + 0.005 * [0, 1, 2, 0][k] as f32;
        let rise = surface_z(&t, 19, 9) - surface_z(&original, 19, 9);
        assert!(
            rise > 0.6 * amp,
            "frame {k}: rise {rise} for a bump of {amp}"
        );
        assert_eq!(surface_z(&t, 3, 3), surface_z(&original, 3, 3));
        assert_eq!(surface_z(&t, 28, 18), surface_z(&original, 28, 18));
    }
}

#[test]
fn batch_runs_operations_in_order_and_chains_outputs() {
    let s = Scenes::new();
    let text = format!(
        r#"
        [[op]]
        kind = "select"
        scene = "{fountain}"
        name = "bump"
        regions = [{{ kind = "click", x = 0.08, y = 0.1, radius = 0.05 }}]

        [[op]]
        kind = "extract"
        scene = "{fountain}"
        name = "bump-feature"
        out = "{feature}"
        select = {{ selection = "bump" }}
        frames = {{ start = 1, end = 3 }}

        [[op]]
        kind = "fuse"
        scene = "{calm}"
        feature = "bump-feature"
        out = "{once}"
        area = {{ regions = [{{ kind = "polygon", points = [[0.14, 0.04], [0.26, 0.04], [0.26, 0.16], [0.14, 0.16]] }}] }}
        params = {{ placement = {{ position = [0.2, 0.1] }}, timing = "clamp" }}

        [[op]]
        kind = "fuse"
        scene = "{once}"
        feature = "{feature}"
        out = "{twice}"
        area = {{ regions = [{{ kind = "click", x = 0.24, y = 0.1, radius = 0.05 }}] }}
        params = {{ placement = {{ position = [0.24, 0.1], scale = 0.5, height_scale = 2.0 }} }}
        "#,
        fountain = s.arg("fountain"),
        calm = s.arg("calm"),
        feature = s.arg("feature"),
        once = s.arg("once"),
        twice = s.arg("twice"),
    );
    let file = s.path("edits.toml");
    std::fs::write(&file, text).unwrap();
    edit(&["batch", &file.display().to_string()]).unwrap();
    let feature: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(s.path("feature").join(FEATURE_FILE)).unwrap(),
    )
    .unwrap();
    assert_eq!(feature["frames"][0]["source_frame"], 1);
    let once = RunManifest::read(&s.path("once")).unwrap();
    let twice = RunManifest::read(&s.path("twice")).unwrap();
    assert_eq!(once.parameters["edits"].as_array().unwrap().len(), 1);
    assert_eq!(twice.parameters["edits"].as_array().unwrap().len(), 2);
    let used: Vec<u64> = once.parameters["edits"][0]["report"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["feature_frame"].as_u64().unwrap())
        .collect();
    assert_eq!(used, vec![0, 1, 1, 1], "two feature frames, clamped");
    // The second fusion changed the first's result only around (0.24, 0.1).
    let a = read_targets(&frame_path(&s.path("once"), "targets", 0, "ply"));
    let b = read_targets(&frame_path(&s.path("twice"), "targets", 0, "ply"));
    assert_eq!(surface_z(&a, 15, 9), surface_z(&b, 15, 9));
    assert!(surface_z(&b, 23, 9) > surface_z(&a, 23, 9) + 0.01);
    // Running it again refuses to overwrite, unless forced.
    let err = edit(&["batch", &file.display().to_string()]).unwrap_err();
    assert!(format!("{err:#}").contains("already exists"), "{err:#}");
    edit(&["batch", &file.display().to_string(), "--force"]).unwrap();
}

#[test]
fn errors_are_reported_and_leave_no_output() {
    let s = Scenes::new();
    edit(&[
        "extract",
        "--scene",
        &s.arg("fountain"),
        "--click",
        "0.08,0.1,0.05",
        "--out",
        &s.arg("feature"),
    ])
    .unwrap();
    let before = s.entries();
    let failing = |args: &[&str], want: &[&str]| {
        let err = format!("{:#}", edit(args).unwrap_err());
        for w in want {
            assert!(err.contains(w), "`{w}` not in: {err}");
        }
        assert_eq!(
            s.entries(),
            before,
            "a failed run left files behind ({err})"
        );
    };
    let (fountain, calm, coarse, feature, out) = (
        s.arg("fountain"),
        s.arg("calm"),
        s.arg("coarse"),
        s.arg("feature"),
        s.arg("out"),
    );

    // A selection hitting nothing.
    failing(
        &[
            "select", "--scene", &fountain, "--height", "0.5,0.6", "--out", &out,
        ],
        &[
            "hits nothing",
            "no surface particle has a height in 0.5..0.6",
        ],
    );
    failing(
        &[
            "select",
            "--scene",
            &fountain,
            "--click",
            "0.08,0.1,0.02",
            "--height",
            "0.0,0.1",
            "--out",
            &out,
        ],
        &["hits nothing", "do not intersect"],
    );
    // M outside the scene.
    failing(
        &[
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &feature,
            "--click",
            "2.0,2.0,0.1",
            "--out",
            &out,
        ],
        &["the edited area M", "outside the scene"],
    );
    failing(
        &[
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &feature,
            "--click",
            "0.2,0.1,0.05",
            "--at",
            "-1.5,0.1",
            "--out",
            &out,
        ],
        &["feature position (-1.5, 0.1)", "outside the scene"],
    );
    // Frame ranges that do not overlap.
    failing(
        &[
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &feature,
            "--click",
            "0.2,0.1,0.05",
            "--scene-frames",
            "10..12",
            "--out",
            &out,
        ],
        &["scene frames 10..12 do not overlap the 4 frames"],
    );
    failing(
        &[
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &feature,
            "--click",
            "0.2,0.1,0.05",
            "--feature-frames",
            "5..",
            "--out",
            &out,
        ],
        &["feature frames 5.."],
    );
    failing(
        &[
            "extract",
            "--scene",
            &fountain,
            "--click",
            "0.08,0.1,0.05",
            "--frames",
            "3..5",
            "--out",
            &out,
        ],
        &["frames 3..5 do not overlap the 3 frames"],
    );
    // Mismatched spacing, then the same with resampling allowed.
    failing(
        &[
            "fuse",
            "--scene",
            &coarse,
            "--feature",
            &feature,
            "--click",
            "0.2,0.1,0.06",
            "--out",
            &out,
        ],
        &["spacing 0.01 differs from the scene's 0.02", "--resample"],
    );
    edit(&[
        "fuse",
        "--scene",
        &coarse,
        "--feature",
        &feature,
        "--click",
        "0.2,0.1,0.06",
        "--resample",
        "--out",
        &out,
    ])
    .unwrap();
    assert!(RunManifest::read(&s.path("out")).is_ok());
    std::fs::remove_dir_all(s.path("out")).unwrap();

    // Not a scene folder; not a feature folder.
    failing(
        &[
            "select",
            "--scene",
            &feature,
            "--click",
            "0.1,0.1,0.1",
            "--out",
            &out,
        ],
        &["cannot load the scene", "run.json"],
    );
    failing(
        &[
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &fountain,
            "--click",
            "0.2,0.1,0.05",
            "--out",
            &out,
        ],
        &[
            "neither an earlier extract nor a feature folder",
            "feature.json",
        ],
    );

    // A batch failing at its last operation leaves none of the earlier outputs.
    let text = format!(
        r#"
        [[op]]
        kind = "select"
        scene = "{fountain}"
        out = "{a}"
        regions = [{{ kind = "click", x = 0.08, y = 0.1, radius = 0.05 }}]

        [[op]]
        kind = "extract"
        scene = "{fountain}"
        out = "{b}"
        select = {{ selection = "{a}" }}

        [[op]]
        kind = "fuse"
        scene = "{calm}"
        feature = "{b}"
        out = "{c}"
        area = {{ regions = [{{ kind = "height", min = 3.0, max = 4.0 }}] }}
        "#,
        a = s.arg("a"),
        b = s.arg("b"),
        c = s.arg("c"),
    );
    let file = s.path("failing.toml");
    std::fs::write(&file, text).unwrap();
    let err = format!(
        "{:#}",
        edit(&["batch", &file.display().to_string()]).unwrap_err()
    );
    assert!(
        err.contains("operation 3 (fuse)") && err.contains("hits nothing"),
        "{err}"
    );
    std::fs::remove_file(&file).unwrap();
    assert_eq!(s.entries(), before);
}

#[test]
fn an_in_place_edit_is_refused_even_when_forced() {
    let s = Scenes::new();
    let (fountain, calm, feature) = (s.arg("fountain"), s.arg("calm"), s.arg("feature"));
    edit(&[
        "extract",
        "--scene",
        &fountain,
        "--click",
        "0.08,0.1,0.05",
        "--out",
        &feature,
    ])
    .unwrap();
    let fuse = |force: bool| {
        let mut args = vec![
            "fuse",
            "--scene",
            &calm,
            "--feature",
            &feature,
            "--click",
            "0.2,0.1,0.07",
            "--out",
            &calm,
        ];
        if force {
            args.push("--force");
        }
        edit(&args)
    };
    // The scene is an input of the edit: `--force` never replaces an input (issue 14), the
    // edited scene goes to a new folder.
    let before = std::fs::read(frame_path(&s.path("calm"), "targets", 0, "ply")).unwrap();
    let entries = s.entries();
    for force in [false, true] {
        let err = format!("{:#}", fuse(force).unwrap_err());
        assert!(err.contains("is the input"), "{err}");
    }
    let after = std::fs::read(frame_path(&s.path("calm"), "targets", 0, "ply")).unwrap();
    assert_eq!(after, before);
    let manifest = RunManifest::read(&s.path("calm")).unwrap();
    assert!(manifest.parameters.get("edits").is_none());
    // Nothing was left beside it.
    assert_eq!(s.entries(), entries);
}

#[test]
fn the_example_batch_files_parse() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/edits");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).unwrap();
            let batch = parse_batch(&text).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            assert!(batch.ops.len() >= 2, "{}", path.display());
            n += 1;
        }
    }
    assert!(n >= 2, "examples/edits holds {n} batch files");
}

#[test]
fn an_edited_scene_runs_through_simulate_and_the_fluid_follows_it() {
    let start = std::time::Instant::now();
    let root = tempfile::tempdir().unwrap();
    let path = |n: &str| root.path().join(n);
    let arg = |n: &str| path(n).display().to_string();
    // Debug builds run a coarser, shorter version (the settling dominates: ~1/d⁴), unless
    // FLUIDREC_RELEASE_SIZES is set: CI runs the release size in the dev profile that way,
    // instead of building the whole binary a second time in release.
    let release = !cfg!(debug_assertions) || std::env::var_os("FLUIDREC_RELEASE_SIZES").is_some();
    let d = if release { 0.02 } else { 0.025 };
    let frames = 12;
    // The hill's height follows what the paper's position pull can hold up at this spacing:
    // it acts on the surface layer, about h = 2d thick, with a gain ∝ h, so the relief it
    // holds against gravity goes like d² (guiding::GuidingParams::position_gain). Measured:
    // 4 cm at d = 0.025 m (RMSE/σ 0.270) and 2.5 cm at d = 0.02 m (0.262) hold, 3 cm at
    // d = 0.02 m sags to 1.3 cm (ARCHITECTURE.md, "Position force and spacing").
    let amp = 0.04 * (d / 0.025f32).powi(2);
    let ni = (W / d).round() as usize;
    let hill = move |_: usize, x: f32, y: f32| {
        DEPTH + amp * (-((x - 0.08).powi(2) + (y - 0.1).powi(2)) / 0.003).exp()
    };
    write_scene(&path("hill"), d, 1, hill);
    write_scene(&path("flat"), d, frames, |_, _, _| DEPTH);
    edit(&[
        "extract",
        "--scene",
        &arg("hill"),
        "--click",
        "0.08,0.1,0.08",
        "--out",
        &arg("feature"),
    ])
    .unwrap();
    edit(&[
        "fuse",
        "--scene",
        &arg("flat"),
        "--feature",
        &arg("feature"),
        "--click",
        "0.21,0.1,0.1",
        "--at",
        "0.21,0.1",
        "--out",
        &arg("edited"),
    ])
    .unwrap();
    let config = SimulateConfig {
        threads: Some(2),
        ..SimulateConfig::default()
    };
    let manifest = simulate(&path("edited"), &config, &path("fluid"), false, &mut |_| {}).unwrap();
    let shift = manifest.parameters["target_shift"].as_f64().unwrap() as f32;
    let (cols, rows, dx) = (manifest.input.cols, manifest.input.rows, manifest.domain.dx);
    // The fluid surface of the last frames against the edited surface layer, as the guiding
    // scenario test measures it: RMSE of the anomalies over their σ, away from the walls.
    let mut worst: f32 = 0.0;
    for k in frames - 3..frames {
        let targets = read_targets(&frame_path(&path("edited"), "targets", k, "ply"));
        let (r, c, surface) =
            sfs::npy::read_npy_f32(&frame_path(&path("fluid"), "surface", k, "npy")).unwrap();
        assert_eq!((r, c), (rows, cols));
        let mut pairs = vec![];
        for row in 4..rows - 4 {
            for col in 4..cols - 4 {
                let (x, y) = (
                    (col as f32 + 0.5) * dx,
                    (rows as f32 - row as f32 - 0.5) * dx,
                );
                let (i, j) = ((x / d) as usize, (y / d) as usize);
                let target = surface_z_of(&targets, ni, i, j) + shift;
                let z = surface[row * cols + col];
                assert!(
                    z.is_finite(),
                    "no fluid under pixel ({col}, {row}) in frame {k}"
                );
                pairs.push((z as f64, target as f64));
            }
        }
        let n = pairs.len() as f64;
        let (mz, mt) = pairs
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let sq: f64 = pairs
            .iter()
            .map(|p| ((p.0 - mz) - (p.1 - mt)).powi(2))
            .sum();
        let var: f64 = pairs.iter().map(|p| (p.1 - mt).powi(2)).sum();
        worst = worst.max((sq / var).sqrt() as f32);
        // The hill stands where it was fused, not where it was taken from.
        let at = |x: f32, y: f32| {
            surface[(rows as f32 - y / dx - 0.5) as usize * cols + (x / dx - 0.5) as usize]
        };
        assert!(
            at(0.21, 0.1) - at(0.08, 0.1) > 0.5 * amp,
            "frame {k}: fluid surface {} at the fused hill, {} at the hill's source",
            at(0.21, 0.1),
            at(0.08, 0.1)
        );
    }
    eprintln!(
        "simulate on the edited scene: RMSE/σ {worst:.3} in {:.1} s ({:?})",
        start.elapsed().as_secs_f64(),
        manifest.timings
    );
    assert!(worst < 0.5, "surface shape RMSE / σ = {worst}");
}

/// Surface height of site `(i, j)` of an `ni`-wide lattice.
fn surface_z_of(t: &TargetParticles, ni: usize, i: usize, j: usize) -> f32 {
    let id = (j * ni + i) as u32;
    let k = (0..t.len())
        .find(|&k| t.ids[k] == id && t.layers[k] == 0)
        .unwrap();
    t.positions[k].z
}
