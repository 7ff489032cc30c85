//! Target particles from a surface height field and velocity field (paper §4, §5.2).

use crate::{Grid2, GuidingError};
use sph_core::ply::PlyError;
use sph_core::{Real, Vec3};

/// Fastest target particle accepted (m/s): water filmed by a camera, a breaking wave or a
/// waterfall, moves at a few m/s; 100 m/s is a damaged file or a units error.
pub const MAX_TARGET_SPEED: Real = 100.0;

/// The first of `positions` outside the box `lo..=hi` (a NaN is outside too), with its index.
pub fn first_outside(positions: &[Vec3], lo: [Real; 3], hi: [Real; 3]) -> Option<(usize, Vec3)> {
    positions
        .iter()
        .enumerate()
        .find(|(_, p)| (0..3).any(|a| !(lo[a]..=hi[a]).contains(&p[a])))
        .map(|(i, p)| (i, *p))
}

/// Target particles of one frame. Ids are stable across frames: `layer · sites + site`, with
/// `site = j · ni + i` the grid site at `x = (i + ½) d`, `y = (j + ½) d`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TargetParticles {
    /// Positions (domain units, z up).
    pub positions: Vec<Vec3>,
    /// Velocities (domain units per second).
    pub velocities: Vec<Vec3>,
    /// Stable ids.
    pub ids: Vec<u32>,
    /// Layer index: 0 for the surface layer, λ for the copy λ·h below it (eq. 4).
    pub layers: Vec<u16>,
}

impl TargetParticles {
    /// Number of target particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Refuse targets the guidance must not follow: a position farther outside `scene` than
    /// its largest size (a NaN too; the guidance would pull the fluid there, and coordinates
    /// of ±1e38 overflowed the neighbour grid), a speed above [`MAX_TARGET_SPEED`] or not
    /// finite, or columns of different lengths.
    pub fn check_in_scene(&self, scene: &crate::Scene) -> Result<(), GuidingError> {
        self.check_lengths()?;
        let margin = scene.width.max(scene.height).max(scene.depth);
        let lo = [-margin; 3];
        let hi = [
            scene.width + margin,
            scene.height + margin,
            scene.depth + margin,
        ];
        if let Some((i, p)) = first_outside(&self.positions, lo, hi) {
            return Err(GuidingError::InvalidTargets(format!(
                "target particle {i} at ({}, {}, {}) is far outside the scene ({lo:?} to {hi:?} \
                 m)",
                p.x, p.y, p.z
            )));
        }
        if let Some((i, speed)) = self
            .velocities
            .iter()
            .map(|v| v.norm())
            .enumerate()
            .find(|(_, speed)| !(speed.is_finite() && *speed <= MAX_TARGET_SPEED))
        {
            return Err(GuidingError::InvalidTargets(format!(
                "target particle {i} moves at {speed:.3e} m/s (more than {MAX_TARGET_SPEED} m/s)"
            )));
        }
        Ok(())
    }

    /// Refuse columns (positions, velocities, ids, layers) of different lengths.
    pub fn check_lengths(&self) -> Result<(), GuidingError> {
        let n = self.len();
        if self.velocities.len() == n && self.ids.len() == n && self.layers.len() == n {
            return Ok(());
        }
        Err(GuidingError::InvalidTargets(format!(
            "particle arrays of different lengths ({n} positions, {} velocities, {} ids, {} \
             layers)",
            self.velocities.len(),
            self.ids.len(),
            self.layers.len()
        )))
    }

    /// The surface layer only (λ = 0).
    pub fn surface_layer(&self) -> TargetParticles {
        self.select(|k| self.layers[k] == 0)
    }

    /// The particles at `indices`, in that order.
    pub fn subset(&self, indices: &[usize]) -> TargetParticles {
        TargetParticles {
            positions: indices.iter().map(|&k| self.positions[k]).collect(),
            velocities: indices.iter().map(|&k| self.velocities[k]).collect(),
            ids: indices.iter().map(|&k| self.ids[k]).collect(),
            layers: indices.iter().map(|&k| self.layers[k]).collect(),
        }
    }

    /// The particles whose index passes `keep`, in order.
    pub fn select(&self, keep: impl Fn(usize) -> bool) -> TargetParticles {
        let indices: Vec<usize> = (0..self.len()).filter(|&k| keep(k)).collect();
        self.subset(&indices)
    }

    /// Write all layers as binary PLY (`x y z vx vy vz id layer`, the layout of fluidrec's
    /// `targets/NNNN.ply`).
    pub fn write_ply(&self, path: &std::path::Path) -> Result<(), PlyError> {
        sph_core::ply::write_ply(
            path,
            &sph_core::ply::PlyParticles {
                positions: &self.positions,
                velocities: &self.velocities,
                densities: None,
                ids: &self.ids,
                layers: Some(&self.layers),
            },
        )
    }

    /// Read target particles from a particle PLY; a file without a `layer` property is one
    /// surface layer.
    pub fn read_ply(path: &std::path::Path) -> Result<TargetParticles, PlyError> {
        let data = sph_core::ply::read_ply(path)?;
        let n = data.positions.len();
        Ok(TargetParticles {
            positions: data.positions,
            velocities: data.velocities,
            ids: data.ids,
            layers: data.layers.unwrap_or_else(|| vec![0; n]),
        })
    }
}

/// The grid of target sites at fluid spacing over a frame: `(ni, nj)` sites.
pub fn target_sites(width: Real, height: Real, spacing: Real) -> (usize, usize) {
    (
        (width / spacing).floor().max(1.0) as usize,
        (height / spacing).floor().max(1.0) as usize,
    )
}

/// The vertical surface velocity `w = ∂H/∂t + u ∂H/∂x + v ∂H/∂y` (material derivative of the
/// surface height along the horizontal flow), from the heights of the previous and next
/// frames (`dt` apart each: a central difference; pass the current frame twice at the ends)
/// and the current one for the spatial slope.
pub fn vertical_velocity(
    previous: &Grid2,
    current: &Grid2,
    next: &Grid2,
    u: &Grid2,
    v: &Grid2,
    dt_previous: Real,
    dt_next: Real,
) -> Result<Grid2, GuidingError> {
    for g in [u, v] {
        if !g.same_shape(current) {
            return Err(GuidingError::InvalidGrid(
                "height and velocity grids differ in size".into(),
            ));
        }
    }
    let rate = crate::velocity::height_rate(previous, current, next, dt_previous, dt_next)?;
    let (cols, rows, dx) = (current.cols, current.rows, current.dx);
    let mut w = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for c in 0..cols {
            let (cl, cr) = (c.saturating_sub(1), (c + 1).min(cols - 1));
            let (ru, rd) = (r.saturating_sub(1), (r + 1).min(rows - 1));
            let dhdx = (current.get(cr, r) - current.get(cl, r)) / ((cr - cl).max(1) as Real * dx);
            // Rows grow downward, y grows upward.
            let dhdy = (current.get(c, ru) - current.get(c, rd)) / ((rd - ru).max(1) as Real * dx);
            w.push(rate.get(c, r) + u.get(c, r) * dhdx + v.get(c, r) * dhdy);
        }
    }
    Grid2::new(cols, rows, dx, w)
}

/// Velocity amendment of eq. 11: where the horizontal speed is below `threshold`, the flow is
/// replaced by the mean of the moving pixels, `Σ u / (n − n₀)`. Returns how many were amended.
pub fn amend_velocities(u: &mut Grid2, v: &mut Grid2, threshold: Real) -> usize {
    let t2 = threshold * threshold;
    let still: Vec<bool> = u
        .data
        .iter()
        .zip(&v.data)
        .map(|(a, b)| a * a + b * b < t2)
        .collect();
    let n0 = still.iter().filter(|&&s| s).count();
    let n = still.len();
    if n0 == 0 || n0 == n {
        return 0;
    }
    let su: f64 = u.data.iter().map(|&a| a as f64).sum();
    let sv: f64 = v.data.iter().map(|&a| a as f64).sum();
    let (mu, mv) = (
        (su / (n - n0) as f64) as Real,
        (sv / (n - n0) as f64) as Real,
    );
    for (k, s) in still.iter().enumerate() {
        if *s {
            u.data[k] = mu;
            v.data[k] = mv;
        }
    }
    n0
}

/// The surface layer: one target per site at fluid spacing, `z = ΔH + (H − mean H)` (eq. 3
/// gives `ΔH`), velocity `(u, v, w)` sampled at the site.
pub fn surface_targets(
    height: &Grid2,
    u: &Grid2,
    v: &Grid2,
    w: &Grid2,
    spacing: Real,
    delta_h: Real,
) -> Result<TargetParticles, GuidingError> {
    for g in [u, v, w] {
        if !g.same_shape(height) {
            return Err(GuidingError::InvalidGrid(
                "height and velocity grids differ in size".into(),
            ));
        }
    }
    height.check_finite("height")?;
    u.check_finite("u velocity")?;
    v.check_finite("v velocity")?;
    w.check_finite("w velocity")?;
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(GuidingError::InvalidParameter {
            name: "spacing",
            reason: "must be > 0".into(),
        });
    }
    let (ni, nj) = target_sites(height.width(), height.height(), spacing);
    let mean = height.mean();
    let mut t = TargetParticles::default();
    for j in 0..nj {
        for i in 0..ni {
            let (x, y) = ((i as Real + 0.5) * spacing, (j as Real + 0.5) * spacing);
            t.positions
                .push(Vec3::new(x, y, delta_h + height.sample(x, y) - mean));
            t.velocities
                .push(Vec3::new(u.sample(x, y), v.sample(x, y), w.sample(x, y)));
            t.ids.push((j * ni + i) as u32);
            t.layers.push(0);
        }
    }
    Ok(t)
}

/// `current`'s targets as they start a frame in which they move from `previous`'s positions
/// to their own ([`crate::TargetMotion::Interpolated`]): each at the position and with the
/// velocity of the previous target with its id, its own where there was none (a target new
/// in this frame does not move). The previous frame's velocity is the one that carries the
/// water from there to here (a frame's velocity is its flow onward, to the next frame).
pub fn motion_start(previous: &TargetParticles, current: &TargetParticles) -> TargetParticles {
    let by_id: std::collections::HashMap<u32, usize> = previous
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let mut start = current.clone();
    for (k, id) in current.ids.iter().enumerate() {
        if let Some(&j) = by_id.get(id) {
            start.positions[k] = previous.positions[j];
            start.velocities[k] = previous.velocities[j];
        }
    }
    start
}

/// `current`'s targets `progress` of the way through a frame that starts at `start` (from
/// [`motion_start`]), into `out` (a buffer reused from step to step): positions from
/// `start`'s at 0 to `current`'s at 1 (exactly), linearly between, `progress` clamped to
/// 0..=1; velocities `start`'s throughout; ids and layers `current`'s.
pub fn moved_targets(
    start: &TargetParticles,
    current: &TargetParticles,
    progress: Real,
    out: &mut TargetParticles,
) {
    let s = progress.clamp(0.0, 1.0);
    out.clone_from(start);
    for (m, (&a, &b)) in out
        .positions
        .iter_mut()
        .zip(start.positions.iter().zip(&current.positions))
    {
        // b − (1 − s)(b − a) rather than a + s (b − a): exactly b at s = 1.
        *m = b - (b - a) * (1.0 - s);
    }
}

/// Adaptive multilayer interpolation (eqs. 4–5): below every surface target, copies every
/// `layer_step` (the smoothing radius h) down the column with the same x, y and velocity, as
/// many as stay at least `clearance` above the floor `z = 0`. Ids of layer λ are offset by
/// `λ · id_stride` (pass the site count).
pub fn multilayer(
    surface: &TargetParticles,
    layer_step: Real,
    clearance: Real,
    id_stride: u32,
) -> TargetParticles {
    let mut out = TargetParticles::default();
    for k in 0..surface.len() {
        let top = surface.positions[k];
        let mut lambda: u16 = 0;
        loop {
            let z = top.z - lambda as Real * layer_step;
            if z < clearance || lambda == u16::MAX {
                break;
            }
            out.positions.push(Vec3::new(top.x, top.y, z));
            out.velocities.push(surface.velocities[k]);
            out.ids.push(surface.ids[k] + lambda as u32 * id_stride);
            out.layers.push(lambda);
            lambda += 1;
        }
    }
    out
}

/// The target layers of the adaptive multilayer model for one surface layer: [`multilayer`]
/// every `layer_step` (eq. 4: the support radius `h` by default, see
/// [`crate::LayerStep`]), down to half a spacing above the floor, ids offset by the site
/// count. Every producer of multilayer targets (a guided run, an edit) builds them here.
pub fn target_layers(
    surface: &TargetParticles,
    spacing: Real,
    layer_step: Real,
) -> TargetParticles {
    multilayer(surface, layer_step, 0.5 * spacing, surface.len() as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn amendment_replaces_still_pixels_by_the_moving_mean() {
        let mut u = Grid2::new(4, 1, 1.0, vec![0.0, 1.0, 3.0, 0.001]).unwrap();
        let mut v = Grid2::new(4, 1, 1.0, vec![0.0, 0.0, 1.0, 0.0]).unwrap();
        assert_eq!(amend_velocities(&mut u, &mut v, 0.01), 2);
        let mu = (1.0 + 3.0 + 0.001) / 2.0;
        assert!((u.data[0] - mu).abs() < 1e-6 && (u.data[3] - mu).abs() < 1e-6);
        assert_eq!(u.data[1], 1.0);
        assert!((v.data[0] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn vertical_velocity_of_a_travelling_wave() {
        // H = A sin(k(x − c t)): w = ∂H/∂t + u ∂H/∂x; with u = c the surface moves with the flow
        // and w vanishes (a frozen pattern advected by the flow).
        let (k, c, a, dt) = (6.0f32, 0.3f32, 0.01f32, 0.04f32);
        let h = |t: f32| Grid2::from_fn(64, 8, 1.0 / 64.0, move |x, _| a * (k * (x - c * t)).sin());
        let u = Grid2::constant(64, 8, 1.0 / 64.0, c);
        let v = Grid2::constant(64, 8, 1.0 / 64.0, 0.0);
        let w = vertical_velocity(&h(-dt), &h(0.0), &h(dt), &u, &v, dt, dt).unwrap();
        let interior = (2..62).map(|cc| w.get(cc, 4).abs()).fold(0.0, f32::max);
        assert!(interior < 0.02 * a * k * c, "w = {interior}");
        // Without the advection term, w is the local ∂H/∂t.
        let w0 = vertical_velocity(&h(-dt), &h(0.0), &h(dt), &v, &v, dt, dt).unwrap();
        let x = 20.5 / 64.0;
        assert!((w0.get(20, 4) + a * k * c * (k * x).cos()).abs() < 0.05 * a * k * c);
    }

    proptest! {
        #[test]
        fn layers_never_cross_the_floor(depth in 0.01f32..0.5, amp in 0.0f32..0.05, h in 0.005f32..0.05) {
            let g = Grid2::from_fn(20, 10, 0.01, |x, y| depth + amp * (9.0 * x + 4.0 * y).sin());
            let zero = Grid2::constant(20, 10, 0.01, 0.0);
            let s = surface_targets(&g, &zero, &zero, &zero, h / 2.0, depth).unwrap();
            let ml = multilayer(&s, h, h / 4.0, s.len() as u32);
            prop_assert!(ml.positions.iter().all(|p| p.z >= h / 4.0));
            // Every column goes as deep as it can: the next copy would cross the clearance.
            for (k, p) in s.positions.iter().enumerate() {
                let lowest = ml.positions.iter().zip(&ml.ids).filter(|(_, id)| *id % s.len() as u32 == s.ids[k]).map(|(q, _)| q.z).fold(Real::INFINITY, Real::min);
                // `lowest - h` and the copy the loop stopped at are rounded separately (f32 at
                // z ≈ 0.3 m: ~3e-8 m), so the comparison allows a micrometre.
                if p.z >= h / 4.0 {
                    prop_assert!(lowest - h < h / 4.0 + 1e-6, "lowest {lowest}, h {h}");
                }
            }
            // Ids are unique.
            let mut ids = ml.ids.clone();
            ids.sort_unstable();
            ids.dedup();
            prop_assert_eq!(ids.len(), ml.len());
        }

        /// Targets moving within a frame start where the same id was, a new one where it is,
        /// move linearly, and end exactly on the frame's positions.
        #[test]
        fn moving_targets_go_from_the_previous_frame_to_this_one(
            depths in (0.05f32..0.2, 0.05f32..0.2),
            shift in -0.03f32..0.03,
            progress in 0.0f32..1.0,
        ) {
            let frame = |depth: Real, phase: Real| {
                let g = Grid2::from_fn(20, 10, 0.01, |x, y| depth + 0.01 * (9.0 * x + 4.0 * y + phase).sin());
                // A velocity of its own per frame.
                let u = Grid2::constant(20, 10, 0.01, depth + phase);
                let zero = Grid2::constant(20, 10, 0.01, 0.0);
                let s = surface_targets(&g, &u, &zero, &zero, 0.02, depth).unwrap();
                target_layers(&s, 0.02, 0.04)
            };
            // Different depths: the columns hold different numbers of layers.
            let previous = frame(depths.0, 0.0);
            let current = frame(depths.1, shift * 100.0);
            let start = motion_start(&previous, &current);
            prop_assert_eq!((&start.ids, &start.layers), (&current.ids, &current.layers));
            for (k, id) in current.ids.iter().enumerate() {
                let (p, v) = match previous.ids.iter().position(|p| p == id) {
                    Some(j) => (previous.positions[j], previous.velocities[j]),
                    None => (current.positions[k], current.velocities[k]),
                };
                prop_assert_eq!((start.positions[k], start.velocities[k]), (p, v));
            }
            let mut moved = TargetParticles::default();
            moved_targets(&start, &current, 1.0, &mut moved);
            prop_assert_eq!(&moved.positions, &current.positions);
            moved_targets(&start, &current, progress, &mut moved);
            prop_assert_eq!((&moved.ids, &moved.layers), (&current.ids, &current.layers));
            prop_assert_eq!(&moved.velocities, &start.velocities);
            for (k, m) in moved.positions.iter().enumerate() {
                let (a, b) = (start.positions[k], current.positions[k]);
                let expect = a + (b - a) * progress;
                prop_assert!((m - expect).norm() < 1e-6, "{m:?} vs {expect:?}");
            }
        }
    }
}
