//! Frames filmed at an angle (issue 32): `--ground-points` and `--camera` end to end on a small
//! rendered oblique video, and bad geometry refused before any work.

use crate::common::{fluidrec_output as fluidrec, s};
use fluidrec::manifest::RunManifest;
use sfs::geometry::{CameraPose, GroundPoint, Homography, Rectification, RectifyParams};
use sfs::synthetic::{TravellingWave, WaveScene};
use sfs::{CameraModel, HeightField, Light};
use std::path::{Path, PathBuf};

const SIZE: (usize, usize) = (120, 90);
const DEPTH: f32 = 0.1;

fn pose() -> CameraPose {
    CameraPose {
        height: 0.6,
        tilt_deg: 45.0,
        heading_deg: 0.0,
        fov_deg: Some(50.0),
        focal_px: None,
    }
}

fn waves() -> WaveScene {
    let k = std::f32::consts::TAU / 0.2;
    WaveScene {
        level: 0.0,
        waves: vec![TravellingWave {
            amplitude: 0.006,
            wavenumber: [k * 0.8, k * 0.6],
            omega: k * 0.15,
            phase: 0.3,
            stokes: 0.0,
        }],
        mounds: vec![],
    }
}

/// Four oblique camera-like frames as untagged 8-bit PNGs (sRGB, as cameras write them) in
/// `dir/frames`, and the ground points of the default domain's corners, clicked to the nearest
/// pixel centre, as `dir/points.csv` and `dir/points.toml`.
fn setup(dir: &Path) -> (PathBuf, Rectification) {
    let hom = Homography::from_camera(&pose(), SIZE.0, SIZE.1).unwrap();
    let rect = Rectification::new(&hom, SIZE, &RectifyParams::default()).unwrap();
    let d = rect.domain;
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let scene = waves();
    let fine = 0.25 * rect.cell;
    let margin = 0.05;
    let (fc, fr) = (
        ((d.width() + 2.0 * margin) / fine) as usize,
        ((d.height() + 2.0 * margin) / fine) as usize,
    );
    let origin = [d.x0 - margin, d.y0 - margin];
    for k in 0..4 {
        let t = k as f32 / 25.0;
        let field = HeightField::from_fn(fc, fr, fine as f32, |x, y| DEPTH + scene.height(x, y, t));
        let camera = CameraModel {
            light: Light::new(45.0, 0.0),
            seed: k,
            ..CameraModel::default()
        };
        let f = sfs::render_camera_oblique(&field, origin, DEPTH, &hom, SIZE, &camera);
        let codes: Vec<u8> = f.data.iter().map(|v| (v * 255.0).round() as u8).collect();
        image::GrayImage::from_raw(SIZE.0 as u32, SIZE.1 as u32, codes)
            .unwrap()
            .save(frames.join(format!("{k:04}.png")))
            .unwrap();
    }
    let corners = [(d.x0, d.y0), (d.x1, d.y0), (d.x1, d.y1), (d.x0, d.y1)];
    let points: Vec<GroundPoint> = corners
        .iter()
        .map(|&(x, y)| {
            let p = hom.image([x, y]).unwrap();
            GroundPoint {
                pixel: [p[0].floor() + 0.5, p[1].floor() + 0.5],
                ground: [x, y],
            }
        })
        .collect();
    let mut csv = String::from("u,v,x,y\n");
    let mut toml = String::new();
    for p in &points {
        csv += &format!(
            "{},{},{},{}\n",
            p.pixel[0], p.pixel[1], p.ground[0], p.ground[1]
        );
        toml += &format!(
            "[[point]]\npixel = [{}, {}]\nground = [{}, {}]\n",
            p.pixel[0], p.pixel[1], p.ground[0], p.ground[1]
        );
    }
    std::fs::write(dir.join("points.csv"), csv).unwrap();
    std::fs::write(dir.join("points.toml"), toml).unwrap();
    (frames, rect)
}

const SMALL: &[&str] = &[
    "--depth",
    "0.1",
    "--spacing",
    "0.03",
    "--sun-azimuth",
    "0",
    "--sun-elevation",
    "45",
    "--fps",
    "25",
];

/// `fluidrec reconstruct INPUT --out OUT --ground-points POINTS` at the small size, which must
/// succeed; its output.
fn reconstruct_with_points(input: &Path, out: &Path, points: &Path) -> String {
    let mut args = vec![
        "reconstruct",
        s(input),
        "--out",
        s(out),
        "--ground-points",
        s(points),
    ];
    args.extend_from_slice(SMALL);
    let (ok, text) = fluidrec(&args);
    assert!(ok, "{text}");
    text
}

#[test]
fn an_oblique_video_is_rectified_end_to_end_from_ground_points_or_the_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, rect) = setup(tmp.path());
    let out = tmp.path().join("out");
    let text = reconstruct_with_points(&frames, &out, &tmp.path().join("points.csv"));
    assert!(text.contains("camera geometry"), "{text}");
    let m = RunManifest::read(&out).unwrap();
    // The grid is the rectified one (the clicked points give the pose's to a few cells: the
    // automatic domain's edge follows the footprint), the domain as wide as the ground it
    // covers.
    let (cols, rows) = (m.input.cols, m.input.rows);
    assert!(
        cols.abs_diff(rect.cols) <= 3 && rows.abs_diff(rect.rows) <= 3,
        "{cols}×{rows} vs {}×{}",
        rect.cols,
        rect.rows
    );
    assert!(
        (f64::from(m.domain.width) - rect.domain.width()).abs() < 0.04 * rect.domain.width(),
        "{} vs {}",
        m.domain.width,
        rect.domain.width()
    );
    let geometry = &m.parameters["camera_geometry"];
    assert_eq!(geometry["grid"][0], cols);
    assert!(
        geometry["camera_position"][2].as_f64().unwrap() > 0.5,
        "{geometry}"
    );
    assert_eq!(geometry["parallax_corrected"], true);
    let (hrows, hcols, heights) =
        sfs::npy::read_npy_f32(&out.join("heights").join("0000.npy")).unwrap();
    assert_eq!((hrows, hcols), (rows, cols));
    // Heights in metres about the depth: a 6 mm wave, not a ramp in pixel units.
    let (mean, std) = sfs::metrics::mean_std(&heights);
    assert!(
        (mean - DEPTH).abs() < 1e-3 && std > 0.001 && std < 0.02,
        "{mean} {std}"
    );
    assert!(out.join("preview").join("camera.png").is_file());
    assert!(out.join("fluid").join("0003.ply").is_file());

    // The TOML points and the pose give the same grid.
    for (flag, value) in [
        (
            "--ground-points",
            s(&tmp.path().join("points.toml")).to_string(),
        ),
        ("--camera", "height=0.6,tilt=45,fov=50".to_string()),
    ] {
        let out2 = tmp.path().join(format!("out{}", flag.len()));
        let mut args = vec!["targets", s(&frames), "--out", s(&out2), flag, &value];
        args.extend_from_slice(SMALL);
        let (ok, text) = fluidrec(&args);
        assert!(ok, "{flag}: {text}");
        let m2 = RunManifest::read(&out2).unwrap();
        assert!(
            m2.input.cols.abs_diff(rect.cols) <= 3 && m2.input.rows.abs_diff(rect.rows) <= 3,
            "{flag}: {}×{} vs {}×{}",
            m2.input.cols,
            m2.input.rows,
            rect.cols,
            rect.rows
        );
    }
}

#[test]
fn bad_geometry_is_refused_before_any_work_naming_the_input() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, _) = setup(tmp.path());
    let line = tmp.path().join("line.csv");
    std::fs::write(&line, "10,80,0,0\n40,80,1,0\n70,80,2,0\n60,20,1,3\n").unwrap();
    let mirrored = tmp.path().join("mirrored.csv");
    std::fs::write(
        &mirrored,
        "10,80,0,0\n110,80,1,0\n100,10,1,-1\n20,10,0,-1\n",
    )
    .unwrap();
    let short = tmp.path().join("short.csv");
    std::fs::write(&short, "10,80,0,0\n110,80,1,0\n100,10,1,1\n").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--ground-points".into(), s(&line).into()], "one line"),
        (
            vec!["--ground-points".into(), s(&mirrored).into()],
            "mirrored",
        ),
        (
            vec!["--ground-points".into(), s(&short).into()],
            "at least 4",
        ),
        (
            vec![
                "--ground-points".into(),
                s(&tmp.path().join("missing.csv")).into(),
            ],
            "cannot read --ground-points",
        ),
        (
            vec!["--camera".into(), "height=1,tilt=90,fov=50".into()],
            "tilt",
        ),
        (vec!["--camera".into(), "height=1,tilt=40".into()], "fov"),
        (
            vec![
                "--camera".into(),
                "height=0.6,tilt=45,fov=50".into(),
                "--ground-domain".into(),
                "-1,-3,1,2".into(),
            ],
            "horizon",
        ),
        (
            vec![
                "--camera".into(),
                "height=0.6,tilt=45,fov=50".into(),
                "--width".into(),
                "2".into(),
            ],
            "--width is set by the camera geometry",
        ),
        (
            vec!["--ground-domain".into(), "0,0,1,1".into()],
            "needs a camera geometry",
        ),
    ];
    for (k, (extra, needle)) in cases.iter().enumerate() {
        let out = tmp.path().join(format!("bad{k}"));
        let mut args: Vec<&str> = vec!["targets", s(&frames), "--out", s(&out)];
        args.extend(extra.iter().map(String::as_str));
        args.extend_from_slice(SMALL);
        let (ok, text) = fluidrec(&args);
        assert!(!ok, "{extra:?} was accepted");
        assert!(text.contains(needle), "{extra:?}: {text}");
        assert!(!text.contains("panicked"), "{extra:?}: {text}");
        assert!(!out.exists(), "{extra:?} left {}", out.display());
    }
}

#[test]
fn an_oblique_video_file_is_read_with_ground_points() {
    let tmp = tempfile::tempdir().unwrap();
    let (frames, rect) = setup(tmp.path());
    let video = tmp.path().join("oblique.mkv");
    let pattern = frames.join("%04d.png");
    // Lossless (FFV1), gray, 25 fps: the video decoder's path to the rectification.
    if !crate::common::ffmpeg(&[
        "-framerate",
        "25",
        "-i",
        s(&pattern),
        "-c:v",
        "ffv1",
        "-pix_fmt",
        "gray",
        s(&video),
    ]) {
        return;
    }
    let out = tmp.path().join("from-video");
    reconstruct_with_points(&video, &out, &tmp.path().join("points.csv"));
    let m = RunManifest::read(&out).unwrap();
    assert_eq!(m.input.frames, 4);
    assert!(
        m.input.cols.abs_diff(rect.cols) <= 3 && m.input.rows.abs_diff(rect.rows) <= 3,
        "{}×{} vs {}×{}",
        m.input.cols,
        m.input.rows,
        rect.cols,
        rect.rows
    );
    assert!(out.join("preview").join("camera.png").is_file());
    assert!(out.join("surface").join("0003.npy").is_file());
}
