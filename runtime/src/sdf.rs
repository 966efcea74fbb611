//! Constant-time queries of hp-adaptive signed distance fields (thesis chapter 5).
//!
//! A query maps the point into the field frame, finds its base cell in O(1), descends the
//! octree (at most `l_max` steps) to a leaf, and evaluates the leaf's Legendre expansion in
//! `O(nc(p))` with the recurrences of [`crate::legendre`] shared between value and gradient.
//!
//! Points outside the domain get the distance to the domain box plus the field value at the
//! nearest point of the box: continuous everywhere, exact in the far field of a convex domain
//! up to the error at the boundary, and never NaN. Its gradient is the exact gradient of that
//! extension: the field's gradient along axes where the point is inside the box's slab, and
//! the direction away from the box along the others.

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use seam_formats::hp_sdf::{Coeffs, FrameMap, HpSdfView, LEAF_BIT, QuantizedLeaf, unpack_leaf};

// A validated leaf's degree is at most the format's maximum; the query clamps it to the
// evaluation's, which must not be lower, or a quantized leaf's size would be misread.
const _: () = assert!(legendre::MAX_DEGREE as u32 >= seam_formats::hp_sdf::MAX_DEGREE);
use seam_formats::{Aabb, Container, Result};
use yoke::{Yoke, Yokeable};

use crate::legendre::{self, MAX_DEGREE};

/// An hp-SDF borrowed from a container the caller keeps alive.
///
/// All query methods live here; [`HpSdf`] owns its container and hands out this view.
#[derive(Debug, Clone, Copy, Yokeable)]
pub struct HpSdfRef<'a> {
    nodes: &'a [u64],
    leaf_count: usize,
    coeffs: Coeffs<'a>,
    domain: Aabb,
    grid: [u32; 3],
    /// `grid[a] − 1` as the largest base cell index per axis.
    last: [usize; 3],
    inv_base: [f64; 3],
    query_map: FrameMap,
    mesh_map: FrameMap,
    /// `1 / query_map.scale` and `1 / mesh_map.scale`.
    inv_scales: [f64; 2],
    max_degree: u32,
}

/// The leaf that holds a point: its coefficient slice, degree, the point in reference
/// coordinates, and the scale from reference to field-frame derivatives.
struct Located {
    offset: usize,
    degree: usize,
    t: [f64; 3],
    scale: [f64; 3],
}

impl<'a> HpSdfRef<'a> {
    /// Validates `container` as an hp-SDF (see [`HpSdfView`]) and prepares it for queries.
    pub fn new(container: &'a Container) -> Result<Self> {
        Ok(HpSdfRef::from_view(&HpSdfView::new(container)?))
    }

    /// Prepares a validated view for queries.
    pub fn from_view(view: &HpSdfView<'a>) -> Self {
        let domain = view.domain();
        let grid = view.grid();
        let e = domain.extent();
        HpSdfRef {
            nodes: view.nodes(),
            leaf_count: view.leaf_count(),
            coeffs: view.coeffs(),
            domain,
            grid,
            last: [0, 1, 2].map(|a| grid[a].saturating_sub(1) as usize),
            inv_base: [0, 1, 2].map(|a| f64::from(grid[a]) / e[a]),
            query_map: view.query_map(),
            mesh_map: view.mesh_map(),
            inv_scales: [1.0 / view.query_map().scale, 1.0 / view.mesh_map().scale],
            max_degree: view.p_max(),
        }
    }

    /// The domain in the query frame.
    pub fn domain(&self) -> Aabb {
        let inv = self.query_map.inverse();
        Aabb::new(inv.apply(self.domain.min), inv.apply(self.domain.max))
    }

    /// Number of leaf cells.
    pub fn leaf_count(&self) -> usize {
        self.leaf_count
    }

    /// Number of coefficients (counted from the leaves' degrees when they are quantized).
    pub fn coefficient_count(&self) -> usize {
        match self.coeffs {
            Coeffs::Quantized(_) => self
                .nodes
                .iter()
                .filter(|&&n| n & LEAF_BIT != 0)
                .map(|&n| legendre::coefficient_count(unpack_leaf(n).1 as usize))
                .sum(),
            c => c.len(),
        }
    }

    /// Bytes the coefficients take.
    pub fn coefficient_bytes(&self) -> usize {
        match self.coeffs {
            Coeffs::F64(c) => 8 * c.len(),
            Coeffs::F32(c) => 4 * c.len(),
            Coeffs::Quantized(c) => c.len(),
        }
    }

    /// The signed distance at `p` (query frame, the asset's own units).
    #[inline(always)]
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.field_distance(apply(&self.query_map, p)) * self.inv_scales[0]
    }

    /// The signed distance and its gradient at `p` (query frame).
    #[inline(always)]
    pub fn distance_and_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let (d, g) = self.field_distance_and_gradient(apply(&self.query_map, p));
        // The frame map is a uniform scale: distances scale by 1/s, gradients are unchanged.
        (d * self.inv_scales[0], Vector3::new(g[0], g[1], g[2]))
    }

    /// The signed distance at `p` given in the source mesh's own units (useful when the asset
    /// was baked with `--normalize`).
    pub fn distance_mesh_units(&self, p: &Point3<f64>) -> f64 {
        self.field_distance(apply(&self.mesh_map, p)) * self.inv_scales[1]
    }

    /// [`HpSdfRef::distance`] for many points, in parallel; `out.len()` must equal
    /// `points.len()` (extra entries on either side are left alone).
    pub fn distances(&self, points: &[Point3<f64>], out: &mut [f64]) {
        points
            .par_iter()
            .zip(out.par_iter_mut())
            .with_min_len(1024)
            .for_each(|(p, o)| *o = self.distance(p));
    }

    /// [`HpSdfRef::distance_and_gradient`] for many points, in parallel.
    pub fn distances_and_gradients(&self, points: &[Point3<f64>], out: &mut [(f64, Vector3<f64>)]) {
        points
            .par_iter()
            .zip(out.par_iter_mut())
            .with_min_len(1024)
            .for_each(|(p, o)| *o = self.distance_and_gradient(p));
    }

    /// Clamps a field-frame point into the domain; returns the clamped point and the squared
    /// distance to it, with the per-axis offsets. NaN coordinates clamp to the lower bound with
    /// no offset, infinite ones to a bound with an offset of ±f64::MAX, so that nothing
    /// becomes NaN.
    #[inline(never)]
    fn clamp(&self, x: [f64; 3]) -> ([f64; 3], [f64; 3], f64) {
        let mut q = [0.0; 3];
        let mut off = [0.0; 3];
        let mut out2 = 0.0;
        for a in 0..3 {
            let c = x[a].max(self.domain.min[a]).min(self.domain.max[a]);
            let o = x[a] - c;
            let o = if o.is_nan() {
                0.0
            } else {
                o.clamp(-f64::MAX, f64::MAX)
            };
            q[a] = c;
            off[a] = o;
            out2 += o * o;
        }
        (q, off, out2)
    }

    /// `true` when `x` lies in the closed domain (false for NaN).
    #[inline(always)]
    fn contains(&self, x: [f64; 3]) -> bool {
        let (lo, hi) = (self.domain.min, self.domain.max);
        x[0] >= lo[0]
            && x[0] <= hi[0]
            && x[1] >= lo[1]
            && x[1] <= hi[1]
            && x[2] >= lo[2]
            && x[2] <= hi[2]
    }

    /// Finds the leaf containing the field-frame point `q` (inside the domain).
    #[inline(always)]
    fn locate(&self, q: [f64; 3]) -> Located {
        let mut cell = [0u32; 3];
        let mut u = [0.0; 3];
        for a in 0..3 {
            let x = (q[a] - self.domain.min[a]) * self.inv_base[a];
            // `x` is in [0, grid]: the truncation is the floor, clamped to the last cell.
            let c = (x as u32).min(self.last[a] as u32);
            cell[a] = c;
            u[a] = x - f64::from(c);
        }
        let root = cell[0] as usize
            + self.grid[0] as usize * (cell[1] as usize + self.grid[1] as usize * cell[2] as usize);
        // A missing node (validation rules that out) reads as an empty leaf of degree 0.
        let mut node = self.nodes.get(root).copied().unwrap_or(LEAF_BIT);
        let mut scale = 2.0;
        while node & LEAF_BIT == 0 {
            // Branch-free octant selection: the octant of a random point is unpredictable.
            let mut child = node;
            for (a, ua) in u.iter_mut().enumerate() {
                let t = 2.0 * *ua;
                let upper = u64::from(t >= 1.0);
                child += upper << a;
                *ua = t - upper as f64;
            }
            scale *= 2.0;
            node = usize::try_from(child)
                .ok()
                .and_then(|c| self.nodes.get(c).copied())
                .unwrap_or(LEAF_BIT);
        }
        // The leaf record is in the node: no further memory access before the coefficients.
        let (offset, degree) = unpack_leaf(node);
        Located {
            offset: offset as usize,
            degree: (degree.min(self.max_degree) as usize).min(MAX_DEGREE),
            t: [2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0, 2.0 * u[2] - 1.0],
            scale: [
                scale * self.inv_base[0],
                scale * self.inv_base[1],
                scale * self.inv_base[2],
            ],
        }
    }

    /// The field value at a point inside the domain (field frame).
    #[inline(always)]
    fn inside_value(&self, q: [f64; 3]) -> f64 {
        let l = self.locate(q);
        match self.coeffs {
            Coeffs::F64(c) => legendre::eval_leaf(l.degree, c.get(l.offset..).unwrap_or(&[]), l.t),
            Coeffs::F32(c) => legendre::eval_leaf(l.degree, c.get(l.offset..).unwrap_or(&[]), l.t),
            // Validated at open: a leaf that does not parse cannot occur; 0 rather than a panic.
            Coeffs::Quantized(b) => QuantizedLeaf::read(b, l.offset, l.degree as u32)
                .map_or(0.0, |leaf| legendre::eval_leaf_quantized(&leaf, l.t)),
        }
    }

    #[inline(always)]
    fn inside_value_and_gradient(&self, q: [f64; 3]) -> (f64, [f64; 3]) {
        let l = self.locate(q);
        let (f, g) = match self.coeffs {
            Coeffs::F64(c) => {
                legendre::eval_leaf_with_gradient(l.degree, c.get(l.offset..).unwrap_or(&[]), l.t)
            }
            Coeffs::F32(c) => {
                legendre::eval_leaf_with_gradient(l.degree, c.get(l.offset..).unwrap_or(&[]), l.t)
            }
            Coeffs::Quantized(b) => QuantizedLeaf::read(b, l.offset, l.degree as u32)
                .map_or((0.0, [0.0; 3]), |leaf| {
                    legendre::eval_leaf_quantized_with_gradient(&leaf, l.t)
                }),
        };
        // d/dx = (dt/dx) d/dt with dt/dx = 2 / (leaf size) = `scale`.
        (f, [g[0] * l.scale[0], g[1] * l.scale[1], g[2] * l.scale[2]])
    }

    /// The signed distance at a field-frame point, with the continuous extension outside.
    #[inline(always)]
    pub fn field_distance(&self, x: [f64; 3]) -> f64 {
        // One evaluation site (not one per branch), so that the whole query inlines into the
        // caller's loop: an out-of-line query costs up to 1.8× as much there (cache misses of
        // consecutive queries stop overlapping).
        let (q, outside) = if self.contains(x) {
            (x, 0.0)
        } else {
            let (q, _, out2) = self.clamp(x);
            (q, out2.sqrt())
        };
        self.inside_value(q) + outside
    }

    /// The signed distance and gradient at a field-frame point.
    #[inline(always)]
    pub fn field_distance_and_gradient(&self, x: [f64; 3]) -> (f64, [f64; 3]) {
        let (q, off, outside) = if self.contains(x) {
            (x, [0.0; 3], 0.0)
        } else {
            let (q, off, out2) = self.clamp(x);
            (q, off, out2.sqrt())
        };
        let (f, mut g) = self.inside_value_and_gradient(q);
        if outside > 0.0 {
            for a in 0..3 {
                if off[a] != 0.0 {
                    g[a] = off[a] / outside;
                }
            }
        }
        (f + outside, g)
    }
}

/// `s·p + t` without array closures (which do not always inline).
#[inline(always)]
fn apply(m: &FrameMap, p: &Point3<f64>) -> [f64; 3] {
    [
        m.scale * p.x + m.translation[0],
        m.scale * p.y + m.translation[1],
        m.scale * p.z + m.translation[2],
    ]
}

/// An hp-SDF that owns its (memory-mapped) container.
///
/// ```no_run
/// use nalgebra::Point3;
/// use seam_runtime::sdf::HpSdf;
///
/// let sdf = HpSdf::open("bunny.seam")?;
/// let d = sdf.distance(&Point3::new(0.1, 0.2, 0.3));
/// let (d, n) = sdf.distance_and_gradient(&Point3::new(0.1, 0.2, 0.3));
/// # Ok::<(), seam_formats::Error>(())
/// ```
pub struct HpSdf {
    field: Yoke<HpSdfRef<'static>, Arc<Container>>,
}

impl std::fmt::Debug for HpSdf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HpSdf")
            .field("leaves", &self.get().leaf_count())
            .field("coefficients", &self.get().coefficient_count())
            .finish()
    }
}

impl HpSdf {
    /// Maps the asset at `path` (zero copy for raw sections) and validates it.
    pub fn open(path: impl AsRef<Path>) -> Result<HpSdf> {
        HpSdf::from_container(Arc::new(Container::open(path)?))
    }

    /// Uses an already opened container.
    pub fn from_container(container: Arc<Container>) -> Result<HpSdf> {
        let field = Yoke::try_attach_to_cart(container, |c: &Container| HpSdfRef::new(c))?;
        Ok(HpSdf { field })
    }

    /// The query view (cheap: a reference).
    #[inline(always)]
    pub fn get(&self) -> &HpSdfRef<'_> {
        self.field.get()
    }

    /// The container the field lives in.
    pub fn container(&self) -> &Container {
        self.field.backing_cart()
    }

    /// See [`HpSdfRef::distance`].
    #[inline(always)]
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.get().distance(p)
    }

    /// See [`HpSdfRef::distance_and_gradient`].
    #[inline(always)]
    pub fn distance_and_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        self.get().distance_and_gradient(p)
    }

    /// See [`HpSdfRef::distances`].
    pub fn distances(&self, points: &[Point3<f64>], out: &mut [f64]) {
        self.get().distances(points, out);
    }

    /// See [`HpSdfRef::distances_and_gradients`].
    pub fn distances_and_gradients(&self, points: &[Point3<f64>], out: &mut [(f64, Vector3<f64>)]) {
        self.get().distances_and_gradients(points, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seam_formats::hp_sdf::{CoeffsRef, HpSdfParts, coefficient_index, pack_leaf, writer};
    use seam_formats::{Manifest, SectionOptions};

    /// An octree over [0, 1]³ whose octant 0 is split again down to `depth`, every leaf holding
    /// the same affine function `f` in degrees 1 to 5.
    fn nested_corner(depth: usize, f: impl Fn([f64; 3]) -> f64, g: [f64; 3]) -> Vec<u8> {
        // Nodes level by level; the leaves' (degree, corner, size) until the coefficients are
        // laid out depth-first, as validation requires.
        let mut nodes = vec![1u64];
        let mut leaves = std::collections::HashMap::new();
        for level in 1..=depth {
            let h = 0.5f64.powi(level as i32);
            let first = nodes.len() as u64;
            for octant in 0..8u32 {
                if octant == 0 && level < depth {
                    nodes.push(first + 8);
                    continue;
                }
                let p = 1 + (level as u32 + octant) % 5;
                let corner = [0, 1, 2].map(|a| h * f64::from((octant >> a) & 1));
                leaves.insert(nodes.len(), (p, corner, h));
                nodes.push(0);
            }
        }
        let mut coeffs = Vec::new();
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            let Some(&(p, corner, h)) = leaves.get(&i) else {
                stack.extend((0..8).rev().map(|o| nodes[i] as usize + o));
                continue;
            };
            let centre = corner.map(|c| c + 0.5 * h);
            let mut c = vec![0.0; legendre::coefficient_count(p as usize)];
            // φ0³ = 2^(-3/2); φ1(t) φ0² = √(3/2) t / 2 with t = 2 (x − centre) / h.
            c[coefficient_index(p, 0, 0, 0)] = f(centre) * 8f64.sqrt();
            c[coefficient_index(p, 1, 0, 0)] = g[0] * h / 1.5f64.sqrt();
            c[coefficient_index(p, 0, 1, 0)] = g[1] * h / 1.5f64.sqrt();
            c[coefficient_index(p, 0, 0, 1)] = g[2] * h / 1.5f64.sqrt();
            nodes[i] = pack_leaf(coeffs.len() as u64, p);
            coeffs.extend(c);
        }
        let parts = HpSdfParts {
            domain: Aabb::new([0.0; 3], [1.0; 3]),
            grid: [1, 1, 1],
            limits: [5, depth as u32],
            nodes: &nodes,
            coeffs: CoeffsRef::F64(&coeffs),
            query_map: FrameMap::IDENTITY,
            mesh_map: FrameMap::IDENTITY,
        };
        writer(&parts, &Manifest::new("hp-sdf"), SectionOptions::RAW)
            .unwrap()
            .to_bytes()
            .unwrap()
    }

    #[test]
    fn every_depth_and_degree_finds_its_leaf() {
        // Leaves at depths 1..=6 and of degrees 1..=5 all hold one affine function: a query
        // that lands in the wrong leaf, keeps a wrong local coordinate or a wrong scale answers
        // a wrong value or gradient.
        let g = [1.0, -2.0, 0.5];
        let f = move |x: [f64; 3]| 0.3 + g[0] * x[0] + g[1] * x[1] + g[2] * x[2];
        let bytes = nested_corner(6, f, g);
        let c = Container::from_bytes(&bytes).unwrap();
        let s = HpSdfRef::new(&c).unwrap();
        assert_eq!(s.leaf_count(), 7 * 6 + 1);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for i in 0..4000i32 {
            // Half the points in the refined corner, at scales down to the deepest leaves.
            let scale = if i % 2 == 0 {
                1.0
            } else {
                0.5f64.powi(i / 2 % 7)
            };
            let x = [0, 1, 2].map(|_| scale * next());
            assert!((s.field_distance(x) - f(x)).abs() < 1e-12, "value at {x:?}");
            let (d, grad) = s.field_distance_and_gradient(x);
            assert!((d - f(x)).abs() < 1e-12, "value with gradient at {x:?}");
            for a in 0..3 {
                assert!(
                    (grad[a] - g[a]).abs() < 1e-10,
                    "gradient {a} at {x:?}: {grad:?}"
                );
            }
        }
    }
}
