//! Glossy water reflecting the sun (issue 36): `--specular auto` reads the lobe from the
//! frames and solves under its effective light; a matte body is left alone.

use fluidrec::manifest::RunManifest;
use sfs::synthetic::WaveScene;
use sfs::{GlossyModel, HeightField, Light};
use std::path::{Path, PathBuf};

const SIZE: (usize, usize) = (88, 72);
const DEPTH: f32 = 0.1;
const WIDTH: f32 = 0.64;

/// Six frames of the waves, glossy (`f0` 0.02) or matte (`f0` 0), as untagged 8-bit PNGs.
fn render(dir: &Path, matte: bool) -> (PathBuf, Vec<HeightField>) {
    let frames = dir.join(if matte { "matte" } else { "glossy" });
    std::fs::create_dir_all(&frames).unwrap();
    let dx = WIDTH / SIZE.0 as f32;
    let mut truth = Vec::new();
    for k in 0..6 {
        let t = k as f32 / 25.0;
        let h = HeightField::from_fn(SIZE.0, SIZE.1, dx, |x, y| {
            DEPTH + WaveScene::validation(WIDTH, 0.52).height(x, y, t)
        });
        let base = GlossyModel {
            light: Light::new(45.0, 0.0),
            seed: k,
            ..GlossyModel::default()
        };
        let model = if matte { base.matte() } else { base };
        let f = sfs::render_glossy(&h, &model);
        let codes: Vec<u8> = f.data.iter().map(|v| (v * 255.0).round() as u8).collect();
        image::GrayImage::from_raw(SIZE.0 as u32, SIZE.1 as u32, codes)
            .unwrap()
            .save(frames.join(format!("{k:04}.png")))
            .unwrap();
        truth.push(h);
    }
    (frames, truth)
}

/// `fluidrec targets` with the sun given; the run's manifest and its mean SfS error / σ.
fn targets(frames: &Path, out: &Path, truth: &[HeightField], extra: &[&str]) -> (RunManifest, f32) {
    let mut with_sun = vec!["--sun-azimuth", "0", "--sun-elevation", "45"];
    with_sun.extend_from_slice(extra);
    let (m, e, _) = targets_with(frames, out, truth, &with_sun);
    (m, e)
}

/// `fluidrec targets` with the light options `light`.
fn targets_with(
    frames: &Path,
    out: &Path,
    truth: &[HeightField],
    light: &[&str],
) -> (RunManifest, f32, String) {
    let mut args = vec![
        "targets",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--width",
        "0.64",
        "--depth",
        "0.1",
        "--spacing",
        "0.03",
        "--fps",
        "25",
    ];
    args.extend_from_slice(light);
    let (ok, text) = crate::common::fluidrec_output(&args);
    assert!(ok, "{text}");
    let mut err = 0.0;
    for (k, t) in truth.iter().enumerate() {
        let (_, _, h) =
            sfs::npy::read_npy_f32(&out.join("heights").join(format!("{k:04}.npy"))).unwrap();
        let e = sfs::metrics::depth_error(&h, &t.data, |_| true);
        err += e.shape / sfs::metrics::mean_std(&t.data).1 / truth.len() as f32;
    }
    (RunManifest::read(out).unwrap(), err, text)
}

#[test]
fn the_suns_glitter_is_read_from_glossy_frames_and_a_matte_body_is_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let (glossy, truth) = render(tmp.path(), false);
    let (auto, e_auto) = targets(&glossy, &tmp.path().join("auto"), &truth, &[]);
    let (off, e_off) = targets(
        &glossy,
        &tmp.path().join("off"),
        &truth,
        &["--specular", "off"],
    );
    assert_eq!(
        auto.parameters["specular"]["applied"], true,
        "{}",
        auto.parameters
    );
    assert!(off.parameters["specular"].is_null());
    // The lobe makes the heights too tall under the sun's light; its effective light does not.
    assert!(e_auto < 0.7 * e_off, "auto {e_auto} off {e_off}");
    let slant = auto.parameters["specular"]["effective_light"]["slant_deg"]
        .as_f64()
        .unwrap();
    assert!(slant > 46.0, "the lobe steepens the light: {slant}");

    let (matte, truth) = render(tmp.path(), true);
    let (m, _) = targets(&matte, &tmp.path().join("matte-run"), &truth, &[]);
    assert_eq!(
        m.parameters["specular"]["applied"], false,
        "{}",
        m.parameters
    );
}

/// With only the sun's elevation given (the time and place of filming tell it), the azimuth is
/// estimated from the glossy frames at that slant and the lobe is read as with the whole sun;
/// with nothing given, the sun's slant is read from the glitter as well.
#[test]
fn the_suns_elevation_alone_lets_glossy_frames_be_read() {
    let tmp = tempfile::tempdir().unwrap();
    let (glossy, truth) = render(tmp.path(), false);
    let (_, e_sun) = targets(&glossy, &tmp.path().join("sun"), &truth, &[]);
    let (elevation, e_elevation, _) = targets_with(
        &glossy,
        &tmp.path().join("elevation"),
        &truth,
        &["--sun-elevation", "45"],
    );
    let (free, e_free, text) = targets_with(&glossy, &tmp.path().join("free"), &truth, &[]);
    let light = elevation.light.as_ref().unwrap();
    assert!(light.estimated);
    assert!((light.slant_deg - 45.0).abs() < 1e-3, "{light:?}");
    // The tilt's axis from the frames (the sun's is 0°); its sign is the prior's.
    let axis = light.tilt_deg.rem_euclid(180.0);
    assert!(axis.min(180.0 - axis) < 15.0, "{light:?}");
    assert_eq!(
        elevation.parameters["specular"]["applied"], true,
        "{}",
        elevation.parameters
    );
    eprintln!(
        "SfS e/σ: sun given {e_sun:.3}, elevation given {e_elevation:.3} (tilt {:.1}), \
         all estimated {e_free:.3} (slant {:.1})",
        light.tilt_deg,
        free.light.as_ref().unwrap().slant_deg
    );
    assert!(e_elevation < e_sun + 0.1, "{e_elevation} against {e_sun}");
    // Nothing given of the sun: the free estimate fits no matte slant, so the sun's slant is
    // read from the glitter too, and the run says it is a reading.
    assert_eq!(
        free.parameters["specular"]["sun_inferred"], true,
        "{}",
        free.parameters
    );
    assert!(text.contains("inferred from the glitter"), "{text}");
    let inferred = free.light.as_ref().unwrap().slant_deg;
    assert!((inferred - 45.0).abs() < 15.0, "{inferred}");
    assert!(e_free < e_sun + 0.2, "{e_free} against {e_sun}");
}
