//! Divergence-free SPH (Bender & Koschier 2015, 2017): an implicit pressure solver that keeps
//! both the density and its rate of change at rest values, so the step is limited by a CFL
//! number on the particle speed instead of the speed of sound.
//!
//! Per step (the divergence-free solve of the paper's end of step runs at the start of the
//! next one, after the neighbour search, so that particles added or removed between steps are
//! treated like any other):
//! 1. one fused pass: densities `ρ_i`, the DFSPH factors `α_i` and the density change rate
//!    `Dρ_i/Dt` of the current velocities;
//! 2. divergence-free solve: Jacobi iterations on `κ^v_i = (Dρ_i/Dt / ρ₀) α_i / Δt` until the
//!    mean compression rate is below [`DfsphParams::max_divergence_error`] per step;
//! 3. non-pressure accelerations (viscosity, boundary friction, gravity, the caller's external
//!    acceleration), `Δt = min(max_dt, Δt_cfl)` with `(v_max + a_max Δt_cfl) Δt_cfl = cfl · d`
//!    ([`cfl_step`]: no particle moves more than `cfl · d` at the speed the step ends with),
//!    predicted velocity;
//! 4. constant-density solve: Jacobi iterations on `κ_i = (ρ*_i / ρ₀ − 1) α_i / Δt²` until the
//!    mean predicted compression is below [`DfsphParams::max_density_error`];
//! 5. positions from the corrected velocities (symplectic Euler).
//!
//! With `V = m / ρ₀` and boundary volumes `V_b`, one Jacobi update of either solve is the
//! symmetric pair force `Δv_i = −Δt [Σ_j V (κ_i + κ_j) ∇W_ij + κ_i Σ_b V_b ∇W_ib]` (momentum
//! conserving between fluid particles; the boundary term is Akinci 2012's, as in SPlisHSPlasH)
//! and `α_i = 1 / (|Σ_j V ∇W_ij + Σ_b V_b ∇W_ib|² + Σ_j |V ∇W_ij|²)`. Every pass computes
//! each particle's sum over its neighbour list in list order into its own output slot, so
//! results are bitwise identical with and without rayon.
//!
//! Positions do not change during a step's solves, so the fused pass stores every fluid
//! pair's kernel gradient and each particle's summed boundary gradient ([`PairGradients`]);
//! the Jacobi iterations then only gather (no kernel evaluation, no boundary list).

use crate::boundary::BoundaryParticles;
use crate::error::{SphError, positive};
use crate::kernels::Kernels;
use crate::math::{Real, Vec3};
use crate::neighbours::NeighbourList;
use rayon::prelude::*;

/// Parameters of the DFSPH pressure solver ([`crate::PressureSolver::Dfsph`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct DfsphParams {
    /// Largest mean predicted compression `⟨max(ρ*/ρ₀ − 1, 0)⟩` the constant-density solve
    /// accepts (relative). Default 0.001 (0.1 %).
    pub max_density_error: Real,
    /// Largest mean compression rate `⟨max(Dρ/Dt, 0)⟩ Δt / ρ₀` (relative, per step) the
    /// divergence-free solve accepts. Default 0.001 (0.1 % per step, SPlisHSPlasH's default).
    pub max_divergence_error: Real,
    /// Fewest constant-density iterations per step. Default 2.
    pub min_iterations: u32,
    /// Most iterations of either solve per step. Default 100.
    pub max_iterations: u32,
    /// Run the divergence-free solve (Bender & Koschier's second solver). Default true.
    pub divergence_solve: bool,
    /// Warm start of the constant-density solve: this fraction of each particle's pressure
    /// of the previous step (kept in [`crate::FluidParticles::pressures`], so it follows
    /// reordering, generation and extinction) is applied before the first iteration, and the
    /// iterations correct what remains (Bender & Koschier 2017). Default 0, a cold start:
    /// measured on the guided run at 0.01 s steps (ARCHITECTURE.md, "Guiding in physical
    /// time"), 0.5 cut the density iterations from 6.0 to 5.0 per step and a reconstruct's
    /// time by 6 %, while 0.9 blew a settling tank up (the solve only removes compression, so
    /// an over-pushed particle is never pulled back).
    pub warm_start: Real,
    /// Particles with fewer neighbours (fluid + boundary, within the support radius) are left
    /// out of the divergence-free solve: at the free surface the summed density change rate
    /// is not a compression. Default 20 (SPlisHSPlasH's 3D value).
    pub min_divergence_neighbours: u32,
}

impl Default for DfsphParams {
    fn default() -> Self {
        Self {
            max_density_error: 0.001,
            max_divergence_error: 0.001,
            min_iterations: 2,
            max_iterations: 100,
            divergence_solve: true,
            min_divergence_neighbours: 20,
            warm_start: 0.0,
        }
    }
}

impl DfsphParams {
    /// Check every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), SphError> {
        positive("max_density_error", self.max_density_error)?;
        positive("max_divergence_error", self.max_divergence_error)?;
        if !(0.0..=1.0).contains(&self.warm_start) {
            return Err(SphError::InvalidParameter {
                name: "warm_start",
                value: self.warm_start,
                reason: "must be in 0..=1",
            });
        }
        if self.max_iterations == 0 || self.min_iterations > self.max_iterations {
            return Err(SphError::InvalidParameter {
                name: "max_iterations",
                value: self.max_iterations as Real,
                reason: "must be at least 1 and at least min_iterations",
            });
        }
        Ok(())
    }
}

/// The fluid's and boundary's geometry for one step: everything the DFSPH passes read.
#[derive(Debug, Clone, Copy)]
pub struct DfsphGeometry<'a> {
    /// Fluid positions.
    pub positions: &'a [Vec3],
    /// Fluid–fluid neighbours (each list may include the particle itself and particles
    /// beyond the support radius: the kernels are zero there).
    pub fluid_neighbours: &'a NeighbourList,
    /// Boundary particles.
    pub boundary: &'a BoundaryParticles,
    /// Fluid–boundary neighbours.
    pub boundary_neighbours: &'a NeighbourList,
    /// The kernels (the cubic spline is used).
    pub kernels: &'a Kernels,
    /// Fluid particle volume `m / ρ₀` (m³).
    pub volume: Real,
    /// Use rayon (results are identical either way).
    pub parallel: bool,
}

/// The kernel gradients of one step's geometry, stored by [`density_factor_divergence`] for the
/// Jacobi iterations and the viscosity.
///
/// Row `i` of the fluid neighbour list owns the slots `offsets[i]..offsets[i + 1]` of the
/// per-slot arrays; its first `within[i]` slots hold, in list order, the neighbours `j ≠ i`
/// strictly inside the support radius. A list built with a Verlet skin carries ~1.5× more
/// entries than that; the gathers read only the compacted prefix.
#[derive(Debug, Clone, Default)]
pub struct PairGradients {
    /// The neighbour `j` of each compacted slot.
    pub neighbour: Vec<u32>,
    /// `∇W_ij` (cubic spline) of each compacted slot.
    pub fluid: Vec<Vec3>,
    /// The viscosity kernel `W_visc(|x_ij|)` of each compacted slot.
    pub viscosity_kernel: Vec<Real>,
    /// Number of compacted slots of each row.
    pub within: Vec<u32>,
    /// `Σ_b V_b ∇W_ib` of every fluid particle.
    pub boundary_sum: Vec<Vec3>,
    /// `Σ_b V_b W_visc(|x_ib|)` of every fluid particle.
    pub boundary_viscosity_sum: Vec<Real>,
}

impl PairGradients {
    /// The gradients of `g`'s geometry (what [`density_factor_divergence`] stores as a side
    /// effect, for callers that only need the Jacobi updates).
    pub fn new(g: &DfsphGeometry<'_>) -> Self {
        let n = g.positions.len();
        let mut out = Self::default();
        let (mut rho, mut alpha, mut div, mut count) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0; n]);
        density_factor_divergence(
            g,
            1.0,
            1.0,
            &vec![Vec3::zeros(); n],
            &mut rho,
            &mut alpha,
            &mut div,
            &mut count,
            &mut out,
        );
        out
    }

    /// The compacted slot range of row `i` of `list` (the list these gradients were built on).
    #[inline]
    pub fn row(&self, list: &NeighbourList, i: usize) -> std::ops::Range<usize> {
        let a = list.offsets[i] as usize;
        a..a + self.within[i] as usize
    }
}

/// Splits `buffer` into the per-query slices of `list` (`buffer.len() == list.pair_count()`).
fn per_query<'a, T>(mut buffer: &'a mut [T], list: &NeighbourList) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(list.len());
    for w in list.offsets.windows(2) {
        let (head, tail) = buffer.split_at_mut((w[1] - w[0]) as usize);
        out.push(head);
        buffer = tail;
    }
    out
}

/// One particle's output slots of [`density_factor_divergence`].
struct FusedSlots<'a> {
    density: &'a mut Real,
    factor: &'a mut Real,
    divergence: &'a mut Real,
    count: &'a mut u32,
    neighbour: &'a mut [u32],
    gradient: &'a mut [Vec3],
    viscosity_kernel: &'a mut [Real],
    within: &'a mut u32,
    boundary_sum: &'a mut Vec3,
    boundary_viscosity_sum: &'a mut Real,
}

/// One fused pass over every particle's neighbours: density `ρ_i` (kg/m³), the DFSPH factor
/// `α_i` (m², 0 for a particle without neighbours), the relative density change rate of
/// `velocities` (1/s), the neighbour count within the support radius, and the step's kernel
/// gradients and viscosity kernel values into `gradients` (resized).
#[allow(clippy::too_many_arguments)] // one flat kernel over the step's buffers
pub fn density_factor_divergence(
    g: &DfsphGeometry<'_>,
    mass: Real,
    rest_density: Real,
    velocities: &[Vec3],
    densities: &mut [Real],
    factors: &mut [Real],
    divergence: &mut [Real],
    neighbour_counts: &mut [u32],
    gradients: &mut PairGradients,
) {
    let (x, w) = (g.positions, &g.kernels.cubic);
    let visc = &g.kernels.viscosity;
    let h2 = w.support_radius() * w.support_radius();
    let (n, pairs) = (x.len(), g.fluid_neighbours.pair_count());
    gradients.neighbour.resize(pairs, 0);
    gradients.fluid.resize(pairs, Vec3::zeros());
    gradients.viscosity_kernel.resize(pairs, 0.0);
    gradients.within.resize(n, 0);
    gradients.boundary_sum.resize(n, Vec3::zeros());
    gradients.boundary_viscosity_sum.resize(n, 0.0);
    let list = g.fluid_neighbours;
    let slots: Vec<FusedSlots<'_>> = densities
        .iter_mut()
        .zip(factors.iter_mut())
        .zip(divergence.iter_mut())
        .zip(neighbour_counts.iter_mut())
        .zip(per_query(&mut gradients.neighbour, list))
        .zip(per_query(&mut gradients.fluid, list))
        .zip(per_query(&mut gradients.viscosity_kernel, list))
        .zip(gradients.within.iter_mut())
        .zip(gradients.boundary_sum.iter_mut())
        .zip(gradients.boundary_viscosity_sum.iter_mut())
        .map(
            |(
                (
                    (
                        ((((((density, factor), divergence), count), neighbour), gradient), vk),
                        within,
                    ),
                    bs,
                ),
                bvs,
            )| FusedSlots {
                density,
                factor,
                divergence,
                count,
                neighbour,
                gradient,
                viscosity_kernel: vk,
                within,
                boundary_sum: bs,
                boundary_viscosity_sum: bvs,
            },
        )
        .collect();
    let pass = |(i, s): (usize, FusedSlots<'_>)| {
        let (xi, vi) = (x[i], velocities[i]);
        let (mut sum_w, mut grad, mut grad2, mut s_div, mut n) =
            (0.0, Vec3::zeros(), 0.0, 0.0, 0u32);
        let mut k = 0usize;
        for &j in list.neighbours(i) {
            let ju = j as usize;
            let xij = xi - x[ju];
            let r2 = xij.norm_squared();
            if r2 >= h2 {
                continue;
            }
            n += 1;
            let r = r2.sqrt();
            let (wij, gw) = w.value_and_gradient(&xij, r);
            sum_w += wij;
            if ju != i {
                s.neighbour[k] = j;
                s.gradient[k] = gw;
                s.viscosity_kernel[k] = visc.value(r);
                k += 1;
                grad += gw;
                grad2 += gw.norm_squared();
                s_div += (vi - velocities[ju]).dot(&gw);
            }
        }
        *s.within = k as u32;
        let (mut sum_wb, mut grad_b, mut s_div_b, mut visc_b) = (0.0, Vec3::zeros(), 0.0, 0.0);
        for &b in g.boundary_neighbours.neighbours(i) {
            let b = b as usize;
            let xib = xi - g.boundary.positions[b];
            let r2 = xib.norm_squared();
            if r2 >= h2 {
                continue;
            }
            n += 1;
            let vb = g.boundary.volumes[b];
            let r = r2.sqrt();
            let (wib, gw) = w.value_and_gradient(&xib, r);
            sum_wb += vb * wib;
            visc_b += vb * visc.value(r);
            let gw = gw * vb;
            grad_b += gw;
            s_div_b += vi.dot(&gw);
        }
        *s.density = mass * sum_w + rest_density * sum_wb;
        let v = g.volume;
        let denom = (grad * v + grad_b).norm_squared() + v * v * grad2;
        *s.factor = if denom > 1e-6 { 1.0 / denom } else { 0.0 };
        *s.divergence = v * s_div + s_div_b;
        *s.count = n;
        *s.boundary_sum = grad_b;
        *s.boundary_viscosity_sum = visc_b;
    };
    if g.parallel {
        slots.into_par_iter().enumerate().for_each(pass);
    } else {
        slots.into_iter().enumerate().for_each(pass);
    }
}

/// Relative density change rates `(Dρ_i/Dt)/ρ₀` (1/s) of `velocities` for every particle:
/// `Σ_j V (v_i − v_j)·∇W_ij + v_i·Σ_b V_b ∇W_ib` (static boundary).
pub fn divergences(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    velocities: &[Vec3],
    out: &mut [Real],
) {
    let list = g.fluid_neighbours;
    let f = |(i, d): (usize, &mut Real)| {
        let vi = velocities[i];
        let row = gradients.row(list, i);
        let mut s = 0.0;
        for (&j, gij) in gradients.neighbour[row.clone()]
            .iter()
            .zip(&gradients.fluid[row])
        {
            s += (vi - velocities[j as usize]).dot(gij);
        }
        *d = g.volume * s + vi.dot(&gradients.boundary_sum[i]);
    };
    if g.parallel {
        out.par_iter_mut().enumerate().for_each(f);
    } else {
        out.iter_mut().enumerate().for_each(f);
    }
}

/// The DFSPH pressure acceleration of the stiffness values `kappa` (m²/s²) for every
/// particle: `a_i = −Σ_j V (κ_i + κ_j) ∇W_ij − κ_i Σ_b V_b ∇W_ib`, written into `out`.
/// Between fluid particles these are pair forces (they sum to zero for equal masses).
pub fn pressure_accelerations(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    kappa: &[Real],
    out: &mut [Vec3],
) {
    let list = g.fluid_neighbours;
    let f = |(i, a): (usize, &mut Vec3)| {
        let ki = kappa[i];
        let row = gradients.row(list, i);
        let mut s = Vec3::zeros();
        for (&j, gij) in gradients.neighbour[row.clone()]
            .iter()
            .zip(&gradients.fluid[row])
        {
            s += gij * (ki + kappa[j as usize]);
        }
        *a = -(s * g.volume + gradients.boundary_sum[i] * ki);
    };
    if g.parallel {
        out.par_iter_mut().enumerate().for_each(f);
    } else {
        out.iter_mut().enumerate().for_each(f);
    }
}

/// The non-pressure accelerations of a DFSPH step from the stored kernel values: viscosity
/// `μ/ρ_i Σ_j m/ρ_j (v_j − v_i) W_visc,ij`, boundary friction `−μ_b/ρ_i v_i Σ_b V_b W_visc,ib`,
/// gravity and the caller's `external` acceleration, written into `out`.
#[allow(clippy::too_many_arguments)] // one flat kernel over the step's buffers
pub fn non_pressure_accelerations(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    velocities: &[Vec3],
    densities: &[Real],
    mass: Real,
    viscosity: Real,
    boundary_viscosity: Real,
    gravity: Vec3,
    external: Option<&[Vec3]>,
    out: &mut [Vec3],
) {
    let list = g.fluid_neighbours;
    let f = |(i, a): (usize, &mut Vec3)| {
        let vi = velocities[i];
        let row = gradients.row(list, i);
        let mut f_v = Vec3::zeros();
        for (&j, &wv) in gradients.neighbour[row.clone()]
            .iter()
            .zip(&gradients.viscosity_kernel[row])
        {
            let j = j as usize;
            f_v += (velocities[j] - vi) * (mass / densities[j] * wv);
        }
        let f_b = -vi * (gradients.boundary_viscosity_sum[i] * boundary_viscosity);
        let mut acc = (f_v * viscosity + f_b) / densities[i] + gravity;
        if let Some(ext) = external {
            acc += ext[i];
        }
        *a = acc;
    };
    if g.parallel {
        out.par_iter_mut().enumerate().for_each(f);
    } else {
        out.iter_mut().enumerate().for_each(f);
    }
}

/// What one DFSPH solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveReport {
    /// Jacobi iterations.
    pub iterations: u32,
    /// The mean error at the end (relative; see [`DfsphParams`]).
    pub error: Real,
}

/// Scratch arrays of the DFSPH solves, reused across steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct DfsphWork {
    pub factors: Vec<Real>,
    pub divergence: Vec<Real>,
    pub counts: Vec<u32>,
    pub kappa: Vec<Real>,
    pub kappa_total: Vec<Real>,
    pub pressure_acc: Vec<Vec3>,
    pub v_start: Vec<Vec3>,
    pub gradients: PairGradients,
}

impl DfsphWork {
    pub fn resize(&mut self, n: usize) {
        self.factors.resize(n, 0.0);
        self.divergence.resize(n, 0.0);
        self.counts.resize(n, 0);
        self.kappa.resize(n, 0.0);
        self.kappa_total.resize(n, 0.0);
        self.pressure_acc.resize(n, Vec3::zeros());
    }
}

/// Add `dt · a` to each velocity, in parallel or not.
fn kick(velocities: &mut [Vec3], acc: &[Vec3], dt: Real, parallel: bool) {
    let f = |(v, a): (&mut Vec3, &Vec3)| *v += a * dt;
    if parallel {
        velocities.par_iter_mut().zip(acc.par_iter()).for_each(f);
    } else {
        velocities.iter_mut().zip(acc.iter()).for_each(f);
    }
}

/// The divergence-free solve: makes `velocities` free of compression at the current positions.
/// Expects `work.divergence` to hold the divergence of `velocities` and `work.factors`,
/// `work.counts` this step's values (from [`density_factor_divergence`]).
pub(crate) fn divergence_solve(
    g: &DfsphGeometry<'_>,
    params: &DfsphParams,
    dt: Real,
    velocities: &mut [Vec3],
    work: &mut DfsphWork,
) -> SolveReport {
    let n = velocities.len();
    let eta = params.max_divergence_error / dt;
    let min_n = params.min_divergence_neighbours;
    let mut report = SolveReport::default();
    loop {
        // Compression rates only, and none at the free surface.
        let mut sum = 0.0f64;
        for ((k, &d), (&a, &c)) in work
            .kappa
            .iter_mut()
            .zip(&work.divergence)
            .zip(work.factors.iter().zip(&work.counts))
        {
            let b = if c < min_n { 0.0 } else { d.max(0.0) };
            sum += b as f64;
            *k = b * a / dt;
        }
        report.error = (sum / n as f64) as Real * dt;
        if (report.error as f64) <= (eta * dt) as f64 || report.iterations >= params.max_iterations
        {
            break;
        }
        pressure_accelerations(g, &work.gradients, &work.kappa, &mut work.pressure_acc);
        kick(velocities, &work.pressure_acc, dt, g.parallel);
        divergences(g, &work.gradients, velocities, &mut work.divergence);
        report.iterations += 1;
    }
    report
}

/// The constant-density solve: corrects the predicted `velocities` so that the densities
/// predicted one step ahead are at most the rest density. `densities` are this step's (kg/m³).
/// The density error already present is removed at the rate of a step of `correction_time`
/// (≥ `dt`; equal to it except for a step much shorter than the usual ones), the compression
/// the velocities would add within `dt` in full. Leaves the accumulated stiffness in
/// `work.kappa_total`. A warm start in `work.kappa` (stiffness values, 0 for none) is applied
/// first and counted in the total.
#[allow(clippy::too_many_arguments)] // one solve over the step's buffers
pub(crate) fn density_solve(
    g: &DfsphGeometry<'_>,
    params: &DfsphParams,
    rest_density: Real,
    densities: &[Real],
    dt: Real,
    correction_time: Real,
    velocities: &mut [Vec3],
    work: &mut DfsphWork,
) -> SolveReport {
    let n = velocities.len();
    let inv_rho0 = 1.0 / rest_density;
    let inv_dt2 = 1.0 / (dt * dt);
    let share = dt / correction_time.max(dt);
    work.kappa_total.clone_from(&work.kappa);
    if work.kappa.iter().any(|&k| k != 0.0) {
        pressure_accelerations(g, &work.gradients, &work.kappa, &mut work.pressure_acc);
        kick(velocities, &work.pressure_acc, dt, g.parallel);
    }
    divergences(g, &work.gradients, velocities, &mut work.divergence);
    let mut report = SolveReport::default();
    loop {
        let mut sum = 0.0f64;
        for (((k, kt), &d), (&a, &rho)) in work
            .kappa
            .iter_mut()
            .zip(work.kappa_total.iter_mut())
            .zip(&work.divergence)
            .zip(work.factors.iter().zip(densities))
        {
            let b = ((rho * inv_rho0 - 1.0) * share + dt * d).max(0.0);
            sum += b as f64;
            *k = b * a * inv_dt2;
            *kt += *k;
        }
        report.error = (sum / n as f64) as Real;
        let converged =
            report.error <= params.max_density_error && report.iterations >= params.min_iterations;
        if converged || report.iterations >= params.max_iterations {
            // The last κ was not applied.
            for (kt, k) in work.kappa_total.iter_mut().zip(&work.kappa) {
                *kt -= k;
            }
            break;
        }
        pressure_accelerations(g, &work.gradients, &work.kappa, &mut work.pressure_acc);
        kick(velocities, &work.pressure_acc, dt, g.parallel);
        divergences(g, &work.gradients, velocities, &mut work.divergence);
        report.iterations += 1;
    }
    report
}

/// The longest DFSPH step `Δt` with `(v_max + a_max Δt) Δt ≤ reach`, `reach = cfl · d`: no
/// particle moves more than `reach` in a step at the speed it has at the step's end (the
/// predicted-velocity CFL condition of SPlisHSPlasH's DFSPH). Infinite for still water without
/// forces.
///
/// It replaced `min(cfl · d / v_max, 0.25 √(d / a_max))` (2026-12-18): that acceleration
/// criterion, an explicit solver's, held still water under gravity alone to 0.011 s at
/// d = 0.02 m and the guided fluid to about 0.003 s, while the implicit pressure solve needs
/// only the displacement bound (ARCHITECTURE.md, "Guiding in physical time").
pub fn cfl_step(v_max: Real, a_max: Real, reach: Real) -> Real {
    // The positive root of a Δt² + v Δt − reach = 0, in the form without cancellation.
    let root = (v_max * v_max + 4.0 * a_max * reach).sqrt();
    if v_max + root > 0.0 {
        2.0 * reach / (v_max + root)
    } else {
        Real::INFINITY
    }
}

/// Which pressure solver a [`crate::Simulation`] steps with.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
#[non_exhaustive]
pub enum PressureSolver {
    /// Weakly compressible SPH: Tait pressure from the density, explicit, the step limited by
    /// the speed of sound (`cfl · d / (c + v_max)`). The paper's solver and the default.
    #[default]
    Wcsph,
    /// Divergence-free SPH (this module): implicit pressure, the step limited by the particle
    /// speed ([`cfl_step`]) and the caller's `max_dt`. The Tait fields of
    /// [`crate::WcsphParams`] (`speed_of_sound`, `gamma`, `pressure_form`) are not used.
    Dfsph(DfsphParams),
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The step meets the displacement bound with equality, and neither a faster nor a
        /// more accelerated fluid gets a longer one.
        #[test]
        fn the_cfl_step_moves_no_particle_beyond_its_reach(
            v in 0.0f32..20.0, a in 0.0f32..2000.0, reach in 1e-4f32..0.1,
        ) {
            prop_assume!(v > 1e-3 || a > 1e-3);
            let dt = cfl_step(v, a, reach);
            prop_assert!(dt > 0.0 && dt.is_finite());
            let moved = (v + a * dt) * dt;
            prop_assert!((moved - reach).abs() <= 1e-3 * reach, "{moved} vs {reach}");
            prop_assert!(cfl_step(v * 1.5 + 0.01, a, reach) <= dt);
            prop_assert!(cfl_step(v, a * 1.5 + 0.01, reach) <= dt);
        }
    }

    #[test]
    fn a_warm_start_is_a_share_of_the_last_pressure() {
        for bad in [-0.1, 1.5, Real::NAN] {
            let p = DfsphParams {
                warm_start: bad,
                ..DfsphParams::default()
            };
            assert!(p.validate().is_err(), "{bad}");
        }
        assert_eq!(DfsphParams::default().warm_start, 0.0);
    }

    #[test]
    fn still_water_under_gravity_takes_the_free_fall_step() {
        // v = 0: a Δt² = cfl d, so Δt = √(cfl d / g) (0.029 s at d = 0.02, cfl 0.4).
        let dt = cfl_step(0.0, 9.81, 0.4 * 0.02);
        assert!((dt - (0.008f32 / 9.81).sqrt()).abs() < 1e-6);
        assert_eq!(cfl_step(0.0, 0.0, 0.008), Real::INFINITY);
        assert!((cfl_step(2.0, 0.0, 0.008) - 0.004).abs() < 1e-7);
    }
}
