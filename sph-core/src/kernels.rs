//! SPH smoothing kernels (paper eqs. 1, 8, 9).
//!
//! **Length convention.** Every kernel here is parameterised by its *support radius* `h`: the
//! kernel is exactly zero for `r >= h`. The paper's "smooth radius h" is this support radius.
//! fluidrec follows SPlisHSPlasH and samples fluid at a particle spacing of `h / 2`, so a
//! particle inside the fluid has about 33 neighbours (the 4/3·π·2³ lattice sites in the
//! support sphere).

use crate::math::{Real, Vec3};
use std::f32::consts::PI;

/// The normalised cubic spline (Monaghan 1992) with compact support `h`, in 3D.
///
/// `W(r) = k·(6q³ − 6q² + 1)` for `q = r/h ≤ ½`, `W(r) = 2k·(1 − q)³` for `½ < q ≤ 1`, `0`
/// beyond, with `k = 8 / (π h³)`, so that `∫ W dV = 1`. Used for density, for the boundary
/// pseudo-masses and as the target-particle kernel of the guiding forces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicSpline {
    h: Real,
    inv_h: Real,
    k: Real,
    l: Real,
}

impl CubicSpline {
    /// A cubic spline with support radius `h`.
    ///
    /// # Panics
    /// Panics if `h` is not finite and positive (parameter structs validate it first).
    pub fn new(h: Real) -> Self {
        assert!(h.is_finite() && h > 0.0, "support radius must be > 0");
        let h3 = h * h * h;
        Self {
            h,
            inv_h: 1.0 / h,
            k: 8.0 / (PI * h3),
            l: 48.0 / (PI * h3),
        }
    }

    /// The support radius.
    pub fn support_radius(&self) -> Real {
        self.h
    }

    /// `W(r)` for a distance `r ≥ 0`.
    #[inline]
    pub fn value(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        if q <= 0.5 {
            let q2 = q * q;
            self.k * (6.0 * q2 * q - 6.0 * q2 + 1.0)
        } else if q <= 1.0 {
            let f = 1.0 - q;
            self.k * 2.0 * f * f * f
        } else {
            0.0
        }
    }

    /// `∇W(x)` for the separation vector `x = x_i − x_j` (zero at `x = 0`).
    #[inline]
    pub fn gradient(&self, x: &Vec3) -> Vec3 {
        self.gradient_at(x, x.norm())
    }

    /// `(W(r), ∇W(x))` for `x` with its length `r = |x|` already known (one square root for
    /// both; the same values as [`Self::value`] and [`Self::gradient`]).
    #[inline]
    pub fn value_and_gradient(&self, x: &Vec3, r: Real) -> (Real, Vec3) {
        (self.value(r), self.gradient_at(x, r))
    }

    #[inline]
    fn gradient_at(&self, x: &Vec3, r: Real) -> Vec3 {
        let q = r * self.inv_h;
        if r <= 1.0e-9 || q > 1.0 {
            return Vec3::zeros();
        }
        let grad_q = x * (self.inv_h / r);
        let dw = if q <= 0.5 {
            self.l * q * (3.0 * q - 2.0)
        } else {
            let f = 1.0 - q;
            -self.l * f * f
        };
        grad_q * dw
    }
}

/// The gradient of the spiky kernel (Müller et al. 2003), support `h`, used for the pressure
/// force of eq. 8. Its gradient does not vanish at `r → 0`, which keeps particles from clumping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spiky {
    h: Real,
    c: Real,
}

impl Spiky {
    /// A spiky kernel with support radius `h`.
    ///
    /// # Panics
    /// Panics if `h` is not finite and positive.
    pub fn new(h: Real) -> Self {
        assert!(h.is_finite() && h > 0.0, "support radius must be > 0");
        Self {
            h,
            c: 15.0 / (PI * h.powi(6)),
        }
    }

    /// `W(r) = 15/(π h⁶)·(h − r)³` (normalised; mostly useful for tests).
    #[inline]
    pub fn value(&self, r: Real) -> Real {
        if r >= self.h {
            0.0
        } else {
            let f = self.h - r;
            self.c * f * f * f
        }
    }

    /// `∇W(x) = −45/(π h⁶)·(h − r)²·x/r` for `x = x_i − x_j` (zero at `x = 0`).
    #[inline]
    pub fn gradient(&self, x: &Vec3) -> Vec3 {
        let r = x.norm();
        if r <= 1.0e-9 || r >= self.h {
            return Vec3::zeros();
        }
        let f = self.h - r;
        x * (-3.0 * self.c * f * f / r)
    }
}

/// The Laplacian of the viscosity kernel (Müller et al. 2003), support `h`, used for eq. 9:
/// `∇²W(r) = 45/(π h⁶)·(h − r)`, positive inside the support.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViscosityLaplacian {
    h: Real,
    c: Real,
}

impl ViscosityLaplacian {
    /// A viscosity kernel with support radius `h`.
    ///
    /// # Panics
    /// Panics if `h` is not finite and positive.
    pub fn new(h: Real) -> Self {
        assert!(h.is_finite() && h > 0.0, "support radius must be > 0");
        Self {
            h,
            c: 45.0 / (PI * h.powi(6)),
        }
    }

    /// `∇²W(r)` for a distance `r ≥ 0`.
    #[inline]
    pub fn value(&self, r: Real) -> Real {
        if r >= self.h {
            0.0
        } else {
            self.c * (self.h - r)
        }
    }
}

/// The three kernels of one simulation, all with the same support radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kernels {
    /// Density and target-particle kernel.
    pub cubic: CubicSpline,
    /// Pressure-gradient kernel.
    pub spiky: Spiky,
    /// Viscosity Laplacian.
    pub viscosity: ViscosityLaplacian,
}

impl Kernels {
    /// All three kernels for support radius `h`.
    pub fn new(h: Real) -> Self {
        Self {
            cubic: CubicSpline::new(h),
            spiky: Spiky::new(h),
            viscosity: ViscosityLaplacian::new(h),
        }
    }
}

/// `Σ W(x_lattice)` over a simple cubic lattice of the given spacing, centred on a site: the
/// number density a fully surrounded particle sees. `1 / (spacing³ · lattice_sum)` is the
/// factor by which the continuous normalisation differs from the discrete one.
pub fn cubic_lattice_sum(kernel: &CubicSpline, spacing: Real) -> Real {
    let n = (kernel.support_radius() / spacing).ceil() as i32;
    let mut sum = 0.0;
    for i in -n..=n {
        for j in -n..=n {
            for k in -n..=n {
                let x = Vec3::new(i as Real, j as Real, k as Real) * spacing;
                sum += kernel.value(x.norm());
            }
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Midpoint-rule quadrature of a radial function over the ball of radius `h`.
    fn integrate_radial(h: Real, f: impl Fn(Real) -> Real) -> f64 {
        let n = 4000;
        let dr = h as f64 / n as f64;
        (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                4.0 * std::f64::consts::PI * r * r * f(r as Real) as f64 * dr
            })
            .sum()
    }

    proptest! {
        #[test]
        fn cubic_spline_is_normalised(h in 0.001f32..10.0) {
            let k = CubicSpline::new(h);
            let integral = integrate_radial(h, |r| k.value(r));
            prop_assert!((integral - 1.0).abs() < 1e-3, "integral {integral}");
        }

        #[test]
        fn spiky_is_normalised(h in 0.001f32..10.0) {
            let k = Spiky::new(h);
            let integral = integrate_radial(h, |r| k.value(r));
            prop_assert!((integral - 1.0).abs() < 1e-3, "integral {integral}");
        }

        #[test]
        fn kernels_are_non_negative_with_compact_support(h in 0.001f32..10.0, q in 0.0f32..3.0) {
            let r = q * h;
            let ks = Kernels::new(h);
            prop_assert!(ks.cubic.value(r) >= 0.0);
            prop_assert!(ks.spiky.value(r) >= 0.0);
            prop_assert!(ks.viscosity.value(r) >= 0.0);
            if q >= 1.0 {
                prop_assert_eq!(ks.cubic.value(r), 0.0);
                prop_assert_eq!(ks.spiky.value(r), 0.0);
                prop_assert_eq!(ks.viscosity.value(r), 0.0);
                let x = Vec3::new(r, 0.0, 0.0);
                prop_assert_eq!(ks.cubic.gradient(&x), Vec3::zeros());
                prop_assert_eq!(ks.spiky.gradient(&x), Vec3::zeros());
            }
        }

        #[test]
        fn gradients_are_antisymmetric_and_point_inward(
            h in 0.01f32..5.0,
            x in -1.0f32..1.0, y in -1.0f32..1.0, z in -1.0f32..1.0,
        ) {
            let ks = Kernels::new(h);
            let d = Vec3::new(x, y, z) * h;
            for g in [|k: &Kernels, d: &Vec3| k.cubic.gradient(d), |k: &Kernels, d: &Vec3| k.spiky.gradient(d)] {
                let a = g(&ks, &d);
                let b = g(&ks, &(-d));
                prop_assert!((a + b).norm() <= 1e-5 * a.norm().max(1e-12));
                // W decreases with distance, so ∇W points back toward the origin.
                prop_assert!(a.dot(&d) <= 1e-6 * a.norm() * d.norm());
            }
        }

        #[test]
        fn value_and_gradient_equal_the_separate_calls(x in -0.3f32..0.3, y in -0.3f32..0.3, z in -0.3f32..0.3) {
            let k = CubicSpline::new(0.2);
            let v = Vec3::new(x, y, z);
            let (w, g) = k.value_and_gradient(&v, v.norm());
            prop_assert_eq!(w, k.value(v.norm()));
            prop_assert_eq!(g, k.gradient(&v));
        }

        #[test]
        fn cubic_gradient_matches_finite_difference(h in 0.1f32..2.0, q in 0.05f32..0.95) {
            let k = CubicSpline::new(h);
            let r = q * h;
            let eps = 1e-3 * h;
            let fd = (k.value(r + eps) - k.value(r - eps)) / (2.0 * eps);
            let g = k.gradient(&Vec3::new(r, 0.0, 0.0)).x;
            prop_assert!((fd - g).abs() <= 2e-2 * g.abs().max(k.value(0.0) / h), "fd {fd} analytic {g}");
        }
    }

    #[test]
    fn lattice_sum_is_close_to_continuous_normalisation() {
        let k = CubicSpline::new(0.1);
        let s = cubic_lattice_sum(&k, 0.05) * 0.05f32.powi(3);
        assert!((s - 1.0).abs() < 0.05, "lattice sum · spacing³ = {s}");
    }
}
