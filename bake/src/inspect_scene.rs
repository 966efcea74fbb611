//! Three-dimensional views of baked assets, as plain data: isosurfaces, cell boxes, gradient
//! samples, histograms and shrunken tetrahedra. `seam inspect FILE -o OUT.rrd` (cargo feature
//! `rerun`, `inspect_rerun`) logs them; they are computed here, without rerun, so that
//! the default build tests them.
//!
//! - [`isosurface`]: the zero level set of a field sampled on a cubic lattice, by Naive Surface
//!   Nets (the `fast-surface-nets` crate), with samples that have no value (outside a density
//!   map's kept cells) kept out of the surface.
//! - [`hp_sdf_cells`]: every leaf cell of an hp-SDF's octree with its box, degree and depth.
//! - [`density_cells`]: the kept cells of a density map.
//! - [`gradient_samples`]: distance and gradient on a coarse lattice.
//! - [`shrunken_tets`] and [`boundary_surface`]: a tet mesh as triangles for display.
//!
//! Everything is deterministic: lattices are visited in a fixed order and cells in tree order.
//!
//! ```
//! use seam_bake::inspect_scene::isosurface;
//! use seam_formats::Aabb;
//!
//! // The unit sphere, sampled with 40 points along each axis of [-1.5, 1.5]³.
//! let domain = Aabb::new([-1.5; 3], [1.5; 3]);
//! let mesh = isosurface(&domain, 40, |p| {
//!     Some((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0)
//! });
//! let volume = mesh.signed_volume();
//! assert!((volume - 4.0 / 3.0 * std::f64::consts::PI).abs() < 0.05 * volume);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use seam_formats::Aabb;
use seam_formats::density_map::DensityMapView;
use seam_formats::hp_sdf::{HpSdfView, LEAF_BIT, unpack_leaf};
use seam_formats::tet_mesh::FACES;
use seam_runtime::sdf::HpSdfRef;

/// A triangle mesh for display (single precision, as viewers take it).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceMesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (pointing out of the solid), one per position.
    pub normals: Vec<[f32; 3]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl SurfaceMesh {
    /// The enclosed volume by the divergence theorem: positive for a closed surface whose
    /// triangles face outward.
    pub fn signed_volume(&self) -> f64 {
        let p = |i: u32| self.positions[i as usize].map(f64::from);
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(p);
                let cross = [
                    b[1] * c[2] - b[2] * c[1],
                    b[2] * c[0] - b[0] * c[2],
                    b[0] * c[1] - b[1] * c[0],
                ];
                (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0
            })
            .sum()
    }

    /// `true` when the mesh has no triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }
}

/// A cubic sample lattice over a box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lattice {
    /// The first sample point.
    pub origin: [f64; 3],
    /// Spacing of the samples (the same along every axis).
    pub step: f64,
    /// Samples per axis.
    pub dims: [u32; 3],
}

impl Lattice {
    /// The lattice with `resolution` points along the longest axis of `domain` (at least 2),
    /// its first and last points on the domain's faces, and as many points along the other
    /// axes as fit at the same spacing (centred).
    pub fn new(domain: &Aabb, resolution: u32) -> Lattice {
        let e = domain.extent();
        let longest = e[0].max(e[1]).max(e[2]);
        let n = resolution.max(2);
        let step = if longest > 0.0 && longest.is_finite() {
            longest / f64::from(n - 1)
        } else {
            1.0
        };
        let dims = e.map(|x| ((x / step + 1e-9).floor() as u32 + 1).clamp(2, n));
        let origin = [0, 1, 2].map(|a| {
            let span = f64::from(dims[a] - 1) * step;
            domain.min[a] + 0.5 * (e[a] - span)
        });
        Lattice { origin, step, dims }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// `true` when the lattice has no sample (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The position of sample `[i, j, k]`.
    pub fn point(&self, ijk: [u32; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.origin[a] + f64::from(ijk[a]) * self.step)
    }

    /// Sample `[i, j, k]` of linear index `l = i + nx (j + ny k)`.
    pub fn delinearize(&self, l: usize) -> [u32; 3] {
        let [nx, ny, _] = self.dims.map(|d| d as usize);
        [
            (l % nx) as u32,
            ((l / nx) % ny) as u32,
            (l / (nx * ny)) as u32,
        ]
    }
}

/// The zero level set of `field` sampled on the [`Lattice`] of `domain` with `resolution`
/// points along the longest axis, by Naive Surface Nets; negative is inside. `field` returns
/// `None` where it has no value (outside a density map's kept cells): such samples count as
/// outside, and every surface vertex whose lattice cell touches one is dropped with its
/// triangles, so a band-limited field gives no surface at the edge of its band. Vertex
/// positions are accurate to about one lattice step; normals are normalised central
/// differences of the samples. Memory: about 24 bytes per lattice point while it runs (400 MB
/// at 256 points along every axis).
pub fn isosurface(
    domain: &Aabb,
    resolution: u32,
    field: impl Fn([f64; 3]) -> Option<f64> + Sync,
) -> SurfaceMesh {
    let lattice = Lattice::new(domain, resolution);
    let values: Vec<Option<f64>> = (0..lattice.len())
        .into_par_iter()
        .with_min_len(4096)
        .map(|l| field(lattice.point(lattice.delinearize(l))).filter(|v| !v.is_nan()))
        .collect();
    // Samples without a value are far outside; scale so f32 keeps the interpolation exact
    // enough (values in lattice steps).
    let samples: Vec<f32> = values
        .iter()
        .map(|v| v.map_or(1.0e3, |d| (d / lattice.step).clamp(-1.0e3, 1.0e3)) as f32)
        .collect();
    let shape = RuntimeShape::<u32, 3>::new(lattice.dims);
    let mut buffer = SurfaceNetsBuffer::default();
    surface_nets(
        &samples,
        &shape,
        [0; 3],
        lattice.dims.map(|d| d - 1),
        &mut buffer,
    );
    // Keep the vertices whose lattice cell has a value at all 8 corners.
    let mut remap = vec![u32::MAX; buffer.positions.len()];
    let mut out = SurfaceMesh::default();
    for (v, corner) in buffer.surface_points.iter().enumerate() {
        let complete = (0..8u32).all(|c| {
            let q = [0, 1, 2].map(|a| (corner[a] + ((c >> a) & 1)).min(lattice.dims[a] - 1));
            values[shape.linearize(q) as usize].is_some()
        });
        if !complete {
            continue;
        }
        remap[v] = out.positions.len() as u32;
        let p = buffer.positions[v];
        out.positions
            .push([0, 1, 2].map(|a| (lattice.origin[a] + f64::from(p[a]) * lattice.step) as f32));
        let n = buffer.normals[v];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        out.normals.push(if len > 0.0 {
            n.map(|x| x / len)
        } else {
            [0.0; 3]
        });
    }
    for t in buffer.indices.chunks_exact(3) {
        let t = [
            remap[t[0] as usize],
            remap[t[1] as usize],
            remap[t[2] as usize],
        ];
        if t.iter().all(|&i| i != u32::MAX) {
            // fast-surface-nets winds its triangles counter-clockwise seen from the positive
            // (outer) side, as `SurfaceMesh` wants them.
            out.triangles.push(t);
        }
    }
    out
}

/// The zero isosurface of an hp-SDF in its query frame (see [`isosurface`]).
pub fn hp_sdf_surface(view: &HpSdfView<'_>, resolution: u32) -> SurfaceMesh {
    let sdf = HpSdfRef::from_view(view);
    isosurface(&sdf.domain(), resolution, |p| {
        Some(sdf.distance(&Point3::new(p[0], p[1], p[2])))
    })
}

/// A box with the degree and depth of the cell it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellBox {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
    /// Polynomial degree of the cell's field (0 for a density-map cell).
    pub degree: u32,
    /// Octree depth (0 for a base cell).
    pub depth: u32,
}

/// Every leaf cell of an hp-SDF, in the query frame, in tree order: roots in grid order
/// (x fastest), each subtree depth first with children in the order of their octant bits
/// (x = bit 0, y = bit 1, z = bit 2). Iterative; the depth cap only guards the loop
/// (validation bounds the depth by `l_max`).
pub fn hp_sdf_cells(view: &HpSdfView<'_>) -> Vec<CellBox> {
    let domain = view.domain();
    let grid = view.grid();
    let e = domain.extent();
    let base = [0, 1, 2].map(|a| e[a] / f64::from(grid[a].max(1)));
    let nodes = view.nodes();
    let to_query = view.query_map().inverse();
    let mut out = Vec::with_capacity(view.leaf_count());
    let roots = (grid.iter().map(|&g| g as usize).product::<usize>()).min(nodes.len());
    // (node, depth, lower corner in the field frame); children pushed in reverse so that they
    // pop in octant order.
    let mut stack: Vec<(u64, u32, [f64; 3])> = Vec::new();
    for r in 0..roots {
        let (nx, ny) = (grid[0] as usize, grid[1] as usize);
        let ijk = [r % nx, (r / nx) % ny, r / (nx * ny)];
        let min = [0, 1, 2].map(|a| domain.min[a] + ijk[a] as f64 * base[a]);
        stack.push((nodes[r], 0, min));
        while let Some((node, depth, min)) = stack.pop() {
            let size = base.map(|b| b / f64::from(1u32 << depth.min(31)));
            if node & LEAF_BIT != 0 || depth > view.l_max() {
                let (_, degree) = unpack_leaf(node);
                let max = [0, 1, 2].map(|a| min[a] + size[a]);
                out.push(CellBox {
                    min: to_query.apply(min),
                    max: to_query.apply(max),
                    degree,
                    depth,
                });
                continue;
            }
            for k in (0..8u32).rev() {
                let child = usize::try_from(node)
                    .ok()
                    .and_then(|n| n.checked_add(k as usize))
                    .and_then(|i| nodes.get(i));
                if let Some(&child) = child {
                    let cmin = [0, 1, 2].map(|a| min[a] + f64::from((k >> a) & 1) * 0.5 * size[a]);
                    stack.push((child, depth + 1, cmin));
                }
            }
        }
    }
    out
}

/// The kept cells of a density map, in brick order (bricks x fastest, then the cells of a
/// brick x fastest).
pub fn density_cells(view: &DensityMapView<'_>) -> Vec<CellBox> {
    let domain = view.domain();
    let grid = view.grid();
    let e = domain.extent();
    let h = [0, 1, 2].map(|a| e[a] / f64::from(grid[a].max(1)));
    view.kept_cell_indices()
        .map(|(_, cell)| {
            let min = [0, 1, 2].map(|a| domain.min[a] + cell[a] as f64 * h[a]);
            CellBox {
                min,
                max: [0, 1, 2].map(|a| min[a] + h[a]),
                degree: 0,
                depth: 0,
            }
        })
        .collect()
}

/// The zero level set of a density map's Φ (see [`isosurface`]; no surface outside the kept
/// cells).
pub fn density_surface(
    map: &seam_runtime::boundary::DensityMapRef<'_>,
    resolution: u32,
) -> SurfaceMesh {
    isosurface(&map.domain(), resolution, |p| {
        map.phi(&Point3::new(p[0], p[1], p[2]))
    })
}

/// Counts of a small non-negative integer: `counts[v]` is how often `v` occurs.
pub fn histogram(values: impl Iterator<Item = u32>) -> Vec<u64> {
    let mut counts: Vec<u64> = Vec::new();
    for v in values {
        let v = v as usize;
        if v >= counts.len() {
            counts.resize(v + 1, 0);
        }
        counts[v] += 1;
    }
    counts
}

/// A point of a coarse lattice with the field's value and gradient there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientSample {
    /// The point.
    pub point: [f64; 3],
    /// The signed distance.
    pub distance: f64,
    /// Its gradient (unit length where the field is a true distance).
    pub gradient: [f64; 3],
}

/// Distance and gradient of an hp-SDF at the points of its [`Lattice`] with `per_axis` points
/// along the longest axis, kept where the distance is within `band` of the surface.
pub fn gradient_samples(view: &HpSdfView<'_>, per_axis: u32, band: f64) -> Vec<GradientSample> {
    let sdf = HpSdfRef::from_view(view);
    let lattice = Lattice::new(&sdf.domain(), per_axis);
    (0..lattice.len())
        .into_par_iter()
        .with_min_len(256)
        .filter_map(|l| {
            let p = lattice.point(lattice.delinearize(l));
            let (d, g) = sdf.distance_and_gradient(&Point3::new(p[0], p[1], p[2]));
            (d.abs() <= band).then_some(GradientSample {
                point: p,
                distance: d,
                gradient: [g.x, g.y, g.z],
            })
        })
        .collect()
}

/// The triangles of a tet mesh's boundary with only the vertices they use (renumbered in
/// order of first use); normals are area-weighted averages of the faces at each vertex.
pub fn boundary_surface(vertices: &[[f64; 3]], boundary: &[[u32; 3]]) -> SurfaceMesh {
    let mut remap = vec![u32::MAX; vertices.len()];
    let mut out = SurfaceMesh::default();
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    for tri in boundary {
        // A triangle naming a vertex that does not exist is left out (the indexing below is
        // then in range).
        if tri.iter().any(|&v| v as usize >= vertices.len()) {
            continue;
        }
        let [a, b, c] = tri.map(|v| vertices[v as usize]);
        let t = tri.map(|v| {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out.positions.len() as u32;
                out.positions.push(vertices[v as usize].map(|x| x as f32));
                normals.push(Vector3::zeros());
            }
            remap[v as usize]
        });
        let n = triangle_normal(a, b, c);
        for &i in &t {
            normals[i as usize] += n;
        }
        out.triangles.push(t);
    }
    out.normals = normals.into_iter().map(unit_f32).collect();
    out
}

/// Every tetrahedron shrunk towards its centroid by `factor` (0 < factor ≤ 1) as 4 outward
/// triangles with their own 12 vertices (flat normals), tetrahedron `t` owning vertices
/// `12 t .. 12 t + 12`, so that a per-tetrahedron colour repeated 12 times colours it.
pub fn shrunken_tets(vertices: &[[f64; 3]], tets: &[[u32; 4]], factor: f64) -> SurfaceMesh {
    let mut out = SurfaceMesh {
        positions: Vec::with_capacity(12 * tets.len()),
        normals: Vec::with_capacity(12 * tets.len()),
        triangles: Vec::with_capacity(4 * tets.len()),
    };
    for tet in tets {
        let p = tet.map(|i| vertices.get(i as usize).copied().unwrap_or([0.0; 3]));
        let c = [0, 1, 2].map(|a| 0.25 * (p[0][a] + p[1][a] + p[2][a] + p[3][a]));
        let q = p.map(|x| [0, 1, 2].map(|a| c[a] + factor * (x[a] - c[a])));
        for face in FACES {
            let base = out.positions.len() as u32;
            let [a, b, d] = face.map(|k| q[k]);
            let n = unit_f32(triangle_normal(a, b, d));
            for x in [a, b, d] {
                out.positions.push(x.map(|v| v as f32));
                out.normals.push(n);
            }
            out.triangles.push([base, base + 1, base + 2]);
        }
    }
    out
}

/// The unit vector along `n` in single precision (zero for the zero vector).
fn unit_f32(n: Vector3<f64>) -> [f32; 3] {
    n.try_normalize(0.0)
        .map_or([0.0; 3], |u| [u.x as f32, u.y as f32, u.z as f32])
}

/// The (unnormalised) normal of the triangle `a b c`, by the right-hand rule.
fn triangle_normal(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Vector3<f64> {
    let (a, b, c) = (Vector3::from(a), Vector3::from(b), Vector3::from(c));
    (b - a).cross(&(c - a))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(p: [f64; 3]) -> f64 {
        (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0
    }

    #[test]
    fn lattice_spans_the_longest_axis_with_square_steps() {
        let l = Lattice::new(&Aabb::new([0.0, 0.0, 0.0], [4.0, 2.0, 1.0]), 9);
        assert_eq!(l.dims, [9, 5, 3]);
        assert_eq!(l.step, 0.5);
        assert_eq!(l.point([8, 4, 2]), [4.0, 2.0, 1.0]);
        assert_eq!(l.delinearize(9 * 5 + 9 + 1), [1, 1, 1]);
        let l = Lattice::new(&Aabb::new([0.0; 3], [1.0, 0.3, 1.0]), 11);
        // 0.3 holds 3 steps of 0.1 (4 points), centred.
        assert_eq!(l.dims[1], 4);
        assert!((l.origin[1] - 0.0).abs() < 1e-12);
    }

    #[test]
    fn sphere_surface_lies_on_the_sphere_and_faces_outward() {
        let domain = Aabb::new([-1.3; 3], [1.3; 3]);
        let mesh = isosurface(&domain, 53, |p| Some(sphere(p)));
        let step = 2.6 / 52.0;
        assert!(mesh.triangles.len() > 1000);
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            let p = p.map(f64::from);
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((r - 1.0).abs() < 0.5 * step, "vertex at radius {r}");
            // The normal is the radial direction (central differences of a smooth field).
            let dot =
                (p[0] * f64::from(n[0]) + p[1] * f64::from(n[1]) + p[2] * f64::from(n[2])) / r;
            assert!(dot > 0.95, "normal off the radius by acos({dot})");
        }
        let exact = 4.0 / 3.0 * std::f64::consts::PI;
        let v = mesh.signed_volume();
        assert!((v - exact).abs() < 0.02 * exact, "volume {v} vs {exact}");
        // Closed: every edge is shared by two triangles running it in opposite directions.
        let mut edges = std::collections::HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1);
            assert_eq!(edges.get(&(b, a)), Some(&1), "open edge {a}-{b}");
        }
    }

    #[test]
    fn samples_without_value_cut_the_surface_but_make_none() {
        let domain = Aabb::new([-1.3; 3], [1.3; 3]);
        // Only the band |d| < 0.3 has values: the surface is the sphere, nothing at the band's
        // inner edge (where the field would jump from negative to "no value").
        let banded = isosurface(&domain, 53, |p| {
            let d = sphere(p);
            (d.abs() < 0.3).then_some(d)
        });
        let full = isosurface(&domain, 53, |p| Some(sphere(p)));
        assert_eq!(banded.triangles.len(), full.triangles.len());
        // The upper half only: the cut leaves an open hemisphere, every vertex on the sphere.
        let half = isosurface(&domain, 53, |p| (p[2] > 0.0).then_some(sphere(p)));
        assert!(!half.is_empty() && half.triangles.len() < full.triangles.len() / 2 + 50);
        assert!(half.positions.iter().all(|p| {
            let r = p.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt();
            (r - 1.0).abs() < 0.03
        }));
    }

    #[test]
    fn shrunken_tets_keep_their_orientation_and_volume_scales_by_the_cube() {
        let v = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let mesh = shrunken_tets(&v, &[[0, 1, 2, 3]], 0.5);
        assert_eq!((mesh.positions.len(), mesh.triangles.len()), (12, 4));
        let exact = 1.0 / 6.0 * 0.125;
        assert!((mesh.signed_volume() - exact).abs() < 1e-7);
        let b = boundary_surface(&v, &[[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]);
        assert_eq!(b.positions.len(), 4);
        // A triangle naming a missing vertex is left out, not a panic.
        let bad = boundary_surface(&v, &[[7, 2, 3], [1, 2, 3]]);
        assert_eq!((bad.triangles.len(), bad.positions.len()), (1, 3));
        assert!((b.signed_volume() - 1.0 / 6.0).abs() < 1e-7);
    }

    #[test]
    fn histogram_counts_each_value() {
        assert_eq!(histogram([2, 0, 2, 5].into_iter()), [1, 0, 2, 0, 0, 1]);
        assert!(histogram(std::iter::empty()).is_empty());
    }
}
