//! A long video in chunks (issue 35): `reconstruct --frames A..B --overlap K` per chunk, then
//! `fluidrec stitch`, against the single run of the same video. The heights and target
//! particles are the single run's byte for byte; the fluid is another guided fluid, judged by
//! its error against the true surface; the stitched folder is one result.

use crate::common::{fluidrec_output, s};
use fluidrec::manifest::RunManifest;
use sfs::npy::read_npy_f32;
use sfs::synthetic::SyntheticVideo;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

fn video() -> SyntheticVideo {
    SyntheticVideo {
        cols: 64,
        rows: 48,
        frames: 36,
        width: 0.64,
        amplitude: 0.016,
        ..SyntheticVideo::default()
    }
}

/// `fluidrec reconstruct frames --out OUT` with the video's light and a small fluid.
fn reconstruct(v: &SyntheticVideo, frames: &Path, out: &Path, extra: &[&str]) -> String {
    let l = v.light.direction();
    let light = format!("{},{},{}", l[0], l[1], l[2]);
    let width = v.width.to_string();
    let mut args = vec![
        "reconstruct",
        s(frames),
        "--out",
        s(out),
        "--light",
        &light,
        "--width",
        &width,
        "--spacing",
        "0.02",
        "--fps",
        "25",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let (ok, text) = fluidrec_output(&args);
    assert!(ok, "reconstruct {extra:?}: {text}");
    text
}

/// The level-removed RMS difference of `surface` from the true heights, over their σ.
fn surface_error(surface: &Path, truth: &sfs::HeightField) -> f64 {
    let (_, _, data) = read_npy_f32(surface).unwrap();
    let pairs: Vec<(f64, f64)> = data
        .iter()
        .zip(&truth.data)
        .filter(|(a, _)| a.is_finite())
        .map(|(&a, &t)| (f64::from(a), f64::from(t)))
        .collect();
    let n = pairs.len() as f64;
    let mean_d = pairs.iter().map(|(a, t)| a - t).sum::<f64>() / n;
    let mean_t = truth.data.iter().map(|&t| f64::from(t)).sum::<f64>() / truth.data.len() as f64;
    let var_t = truth
        .data
        .iter()
        .map(|&t| (f64::from(t) - mean_t).powi(2))
        .sum::<f64>()
        / truth.data.len() as f64;
    let mse = pairs
        .iter()
        .map(|(a, t)| (a - t - mean_d).powi(2))
        .sum::<f64>()
        / n;
    (mse / var_t).sqrt()
}

/// The ids of a fluid PLY.
fn ids(path: &Path) -> HashSet<u32> {
    sph_core::ply::read_ply(path)
        .unwrap()
        .ids
        .into_iter()
        .collect()
}

#[test]
fn chunks_stitch_into_the_single_runs_heights_and_an_equally_good_fluid() {
    let v = video();
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for k in 0..v.frames {
        sfs::save_png(&v.frame(k), &frames.join(format!("{k:04}.png"))).unwrap();
    }
    let full = tmp.path().join("full");
    reconstruct(&v, &frames, &full, &[]);
    // Chunks that do not fall on the frame window's bounds; the last one runs to the end.
    let bounds = [(0, 14), (14, 27), (27, 36)];
    let chunks: Vec<PathBuf> = bounds
        .iter()
        .map(|&(a, b)| {
            let out = tmp.path().join(format!("chunk{a}"));
            let range = if b == v.frames {
                format!("{a}..")
            } else {
                format!("{a}..{b}")
            };
            reconstruct(&v, &frames, &out, &["--frames", &range, "--overlap", "6"]);
            out
        })
        .collect();
    for (dir, &(a, b)) in chunks.iter().zip(&bounds) {
        let m = RunManifest::read(dir).unwrap();
        let c = m.chunk.expect("a chunk's run.json records it");
        assert_eq!((c.range.start, c.range.end), (a, b));
        assert_eq!(c.range.guided_from, a.saturating_sub(6));
        assert_eq!(c.range.read_end, (b + 1).min(v.frames));
        assert_eq!(m.frames.len(), b - a);
    }

    // Joined in any order.
    let stitched = tmp.path().join("stitched");
    let (ok, text) = fluidrec_output(&[
        "stitch",
        s(&chunks[2]),
        s(&chunks[0]),
        s(&chunks[1]),
        "--out",
        s(&stitched),
    ]);
    assert!(ok, "{text}");
    assert!(
        text.contains("36 frames from 3 chunks") && text.contains("seam: 14, 27"),
        "{text}"
    );
    let m = RunManifest::read(&stitched).unwrap();
    assert_eq!(m.input.frames, v.frames);
    assert!(m.chunk.is_none(), "the whole video is no chunk");
    let indices: Vec<usize> = m.frames.iter().map(|f| f.index).collect();
    assert_eq!(indices, (0..v.frames).collect::<Vec<_>>());
    assert_eq!(m.parameters["chunks"].as_array().unwrap().len(), 3);
    assert!(stitched.join("preview/index.html").is_file());
    assert!(stitched.join("preview/maps/0035.png").is_file());

    // The heights and targets are the single run's; chunk 0 (no overlap to warm up) is the
    // single run's fluid too.
    let same = |kind: &str, ext: &str, k: usize| {
        let name = format!("{kind}/{k:04}.{ext}");
        std::fs::read(stitched.join(&name)).unwrap() == std::fs::read(full.join(&name)).unwrap()
    };
    for k in 0..v.frames {
        assert!(same("heights", "npy", k), "heights of frame {k}");
        assert!(same("targets", "ply", k), "targets of frame {k}");
    }
    for k in 0..14 {
        assert!(same("fluid", "ply", k), "fluid of frame {k}");
    }
    // Fluid ids: a particle of one chunk is no particle of another.
    let (first, second, third) = (
        ids(&stitched.join("fluid/0013.ply")),
        ids(&stitched.join("fluid/0014.ply")),
        ids(&stitched.join("fluid/0027.ply")),
    );
    assert!(first.is_disjoint(&second) && second.is_disjoint(&third));

    // The chunks' fluid, after the first frame of each seam, is as good as the single run's
    // (two guided fluids are not equal: a 1 % change of the step cap moves the surface by
    // ~0.13σ; ARCHITECTURE.md, "Long videos in chunks").
    let mut errors = (0.0, 0.0);
    let judged: Vec<usize> = (1..v.frames).filter(|&k| k != 14 && k != 27).collect();
    for &k in &judged {
        let truth = v.heights(k);
        let name = format!("surface/{k:04}.npy");
        errors.0 += surface_error(&full.join(&name), &truth);
        errors.1 += surface_error(&stitched.join(&name), &truth);
    }
    let (single, chunked) = (
        errors.0 / judged.len() as f64,
        errors.1 / judged.len() as f64,
    );
    eprintln!("surface error: single run {single:.3}σ, stitched chunks {chunked:.3}σ");
    assert!(chunked <= single + 0.02, "{chunked} against {single}");
    assert!(single < 0.6, "{single}");
}

#[test]
fn stitch_refuses_what_is_not_one_video_in_chunks() {
    let v = SyntheticVideo {
        frames: 12,
        ..video()
    };
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for k in 0..v.frames {
        sfs::save_png(&v.frame(k), &frames.join(format!("{k:04}.png"))).unwrap();
    }
    let run = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(name);
        reconstruct(&v, &frames, &out, &[&["--no-previews"], extra].concat());
        out
    };
    let a = run("a", &["--frames", "0..4", "--overlap", "2"]);
    let c = run("c", &["--frames", "8..", "--overlap", "2"]);
    let whole = run("whole", &[]);
    let other = run(
        "other",
        &["--frames", "4..8", "--overlap", "2", "--lowpass", "2"],
    );
    let out = tmp.path().join("out");
    let refused = |chunks: &[&Path], expect: &str| {
        let mut args = vec!["stitch"];
        args.extend(chunks.iter().map(|p| s(p)));
        args.extend(["--out", s(&out)]);
        let (ok, text) = fluidrec_output(&args);
        assert!(!ok && text.contains(expect), "{chunks:?}: {text}");
        assert!(!out.exists(), "nothing is written when refused");
    };
    refused(&[&a, &c], "frames 4..8 are missing");
    refused(&[&a, &whole], "is not a chunk");
    refused(&[&a, &other, &c], "lowpass_sigma_px");
    refused(&[&a, &a], "they overlap");
    // The plan counts what the chunk reads: its frames, the overlap and one after.
    let l = v.light.direction();
    let (ok, text) = fluidrec_output(&[
        "reconstruct",
        s(&frames),
        "--plan",
        "--frames",
        "4..8",
        "--overlap",
        "3",
        "--light",
        &format!("{},{},{}", l[0], l[1], l[2]),
    ]);
    assert!(ok, "{text}");
    let plan: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(plan["video_frames"], 12);
    assert_eq!(plan["frames"], 4);
    assert_eq!(plan["guided_frames"], 8);
    assert!(plan["memory_bytes"].as_u64().unwrap() > 1 << 20);
    // A chunk must start on a frame the whole video keeps.
    let (ok, text) = fluidrec_output(&[
        "reconstruct",
        s(&frames),
        "--plan",
        "--frames",
        "3..8",
        "--stride",
        "2",
        "--overlap",
        "1",
    ]);
    assert!(!ok && text.contains("multiple of the stride"), "{text}");
}
