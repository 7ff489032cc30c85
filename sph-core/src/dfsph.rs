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
//!    acceleration), `Δt = min(max_dt, cfl · d / v_max, 0.25 √(d / a_max))`, predicted velocity;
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
        }
    }
}

impl DfsphParams {
    /// Check every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), SphError> {
        positive("max_density_error", self.max_density_error)?;
        positive("max_divergence_error", self.max_divergence_error)?;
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
/// Jacobi iterations.
#[derive(Debug, Clone, Default)]
pub struct PairGradients {
    /// `∇W_ij` for every entry of the fluid neighbour list, in list order (zero for the
    /// particle itself and for entries beyond the support radius).
    pub fluid: Vec<Vec3>,
    /// `Σ_b V_b ∇W_ib` of every fluid particle.
    pub boundary_sum: Vec<Vec3>,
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
type FusedSlots<'a> = (
    (
        (((&'a mut Real, &'a mut Real), &'a mut Real), &'a mut u32),
        &'a mut [Vec3],
    ),
    &'a mut Vec3,
);

/// One fused pass over every particle's neighbours: density `ρ_i` (kg/m³), the DFSPH factor
/// `α_i` (m², 0 for a particle without neighbours), the relative density change rate of
/// `velocities` (1/s), the neighbour count within the support radius, and the step's kernel
/// gradients into `gradients` (resized).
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
    let h2 = w.support_radius() * w.support_radius();
    gradients
        .fluid
        .resize(g.fluid_neighbours.pair_count(), Vec3::zeros());
    gradients.boundary_sum.resize(x.len(), Vec3::zeros());
    let pair_slots = per_query(&mut gradients.fluid, g.fluid_neighbours);
    let pass =
        |(i, (((((rho, alpha), div), count), pairs), boundary_sum)): (usize, FusedSlots<'_>)| {
            let (xi, vi) = (x[i], velocities[i]);
            let (mut sum_w, mut grad, mut grad2, mut s_div, mut n) =
                (0.0, Vec3::zeros(), 0.0, 0.0, 0u32);
            for (&j, gij) in g
                .fluid_neighbours
                .neighbours(i)
                .iter()
                .zip(pairs.iter_mut())
            {
                let j = j as usize;
                let xij = xi - x[j];
                let r2 = xij.norm_squared();
                *gij = Vec3::zeros();
                if r2 >= h2 {
                    continue;
                }
                n += 1;
                let (wij, gw) = w.value_and_gradient(&xij, r2.sqrt());
                sum_w += wij;
                if j != i {
                    *gij = gw;
                    grad += gw;
                    grad2 += gw.norm_squared();
                    s_div += (vi - velocities[j]).dot(&gw);
                }
            }
            let (mut sum_wb, mut grad_b, mut s_div_b) = (0.0, Vec3::zeros(), 0.0);
            for &b in g.boundary_neighbours.neighbours(i) {
                let b = b as usize;
                let xib = xi - g.boundary.positions[b];
                let r2 = xib.norm_squared();
                if r2 >= h2 {
                    continue;
                }
                n += 1;
                let vb = g.boundary.volumes[b];
                let (wib, gw) = w.value_and_gradient(&xib, r2.sqrt());
                sum_wb += vb * wib;
                let gw = gw * vb;
                grad_b += gw;
                s_div_b += vi.dot(&gw);
            }
            *rho = mass * sum_w + rest_density * sum_wb;
            let v = g.volume;
            let denom = (grad * v + grad_b).norm_squared() + v * v * grad2;
            *alpha = if denom > 1e-6 { 1.0 / denom } else { 0.0 };
            *div = v * s_div + s_div_b;
            *count = n;
            *boundary_sum = grad_b;
        };
    if g.parallel {
        densities
            .par_iter_mut()
            .zip(factors.par_iter_mut())
            .zip(divergence.par_iter_mut())
            .zip(neighbour_counts.par_iter_mut())
            .zip(pair_slots.into_par_iter())
            .zip(gradients.boundary_sum.par_iter_mut())
            .enumerate()
            .for_each(pass);
    } else {
        densities
            .iter_mut()
            .zip(factors.iter_mut())
            .zip(divergence.iter_mut())
            .zip(neighbour_counts.iter_mut())
            .zip(pair_slots)
            .zip(gradients.boundary_sum.iter_mut())
            .enumerate()
            .for_each(pass);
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
        let (a, b) = (list.offsets[i] as usize, list.offsets[i + 1] as usize);
        let mut s = 0.0;
        for (&j, gij) in list.indices[a..b].iter().zip(&gradients.fluid[a..b]) {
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
        let (lo, hi) = (list.offsets[i] as usize, list.offsets[i + 1] as usize);
        let mut s = Vec3::zeros();
        for (&j, gij) in list.indices[lo..hi].iter().zip(&gradients.fluid[lo..hi]) {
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
/// `work.kappa_total`.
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
    work.kappa_total.iter_mut().for_each(|k| *k = 0.0);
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
    /// speed (`cfl · d / v_max`) and the caller's `max_dt`. The Tait fields of
    /// [`crate::WcsphParams`] (`speed_of_sound`, `gamma`, `pressure_form`) are not used.
    Dfsph(DfsphParams),
}
