//! Feature extraction: the selected area S of a sequence as its own surface-target sequence,
//! heights relative to the local mean.

use crate::lattice::{CellGrid, ring};
use crate::{EditError, Selection, TargetParticles, check_frame, check_spacing, surface_indices};
use serde::{Deserialize, Serialize};
use sph_core::{Real, Vec3};

/// Parameters of [`extract`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExtractParams {
    /// Width of the ring around S whose mean height is the local mean, in lattice cells
    /// (Chebyshev distance to the nearest site of S). Default 2.
    pub ring_width: usize,
}

impl Default for ExtractParams {
    fn default() -> Self {
        Self { ring_width: 2 }
    }
}

/// An extracted feature S: per frame, its surface targets with `z` = height above the local
/// mean, (x, y) where they were in the source scene, velocities as they were, source ids.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    /// The source scene's particle spacing `d`.
    pub spacing: Real,
    /// The reference point placed by [`crate::fuse`]: the centroid of S's sites in frame 0.
    pub anchor: [Real; 2],
    /// Per frame: S's surface targets (layer 0), `z` relative to the local mean.
    pub frames: Vec<TargetParticles>,
    /// Per frame: the local mean subtracted from the heights.
    pub base: Vec<Real>,
}

impl Feature {
    /// Frames in the feature.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when it has no frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Check the fields (used by [`crate::fuse`] on features read back from files).
    pub fn validate(&self) -> Result<(), EditError> {
        check_spacing(self.spacing)?;
        if self.frames.is_empty() {
            return Err(EditError::InvalidInput("the feature has no frame".into()));
        }
        if self.base.len() != self.frames.len() {
            return Err(EditError::InvalidInput(format!(
                "the feature has {} frames but {} local means",
                self.frames.len(),
                self.base.len()
            )));
        }
        if !self.anchor.iter().all(|c| c.is_finite()) {
            return Err(EditError::InvalidInput(format!(
                "the feature's anchor {:?} is not finite",
                self.anchor
            )));
        }
        for (f, frame) in self.frames.iter().enumerate() {
            check_frame(frame, &format!("feature frame {f}"))?;
            if surface_indices(frame).is_empty() {
                return Err(EditError::EmptySelection(format!(
                    "feature frame {f} has no surface particle"
                )));
            }
        }
        Ok(())
    }
}

/// Extract the selected feature from every frame of a sequence (spacing `spacing`).
///
/// The local mean of a frame is the mean height of the surface particles outside S within
/// `ring_width` cells of it (the unselected ring around S), or the mean of S itself when that
/// ring is empty (S covers the whole scene, or `ring_width` is 0). Heights of S become
/// `z − local mean`; (x, y), velocities and ids are kept. The lower layers are ignored.
///
/// # Errors
/// [`EditError::EmptySelection`] when the selection is empty or a frame holds none of its
/// ids; [`EditError::InvalidInput`] for no frames or inconsistent particle arrays.
pub fn extract(
    frames: &[TargetParticles],
    spacing: Real,
    selection: &Selection,
    params: &ExtractParams,
) -> Result<Feature, EditError> {
    check_spacing(spacing)?;
    if frames.is_empty() {
        return Err(EditError::InvalidInput("no frames to extract from".into()));
    }
    if selection.is_empty() {
        return Err(EditError::EmptySelection(
            "no particle was selected for extraction".into(),
        ));
    }
    let mut feature = Feature {
        spacing,
        anchor: [0.0; 2],
        frames: Vec::with_capacity(frames.len()),
        base: Vec::with_capacity(frames.len()),
    };
    for (f, frame) in frames.iter().enumerate() {
        check_frame(frame, &format!("frame {f}"))?;
        let surface = surface_indices(frame);
        let points: Vec<[Real; 2]> = surface
            .iter()
            .map(|&k| [frame.positions[k].x, frame.positions[k].y])
            .collect();
        let inner: Vec<bool> = surface
            .iter()
            .map(|&k| selection.contains(frame.ids[k]))
            .collect();
        let selected = inner.iter().filter(|&&s| s).count();
        if selected == 0 {
            return Err(EditError::EmptySelection(format!(
                "none of the {} selected ids is a surface particle of frame {f}",
                selection.len()
            )));
        }
        let grid = CellGrid::build(&points, spacing)?;
        let around = ring(&grid, &inner, params.ring_width);
        let mean = |idx: &mut dyn Iterator<Item = usize>| {
            let (s, n) = idx.fold((0.0f64, 0usize), |(s, n), k| {
                (s + frame.positions[surface[k]].z as f64, n + 1)
            });
            (n > 0).then(|| (s / n as f64) as Real)
        };
        let base = mean(&mut around.iter().copied())
            .or_else(|| mean(&mut (0..surface.len()).filter(|&k| inner[k])))
            .expect("S is not empty");
        let mut out = TargetParticles::default();
        for (k, &idx) in surface.iter().enumerate() {
            if inner[k] {
                let p = frame.positions[idx];
                out.positions.push(Vec3::new(p.x, p.y, p.z - base));
                out.velocities.push(frame.velocities[idx]);
                out.ids.push(frame.ids[idx]);
                out.layers.push(0);
            }
        }
        if f == 0 {
            feature.anchor = selection_anchor(frame, selection).expect("S is not empty");
        }
        feature.frames.push(out);
        feature.base.push(base);
    }
    Ok(feature)
}

/// The centroid (x, y) of the selected surface-layer particles of `frame`: the anchor
/// [`extract`] gives a feature from its first frame, and the point [`crate::fuse`] places.
/// `None` when no surface particle of `frame` is selected.
pub fn selection_anchor(frame: &TargetParticles, selection: &Selection) -> Option<[Real; 2]> {
    let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0usize);
    for k in surface_indices(frame) {
        if selection.contains(frame.ids[k]) {
            let p = frame.positions[k];
            (sx, sy, n) = (sx + p.x as f64, sy + p.y as f64, n + 1);
        }
    }
    (n > 0).then(|| [(sx / n as f64) as Real, (sy / n as f64) as Real])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategies::lattice;

    #[test]
    fn a_bump_on_a_sloped_scene_comes_out_relative_to_its_ring() {
        let d = 0.02;
        let bump =
            |x: Real, y: Real| 0.03 * (-((x - 0.2).powi(2) + (y - 0.2).powi(2)) / 0.001).exp();
        let frames: Vec<_> = (0..3)
            .map(|f| lattice(20, 20, d, |x, y| 0.1 + 0.01 * f as Real + bump(x, y)))
            .collect();
        // S: the sites within 0.09 of the bump's centre.
        let s: Selection = frames[0]
            .positions
            .iter()
            .zip(&frames[0].ids)
            .filter(|(p, _)| ((p.x - 0.2).powi(2) + (p.y - 0.2).powi(2)).sqrt() < 0.09)
            .map(|(_, &id)| id)
            .collect();
        let feature = extract(&frames, d, &s, &ExtractParams::default()).unwrap();
        assert_eq!(feature.len(), 3);
        assert!((feature.anchor[0] - 0.2).abs() < 1e-4 && (feature.anchor[1] - 0.2).abs() < 1e-4);
        for (f, frame) in feature.frames.iter().enumerate() {
            assert_eq!(frame.len(), s.len());
            assert_eq!(frame.ids, s.ids());
            // The ring sits 0.09..0.13 from the centre, where the bump is ~0.03·e^-4..e^-8.
            let level = 0.1 + 0.01 * f as Real;
            assert!(
                (feature.base[f] - level).abs() < 2e-4,
                "{}",
                feature.base[f]
            );
            for (k, p) in frame.positions.iter().enumerate() {
                let want = bump(p.x, p.y);
                assert!((p.z - (want + level - feature.base[f])).abs() < 1e-5);
                // Velocities are kept (the test lattice stores (z, x, y)).
                assert!((frame.velocities[k].x - (level + want)).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn whole_scene_selection_falls_back_to_its_own_mean_and_errors_are_named() {
        let d = 0.1;
        let frames = vec![lattice(4, 4, d, |x, _| x)];
        let all: Selection = (0..16).collect();
        let feature = extract(&frames, d, &all, &ExtractParams::default()).unwrap();
        assert!((feature.base[0] - 0.2).abs() < 1e-6);
        let none: Selection = [100, 200].into_iter().collect();
        let err = extract(&frames, d, &none, &ExtractParams::default()).unwrap_err();
        assert!(
            err.to_string().contains("none of the 2 selected ids"),
            "{err}"
        );
        let err =
            extract(&frames, d, &Selection::default(), &ExtractParams::default()).unwrap_err();
        assert!(matches!(err, EditError::EmptySelection(_)));
        assert!(matches!(
            extract(&[], d, &all, &ExtractParams::default()),
            Err(EditError::InvalidInput(_))
        ));
    }
}
