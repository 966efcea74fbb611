//! Particle-sampled boundaries of Akinci et al. 2012, the baseline of every comparison in
//! thesis chapter 7 (Sect. 7.6 "Comparisons with Particle Sampled Boundaries").
//!
//! A boundary is a set of particles on its surface, in the body's (map's) frame, each with the
//! pseudo mass `ψ_b = ρ0 V_b`, `V_b = 1 / Σ_k W_bk` over the boundary's own particles (Akinci
//! et al. 2012, Eq. 4–5), which compensates for uneven sampling. A fluid particle `i` sees
//!
//! ```text
//! ρ_B(x_i) = Σ_b ψ_b W(x_i − x_b),    ∇ρ_B(x_i) = Σ_b ψ_b ∇W(x_i − x_b),
//! ```
//!
//! exactly the two quantities a density map stores (Eq. 7.5), so the DFSPH solver uses either
//! boundary model through the same terms; the boundary part of `Dρ/Dt` is
//! `v_i · ∇ρ_B − Σ_b ψ_b v_b · ∇W(x_i − x_b)`. The particles are queried through a
//! [`PointGrid`] in the body's frame, so a moving body never rebuilds its grid.

use nalgebra::Vector3;

use crate::kernel::CubicSpline;
use crate::neighborhood::PointGrid;

/// The boundary quantities at one fluid particle from one sampled boundary, in the boundary's
/// frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledAt {
    /// `Σ ψ_b W`.
    pub rho: f64,
    /// `Σ ψ_b ∇W` (gradient with respect to the fluid particle's position).
    pub grad_rho: Vector3<f64>,
    /// `Σ ψ_b v_b · ∇W` for the boundary's rigid velocity field.
    pub rate: f64,
    /// Boundary particles within the support.
    pub neighbors: usize,
}

/// A particle-sampled boundary (Akinci et al. 2012).
#[derive(Debug, Clone)]
pub struct ParticleBoundary {
    points: Vec<Vector3<f64>>,
    psi: Vec<f64>,
    kernel: CubicSpline,
    grid: PointGrid,
}

impl ParticleBoundary {
    /// The boundary sampled by `points` (its frame) for kernel support `radius` and rest
    /// density `rest_density`; computes every ψ.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use seam_runtime::particle_boundary::ParticleBoundary;
    /// // A plane y = 0 sampled at spacing 0.05 (support 0.1).
    /// let mut pts = Vec::new();
    /// for i in -20..=20 {
    ///     for k in -20..=20 {
    ///         pts.push(Vector3::new(i as f64 * 0.05, 0.0, k as f64 * 0.05));
    ///     }
    /// }
    /// let b = ParticleBoundary::new(pts, 0.1, 1000.0);
    /// let s = b.sample(&Vector3::new(0.0, 0.02, 0.0), None);
    /// assert!(s.rho > 0.0 && s.grad_rho.y < 0.0);
    /// ```
    pub fn new(points: Vec<Vector3<f64>>, radius: f64, rest_density: f64) -> ParticleBoundary {
        let raw: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let kernel = CubicSpline::new(radius);
        let grid = PointGrid::new(&raw, radius);
        let psi = raw
            .iter()
            .map(|p| {
                let mut sum = 0.0;
                grid.for_each_within(p, |_, d| {
                    sum += kernel.value((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
                });
                if sum > 0.0 { rest_density / sum } else { 0.0 }
            })
            .collect();
        ParticleBoundary {
            points,
            psi,
            kernel,
            grid,
        }
    }

    /// The boundary particles (boundary frame).
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// Their pseudo masses ψ.
    pub fn psi(&self) -> &[f64] {
        &self.psi
    }

    /// Number of boundary particles.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` without particles.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The kernel support radius.
    pub fn radius(&self) -> f64 {
        self.kernel.radius()
    }

    /// Boundary density, gradient and, for a boundary moving with `velocity = (v_o, ω)` (its
    /// origin's velocity and angular velocity, both in the boundary frame), the rate
    /// `Σ ψ_b v_b · ∇W` at the point `x` of the boundary frame.
    #[inline]
    pub fn sample(
        &self,
        x: &Vector3<f64>,
        velocity: Option<(Vector3<f64>, Vector3<f64>)>,
    ) -> SampledAt {
        let mut out = SampledAt {
            rho: 0.0,
            grad_rho: Vector3::zeros(),
            rate: 0.0,
            neighbors: 0,
        };
        let (w, psi, pts) = (&self.kernel, &self.psi, &self.points);
        self.grid.for_each_within(&[x.x, x.y, x.z], |k, d| {
            let d = Vector3::new(d[0], d[1], d[2]);
            let dist = d.norm();
            let g = d * (psi[k] * w.gradient_factor(dist));
            out.rho += psi[k] * w.value(dist);
            out.grad_rho += g;
            if let Some((vo, omega)) = velocity {
                out.rate += (vo + omega.cross(&pts[k])).dot(&g);
            }
            out.neighbors += 1;
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane sampled on a square lattice of spacing `s`, large enough to look infinite.
    fn plane(s: f64, half: f64) -> Vec<Vector3<f64>> {
        let n = (half / s).round() as i64;
        let mut pts = Vec::new();
        for i in -n..=n {
            for k in -n..=n {
                pts.push(Vector3::new(i as f64 * s, 0.0, k as f64 * s));
            }
        }
        pts
    }

    #[test]
    fn psi_of_a_uniform_plane_is_uniform_and_density_fades_with_distance() {
        let r = 0.1;
        let b = ParticleBoundary::new(plane(0.025, 0.5), r, 1000.0);
        // Interior particles share one ψ; edge particles have fewer neighbours, larger ψ.
        let centre = b
            .points()
            .iter()
            .position(|p| p.norm() < 1e-12)
            .unwrap_or(0);
        let interior = b.psi()[centre];
        let corner = b.psi()[0];
        assert!(corner > 2.0 * interior, "{corner} vs {interior}");
        // ρ_B decreases monotonically from the surface to r and is 0 beyond.
        let mut last = f64::INFINITY;
        for k in 0..=10 {
            let y = k as f64 * 0.01;
            let s = b.sample(&Vector3::new(0.0113, y, -0.0071), None);
            assert!(s.rho <= last + 1e-9, "y = {y}");
            last = s.rho;
        }
        assert_eq!(b.sample(&Vector3::new(0.0, 0.1001, 0.0), None).rho, 0.0);
        // At the surface, the plane's density is half ρ0 for a dense sampling (the kernel's
        // half-space integral): ψ normalises it.
        let at_surface = b.sample(&Vector3::zeros(), None).rho;
        assert!((at_surface - 1000.0).abs() < 1e-9 * 1000.0, "{at_surface}");
    }

    #[test]
    fn gradient_matches_finite_differences_and_rate_matches_translation() {
        let b = ParticleBoundary::new(plane(0.03, 0.4), 0.1, 1000.0);
        let x = Vector3::new(0.013, 0.031, -0.02);
        let s = b.sample(&x, None);
        let h = 1e-6;
        for a in 0..3 {
            let mut e = Vector3::zeros();
            e[a] = h;
            let fd = (b.sample(&(x + e), None).rho - b.sample(&(x - e), None).rho) / (2.0 * h);
            assert!(
                (fd - s.grad_rho[a]).abs() < 1e-4 * s.grad_rho.norm(),
                "axis {a}"
            );
        }
        // A translating boundary: Σ ψ v·∇W = v · ∇ρ_B.
        let v = Vector3::new(0.3, -1.0, 0.2);
        let m = b.sample(&x, Some((v, Vector3::zeros())));
        assert!((m.rate - v.dot(&s.grad_rho)).abs() < 1e-9 * s.grad_rho.norm());
    }
}
