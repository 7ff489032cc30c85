//! `fluidrec stitch`: the chunks of one long video (`reconstruct --frames A..B --overlap K`)
//! joined into one result folder in the usual layout, as if the video had been reconstructed
//! in one run: frames renumbered to their place in the video, `run.json` merged (each chunk's
//! parameters and timings kept under `parameters.chunks`), fluid particle ids made unique
//! across chunks, and the preview's plots and page made for the whole video. The folder is
//! written like every output: into a temporary folder, renamed into place at the end.
//!
//! A chunk's heights are the single run's (its sequence passes read the whole video); its
//! fluid is an equally good guided fluid warmed up over the overlap, not the single run's
//! particles (ARCHITECTURE.md, "Long videos in chunks").

use crate::manifest::{ChunkInfo, FrameRecord, RunManifest, frame_path};
use crate::output::{OutputDir, create_subdir};
use crate::pipeline::ChunkRange;
use anyhow::{Context, Result, bail, ensure};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The per-frame kinds a chunk may hold, copied (fluid PLY rewritten with new ids).
const KINDS: [(&str, &str); 4] = [
    ("heights", "npy"),
    ("targets", "ply"),
    ("fluid", "ply"),
    ("surface", "npy"),
];

/// The per-frame preview images.
const PREVIEW_KINDS: [&str; 2] = ["maps", "view"];

/// What [`stitch`] made.
#[derive(Debug)]
pub struct Stitched {
    /// The merged manifest, as written.
    pub manifest: RunManifest,
    /// The frames where a chunk begins (the first frame after each seam), in the output's
    /// numbering.
    pub seams: Vec<usize>,
}

/// Join `chunks` (result folders of chunks of one video, in any order) into `out`, replacing
/// an existing result there only with `force`. Refused before anything is written: folders
/// that are not chunks, chunks of different videos or settings, gaps and overlaps between
/// them.
pub fn stitch(chunks: &[PathBuf], out: &Path, force: bool) -> Result<Stitched> {
    ensure!(!chunks.is_empty(), "no chunk folders given");
    let mut read: Vec<(PathBuf, RunManifest, ChunkInfo)> = chunks
        .iter()
        .map(|dir| {
            let m = RunManifest::read(dir)?;
            let chunk = m.chunk.with_context(|| {
                format!(
                    "{} is not a chunk of a video (its run.json has no `chunk`: made without \
                     --overlap)",
                    dir.display()
                )
            })?;
            check_chunk(dir, &m, &chunk)?;
            Ok((dir.clone(), m, chunk))
        })
        .collect::<Result<_>>()?;
    read.sort_by_key(|(_, _, c)| c.range.start);
    let (first_dir, first, first_chunk) = &read[0];
    let reference = comparable(first);
    for (dir, m, c) in &read[1..] {
        ensure!(
            comparable(m) == reference,
            "{} and {} are not chunks of one run: {}",
            first_dir.display(),
            dir.display(),
            first_difference(&reference, &comparable(m))
        );
        ensure!(
            c.range.sequence_frames == first_chunk.range.sequence_frames
                && c.stride == first_chunk.stride,
            "{} and {} are chunks of videos of different lengths ({} and {} frames)",
            first_dir.display(),
            dir.display(),
            first_chunk.range.sequence_frames,
            c.range.sequence_frames
        );
    }
    for pair in read.windows(2) {
        let ((a_dir, _, a), (b_dir, _, b)) = (&pair[0], &pair[1]);
        ensure!(
            a.range.end == b.range.start,
            "{} holds frames {}..{} and {} holds {}..{}: {}",
            a_dir.display(),
            a.range.start,
            a.range.end,
            b_dir.display(),
            b.range.start,
            b.range.end,
            if a.range.end < b.range.start {
                format!("frames {}..{} are missing", a.range.end, b.range.start)
            } else {
                "they overlap".to_string()
            }
        );
    }
    let inputs: Vec<&Path> = read.iter().map(|(d, _, _)| d.as_path()).collect();
    let dir = OutputDir::create(out, force, &inputs)?;
    let stitched = write_stitched(dir.path(), &read)?;
    dir.commit()?;
    Ok(stitched)
}

/// A chunk's manifest agrees with itself: its range is possible and it holds one record per
/// frame of it.
fn check_chunk(dir: &Path, m: &RunManifest, c: &ChunkInfo) -> Result<()> {
    let r = &c.range;
    ensure!(
        r.guided_from <= r.start
            && r.start < r.end
            && r.end <= r.read_end
            && r.read_end <= r.sequence_frames
            && c.stride >= 1,
        "{}: run.json's chunk {}..{} (guided from {}, read to {}, of {} frames) is impossible",
        dir.display(),
        r.start,
        r.end,
        r.guided_from,
        r.read_end,
        r.sequence_frames
    );
    ensure!(
        m.frames.len() == r.kept() && m.input.frames == r.kept(),
        "{}: run.json records {} frames for the chunk's {}",
        dir.display(),
        m.frames.len(),
        r.kept()
    );
    Ok(())
}

/// The parts of a manifest that all chunks of one run share: everything but the frames, the
/// timings, the chunk, the settled start and what the frames calibrated.
fn comparable(m: &RunManifest) -> serde_json::Value {
    let mut config = m
        .parameters
        .get("config")
        .cloned()
        .unwrap_or(serde_json::Value::Null);
    if let Some(c) = config.as_object_mut() {
        // Which frames, and with how many threads (results do not depend on it).
        for key in ["start", "end", "overlap", "threads"] {
            c.remove(key);
        }
    }
    let mut light = serde_json::to_value(&m.light).unwrap_or_default();
    if let Some(l) = light.as_object_mut() {
        // A calibrated albedo is the mean over the chunk's frames.
        l.remove("albedo");
    }
    serde_json::json!({
        "version": m.version,
        "command": m.command,
        "input": [m.input.name, m.input.cols, m.input.rows],
        "domain": m.domain,
        "light": light,
        "sites": m.particles.sites,
        "spacing": m.particles.spacing,
        "method": m.particles.method,
        "config": config,
        "outputs": m.outputs,
    })
}

/// The first key where two [`comparable`] values differ, for the message.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value) -> String {
    match (a.as_object(), b.as_object()) {
        (Some(a), Some(b)) => {
            for (key, va) in a {
                let vb = b.get(key).unwrap_or(&serde_json::Value::Null);
                if va != vb {
                    if let (Some(_), Some(_)) = (va.as_object(), vb.as_object()) {
                        return format!("{key}.{}", first_difference(va, vb));
                    }
                    return format!("{key} is {va} against {vb}");
                }
            }
            "they differ".into()
        }
        _ => format!("{a} against {b}"),
    }
}

/// Copy every chunk's files into `dir` in the video's numbering and write the merged
/// manifest and previews.
fn write_stitched(dir: &Path, read: &[(PathBuf, RunManifest, ChunkInfo)]) -> Result<Stitched> {
    let (_, first, first_chunk) = &read[0];
    let origin = first_chunk.range.start;
    let kinds: Vec<(&str, &str)> = KINDS
        .into_iter()
        .filter(|(kind, _)| first.outputs.contains_key(*kind))
        .collect();
    let previews = first.outputs.contains_key("preview");
    for (kind, _) in &kinds {
        create_subdir(&dir.join(kind), 1)?;
    }
    let mut records: Vec<FrameRecord> = Vec::new();
    let mut timings: BTreeMap<String, f64> = BTreeMap::new();
    let mut chunk_notes = Vec::new();
    let mut seams = Vec::new();
    // Fluid ids: each chunk's from past the largest of the chunks before it.
    let mut id_offset: u64 = 0;
    let mut albedo_weighted = 0.0f64;
    for (chunk_dir, m, c) in read {
        let at = c.range.start - origin;
        if at > 0 {
            seams.push(at);
        }
        let mut largest_id: Option<u32> = None;
        for (kind, ext) in &kinds {
            for j in 0..c.range.kept() {
                let from = frame_path(chunk_dir, kind, j, ext);
                let to = frame_path(dir, kind, at + j, ext);
                if *kind == "fluid" {
                    let top = renumber_fluid(&from, &to, id_offset)?;
                    largest_id = largest_id.max(top);
                } else {
                    std::fs::copy(&from, &to).with_context(|| {
                        format!("cannot copy {} to {}", from.display(), to.display())
                    })?;
                }
            }
        }
        if previews {
            copy_previews(chunk_dir, dir, at, c.range.kept())?;
        }
        if let Some(top) = largest_id {
            id_offset += u64::from(top) + 1;
        }
        records.extend(m.frames.iter().cloned().map(|mut r| {
            r.index += at;
            r
        }));
        for (stage, s) in &m.timings {
            *timings.entry(stage.clone()).or_default() += s;
        }
        if let Some(l) = &m.light {
            albedo_weighted += f64::from(l.albedo) * c.range.kept() as f64;
        }
        chunk_notes.push(serde_json::json!({
            "folder": chunk_dir.display().to_string(),
            "chunk": c,
            "frames": [at, at + c.range.kept()],
            "delta_h": m.particles.delta_h,
            "parameters": m.parameters,
            "timings": m.timings,
        }));
    }
    let last = &read[read.len() - 1].2;
    let n = records.len();
    let whole = ChunkRange {
        start: origin,
        end: last.range.end,
        guided_from: first_chunk.range.guided_from,
        read_end: last.range.read_end,
        sequence_frames: first_chunk.range.sequence_frames,
    };
    let mut parameters = first.parameters.clone();
    if let Some(p) = parameters.as_object_mut() {
        p.insert("chunks".into(), serde_json::Value::Array(chunk_notes));
    }
    let manifest = RunManifest {
        input: crate::manifest::InputInfo {
            frames: n,
            ..first.input.clone()
        },
        light: first.light.clone().map(|mut l| {
            l.albedo = (albedo_weighted / n as f64) as f32;
            l
        }),
        parameters,
        timings,
        frames: records,
        // The whole video is no chunk; a run of consecutive chunks still is one.
        chunk: (whole.start > 0 || whole.end < whole.sequence_frames).then_some(ChunkInfo {
            range: whole,
            overlap: first_chunk.overlap,
            stride: first_chunk.stride,
        }),
        ..first.clone()
    };
    if previews {
        let seam_list: Vec<String> = seams.iter().map(|s| s.to_string()).collect();
        let note = format!(
            "stitched from {} chunks; the first frame after each seam: {}",
            read.len(),
            if seam_list.is_empty() {
                "none".to_string()
            } else {
                seam_list.join(", ")
            }
        );
        crate::preview::write_preview_summary(
            &dir.join("preview"),
            n,
            &manifest.frames,
            &manifest.timings,
            &[note],
        )?;
    }
    manifest.validate().context("the stitched run.json")?;
    manifest.write(dir)?;
    Ok(Stitched { manifest, seams })
}

/// Write the fluid PLY `from` to `to` with every id raised by `offset`; the largest id read.
fn renumber_fluid(from: &Path, to: &Path, offset: u64) -> Result<Option<u32>> {
    // The reader's errors name the file.
    let mut data = sph_core::ply::read_ply(from)?;
    let largest = data.ids.iter().copied().max();
    for id in &mut data.ids {
        let raised = u64::from(*id) + offset;
        let Ok(raised) = u32::try_from(raised) else {
            bail!(
                "{}: particle ids beyond 2³² once the chunks before it are counted",
                from.display()
            );
        };
        *id = raised;
    }
    sph_core::ply::write_ply(
        to,
        &sph_core::ply::PlyParticles {
            positions: &data.positions,
            velocities: &data.velocities,
            densities: data.densities.as_deref(),
            ids: &data.ids,
            layers: data.layers.as_deref(),
        },
    )
    .with_context(|| format!("cannot write {}", to.display()))?;
    Ok(largest)
}

/// The chunk's per-frame preview images and, from the first chunk, the camera's view.
fn copy_previews(chunk: &Path, dir: &Path, at: usize, kept: usize) -> Result<()> {
    let (src, dst) = (chunk.join("preview"), dir.join("preview"));
    for sub in PREVIEW_KINDS {
        if !src.join(sub).is_dir() {
            continue;
        }
        create_subdir(&dst.join(sub), 2)?;
        for j in 0..kept {
            let from = src.join(sub).join(format!("{j:04}.png"));
            let to = dst.join(sub).join(format!("{:04}.png", at + j));
            std::fs::copy(&from, &to)
                .with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
        }
    }
    let camera = src.join("camera.png");
    if at == 0 && camera.is_file() {
        std::fs::copy(&camera, dst.join("camera.png"))
            .with_context(|| format!("cannot copy {}", camera.display()))?;
    }
    Ok(())
}
