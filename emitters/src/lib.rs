//! `emitters`: the generation and extinction model of the paper (§5.1, Fig. 3).
//!
//! The scene is an open-sided box over the video frame's footprint (the *central region*):
//! only the floor is solid. Four generators cling to the outside of its front, back, left and
//! right edges, each as long as its edge; at a fixed period they add particles at rest on the
//! fluid lattice wherever there is room, up to the still-water height. Particles that travel
//! more than a set distance beyond the central region die, far enough out that freshly
//! generated particles are never removed at once.
//!
//! ```
//! use emitters::{EmitterParams, Emitters};
//! use sph_core::{Simulation, WcsphParams};
//!
//! let params = EmitterParams::for_region([0.0, 0.0], [0.4, 0.3], 0.1, 0.02);
//! let mut emitters = Emitters::new(params)?;
//! let sph = WcsphParams::for_spacing(0.02, 0.1);
//! let mut sim = Simulation::new(sph, emitters.domain(), vec![]).unwrap();
//! emitters.fill(&mut sim).unwrap();
//! let before = sim.fluid.len();
//! sim.step(0.002, None).unwrap();
//! let added = emitters.emit(&mut sim).unwrap();
//! let removed = emitters.extinguish(&mut sim);
//! assert_eq!(sim.fluid.len(), before + added - removed);
//! # Ok::<(), emitters::EmitterError>(())
//! ```
#![warn(missing_docs)]

use sph_core::{Domain, NeighbourGrid, Real, SideWalls, Simulation, SphError, Vec3};

/// Errors of the emitter model.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EmitterError {
    /// A parameter is out of range.
    #[error("invalid emitter parameter `{name}`: {reason}")]
    InvalidParameter {
        /// Field name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The SPH layer refused something.
    #[error(transparent)]
    Sph(#[from] SphError),
}

/// Parameters of the generation and extinction model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmitterParams {
    /// Lower corner (x, y) of the central region (the frame's footprint).
    pub central_min: [Real; 2],
    /// Upper corner (x, y) of the central region.
    pub central_max: [Real; 2],
    /// Still-water height the generators fill up to (m).
    pub fill_height: Real,
    /// Fluid particle spacing (m); generated particles sit on this lattice.
    pub spacing: Real,
    /// Thickness of each generator strip (m). Default 2 spacings.
    pub generator_width: Real,
    /// Time between two emissions (s). Default 0.02 (every other guiding iteration at 25 fps
    /// × 20 iterations… i.e. 50 emissions per simulated second).
    pub period: Real,
    /// Particles further than this outside the central region die (m). Must exceed the
    /// generator width by at least one spacing. Default 5 spacings.
    pub extinction_distance: Real,
    /// A new particle needs this much room: no fluid particle closer (m). Default 0.9 spacing.
    pub min_gap: Real,
}

impl EmitterParams {
    /// Defaults for a central region, still depth and particle spacing.
    pub fn for_region(
        central_min: [Real; 2],
        central_max: [Real; 2],
        fill_height: Real,
        spacing: Real,
    ) -> Self {
        Self {
            central_min,
            central_max,
            fill_height,
            spacing,
            generator_width: 2.0 * spacing,
            period: 0.02,
            extinction_distance: 5.0 * spacing,
            min_gap: 0.9 * spacing,
        }
    }

    /// Check every field.
    pub fn validate(&self) -> Result<(), EmitterError> {
        let bad = |name, reason: &str| {
            Err(EmitterError::InvalidParameter {
                name,
                reason: reason.to_string(),
            })
        };
        let pos = |v: Real| v.is_finite() && v > 0.0;
        if !pos(self.spacing) {
            return bad("spacing", "must be > 0");
        }
        if !(0..2).all(|a| {
            self.central_min[a].is_finite()
                && self.central_max[a].is_finite()
                && self.central_max[a] - self.central_min[a] >= self.spacing
        }) {
            return bad(
                "central_max",
                "the central region must be at least one spacing wide",
            );
        }
        if !pos(self.fill_height) {
            return bad("fill_height", "must be > 0");
        }
        if !pos(self.generator_width) {
            return bad("generator_width", "must be > 0");
        }
        if !pos(self.period) {
            return bad("period", "must be > 0");
        }
        if !(self.min_gap.is_finite() && self.min_gap > 0.0 && self.min_gap <= self.spacing) {
            return bad("min_gap", "must be in (0, spacing]");
        }
        if !(self.extinction_distance.is_finite()
            && self.extinction_distance >= self.generator_width + self.spacing)
        {
            return bad(
                "extinction_distance",
                "must exceed the generator width by at least one spacing, or new particles die at once",
            );
        }
        Ok(())
    }

    /// How far outside the central region a point is (0 inside), horizontally.
    #[inline]
    pub fn distance_outside(&self, p: &Vec3) -> Real {
        let dx = (self.central_min[0] - p.x)
            .max(p.x - self.central_max[0])
            .max(0.0);
        let dy = (self.central_min[1] - p.y)
            .max(p.y - self.central_max[1])
            .max(0.0);
        dx.max(dy)
    }
}

/// Lattice sites of the four generator strips.
fn generator_sites(params: &EmitterParams) -> Vec<Vec3> {
    let d = params.spacing;
    let [x0, y0] = params.central_min;
    let [x1, y1] = params.central_max;
    let nx = ((x1 - x0) / d).floor() as i64;
    let ny = ((y1 - y0) / d).floor() as i64;
    let nw = (params.generator_width / d).round().max(1.0) as i64;
    let nz = (params.fill_height / d).round().max(1.0) as i64;
    let site = |i: i64, j: i64, k: i64| {
        Vec3::new(
            x0 + (i as Real + 0.5) * d,
            y0 + (j as Real + 0.5) * d,
            (k as Real + 0.5) * d,
        )
    };
    let mut sites = Vec::new();
    for k in 0..nz {
        for w in 0..nw {
            for i in 0..nx {
                sites.push(site(i, -1 - w, k)); // front (y < y0)
                sites.push(site(i, ny + w, k)); // back (y > y1)
            }
            for j in 0..ny {
                sites.push(site(-1 - w, j, k)); // left (x < x0)
                sites.push(site(nx + w, j, k)); // right (x > x1)
            }
        }
    }
    sites
}

/// The generators and the extinction rule of one scene.
#[derive(Debug, Clone)]
pub struct Emitters {
    params: EmitterParams,
    sites: Vec<Vec3>,
    last_emission: Option<f64>,
    grid: NeighbourGrid,
}

impl Emitters {
    /// Generators for `params`.
    pub fn new(params: EmitterParams) -> Result<Self, EmitterError> {
        params.validate()?;
        Ok(Self {
            sites: generator_sites(&params),
            params,
            last_emission: None,
            grid: NeighbourGrid::default(),
        })
    }

    /// Change the height the generators fill up to (a level controller raises it to make up
    /// for what drains over the open sides).
    pub fn set_fill_height(&mut self, fill_height: Real) -> Result<(), EmitterError> {
        let mut p = self.params;
        p.fill_height = fill_height;
        p.validate()?;
        self.params = p;
        self.sites = generator_sites(&p);
        Ok(())
    }

    /// The parameters.
    pub fn params(&self) -> &EmitterParams {
        &self.params
    }

    /// Lattice sites of the four generators.
    pub fn generator_sites(&self) -> &[Vec3] {
        &self.sites
    }

    /// The solid container: a floor under the central region, the generators and the
    /// extinction band (plus two spacings), open on all sides, 4 × the fill height tall.
    pub fn domain(&self) -> Domain {
        let p = &self.params;
        let reach = p.extinction_distance + 2.0 * p.spacing;
        Domain {
            min: Vec3::new(p.central_min[0] - reach, p.central_min[1] - reach, 0.0),
            max: Vec3::new(
                p.central_max[0] + reach,
                p.central_max[1] + reach,
                4.0 * p.fill_height,
            ),
            walls: SideWalls::OPEN,
        }
    }

    /// The initial volume: the central region and the generators filled on the lattice up
    /// to the fill height. Returns how many particles were added.
    pub fn fill(&self, sim: &mut Simulation) -> Result<usize, EmitterError> {
        let p = &self.params;
        let d = p.spacing;
        let counts = [
            ((p.central_max[0] - p.central_min[0]) / d).floor() as usize,
            ((p.central_max[1] - p.central_min[1]) / d).floor() as usize,
            (p.fill_height / d).round().max(1.0) as usize,
        ];
        let min = Vec3::new(p.central_min[0], p.central_min[1], 0.0);
        let mut n = 0;
        for x in sph_core::lattice_block(min, counts, d)
            .into_iter()
            .chain(self.sites.iter().copied())
        {
            // No water inside the solid obstacles of the simulation.
            if sim.obstacles().iter().any(|o| o.contains(&x)) {
                continue;
            }
            sim.add_particle(x, Vec3::zeros())?;
            n += 1;
        }
        Ok(n)
    }

    /// Emit if a period has passed since the last emission: a particle at rest on every
    /// generator site with no fluid particle within `min_gap`. Returns how many were added.
    pub fn emit(&mut self, sim: &mut Simulation) -> Result<usize, EmitterError> {
        let now = sim.time();
        if let Some(last) = self.last_emission
            && now - last < self.params.period as f64 - 1e-9
        {
            return Ok(0);
        }
        self.last_emission = Some(now);
        let gap = self.params.min_gap;
        self.grid
            .rebuild(&sim.fluid.positions, gap, sim.params().parallel)?;
        let free: Vec<Vec3> = self
            .sites
            .iter()
            .filter(|s| {
                let mut occupied = false;
                self.grid.for_each_neighbour(s, gap, |_, _| occupied = true);
                !occupied
            })
            .copied()
            .collect();
        for s in &free {
            sim.add_particle(*s, Vec3::zeros())?;
        }
        Ok(free.len())
    }

    /// Remove the particles that went further than the extinction distance outside the
    /// central region (or fell below the floor's edge). Returns how many died.
    pub fn extinguish(&self, sim: &mut Simulation) -> usize {
        let p = self.params;
        sim.fluid
            .retain(|_, x, _| p.distance_outside(x) <= p.extinction_distance && x.z > -p.spacing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_cling_to_the_four_edges() {
        let p = EmitterParams::for_region([0.0, 0.0], [0.4, 0.2], 0.06, 0.02);
        let e = Emitters::new(p).unwrap();
        // (2 × 20 + 2 × 10) sites per layer and strip row, 2 rows, 3 layers.
        assert_eq!(e.generator_sites().len(), (2 * 20 + 2 * 10) * 2 * 3);
        for s in e.generator_sites() {
            let d = p.distance_outside(s);
            assert!(d > 0.0 && d < p.generator_width, "site {s:?} at {d}");
            // Each strip is as long as its edge: no corner sites.
            let inside_x = s.x > 0.0 && s.x < 0.4;
            let inside_y = s.y > 0.0 && s.y < 0.2;
            assert!(inside_x || inside_y);
        }
        let dom = e.domain();
        assert!(dom.min.x < -p.extinction_distance && dom.max.y > 0.2 + p.extinction_distance);
    }

    #[test]
    fn invalid_parameters_are_reported_by_name() {
        let good = EmitterParams::for_region([0.0, 0.0], [0.4, 0.2], 0.06, 0.02);
        type Edit = fn(&mut EmitterParams);
        let cases: [(Edit, &str); 5] = [
            (|p| p.spacing = 0.0, "spacing"),
            (|p| p.central_max = [0.0, 0.2], "central_max"),
            (|p| p.period = -1.0, "period"),
            (
                |p| p.extinction_distance = p.generator_width,
                "extinction_distance",
            ),
            (|p| p.min_gap = Real::NAN, "min_gap"),
        ];
        for (edit, name) in cases {
            let mut p = good;
            edit(&mut p);
            match Emitters::new(p) {
                Err(EmitterError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}
