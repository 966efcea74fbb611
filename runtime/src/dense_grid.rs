//! Trilinear interpolation in a dense grid asset.
//!
//! A dense grid stores samples at every node of a regular lattice. Lookup finds the cell that
//! contains the query point and blends its eight corner values trilinearly; the gradient is
//! the exact gradient of that trilinear blend. This is what Discregrid-style dense SDFs do and
//! it is the baseline that the hp-adaptive SDF (chapter 5) is compared against: constant time,
//! but memory cubic in the resolution and only second-order accurate (error ≤ h²/8 · max |∂²f|
//! per axis).

use nalgebra::{Point3, Vector3};
use seam_formats::dense_grid::{DenseGrid, Samples};
use seam_formats::{Aabb, Container, Result};

/// A dense grid ready for queries; borrows the samples from the container.
#[derive(Debug, Clone, Copy)]
pub struct DenseGridField<'a> {
    domain: Aabb,
    nodes: [u32; 3],
    inv_spacing: [f64; 3],
    samples: Samples<'a>,
}

/// The cell of a query and the position inside it.
struct Locate {
    base: usize,
    strides: [usize; 3],
    t: [f64; 3],
}

impl<'a> DenseGridField<'a> {
    /// A field over a validated grid view.
    pub fn new(grid: &DenseGrid<'a>) -> Self {
        let spacing = grid.spacing();
        DenseGridField {
            domain: grid.domain(),
            nodes: grid.nodes(),
            inv_spacing: spacing.map(|h| 1.0 / h),
            samples: grid.samples(),
        }
    }

    /// Validates `container` as a dense grid and prepares it for queries.
    pub fn from_container(container: &'a Container) -> Result<Self> {
        Ok(DenseGridField::new(&DenseGrid::new(container)?))
    }

    /// The box covered by the grid; queries outside return `None`.
    pub fn domain(&self) -> Aabb {
        self.domain
    }

    fn locate(&self, p: &Point3<f64>) -> Option<Locate> {
        let mut cell = [0usize; 3];
        let mut t = [0.0; 3];
        for a in 0..3 {
            if !(p[a] >= self.domain.min[a] && p[a] <= self.domain.max[a]) {
                return None;
            }
            let x = (p[a] - self.domain.min[a]) * self.inv_spacing[a];
            let last = self.nodes[a] as usize - 2;
            let c = (x.floor() as usize).min(last);
            cell[a] = c;
            t[a] = (x - c as f64).clamp(0.0, 1.0);
        }
        let strides = [
            1,
            self.nodes[0] as usize,
            self.nodes[0] as usize * self.nodes[1] as usize,
        ];
        Some(Locate {
            base: cell[0] + strides[1] * cell[1] + strides[2] * cell[2],
            strides,
            t,
        })
    }

    fn corners(&self, l: &Locate) -> [f64; 8] {
        match self.samples {
            Samples::F32(s) => gather(s, l),
            Samples::F64(s) => gather(s, l),
        }
    }

    /// The interpolated value at `p`, or `None` outside the domain.
    pub fn value(&self, p: &Point3<f64>) -> Option<f64> {
        let l = self.locate(p)?;
        let c = self.corners(&l);
        let [x, y, z] = l.t;
        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
        let c00 = lerp(c[0], c[1], x);
        let c10 = lerp(c[2], c[3], x);
        let c01 = lerp(c[4], c[5], x);
        let c11 = lerp(c[6], c[7], x);
        Some(lerp(lerp(c00, c10, y), lerp(c01, c11, y), z))
    }

    /// The interpolated value and its gradient at `p`, or `None` outside the domain.
    pub fn value_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let l = self.locate(p)?;
        let c = self.corners(&l);
        let [x, y, z] = l.t;
        let (ux, uy, uz) = (1.0 - x, 1.0 - y, 1.0 - z);
        let value = uz * (uy * (ux * c[0] + x * c[1]) + y * (ux * c[2] + x * c[3]))
            + z * (uy * (ux * c[4] + x * c[5]) + y * (ux * c[6] + x * c[7]));
        let dx = uz * (uy * (c[1] - c[0]) + y * (c[3] - c[2]))
            + z * (uy * (c[5] - c[4]) + y * (c[7] - c[6]));
        let dy = uz * (ux * (c[2] - c[0]) + x * (c[3] - c[1]))
            + z * (ux * (c[6] - c[4]) + x * (c[7] - c[5]));
        let dz = uy * (ux * (c[4] - c[0]) + x * (c[5] - c[1]))
            + y * (ux * (c[6] - c[2]) + x * (c[7] - c[3]));
        let g = Vector3::new(
            dx * self.inv_spacing[0],
            dy * self.inv_spacing[1],
            dz * self.inv_spacing[2],
        );
        Some((value, g))
    }
}

/// The eight corner values of a cell, in the order `(x, y, z)` = 000, 100, 010, 110, 001,
/// 101, 011, 111.
fn gather<S: Copy + Into<f64>>(s: &[S], l: &Locate) -> [f64; 8] {
    let [sx, sy, sz] = l.strides;
    let at = |o: usize| s.get(l.base + o).map_or(f64::NAN, |&v| v.into());
    [
        at(0),
        at(sx),
        at(sy),
        at(sx + sy),
        at(sz),
        at(sx + sz),
        at(sy + sz),
        at(sx + sy + sz),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use seam_formats::dense_grid;
    use seam_formats::{Manifest, SectionOptions};

    fn grid_of(f: impl Fn([f64; 3]) -> f64, domain: Aabb, nodes: [u32; 3]) -> Vec<u8> {
        let h = [0, 1, 2].map(|a| (domain.max[a] - domain.min[a]) / f64::from(nodes[a] - 1));
        let mut s = Vec::new();
        for k in 0..nodes[2] {
            for j in 0..nodes[1] {
                for i in 0..nodes[0] {
                    let p = [
                        domain.min[0] + h[0] * f64::from(i),
                        domain.min[1] + h[1] * f64::from(j),
                        domain.min[2] + h[2] * f64::from(k),
                    ];
                    s.push(f(p));
                }
            }
        }
        dense_grid::writer(
            domain,
            nodes,
            Samples::F64(&s),
            &Manifest::new("dense-grid"),
            SectionOptions::RAW,
        )
        .unwrap()
        .to_bytes()
        .unwrap()
    }

    const DOMAIN: Aabb = Aabb::new([-1.0, -0.5, 0.0], [1.0, 1.5, 0.7]);

    proptest! {
        /// Trilinear interpolation reproduces trilinear functions exactly (up to rounding),
        /// value and gradient, anywhere in the domain including its faces.
        #[test]
        fn reproduces_trilinear_functions(
            a in -3.0f64..3.0, b in -3.0f64..3.0, c in -3.0f64..3.0, d in -3.0f64..3.0,
            e in -1.0f64..1.0, p in prop::array::uniform3(0.0f64..=1.0),
        ) {
            let f = |q: [f64; 3]| a * q[0] + b * q[1] + c * q[2] + d + e * q[0] * q[1] * q[2];
            let bytes = grid_of(f, DOMAIN, [5, 4, 3]);
            let container = Container::from_bytes(&bytes).unwrap();
            let field = DenseGridField::from_container(&container).unwrap();
            let q = [0, 1, 2].map(|i| DOMAIN.min[i] + p[i] * (DOMAIN.max[i] - DOMAIN.min[i]));
            let (v, g) = field.value_and_gradient(&Point3::from(q)).unwrap();
            prop_assert!((v - f(q)).abs() < 1e-12 * (1.0 + f(q).abs()) || (v - f(q)).abs() < 1e-12);
            prop_assert!((field.value(&Point3::from(q)).unwrap() - v).abs() < 1e-12);
            // The interpolant equals f on every cell, so its gradient is f's gradient.
            let exact = Vector3::new(a + e * q[1] * q[2], b + e * q[0] * q[2], c + e * q[0] * q[1]);
            prop_assert!((g - exact).norm() < 1e-9, "{g} vs {exact}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let f = |q: [f64; 3]| (q[0] * 2.0).sin() + q[1] * q[1] - q[2];
        let bytes = grid_of(f, DOMAIN, [9, 9, 9]);
        let container = Container::from_bytes(&bytes).unwrap();
        let field = DenseGridField::from_container(&container).unwrap();
        let p = Point3::new(0.13, 0.41, 0.29);
        let (_, g) = field.value_and_gradient(&p).unwrap();
        let eps = 1e-6;
        for a in 0..3 {
            let mut lo = p;
            let mut hi = p;
            lo[a] -= eps;
            hi[a] += eps;
            let fd = (field.value(&hi).unwrap() - field.value(&lo).unwrap()) / (2.0 * eps);
            assert!((fd - g[a]).abs() < 1e-6, "axis {a}: {fd} vs {}", g[a]);
        }
    }

    #[test]
    fn error_is_second_order_in_the_spacing() {
        // A sphere's distance away from its centre: halving h should quarter the error.
        let f = |q: [f64; 3]| ((q[0] - 3.0).powi(2) + q[1] * q[1] + q[2] * q[2]).sqrt();
        let probe = |n: u32| {
            let bytes = grid_of(f, DOMAIN, [n, n, n]);
            let container = Container::from_bytes(&bytes).unwrap();
            let field = DenseGridField::from_container(&container).unwrap();
            let mut worst: f64 = 0.0;
            for i in 0..20 {
                let t = f64::from(i) / 19.0;
                let q = [-1.0 + 2.0 * t, -0.5 + 2.0 * (1.0 - t), 0.7 * t];
                worst = worst.max((field.value(&Point3::from(q)).unwrap() - f(q)).abs());
            }
            worst
        };
        let (coarse, fine) = (probe(9), probe(17));
        let order = (coarse / fine).log2();
        assert!(order > 1.7, "observed order {order} ({coarse} → {fine})");
    }

    #[test]
    fn outside_the_domain_is_none() {
        let bytes = grid_of(|_| 1.0, DOMAIN, [2, 2, 2]);
        let container = Container::from_bytes(&bytes).unwrap();
        let field = DenseGridField::from_container(&container).unwrap();
        assert_eq!(field.value(&Point3::new(1.0 + 1e-9, 0.0, 0.3)), None);
        assert_eq!(field.value(&Point3::new(f64::NAN, 0.0, 0.3)), None);
        assert_eq!(field.value(&Point3::new(1.0, 1.5, 0.7)), Some(1.0));
    }
}
