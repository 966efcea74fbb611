//! Analytic shapes with exact signed distance functions.
//!
//! Negative inside, positive outside, and exact (the Euclidean distance to the surface, not a
//! bound), so they serve as references for every distance field Seam bakes.

use seam_formats::Aabb;
use serde_json::{Map, Value, json};

/// A closed analytic shape centred at the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A sphere of the given radius.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A torus around the z axis.
    Torus {
        /// Distance from the centre to the tube's centre line.
        major: f64,
        /// Radius of the tube.
        minor: f64,
    },
    /// An axis-aligned box.
    Box {
        /// Half the side lengths.
        half: [f64; 3],
    },
    /// A capsule around the z axis: the points within `radius` of the segment
    /// `(0, 0, ±half_length)`.
    Capsule {
        /// Half the length of the axis segment.
        half_length: f64,
        /// Radius.
        radius: f64,
    },
}

impl Shape {
    /// The unit sphere scaled to radius 0.8 (fits the thesis' [-1, 1]³ setup).
    pub const fn sphere() -> Shape {
        Shape::Sphere { radius: 0.8 }
    }

    /// A torus with major radius 0.6 and tube radius 0.25.
    pub const fn torus() -> Shape {
        Shape::Torus {
            major: 0.6,
            minor: 0.25,
        }
    }

    /// A box of 1.6 × 1.0 × 0.6.
    pub const fn cuboid() -> Shape {
        Shape::Box {
            half: [0.8, 0.5, 0.3],
        }
    }

    /// A capsule of length 1.6 (axis 1.0) and radius 0.3.
    pub const fn capsule() -> Shape {
        Shape::Capsule {
            half_length: 0.5,
            radius: 0.3,
        }
    }

    /// The shape's name: `sphere`, `torus`, `box` or `capsule`.
    pub const fn name(&self) -> &'static str {
        match self {
            Shape::Sphere { .. } => "sphere",
            Shape::Torus { .. } => "torus",
            Shape::Box { .. } => "box",
            Shape::Capsule { .. } => "capsule",
        }
    }

    /// How the shape is named as a source in manifests: `shape:torus`.
    pub fn source_name(&self) -> String {
        format!("shape:{}", self.name())
    }

    /// The shape's parameters, for manifests.
    pub fn parameters(&self) -> Map<String, Value> {
        let v = match *self {
            Shape::Sphere { radius } => json!({ "shape": "sphere", "radius": radius }),
            Shape::Torus { major, minor } => {
                json!({ "shape": "torus", "major_radius": major, "minor_radius": minor })
            }
            Shape::Box { half } => json!({ "shape": "box", "half_extents": half }),
            Shape::Capsule {
                half_length,
                radius,
            } => json!({ "shape": "capsule", "half_length": half_length, "radius": radius }),
        };
        match v {
            Value::Object(m) => m,
            _ => Map::new(),
        }
    }

    /// The exact signed distance from `p` to the surface.
    ///
    /// ```
    /// use seam_bake::shapes::Shape;
    /// let s = Shape::Sphere { radius: 1.0 };
    /// assert_eq!(s.distance([3.0, 0.0, 0.0]), 2.0);
    /// assert_eq!(s.distance([0.0, 0.0, 0.0]), -1.0);
    /// ```
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        let [x, y, z] = p;
        match *self {
            Shape::Sphere { radius } => (x * x + y * y + z * z).sqrt() - radius,
            Shape::Torus { major, minor } => {
                let ring = (x * x + y * y).sqrt() - major;
                (ring * ring + z * z).sqrt() - minor
            }
            Shape::Box { half } => {
                let q = [x.abs() - half[0], y.abs() - half[1], z.abs() - half[2]];
                let outside = q.map(|v| v.max(0.0));
                let outside =
                    (outside[0] * outside[0] + outside[1] * outside[1] + outside[2] * outside[2])
                        .sqrt();
                let inside = q[0].max(q[1]).max(q[2]).min(0.0);
                outside + inside
            }
            Shape::Capsule {
                half_length,
                radius,
            } => {
                let dz = z - z.clamp(-half_length, half_length);
                (x * x + y * y + dz * dz).sqrt() - radius
            }
        }
    }

    /// The tight bounding box of the shape.
    pub fn bounds(&self) -> Aabb {
        match *self {
            Shape::Sphere { radius } => Aabb::new([-radius; 3], [radius; 3]),
            Shape::Torus { major, minor } => {
                let r = major + minor;
                Aabb::new([-r, -r, -minor], [r, r, minor])
            }
            Shape::Box { half } => Aabb::new(half.map(|h| -h), half),
            Shape::Capsule {
                half_length,
                radius,
            } => Aabb::new(
                [-radius, -radius, -half_length - radius],
                [radius, radius, half_length + radius],
            ),
        }
    }
}

impl Shape {
    /// A closed, outward-oriented triangle mesh of a torus around the z axis with `around`
    /// segments along the ring and `tube` segments around the tube (each at least 3), for
    /// demos that need a mesh the project makes itself. Vertices lie on the surface, so the
    /// mesh is inscribed: its distance differs from the analytic one by the chordal error.
    ///
    /// ```
    /// use seam_bake::shapes::Shape;
    /// let mesh = Shape::torus_mesh(0.6, 0.25, 48, 24);
    /// assert_eq!(mesh.triangles.len(), 2 * 48 * 24);
    /// assert!(mesh.signed_volume() > 0.0);
    /// ```
    pub fn torus_mesh(major: f64, minor: f64, around: u32, tube: u32) -> crate::mesh::TriangleMesh {
        let (na, nt) = (around.max(3), tube.max(3));
        let mut vertices = Vec::with_capacity((na * nt) as usize);
        for i in 0..na {
            let u = std::f64::consts::TAU * f64::from(i) / f64::from(na);
            for j in 0..nt {
                let v = std::f64::consts::TAU * f64::from(j) / f64::from(nt);
                let ring = major + minor * v.cos();
                vertices.push([ring * u.cos(), ring * u.sin(), minor * v.sin()]);
            }
        }
        let id = |i: u32, j: u32| (i % na) * nt + (j % nt);
        let mut triangles = Vec::with_capacity(2 * (na * nt) as usize);
        for i in 0..na {
            for j in 0..nt {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            }
        }
        crate::mesh::TriangleMesh {
            vertices,
            triangles,
        }
    }
}

/// A paddle wheel around the z axis (the water wheels of thesis Fig. 7.9): a hub of radius
/// `hub` with `paddles` straight paddles of thickness `thickness` reaching to `radius`,
/// extruded over `width` along z. The profile is star-shaped about the axis, so the mesh is a
/// closed, consistently oriented prism.
///
/// ```
/// use seam_bake::shapes::paddle_wheel_mesh;
/// let m = paddle_wheel_mesh(0.1, 0.3, 6, 0.03, 0.2);
/// assert!(m.signed_volume() > 0.0);
/// assert!(seam_bake::mesh_check::check(&m).is_closed_manifold());
/// ```
pub fn paddle_wheel_mesh(
    hub: f64,
    radius: f64,
    paddles: u32,
    thickness: f64,
    width: f64,
) -> crate::mesh::TriangleMesh {
    let n = paddles.max(3);
    let t = 0.5 * thickness.min(hub);
    let base = (hub * hub - t * t).max(0.0).sqrt();
    // The profile, counter-clockwise: per paddle its right base, right tip, left tip, left base.
    let mut profile = Vec::with_capacity(4 * n as usize);
    for k in 0..n {
        let a = std::f64::consts::TAU * f64::from(k) / f64::from(n);
        let (u, v) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
        let at = |r: f64, side: f64| [r * u[0] + side * t * v[0], r * u[1] + side * t * v[1]];
        profile.extend([
            at(base, -1.0),
            at(radius, -1.0),
            at(radius, 1.0),
            at(base, 1.0),
        ]);
    }
    let m = profile.len() as u32;
    let h = 0.5 * width;
    let mut vertices = vec![[0.0, 0.0, -h], [0.0, 0.0, h]];
    for p in &profile {
        vertices.push([p[0], p[1], -h]);
    }
    for p in &profile {
        vertices.push([p[0], p[1], h]);
    }
    let (bottom, top) = (|i: u32| 2 + i % m, |i: u32| 2 + m + i % m);
    let mut triangles = Vec::new();
    for i in 0..m {
        triangles.push([1, top(i), top(i + 1)]);
        triangles.push([0, bottom(i + 1), bottom(i)]);
        triangles.push([bottom(i), bottom(i + 1), top(i + 1)]);
        triangles.push([bottom(i), top(i + 1), top(i)]);
    }
    crate::mesh::TriangleMesh {
        vertices,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force distance to a densely sampled surface, as an independent reference.
    fn sampled_distance(points: &[[f64; 3]], p: [f64; 3]) -> f64 {
        points
            .iter()
            .map(|q| ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    fn torus_surface(major: f64, minor: f64, n: usize) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let u = std::f64::consts::TAU * i as f64 / n as f64;
                let v = std::f64::consts::TAU * j as f64 / n as f64;
                let r = major + minor * v.cos();
                pts.push([r * u.cos(), r * u.sin(), minor * v.sin()]);
            }
        }
        pts
    }

    fn box_surface(half: [f64; 3], n: usize) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for a in 0..3 {
            for sign in [-1.0, 1.0] {
                for i in 0..=n {
                    for j in 0..=n {
                        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                        let mut p = [0.0; 3];
                        p[a] = sign * half[a];
                        p[b] = -half[b] + 2.0 * half[b] * i as f64 / n as f64;
                        p[c] = -half[c] + 2.0 * half[c] * j as f64 / n as f64;
                        pts.push(p);
                    }
                }
            }
        }
        pts
    }

    #[test]
    fn distances_match_sampled_surfaces() {
        let probes = [
            [0.0, 0.0, 0.0],
            [0.9, 0.1, 0.05],
            [0.3, -0.7, 0.2],
            [1.5, 1.2, -0.9],
            [0.05, 0.05, 0.6],
        ];
        let torus = Shape::torus();
        let Shape::Torus { major, minor } = torus else {
            unreachable!()
        };
        let tpts = torus_surface(major, minor, 400);
        let cuboid = Shape::cuboid();
        let Shape::Box { half } = cuboid else {
            unreachable!()
        };
        let bpts = box_surface(half, 200);
        for p in probes {
            let t = torus.distance(p).abs();
            assert!(
                (t - sampled_distance(&tpts, p)).abs() < 2e-3,
                "torus at {p:?}"
            );
            let b = cuboid.distance(p).abs();
            assert!(
                (b - sampled_distance(&bpts, p)).abs() < 1e-2,
                "box at {p:?}"
            );
        }
    }

    #[test]
    fn signs_and_bounds() {
        for shape in [
            Shape::sphere(),
            Shape::torus(),
            Shape::cuboid(),
            Shape::capsule(),
        ] {
            let b = shape.bounds();
            // The corners of the bounding box are not inside, and points just beyond the box
            // on each axis are outside.
            assert!(shape.distance(b.min) >= 0.0 && shape.distance(b.max) >= 0.0);
            for a in 0..3 {
                let mut p = [0.0; 3];
                p[a] = b.max[a] + 1e-6;
                assert!(shape.distance(p) > 0.0, "{} axis {a}", shape.name());
            }
        }
        assert!(Shape::torus().distance([0.6, 0.0, 0.0]) < 0.0);
        assert!(Shape::torus().distance([0.0, 0.0, 0.0]) > 0.0);
        assert!(Shape::cuboid().distance([0.0, 0.0, 0.0]) < 0.0);
        assert_eq!(Shape::capsule().distance([0.0, 0.0, 1.0]), 0.2);
        assert_eq!(Shape::capsule().distance([0.5, 0.0, 0.1]), 0.2);
    }
}
