//! Feature fusion with the dynamic weight (paper §6.2, eq. 12).

use crate::lattice::{CellGrid, cell, ring};
use crate::weight::{WeightParams, dynamic_weight};
use crate::{
    EditError, Feature, Selection, TargetParticles, check_frame, check_spacing, surface_bounds,
    surface_indices,
};
use serde::{Deserialize, Serialize};
use sph_core::{Real, Vec3};

/// Where and how the feature is laid onto the scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Placement {
    /// Where the feature's anchor ([`Feature::anchor`]) goes, `[x, y]`; `None` (default): the
    /// centroid of the edited area M.
    pub position: Option<[Real; 2]>,
    /// Rotation about the anchor, degrees counter-clockwise seen from the top. Default 0.
    pub rotation_deg: Real,
    /// Horizontal scale of the feature (0.001 to 1000). Default 1. Horizontal velocities
    /// scale with it.
    pub scale: Real,
    /// Scale of the feature's heights (relative to its local mean) and vertical velocities.
    /// Default 1.
    pub height_scale: Real,
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            position: None,
            rotation_deg: 0.0,
            scale: 1.0,
            height_scale: 1.0,
        }
    }
}

/// A half-open range of frame indices `start..end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameRange {
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
}

/// What happens when the edited scene frames outnumber the feature's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Timing {
    /// Start the feature's frames over (default).
    #[default]
    Loop,
    /// Hold the feature's last frame.
    Clamp,
}

/// Parameters of [`fuse`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FuseParams {
    /// Position, rotation and scale of the feature.
    pub placement: Placement,
    /// Scene frames to edit; `None` (default): all. Frames outside are copied unchanged.
    pub scene_frames: Option<FrameRange>,
    /// Feature frames to use; `None` (default): all. Scene frame `start + k` gets feature
    /// frame `start + k` of this range, looped or clamped by `timing`.
    pub feature_frames: Option<FrameRange>,
    /// Loop or clamp the feature's frames. Default loop.
    pub timing: Timing,
    /// The dynamic weight (ϖ, τ, what the counts count).
    pub weight: WeightParams,
    /// Width of the ring around the fused area whose mean height is the scene's local mean,
    /// in lattice cells, as [`crate::ExtractParams::ring_width`]. Default 2.
    pub ring_width: usize,
    /// Accept a feature of another particle spacing and resample it bilinearly onto the
    /// scene's lattice. Default false: refuse with [`EditError::SpacingMismatch`].
    pub resample: bool,
}

impl Default for FuseParams {
    fn default() -> Self {
        Self {
            placement: Placement::default(),
            scene_frames: None,
            feature_frames: None,
            timing: Timing::Loop,
            weight: WeightParams::default(),
            ring_width: 2,
            resample: false,
        }
    }
}

/// What the fusion did in one scene frame. Serialises as the fusion report of a manifest
/// (every field but the per-particle `zeta`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameFusion {
    /// The scene frame.
    pub scene_frame: usize,
    /// The feature frame fused into it.
    pub feature_frame: usize,
    /// Particles of M under the placed feature (the fused area), all of which got a weight.
    pub fused: usize,
    /// Of those, particles with ζ > 0 (the rest lie on the edge).
    pub weighted: usize,
    /// The largest ζ.
    pub max_zeta: Real,
    /// The threshold ϖ (particles).
    pub varpi: Real,
    /// The proportion coefficient τ.
    pub tau: Real,
    /// The scene's local mean height the feature's relative heights were added to.
    pub base: Real,
    /// `(id, ζ)` of every particle of the fused area.
    #[serde(skip)]
    pub zeta: Vec<(u32, Real)>,
}

/// The fused sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Fusion {
    /// Every scene frame's surface layer (edited where the feature lay, else copied); rebuild
    /// the lower layers with [`Fusion::frame_targets`].
    pub frames: Vec<TargetParticles>,
    /// One entry per edited frame.
    pub report: Vec<FrameFusion>,
}

/// Fuse the feature S into the edited area M of a scene (spacing `spacing`).
///
/// Per edited frame: the feature is placed (its anchor at `placement.position`, rotated,
/// scaled); the fused area is the particles of M whose (x, y) falls on a site of the placed
/// feature (M ∩ S on the temporary grid, which covers both); their dynamic weights ζ come from
/// [`dynamic_weight`] over that area, so ζ = 0 on its edge (the edge of M, or of S where S is
/// smaller); and
///
/// `H = H_M (1 − ζ) + (H̄ + H_S) ζ` (eq. 12), `V = V_M (1 − ζ) + V_S ζ`,
///
/// with `H_S` the feature's relative height sampled bilinearly at the particle, `H̄` the
/// scene's local mean (the mean height of the ring around the fused area, as in
/// [`crate::extract`]) and `V_S` the feature's velocity turned with it. Positions (x, y),
/// ids and particles of M outside the feature are unchanged (`r(x, y)` of M̂ is that of M).
///
/// # Errors
/// [`EditError::EmptySelection`] when M holds no surface particle of an edited frame,
/// [`EditError::OutsideScene`] when the position is outside the scene,
/// [`EditError::NoOverlap`] when the placed feature misses M,
/// [`EditError::FramesDoNotOverlap`] for frame ranges outside the sequences,
/// [`EditError::SpacingMismatch`] for a feature of another spacing without `resample`.
pub fn fuse(
    scene: &[TargetParticles],
    spacing: Real,
    area: &Selection,
    feature: &Feature,
    params: &FuseParams,
) -> Result<Fusion, EditError> {
    check_spacing(spacing)?;
    check_placement(&params.placement)?;
    feature.validate()?;
    if (feature.spacing - spacing).abs() > 1e-4 * spacing && !params.resample {
        return Err(EditError::SpacingMismatch {
            feature: feature.spacing,
            scene: spacing,
        });
    }
    if scene.is_empty() {
        return Err(EditError::InvalidInput("the scene has no frame".into()));
    }
    if area.is_empty() {
        return Err(EditError::EmptySelection(
            "the edited area M is empty".into(),
        ));
    }
    let scene_range = resolve(params.scene_frames, scene.len(), "scene")?;
    let feature_range = resolve(params.feature_frames, feature.len(), "feature")?;

    let mut frames: Vec<TargetParticles> = Vec::with_capacity(scene.len());
    for (s, frame) in scene.iter().enumerate() {
        check_frame(frame, &format!("scene frame {s}"))?;
        frames.push(surface_only(frame));
    }

    let (sin, cos) = params.placement.rotation_deg.to_radians().sin_cos();
    let scale = params.placement.scale;
    let height_scale = params.placement.height_scale;
    let mut position = params.placement.position;
    let mut samplers: Vec<Option<Sampler>> = vec![None; feature.len()];
    let mut report = Vec::with_capacity(scene_range.end - scene_range.start);
    for s in scene_range.clone() {
        let k = s - scene_range.start;
        let len = feature_range.end - feature_range.start;
        let f = feature_range.start
            + match params.timing {
                Timing::Loop => k % len,
                Timing::Clamp => k.min(len - 1),
            };
        let frame = &mut frames[s];
        let in_m: Vec<bool> = frame.ids.iter().map(|&id| area.contains(id)).collect();
        if !in_m.contains(&true) {
            return Err(EditError::EmptySelection(format!(
                "none of the {} ids of the edited area M is a surface particle of scene frame {s}",
                area.len()
            )));
        }
        let pos = match position {
            Some(p) => p,
            None => {
                let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0usize);
                for (k, p) in frame.positions.iter().enumerate() {
                    if in_m[k] {
                        (sx, sy, n) = (sx + p.x as f64, sy + p.y as f64, n + 1);
                    }
                }
                [(sx / n as f64) as Real, (sy / n as f64) as Real]
            }
        };
        let bounds = surface_bounds(frame).expect("M is not empty");
        let margin = 0.5 * spacing;
        if pos[0] < bounds[0] - margin
            || pos[0] > bounds[2] + margin
            || pos[1] < bounds[1] - margin
            || pos[1] > bounds[3] + margin
        {
            return Err(EditError::OutsideScene {
                what: format!("the feature position ({}, {})", pos[0], pos[1]),
                bounds,
            });
        }
        position = Some(pos);

        if samplers[f].is_none() {
            samplers[f] = Some(Sampler::new(&feature.frames[f], feature.spacing)?);
        }
        let sampler = samplers[f].as_ref().expect("just built");
        // The fused area: particles of M on a site of the placed feature, with the sample.
        let mut fused: Vec<(usize, Real, Vec3)> = Vec::new();
        for (k, p) in frame.positions.iter().enumerate() {
            if !in_m[k] {
                continue;
            }
            let (dx, dy) = ((p.x - pos[0]) / scale, (p.y - pos[1]) / scale);
            let q = [
                feature.anchor[0] + cos * dx + sin * dy,
                feature.anchor[1] - sin * dx + cos * dy,
            ];
            if !(q[0].is_finite() && q[1].is_finite()) {
                continue;
            }
            if let Some((h, v)) = sampler.sample(q) {
                let vh = [cos * v.x - sin * v.y, sin * v.x + cos * v.y];
                fused.push((
                    k,
                    h,
                    Vec3::new(scale * vh[0], scale * vh[1], height_scale * v.z),
                ));
            }
        }
        if fused.is_empty() {
            return Err(EditError::NoOverlap {
                position: pos,
                frame: s,
            });
        }
        let points: Vec<[Real; 2]> = fused
            .iter()
            .map(|&(k, _, _)| [frame.positions[k].x, frame.positions[k].y])
            .collect();
        let weight = dynamic_weight(&points, spacing, &params.weight)?;

        // The scene's local mean: the ring around the fused area.
        let all: Vec<[Real; 2]> = frame.positions.iter().map(|p| [p.x, p.y]).collect();
        let grid = CellGrid::build(&all, spacing)?;
        let mut inner = vec![false; frame.len()];
        for &(k, _, _) in &fused {
            inner[k] = true;
        }
        let around = ring(&grid, &inner, params.ring_width);
        let mean = |it: &mut dyn Iterator<Item = usize>| {
            let (s, n) = it.fold((0.0f64, 0usize), |(s, n), k| {
                (s + frame.positions[k].z as f64, n + 1)
            });
            (n > 0).then(|| (s / n as f64) as Real)
        };
        let base = mean(&mut around.iter().copied())
            .or_else(|| mean(&mut fused.iter().map(|f| f.0)))
            .expect("the fused area is not empty");

        for (e, &(k, h, v)) in fused.iter().enumerate() {
            let zeta = weight.zeta[e];
            let z = frame.positions[k].z;
            frame.positions[k].z = z * (1.0 - zeta) + (base + height_scale * h) * zeta;
            frame.velocities[k] = frame.velocities[k] * (1.0 - zeta) + v * zeta;
        }
        report.push(FrameFusion {
            scene_frame: s,
            feature_frame: f,
            fused: fused.len(),
            weighted: weight.zeta.iter().filter(|&&z| z > 0.0).count(),
            max_zeta: weight.zeta.iter().copied().fold(0.0, Real::max),
            varpi: weight.varpi,
            tau: weight.tau,
            base,
            zeta: fused
                .iter()
                .zip(&weight.zeta)
                .map(|(&(k, _, _), &z)| (frame.ids[k], z))
                .collect(),
        });
    }
    Ok(Fusion { frames, report })
}

fn check_placement(p: &Placement) -> Result<(), EditError> {
    let bad = |name, reason: String| Err(EditError::InvalidParameter { name, reason });
    if let Some(pos) = p.position
        && !pos.iter().all(|c| c.is_finite())
    {
        return bad("position", format!("{pos:?} is not finite"));
    }
    if !p.rotation_deg.is_finite() {
        return bad("rotation_deg", format!("{} is not finite", p.rotation_deg));
    }
    if !(1e-3..=1e3).contains(&p.scale) {
        return bad("scale", format!("must be in 0.001..1000 (got {})", p.scale));
    }
    // A feature's waves a hundred times taller (or inverted) is already far beyond water
    // that a fluid can carry; `1e30` used to reach the neighbour grid as a height.
    if !(p.height_scale.is_finite() && p.height_scale.abs() <= 100.0) {
        return bad(
            "height_scale",
            format!("must be in -100..=100 (got {})", p.height_scale),
        );
    }
    Ok(())
}

/// The requested range clipped to `0..available`, or the error naming both.
fn resolve(
    range: Option<FrameRange>,
    available: usize,
    what: &'static str,
) -> Result<std::ops::Range<usize>, EditError> {
    let r = range.unwrap_or(FrameRange {
        start: 0,
        end: available,
    });
    if r.start >= r.end || r.start >= available {
        return Err(EditError::FramesDoNotOverlap {
            what,
            start: r.start,
            end: r.end,
            available,
        });
    }
    Ok(r.start..r.end.min(available))
}

fn surface_only(frame: &TargetParticles) -> TargetParticles {
    let keep = surface_indices(frame);
    TargetParticles {
        positions: keep.iter().map(|&k| frame.positions[k]).collect(),
        velocities: keep.iter().map(|&k| frame.velocities[k]).collect(),
        ids: keep.iter().map(|&k| frame.ids[k]).collect(),
        layers: vec![0; keep.len()],
    }
}

/// Bilinear sampling of one feature frame on its lattice.
#[derive(Debug, Clone)]
struct Sampler {
    grid: CellGrid,
    heights: Vec<Real>,
    velocities: Vec<Vec3>,
}

impl Sampler {
    fn new(frame: &TargetParticles, spacing: Real) -> Result<Self, EditError> {
        let surface = surface_indices(frame);
        let points: Vec<[Real; 2]> = surface
            .iter()
            .map(|&k| [frame.positions[k].x, frame.positions[k].y])
            .collect();
        Ok(Self {
            grid: CellGrid::build(&points, spacing)?,
            heights: surface.iter().map(|&k| frame.positions[k].z).collect(),
            velocities: surface.iter().map(|&k| frame.velocities[k]).collect(),
        })
    }

    /// Height and velocity at `q` (feature coordinates): `None` when the cell holding `q` has
    /// no feature site; else bilinear over the four surrounding sites, weights renormalised
    /// over those present.
    fn sample(&self, q: [Real; 2]) -> Option<(Real, Vec3)> {
        let d = self.grid.spacing;
        let (ci, cj) = cell(d, q[0], q[1]);
        let home = self.grid.point_in(ci, cj)?;
        let (fx, fy) = (q[0] / d - 0.5, q[1] / d - 0.5);
        let (i0, j0) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - i0, fy - j0);
        let (i0, j0) = (i0 as i64, j0 as i64);
        let (mut h, mut v, mut wsum) = (0.0, Vec3::zeros(), 0.0);
        for (di, dj, w) in [
            (0, 0, (1.0 - tx) * (1.0 - ty)),
            (1, 0, tx * (1.0 - ty)),
            (0, 1, (1.0 - tx) * ty),
            (1, 1, tx * ty),
        ] {
            if let Some(p) = self.grid.point_in(i0 + di, j0 + dj) {
                h += w * self.heights[p];
                v += w * self.velocities[p];
                wsum += w;
            }
        }
        if wsum > 1e-6 {
            Some((h / wsum, v / wsum))
        } else {
            Some((self.heights[home], self.velocities[home]))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategies::lattice;
    use crate::{ExtractParams, extract};
    use proptest::prelude::*;
    use std::collections::HashMap;

    const N: usize = 40;
    const D: Real = 0.01;

    fn disc(frame: &TargetParticles, c: [Real; 2], r: Real) -> Selection {
        frame
            .positions
            .iter()
            .zip(&frame.ids)
            .filter(|(p, _)| (p.x - c[0]).powi(2) + (p.y - c[1]).powi(2) <= r * r)
            .map(|(_, &id)| id)
            .collect()
    }

    fn gauss(c: [Real; 2], amp: Real, w: Real) -> impl Fn(Real, Real) -> Real {
        move |x, y| amp * (-((x - c[0]).powi(2) + (y - c[1]).powi(2)) / (w * w)).exp()
    }

    /// 4-neighbour pairs of the N × N lattice (ids j·N + i).
    fn pairs() -> Vec<(usize, usize)> {
        let mut out = vec![];
        for j in 0..N {
            for i in 0..N {
                if i + 1 < N {
                    out.push((j * N + i, j * N + i + 1));
                }
                if j + 1 < N {
                    out.push((j * N + i, (j + 1) * N + i));
                }
            }
        }
        out
    }

    fn max_step(frame: &TargetParticles, keep: impl Fn(usize, usize) -> bool) -> Real {
        pairs()
            .into_iter()
            .filter(|&(a, b)| keep(a, b))
            .map(|(a, b)| (frame.positions[a].z - frame.positions[b].z).abs())
            .fold(0.0, Real::max)
    }

    /// A fountain-like bump extracted from a calm scene, ready to fuse.
    fn bump_feature(frames: usize) -> Feature {
        let source: Vec<_> = (0..frames)
            .map(|f| {
                lattice(N, N, D, move |x, y| {
                    0.2 + gauss([0.1, 0.1], 0.03 + 0.01 * f as Real, 0.03)(x, y)
                })
            })
            .collect();
        let s = disc(&source[0], [0.1, 0.1], 0.08);
        extract(&source, D, &s, &ExtractParams::default()).unwrap()
    }

    fn wavy(f: usize) -> TargetParticles {
        let ph = f as Real * 0.3;
        lattice(N, N, D, move |x, y| {
            0.15 + 0.004 * (25.0 * x + ph).sin() * (18.0 * y).cos()
        })
    }

    #[test]
    fn edge_keeps_the_scene_and_the_inside_takes_the_feature() {
        let feature = bump_feature(1);
        let scene = vec![wavy(0)];
        let m = disc(&scene[0], [0.3, 0.3], 0.06);
        let params = FuseParams {
            placement: Placement {
                position: Some([0.3, 0.3]),
                ..Placement::default()
            },
            ..FuseParams::default()
        };
        let out = fuse(&scene, D, &m, &feature, &params).unwrap();
        let rep = &out.report[0];
        // M (r = 0.06) lies inside the feature (r = 0.08): the fused area is M.
        assert_eq!(rep.fused, m.len());
        let zeta: HashMap<u32, Real> = rep.zeta.iter().copied().collect();
        let (mut edge, mut deep) = (0, 0);
        for (&id, &z) in &zeta {
            let (i, j) = ((id as usize % N) as i64, (id as usize / N) as i64);
            let on_edge = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|&(a, b)| {
                let (ii, jj) = (i + a, j + b);
                !(0..N as i64).contains(&ii)
                    || !(0..N as i64).contains(&jj)
                    || !zeta.contains_key(&((jj as usize * N + ii as usize) as u32))
            });
            let (before, after) = (
                scene[0].positions[id as usize].z,
                out.frames[0].positions[id as usize].z,
            );
            if on_edge {
                edge += 1;
                assert_eq!(z, 0.0);
                assert_eq!(after, before, "the edge keeps H_M");
            } else {
                assert!(z > 0.0);
            }
            if z == 1.0 {
                deep += 1;
                // The feature's site 20 cells down-left, on top of the scene's local mean.
                let src = id as usize - 20 * N - 20;
                let fk = feature.frames[0]
                    .ids
                    .iter()
                    .position(|&fid| fid as usize == src)
                    .unwrap();
                let want = rep.base + feature.frames[0].positions[fk].z;
                assert!((after - want).abs() < 1e-5, "{after} vs {want}");
            }
        }
        assert!(edge > 10 && deep > 10, "edge {edge}, deep {deep}");
        assert!((rep.base - 0.15).abs() < 0.004);
        // ids, (x, y) and everything outside M unchanged.
        assert_eq!(out.frames[0].ids, scene[0].ids);
        for (k, (a, b)) in scene[0]
            .positions
            .iter()
            .zip(&out.frames[0].positions)
            .enumerate()
        {
            assert_eq!((a.x, a.y), (b.x, b.y));
            if !m.contains(scene[0].ids[k]) {
                assert_eq!(a.z, b.z);
            }
        }
    }

    #[test]
    fn velocities_follow_the_same_weights() {
        let feature = bump_feature(1);
        let scene = vec![wavy(0)];
        let m = disc(&scene[0], [0.3, 0.3], 0.1);
        let params = FuseParams {
            placement: Placement {
                position: Some([0.3, 0.3]),
                ..Placement::default()
            },
            ..FuseParams::default()
        };
        let out = fuse(&scene, D, &m, &feature, &params).unwrap();
        let rep = &out.report[0];
        // The fused area is the feature's disc (r = 0.08) inside M (r = 0.1): S's own edge.
        assert_eq!(rep.fused, feature.frames[0].len());
        let mut checked = 0;
        for &(id, z) in &rep.zeta {
            let k = id as usize;
            let src = k - 20 * N - 20;
            let fk = feature.frames[0]
                .ids
                .iter()
                .position(|&fid| fid as usize == src)
                .unwrap();
            let want = scene[0].velocities[k] * (1.0 - z) + feature.frames[0].velocities[fk] * z;
            assert!((out.frames[0].velocities[k] - want).norm() < 1e-5);
            checked += usize::from(z > 0.0 && z < 1.0);
        }
        assert!(checked > 20);
    }

    #[test]
    fn frames_loop_or_clamp_and_ranges_are_honoured() {
        let feature = bump_feature(2);
        let scene: Vec<_> = (0..5).map(wavy).collect();
        let m = disc(&scene[0], [0.3, 0.3], 0.06);
        let mut params = FuseParams::default();
        params.placement.position = Some([0.3, 0.3]);
        let used = |p: &FuseParams| -> Vec<(usize, usize)> {
            fuse(&scene, D, &m, &feature, p)
                .unwrap()
                .report
                .iter()
                .map(|r| (r.scene_frame, r.feature_frame))
                .collect()
        };
        assert_eq!(used(&params), vec![(0, 0), (1, 1), (2, 0), (3, 1), (4, 0)]);
        params.timing = Timing::Clamp;
        assert_eq!(used(&params), vec![(0, 0), (1, 1), (2, 1), (3, 1), (4, 1)]);
        params.scene_frames = Some(FrameRange { start: 1, end: 9 });
        params.feature_frames = Some(FrameRange { start: 1, end: 2 });
        assert_eq!(used(&params), vec![(1, 1), (2, 1), (3, 1), (4, 1)]);
        let out = fuse(&scene, D, &m, &feature, &params).unwrap();
        assert_eq!(
            out.frames[0], scene[0],
            "frames outside the range are copied"
        );
        assert_ne!(out.frames[1], scene[1]);
    }

    #[test]
    fn errors_name_the_problem() {
        let feature = bump_feature(2);
        let scene: Vec<_> = (0..3).map(wavy).collect();
        let m = disc(&scene[0], [0.3, 0.3], 0.06);
        let mut p = FuseParams {
            scene_frames: Some(FrameRange { start: 3, end: 8 }),
            ..FuseParams::default()
        };
        let err = fuse(&scene, D, &m, &feature, &p).unwrap_err();
        assert_eq!(
            err.to_string(),
            "scene frames 3..8 do not overlap the 3 frames it has (0..3)"
        );
        p.scene_frames = None;
        p.feature_frames = Some(FrameRange { start: 2, end: 4 });
        let err = fuse(&scene, D, &m, &feature, &p).unwrap_err();
        assert!(
            matches!(
                err,
                EditError::FramesDoNotOverlap {
                    what: "feature",
                    ..
                }
            ),
            "{err}"
        );
        p.feature_frames = None;
        p.placement.position = Some([1.0, 0.2]);
        let err = fuse(&scene, D, &m, &feature, &p).unwrap_err();
        assert!(matches!(err, EditError::OutsideScene { .. }), "{err}");
        p.placement.position = Some([0.05, 0.35]);
        let err = fuse(&scene, D, &m, &feature, &p).unwrap_err();
        assert!(
            matches!(err, EditError::NoOverlap { frame: 0, .. }),
            "{err}"
        );
        p.placement.position = None;
        let far: Selection = [100_000].into_iter().collect();
        let err = fuse(&scene, D, &far, &feature, &p).unwrap_err();
        assert!(matches!(err, EditError::EmptySelection(_)), "{err}");
        p.placement.scale = 0.0;
        assert!(matches!(
            fuse(&scene, D, &m, &feature, &p),
            Err(EditError::InvalidParameter { name: "scale", .. })
        ));
        p.placement.scale = 1.0;
        let err = fuse(&scene, 2.0 * D, &m, &feature, &p).unwrap_err();
        assert!(matches!(err, EditError::SpacingMismatch { .. }), "{err}");
        assert!(err.to_string().contains("resampled"), "{err}");
    }

    #[test]
    fn a_coarser_feature_is_resampled_when_allowed() {
        // The same bump sampled at 2d, fused onto the d lattice at its own place.
        let dd = 2.0 * D;
        let bump = gauss([0.2, 0.2], 0.03, 0.05);
        let coarse = lattice(N / 2, N / 2, dd, |x, y| 0.2 + bump(x, y));
        let s = disc(&coarse, [0.2, 0.2], 0.15);
        let feature = extract(&[coarse], dd, &s, &ExtractParams::default()).unwrap();
        let scene = vec![lattice(N, N, D, |_, _| 0.2)];
        let m = disc(&scene[0], [0.2, 0.2], 0.12);
        let mut p = FuseParams::default();
        p.placement.position = Some(feature.anchor);
        assert!(fuse(&scene, D, &m, &feature, &p).is_err());
        p.resample = true;
        p.weight.tau = Some(1e6);
        let out = fuse(&scene, D, &m, &feature, &p).unwrap();
        let rep = &out.report[0];
        let mut worst: Real = 0.0;
        for &(id, z) in &rep.zeta {
            if z == 1.0 {
                let q = out.frames[0].positions[id as usize];
                worst =
                    worst.max((q.z - (rep.base + bump(q.x, q.y) - feature.base[0] + 0.2)).abs());
            }
        }
        // Bilinear interpolation error ≈ (2d)²/8 · |∂²H| ≈ 0.0012 at the bump's top.
        assert!(worst < 0.1 * 0.03, "bilinear resampling error {worst}");
    }

    #[test]
    fn rotation_turns_the_feature_about_its_anchor() {
        // A ridge along x (z rises with x inside the feature) turned by 90° rises with y.
        let source = vec![lattice(N, N, D, |x, _| 0.2 + 0.1 * (x - 0.2))];
        let s = disc(&source[0], [0.2, 0.2], 0.1);
        let feature = extract(&source, D, &s, &ExtractParams::default()).unwrap();
        let scene = vec![lattice(N, N, D, |_, _| 0.2)];
        let mut p = FuseParams::default();
        p.placement.position = Some(feature.anchor);
        p.placement.rotation_deg = 90.0;
        p.weight.tau = Some(1e6);
        let out = fuse(&scene, D, &s, &feature, &p).unwrap();
        let rep = &out.report[0];
        let z = |i: usize, j: usize| out.frames[0].positions[j * N + i].z;
        assert!(
            z(20, 24) > z(20, 16) + 0.005,
            "{} vs {}",
            z(20, 24),
            z(20, 16)
        );
        assert!((z(16, 20) - z(24, 20)).abs() < 1e-4);
        // The velocity of the source (z, x, y) = (0.2005, 0.205, 0.195) at the site that lands
        // on (20, 20) turns with it: (vx, vy) → (−vy, vx).
        let v = out.frames[0].velocities[20 * N + 20];
        assert!(
            rep.zeta
                .iter()
                .any(|&(id, zz)| id == (20 * N + 20) as u32 && zz == 1.0)
        );
        assert!(
            (v.x + 0.205).abs() < 1e-4 && (v.y - 0.2005).abs() < 1e-4,
            "{v:?}"
        );
    }

    fn field() -> impl Strategy<Value = [Real; 5]> {
        (
            0.002f32..0.02,
            2.0f32..30.0,
            2.0f32..30.0,
            0.0f32..6.0,
            0.05f32..0.4,
        )
            .prop_map(|(a, kx, ky, ph, depth)| [a, kx, ky, ph, depth])
    }

    fn scene_of(f: [Real; 5], frames: usize) -> Vec<TargetParticles> {
        (0..frames)
            .map(|t| {
                lattice(N, N, D, move |x, y| {
                    f[4] + f[0] * (f[1] * x + f[3] + 0.4 * t as Real).sin() * (f[2] * y).cos()
                })
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn extract_then_fuse_in_place_gives_back_the_original(
            f in field(),
            c in (0.05f32..0.35, 0.05f32..0.35),
            r in 0.02f32..0.2,
            tau in prop::option::of(1e3f32..1e6),
        ) {
            let scene = scene_of(f, 3);
            let s = disc(&scene[0], [c.0, c.1], r);
            prop_assume!(!s.is_empty());
            let feature = extract(&scene, D, &s, &ExtractParams::default()).unwrap();
            let mut p = FuseParams::default();
            p.weight.tau = tau;
            let out = fuse(&scene, D, &s, &feature, &p).unwrap();
            for (a, b) in scene.iter().zip(&out.frames) {
                for k in 0..a.len() {
                    prop_assert!((a.positions[k] - b.positions[k]).norm() < 1e-5);
                    prop_assert!((a.velocities[k] - b.velocities[k]).norm() < 1e-5);
                }
            }
        }

        #[test]
        fn the_step_across_the_edge_of_m_is_bounded_by_the_scenes_own(
            f in field(),
            g in field(),
            m in (0.05f32..0.35, 0.05f32..0.35, 0.03f32..0.2),
            at in (0.05f32..0.35, 0.05f32..0.35),
            rot in 0.0f32..360.0,
            scale in 0.5f32..2.0,
            height_scale in 0.0f32..3.0,
        ) {
            let scene = scene_of(f, 1);
            let source = scene_of(g, 1);
            let s = disc(&source[0], [0.2, 0.2], 0.12);
            let feature = extract(&source, D, &s, &ExtractParams::default()).unwrap();
            let area = disc(&scene[0], [m.0, m.1], m.2);
            let p = FuseParams {
                placement: Placement { position: Some([at.0, at.1]), rotation_deg: rot, scale, height_scale },
                ..FuseParams::default()
            };
            let out = match fuse(&scene, D, &area, &feature, &p) {
                Ok(out) => out,
                // Only a feature placed off M may fail.
                Err(EditError::NoOverlap { .. }) => return Ok(()),
                Err(e) => return Err(TestCaseError::fail(e.to_string())),
            };
            let ids = &scene[0].ids;
            let own = max_step(&scene[0], |_, _| true);
            let across = max_step(&out.frames[0], |a, b| area.contains(ids[a]) != area.contains(ids[b]));
            prop_assert!(across <= own + 1e-6, "step across the edge {} > scene's own {}", across, own);
            // ... and across the edge of the fused area inside M (S's own edge) as well.
            let fused: std::collections::HashSet<u32> = out.report[0].zeta.iter().map(|z| z.0).collect();
            let across_s = max_step(&out.frames[0], |a, b| fused.contains(&ids[a]) != fused.contains(&ids[b]));
            prop_assert!(across_s <= own + 1e-6, "step across the fused area's edge {} > {}", across_s, own);
        }
    }
}
