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
//!
//! The fused pass can find the fluid pairs itself by scanning a [`NeighbourGrid`]
//! ([`DfsphGeometry::fluid_grid`]) instead of reading a fluid–fluid list: the pairs it stores
//! are the same, in the same order, but no list is written, gathered into one and read back.
//! Every pass works on chunks of [`PAIR_CHUNK`] particles (the parallel work items), whose
//! pairs are stored chunk by chunk.

use crate::boundary::BoundaryParticles;
use crate::error::{SphError, positive};
use crate::kernels::Kernels;
use crate::math::{Real, Vec3};
use crate::neighbours::{NeighbourGrid, NeighbourList};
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
    /// beyond the support radius: the kernels are zero there). Not read when
    /// [`Self::fluid_grid`] is given.
    pub fluid_neighbours: &'a NeighbourList,
    /// A grid over `positions` (any cell size): when given, the fused pass
    /// ([`density_factor_divergence`]) finds each particle's fluid neighbours strictly inside
    /// the support radius by scanning it, in the grid's scan order (the order of the list a
    /// query of this grid with the support radius returns), instead of reading
    /// `fluid_neighbours`, and its boundary neighbours by scanning the boundary's grid
    /// ([`BoundaryParticles::grid`]) instead of reading `boundary_neighbours`.
    pub fluid_grid: Option<&'a NeighbourGrid>,
    /// Boundary particles.
    pub boundary: &'a BoundaryParticles,
    /// Fluid–boundary neighbours. Not read when [`Self::fluid_grid`] is given.
    pub boundary_neighbours: &'a NeighbourList,
    /// The kernels (the cubic spline is used).
    pub kernels: &'a Kernels,
    /// Fluid particle volume `m / ρ₀` (m³).
    pub volume: Real,
    /// Use rayon (results are identical either way).
    pub parallel: bool,
}

/// Particles per chunk of [`PairGradients`] and per parallel work item of the DFSPH passes.
pub const PAIR_CHUNK: usize = 512;

/// The stored pairs of one chunk of [`PAIR_CHUNK`] particles (chunk `c` holds particles
/// `c · PAIR_CHUNK ..`): row `k` owns the slots `offsets[k]..offsets[k + 1]`, which hold, in
/// list (or grid scan) order, the neighbours `j ≠ i` strictly inside the support radius.
#[derive(Debug, Clone, Default)]
pub struct PairChunk {
    /// Slot range of each row (`offsets.len()` = rows + 1).
    pub offsets: Vec<u32>,
    /// The neighbour `j` of each slot.
    pub neighbour: Vec<u32>,
    /// `∇W_ij` (cubic spline) of each slot.
    pub fluid: Vec<Vec3>,
    /// The viscosity kernel `W_visc(|x_ij|)` of each slot.
    pub viscosity_kernel: Vec<Real>,
}

impl PairChunk {
    fn clear(&mut self) {
        self.offsets.clear();
        self.offsets.push(0);
        self.neighbour.clear();
        self.fluid.clear();
        self.viscosity_kernel.clear();
    }

    /// The slot range of row `k` of this chunk.
    #[inline]
    pub fn range(&self, k: usize) -> std::ops::Range<usize> {
        self.offsets[k] as usize..self.offsets[k + 1] as usize
    }
}

/// The kernel gradients of one step's geometry, stored by [`density_factor_divergence`] for the
/// Jacobi iterations and the viscosity: the in-support fluid pairs chunk by chunk
/// ([`PairChunk`]; a list built with a Verlet skin carries ~1.5× more entries than these, the
/// gathers read only the stored ones) and per-particle boundary sums. The buffers are reused
/// from step to step.
#[derive(Debug, Clone, Default)]
pub struct PairGradients {
    /// The chunks of the particles (`len.div_ceil(PAIR_CHUNK)` of them are in use).
    pub chunks: Vec<PairChunk>,
    /// Number of particles.
    pub len: usize,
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

    /// The chunks in use.
    #[inline]
    pub fn used_chunks(&self) -> &[PairChunk] {
        &self.chunks[..self.len.div_ceil(PAIR_CHUNK)]
    }

    /// The stored neighbours of particle `i` and their kernel gradients.
    pub fn row(&self, i: usize) -> (&[u32], &[Vec3]) {
        let c = &self.chunks[i / PAIR_CHUNK];
        let r = c.range(i % PAIR_CHUNK);
        (&c.neighbour[r.clone()], &c.fluid[r])
    }

    /// Number of stored pairs.
    pub fn pair_count(&self) -> usize {
        self.used_chunks().iter().map(|c| c.neighbour.len()).sum()
    }
}

/// Runs `f((chunk index, item))` over the per-chunk `items`, in parallel or serially (the same
/// work either way: each chunk writes only its own slots).
fn for_each_chunk<T: Send>(parallel: bool, items: Vec<T>, f: impl Fn((usize, T)) + Sync + Send) {
    if parallel {
        items.into_par_iter().enumerate().for_each(f);
    } else {
        items.into_iter().enumerate().for_each(f);
    }
}

/// The per-chunk output slots of [`density_factor_divergence`].
type FusedChunk<'a> = (
    (
        (
            (
                ((&'a mut [Real], &'a mut [Real]), &'a mut [Real]),
                &'a mut [u32],
            ),
            &'a mut [Vec3],
        ),
        &'a mut [Real],
    ),
    &'a mut PairChunk,
);

/// One particle's fluid sums in [`density_factor_divergence`].
struct FluidSums {
    i: usize,
    xi: Vec3,
    vi: Vec3,
    sum_w: Real,
    grad: Vec3,
    grad2: Real,
    s_div: Real,
    count: u32,
}

impl FluidSums {
    /// Adds fluid particle `j` at `xj` (skipped outside the support) and stores its pair.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // the pass's constants, passed to stay inlined
    fn visit(
        &mut self,
        pc: &mut PairChunk,
        w: &crate::kernels::CubicSpline,
        visc: &crate::kernels::ViscosityLaplacian,
        h2: Real,
        velocities: &[Vec3],
        j: u32,
        xj: &Vec3,
    ) {
        let xij = self.xi - xj;
        let r2 = xij.norm_squared();
        if r2 >= h2 {
            return;
        }
        self.count += 1;
        let r = r2.sqrt();
        let (wij, gw) = w.value_and_gradient(&xij, r);
        self.sum_w += wij;
        let ju = j as usize;
        if ju != self.i {
            pc.neighbour.push(j);
            pc.fluid.push(gw);
            pc.viscosity_kernel.push(visc.value(r));
            self.grad += gw;
            self.grad2 += gw.norm_squared();
            self.s_div += (self.vi - velocities[ju]).dot(&gw);
        }
    }
}

/// One particle's boundary sums in [`density_factor_divergence`].
struct BoundarySums {
    xi: Vec3,
    vi: Vec3,
    sum_wb: Real,
    grad_b: Vec3,
    s_div_b: Real,
    visc_b: Real,
    count: u32,
}

impl BoundarySums {
    /// Adds the boundary particle of volume `vb` at `xb` (skipped outside the support).
    #[inline(always)]
    fn visit(
        &mut self,
        w: &crate::kernels::CubicSpline,
        visc: &crate::kernels::ViscosityLaplacian,
        h2: Real,
        vb: Real,
        xb: &Vec3,
    ) {
        let xib = self.xi - xb;
        let r2 = xib.norm_squared();
        if r2 >= h2 {
            return;
        }
        self.count += 1;
        let r = r2.sqrt();
        let (wib, gw) = w.value_and_gradient(&xib, r);
        self.sum_wb += vb * wib;
        self.visc_b += vb * visc.value(r);
        let gw = gw * vb;
        self.grad_b += gw;
        self.s_div_b += self.vi.dot(&gw);
    }
}

/// One fused pass over every particle's neighbours: density `ρ_i` (kg/m³), the DFSPH factor
/// `α_i` (m², 0 for a particle without neighbours), the relative density change rate of
/// `velocities` (1/s), the neighbour count within the support radius, and the step's kernel
/// gradients and viscosity kernel values into `gradients`. The fluid neighbours come from
/// [`DfsphGeometry::fluid_grid`] when given, else from the fluid–fluid list.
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
    let h = w.support_radius();
    let h2 = h * h;
    let n = x.len();
    let n_chunks = n.div_ceil(PAIR_CHUNK);
    if gradients.chunks.len() < n_chunks {
        gradients.chunks.resize_with(n_chunks, PairChunk::default);
    }
    gradients.len = n;
    gradients.boundary_sum.resize(n, Vec3::zeros());
    gradients.boundary_viscosity_sum.resize(n, 0.0);
    let items: Vec<FusedChunk<'_>> = densities
        .chunks_mut(PAIR_CHUNK)
        .zip(factors.chunks_mut(PAIR_CHUNK))
        .zip(divergence.chunks_mut(PAIR_CHUNK))
        .zip(neighbour_counts.chunks_mut(PAIR_CHUNK))
        .zip(gradients.boundary_sum.chunks_mut(PAIR_CHUNK))
        .zip(gradients.boundary_viscosity_sum.chunks_mut(PAIR_CHUNK))
        .zip(gradients.chunks.iter_mut())
        .collect();
    let (list, grid) = (g.fluid_neighbours, g.fluid_grid);
    let pass =
        |(c, ((((((rho_c, fac_c), div_c), cnt_c), bs_c), bvs_c), pc)): (usize, FusedChunk<'_>)| {
            pc.clear();
            for k in 0..rho_c.len() {
                let i = c * PAIR_CHUNK + k;
                let mut acc = FluidSums {
                    i,
                    xi: x[i],
                    vi: velocities[i],
                    sum_w: 0.0,
                    grad: Vec3::zeros(),
                    grad2: 0.0,
                    s_div: 0.0,
                    count: 0,
                };
                let xi = acc.xi;
                let vi = acc.vi;
                // One inlined visit per neighbour source (a call per pair would keep the sums
                // in memory).
                match grid {
                    Some(grid) => grid.for_each_neighbour(&xi, h, |j, xj| {
                        acc.visit(pc, w, visc, h2, velocities, j, xj)
                    }),
                    None => {
                        for &j in list.neighbours(i) {
                            acc.visit(pc, w, visc, h2, velocities, j, &x[j as usize]);
                        }
                    }
                }
                let FluidSums {
                    sum_w,
                    grad,
                    grad2,
                    s_div,
                    mut count,
                    ..
                } = acc;
                pc.offsets.push(pc.neighbour.len() as u32);
                let mut wall = BoundarySums {
                    xi,
                    vi,
                    sum_wb: 0.0,
                    grad_b: Vec3::zeros(),
                    s_div_b: 0.0,
                    visc_b: 0.0,
                    count: 0,
                };
                match grid {
                    Some(_) => g.boundary.grid().for_each_neighbour(&xi, h, |b, xb| {
                        wall.visit(w, visc, h2, g.boundary.volumes[b as usize], xb)
                    }),
                    None => {
                        for &b in g.boundary_neighbours.neighbours(i) {
                            let b = b as usize;
                            wall.visit(
                                w,
                                visc,
                                h2,
                                g.boundary.volumes[b],
                                &g.boundary.positions[b],
                            );
                        }
                    }
                }
                let BoundarySums {
                    sum_wb,
                    grad_b,
                    s_div_b,
                    visc_b,
                    count: walls,
                    ..
                } = wall;
                count += walls;
                rho_c[k] = mass * sum_w + rest_density * sum_wb;
                let v = g.volume;
                let denom = (grad * v + grad_b).norm_squared() + v * v * grad2;
                fac_c[k] = if denom > 1e-6 { 1.0 / denom } else { 0.0 };
                div_c[k] = v * s_div + s_div_b;
                cnt_c[k] = count;
                bs_c[k] = grad_b;
                bvs_c[k] = visc_b;
            }
        };
    for_each_chunk(g.parallel, items, pass);
}

/// Relative density change rates `(Dρ_i/Dt)/ρ₀` (1/s) of `velocities` for every particle:
/// `Σ_j V (v_i − v_j)·∇W_ij + v_i·Σ_b V_b ∇W_ib` (static boundary).
pub fn divergences(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    velocities: &[Vec3],
    out: &mut [Real],
) {
    let items: Vec<_> = out
        .chunks_mut(PAIR_CHUNK)
        .zip(gradients.used_chunks())
        .collect();
    let f = |(c, (out_c, pc)): (usize, (&mut [Real], &PairChunk))| {
        for (k, d) in out_c.iter_mut().enumerate() {
            let i = c * PAIR_CHUNK + k;
            let vi = velocities[i];
            let row = pc.range(k);
            let mut s = 0.0;
            for (&j, gij) in pc.neighbour[row.clone()].iter().zip(&pc.fluid[row]) {
                s += (vi - velocities[j as usize]).dot(gij);
            }
            *d = g.volume * s + vi.dot(&gradients.boundary_sum[i]);
        }
    };
    for_each_chunk(g.parallel, items, f);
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
    let items: Vec<_> = out
        .chunks_mut(PAIR_CHUNK)
        .zip(gradients.used_chunks())
        .collect();
    let f = |(c, (out_c, pc)): (usize, (&mut [Vec3], &PairChunk))| {
        for (k, a) in out_c.iter_mut().enumerate() {
            *a = pressure_acceleration(g, gradients, pc, kappa, c, k);
        }
    };
    for_each_chunk(g.parallel, items, f);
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
    let items: Vec<_> = out
        .chunks_mut(PAIR_CHUNK)
        .zip(gradients.used_chunks())
        .collect();
    let f = |(c, (out_c, pc)): (usize, (&mut [Vec3], &PairChunk))| {
        for (k, a) in out_c.iter_mut().enumerate() {
            let i = c * PAIR_CHUNK + k;
            let vi = velocities[i];
            let row = pc.range(k);
            let mut f_v = Vec3::zeros();
            for (&j, &wv) in pc.neighbour[row.clone()]
                .iter()
                .zip(&pc.viscosity_kernel[row])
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
        }
    };
    for_each_chunk(g.parallel, items, f);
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
    /// The solves' per-particle source term `b_i` (summed into the mean error).
    pub source: Vec<Real>,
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
        self.source.resize(n, 0.0);
    }
}

/// The pressure acceleration of particle `k` of chunk `c` ([`pressure_accelerations`]): the
/// one home of the formula, which the kick and the acceleration pass share.
#[inline]
fn pressure_acceleration(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    pc: &PairChunk,
    kappa: &[Real],
    c: usize,
    k: usize,
) -> Vec3 {
    let i = c * PAIR_CHUNK + k;
    let ki = kappa[i];
    let row = pc.range(k);
    let mut s = Vec3::zeros();
    for (&j, gij) in pc.neighbour[row.clone()].iter().zip(&pc.fluid[row]) {
        s += gij * (ki + kappa[j as usize]);
    }
    -(s * g.volume + gradients.boundary_sum[i] * ki)
}

/// `velocities += dt · a` with `a` the pressure acceleration of `kappa`
/// ([`pressure_accelerations`]) in one pass: the same values as the two steps.
fn kick_pressure(
    g: &DfsphGeometry<'_>,
    gradients: &PairGradients,
    kappa: &[Real],
    dt: Real,
    velocities: &mut [Vec3],
) {
    let items: Vec<_> = velocities
        .chunks_mut(PAIR_CHUNK)
        .zip(gradients.used_chunks())
        .collect();
    let f = |(c, (v_c, pc)): (usize, (&mut [Vec3], &PairChunk))| {
        for (k, v) in v_c.iter_mut().enumerate() {
            *v += pressure_acceleration(g, gradients, pc, kappa, c, k) * dt;
        }
    };
    for_each_chunk(g.parallel, items, f);
}

/// The slots of one chunk that a solve's stiffness rule writes: the source term `b_i`, `κ_i`
/// and the accumulated `κ_i` (unused by the divergence-free solve).
type StiffnessChunk<'a> = ((&'a mut [Real], &'a mut [Real]), &'a mut [Real]);

/// [`divergences`] into `work.divergence`, then, in the same chunk task, `rule(i, d_i, b_i,
/// κ_i, κ_total_i)` for every particle of the chunk.
fn divergences_then(
    g: &DfsphGeometry<'_>,
    velocities: &[Vec3],
    work: &mut DfsphWork,
    rule: impl Fn(usize, Real, &mut Real, &mut Real, &mut Real) + Sync + Send,
) {
    let gradients = &work.gradients;
    let items: Vec<_> = work
        .divergence
        .chunks_mut(PAIR_CHUNK)
        .zip(gradients.used_chunks())
        .zip(
            work.source
                .chunks_mut(PAIR_CHUNK)
                .zip(work.kappa.chunks_mut(PAIR_CHUNK))
                .zip(work.kappa_total.chunks_mut(PAIR_CHUNK)),
        )
        .collect();
    let f = |(c, ((out_c, pc), ((b_c, k_c), kt_c))): (
        usize,
        ((&mut [Real], &PairChunk), StiffnessChunk<'_>),
    )| {
        for (k, d) in out_c.iter_mut().enumerate() {
            let i = c * PAIR_CHUNK + k;
            let vi = velocities[i];
            let row = pc.range(k);
            let mut s = 0.0;
            for (&j, gij) in pc.neighbour[row.clone()].iter().zip(&pc.fluid[row]) {
                s += (vi - velocities[j as usize]).dot(gij);
            }
            *d = g.volume * s + vi.dot(&gradients.boundary_sum[i]);
            rule(i, *d, &mut b_c[k], &mut k_c[k], &mut kt_c[k]);
        }
    };
    for_each_chunk(g.parallel, items, f);
}

/// `Σ b_i` in f64, in particle order (the solves' mean error; the same sum for any thread
/// count).
fn ordered_sum(b: &[Real]) -> f64 {
    b.iter().fold(0.0f64, |s, &b| s + b as f64)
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
    // Compression rates only, and none at the free surface.
    let (factors, counts) = (
        std::mem::take(&mut work.factors),
        std::mem::take(&mut work.counts),
    );
    let rule = |i: usize, d: Real, b: &mut Real, k: &mut Real, _: &mut Real| {
        *b = if counts[i] < min_n { 0.0 } else { d.max(0.0) };
        *k = *b * factors[i] / dt;
    };
    for (i, ((b, k), &d)) in work
        .source
        .iter_mut()
        .zip(work.kappa.iter_mut())
        .zip(&work.divergence)
        .enumerate()
    {
        rule(i, d, b, k, &mut 0.0);
    }
    loop {
        report.error = (ordered_sum(&work.source) / n as f64) as Real * dt;
        if (report.error as f64) <= (eta * dt) as f64 || report.iterations >= params.max_iterations
        {
            break;
        }
        kick_pressure(g, &work.gradients, &work.kappa, dt, velocities);
        divergences_then(g, velocities, work, rule);
        report.iterations += 1;
    }
    (work.factors, work.counts) = (factors, counts);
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
        kick_pressure(g, &work.gradients, &work.kappa, dt, velocities);
    }
    let factors = std::mem::take(&mut work.factors);
    let rule = |i: usize, d: Real, b: &mut Real, k: &mut Real, kt: &mut Real| {
        *b = ((densities[i] * inv_rho0 - 1.0) * share + dt * d).max(0.0);
        *k = *b * factors[i] * inv_dt2;
        *kt += *k;
    };
    divergences_then(g, velocities, work, rule);
    let mut report = SolveReport::default();
    loop {
        report.error = (ordered_sum(&work.source) / n as f64) as Real;
        let converged =
            report.error <= params.max_density_error && report.iterations >= params.min_iterations;
        if converged || report.iterations >= params.max_iterations {
            // The last κ was not applied.
            for (kt, k) in work.kappa_total.iter_mut().zip(&work.kappa) {
                *kt -= k;
            }
            break;
        }
        kick_pressure(g, &work.gradients, &work.kappa, dt, velocities);
        divergences_then(g, velocities, work, rule);
        report.iterations += 1;
    }
    work.factors = factors;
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
