//! Parameters of the Horn–Schunck solver.

use crate::FlowError;

/// The smallest width and height, in pixels, that any pyramid level may have.
pub const MIN_LEVEL_SIZE: usize = 8;

/// The smaller side, in pixels, that [`HornSchunckParams::for_size`] keeps the coarsest level
/// of large frames at (CIF's 288 rows halved three times: 36).
pub const COARSEST_LEVEL_SIZE: usize = 32;

/// Parameters of [`horn_schunck`](crate::horn_schunck).
///
/// The defaults reach an average endpoint error below 0.02 px on textured 352×288 frames
/// moving by up to ~10 pixels (see the crate's scenario tests) in about 20 ms.
#[derive(Debug, Clone, PartialEq)]
pub struct HornSchunckParams {
    /// Smoothness weight α of the Horn–Schunck energy
    /// `∑ (Ex·u + Ey·v + Et)² + α² (|∇u|² + |∇v|²)`, for intensities normalised to `[0, 1]`:
    /// both frames are mapped jointly (by the same affine map) to that range first, so α does
    /// not depend on the units of the input. Larger is smoother. Default `0.06`
    /// (≈ 15 on a 0–255 scale; the IPOL reference uses 7 there).
    pub alpha: f32,
    /// Convergence tolerance in pixels: the SOR iterations of a warp stop once the root mean
    /// square change of the flow vectors in one sweep drops below it. Default `1e-3`.
    pub tolerance: f32,
    /// Cap on the SOR sweeps per warp (per pyramid level). Default `50`.
    pub max_iterations: usize,
    /// Number of pyramid levels, `1` for the single-scale solver. Every level must be at least
    /// [`MIN_LEVEL_SIZE`] pixels wide and high. Default `4` (352×288 → 44×36 at the coarsest,
    /// enough for displacements of ~10 px).
    pub levels: usize,
    /// Size ratio between consecutive pyramid levels, in `(0, 1)`. Before subsampling, each level
    /// is smoothed by a Gaussian of σ = 0.6·√(1/zoom² − 1) px (≈ 1.04 px for 0.5). Default `0.5`.
    pub zoom: f32,
    /// Warps per pyramid level: each one re-warps the second frame by the current flow and
    /// re-linearises the data term around it. `1` is classic Horn–Schunck at that level.
    /// Default `2`.
    pub warps: usize,
    /// Over-relaxation factor ω of the SOR sweeps, in `(0, 2)`; `1` is Gauss–Seidel.
    /// Default `1.6`: on textured frames it reaches the accuracy of the IPOL reference's 1.9
    /// in about half the sweeps.
    pub sor_omega: f32,
    /// Standard deviation, in pixels, of the Gaussian applied to both frames before anything
    /// else; `0` disables it. Default `1.0` (the IPOL reference uses 0.8); it damps the
    /// finest texture, where bicubic warping is least accurate.
    pub presmoothing_sigma: f32,
    /// Run the sweeps, warps and filters on the rayon thread pool. The result is bit-for-bit the
    /// same as with `false` (the red-black ordering does not depend on the schedule).
    /// Default `true`.
    pub parallel: bool,
}

impl Default for HornSchunckParams {
    fn default() -> Self {
        Self {
            alpha: 0.06,
            tolerance: 1e-3,
            max_iterations: 50,
            levels: 4,
            zoom: 0.5,
            warps: 2,
            sor_omega: 1.6,
            presmoothing_sigma: 1.0,
            parallel: true,
        }
    }
}

impl HornSchunckParams {
    /// The defaults for `cols × rows` frames: as many pyramid levels (halving the size each)
    /// as keep the coarsest at [`MIN_LEVEL_SIZE`] pixels or more, up to the default 4, and
    /// beyond 4 while the coarsest keeps [`COARSEST_LEVEL_SIZE`] pixels (the size CIF frames
    /// reach with 4): a finer camera sees the same motion as more pixels per frame, and each
    /// level doubles the displacement the pyramid can follow. Serial sweeps, so that many
    /// frame pairs can run side by side ([`crate::flow_sequence`]).
    pub fn for_size(cols: usize, rows: usize) -> Self {
        let side = cols.min(rows);
        let mut levels = 1;
        while side >> levels >= MIN_LEVEL_SIZE
            && (levels < 4 || side >> levels >= COARSEST_LEVEL_SIZE)
        {
            levels += 1;
        }
        Self {
            levels,
            parallel: false,
            ..Self::default()
        }
    }

    /// The classic single-scale solver: one level and one linearisation (no warping), with the
    /// other parameters at their defaults.
    pub fn single_scale() -> Self {
        Self {
            levels: 1,
            warps: 1,
            ..Self::default()
        }
    }

    /// Checks every field's range.
    ///
    /// # Errors
    /// [`FlowError::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<(), FlowError> {
        let bad =
            |name: &'static str, reason: String| Err(FlowError::InvalidParameter { name, reason });
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return bad(
                "alpha",
                format!("must be finite and positive, got {}", self.alpha),
            );
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad(
                "tolerance",
                format!("must be finite and non-negative, got {}", self.tolerance),
            );
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "must be at least 1".into());
        }
        if self.levels == 0 {
            return bad("levels", "must be at least 1".into());
        }
        if !(self.zoom > 0.0 && self.zoom < 1.0) {
            return bad("zoom", format!("must lie in (0, 1), got {}", self.zoom));
        }
        if self.warps == 0 {
            return bad("warps", "must be at least 1".into());
        }
        if !(self.sor_omega > 0.0 && self.sor_omega < 2.0) {
            return bad(
                "sor_omega",
                format!("must lie in (0, 2), got {}", self.sor_omega),
            );
        }
        if !(self.presmoothing_sigma.is_finite() && self.presmoothing_sigma >= 0.0) {
            return bad(
                "presmoothing_sigma",
                format!(
                    "must be finite and non-negative, got {}",
                    self.presmoothing_sigma
                ),
            );
        }
        Ok(())
    }

    /// The `(width, height)` of every pyramid level for a `width × height` frame, finest first.
    ///
    /// # Errors
    /// [`FlowError::InvalidParameter`] for invalid parameters and [`FlowError::TooSmall`] if a
    /// level would be smaller than [`MIN_LEVEL_SIZE`] in either direction.
    pub fn level_sizes(
        &self,
        width: usize,
        height: usize,
    ) -> Result<Vec<(usize, usize)>, FlowError> {
        self.validate()?;
        let mut sizes = vec![(width, height)];
        let (mut w, mut h) = (width, height);
        for _ in 1..self.levels.min(64) {
            w = zoomed_size(w, self.zoom);
            h = zoomed_size(h, self.zoom);
            sizes.push((w, h));
        }
        let &(cw, ch) = sizes.last().unwrap_or(&(width, height));
        if self.levels > 64 || cw < MIN_LEVEL_SIZE || ch < MIN_LEVEL_SIZE {
            return Err(FlowError::TooSmall {
                width,
                height,
                levels: self.levels,
                zoom: self.zoom,
                coarsest_width: if self.levels > 64 { 0 } else { cw },
                coarsest_height: if self.levels > 64 { 0 } else { ch },
                min_size: MIN_LEVEL_SIZE,
            });
        }
        Ok(sizes)
    }
}

/// Side length of the next coarser level: `round(n · zoom)`, at least 1.
pub(crate) fn zoomed_size(n: usize, zoom: f32) -> usize {
    ((n as f64 * f64::from(zoom)).round() as usize).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn for_size_gives_a_valid_pyramid_for_every_frame_size() {
        for (w, h) in [
            (8, 8),
            (15, 9),
            (16, 16),
            (88, 72),
            (176, 144),
            (352, 288),
            (4000, 9),
        ] {
            let p = HornSchunckParams::for_size(w, h);
            assert!(p.levels >= 1 && p.levels <= 4);
            assert!(p.level_sizes(w, h).is_ok(), "{w}×{h}: {} levels", p.levels);
        }
        assert_eq!(HornSchunckParams::for_size(352, 288).levels, 4);
        assert_eq!(HornSchunckParams::for_size(20, 20).levels, 2);
    }
}
