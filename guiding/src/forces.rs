//! The guiding forces of eqs. 6–7, handed to the WCSPH step as external accelerations.
//!
//! # Force convention
//! The paper gives `F_X(i) = w_a Σ_g α_g (X_g − X_i)/|X_g − X_i| W(X_gi, h)` and
//! `F_V(i) = w_V Σ_g (V_g − V_i) W(X_gi, h)` with `w_a = 0.018/h`, `w_V = 0.005/h` for every
//! video, but not the units. fluidrec makes the weights dimensionless so that the paper's
//! numbers keep their meaning at any resolution:
//!
//! - `W` is the normalised cubic spline of support `h` (the density kernel) multiplied by the
//!   particle volume `d³` (`d` = particle spacing = h/2): `Ŵ = d³ W` is the *coverage* a target
//!   lends a point, about 1 summed over a full lattice.
//! - The results are accelerations (m/s²), independent of the particle mass:
//!   `a_X(i) = (w_a h) · (h / Δt_ref²) · Σ_g α_g · unit(X_g − X_i) · Ŵ_gi` (the gain
//!   [`GuidingParams::position_gain`]) and
//!   `a_V(i) = (w_V h) / Δt_ref · Σ_g (V_g − V_i) · Ŵ_gi`,
//!   with `Δt_ref` = 0.002 s, the paper's guiding time step. So `w_a h = 0.018` means "pull by
//!   1.8 % of a smoothing radius per reference step² per unit coverage" and `w_V h = 0.005`
//!   "relax 0.5 % of the velocity difference per reference step per unit coverage", for any
//!   `h` and any video.
//! - `α_g = 1 − min(1, Σ_i (m_i/ρ_i) W(X_gi, h))` with the same (unscaled) `W`: the fraction
//!   of target `g`'s support not yet filled with fluid.

use crate::{GuidingError, TargetParticles};
use rayon::prelude::*;
use sph_core::{
    CubicSpline, FluidParticles, NeighbourGrid, NeighbourList, Real, Vec3, WcsphParams,
};

/// Which guiding model. With the `serde` feature it (de)serialises as `"multilayer"` or
/// `{ "nie2019": { "delta_h": … } }`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
#[non_exhaustive]
pub enum GuidingModel {
    /// The paper's adaptive multilayer model (surface layer at `ΔH` from eq. 3, copies every
    /// `h` down to the floor, full 3D velocity guidance), in the open box with generation and
    /// extinction.
    #[default]
    Multilayer,
    /// The earlier method (Nie et al. 2019): one target layer at `delta_h` (m) relative to
    /// the settled fluid's surface, vertical velocity guidance only, a fixed particle count in
    /// a closed box.
    Nie2019 {
        /// Height of the target layer relative to `ΔH` of eq. 3 (half a spacing above the
        /// settled surface), in m; the paper's Fig. 10 compares 0 and −0.015.
        delta_h: Real,
    },
}

impl GuidingModel {
    /// The model's name in manifests and on the command line: `multilayer` or `nie2019`.
    pub fn name(&self) -> &'static str {
        match self {
            GuidingModel::Multilayer => "multilayer",
            GuidingModel::Nie2019 { .. } => "nie2019",
        }
    }
}

/// Which target layers the position force `F_X` sums over. The paper writes eq. 6 over the
/// surface layer `𝒢` and eq. 7 over all layers `𝒢̂`; both readings are available.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
#[non_exhaustive]
pub enum FxLayers {
    /// Eq. 6 as printed: the surface layer only.
    Surface,
    /// All layers, like eq. 7.
    All,
}

/// The spacing of the multilayer targets' copies down the column (eq. 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LayerStep {
    /// The SPH support radius `h` (the paper's smooth radius, eq. 4 as printed).
    #[default]
    SupportRadius,
    /// The fluid particle spacing `d` (twice the layers).
    Spacing,
}

impl LayerStep {
    /// The step length for a run of `spacing` and `support_radius`.
    pub fn length(self, spacing: Real, support_radius: Real) -> Real {
        match self {
            LayerStep::SupportRadius => support_radius,
            LayerStep::Spacing => spacing,
        }
    }
}

/// Parameters of the guiding forces. `Default` is the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct GuidingParams {
    /// The model. Default [`GuidingModel::Multilayer`].
    pub model: GuidingModel,
    /// `w_a · h` (dimensionless, see the module docs). Default 0.018.
    pub position_weight: Real,
    /// `w_V · h` (dimensionless). Default 0.005.
    pub velocity_weight: Real,
    /// Layers of `F_X`. Default [`FxLayers::Surface`] (eq. 6 as printed).
    pub fx_layers: FxLayers,
    /// Step of the multilayer copies. Default [`LayerStep::SupportRadius`] (eq. 4).
    pub layer_step: LayerStep,
    /// `Δt_ref` of the force convention (s). Default 0.002.
    pub reference_step: Real,
    /// Speed below which the flow counts as still and is amended by eq. 11, in domain units
    /// per second. Default 0.005.
    pub amend_threshold: Real,
}

impl Default for GuidingParams {
    fn default() -> Self {
        Self {
            model: GuidingModel::Multilayer,
            position_weight: 0.018,
            velocity_weight: 0.005,
            fx_layers: FxLayers::Surface,
            layer_step: LayerStep::SupportRadius,
            reference_step: 0.002,
            amend_threshold: 0.005,
        }
    }
}

impl GuidingParams {
    /// The single-layer baseline with the same weights.
    pub fn nie2019(delta_h: Real) -> Self {
        Self {
            model: GuidingModel::Nie2019 { delta_h },
            ..Self::default()
        }
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), GuidingError> {
        let bad = |name, reason: &str| {
            Err(GuidingError::InvalidParameter {
                name,
                reason: reason.into(),
            })
        };
        if !(self.position_weight.is_finite() && self.position_weight >= 0.0) {
            return bad("position_weight", "must be finite and >= 0");
        }
        if !(self.velocity_weight.is_finite() && self.velocity_weight >= 0.0) {
            return bad("velocity_weight", "must be finite and >= 0");
        }
        if !(self.reference_step.is_finite() && self.reference_step > 0.0) {
            return bad("reference_step", "must be > 0");
        }
        if !(self.amend_threshold.is_finite() && self.amend_threshold >= 0.0) {
            return bad("amend_threshold", "must be finite and >= 0");
        }
        if let GuidingModel::Nie2019 { delta_h } = self.model
            && !delta_h.is_finite()
        {
            return bad("delta_h", "must be finite");
        }
        Ok(())
    }

    /// `k_X` of the module docs (m/s² per unit coverage) for a run of support radius `h`:
    /// `(w_a h) · h / Δt_ref²`. The relief the surface layer holds up against gravity goes
    /// like `k_X · h / g`, so like `h²`; a pull that holds the same relief at every spacing
    /// also pins the surface particles harder against a current (ARCHITECTURE.md, "Position
    /// force and spacing").
    pub fn position_gain(&self, support_radius: Real) -> Real {
        self.position_weight * support_radius / (self.reference_step * self.reference_step)
    }

    /// `k_V` of the module docs (1/s per unit coverage): `(w_V h) / Δt_ref`.
    pub fn velocity_gain(&self) -> Real {
        self.velocity_weight / self.reference_step
    }
}

/// The coverage factor `α_g = 1 − min(1, Σ_i (m/ρ_i) W(X_gi))` of every target.
pub fn coverage_factors(
    targets: &[Vec3],
    fluid_grid: &NeighbourGrid,
    fluid: &FluidParticles,
    mass: Real,
    kernel: &CubicSpline,
    parallel: bool,
) -> Vec<Real> {
    let h = kernel.support_radius();
    let alpha = |x: &Vec3| {
        let mut sum = 0.0;
        fluid_grid.for_each_neighbour(x, h, |i, p| {
            sum += mass / fluid.densities[i as usize] * kernel.value((x - p).norm());
        });
        1.0 - sum.min(1.0)
    };
    if parallel {
        targets.par_iter().map(alpha).collect()
    } else {
        targets.iter().map(alpha).collect()
    }
}

/// Reusable buffers for [`guiding_accelerations`].
#[derive(Debug, Clone, Default)]
pub struct GuidingWorkspace {
    target_grid: NeighbourGrid,
    /// The target positions `target_grid` was built from: a frame's targets do not move over
    /// its guiding iterations, so the grid is rebuilt only when they change.
    grid_positions: Vec<Vec3>,
    /// Targets within `h` of each fluid particle.
    pairs: NeighbourList,
    /// The coverage sum of each target, then `α_g` derived from it in place.
    alpha: Vec<Real>,
}

/// Fluid particles per partial coverage sum of [`guiding_accelerations`].
const COVERAGE_CHUNK: usize = 4096;

/// External accelerations `a_X + a_V` (eqs. 6–7, convention in the module docs) of every
/// fluid particle from `targets`, written to `out` (resized to the fluid's length).
///
/// One fluid → target neighbour list serves both sums: the coverage factors `α_g` (the same
/// values as [`coverage_factors`], summed over the list's transpose) and the forces.
pub fn guiding_accelerations(
    fluid: &FluidParticles,
    targets: &TargetParticles,
    sph: &WcsphParams,
    params: &GuidingParams,
    workspace: &mut GuidingWorkspace,
    out: &mut Vec<Vec3>,
) -> Result<(), GuidingError> {
    params.validate()?;
    let n = fluid.len();
    out.clear();
    out.resize(n, Vec3::zeros());
    if n == 0 || targets.is_empty() {
        return Ok(());
    }
    let h = sph.support_radius;
    let kernel = CubicSpline::new(h);
    let mass = sph.particle_mass();
    let volume = sph.spacing.powi(3);
    let k_x = params.position_gain(h);
    let k_v = params.velocity_gain();
    let vertical_only = matches!(params.model, GuidingModel::Nie2019 { .. });
    let fx_all = params.fx_layers == FxLayers::All;

    // Cells of half the support radius (fewer candidates per query, as in sph-core's own
    // search).
    if workspace.grid_positions != targets.positions {
        workspace
            .target_grid
            .rebuild(&targets.positions, 0.5 * h, sph.parallel)?;
        workspace.grid_positions.clone_from(&targets.positions);
    }
    workspace
        .target_grid
        .query_into(&fluid.positions, h, sph.parallel, &mut workspace.pairs);
    let pairs = &workspace.pairs;

    // α_g only matters for the targets that F_X sums over: with the surface reading that is
    // one layer of many, so only those are summed (the rest keep 0 and are never read).
    // Summed in fixed chunks of fluid particles, each into its own partial sums, which are then
    // added in chunk order: parallel, yet the same values whatever the thread count.
    let coverage_of = |chunk: usize| {
        let mut part = vec![0.0; targets.len()];
        for i in chunk * COVERAGE_CHUNK..((chunk + 1) * COVERAGE_CHUNK).min(n) {
            let (xi, share) = (fluid.positions[i], mass / fluid.densities[i]);
            for &g in pairs.neighbours(i) {
                let g = g as usize;
                if fx_all || targets.layers[g] == 0 {
                    part[g] += share * kernel.value((targets.positions[g] - xi).norm());
                }
            }
        }
        part
    };
    let chunks = n.div_ceil(COVERAGE_CHUNK);
    let parts: Vec<Vec<Real>> = if sph.parallel {
        (0..chunks).into_par_iter().map(coverage_of).collect()
    } else {
        (0..chunks).map(coverage_of).collect()
    };
    let alpha = &mut workspace.alpha;
    alpha.clear();
    alpha.resize(targets.len(), 0.0);
    for part in &parts {
        alpha.iter_mut().zip(part).for_each(|(a, p)| *a += p);
    }
    alpha.iter_mut().for_each(|c| *c = 1.0 - c.min(1.0));
    let alpha = &workspace.alpha;

    let accel = |(i, a): (usize, &mut Vec3)| {
        let (xi, vi) = (fluid.positions[i], fluid.velocities[i]);
        let mut fx = Vec3::zeros();
        let mut fv = Vec3::zeros();
        for &g in pairs.neighbours(i) {
            let g = g as usize;
            let d = targets.positions[g] - xi;
            let r = d.norm();
            let w = volume * kernel.value(r);
            if (fx_all || targets.layers[g] == 0) && r > 1e-9 {
                fx += d * (alpha[g] * w / r);
            }
            let vg = targets.velocities[g];
            if vertical_only {
                fv.z += (vg.z - vi.z) * w;
            } else {
                fv += (vg - vi) * w;
            }
        }
        *a = fx * k_x + fv * k_v;
    };
    if sph.parallel {
        out.par_iter_mut().enumerate().for_each(accel);
    } else {
        out.iter_mut().enumerate().for_each(accel);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use sph_core::lattice_block;

    fn fluid_block(counts: [usize; 3], d: Real) -> FluidParticles {
        let mut f = FluidParticles::new();
        for p in lattice_block(Vec3::zeros(), counts, d) {
            f.push(p, Vec3::zeros(), 1000.0).unwrap();
        }
        f
    }

    fn one_target(x: Vec3, v: Vec3) -> TargetParticles {
        TargetParticles {
            positions: vec![x],
            velocities: vec![v],
            ids: vec![0],
            layers: vec![0],
        }
    }

    #[test]
    fn alpha_is_zero_inside_the_fluid_and_one_outside() {
        let sph = WcsphParams::for_spacing(0.02, 0.2);
        let f = fluid_block([10, 10, 10], 0.02);
        let grid = NeighbourGrid::build(&f.positions, sph.support_radius, false).unwrap();
        let k = CubicSpline::new(sph.support_radius);
        let a = coverage_factors(
            &[Vec3::new(0.1, 0.1, 0.1), Vec3::new(0.1, 0.1, 1.0)],
            &grid,
            &f,
            sph.particle_mass(),
            &k,
            false,
        );
        // Off-lattice the discrete sum deviates from 1 by a fraction of a percent.
        assert!(a[0] < 0.01, "inside: {}", a[0]);
        assert_eq!(a[1], 1.0);
    }

    proptest! {
        #[test]
        fn alpha_in_unit_interval(x in 0.0f32..0.3, y in 0.0f32..0.3, z in 0.0f32..0.4) {
            let sph = WcsphParams::for_spacing(0.02, 0.2);
            let f = fluid_block([8, 8, 8], 0.02);
            let grid = NeighbourGrid::build(&f.positions, sph.support_radius, false).unwrap();
            let k = CubicSpline::new(sph.support_radius);
            let a = coverage_factors(&[Vec3::new(x, y, z)], &grid, &f, sph.particle_mass(), &k, false)[0];
            prop_assert!((0.0..=1.0).contains(&a));
        }

        #[test]
        fn position_force_points_toward_the_target(dx in -1.0f32..1.0, dy in -1.0f32..1.0, dz in -1.0f32..1.0) {
            let sph = WcsphParams::for_spacing(0.02, 0.2);
            let mut f = FluidParticles::new();
            f.push(Vec3::new(0.5, 0.5, 0.5), Vec3::zeros(), 1000.0).unwrap();
            let offset = Vec3::new(dx, dy, dz) * 0.03;
            prop_assume!(offset.norm() > 1e-3 && offset.norm() < sph.support_radius * 0.99);
            let t = one_target(Vec3::new(0.5, 0.5, 0.5) + offset, Vec3::zeros());
            let mut out = Vec::new();
            guiding_accelerations(&f, &t, &sph, &GuidingParams::default(), &mut GuidingWorkspace::default(), &mut out).unwrap();
            let a = out[0];
            prop_assert!(a.norm() > 0.0);
            prop_assert!((a.normalize() - offset.normalize()).norm() < 1e-4);
        }

        #[test]
        fn velocity_force_vanishes_when_velocities_match(u in -1.0f32..1.0, v in -1.0f32..1.0, w in -1.0f32..1.0) {
            let sph = WcsphParams::for_spacing(0.02, 0.2);
            let vel = Vec3::new(u, v, w);
            let mut f = FluidParticles::new();
            f.push(Vec3::new(0.5, 0.5, 0.5), vel, 1000.0).unwrap();
            // A target exactly at the particle: no direction, so F_X is zero too.
            let t = one_target(Vec3::new(0.5, 0.5, 0.5), vel);
            let mut out = Vec::new();
            guiding_accelerations(&f, &t, &sph, &GuidingParams::default(), &mut GuidingWorkspace::default(), &mut out).unwrap();
            prop_assert!(out[0].norm() < 1e-5);
            // A different target velocity drags toward it.
            let t2 = one_target(Vec3::new(0.5, 0.5, 0.5), vel + Vec3::new(0.5, 0.0, 0.0));
            guiding_accelerations(&f, &t2, &sph, &GuidingParams::default(), &mut GuidingWorkspace::default(), &mut out).unwrap();
            prop_assert!(out[0].x > 0.0 && out[0].y.abs() < 1e-5);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// The shared neighbour list gives eqs. 6–7 summed over every target, with `α_g`
        /// from `coverage_factors` (the definition), for either F_X reading, serial or not,
        /// and with the target grid kept from an earlier call.
        #[test]
        fn accelerations_equal_the_direct_sums(
            seed in any::<u64>(),
            count in 1usize..200,
            all_layers in any::<bool>(),
            parallel in any::<bool>(),
        ) {
            let mut sph = WcsphParams::for_spacing(0.02, 0.2);
            sph.parallel = parallel;
            let h = sph.support_radius;
            let mut s = seed | 1;
            let mut next = move || {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                (s >> 40) as Real / (1u64 << 24) as Real
            };
            let mut f = fluid_block([6, 6, 5], 0.02);
            for (x, v) in f.positions.iter_mut().zip(f.velocities.iter_mut()) {
                *x += Vec3::new(next(), next(), next()) * 0.01;
                *v = Vec3::new(next(), next(), next()) - Vec3::repeat(0.5);
            }
            for rho in f.densities.iter_mut() {
                *rho = 950.0 + 100.0 * next();
            }
            let mut t = TargetParticles::default();
            for g in 0..count {
                t.positions.push(Vec3::new(next(), next(), next()) * 0.14 - Vec3::repeat(0.01));
                t.velocities.push(Vec3::new(next(), next(), next()));
                t.ids.push(g as u32);
                t.layers.push((g % 3) as u16);
            }
            let mut params = GuidingParams::default();
            if all_layers {
                params.fx_layers = FxLayers::All;
            }
            let mut ws = GuidingWorkspace::default();
            let mut out = Vec::new();
            // A first call on other targets, so the second must notice they changed.
            let mut other = t.clone();
            other.positions.iter_mut().for_each(|x| x.z += 0.05);
            guiding_accelerations(&f, &other, &sph, &params, &mut ws, &mut out).unwrap();
            guiding_accelerations(&f, &t, &sph, &params, &mut ws, &mut out).unwrap();

            let kernel = CubicSpline::new(h);
            let grid = NeighbourGrid::build(&f.positions, h, false).unwrap();
            let alpha = coverage_factors(&t.positions, &grid, &f, sph.particle_mass(), &kernel, false);
            let volume = sph.spacing.powi(3);
            // The convention of the module docs, written out.
            let k_x = params.position_weight * h / (0.002 * 0.002);
            let k_v = params.velocity_weight / 0.002;
            for ((xi, vi), got) in f.positions.iter().zip(&f.velocities).zip(&out) {
                let (mut fx, mut fv, mut scale) = (Vec3::zeros(), Vec3::zeros(), 0.0);
                for (((xg, vg), &layer), &alpha_g) in t.positions.iter().zip(&t.velocities).zip(&t.layers).zip(&alpha) {
                    let d = xg - xi;
                    let r = d.norm();
                    if r >= h {
                        continue;
                    }
                    let w = volume * kernel.value(r);
                    if (all_layers || layer == 0) && r > 1e-9 {
                        fx += d * (alpha_g * w / r);
                    }
                    fv += (vg - vi) * w;
                    scale += w * (k_x + k_v * 3.0);
                }
                let direct = fx * k_x + fv * k_v;
                prop_assert!((got - direct).norm() <= 1e-4 * scale.max(1e-9), "{} vs {}", got, direct);
            }
        }
    }

    #[test]
    fn nie2019_guides_vertical_velocity_only() {
        let sph = WcsphParams::for_spacing(0.02, 0.2);
        let mut f = FluidParticles::new();
        f.push(Vec3::new(0.5, 0.5, 0.5), Vec3::zeros(), 1000.0)
            .unwrap();
        let t = one_target(Vec3::new(0.5, 0.5, 0.5), Vec3::new(1.0, 1.0, 1.0));
        let mut out = Vec::new();
        guiding_accelerations(
            &f,
            &t,
            &sph,
            &GuidingParams::nie2019(0.0),
            &mut GuidingWorkspace::default(),
            &mut out,
        )
        .unwrap();
        assert_eq!((out[0].x, out[0].y), (0.0, 0.0));
        assert!(out[0].z > 0.0);
    }
}
