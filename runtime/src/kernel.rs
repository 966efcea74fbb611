//! The cubic spline SPH kernel (Monaghan 1992) in three dimensions.
//!
//! With support radius `r` and `q = |x| / r`:
//!
//! ```text
//! W(q) = σ (6q³ − 6q² + 1)      for 0 ≤ q ≤ ½
//!        σ 2 (1 − q)³           for ½ < q ≤ 1
//!        0                      otherwise,      σ = 8 / (π r³)
//! ```
//!
//! normalized so that `∫ W dx = 1`, as in SPlisHSPlasH's `CubicKernel`. The gradient is
//! `∇W(x) = g(|x|) x` with the scalar `g` of [`CubicSpline::gradient_factor`] (thesis Sect. 6.7).

/// The cubic spline kernel for one support radius.
///
/// ```
/// use seam_runtime::kernel::CubicSpline;
/// let w = CubicSpline::new(0.1);
/// assert!((w.value(0.0) - 8.0 / (std::f64::consts::PI * 1e-3)).abs() < 1e-9);
/// assert_eq!(w.value(0.1), 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicSpline {
    radius: f64,
    inv_radius: f64,
    sigma: f64,
}

impl CubicSpline {
    /// The kernel with support radius `radius` (> 0).
    pub fn new(radius: f64) -> CubicSpline {
        CubicSpline {
            radius,
            inv_radius: 1.0 / radius,
            sigma: 8.0 / (std::f64::consts::PI * radius * radius * radius),
        }
    }

    /// The support radius.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// `W` at distance `d ≥ 0`.
    #[inline]
    pub fn value(&self, d: f64) -> f64 {
        let q = d * self.inv_radius;
        if q <= 0.5 {
            self.sigma * (6.0 * q * q * (q - 1.0) + 1.0)
        } else if q <= 1.0 {
            let u = 1.0 - q;
            self.sigma * 2.0 * u * u * u
        } else {
            0.0
        }
    }

    /// `g(d)` such that `∇W(x) = g(|x|) x` (zero at the centre and outside the support).
    #[inline]
    pub fn gradient_factor(&self, d: f64) -> f64 {
        let q = d * self.inv_radius;
        if d <= 1e-12 * self.radius || q > 1.0 {
            return 0.0;
        }
        // dW/dd divided by d.
        let dw = if q <= 0.5 {
            self.sigma * self.inv_radius * (18.0 * q * q - 12.0 * q)
        } else {
            let u = 1.0 - q;
            -self.sigma * self.inv_radius * 6.0 * u * u
        };
        dw / d
    }
}

/// A radial SPH kernel: `W(d)` and the scalar `g(d)` with `∇W(x) = x · g(‖x‖)` (Sect. 6.7),
/// evaluated directly ([`CubicSpline`]) or through lookup tables ([`KernelTable`]); the solver
/// is generic over it, so the choice costs no dispatch in its pair loop.
pub trait Kernel: Sync {
    /// `W(d)`.
    fn value(&self, d: f64) -> f64;
    /// `g(d)`, so that `∇W(x) = x · g(‖x‖)`.
    fn gradient_factor(&self, d: f64) -> f64;
}

impl Kernel for CubicSpline {
    #[inline(always)]
    fn value(&self, d: f64) -> f64 {
        CubicSpline::value(self, d)
    }
    #[inline(always)]
    fn gradient_factor(&self, d: f64) -> f64 {
        CubicSpline::gradient_factor(self, d)
    }
}

impl Kernel for KernelTable {
    #[inline(always)]
    fn value(&self, d: f64) -> f64 {
        KernelTable::value(self, d)
    }
    #[inline(always)]
    fn gradient_factor(&self, d: f64) -> f64 {
        KernelTable::gradient_factor(self, d)
    }
}

/// The cubic spline through lookup tables (thesis Sect. 6.7): `W` and the scalar `g` of
/// `∇W(x) = g(|x|) x`, sampled regularly in the distance and linearly interpolated, so a kernel
/// gradient costs one table lookup and one multiplication with `x`.
///
/// ```
/// use seam_runtime::kernel::{CubicSpline, KernelTable};
/// let w = CubicSpline::new(0.1);
/// let t = KernelTable::new(w, 1000);
/// let d = 0.0371;
/// assert!((t.value(d) - w.value(d)).abs() < 1e-5 * w.value(0.0));
/// assert!((t.gradient_factor(d) - w.gradient_factor(d)).abs() < 1e-4 * w.gradient_factor(d).abs());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct KernelTable {
    kernel: CubicSpline,
    inv_step: f64,
    w: Vec<f64>,
    g: Vec<f64>,
}

impl KernelTable {
    /// Tables of `samples` intervals (at least 2) over `[0, r]`.
    pub fn new(kernel: CubicSpline, samples: usize) -> KernelTable {
        let n = samples.max(2);
        let step = kernel.radius() / n as f64;
        // One sample past the support (zero) so that `d = r` interpolates without a branch.
        let w = (0..=n + 1).map(|i| kernel.value(i as f64 * step)).collect();
        // g is finite at 0 (its limit −12σ/r² from the inner piece); sample it there.
        let g = (0..=n + 1)
            .map(|i| {
                if i == 0 {
                    kernel.gradient_factor(1e-9 * kernel.radius())
                } else {
                    kernel.gradient_factor(i as f64 * step)
                }
            })
            .collect();
        KernelTable {
            kernel,
            inv_step: 1.0 / step,
            w,
            g,
        }
    }

    /// The tabulated kernel.
    pub fn kernel(&self) -> &CubicSpline {
        &self.kernel
    }

    #[inline(always)]
    fn lookup(&self, table: &[f64], d: f64) -> f64 {
        let u = d * self.inv_step;
        // Beyond the support (or NaN): zero.
        if !(u >= 0.0 && u < (table.len() - 2) as f64 + 1.0) {
            return 0.0;
        }
        let i = u as usize;
        let t = u - i as f64;
        match (table.get(i), table.get(i + 1)) {
            (Some(a), Some(b)) => a + t * (b - a),
            _ => 0.0,
        }
    }

    /// `W` at distance `d`.
    #[inline]
    pub fn value(&self, d: f64) -> f64 {
        self.lookup(&self.w, d)
    }

    /// `g(d)` with `∇W(x) = g(|x|) x`.
    #[inline]
    pub fn gradient_factor(&self, d: f64) -> f64 {
        self.lookup(&self.g, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalized_and_continuous() {
        let w = CubicSpline::new(0.3);
        // ∫ W dV = ∫_0^r 4π s² W(s) ds, by composite Simpson.
        let n = 20_000;
        let h = 0.3 / n as f64;
        let mut s = 0.0;
        for i in 0..=n {
            let d = i as f64 * h;
            let c = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            s += c * 4.0 * std::f64::consts::PI * d * d * w.value(d);
        }
        assert!((s * h / 3.0 - 1.0).abs() < 1e-9);
        // Continuous at the knot and at the support boundary.
        assert!((w.value(0.15 - 1e-12) - w.value(0.15 + 1e-12)).abs() < 1e-6);
        assert!(w.value(0.3 - 1e-9) < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let w = CubicSpline::new(0.2);
        for &d in &[0.01, 0.05, 0.099, 0.101, 0.15, 0.19] {
            let h = 1e-7;
            let fd = (w.value(d + h) - w.value(d - h)) / (2.0 * h);
            assert!(
                (w.gradient_factor(d) * d - fd).abs() < 1e-4 * (1.0 + fd.abs()),
                "d={d}"
            );
        }
        assert_eq!(w.gradient_factor(0.0), 0.0);
        assert_eq!(w.gradient_factor(0.3), 0.0);
    }

    #[test]
    fn tables_match_the_direct_kernel() {
        let w = CubicSpline::new(0.1);
        let t = KernelTable::new(w, 1000);
        let (mut ew, mut eg) = (0.0f64, 0.0f64);
        for k in 0..=100_000 {
            let d = 0.1 * k as f64 / 100_000.0;
            ew = ew.max((t.value(d) - w.value(d)).abs());
            if d > 1e-3 {
                eg = eg.max((t.gradient_factor(d) - w.gradient_factor(d)).abs());
            }
        }
        // Linear interpolation of a cubic at step r/1000: error ≤ step²/8 · max|W''|.
        let step = 1e-4;
        let w2 = 12.0 * w.value(0.0) / (0.1 * 0.1); // |W''| ≤ 12σ/r²
        assert!(ew <= step * step / 8.0 * w2 * 1.01, "W: {ew}");
        assert!(eg < 1e-3 * w.gradient_factor(0.05).abs(), "g: {eg}");
        assert_eq!(t.value(0.1 + 1e-9), 0.0);
        assert_eq!(t.value(f64::NAN), 0.0);
        assert_eq!(t.gradient_factor(5.0), 0.0);
    }
}
