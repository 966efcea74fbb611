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
use seam_formats::{Aabb, Container, Result};
use yoke::{Yoke, Yokeable};

use crate::serendipity::{self, NODES};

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

    /// Index of the first value of owner `owner` (validated to exist for kept cells).
    #[inline(always)]
    fn owner_base(&self, owner: [usize; 3]) -> Option<usize> {
        let slot = self.slot_of(owner);
        if slot == NO_SLOT {
            return None;
        }
        let l = [owner[0] % BRICK, owner[1] % BRICK, owner[2] % BRICK];
        let local = l[0] + BRICK * (l[1] + BRICK * l[2]);
        Some((slot as usize * BRICK_OWNERS + local) * OWNED * self.fields)
    }

    /// The kept cell containing `x` and the isoparametric coordinates of `x` in it.
    #[inline(always)]
    fn locate(&self, x: [f64; 3]) -> Option<([usize; 3], [f64; 3])> {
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
        (mask >> bit & 1 == 1).then_some((cell, t))
    }

    /// The 32 node values (element node order) of the first `F` fields of `cell`, read owner
    /// by owner straight from the node section (one owner's 7 nodes are contiguous).
    #[inline(always)]
    fn gather<T: Copy + Into<f64>, const F: usize>(
        &self,
        v: &[T],
        cell: [usize; 3],
    ) -> [[f64; NODES]; F] {
        // The stride as a constant, so that every index into an owner's block is checked at
        // compile time.
        if self.fields >= 3 {
            self.gather_strided::<T, F, 3>(v, cell)
        } else {
            self.gather_strided::<T, F, 2>(v, cell)
        }
    }

    /// [`Self::gather`] for `NF` values per node.
    #[inline(always)]
    fn gather_strided<T: Copy + Into<f64>, const F: usize, const NF: usize>(
        &self,
        v: &[T],
        cell: [usize; 3],
    ) -> [[f64; NODES]; F] {
        let mut out = [[0.0; NODES]; F];
        for d in 0..8 {
            let (dx, dy, dz) = (d & 1, d >> 1 & 1, d >> 2 & 1);
            // Validation guarantees the 8 owners of every kept cell; the checks stay cheap.
            let Some(base) = self.owner_base([cell[0] + dx, cell[1] + dy, cell[2] + dz]) else {
                continue;
            };
            let Some(owner) = v.get(base..base + OWNED * NF) else {
                continue;
            };
            let mut put = |node: usize, k: usize| {
                for (f, field) in out.iter_mut().enumerate().take(F.min(NF)) {
                    field[node] = owner[k * NF + f].into();
                }
            };
            put(d, 0);
            if dx == 0 {
                let e = 8 + 2 * (dy + 2 * dz);
                put(e, 1);
                put(e + 1, 2);
            }
            if dy == 0 {
                let e = 16 + 2 * (dx + 2 * dz);
                put(e, 3);
                put(e + 1, 4);
            }
            if dz == 0 {
                let e = 24 + 2 * (dx + 2 * dy);
                put(e, 5);
                put(e + 1, 6);
            }
        }
        out
    }

    /// The first `F` fields, and with `G` their gradients (isoparametric), at `t` in `cell`.
    #[inline(always)]
    fn fields_at<const F: usize, const G: bool>(
        &self,
        cell: [usize; 3],
        t: [f64; 3],
    ) -> ([f64; F], [[f64; 3]; F]) {
        let nodes = match self.view.nodes() {
            NodeValues::F32(v) => self.gather::<f32, F>(v, cell),
            NodeValues::F64(v) => self.gather::<f64, F>(v, cell),
        };
        let mut val = [0.0; F];
        let mut grad = [[0.0; 3]; F];
        for f in 0..F {
            (val[f], grad[f]) = serendipity::interpolate::<G>(t, &nodes[f]);
        }
        (val, grad)
    }

    /// All fields and gradients at `p` (the map's frame, source mesh units).
    #[inline]
    pub fn sample(&self, p: &Point3<f64>) -> BoundarySample {
        let Some((cell, t)) = self.locate([p.x, p.y, p.z]) else {
            return BoundarySample::OUTSIDE;
        };
        let (val, grad) = if self.fields >= 3 {
            self.fields_at::<3, true>(cell, t)
        } else {
            let (v, g) = self.fields_at::<2, true>(cell, t);
            ([v[0], v[1], 0.0], [g[0], g[1], [0.0; 3]])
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
    fn values<const F: usize>(&self, p: &Point3<f64>) -> Option<[f64; F]> {
        let (cell, t) = self.locate([p.x, p.y, p.z])?;
        Some(self.fields_at::<F, false>(cell, t).0)
    }

    /// Only Φ at `p` (no gradients), `None` outside the kept cells.
    #[inline]
    pub fn phi(&self, p: &Point3<f64>) -> Option<f64> {
        self.values::<1>(p).map(|v| v[0])
    }

    /// Only ρB at `p` (cheaper: no gradients).
    #[inline]
    pub fn density(&self, p: &Point3<f64>) -> f64 {
        self.values::<2>(p).map_or(0.0, |v| v[1].max(0.0))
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
            .par_iter()
            .zip(out.par_iter_mut())
            .with_min_len(1024)
            .for_each(|(p, o)| *o = self.sample(p));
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
