//! Weakly compressible SPH (Becker & Teschner 2007) with the force terms of the paper.
//!
//! Per step: neighbour search → density (cubic spline, fluid + boundary) → Tait pressure →
//! accelerations (pressure: by default the symmetric form of Becker & Teschner with the cubic
//! spline gradient, [`PressureForm::Symmetric`]; the paper's eq. 8 with the spiky gradient is
//! [`PressureForm::Mueller2003`]; viscosity eq. 9, boundary pressure and friction, gravity, and
//! the caller's external acceleration: the guiding forces of eq. 10) →
//! CFL-limited time step → symplectic Euler → boundary clamps → (periodically) reorder the
//! particle arrays by grid cell.
//!
//! **Force convention.** Eqs. 8–9 are force densities in Müller et al.'s notation; the solver
//! divides them by `ρ_i` to get accelerations. External input is an *acceleration* per
//! particle (m/s²), so it does not depend on the particle mass.

use crate::boundary::{BoundaryParticles, Domain, Obstacle, akinci_volumes};
use crate::dfsph::{self, DfsphGeometry, DfsphWork, PressureSolver};
use crate::error::{SphError, non_negative, positive};
use crate::kernels::{Kernels, cubic_lattice_sum};
use crate::math::{GRAVITY, Real, Vec3};
use crate::neighbours::{NeighbourGrid, NeighbourList};
use crate::particles::FluidParticles;
use rayon::prelude::*;

/// Range of the viscosity factor α of [`WcsphParams::try_set_viscosity_factor`]
/// (`μ = ρ₀ α c d / 10`). Below 0 the viscosity would feed energy into the flow instead of
/// damping it; 0 is inviscid. The upper end is a guard against typos, not a measured
/// stability limit: 10 is 100 times sph-core's 0.1 and 50 times the guided runs' 0.2, and the
/// factors measured (ARCHITECTURE.md, 0.01 to 0.4) are far below it.
pub const VISCOSITY_FACTOR_RANGE: std::ops::RangeInclusive<Real> = 0.0..=10.0;

/// Parameters of the WCSPH solver. `Default` is a 5 cm water simulation for tanks up to 1 m
/// deep; [`WcsphParams::for_spacing`] derives consistent values for another resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct WcsphParams {
    /// Particle spacing `d` (m). Default 0.05.
    pub spacing: Real,
    /// Kernel support radius `h` (m), the paper's smooth radius. Default `2 · spacing`.
    pub support_radius: Real,
    /// Rest density `ρ₀` (kg/m³). Default 1000 (water).
    pub rest_density: Real,
    /// Numerical speed of sound `c` (m/s) of the Tait equation; sets the stiffness
    /// `B = ρ₀ c² / γ`. Density fluctuates by about `(v_max / c)²` and hydrostatic compression
    /// is about `g H / c²`. Default `10 · sqrt(2 g · 1 m)` ≈ 44.3.
    pub speed_of_sound: Real,
    /// Pressure-force discretisation. Default [`PressureForm::Symmetric`].
    pub pressure_form: PressureForm,
    /// Tait exponent `γ`. Default 7.
    pub gamma: Real,
    /// Dynamic viscosity `μ` of eq. 9 (Pa·s). This is the SPH model's (artificial) viscosity,
    /// far above water's, chosen for stability: default `ρ₀ · 0.1 · c · d / 10`.
    pub viscosity: Real,
    /// Dynamic viscosity between fluid and boundary particles (Pa·s): wall friction.
    /// Default equal to `viscosity`.
    pub boundary_viscosity: Real,
    /// Gravity (m/s²). Default `(0, 0, −9.81)`.
    #[cfg_attr(
        feature = "serde",
        serde(serialize_with = "crate::math::serialize_vec3")
    )]
    pub gravity: Vec3,
    /// CFL number: `Δt ≤ cfl · d / (c + v_max)`. Default 0.4.
    pub cfl: Real,
    /// Use rayon. Results are bitwise identical either way.
    pub parallel: bool,
    /// Reorder the particle arrays by grid cell every this many steps (0 = never). Default 10.
    pub reorder_interval: u32,
    /// Velocity damping rate (1/s), applied implicitly as `v ← v / (1 + k·Δt)`. Zero for
    /// physics; [`Simulation::settle`] raises it to bring a freshly filled volume to rest fast
    /// (viscosity alone damps the tank's slow acoustic "breathing" mode over seconds).
    pub velocity_damping: Real,
    /// The pressure solver. Default [`PressureSolver::Wcsph`] (the paper's).
    pub pressure_solver: PressureSolver,
    /// Verlet skin (m): neighbour lists are built with radius `support_radius + skin` and kept
    /// across steps until some particle has moved more than `skin / 2` since the build (or
    /// particles were added or removed). 0 rebuilds them every step. Default 0.
    pub neighbour_skin: Real,
    /// A step that leaves a particle faster than this (m/s) ends with [`SphError::Unstable`]:
    /// the fluid has blown up. Default the speed of sound (ten times the free fall from the
    /// maximum depth); a caller whose fluid is driven faster (a guided run) raises it.
    pub unstable_speed: Real,
}

impl Default for WcsphParams {
    fn default() -> Self {
        Self::for_spacing(0.05, 1.0)
    }
}

impl WcsphParams {
    /// Consistent parameters for particle spacing `spacing` and fluid up to `max_depth` deep
    /// (the depth sets the speed of sound so that hydrostatic compression stays ≈ 0.5 %).
    pub fn for_spacing(spacing: Real, max_depth: Real) -> Self {
        let rest_density = 1000.0;
        let speed_of_sound = 10.0 * (2.0 * GRAVITY * max_depth.max(spacing)).sqrt();
        let mut params = Self {
            spacing,
            support_radius: 2.0 * spacing,
            rest_density,
            speed_of_sound,
            gamma: 7.0,
            pressure_form: PressureForm::Symmetric,
            viscosity: 0.0,
            boundary_viscosity: 0.0,
            gravity: Vec3::new(0.0, 0.0, -GRAVITY),
            cfl: 0.4,
            parallel: true,
            reorder_interval: 10,
            velocity_damping: 0.0,
            pressure_solver: PressureSolver::Wcsph,
            neighbour_skin: 0.0,
            unstable_speed: speed_of_sound,
        };
        params.set_viscosity_factor(0.1);
        params
    }

    /// Check every field; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), SphError> {
        positive("spacing", self.spacing)?;
        positive("support_radius", self.support_radius)?;
        if self.support_radius < self.spacing {
            return Err(SphError::InvalidParameter {
                name: "support_radius",
                value: self.support_radius,
                reason: "must be at least the particle spacing (usually 2 × spacing)",
            });
        }
        positive("rest_density", self.rest_density)?;
        positive("speed_of_sound", self.speed_of_sound)?;
        positive("gamma", self.gamma)?;
        non_negative("viscosity", self.viscosity)?;
        non_negative("boundary_viscosity", self.boundary_viscosity)?;
        positive("cfl", self.cfl)?;
        non_negative("velocity_damping", self.velocity_damping)?;
        non_negative("neighbour_skin", self.neighbour_skin)?;
        positive("unstable_speed", self.unstable_speed)?;
        if let PressureSolver::Dfsph(d) = &self.pressure_solver {
            d.validate()?;
        }
        if !self.gravity.iter().all(|g| g.is_finite()) {
            return Err(SphError::InvalidParameter {
                name: "gravity",
                value: self.gravity.norm(),
                reason: "must be finite",
            });
        }
        Ok(())
    }

    /// Set the artificial viscosity of eq. 9, `μ = ρ₀ α c d / 10`, and the wall friction to
    /// the same value, from the factor `alpha` ([`WcsphParams::for_spacing`] uses 0.1).
    /// Unchecked, for factors the caller chose; a factor from the user goes through
    /// [`WcsphParams::try_set_viscosity_factor`].
    pub fn set_viscosity_factor(&mut self, alpha: Real) {
        self.viscosity = self.rest_density * alpha * self.speed_of_sound * self.spacing / 10.0;
        self.boundary_viscosity = self.viscosity;
    }

    /// [`WcsphParams::set_viscosity_factor`], refusing a factor outside
    /// [`VISCOSITY_FACTOR_RANGE`] (or not finite); the parameters are unchanged then.
    ///
    /// # Errors
    /// [`SphError::InvalidParameter`] named `viscosity_factor`.
    pub fn try_set_viscosity_factor(&mut self, alpha: Real) -> Result<(), SphError> {
        if !(alpha.is_finite() && VISCOSITY_FACTOR_RANGE.contains(&alpha)) {
            return Err(SphError::InvalidParameter {
                name: "viscosity_factor",
                value: alpha,
                reason: "the viscosity factor α of μ = ρ₀ α c d / 10 must be in 0..=10",
            });
        }
        self.set_viscosity_factor(alpha);
        Ok(())
    }

    /// Tait stiffness `B = ρ₀ c² / γ` (Pa).
    pub fn stiffness(&self) -> Real {
        self.rest_density * self.speed_of_sound * self.speed_of_sound / self.gamma
    }

    /// Particle mass (kg): chosen so that a particle inside a simple cubic lattice of this
    /// spacing has exactly the rest density.
    pub fn particle_mass(&self) -> Real {
        let k = crate::kernels::CubicSpline::new(self.support_radius);
        self.rest_density / cubic_lattice_sum(&k, self.spacing)
    }

    /// Tait equation of state, clamped at zero: a free surface has no tension to pull with.
    #[inline]
    pub fn pressure(&self, density: Real) -> Real {
        let ratio = density / self.rest_density;
        (self.stiffness() * (ratio.powf(self.gamma) - 1.0)).max(0.0)
    }
}

/// How the pressure force is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
#[non_exhaustive]
pub enum PressureForm {
    /// Becker & Teschner's symmetric form `a_i = −Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij` with the
    /// gradient of the density kernel (cubic spline): the variationally consistent choice,
    /// which conserves energy as well as momentum. The default: a settled tank under it is
    /// about 8× calmer than under [`PressureForm::Mueller2003`] (see ARCHITECTURE.md).
    #[default]
    Symmetric,
    /// The paper's eq. 8 as written (Müller et al. 2003):
    /// `a_i = −(1/ρ_i) Σ_j m (p_i + p_j)/(2ρ_j) ∇W_spiky`. Conserves momentum, not energy.
    Mueller2003,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Time step taken (s).
    pub dt: Real,
    /// Largest particle speed after the step (m/s).
    pub max_speed: Real,
    /// Particles the safety clamps had to push out of the floor, a wall or an obstacle.
    /// Boundary particles should keep this at zero; a non-zero count means the boundary
    /// pressure was not enough.
    pub clamped: usize,
    /// The particle arrays were reordered by grid cell at the end of this step: new slot `k`
    /// holds the particle that was at [`Simulation::last_reorder`]`()[k]`. Callers that keep
    /// per-particle arrays (external accelerations) permute them the same way.
    pub reordered: bool,
    /// The neighbour lists were rebuilt for this step (always, without a Verlet skin).
    pub neighbours_rebuilt: bool,
    /// DFSPH only: the constant-density solve's iterations and final mean predicted
    /// compression (relative); 0 under WCSPH.
    pub density_solve: dfsph::SolveReport,
    /// DFSPH only: the divergence-free solve's iterations and final mean compression rate
    /// per step (relative); 0 under WCSPH.
    pub divergence_solve: dfsph::SolveReport,
}

/// A WCSPH simulation: fluid particles, static boundaries, and the step's work buffers.
#[derive(Debug, Clone)]
pub struct Simulation {
    params: WcsphParams,
    kernels: Kernels,
    mass: Real,
    /// The fluid. Particles may be added and removed between steps (see [`FluidParticles`]).
    pub fluid: FluidParticles,
    domain: Domain,
    obstacles: Vec<Obstacle>,
    boundary: BoundaryParticles,
    grid: NeighbourGrid,
    fluid_neighbours: NeighbourList,
    /// The last step built neither `fluid_neighbours` nor `boundary_neighbours` (DFSPH
    /// without a skin: its fused pass scans `grid` and the boundary's grid);
    /// [`Self::neighbour_lists`] then queries the grids once on demand, into
    /// `lists_on_demand`.
    fluid_list_from_grid: bool,
    lists_on_demand: std::sync::OnceLock<(NeighbourList, NeighbourList)>,
    boundary_neighbours: NeighbourList,
    accelerations: Vec<Vec3>,
    time: f64,
    steps: u64,
    /// Verlet state: fluid ids and reference positions of the lists' rows (empty = invalid),
    /// and the fluid's next id then (ids from it on are particles added since).
    list_ids: Vec<u32>,
    list_positions: Vec<Vec3>,
    list_next_id: u32,
    /// The list index of each point of `grid` (`u32::MAX`: removed since the build), and the
    /// list indices of the particles added since the build (not in `grid`).
    grid_slot: Vec<u32>,
    list_extra: Vec<u32>,
    /// The lists' buffers of the step before, reused by the next repair.
    spare_lists: (NeighbourList, NeighbourList),
    /// Steps since the arrays were last reordered.
    since_reorder: u32,
    /// The step length of the last step (s), 0 before the first.
    last_dt: Real,
    dfsph: DfsphWork,
}

impl Simulation {
    /// A simulation in `domain` around `obstacles`, with no fluid yet.
    pub fn new(
        params: WcsphParams,
        domain: Domain,
        obstacles: Vec<Obstacle>,
    ) -> Result<Self, SphError> {
        params.validate()?;
        domain.validate()?;
        // Enough lattice layers behind each wall to fill the kernel support of a particle that
        // touches the wall.
        let layers = (params.support_radius / params.spacing).ceil() as usize + 1;
        let mut positions = domain.sample(params.spacing, layers);
        let mut volumes = vec![params.particle_mass() / params.rest_density; positions.len()];
        for o in &obstacles {
            let samples = o.sample_surface(params.spacing);
            volumes.extend(akinci_volumes(&samples, params.support_radius)?);
            positions.extend(samples);
        }
        let boundary = BoundaryParticles::new(positions, volumes, params.support_radius)?;
        Ok(Self {
            kernels: Kernels::new(params.support_radius),
            mass: params.particle_mass(),
            params,
            fluid: FluidParticles::new(),
            domain,
            obstacles,
            boundary,
            grid: NeighbourGrid::default(),
            fluid_neighbours: NeighbourList::default(),
            fluid_list_from_grid: false,
            lists_on_demand: std::sync::OnceLock::new(),
            boundary_neighbours: NeighbourList::default(),
            accelerations: Vec::new(),
            time: 0.0,
            steps: 0,
            list_ids: Vec::new(),
            list_positions: Vec::new(),
            list_next_id: 0,
            grid_slot: Vec::new(),
            list_extra: Vec::new(),
            spare_lists: Default::default(),
            since_reorder: 0,
            last_dt: 0.0,
            dfsph: DfsphWork::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &WcsphParams {
        &self.params
    }

    /// Change the velocity damping rate (1/s) between steps (0 for physics).
    pub fn set_velocity_damping(&mut self, damping: Real) -> Result<(), SphError> {
        non_negative("velocity_damping", damping)?;
        self.params.velocity_damping = damping;
        Ok(())
    }

    /// The permutation of the last reordering (see [`StepInfo::reordered`]).
    pub fn last_reorder(&self) -> &[u32] {
        self.grid.sorted_order()
    }

    /// The kernels (support radius = `params().support_radius`).
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// The mass of every fluid particle (kg).
    pub fn particle_mass(&self) -> Real {
        self.mass
    }

    /// The container.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The boundary particles (floor, walls, obstacle surfaces).
    pub fn boundary(&self) -> &BoundaryParticles {
        &self.boundary
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Add a fluid particle at rest density; returns its id.
    pub fn add_particle(&mut self, position: Vec3, velocity: Vec3) -> Result<u32, SphError> {
        self.fluid
            .push(position, velocity, self.params.rest_density)
    }

    /// The fluid–fluid and fluid–boundary neighbour lists of the last step, as they were at
    /// its start (before its positions update and any reordering). With a Verlet skin they
    /// hold every pair closer than the support radius and some beyond it.
    pub fn neighbour_lists(&self) -> (&NeighbourList, &NeighbourList) {
        if !self.fluid_list_from_grid {
            return (&self.fluid_neighbours, &self.boundary_neighbours);
        }
        let (fluid, boundary) = self.lists_on_demand.get_or_init(|| {
            let (r, parallel) = (self.params.support_radius, self.params.parallel);
            // The positions at the step's start, as the grid holds them.
            let points = self.grid.own_points();
            let fluid = self.grid.query(&points, r, parallel);
            let boundary = self.boundary.grid().query(&points, r, parallel);
            (fluid, boundary)
        });
        (fluid, boundary)
    }

    /// The accelerations of the last step (same order as the fluid arrays were then).
    pub fn accelerations(&self) -> &[Vec3] {
        &self.accelerations
    }

    /// Kinetic energy `Σ ½ m v²` (J).
    pub fn kinetic_energy(&self) -> f64 {
        let m = self.mass as f64;
        self.fluid
            .velocities
            .iter()
            .map(|v| 0.5 * m * v.norm_squared() as f64)
            .sum()
    }

    /// Gravitational potential energy `Σ −m g·x` (J), zero at the origin.
    pub fn potential_energy(&self) -> f64 {
        let m = self.mass as f64;
        let g = self.params.gravity;
        self.fluid
            .positions
            .iter()
            .map(|p| -m * g.dot(p) as f64)
            .sum()
    }

    /// Advance by one CFL-limited step of at most `max_dt` seconds.
    ///
    /// A step that leaves a particle faster than [`WcsphParams::unstable_speed`] returns
    /// [`SphError::Unstable`] (the state is then that step's end, and not physical).
    ///
    /// `external`, when given, is an extra acceleration (m/s²) per fluid particle, in the
    /// current order of `self.fluid` (the guiding forces of eq. 10). Particle indices may change
    /// at the end of a step (cell reordering); ids do not.
    pub fn step(&mut self, max_dt: Real, external: Option<&[Vec3]>) -> Result<StepInfo, SphError> {
        positive("max_dt", max_dt)?;
        self.fluid.validate()?;
        let n = self.fluid.len();
        if let Some(ext) = external {
            if ext.len() != n {
                return Err(SphError::LengthMismatch {
                    what: "external accelerations",
                    actual: ext.len(),
                    expected: n,
                });
            }
            if let Some(index) = ext.iter().position(|a| !a.iter().all(|c| c.is_finite())) {
                return Err(SphError::NonFinite {
                    index,
                    what: "external acceleration",
                });
            }
        }
        if n == 0 {
            self.time += max_dt as f64;
            self.steps += 1;
            return Ok(StepInfo {
                dt: max_dt,
                ..StepInfo::default()
            });
        }
        let p = self.params;
        let neighbours_rebuilt = self.update_neighbours()?;
        self.accelerations.resize(n, Vec3::zeros());
        let (dt, density_solve, divergence_solve) = match p.pressure_solver {
            PressureSolver::Wcsph => (
                self.wcsph_kick(max_dt, external),
                Default::default(),
                Default::default(),
            ),
            PressureSolver::Dfsph(d) => self.dfsph_kick(&d, max_dt, external),
        };

        // Positions from the new velocities, and the safety clamps.
        let domain = self.domain;
        let obstacles = &self.obstacles;
        let advect = |(x, v): (&mut Vec3, &mut Vec3)| -> usize {
            *x += *v * dt;
            let mut hit = domain.clamp(x, v);
            for o in obstacles {
                hit |= o.clamp(x, v);
            }
            usize::from(hit)
        };
        let fluid = &mut self.fluid;
        let clamped: usize = if p.parallel {
            fluid
                .positions
                .par_iter_mut()
                .zip(fluid.velocities.par_iter_mut())
                .map(advect)
                .sum()
        } else {
            fluid
                .positions
                .iter_mut()
                .zip(fluid.velocities.iter_mut())
                .map(advect)
                .sum()
        };
        let max_speed = fluid
            .velocities
            .iter()
            .fold(0.0f32, |m, v| m.max(v.norm_squared()))
            .sqrt();

        self.steps += 1;
        self.time += dt as f64;
        self.last_dt = dt;
        // A blow-up for either solver: without this stop the CFL step shrinks with the speed
        // and a blown-up run takes millions of steps (a ball covering most of the box reached
        // 5·10³ m/s within six steps, then steps of 10⁻⁷ s).
        if max_speed > p.unstable_speed {
            return Err(SphError::Unstable {
                time: self.time,
                speed: max_speed,
                limit: p.unstable_speed,
            });
        }
        self.since_reorder += 1;
        // Reorder only right after a grid build: the grid's order refers to the fluid arrays
        // as they were then.
        let reordered = p.reorder_interval > 0
            && neighbours_rebuilt
            && self.since_reorder >= p.reorder_interval;
        if reordered {
            // The grid was built from the positions at the start of the step: still a good
            // locality order for the next one.
            self.since_reorder = 0;
            let order = self.grid.sorted_order().to_vec();
            self.fluid.permute(&order);
            self.accelerations = order
                .iter()
                .map(|&i| self.accelerations[i as usize])
                .collect();
            if p.neighbour_skin > 0.0 {
                let inverse = inverse_permutation(&order);
                self.fluid_neighbours = self.fluid_neighbours.permuted(&order, Some(&inverse));
                self.boundary_neighbours = self.boundary_neighbours.permuted(&order, None);
                self.list_positions = order
                    .iter()
                    .map(|&i| self.list_positions[i as usize])
                    .collect();
                self.list_ids.clone_from(&self.fluid.ids);
                // Right after a build the grid's points are the list's rows in build order.
                self.grid_slot = inverse;
            }
        }
        Ok(StepInfo {
            dt,
            max_speed,
            clamped,
            reordered,
            neighbours_rebuilt,
            density_solve,
            divergence_solve,
        })
    }

    /// Bring the neighbour lists up to date; returns whether they were rebuilt.
    fn update_neighbours(&mut self) -> Result<bool, SphError> {
        let p = self.params;
        let skin = p.neighbour_skin;
        let r = p.support_radius + skin;
        if skin > 0.0 && !self.list_ids.is_empty() && self.repair_lists(r) {
            return Ok(false);
        }
        // Cells of half the search radius: a query scans 5×5×5 cells (≈ 125 candidates at
        // spacing h/2) instead of 3×3×3 larger ones (≈ 216); measured 7 % faster per step.
        self.grid
            .rebuild(&self.fluid.positions, 0.5 * r, p.parallel)?;
        // DFSPH without a skin needs no lists: its fused pass scans the two grids.
        self.fluid_list_from_grid =
            skin == 0.0 && matches!(p.pressure_solver, PressureSolver::Dfsph(_));
        self.lists_on_demand = std::sync::OnceLock::new();
        if self.fluid_list_from_grid {
            return Ok(true);
        }
        self.grid.query_into(
            &self.fluid.positions,
            r,
            p.parallel,
            &mut self.fluid_neighbours,
        );
        self.boundary.grid().query_into(
            &self.fluid.positions,
            r,
            p.parallel,
            &mut self.boundary_neighbours,
        );
        if skin > 0.0 {
            self.list_ids.clone_from(&self.fluid.ids);
            self.list_positions.clone_from(&self.fluid.positions);
            self.list_next_id = self.fluid.next_id();
            self.grid_slot = (0..self.fluid.len() as u32).collect();
            self.list_extra.clear();
        }
        Ok(true)
    }

    /// Keep the Verlet lists (radius `r`) valid for this step without a grid build: true when
    /// no particle moved more than half the skin from its row's reference position. Particles
    /// removed since (extinction) drop out of the rows; particles added since (emission) get
    /// rows of their own from the build's grid, and join their neighbours' rows. A list pair
    /// is any two reference positions closer than `r`, so the lists keep every pair closer than
    /// the support radius while each particle stays within half the skin of its reference.
    fn repair_lists(&mut self, r: Real) -> bool {
        const NONE: u32 = u32::MAX;
        let skin = self.params.neighbour_skin;
        let limit = 0.25 * skin * skin;
        let (n, old_n) = (self.fluid.len(), self.list_ids.len());
        if self.list_ids == self.fluid.ids
            && self
                .fluid
                .positions
                .iter()
                .zip(&self.list_positions)
                .all(|(x, x0)| (x - x0).norm_squared() <= limit)
        {
            return true;
        }
        // Match the particles to the rows: removal keeps the survivors' order, additions get
        // ids from `list_next_id` on. Anything else unmatched is treated as added, and so is a
        // particle that moved more than half the skin (it leaves its old row and the rows it
        // was in, and is queried afresh at its new reference position).
        let mut new_of_old = vec![NONE; old_n];
        let mut old_of_new = vec![NONE; n];
        let mut fresh = Vec::new();
        let mut o = 0;
        for (i, &id) in self.fluid.ids.iter().enumerate() {
            let found = if id >= self.list_next_id {
                None
            } else {
                self.list_ids[o..]
                    .iter()
                    .position(|&old| old == id)
                    .map(|k| o + k)
            };
            match found {
                Some(k) => {
                    if (self.fluid.positions[i] - self.list_positions[k]).norm_squared() > limit {
                        fresh.push(i as u32);
                    } else {
                        new_of_old[k] = i as u32;
                        old_of_new[i] = k as u32;
                    }
                    o = k + 1;
                }
                None => fresh.push(i as u32),
            }
        }
        // Many unmatched particles (a reordering by the caller, a big emission, a fast flow):
        // a build is cheaper than the brute-force part below.
        let extra_limit = (n / 16).max(64);
        if fresh.len() + self.list_extra.len() > extra_limit {
            return false;
        }
        for slot in &mut self.grid_slot {
            if *slot != NONE {
                *slot = new_of_old[*slot as usize];
            }
        }
        let mut positions = vec![Vec3::zeros(); n];
        for (k, &i) in new_of_old.iter().enumerate() {
            if i != NONE {
                positions[i as usize] = self.list_positions[k];
            }
        }
        for &i in &fresh {
            positions[i as usize] = self.fluid.positions[i as usize];
        }
        let mut extra: Vec<u32> = self
            .list_extra
            .iter()
            .map(|&k| new_of_old[k as usize])
            .filter(|&i| i != NONE)
            .collect();
        extra.extend_from_slice(&fresh);

        // The added particles' rows, and the pairs they add to surviving rows.
        let r2 = r * r;
        let mut fresh_rows: Vec<Vec<u32>> = Vec::with_capacity(fresh.len());
        let mut joins: Vec<(u32, u32)> = Vec::new();
        for &a in &fresh {
            let xa = positions[a as usize];
            let mut row = Vec::new();
            let grid_slot = &self.grid_slot;
            self.grid.for_each_neighbour(&xa, r, |b, _| {
                let j = grid_slot[b as usize];
                if j != NONE {
                    row.push(j);
                }
            });
            row.extend(
                extra
                    .iter()
                    .copied()
                    .filter(|&j| (positions[j as usize] - xa).norm_squared() < r2),
            );
            for &j in &row {
                if old_of_new[j as usize] != NONE {
                    joins.push((j, a));
                }
            }
            fresh_rows.push(row);
        }
        joins.sort_unstable();

        // Into the spare lists (kept across steps: no fresh pages for a ~1 MB list per step).
        let (mut fluid, mut boundary) = std::mem::take(&mut self.spare_lists);
        fluid.offsets.clear();
        fluid.indices.clear();
        boundary.offsets.clear();
        boundary.indices.clear();
        fluid.offsets.push(0);
        boundary.offsets.push(0);
        let (mut next_fresh, mut next_join) = (0, 0);
        for (i, &k) in old_of_new.iter().enumerate() {
            if k != NONE {
                let k = k as usize;
                fluid.indices.extend(
                    self.fluid_neighbours
                        .neighbours(k)
                        .iter()
                        .map(|&j| new_of_old[j as usize])
                        .filter(|&j| j != NONE),
                );
                while next_join < joins.len() && joins[next_join].0 as usize == i {
                    fluid.indices.push(joins[next_join].1);
                    next_join += 1;
                }
                boundary
                    .indices
                    .extend_from_slice(self.boundary_neighbours.neighbours(k));
            } else {
                fluid.indices.extend_from_slice(&fresh_rows[next_fresh]);
                next_fresh += 1;
                let x = positions[i];
                self.boundary
                    .grid()
                    .for_each_neighbour(&x, r, |b, _| boundary.indices.push(b));
            }
            fluid.offsets.push(fluid.indices.len() as u32);
            boundary.offsets.push(boundary.indices.len() as u32);
        }
        self.spare_lists = (
            std::mem::replace(&mut self.fluid_neighbours, fluid),
            std::mem::replace(&mut self.boundary_neighbours, boundary),
        );
        self.list_positions = positions;
        self.list_ids.clone_from(&self.fluid.ids);
        self.list_next_id = self.fluid.next_id();
        self.list_extra = extra;
        true
    }

    /// WCSPH: densities, Tait pressures, accelerations, the acoustic CFL step, and the new
    /// velocities. Returns the step length.
    fn wcsph_kick(&mut self, max_dt: Real, external: Option<&[Vec3]>) -> Real {
        let p = self.params;
        compute_densities(
            &self.fluid.positions,
            &self.fluid_neighbours,
            &self.boundary,
            &self.boundary_neighbours,
            &self.kernels,
            self.mass,
            &p,
            &mut self.fluid.densities,
        );
        let pressures = &mut self.fluid.pressures;
        let densities = &self.fluid.densities;
        pressures
            .iter_mut()
            .zip(densities)
            .for_each(|(pr, &rho)| *pr = p.pressure(rho));
        compute_accelerations(
            &self.fluid,
            &self.fluid_neighbours,
            &self.boundary,
            &self.boundary_neighbours,
            &self.kernels,
            self.mass,
            &p,
            external,
            &mut self.accelerations,
        );
        let (v_max, a_max) =
            max_speed_and_acceleration(&self.fluid.velocities, &self.accelerations);
        let mut dt = max_dt.min(p.cfl * p.spacing / (p.speed_of_sound + v_max));
        if a_max > 0.0 {
            dt = dt.min(0.25 * (p.spacing / a_max).sqrt());
        }
        let damping = 1.0 / (1.0 + p.velocity_damping * dt);
        let kick = |(v, a): (&mut Vec3, &Vec3)| *v = (*v + a * dt) * damping;
        if p.parallel {
            self.fluid
                .velocities
                .par_iter_mut()
                .zip(self.accelerations.par_iter())
                .for_each(kick);
        } else {
            self.fluid
                .velocities
                .iter_mut()
                .zip(self.accelerations.iter())
                .for_each(kick);
        }
        dt
    }

    /// DFSPH: fused density/factor/divergence pass, divergence-free solve, non-pressure
    /// accelerations, the speed CFL step, constant-density solve. Leaves the new velocities in
    /// the fluid and the step's mean acceleration in `accelerations`.
    fn dfsph_kick(
        &mut self,
        d: &dfsph::DfsphParams,
        max_dt: Real,
        external: Option<&[Vec3]>,
    ) -> (Real, dfsph::SolveReport, dfsph::SolveReport) {
        let p = self.params;
        let n = self.fluid.len();
        let work = &mut self.dfsph;
        work.resize(n);
        let fluid = &mut self.fluid;
        let g = DfsphGeometry {
            positions: &fluid.positions,
            fluid_neighbours: &self.fluid_neighbours,
            fluid_grid: self.fluid_list_from_grid.then_some(&self.grid),
            boundary: &self.boundary,
            boundary_neighbours: &self.boundary_neighbours,
            kernels: &self.kernels,
            volume: self.mass / p.rest_density,
            parallel: p.parallel,
        };
        dfsph::density_factor_divergence(
            &g,
            self.mass,
            p.rest_density,
            &fluid.velocities,
            &mut fluid.densities,
            &mut work.factors,
            &mut work.divergence,
            &mut work.counts,
            &mut work.gradients,
        );
        work.v_start.clone_from(&fluid.velocities);
        // The update is independent of the step length (κ ∝ 1/Δt, Δv ∝ Δt κ); only the
        // tolerance per step uses it.
        let prev_dt = if self.last_dt > 0.0 {
            self.last_dt.min(max_dt)
        } else {
            max_dt
        };
        let divergence = if d.divergence_solve {
            dfsph::divergence_solve(&g, d, prev_dt, &mut fluid.velocities, work)
        } else {
            dfsph::SolveReport::default()
        };
        dfsph::non_pressure_accelerations(
            &g,
            &work.gradients,
            &fluid.velocities,
            &fluid.densities,
            self.mass,
            p.viscosity,
            p.boundary_viscosity,
            p.gravity,
            external,
            &mut self.accelerations,
        );
        let (v_max, a_max) = max_speed_and_acceleration(&fluid.velocities, &self.accelerations);
        let natural = dfsph::cfl_step(v_max, a_max, p.cfl * p.spacing);
        let dt = max_dt.min(natural);
        // A step shorter than both the CFL step and the previous one (a caller's remainder)
        // removes only its share of the present density error: over 10 µs the whole of it
        // would take velocities of m/s, which later steps keep (test
        // `a_tiny_step_does_not_kick_a_settled_tank`).
        let previous = if self.last_dt > 0.0 {
            self.last_dt
        } else {
            Real::INFINITY
        };
        let reference = natural.min(previous);
        let correction_time = if reference.is_finite() {
            dt.max(reference)
        } else {
            dt
        };
        let damping = 1.0 / (1.0 + p.velocity_damping * dt);
        let kick = |(v, a): (&mut Vec3, &Vec3)| *v = (*v + a * dt) * damping;
        if p.parallel {
            fluid
                .velocities
                .par_iter_mut()
                .zip(self.accelerations.par_iter())
                .for_each(kick);
        } else {
            fluid
                .velocities
                .iter_mut()
                .zip(self.accelerations.iter())
                .for_each(kick);
        }
        // The warm start: a share of the previous step's pressure, κ = p ρ₀ / ρ².
        let warm = d.warm_start * p.rest_density;
        for ((k, &pr), &rho) in work
            .kappa
            .iter_mut()
            .zip(&fluid.pressures)
            .zip(&fluid.densities)
        {
            *k = warm * pr / (rho * rho);
        }
        let density = dfsph::density_solve(
            &g,
            d,
            p.rest_density,
            &fluid.densities,
            dt,
            correction_time,
            &mut fluid.velocities,
            work,
        );
        let inv_rho0 = 1.0 / p.rest_density;
        for ((pr, &k), &rho) in fluid
            .pressures
            .iter_mut()
            .zip(&work.kappa_total)
            .zip(&fluid.densities)
        {
            *pr = k * rho * rho * inv_rho0;
        }
        let inv_dt = 1.0 / dt;
        for ((a, v), v0) in self
            .accelerations
            .iter_mut()
            .zip(&fluid.velocities)
            .zip(&work.v_start)
        {
            *a = (v - v0) * inv_dt;
        }
        (dt, density, divergence)
    }

    /// Bring the fluid to rest: step with velocity damping `damping` (1/s) until the kinetic
    /// energy per particle falls below `energy_per_particle` (J) or `max_duration` seconds
    /// have passed. Returns the number of steps taken. The damping is switched off again
    /// afterwards.
    pub fn settle(
        &mut self,
        max_duration: Real,
        max_dt: Real,
        damping: Real,
        energy_per_particle: f64,
    ) -> Result<usize, SphError> {
        non_negative("damping", damping)?;
        non_negative("max_duration", max_duration)?;
        let saved = self.params.velocity_damping;
        self.params.velocity_damping = damping;
        let end = self.time + max_duration as f64;
        let mut steps = 0;
        let result = loop {
            if self.time >= end {
                break Ok(steps);
            }
            if let Err(e) = self.step(max_dt, None) {
                break Err(e);
            }
            steps += 1;
            let n = self.fluid.len().max(1) as f64;
            // A few steps first: a fresh lattice starts at rest before gravity acts.
            if steps > 10 && self.kinetic_energy() / n < energy_per_particle {
                break Ok(steps);
            }
        };
        self.params.velocity_damping = saved;
        result
    }

    /// Step until `duration` seconds have passed (the last step is shortened to land exactly),
    /// with no external forces. Returns the info of every step.
    pub fn advance(&mut self, duration: Real, max_dt: Real) -> Result<Vec<StepInfo>, SphError> {
        non_negative("duration", duration)?;
        let end = self.time + duration as f64;
        let mut infos = Vec::new();
        while self.time < end - 1e-9 {
            let remaining = (end - self.time) as Real;
            infos.push(self.step(max_dt.min(remaining), None)?);
        }
        Ok(infos)
    }
}

/// Densities `ρ_i = Σ_j m W_ij + ρ₀ Σ_b V_b W_ib` (the fluid list includes `i` itself).
#[allow(clippy::too_many_arguments)] // one flat kernel over the step's buffers
pub fn compute_densities(
    positions: &[Vec3],
    fluid_neighbours: &NeighbourList,
    boundary: &BoundaryParticles,
    boundary_neighbours: &NeighbourList,
    kernels: &Kernels,
    mass: Real,
    params: &WcsphParams,
    out: &mut [Real],
) {
    let w = &kernels.cubic;
    let density = |(i, rho): (usize, &mut Real)| {
        let xi = positions[i];
        let mut sum = 0.0;
        for &j in fluid_neighbours.neighbours(i) {
            sum += w.value((xi - positions[j as usize]).norm());
        }
        let mut sb = 0.0;
        for &b in boundary_neighbours.neighbours(i) {
            sb += boundary.volumes[b as usize]
                * w.value((xi - boundary.positions[b as usize]).norm());
        }
        *rho = mass * sum + params.rest_density * sb;
    };
    if params.parallel {
        out.par_iter_mut().enumerate().for_each(density);
    } else {
        out.iter_mut().enumerate().for_each(density);
    }
}

/// Accelerations of eq. 10 divided by the mass: pressure ([`PressureForm`]) + viscosity (eq. 9) +
/// boundary pressure and friction + gravity + `external`.
#[allow(clippy::too_many_arguments)] // one flat kernel over the step's buffers
pub fn compute_accelerations(
    fluid: &FluidParticles,
    fluid_neighbours: &NeighbourList,
    boundary: &BoundaryParticles,
    boundary_neighbours: &NeighbourList,
    kernels: &Kernels,
    mass: Real,
    params: &WcsphParams,
    external: Option<&[Vec3]>,
    out: &mut [Vec3],
) {
    accelerations_impl(
        &fluid.positions,
        &fluid.velocities,
        &fluid.densities,
        &fluid.pressures,
        fluid_neighbours,
        boundary,
        boundary_neighbours,
        kernels,
        mass,
        params,
        external,
        out,
    );
}

#[allow(clippy::too_many_arguments)] // one flat kernel over the step's buffers
pub(crate) fn accelerations_impl(
    x: &[Vec3],
    v: &[Vec3],
    rho: &[Real],
    pressures: &[Real],
    fluid_neighbours: &NeighbourList,
    boundary: &BoundaryParticles,
    boundary_neighbours: &NeighbourList,
    kernels: &Kernels,
    mass: Real,
    params: &WcsphParams,
    external: Option<&[Vec3]>,
    out: &mut [Vec3],
) {
    let rho0 = params.rest_density;
    let symmetric = params.pressure_form == PressureForm::Symmetric;
    let accel = |(i, a): (usize, &mut Vec3)| {
        let (xi, vi, rhoi) = (x[i], v[i], rho[i]);
        let mut f_p = Vec3::zeros();
        let mut f_v = Vec3::zeros();
        let mut f_b = Vec3::zeros();
        let mut f_bv = Vec3::zeros();
        let pi = pressures[i];
        let pr = pressures;
        for &j in fluid_neighbours.neighbours(i) {
            let j = j as usize;
            if j == i {
                continue;
            }
            let xij = xi - x[j];
            let r = xij.norm();
            // Both forms are accumulated as force densities (multiplied by ρ_i) and divided
            // by ρ_i below.
            if symmetric {
                f_p -= kernels.cubic.gradient(&xij)
                    * (mass * rhoi * (pi / (rhoi * rhoi) + pr[j] / (rho[j] * rho[j])));
            } else {
                f_p -= kernels.spiky.gradient(&xij) * (mass * (pi + pr[j]) / (2.0 * rho[j]));
            }
            f_v += (v[j] - vi) * (mass / rho[j] * kernels.viscosity.value(r));
        }
        for &b in boundary_neighbours.neighbours(i) {
            let b = b as usize;
            let xib = xi - boundary.positions[b];
            let vb = boundary.volumes[b];
            // Akinci et al. 2012: one term `p_i/ρ_i²`, the derivative of the fluid
            // particle's own energy through the boundary's share of its density. Mirroring
            // the pressure into a second equal term (as if the boundary were fluid) is not
            // energy consistent: measured, it kept a settled tank ~10× noisier.
            if symmetric {
                f_b -= kernels.cubic.gradient(&xib) * (rho0 * vb * pi / rhoi);
            } else {
                f_b -= kernels.spiky.gradient(&xib) * (rho0 * vb * pi / rhoi);
            }
            f_bv -= vi * (vb * kernels.viscosity.value(xib.norm()));
        }
        let mut acc = (f_p + f_v * params.viscosity + f_b + f_bv * params.boundary_viscosity)
            / rhoi
            + params.gravity;
        if let Some(ext) = external {
            acc += ext[i];
        }
        *a = acc;
    };
    if params.parallel {
        out.par_iter_mut().enumerate().for_each(accel);
    } else {
        out.iter_mut().enumerate().for_each(accel);
    }
}

/// The largest speed and acceleration magnitude.
fn max_speed_and_acceleration(v: &[Vec3], a: &[Vec3]) -> (Real, Real) {
    let (v_max, a_max) = v.iter().zip(a).fold((0.0f32, 0.0f32), |(v, a), (vi, ai)| {
        (v.max(vi.norm_squared()), a.max(ai.norm_squared()))
    });
    (v_max.sqrt(), a_max.sqrt())
}

/// `inverse[order[k]] = k`.
fn inverse_permutation(order: &[u32]) -> Vec<u32> {
    let mut inverse = vec![0u32; order.len()];
    for (k, &i) in order.iter().enumerate() {
        inverse[i as usize] = k as u32;
    }
    inverse
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn viscosity_factors_outside_the_range_are_refused() {
        let default = WcsphParams::for_spacing(0.02, 0.1);
        for bad in [
            -0.1,
            -Real::MIN_POSITIVE,
            10.001,
            1e9,
            Real::NAN,
            Real::INFINITY,
            Real::NEG_INFINITY,
        ] {
            let mut p = default;
            let e = p.try_set_viscosity_factor(bad).unwrap_err();
            assert!(
                matches!(
                    e,
                    SphError::InvalidParameter {
                        name: "viscosity_factor",
                        ..
                    }
                ),
                "{bad}: {e}"
            );
            assert_eq!(p, default, "a refused factor changes nothing");
        }
        for edge in [0.0, 0.1, 0.2, 10.0] {
            let (mut checked, mut unchecked) = (default, default);
            checked.try_set_viscosity_factor(edge).unwrap();
            unchecked.set_viscosity_factor(edge);
            assert_eq!(checked, unchecked, "{edge}");
            assert!(checked.validate().is_ok());
        }
        // for_spacing's own factor is inside the range.
        let mut p = default;
        p.try_set_viscosity_factor(0.1).unwrap();
        assert_eq!(p, default);
    }

    proptest! {
        #[test]
        fn the_checked_setter_is_the_unchecked_one_inside_the_range(alpha in -20.0f32..20.0) {
            let mut checked = WcsphParams::for_spacing(0.01, 0.2);
            let mut unchecked = checked;
            unchecked.set_viscosity_factor(alpha);
            match checked.try_set_viscosity_factor(alpha) {
                Ok(()) => {
                    prop_assert!(VISCOSITY_FACTOR_RANGE.contains(&alpha));
                    prop_assert_eq!(checked, unchecked);
                }
                Err(_) => prop_assert!(!VISCOSITY_FACTOR_RANGE.contains(&alpha)),
            }
        }
    }
}
