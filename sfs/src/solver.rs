//! Shape from shading as one factored sparse least-squares problem (paper §5.2).
//!
//! # Model
//! Orthographic top view of a Lambertian surface under a distant light `l`:
//! `I = ρ (l_z − l_x p − l_y q) / √(1 + p² + q²)` with `(p, q) = ∇z`. The unknowns are the
//! heights of all pixels (in pixel units `u = z / dx`, so the matrix does not depend on the
//! domain size). The gradient is taken at the centre of every 2×2 block of pixels, where the
//! image is the block's mean, and the objective is
//!
//! `E(u) = Σ_cells (R(∇u) − I/ρ)² + λ Σ_edges (u_i − u_j)² + ε Σ u_i²`.
//!
//! Linearising `R` about the flat surface (Pentland/Tsai–Shah) gives the data rows
//! `l_x p + l_y q = l_z − I/ρ`, i.e. `G u = b` with `G` the discrete derivative along the light's
//! tilt. The normal matrix `M = GᵀG + λL + εI` depends only on the grid and the light, so
//! [`SfsSolver::new`] builds it once with faer and factors it once with sparse Cholesky;
//! every frame then costs one triangular solve per iteration.
//!
//! # Refinement on the full model
//! After the linear solve, `refinement_iterations` Gauss–Newton steps on the full Lambertian
//! model are taken with the flat-surface Jacobian `−G` (a quasi-Newton step that reuses the
//! *numeric* factorisation, not just the symbolic one): `u ← M⁻¹ Gᵀ(G u + R(∇u) − I/ρ)`. This
//! removes the `1/√(1+p²+q²)` darkening bias of the linear model; with a known albedo the
//! linear solve alone tilts the test wave field to a relative error of 0.54, one step brings it
//! to 0.14. Each step costs one triangular solve.
//!
//! Optionally, `newton_iterations` full Gauss–Newton steps follow, with the true Jacobian
//! (which also sees the slope across the light's tilt through the normalisation): the matrix
//! values are rebuilt and refactored numerically on the stored symbolic factorisation, with
//! step halving. Measured at 176×144 they lower the error of the wave field (45°, tilt 40°:
//! 0.162 → 0.151) but raise that of the bump field (45°: 0.176 → 0.213), and each costs about a
//! factorisation, so they are off by default.
//!
//! # Albedo calibration
//! Water has no mean slope, but albedo and mean tilt are not separable from shading alone: a
//! 1 % albedo error looks like a tilt of the whole frame. With `albedo: None` (the default) the
//! albedo is re-estimated at every iteration as `mean(I) / mean(R(∇u))`, which keeps the
//! residual zero-mean and so the mean slope along the light's tilt at zero (and yields an
//! albedo estimate that accounts for the slope darkening). With `albedo: Some(ρ)` the given
//! value is used as is.
//!
//! # Mass conservation
//! The data and smoothness terms do not see a constant shift, so the constraint
//! `mean(z) = depth` (Pickup et al. 2010) is imposed exactly by shifting the solution; `ε`
//! (1e-8) only makes `M` definite without touching its sparsity (a dense row would).

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{MatMut, Side};

use crate::frame::Frame;
use crate::height::{HeightField, Light};
use std::ops::RangeInclusive;

/// Regularisation that makes the normal matrix definite (the constant mode has eigenvalue ε).
const EPSILON: f64 = 1e-8;

/// Surface albedos accepted: the reflectance ρ of `I = a + ρ·(n·l)` with linear intensities
/// in 0..1 is at most 1; below 0.01 the surface is black and shape from shading amplifies
/// noise into heights of kilometres (albedo 1e-30 gave 1e30 m).
pub const ALBEDO_RANGE: RangeInclusive<f32> = 0.01..=1.0;

/// The warning for an albedo estimated from frames (the light estimate's, or the mean of the
/// per-frame calibrations) that no Lambertian surface can have: above 1 a surface would reflect
/// more than it receives, so the frames hold light the model does not (sun glints off glossy
/// water, a bright sky's reflection, an exposure that was not decoded to linear light), and the
/// light and heights read from them are not to be trusted. `None` within [`ALBEDO_RANGE`].
pub fn albedo_warning(albedo: f32, what: &str) -> Option<String> {
    (albedo.is_nan() || albedo > *ALBEDO_RANGE.end()).then(|| {
        format!(
            "warning: {what} came out at albedo {albedo:.2}, above 1, which no matte surface \
             has: the frames hold light the shading model does not (sun glints on glossy water, \
             a bright sky's reflection, frames not decoded to linear light), so the light and \
             the heights are unreliable; give the sun (--sun-azimuth, --sun-elevation) and \
             check --transfer"
        )
    })
}

/// Ambient radiances accepted, in linear image units (0..1): at 0.9 and above the sky leaves
/// no shading to read.
pub const AMBIENT_RANGE: RangeInclusive<f32> = 0.0..=0.9;

/// Shape-from-shading parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct SfsParams {
    /// Light source. Default: slant 45°, tilt 0° (see [`Light`]); estimate it with
    /// [`crate::estimate_light`] when unknown.
    pub light: Light,
    /// Surface albedo ρ (image value of a flat surface lit from overhead). `None` (default)
    /// calibrates it per frame so that the mean slope along the light's tilt is zero; given,
    /// it is the data term's gain and an offset is fitted per frame instead, with the same
    /// effect on the mean slope (measured with `xtask validate --give-albedo`, SfS e/σ: the
    /// camera-like analytic scene 3.673 with the true albedo and no offset, 0.147 with it,
    /// 0.227 calibrated; the linear random sea 1.230 → 0.461). A fitted offset also takes a
    /// real tilt of the frame (a sloshing tank's first mode): over a video give the static
    /// one instead: [`Self::offset`] from [`crate::static_offset`].
    pub albedo: Option<f32>,
    /// With a given albedo: the data term's offset, fixed (e.g. the time-mean of a video's
    /// per-frame offsets, [`crate::static_offset`]: a mismatched albedo is static, a water
    /// surface's tilt is not); `None` (default) fits it per frame. Unused when the albedo is
    /// calibrated.
    pub offset: Option<f32>,
    /// Ambient (sky) radiance `a` of the shading model `I = a + ρ·(n·l)`, in linear image
    /// units: subtracted from every pixel before the data term (and before the albedo
    /// calibration). Estimate it with [`crate::estimate_shading`]. Default 0.
    pub ambient: f32,
    /// Weight λ of the gradient (membrane) smoothness term, relative to a data row of unit
    /// weight. Default 0.002.
    pub smoothness: f32,
    /// Width of the frame in domain units (sets `dx = width / cols`). Default 1.0.
    pub width: f32,
    /// Still-water depth: the mean height of every solution (mass conservation). Default 0.1.
    pub depth: f32,
    /// Weight μ of the damping term `μ Σ (u − ū)²` (heights in pixel units) that keeps the
    /// surface near its rest level: it suppresses the frame-scale drift that a slowly varying
    /// intensity error integrates into, but also flattens genuine large-scale relief, so it is
    /// off by default (measured on the test scenes it cost more than it saved). Default 0.
    pub damping: f32,
    /// Full Gauss–Newton steps after the fixed-matrix ones: the true Jacobian (which also sees
    /// the slope across the light's tilt through the `1/√(1+p²+q²)` term) is refactored
    /// numerically on the stored symbolic factorisation each step, so each costs about one
    /// factorisation. Default 0.
    pub newton_iterations: usize,
    /// Gauss–Newton steps on the full Lambertian model after the linear solve (each costs one
    /// triangular solve with the stored factor). Default 1.
    pub refinement_iterations: usize,
    /// Remove the least-squares plane `a x + b y` from every solution (the mean stays
    /// `depth`). A ramp along the light's tilt came from a bias of the mean intensity (a given
    /// albedo that does not fit the frames, which the fitted offset now absorbs: see
    /// [`Self::albedo`]), but a frame spanning a few wavelengths has a true plane part too.
    /// Measured before the offset (`cargo xtask validate`): on the random sea, light and
    /// albedo given, SfS error 1.230 → 0.468σ (the offset alone: 0.461σ); on the analytic
    /// scene (two wavelengths and a mound per frame) 0.211 → 0.351σ, and on its camera-like
    /// render 0.266 → 0.391σ. Default false.
    pub level: bool,
}

impl Default for SfsParams {
    fn default() -> Self {
        Self {
            light: Light::default(),
            albedo: None,
            offset: None,
            ambient: 0.0,
            smoothness: 0.002,
            width: 1.0,
            depth: 0.1,
            damping: 0.0,
            refinement_iterations: 1,
            newton_iterations: 0,
            level: false,
        }
    }
}

/// Subtract the least-squares plane `a (c − c̄) + b (r − r̄)` from a row-major `cols × rows`
/// grid (its mean is kept).
fn remove_plane(u: &mut [f64], cols: usize, rows: usize) {
    let slopes = crate::height::plane_slopes(u, cols, rows);
    for (k, z) in u.iter_mut().enumerate() {
        *z -= crate::height::plane_at(k % cols, k / cols, cols, rows, slopes);
    }
}

/// Why shape from shading failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SfsError {
    /// The grid is too small to form gradients.
    #[error("grid {cols}×{rows} is too small for shape from shading (at least 3×3 pixels)")]
    GridTooSmall {
        /// Columns asked for.
        cols: usize,
        /// Rows asked for.
        rows: usize,
    },
    /// The frame does not have the solver's size.
    #[error("frame is {width}×{height} but the solver was built for {cols}×{rows}")]
    FrameSize {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Solver columns.
        cols: usize,
        /// Solver rows.
        rows: usize,
    },
    /// A parameter out of range.
    #[error("invalid shape-from-shading parameter: {0}")]
    InvalidParams(String),
    /// The frame has no usable brightness (all black, or not finite).
    #[error("frame cannot be solved: {0}")]
    BadFrame(String),
    /// The heights are not water's ([`crate::HeightField::check_plausible`]): the light or
    /// the albedo is wrong.
    #[error("shape from shading gave {0}: the light or the albedo is wrong")]
    ImplausibleHeights(String),
    /// The sparse factorisation failed.
    #[error("sparse Cholesky factorisation failed: {0}")]
    Factorisation(String),
}

/// A per-frame result with diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct SfsSolution {
    /// The recovered height field (mean = `depth`).
    pub height: HeightField,
    /// Albedo used in the last iteration (the given one, or the calibrated estimate).
    pub albedo: f32,
    /// RMS of `I − ρ·R(∇z)` over the 2×2 cells after the last iteration (image units).
    pub residual_rms: f32,
    /// The data term's offset in the last iteration (image units; 0 with a calibrated albedo).
    pub offset: f32,
}

/// A shape-from-shading solver for one grid size and light: the normal matrix is built and
/// factored once in [`SfsSolver::new`]; [`SfsSolver::solve`] then only forms right-hand sides.
#[derive(Debug)]
pub struct SfsSolver {
    cols: usize,
    rows: usize,
    params: SfsParams,
    light: [f64; 3],
    llt: Llt<usize, f64>,
    /// Sparsity pattern, triplet order and symbolic factorisation, kept for refactoring with
    /// new values in the full Gauss–Newton steps.
    structure: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    symbolic: SymbolicLlt<usize>,
    /// Per 2×2 cell: whether its intensity is data ([`SfsSolver::with_mask`]); `None`: all.
    cell_valid: Option<Vec<bool>>,
}

/// Per-cell stencil weights of `G = l_x ∂x + l_y ∂y` on pixels (r,c), (r,c+1), (r+1,c), (r+1,c+1).
fn cell_weights(l: [f64; 3]) -> [f64; 4] {
    dir_weights(l[0], l[1])
}

/// Per-cell stencil weights of the derivative `a ∂x + b ∂y`.
fn dir_weights(lx: f64, ly: f64) -> [f64; 4] {
    [
        0.5 * (-lx + ly),
        0.5 * (lx + ly),
        0.5 * (-lx - ly),
        0.5 * (lx - ly),
    ]
}

impl SfsSolver {
    /// Build and factor the normal matrix for a `cols × rows` grid.
    pub fn new(cols: usize, rows: usize, params: &SfsParams) -> Result<Self, SfsError> {
        Self::build(cols, rows, params, None)
    }

    /// [`SfsSolver::new`] for frames of which only the pixels with `pixel_valid` (row-major,
    /// `cols × rows`) are data, e.g. the ground an oblique camera sees
    /// ([`crate::geometry::Rectification::valid`]): a 2×2 cell with any invalid pixel has no
    /// data term, its heights come from the smoothness prior alone, and the albedo is
    /// calibrated on the valid cells. Errors when fewer than 4 cells are valid, or with full
    /// Gauss–Newton steps (`newton_iterations > 0`), which do not take a mask.
    pub fn with_mask(
        cols: usize,
        rows: usize,
        params: &SfsParams,
        pixel_valid: &[bool],
    ) -> Result<Self, SfsError> {
        if pixel_valid.len() != cols * rows {
            return Err(SfsError::InvalidParams(format!(
                "validity mask of {} values for {cols}×{rows} pixels",
                pixel_valid.len()
            )));
        }
        if params.newton_iterations > 0 {
            return Err(SfsError::InvalidParams(
                "full Gauss–Newton steps do not take a validity mask".into(),
            ));
        }
        if cols < 3 || rows < 3 {
            return Err(SfsError::GridTooSmall { cols, rows });
        }
        let cells: Vec<bool> = (0..(cols - 1) * (rows - 1))
            .map(|k| {
                let (r, c) = (k / (cols - 1), k % (cols - 1));
                cell_pixels(cols, r, c).iter().all(|&i| pixel_valid[i])
            })
            .collect();
        let valid = cells.iter().filter(|&&v| v).count();
        if valid < 4 {
            return Err(SfsError::InvalidParams(format!(
                "only {valid} cells of {cols}×{rows} pixels are valid data"
            )));
        }
        Self::build(cols, rows, params, Some(cells))
    }

    fn build(
        cols: usize,
        rows: usize,
        params: &SfsParams,
        cell_valid: Option<Vec<bool>>,
    ) -> Result<Self, SfsError> {
        if cols < 3 || rows < 3 {
            return Err(SfsError::GridTooSmall { cols, rows });
        }
        validate(params)?;
        let l32 = params.light.direction();
        let light = [f64::from(l32[0]), f64::from(l32[1]), f64::from(l32[2])];
        let n = cols * rows;
        let w = cell_weights(light);
        let lambda = f64::from(params.smoothness);
        let diag = EPSILON.max(f64::from(params.damping));
        let pairs = pattern(cols, rows);
        let (structure, argsort) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs)
            .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
        drop(pairs);
        let mut vals = Vec::new();
        let valid = |k: usize| cell_valid.as_ref().is_none_or(|v| v[k]);
        values(
            cols,
            rows,
            lambda,
            diag,
            |k| if valid(k) { w } else { [0.0; 4] },
            &mut vals,
        );
        let mat = SparseColMat::new_from_argsort(structure.clone(), &argsort, &vals)
            .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
        let symbolic = SymbolicLlt::try_new(mat.symbolic(), Side::Lower)
            .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
        let llt = Llt::try_new_with_symbolic(symbolic.clone(), mat.as_ref(), Side::Lower)
            .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
        Ok(Self {
            cols,
            rows,
            params: params.clone(),
            light,
            llt,
            structure,
            argsort,
            symbolic,
            cell_valid,
        })
    }

    /// Grid size `(cols, rows)`.
    pub fn size(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// The parameters the solver was built with.
    pub fn params(&self) -> &SfsParams {
        &self.params
    }

    /// Recover the height field of one frame.
    pub fn solve(&self, frame: &Frame) -> Result<HeightField, SfsError> {
        self.solve_detailed(frame).map(|s| s.height)
    }

    /// Recover the height field of one frame, with the albedo used and the residual.
    pub fn solve_detailed(&self, frame: &Frame) -> Result<SfsSolution, SfsError> {
        self.solve_with(frame, &mut SfsWorkspace::default())
    }

    /// Solve many frames with the one factorisation; `parallel` spreads the frames over the
    /// rayon pool (same results as the serial path). Stops at the first failing frame.
    pub fn solve_batch(
        &self,
        frames: &[Frame],
        parallel: bool,
    ) -> Result<Vec<SfsSolution>, SfsError> {
        if parallel {
            use rayon::prelude::*;
            frames
                .par_iter()
                .map_init(SfsWorkspace::default, |ws, f| self.solve_with(f, ws))
                .collect()
        } else {
            let mut ws = SfsWorkspace::default();
            frames.iter().map(|f| self.solve_with(f, &mut ws)).collect()
        }
    }

    /// [`SfsSolver::solve_detailed`] reusing the buffers of `ws` across frames.
    pub fn solve_with(
        &self,
        frame: &Frame,
        ws: &mut SfsWorkspace,
    ) -> Result<SfsSolution, SfsError> {
        let (cols, rows) = (self.cols, self.rows);
        if !frame.is_consistent() {
            return Err(SfsError::BadFrame(format!(
                "frame data holds {} values for {}×{} pixels",
                frame.data.len(),
                frame.width,
                frame.height
            )));
        }
        if frame.width != cols || frame.height != rows {
            return Err(SfsError::FrameSize {
                width: frame.width,
                height: frame.height,
                cols,
                rows,
            });
        }
        let l = self.light;
        let (cc, cr) = (cols - 1, rows - 1);
        let ncell = cc * cr;
        let n = cols * rows;
        ws.resize(n, ncell);
        let SfsWorkspace {
            icell,
            u,
            rhs,
            res,
            lin,
            extra,
        } = ws;
        // Cell intensities: mean of each 2×2 block, ambient removed.
        let ambient = f64::from(self.params.ambient);
        let valid = |k: usize| self.cell_valid.as_ref().is_none_or(|v| v[k]);
        let nvalid = self
            .cell_valid
            .as_ref()
            .map_or(ncell, |v| v.iter().filter(|&&x| x).count());
        let mut isum = 0.0;
        for r in 0..cr {
            for c in 0..cc {
                let d = &frame.data;
                let v = 0.25
                    * (f64::from(d[r * cols + c])
                        + f64::from(d[r * cols + c + 1])
                        + f64::from(d[(r + 1) * cols + c])
                        + f64::from(d[(r + 1) * cols + c + 1]))
                    - ambient;
                if !v.is_finite() {
                    return Err(SfsError::BadFrame(format!(
                        "non-finite pixel near (col {c}, row {r})"
                    )));
                }
                icell[r * cc + c] = v;
                if valid(r * cc + c) {
                    isum += v;
                }
            }
        }
        let imean = isum / nvalid as f64;
        if imean <= 1e-6 {
            return Err(SfsError::BadFrame(format!(
                "mean brightness {imean:.2e} above the ambient {ambient:.3} is too dark \
                 to calibrate"
            )));
        }
        u.iter_mut().for_each(|v| *v = 0.0);
        let w = cell_weights(l);
        let mut albedo = 0.0;
        let mut offset = 0.0;
        let mut residual_rms = 0.0;
        // Solve 0 is the linear one; the last pass only evaluates the final residual.
        let solves = self.params.refinement_iterations + 1;
        for it in 0..=solves {
            // Current gradients, reflectance and linear part per cell.
            let mut rsum = 0.0;
            for r in 0..cr {
                for c in 0..cc {
                    let k = r * cc + c;
                    let (p, q) = cell_gradient(u, cols, r, c);
                    let refl = (l[2] - l[0] * p - l[1] * q) / (1.0 + p * p + q * q).sqrt();
                    res[k] = refl;
                    lin[k] = l[0] * p + l[1] * q;
                    if valid(k) {
                        rsum += refl;
                    }
                }
            }
            let (a, o) = gain_and_offset(&self.params, imean, rsum / nvalid as f64)?;
            (albedo, offset) = (a, o);
            let inv = 1.0 / albedo;
            let mut ss = 0.0;
            for k in 0..ncell {
                res[k] -= (icell[k] - offset) * inv;
                if !valid(k) {
                    // No data: the cell's row of G is zero in the matrix and in the rhs.
                    res[k] = 0.0;
                    lin[k] = 0.0;
                    continue;
                }
                ss += res[k] * res[k];
                // Target of the next linear solve: G u_next ≈ G u + r.
                lin[k] += res[k];
            }
            residual_rms = albedo * (ss / nvalid as f64).sqrt();
            if it == solves {
                break;
            }
            // rhs = Gᵀ (G u + r)
            rhs.iter_mut().for_each(|v| *v = 0.0);
            for r in 0..cr {
                for c in 0..cc {
                    let gv = lin[r * cc + c];
                    let base = r * cols + c;
                    rhs[base] += w[0] * gv;
                    rhs[base + 1] += w[1] * gv;
                    rhs[base + cols] += w[2] * gv;
                    rhs[base + cols + 1] += w[3] * gv;
                }
            }
            self.llt
                .solve_in_place(MatMut::from_column_major_slice_mut(rhs, n, 1));
            std::mem::swap(u, rhs);
        }
        if self.params.newton_iterations > 0 {
            let (a, r) = self.newton(u, icell, imean, extra)?;
            albedo = a;
            residual_rms = r;
        }
        let dx = f64::from(self.params.width) / cols as f64;
        if self.params.level {
            remove_plane(u, cols, rows);
        }
        let mean_u = u.iter().sum::<f64>() / u.len() as f64;
        let depth = f64::from(self.params.depth);
        let data: Vec<f32> = u
            .iter()
            .map(|&v| ((v - mean_u) * dx + depth) as f32)
            .collect();
        if data.iter().any(|v| !v.is_finite()) {
            return Err(SfsError::BadFrame("solution is not finite".to_string()));
        }
        Ok(SfsSolution {
            height: HeightField {
                cols,
                rows,
                dx: dx as f32,
                data,
            },
            albedo: albedo as f32,
            residual_rms: residual_rms as f32,
            offset: offset as f32,
        })
    }
}

/// Lower-triangle index pairs of the normal matrix, in the order [`values`] fills them.
fn pattern(cols: usize, rows: usize) -> Vec<Pair<usize, usize>> {
    let n = cols * rows;
    let mut out = Vec::with_capacity((cols - 1) * (rows - 1) * 10 + 2 * n * 3 + n);
    for r in 0..rows - 1 {
        for c in 0..cols - 1 {
            let idx = cell_pixels(cols, r, c);
            for i in 0..4 {
                for j in 0..4 {
                    if idx[i] >= idx[j] {
                        out.push(Pair {
                            row: idx[i],
                            col: idx[j],
                        });
                    }
                }
            }
        }
    }
    for_each_edge(cols, rows, |lo, hi| {
        out.push(Pair { row: lo, col: lo });
        out.push(Pair { row: hi, col: hi });
        out.push(Pair { row: hi, col: lo });
    });
    for i in 0..n {
        out.push(Pair { row: i, col: i });
    }
    out
}

/// Values of `Σ_cells w wᵀ + λ L + diag·I` in [`pattern`] order; `cell_w(k)` gives the
/// stencil weights of cell `k = r·(cols−1) + c`.
fn values(
    cols: usize,
    rows: usize,
    lambda: f64,
    diag: f64,
    cell_w: impl Fn(usize) -> [f64; 4],
    out: &mut Vec<f64>,
) {
    out.clear();
    for r in 0..rows - 1 {
        for c in 0..cols - 1 {
            let idx = cell_pixels(cols, r, c);
            let w = cell_w(r * (cols - 1) + c);
            for i in 0..4 {
                for j in 0..4 {
                    if idx[i] >= idx[j] {
                        out.push(w[i] * w[j]);
                    }
                }
            }
        }
    }
    for_each_edge(cols, rows, |_, _| {
        out.extend_from_slice(&[lambda, lambda, -lambda]);
    });
    out.extend(std::iter::repeat_n(diag, cols * rows));
}

/// Pixels (r,c), (r,c+1), (r+1,c), (r+1,c+1) of the cell with top-left pixel (r, c).
fn cell_pixels(cols: usize, r: usize, c: usize) -> [usize; 4] {
    let a = r * cols + c;
    [a, a + 1, a + cols, a + cols + 1]
}

/// Every horizontal and vertical neighbour pair `(lower index, higher index)`.
fn for_each_edge(cols: usize, rows: usize, mut f: impl FnMut(usize, usize)) {
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            if c + 1 < cols {
                f(i, i + 1);
            }
            if r + 1 < rows {
                f(i, i + cols);
            }
        }
    }
}

/// Reusable per-frame buffers for [`SfsSolver::solve_with`] (resized on first use).
#[derive(Debug, Clone, Default)]
pub struct SfsWorkspace {
    icell: Vec<f64>,
    u: Vec<f64>,
    rhs: Vec<f64>,
    res: Vec<f64>,
    lin: Vec<f64>,
    extra: NewtonBuffers,
}

/// Buffers of the full Gauss–Newton steps.
#[derive(Debug, Clone, Default)]
struct NewtonBuffers {
    res: Vec<f64>,
    rp: Vec<f64>,
    rq: Vec<f64>,
    grad: Vec<f64>,
    trial: Vec<f64>,
    vals: Vec<f64>,
}

impl SfsWorkspace {
    fn resize(&mut self, n: usize, ncell: usize) {
        self.icell.resize(ncell, 0.0);
        self.res.resize(ncell, 0.0);
        self.lin.resize(ncell, 0.0);
        self.u.resize(n, 0.0);
        self.rhs.resize(n, 0.0);
    }
}

impl SfsSolver {
    /// Albedo (given or calibrated) and data residuals `R(∇u) − I/ρ` with the derivatives
    /// `∂R/∂p`, `∂R/∂q` per cell; returns `(albedo, Σ r²)`.
    fn cell_terms(
        &self,
        u: &[f64],
        icell: &[f64],
        imean: f64,
        res: &mut [f64],
        rp: &mut [f64],
        rq: &mut [f64],
    ) -> Result<(f64, f64), SfsError> {
        let (cols, rows) = (self.cols, self.rows);
        let cc = cols - 1;
        let l = self.light;
        let mut rsum = 0.0;
        for r in 0..rows - 1 {
            for c in 0..cc {
                let k = r * cc + c;
                let (p, q) = cell_gradient(u, cols, r, c);
                let inv_n = 1.0 / (1.0 + p * p + q * q).sqrt();
                let refl = (l[2] - l[0] * p - l[1] * q) * inv_n;
                res[k] = refl;
                rp[k] = (-l[0] - refl * inv_n * p) * inv_n;
                rq[k] = (-l[1] - refl * inv_n * q) * inv_n;
                rsum += refl;
            }
        }
        let ncell = res.len() as f64;
        let (albedo, offset) = gain_and_offset(&self.params, imean, rsum / ncell)?;
        let inv = 1.0 / albedo;
        let mut ss = 0.0;
        for (rv, iv) in res.iter_mut().zip(icell) {
            *rv -= (iv - offset) * inv;
            ss += *rv * *rv;
        }
        Ok((albedo, ss))
    }

    /// `λ Σ_edges (u_i − u_j)² + d Σ u²`.
    fn prior_energy(&self, u: &[f64]) -> f64 {
        let lambda = f64::from(self.params.smoothness);
        let diag = EPSILON.max(f64::from(self.params.damping));
        let mut e = diag * u.iter().map(|v| v * v).sum::<f64>();
        for_each_edge(self.cols, self.rows, |a, b| {
            e += lambda * (u[a] - u[b]).powi(2);
        });
        e
    }

    /// Full Gauss–Newton steps (true Jacobian, numeric refactorisation on the stored symbolic
    /// factorisation, step halving when the objective does not drop). Returns the final
    /// `(albedo, residual RMS)`.
    fn newton(
        &self,
        u: &mut [f64],
        icell: &[f64],
        imean: f64,
        b: &mut NewtonBuffers,
    ) -> Result<(f64, f64), SfsError> {
        let (cols, rows) = (self.cols, self.rows);
        let n = cols * rows;
        let ncell = icell.len();
        let cc = cols - 1;
        let lambda = f64::from(self.params.smoothness);
        let diag = EPSILON.max(f64::from(self.params.damping));
        b.res.resize(ncell, 0.0);
        b.rp.resize(ncell, 0.0);
        b.rq.resize(ncell, 0.0);
        b.grad.resize(n, 0.0);
        b.trial.resize(n, 0.0);
        let (mut albedo, mut ss) =
            self.cell_terms(u, icell, imean, &mut b.res, &mut b.rp, &mut b.rq)?;
        let mut energy = ss + self.prior_energy(u);
        for _ in 0..self.params.newton_iterations {
            // grad = Jᵀ r + λ L u + d u
            for (g, &v) in b.grad.iter_mut().zip(u.iter()) {
                *g = diag * v;
            }
            for r in 0..rows - 1 {
                for c in 0..cc {
                    let k = r * cc + c;
                    let w = dir_weights(b.rp[k], b.rq[k]);
                    let idx = cell_pixels(cols, r, c);
                    for i in 0..4 {
                        b.grad[idx[i]] += w[i] * b.res[k];
                    }
                }
            }
            for_each_edge(cols, rows, |a, bb| {
                let d = lambda * (u[a] - u[bb]);
                b.grad[a] += d;
                b.grad[bb] -= d;
            });
            let (rp, rq) = (&b.rp, &b.rq);
            values(
                cols,
                rows,
                lambda,
                diag,
                |k| dir_weights(rp[k], rq[k]),
                &mut b.vals,
            );
            let mat =
                SparseColMat::new_from_argsort(self.structure.clone(), &self.argsort, &b.vals)
                    .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
            let llt = Llt::try_new_with_symbolic(self.symbolic.clone(), mat.as_ref(), Side::Lower)
                .map_err(|e| SfsError::Factorisation(format!("{e:?}")))?;
            // Step δ = −H⁻¹ grad, stored in grad.
            b.grad.iter_mut().for_each(|g| *g = -*g);
            llt.solve_in_place(MatMut::from_column_major_slice_mut(&mut b.grad, n, 1));
            let mut t = 1.0;
            let mut accepted = false;
            for _ in 0..4 {
                for ((tv, &uv), &d) in b.trial.iter_mut().zip(u.iter()).zip(&b.grad) {
                    *tv = uv + t * d;
                }
                let (a2, ss2) =
                    self.cell_terms(&b.trial, icell, imean, &mut b.res, &mut b.rp, &mut b.rq)?;
                let e2 = ss2 + self.prior_energy(&b.trial);
                if e2 < energy {
                    u.copy_from_slice(&b.trial);
                    (albedo, ss, energy) = (a2, ss2, e2);
                    accepted = true;
                    break;
                }
                t *= 0.5;
            }
            if !accepted {
                // Restore the terms of the current iterate and stop.
                let (a2, ss2) =
                    self.cell_terms(u, icell, imean, &mut b.res, &mut b.rp, &mut b.rq)?;
                (albedo, ss) = (a2, ss2);
                break;
            }
        }
        Ok((albedo, albedo * (ss / ncell as f64).sqrt()))
    }
}

/// The gain and the offset of the data term `I − a ≈ offset + ρ·R(∇u)` for the frame's mean
/// intensity `imean` (ambient removed) and mean reflectance `rmean`: calibrated, the albedo
/// `imean / rmean` and no offset; given, that albedo and the offset `imean − ρ·rmean`. Either
/// way the data term's mean residual is zero, so the mean brightness never drives a frame-wide
/// ramp: a given albedo that does not fit the frames' mean (an ambient term, a body under a
/// sheen) sets the waves' amplitude and leaves the mean to the offset (issue 36: the true body
/// albedo given on camera-like frames made ramps of 17–35σ).
fn gain_and_offset(p: &SfsParams, imean: f64, rmean: f64) -> Result<(f64, f64), SfsError> {
    match p.albedo {
        Some(a) => {
            let a = f64::from(a);
            Ok((a, p.offset.map_or(imean - a * rmean, f64::from)))
        }
        None => {
            if rmean <= 1e-9 {
                return Err(SfsError::BadFrame(
                    "surface turned away from the light; albedo cannot be calibrated".to_string(),
                ));
            }
            Ok((imean / rmean, 0.0))
        }
    }
}

/// Gradient `(p, q)` (y up) of `u` at the centre of the 2×2 cell with top-left pixel (r, c).
fn cell_gradient(u: &[f64], cols: usize, r: usize, c: usize) -> (f64, f64) {
    let a = u[r * cols + c];
    let b = u[r * cols + c + 1];
    let d = u[(r + 1) * cols + c];
    let e = u[(r + 1) * cols + c + 1];
    (0.5 * ((b - a) + (e - d)), 0.5 * ((a - d) + (b - e)))
}

fn validate(p: &SfsParams) -> Result<(), SfsError> {
    let bad = |m: String| Err(SfsError::InvalidParams(m));
    if !(p.light.slant_deg.is_finite() && (0.0..89.0).contains(&p.light.slant_deg)) {
        return bad(format!(
            "light slant {}° must be in [0°, 89°) (the light must be above the surface)",
            p.light.slant_deg
        ));
    }
    if !p.light.tilt_deg.is_finite() {
        return bad(format!("light tilt {} is not finite", p.light.tilt_deg));
    }
    if !(p.smoothness.is_finite() && p.smoothness > 0.0) {
        return bad(format!("smoothness {} must be positive", p.smoothness));
    }
    if !(p.width.is_finite() && p.width > 0.0) {
        return bad(format!("width {} must be positive", p.width));
    }
    if !(p.damping.is_finite() && p.damping >= 0.0) {
        return bad(format!("damping {} must be zero or positive", p.damping));
    }
    if !p.depth.is_finite() {
        return bad(format!("depth {} is not finite", p.depth));
    }
    if !AMBIENT_RANGE.contains(&p.ambient) {
        return bad(format!(
            "ambient {} is outside {}..={}",
            p.ambient,
            AMBIENT_RANGE.start(),
            AMBIENT_RANGE.end()
        ));
    }
    if let Some(a) = p.albedo
        && !ALBEDO_RANGE.contains(&a)
    {
        return bad(format!(
            "albedo {a} is outside {}..={}",
            ALBEDO_RANGE.start(),
            ALBEDO_RANGE.end()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::remove_plane;

    #[test]
    fn the_best_fit_plane_is_removed_and_the_mean_kept() {
        let (cols, rows) = (30, 20);
        let wave = |c: usize, r: usize| (0.7 * c as f64).sin() * (0.9 * r as f64).cos();
        let mut u: Vec<f64> = (0..rows * cols)
            .map(|k| {
                let (c, r) = (k % cols, k / cols);
                5.0 + 0.3 * c as f64 - 0.2 * r as f64 + wave(c, r)
            })
            .collect();
        let mean_before = u.iter().sum::<f64>() / u.len() as f64;
        remove_plane(&mut u, cols, rows);
        let mean_after = u.iter().sum::<f64>() / u.len() as f64;
        assert!((mean_after - mean_before).abs() < 1e-9);
        // What is left is the wave about the mean, up to the wave's own (small) plane part.
        let worst = (0..rows * cols)
            .map(|k| (u[k] - mean_after - wave(k % cols, k / cols)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.1, "worst {worst}");
        let mut plane: Vec<f64> = (0..rows * cols).map(|k| (k % cols) as f64).collect();
        remove_plane(&mut plane, cols, rows);
        let m = plane.iter().sum::<f64>() / plane.len() as f64;
        assert!(plane.iter().all(|v| (v - m).abs() < 1e-9));
    }

    use super::*;
    use crate::height::render_lambertian;

    #[test]
    fn an_albedo_above_one_is_never_accepted_silently() {
        for ok in [0.01, 0.5, 1.0] {
            assert_eq!(albedo_warning(ok, "x"), None, "{ok}");
        }
        for bad in [1.0001, 4.9, f32::NAN, f32::INFINITY] {
            let w = albedo_warning(bad, "the light estimate").expect("a warning");
            assert!(
                w.contains("the light estimate") && w.contains("above 1"),
                "{w}"
            );
        }
    }

    #[test]
    fn flat_frame_gives_flat_surface_at_depth() {
        let params = SfsParams {
            depth: 0.25,
            ..SfsParams::default()
        };
        let s = SfsSolver::new(12, 9, &params).unwrap();
        let sol = s.solve_detailed(&Frame::filled(12, 9, 0.5)).unwrap();
        assert!(sol.height.data.iter().all(|&z| (z - 0.25).abs() < 1e-6));
        let expected_albedo = 0.5 / 45f32.to_radians().cos();
        assert!((sol.albedo - expected_albedo).abs() < 1e-4);
        assert!((sol.height.dx - 1.0 / 12.0).abs() < 1e-7);
    }

    #[test]
    fn recovers_a_wave_along_the_light_tilt() {
        // A wave travelling along the light's tilt is fully observed by linear SfS.
        let light = Light::new(45.0, 7f32.atan2(12.0).to_degrees());
        let (c, r) = (48, 40);
        let dx = 1.0 / c as f32;
        let gt = HeightField::from_fn(c, r, dx, |x, y| 0.1 + 0.004 * (12.0 * x + 7.0 * y).sin());
        let img = render_lambertian(&gt, &light, 0.8);
        let params = SfsParams {
            light,
            ..SfsParams::default()
        };
        let sol = SfsSolver::new(c, r, &params)
            .unwrap()
            .solve_detailed(&img)
            .unwrap();
        let z = &sol.height;
        let (gm, zm) = (gt.mean(), z.mean());
        let mut err = 0.0;
        let mut var = 0.0;
        for (a, b) in gt.data.iter().zip(&z.data) {
            err += ((a - gm) - (b - zm)).powi(2);
            var += (a - gm).powi(2);
        }
        let rel = (err / var).sqrt();
        assert!(rel < 0.2, "relative error {rel}");
        assert!((zm - 0.1).abs() < 1e-5);
        assert!((sol.albedo - 0.8).abs() < 0.01, "albedo {}", sol.albedo);
    }

    #[test]
    fn errors_name_the_problem() {
        let e = SfsSolver::new(2, 10, &SfsParams::default()).unwrap_err();
        assert!(e.to_string().contains("2×10"), "{e}");
        let s = SfsSolver::new(5, 4, &SfsParams::default()).unwrap();
        let e = s.solve(&Frame::filled(4, 5, 0.5)).unwrap_err();
        assert!(
            e.to_string().contains("4×5") && e.to_string().contains("5×4"),
            "{e}"
        );
        let e = s.solve(&Frame::filled(5, 4, 0.0)).unwrap_err();
        assert!(e.to_string().contains("dark"), "{e}");
        let bad = SfsParams {
            light: Light::new(95.0, 0.0),
            ..SfsParams::default()
        };
        let e = SfsSolver::new(5, 5, &bad).unwrap_err();
        assert!(e.to_string().contains("slant"), "{e}");
        let bad = SfsParams {
            smoothness: 0.0,
            ..SfsParams::default()
        };
        assert!(
            SfsSolver::new(5, 5, &bad)
                .unwrap_err()
                .to_string()
                .contains("smoothness")
        );
    }

    #[test]
    fn masked_pixels_are_missing_data_not_flat_water() {
        use crate::{HeightField, Light, SfsParams, SfsSolver, render_lambertian};
        let (cols, rows) = (60, 48);
        let dx = 1.0 / cols as f32;
        let truth = HeightField::from_fn(cols, rows, dx, |x, y| {
            0.1 + 0.004 * (14.0 * x + 5.0 * y).sin()
        });
        let light = Light::new(40.0, 15.0);
        let clean = render_lambertian(&truth, &light, 0.8);
        // The right quarter is unseen: the rectification fills it with a constant.
        let valid: Vec<bool> = (0..cols * rows).map(|k| k % cols < 45).collect();
        let mut filled = clean.clone();
        for (v, ok) in filled.data.iter_mut().zip(&valid) {
            if !ok {
                *v = 0.5;
            }
        }
        let params = SfsParams {
            light,
            ..SfsParams::default()
        };
        let error_on_valid = |h: &HeightField| {
            let seen: Vec<(f64, f64)> = (0..cols * rows)
                .filter(|&k| valid[k])
                .map(|k| (f64::from(h.data[k]), f64::from(truth.data[k])))
                .collect();
            let n = seen.len() as f64;
            let ma = seen.iter().map(|p| p.0).sum::<f64>() / n;
            let mb = seen.iter().map(|p| p.1).sum::<f64>() / n;
            let e: f64 = seen.iter().map(|p| (p.0 - ma - (p.1 - mb)).powi(2)).sum();
            let s: f64 = seen.iter().map(|p| (p.1 - mb).powi(2)).sum();
            (e / s).sqrt()
        };
        let full = SfsSolver::new(cols, rows, &params).unwrap();
        let masked = SfsSolver::with_mask(cols, rows, &params, &valid).unwrap();
        let reference = error_on_valid(&full.solve(&clean).unwrap());
        let with_mask = error_on_valid(&masked.solve(&filled).unwrap());
        let as_flat = error_on_valid(&full.solve(&filled).unwrap());
        // The reference: the seen part solved on its own (a frame cropped to it).
        let crop_cols = 45;
        let cropped = crate::Frame {
            width: crop_cols,
            height: rows,
            data: (0..crop_cols * rows)
                .map(|k| clean.data[(k / crop_cols) * cols + k % crop_cols])
                .collect(),
        };
        let crop_solver = SfsSolver::new(crop_cols, rows, &params).unwrap();
        let crop_h = crop_solver.solve(&cropped).unwrap();
        let mut padded = truth.clone();
        for k in 0..crop_cols * rows {
            padded.data[(k / crop_cols) * cols + k % crop_cols] = crop_h.data[k];
        }
        let cropped_error = error_on_valid(&padded);
        eprintln!("clean {reference} cropped {cropped_error} masked {with_mask} flat {as_flat}");
        assert!(
            with_mask < cropped_error + 0.03,
            "masked {with_mask} vs cropped {cropped_error}"
        );
        assert!(
            as_flat > with_mask + 0.1,
            "flat fill {as_flat} vs masked {with_mask}"
        );
        assert!(SfsSolver::with_mask(cols, rows, &params, &valid[1..]).is_err());
    }
}
