//! Tracking fidelity: how closely the fluid's surface follows the frame's surface target layer,
//! independent of how good the targets are (SfS errors do not enter).

use crate::{Grid2, TargetParticles};
use sph_core::Real;

/// The fluid surface map against the surface target layer of the same frame, both with their
/// mean level removed, over the surface targets at least a margin inside the target grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracking {
    /// Pearson correlation of the fluid surface with the target heights (1 = same shape).
    pub correlation: f64,
    /// Standard deviation of the fluid surface over that of the targets (1 = same amplitude;
    /// below 1 the fluid smooths the waves, above 1 it adds relief or noise).
    pub amplitude_ratio: f64,
    /// RMS of the level-removed difference over the targets' standard deviation (0 = exact).
    pub error: f64,
    /// Surface targets compared (those with fluid under them).
    pub samples: usize,
}

/// Compare the fluid's surface map `surface` (absolute z, NaN without fluid; e.g.
/// [`crate::GuidedRun::surface_map`]) with the surface layer (λ = 0) of `targets`: the map is
/// sampled bilinearly under each surface target that lies at least `margin` inside the
/// targets' footprint; targets over a pixel without fluid are left out (they count as holes
/// elsewhere). `None` when fewer than two targets remain or the targets are flat (nothing to
/// track: correlation and the ratios are undefined).
pub fn tracking_fidelity(
    surface: &Grid2,
    targets: &TargetParticles,
    margin: Real,
) -> Option<Tracking> {
    let surface_layer = || {
        targets
            .positions
            .iter()
            .zip(&targets.layers)
            .filter(|(_, l)| **l == 0)
            .map(|(p, _)| p)
    };
    let (mut lo, mut hi) = ([Real::INFINITY; 2], [Real::NEG_INFINITY; 2]);
    for p in surface_layer() {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let pairs: Vec<(f64, f64)> = surface_layer()
        .filter(|p| {
            p.x >= lo[0] + margin
                && p.x <= hi[0] - margin
                && p.y >= lo[1] + margin
                && p.y <= hi[1] - margin
        })
        .filter_map(|p| {
            let z = surface.sample(p.x, p.y);
            z.is_finite().then_some((z as f64, p.z as f64))
        })
        .collect();
    let n = pairs.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let (mf, mt) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (f, t)| (a + f / nf, b + t / nf));
    let (mut vf, mut vt, mut cov, mut diff) = (0.0, 0.0, 0.0, 0.0);
    for (f, t) in &pairs {
        let (a, b) = (f - mf, t - mt);
        vf += a * a;
        vt += b * b;
        cov += a * b;
        diff += (a - b) * (a - b);
    }
    // Flat targets (std below a micrometre): nothing to compare the shape with.
    let st = (vt / nf).sqrt();
    if st < 1e-6 {
        return None;
    }
    let sf = (vf / nf).sqrt();
    Some(Tracking {
        correlation: if sf > 0.0 {
            cov / (vf * vt).sqrt()
        } else {
            0.0
        },
        amplitude_ratio: sf / st,
        error: (diff / nf).sqrt() / st,
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface_targets;

    fn wave(amp: Real, phase: Real, level: Real) -> Grid2 {
        Grid2::from_fn(40, 30, 0.01, move |x, y| {
            level + amp * (12.0 * x + phase).sin() * (1.0 + 0.3 * (9.0 * y).cos())
        })
    }

    fn targets_of(h: &Grid2) -> TargetParticles {
        let zero = Grid2::constant(h.cols, h.rows, h.dx, 0.0);
        surface_targets(h, &zero, &zero, &zero, 0.02, 0.1).unwrap()
    }

    #[test]
    fn a_surface_equal_to_its_targets_up_to_the_level_tracks_perfectly() {
        let t = targets_of(&wave(0.01, 0.0, 0.1));
        // The fluid sits 7 mm higher: the level is removed, so still a perfect match.
        let m = tracking_fidelity(&wave(0.01, 0.0, 0.207), &t, 0.04).unwrap();
        assert!((m.correlation - 1.0).abs() < 1e-4, "{m:?}");
        assert!((m.amplitude_ratio - 1.0).abs() < 1e-4, "{m:?}");
        assert!(m.error < 1e-3, "{m:?}");
    }

    #[test]
    fn half_the_amplitude_and_a_phase_lag_are_measured() {
        let t = targets_of(&wave(0.01, 0.0, 0.1));
        let half = tracking_fidelity(&wave(0.005, 0.0, 0.1), &t, 0.04).unwrap();
        assert!((half.amplitude_ratio - 0.5).abs() < 0.02, "{half:?}");
        assert!((half.correlation - 1.0).abs() < 1e-3);
        assert!((half.error - 0.5).abs() < 0.02, "{half:?}");
        // Half a period out of phase: anticorrelated, twice the targets' std of error.
        let opposite = tracking_fidelity(&wave(0.01, std::f32::consts::PI, 0.1), &t, 0.04).unwrap();
        assert!(opposite.correlation < -0.99, "{opposite:?}");
        assert!((opposite.error - 2.0).abs() < 0.05, "{opposite:?}");
    }

    #[test]
    fn flat_targets_and_missing_fluid_give_none() {
        let flat = targets_of(&Grid2::constant(40, 30, 0.01, 0.1));
        assert!(tracking_fidelity(&wave(0.01, 0.0, 0.1), &flat, 0.0).is_none());
        let t = targets_of(&wave(0.01, 0.0, 0.1));
        let empty = Grid2::constant(40, 30, 0.01, Real::NAN);
        assert!(tracking_fidelity(&empty, &t, 0.0).is_none());
    }
}
