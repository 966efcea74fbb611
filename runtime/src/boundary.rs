//! SPH boundaries from density maps (thesis chapter 7, Sect. 7.5): constant-time lookup of
//! the boundary density ρB, the signed distance Φ, their gradients, and the boundary volume.
//!
//! One lookup locates the cell in O(1), gathers its 32 node values of every field from the 8
//! owners (see `seam_formats::density_map`), evaluates the 32 serendipity shape functions and
//! their gradients once, and applies them to all fields.
//!
//! Points outside the kept cells (beyond `Φ ≥ 2r` or deeper than `Φ ≤ −r` when the map was
//! baked, or outside the grid) get `ρB = 0`, `∇ρB = 0`, volume 0, `Φ = +∞` and `∇Φ = 0`, and
//! [`BoundarySample::in_band`] is `false`. Inside, ρB and the volume are clamped at 0 (the cubic
//! interpolant may undershoot by a hair where the density fades out).

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use seam_formats::density_map::{
    BRICK, BRICK_OWNERS, DensityMapView, NO_SLOT, NodeValues, OWNED, brick_counts,
};
use seam_formats::lanes::F64x2;
use seam_formats::{Aabb, Container, Result};
use yoke::{Yoke, Yokeable};

use crate::serendipity::{self, Lanes};

/// The fields of a density map at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundarySample {
    /// Signed distance Φ (+∞ outside the kept cells).
    pub phi: f64,
    /// ∇Φ.
    pub grad_phi: Vector3<f64>,
    /// Boundary density ρB.
    pub rho: f64,
    /// ∇ρB.
    pub grad_rho: Vector3<f64>,
    /// Boundary volume (Bender et al. 2019), when the map has it; 0 otherwise.
    pub volume: f64,
    /// Gradient of the volume.
    pub grad_volume: Vector3<f64>,
    /// `false` outside the kept cells.
    pub in_band: bool,
}

impl BoundarySample {
    /// The value outside the kept cells.
    pub const OUTSIDE: BoundarySample = BoundarySample {
        phi: f64::INFINITY,
        grad_phi: Vector3::new(0.0, 0.0, 0.0),
        rho: 0.0,
        grad_rho: Vector3::new(0.0, 0.0, 0.0),
        volume: 0.0,
        grad_volume: Vector3::new(0.0, 0.0, 0.0),
        in_band: false,
    };
}

/// A density map borrowed from a container.
#[derive(Debug, Clone, Copy, Yokeable)]
pub struct DensityMapRef<'a> {
    view: DensityMapView<'a>,
    min: [f64; 3],
    inv_h: [f64; 3],
    grid: [u32; 3],
    counts: [usize; 3],
    fields: usize,
}

impl<'a> DensityMapRef<'a> {
    /// Validates `container` as a density map and prepares it for lookups.
    pub fn new(container: &'a Container) -> Result<Self> {
        let view = DensityMapView::new(container)?;
        let d = view.domain();
        let e = d.extent();
        let grid = view.grid();
        Ok(DensityMapRef {
            view,
            min: d.min,
            inv_h: [0, 1, 2].map(|a| f64::from(grid[a]) / e[a]),
            grid,
            counts: brick_counts(grid),
            fields: view.fields(),
        })
    }

    /// The grid's box.
    pub fn domain(&self) -> Aabb {
        self.view.domain()
    }

    /// Support radius r.
    pub fn radius(&self) -> f64 {
        self.view.radius()
    }

    /// Rest density ρ0.
    pub fn rest_density(&self) -> f64 {
        self.view.rest_density()
    }

    /// `true` when the map stores the boundary volume.
    pub fn has_volume(&self) -> bool {
        self.fields >= 3
    }

    /// The validated view.
    pub fn view(&self) -> &DensityMapView<'a> {
        &self.view
    }

    #[inline(always)]
    fn slot_of(&self, owner: [usize; 3]) -> u32 {
        let b = [owner[0] / BRICK, owner[1] / BRICK, owner[2] / BRICK];
        let idx = b[0] + self.counts[0] * (b[1] + self.counts[1] * b[2]);
        self.view.bricks().get(idx).copied().unwrap_or(NO_SLOT)
    }

    /// The kept cell containing `x`, the isoparametric coordinates of `x` in it, and the slot
    /// of the cell's brick.
    #[inline(always)]
    fn locate(&self, x: [f64; 3]) -> Option<([usize; 3], [f64; 3], u32)> {
        let mut cell = [0usize; 3];
        let mut t = [0.0; 3];
        for a in 0..3 {
            let u = (x[a] - self.min[a]) * self.inv_h[a];
            if !(u >= 0.0 && u <= f64::from(self.grid[a])) {
                return None;
            }
            let c = (u as u32).min(self.grid[a] - 1);
            cell[a] = c as usize;
            t[a] = 2.0 * (u - f64::from(c)) - 1.0;
        }
        let slot = self.slot_of(cell);
        if slot == NO_SLOT {
            return None;
        }
        let bit = cell[0] % BRICK + BRICK * (cell[1] % BRICK + BRICK * (cell[2] % BRICK));
        let mask = self.view.kept().get(slot as usize).copied().unwrap_or(0);
        (mask >> bit & 1 == 1).then_some((cell, t, slot))
    }

    /// The blocks of the 8 owners of `cell` (`d = dx + 2 dy + 4 dz`): `OWNED` nodes of `NF`
    /// values each. `slot` is the slot of the cell's own brick (owner 0's). `None` only for an
    /// owner that is not stored, which validation rules out for kept cells.
    ///
    /// Owner `d` lies in the cell's brick or, along each axis where the cell sits on the
    /// brick's last layer and `d` steps forward, in the next brick: the brick index and the
    /// owner's place in its brick follow from the cell's with a carry per axis, and only
    /// the slot is read from the `bricks` table.
    #[inline(always)]
    fn owners<'v, T, const NF: usize>(
        &self,
        v: &'v [T],
        cell: [usize; 3],
        slot: u32,
    ) -> Option<[&'v [[T; NF]; OWNED]; 8]> {
        let (nodes, _) = v.as_chunks::<NF>();
        let local = cell.map(|c| c % BRICK);
        let brick = cell.map(|c| c / BRICK);
        let first = brick[0] + self.counts[0] * (brick[1] + self.counts[1] * brick[2]);
        let at = (first, local, slot);
        Some([
            self.owner_block::<T, NF, 0>(nodes, at)?,
            self.owner_block::<T, NF, 1>(nodes, at)?,
            self.owner_block::<T, NF, 2>(nodes, at)?,
            self.owner_block::<T, NF, 3>(nodes, at)?,
            self.owner_block::<T, NF, 4>(nodes, at)?,
            self.owner_block::<T, NF, 5>(nodes, at)?,
            self.owner_block::<T, NF, 6>(nodes, at)?,
            self.owner_block::<T, NF, 7>(nodes, at)?,
        ])
    }

    /// The block of owner `D` of the cell at `(first, local, slot)`: the index of the cell's
    /// brick, the cell's place in it, and the brick's slot ([`Self::owners`]).
    #[inline(always)]
    fn owner_block<'v, T, const NF: usize, const D: usize>(
        &self,
        nodes: &'v [[T; NF]],
        (first, local, slot): (usize, [usize; 3], u32),
    ) -> Option<&'v [[T; NF]; OWNED]> {
        let step = [1, self.counts[0], self.counts[0] * self.counts[1]];
        let (mut index, mut place) = (first, 0);
        for a in 0..3 {
            let l = local[a] + (D >> a & 1);
            index += (l / BRICK) * step[a];
            place += (l % BRICK) * [1, BRICK, BRICK * BRICK][a];
        }
        let s = if D == 0 {
            slot
        } else {
            *self.view.bricks().get(index)?
        };
        if s == NO_SLOT {
            return None;
        }
        let base = (s as usize * BRICK_OWNERS + place) * OWNED;
        nodes.get(base..)?.first_chunk::<OWNED>()
    }

    /// The fields in the lanes of `L`, and with `G` their gradients (isoparametric), at `t`
    /// in `cell`, for `NF` values per node stored as `T`.
    ///
    /// The 32 node values are read in place from the 8 owners' blocks: corner `d` is node 0
    /// of owner `d`; the x-edge pair of edge `(dy, dz)` nodes 1, 2 of owner `(0, dy, dz)`;
    /// the y-edges nodes 3, 4 of `(dx, 0, dz)`; the z-edges nodes 5, 6 of `(dx, dy, 0)`.
    #[inline(always)]
    fn interpolate<T: Copy + Into<f64>, L: NodeLanes, const NF: usize, const G: bool>(
        &self,
        v: &[T],
        (cell, t, slot): ([usize; 3], [f64; 3], u32),
    ) -> Option<(L, [L; 3])> {
        let owners = self.owners::<T, NF>(v, cell, slot)?;
        let value = |i: usize| {
            let (d, k) = owner_of_node(i);
            L::load(&owners[d][k])
        };
        Some(serendipity::interpolate_nodes::<L, G>(t, value))
    }

    /// The fields in the lanes of `L`, and with `G` their gradients (isoparametric), at `t`
    /// in `cell`.
    #[inline(always)]
    fn fields_at<L: NodeLanes, const G: bool>(
        &self,
        at: ([usize; 3], [f64; 3], u32),
    ) -> Option<(L, [L; 3])> {
        // The stride as a constant, so that every index into an owner's block is known at
        // compile time.
        match (self.view.nodes(), self.fields >= 3) {
            (NodeValues::F32(v), false) => self.interpolate::<f32, L, 2, G>(v, at),
            (NodeValues::F32(v), true) => self.interpolate::<f32, L, 3, G>(v, at),
            (NodeValues::F64(v), false) => self.interpolate::<f64, L, 2, G>(v, at),
            (NodeValues::F64(v), true) => self.interpolate::<f64, L, 3, G>(v, at),
        }
    }

    /// All fields and gradients at `p` (the map's frame, source mesh units).
    #[inline]
    pub fn sample(&self, p: &Point3<f64>) -> BoundarySample {
        let Some(at) = self.locate([p.x, p.y, p.z]) else {
            return BoundarySample::OUTSIDE;
        };
        // Φ and ρB share one two-lane register; with a volume, three array lanes.
        let fields = if self.fields >= 3 {
            self.fields_at::<[f64; 3], true>(at).map(NodeLanes::fields3)
        } else {
            self.fields_at::<F64x2, true>(at).map(NodeLanes::fields3)
        };
        let Some((val, grad)) = fields else {
            return BoundarySample::OUTSIDE;
        };
        // dξ/dx = 2/h per axis.
        let s = [
            2.0 * self.inv_h[0],
            2.0 * self.inv_h[1],
            2.0 * self.inv_h[2],
        ];
        let world = |g: [f64; 3]| Vector3::new(g[0] * s[0], g[1] * s[1], g[2] * s[2]);
        // Cubic interpolation can undershoot slightly where the density fades out at Φ ≈ 2r;
        // a boundary density is never negative.
        let (rho, grad_rho) = if val[1] > 0.0 {
            (val[1], world(grad[1]))
        } else {
            (0.0, Vector3::zeros())
        };
        let (volume, grad_volume) = if val[2] > 0.0 {
            (val[2], world(grad[2]))
        } else {
            (0.0, Vector3::zeros())
        };
        BoundarySample {
            phi: val[0],
            grad_phi: world(grad[0]),
            rho,
            grad_rho,
            volume,
            grad_volume,
            in_band: true,
        }
    }

    /// The first `F` fields (Φ, then ρB) at `p` without gradients; `None` outside the kept
    /// cells.
    #[inline(always)]
    fn values<L: NodeLanes>(&self, p: &Point3<f64>) -> Option<L> {
        let at = self.locate([p.x, p.y, p.z])?;
        self.fields_at::<L, false>(at).map(|(v, _)| v)
    }

    /// Only Φ at `p` (no gradients), `None` outside the kept cells.
    #[inline]
    pub fn phi(&self, p: &Point3<f64>) -> Option<f64> {
        self.values::<[f64; 1]>(p).map(|v| v[0])
    }

    /// Only ρB at `p` (cheaper: no gradients).
    #[inline]
    pub fn density(&self, p: &Point3<f64>) -> f64 {
        self.values::<F64x2>(p).map_or(0.0, |v| v.second().max(0.0))
    }

    /// The fields at `p` for a rigid body whose map frame is rotated by `rotation` and
    /// translated by `translation` (its centre `c`): the map is evaluated at `Rᵀ(p − c)` and
    /// the gradients are rotated back into the world frame.
    #[inline]
    pub fn sample_rigid(
        &self,
        p: &Point3<f64>,
        rotation: &UnitQuaternion<f64>,
        translation: &Vector3<f64>,
    ) -> BoundarySample {
        let local = rotation.inverse_transform_vector(&(p.coords - translation));
        let mut s = self.sample(&Point3::from(local));
        if s.in_band {
            s.grad_phi = rotation * s.grad_phi;
            s.grad_rho = rotation * s.grad_rho;
            s.grad_volume = rotation * s.grad_volume;
        }
        s
    }

    /// [`DensityMapRef::sample`] for many points, in parallel.
    pub fn sample_many(&self, points: &[Point3<f64>], out: &mut [BoundarySample]) {
        points
            .par_chunks(1024)
            .zip(out.par_chunks_mut(1024))
            .for_each(|(points, out)| {
                for (p, o) in points.iter().zip(out) {
                    *o = self.sample(p);
                }
            });
    }
}

/// Lane types a lookup can read node values into.
trait NodeLanes: Lanes {
    /// The first lanes' fields of one node (`NF ≥ 2` values stored as `T`).
    fn load<T: Copy + Into<f64>, const NF: usize>(node: &[T; NF]) -> Self;
    /// The first three lanes of a value and its gradient, per field (zero where the lanes
    /// end): `([Φ, ρB, V], [∇Φ, ∇ρB, ∇V])`.
    fn fields3(lanes: (Self, [Self; 3])) -> ([f64; 3], [[f64; 3]; 3]);
}

impl<const F: usize> NodeLanes for [f64; F] {
    #[inline(always)]
    fn load<T: Copy + Into<f64>, const NF: usize>(node: &[T; NF]) -> Self {
        let mut out = [0.0; F];
        for (o, &x) in out.iter_mut().zip(node) {
            *o = x.into();
        }
        out
    }
    #[inline(always)]
    fn fields3((value, grad): (Self, [Self; 3])) -> ([f64; 3], [[f64; 3]; 3]) {
        let lane = |v: &[f64; F], f: usize| v.get(f).copied().unwrap_or(0.0);
        let mut val = [0.0; 3];
        let mut g = [[0.0; 3]; 3];
        for f in 0..3 {
            val[f] = lane(&value, f);
            g[f] = [lane(&grad[0], f), lane(&grad[1], f), lane(&grad[2], f)];
        }
        (val, g)
    }
}

impl NodeLanes for F64x2 {
    #[inline(always)]
    fn load<T: Copy + Into<f64>, const NF: usize>(node: &[T; NF]) -> Self {
        F64x2::new(node[0].into(), node[1].into())
    }
    #[inline(always)]
    fn fields3((value, grad): (Self, [Self; 3])) -> ([f64; 3], [[f64; 3]; 3]) {
        let [g0, g1, g2] = grad.map(F64x2::to_array);
        (
            [value.first(), value.second(), 0.0],
            [[g0[0], g1[0], g2[0]], [g0[1], g1[1], g2[1]], [0.0; 3]],
        )
    }
}

/// The owner `d = dx + 2 dy + 4 dz` of a cell, and the node slot `k` in that owner's
/// block, that hold element node `i` (see `seam_formats::density_map`).
#[inline(always)]
const fn owner_of_node(i: usize) -> (usize, usize) {
    if i < 8 {
        return (i, 0);
    }
    // Edge `e` of the edges along `axis`; its bits are the other two axes' offsets.
    let (axis, e, s) = ((i - 8) / 8, (i - 8) % 8 / 2, i % 2);
    let (b0, b1) = (e & 1, e >> 1);
    match axis {
        0 => (2 * b0 + 4 * b1, 1 + s),
        1 => (b0 + 4 * b1, 3 + s),
        _ => (b0 + 2 * b1, 5 + s),
    }
}

/// A density map that owns its (memory-mapped) container; share one between many boundary
/// instances with an `Arc`.
///
/// ```no_run
/// use nalgebra::Point3;
/// use seam_runtime::boundary::DensityMap;
/// let map = DensityMap::open("tank.seam")?;
/// let s = map.get().sample(&Point3::new(0.0, 0.1, 0.0));
/// println!("ρB = {}, ∇ρB = {:?}", s.rho, s.grad_rho);
/// # Ok::<(), seam_formats::Error>(())
/// ```
pub struct DensityMap {
    map: Yoke<DensityMapRef<'static>, Arc<Container>>,
}

impl std::fmt::Debug for DensityMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DensityMap")
            .field("grid", &self.get().view().grid())
            .field("kept_cells", &self.get().view().kept_cells())
            .finish()
    }
}

impl DensityMap {
    /// Maps the asset at `path` and validates it.
    pub fn open(path: impl AsRef<Path>) -> Result<DensityMap> {
        DensityMap::from_container(Arc::new(Container::open(path)?))
    }

    /// Uses an already opened container.
    pub fn from_container(container: Arc<Container>) -> Result<DensityMap> {
        let map = Yoke::try_attach_to_cart(container, |c: &Container| DensityMapRef::new(c))?;
        Ok(DensityMap { map })
    }

    /// The lookup view.
    #[inline]
    pub fn get(&self) -> &DensityMapRef<'_> {
        self.map.get()
    }

    /// See [`DensityMapRef::sample`].
    #[inline]
    pub fn sample(&self, p: &Point3<f64>) -> BoundarySample {
        self.get().sample(p)
    }
}
