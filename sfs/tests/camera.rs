//! Camera-like input (issue 15): transfer-curve detection on real PNG files, the camera-like
//! renderer through PNG and back, the albedo/ambient estimator, the SfS amplitude on
//! camera-like frames, and the tilt-sign ambiguity flag.

use std::path::Path;

use crate::scenes::{DirectionalSea, height_std};
use sfs::{
    CameraModel, Frame, FrameSelection, HeightField, Light, SfsParams, SfsSolver, Transfer,
    TransferChoice, TransferSource, camera_radiance, estimate_light_frames, estimate_shading,
    load_frames, load_frames_with, render_camera,
};

/// Chunks to put into a test PNG.
#[derive(Clone, Copy)]
enum Chunk {
    None,
    Gama(f32),
    Srgb,
    Cicp(u8),
}

/// Write a `w × h` grey PNG (8 or 16 bits) whose every pixel is `code`, with one colour chunk.
fn write_png(path: &Path, sixteen: bool, code: u16, chunk: Chunk) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 8, 6);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(if sixteen {
        png::BitDepth::Sixteen
    } else {
        png::BitDepth::Eight
    });
    match chunk {
        Chunk::Gama(g) => enc.set_source_gamma(png::ScaledFloat::new(g)),
        Chunk::Srgb => enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual),
        Chunk::None | Chunk::Cicp(_) => {}
    }
    let mut w = enc.write_header().unwrap();
    if let Chunk::Cicp(code) = chunk {
        w.write_chunk(png::chunk::ChunkType(*b"cICP"), &[1, code, 0, 1])
            .unwrap();
    }
    let data: Vec<u8> = if sixteen {
        (0..48).flat_map(|_| code.to_be_bytes()).collect()
    } else {
        vec![code as u8; 48]
    };
    w.write_image_data(&data).unwrap();
    w.finish().unwrap();
}

#[test]
fn png_transfer_is_detected_from_its_chunks_and_decoded() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(bool, Chunk, Transfer, TransferSource); 8] = [
        (false, Chunk::None, Transfer::Srgb, TransferSource::Default),
        (true, Chunk::None, Transfer::Srgb, TransferSource::Default),
        (
            false,
            Chunk::Gama(1.0),
            Transfer::Linear,
            TransferSource::Metadata,
        ),
        (
            true,
            Chunk::Gama(1.0),
            Transfer::Linear,
            TransferSource::Metadata,
        ),
        (
            false,
            Chunk::Gama(1.0 / 2.2),
            Transfer::Gamma(2.2),
            TransferSource::Metadata,
        ),
        (false, Chunk::Srgb, Transfer::Srgb, TransferSource::Metadata),
        (
            false,
            Chunk::Cicp(1),
            Transfer::Bt709,
            TransferSource::Metadata,
        ),
        (
            true,
            Chunk::Cicp(8),
            Transfer::Linear,
            TransferSource::Metadata,
        ),
    ];
    for (i, (sixteen, chunk, want, source)) in cases.into_iter().enumerate() {
        let path = dir.path().join(format!("case{i}.png"));
        let code = if sixteen { 32768u16 } else { 128 };
        write_png(&path, sixteen, code, chunk);
        let (frames, d) =
            load_frames_with(&path, &FrameSelection::default(), TransferChoice::Auto).unwrap();
        let ok = match (d.transfer, want) {
            (Transfer::Gamma(a), Transfer::Gamma(b)) => (a - b).abs() < 1e-3,
            (a, b) => a == b,
        };
        assert!(ok && d.source == source, "case {i}: {d:?}");
        assert!(
            d.reason.contains(if sixteen { "16-bit" } else { "8-bit" }),
            "{d:?}"
        );
        let stored = f32::from(code) / if sixteen { 65535.0 } else { 255.0 };
        let expected = want.decode(stored);
        for &v in &frames[0].data {
            assert!((v - expected).abs() < 1e-4, "case {i}: {v} vs {expected}");
        }
        // An explicit choice overrides the file.
        let (frames, d) = load_frames_with(
            &path,
            &FrameSelection::default(),
            TransferChoice::Fixed(Transfer::Linear),
        )
        .unwrap();
        assert_eq!(d.source, TransferSource::Given);
        assert!((frames[0].data[0] - stored).abs() < 1e-4);
    }
}

#[test]
fn saved_pngs_round_trip_with_every_tag() {
    let dir = tempfile::tempdir().unwrap();
    let f = Frame::from_fn(9, 7, |c, r| (c + 9 * r) as f32 / 62.0);
    for t in [
        Transfer::Srgb,
        Transfer::Bt709,
        Transfer::Linear,
        Transfer::Gamma(2.2),
        Transfer::Hlg,
    ] {
        let path = dir.path().join(format!("{t}.png").replace('=', "_"));
        sfs::save_png_with(&f, &path, t).unwrap();
        let (back, d) =
            load_frames_with(&path, &FrameSelection::default(), TransferChoice::Auto).unwrap();
        assert_eq!(d.source, TransferSource::Metadata, "{d:?}");
        for (&a, &b) in back[0].data.iter().zip(&f.data) {
            let enc = t.encode(b);
            let step = (t.decode((enc + 0.5 / 255.0).min(1.0)) - t.decode(enc)).abs();
            assert!((a - b).abs() <= step + 1e-5, "{t}: {a} vs {b}");
        }
    }
}

fn sea_heights(stokes: f32, seed: u64, t: f32, cols: usize, rows: usize) -> HeightField {
    let mut sea = DirectionalSea::new(seed, 40, (16.0, 100.0), 0.35, 0.7, 0.15);
    sea.stokes = stokes;
    sea.heights(t, cols, rows, 1.0, 0.1)
}

#[test]
fn camera_frames_written_as_png_load_back_as_the_linear_radiance() {
    let dir = tempfile::tempdir().unwrap();
    let h = sea_heights(0.0, 3, 0.0, 64, 48);
    let cam = CameraModel {
        read_noise: 0.0,
        shot_noise: 0.0,
        ..CameraModel::default()
    };
    let path = dir.path().join("camera.png");
    sfs::save_png_encoded(&render_camera(&h, &cam), &path, None).unwrap();
    let back = load_frames(&path, &FrameSelection::default()).unwrap();
    let lin = camera_radiance(&h, &cam);
    let mut worst = 0.0f32;
    for (&a, &b) in back[0].data.iter().zip(&lin.data) {
        // Within half an 8-bit step of the sRGB code, in linear units.
        let code = Transfer::Srgb.encode(b);
        let step = Transfer::Srgb.decode(code + 0.5 / 255.0) - Transfer::Srgb.decode(code);
        assert!((a - b).abs() <= step + 1e-5, "{a} vs {b}");
        worst = worst.max((a - b).abs());
    }
    assert!(worst > 0.0, "quantisation must be visible");
}

const COLS: usize = 128;
const ROWS: usize = 96;

/// 16 decoded camera frames of a moving directional sea (0.1 s apart) and the true heights.
fn camera_sequence(stokes: f32, seed: u64, cam: &CameraModel) -> (Vec<Frame>, Vec<HeightField>) {
    (0..16)
        .map(|t| {
            let h = sea_heights(stokes, seed, 0.1 * t as f32, COLS, ROWS);
            let mut f = render_camera(
                &h,
                &CameraModel {
                    seed: cam.seed + t as u64,
                    ..cam.clone()
                },
            );
            Transfer::Srgb.decode_in_place(&mut f.data);
            (f, h)
        })
        .unzip()
}

#[test]
fn albedo_and_ambient_are_recovered_from_lambert_frames_with_noise() {
    // Errors: ρ relative to ρ, `a` relative to the mean image value (the scale at which it
    // changes the SfS amplitude, `Δamplitude/amplitude = Δa/(mean − a)`).
    let light = Light::new(33.0, 20.0);
    for (seed, rho, a) in [(1u64, 0.45f32, 0.06f32), (2, 0.6, 0.15), (3, 0.3, 0.02)] {
        let cam = CameraModel {
            read_noise: 0.003,
            seed: 10 * seed,
            ..CameraModel::lambert_with_ambient(light, rho, a)
        };
        let (frames, _) = camera_sequence(0.0, seed, &cam);
        let e = estimate_shading(&frames, &light).unwrap();
        let mean = frames.iter().map(Frame::mean).sum::<f32>() / frames.len() as f32;
        println!(
            "ρ {rho} a {a}: estimated ρ {:.3} a {:.3} (mean image {mean:.3}, skewness {:.3})",
            e.albedo, e.ambient, e.skewness
        );
        assert!((e.albedo - rho).abs() <= 0.1 * rho, "ρ {rho}: {e:?}");
        assert!((e.ambient - a).abs() <= 0.1 * mean, "a {a}: {e:?}");
    }
}

#[test]
fn sfs_amplitude_on_camera_frames_is_within_fifteen_percent() {
    let light = Light::new(33.0, 20.0);
    let cam = CameraModel {
        light,
        seed: 7,
        ..CameraModel::default()
    };
    let (frames, truth) = camera_sequence(0.0, 5, &cam);
    let e = estimate_shading(&frames, &light).unwrap();
    let ratio = |ambient: f32| {
        let params = SfsParams {
            light,
            ambient,
            ..SfsParams::default()
        };
        let solver = SfsSolver::new(COLS, ROWS, &params).unwrap();
        frames
            .iter()
            .zip(&truth)
            .map(|(f, h)| height_std(&solver.solve(f).unwrap()) / height_std(h))
            .sum::<f32>()
            / frames.len() as f32
    };
    let (with, given) = (ratio(e.ambient), ratio(cam.ambient));
    // The default camera's sheen adds positive image skewness that masks the darkening
    // signature, so the estimate falls back to a = 0 (`clamped`); measured ratios 0.93–0.95
    // (estimated) and 1.09–1.10 (true ambient given) on six seas, `examples/camera_eval.rs`.
    println!(
        "estimated a {:.3} (true {}, clamped {}), ρ {:.3}: amplitude ratio {with:.3} \
         (true a given: {given:.3})",
        e.ambient, cam.ambient, e.clamped, e.albedo
    );
    assert!((with - 1.0).abs() <= 0.15, "amplitude ratio {with}");
    assert!(
        (given - 1.0).abs() <= 0.15,
        "amplitude ratio with the true ambient {given}"
    );
}

#[test]
fn tilt_sign_is_ambiguous_on_a_gaussian_sea_and_decided_on_skewed_crests() {
    let light = Light::new(33.0, 20.0);
    let cam = CameraModel {
        light,
        seed: 11,
        ..CameraModel::default()
    };
    let (gauss, _) = camera_sequence(0.0, 2, &cam);
    let g = estimate_light_frames(&gauss).unwrap();
    let (stokes, _) = camera_sequence(0.08, 2, &cam);
    let s = estimate_light_frames(&stokes).unwrap();
    println!("gaussian: {:?}\nstokes: {:?}", g.sign, s.sign);
    assert!(g.sign.ambiguous, "{g:?}");
    assert!(!s.sign.ambiguous, "{s:?}");
    let d = (s.light.tilt_deg - light.tilt_deg + 540.0).rem_euclid(360.0) - 180.0;
    assert!(
        d.abs() < 30.0,
        "skewed crests must pick the true sun: {s:?}"
    );
    // Both candidates are returned: same slant, opposite azimuths.
    for e in [&g, &s] {
        assert_eq!(e.alternative.slant_deg, e.light.slant_deg);
        let opp = (e.alternative.tilt_deg - e.light.tilt_deg).rem_euclid(360.0);
        assert!((opp - 180.0).abs() < 1e-3, "{e:?}");
    }
}
