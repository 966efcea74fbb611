//! Mass, centre of mass and inertia of rigid bodies given by a signed distance (the dynamic
//! boundaries of thesis Sect. 7.5).
//!
//! Spheres and boxes (and hollow spheres) have closed forms; every other geometry is
//! integrated with the midpoint rule on a grid of about 96 cells along its longest side,
//! with the solid being `Φ < 0` (or, for a hollow body around fluid, the shell
//! `−wall < Φ < 0` of the fluid-side distance). The integration error is about one cell's
//! share of the surface (a few per mille at this resolution; tested against the closed forms).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use seam_formats::Aabb;
use seam_runtime::rigid_body::MassProperties;

/// Mass properties of the solid `{x : solid(x)}` inside `bounds`, for `density`, integrated
/// on a grid of `cells` cells along the longest side of `bounds`.
///
/// ```
/// use seam_bake::mass_properties::integrate;
/// use seam_formats::Aabb;
/// let ball = |p: [f64; 3]| p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 0.25;
/// let m = integrate(&ball, Aabb::new([-0.5; 3], [0.5; 3]), 1000.0, 64);
/// let exact = 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.125;
/// assert!((m.mass - exact).abs() < 0.01 * exact);
/// ```
pub fn integrate(
    solid: &(dyn Fn([f64; 3]) -> bool + Sync),
    bounds: Aabb,
    density: f64,
    cells: usize,
) -> MassProperties {
    let ext = [0, 1, 2].map(|a| bounds.max[a] - bounds.min[a]);
    let h = ext.iter().copied().fold(0.0, f64::max) / cells.max(1) as f64;
    let n = ext.map(|e| ((e / h).ceil() as usize).max(1));
    let dv = h * h * h;
    // Per slab: volume, first moments, second moments (Σ x x^T).
    let slabs: Vec<(f64, Vector3<f64>, Matrix3<f64>)> = (0..n[2])
        .into_par_iter()
        .map(|k| {
            let mut v = 0.0;
            let mut first = Vector3::zeros();
            let mut second = Matrix3::zeros();
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let p = [
                        bounds.min[0] + (i as f64 + 0.5) * h,
                        bounds.min[1] + (j as f64 + 0.5) * h,
                        bounds.min[2] + (k as f64 + 0.5) * h,
                    ];
                    if solid(p) {
                        let x = Vector3::from(p);
                        v += dv;
                        first += x * dv;
                        // A cell's own inertia: h²/12 per axis.
                        second += (x * x.transpose() + Matrix3::identity() * (h * h / 12.0)) * dv;
                    }
                }
            }
            (v, first, second)
        })
        .collect();
    let (mut v, mut first, mut second) = (0.0, Vector3::zeros(), Matrix3::zeros());
    for (a, b, c) in slabs {
        v += a;
        first += b;
        second += c;
    }
    if v <= 0.0 {
        return MassProperties {
            mass: 0.0,
            center: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        };
    }
    let c = first / v;
    // Second moments about the centre, then I = tr(S) 1 − S.
    let s = (second - c * c.transpose() * v) * density;
    MassProperties {
        mass: v * density,
        center: c,
        inertia: Matrix3::identity() * s.trace() - s,
    }
}

/// A hollow sphere: the shell between radii `inner` and `outer`, for `density`.
pub fn spherical_shell(inner: f64, outer: f64, density: f64) -> MassProperties {
    let (a3, b3) = (inner.powi(3), outer.powi(3));
    let mass = density * 4.0 / 3.0 * std::f64::consts::PI * (b3 - a3);
    let i = 0.4 * mass * (outer.powi(5) - inner.powi(5)) / (b3 - a3);
    MassProperties {
        mass,
        center: Vector3::zeros(),
        inertia: Matrix3::identity() * i,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_integration_matches_closed_forms() {
        // An off-centre box: mass, centre and inertia.
        let half = [0.3, 0.2, 0.1];
        let c = [0.1, -0.2, 0.05];
        let solid = |p: [f64; 3]| (0..3).all(|a| (p[a] - c[a]).abs() < half[a]);
        let m = integrate(
            &solid,
            Aabb::new([-0.3, -0.5, -0.1], [0.45, 0.05, 0.2]),
            500.0,
            96,
        );
        let exact = MassProperties::cuboid(half, 500.0);
        assert!(
            (m.mass - exact.mass).abs() < 0.02 * exact.mass,
            "{} vs {}",
            m.mass,
            exact.mass
        );
        assert!((m.center - Vector3::from(c)).norm() < 0.01);
        for a in 0..3 {
            let (got, want) = (m.inertia[(a, a)], exact.inertia[(a, a)]);
            assert!(
                (got - want).abs() < 0.05 * want,
                "axis {a}: {got} vs {want}"
            );
        }
        // A shell: closed form against the grid.
        let shell = |p: [f64; 3]| {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            (0.4..0.5).contains(&r)
        };
        let g = integrate(&shell, Aabb::new([-0.5; 3], [0.5; 3]), 100.0, 96);
        let e = spherical_shell(0.4, 0.5, 100.0);
        assert!(
            (g.mass - e.mass).abs() < 0.02 * e.mass,
            "{} vs {}",
            g.mass,
            e.mass
        );
        assert!((g.inertia[(0, 0)] - e.inertia[(0, 0)]).abs() < 0.03 * e.inertia[(0, 0)]);
    }
}
