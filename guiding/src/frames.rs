//! A frame's guiding input from the stages before it: the SfS heights of the frame and its
//! neighbours in time, and the optical flow's horizontal velocity (paper §5.2: the SfS +
//! optical flow hybrid gives each target a 3D velocity).

use crate::run::SurfaceFrame;
use crate::targets::vertical_velocity;
use crate::{Grid2, GuidingError};
use sph_core::Real;

/// One frame's [`SurfaceFrame`]: its heights, the horizontal velocity `(u, v)` (domain units
/// per second, y up) and the vertical velocity `w` of [`vertical_velocity`] from the previous
/// and next frames' heights, `frame_dt` apart (one-sided at the ends of the sequence). A
/// sequence of one frame (no neighbour) gets `w = 0`.
pub fn surface_frame(
    previous: Option<&Grid2>,
    height: &Grid2,
    next: Option<&Grid2>,
    u: Grid2,
    v: Grid2,
    frame_dt: Real,
) -> Result<SurfaceFrame, GuidingError> {
    let w = if previous.is_none() && next.is_none() {
        Grid2::constant(height.cols, height.rows, height.dx, 0.0)
    } else {
        vertical_velocity(
            previous.unwrap_or(height),
            height,
            next.unwrap_or(height),
            &u,
            &v,
            if previous.is_some() { frame_dt } else { 0.0 },
            if next.is_some() { frame_dt } else { 0.0 },
        )?
    };
    Ok(SurfaceFrame {
        height: height.clone(),
        u,
        v,
        w,
    })
}

/// Which velocity pair of a sequence frame `k` of `n` takes: the flow from frame `k` to
/// `k + 1`, and the last frame keeps the previous pair's (`None` for a single frame).
pub fn velocity_pair_of(k: usize, n: usize) -> Option<usize> {
    (n > 1).then(|| k.min(n - 2))
}

/// [`surface_frame`] for every frame of a sequence: `heights[k]` and the velocity of pair
/// [`velocity_pair_of`]`(k, n)` from `pair_velocities` (`n − 1` pairs of `(u, v)` grids, the
/// flow from frame `k` to `k + 1`; none for a single frame, which gets zero velocity).
///
/// # Errors
/// [`GuidingError::InvalidGrid`] when the pair count is not `n − 1` or grids differ in size.
pub fn surface_frames(
    heights: &[Grid2],
    pair_velocities: &[(Grid2, Grid2)],
    frame_dt: Real,
) -> Result<Vec<SurfaceFrame>, GuidingError> {
    let n = heights.len();
    if pair_velocities.len() != n.saturating_sub(1) {
        return Err(GuidingError::InvalidGrid(format!(
            "{} velocity pairs for {n} frames (need {})",
            pair_velocities.len(),
            n.saturating_sub(1)
        )));
    }
    (0..n)
        .map(|k| {
            let h = &heights[k];
            let (u, v) = match velocity_pair_of(k, n) {
                Some(p) => pair_velocities[p].clone(),
                None => (
                    Grid2::constant(h.cols, h.rows, h.dx, 0.0),
                    Grid2::constant(h.cols, h.rows, h.dx, 0.0),
                ),
            };
            surface_frame(
                k.checked_sub(1).map(|p| &heights[p]),
                h,
                heights.get(k + 1),
                u,
                v,
                frame_dt,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rising_surface_has_its_rate_as_w_and_a_single_frame_none() {
        let (cols, rows, dx, dt) = (6, 4, 0.1, 0.04);
        let h: Vec<Grid2> = (0..3)
            .map(|k| Grid2::constant(cols, rows, dx, 0.1 + 0.002 * k as Real))
            .collect();
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let pairs = vec![(zero.clone(), zero.clone()); 2];
        let frames = surface_frames(&h, &pairs, dt).unwrap();
        assert_eq!(frames.len(), 3);
        for f in &frames {
            assert!(
                f.w.data.iter().all(|&w| (w - 0.05).abs() < 1e-4),
                "{:?}",
                f.w.data
            );
        }
        let one = surface_frames(&h[..1], &[], dt).unwrap();
        assert!(one[0].w.data.iter().all(|&w| w == 0.0));
        assert!(surface_frames(&h, &pairs[..1], dt).is_err());
    }

    #[test]
    fn the_last_frame_keeps_the_previous_pair() {
        assert_eq!(velocity_pair_of(0, 1), None);
        assert_eq!(velocity_pair_of(0, 3), Some(0));
        assert_eq!(velocity_pair_of(2, 3), Some(1));
    }
}
