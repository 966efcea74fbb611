//! Baking density maps (thesis Sect. 7.4–7.5): the boundary density
//! `ρB(x) = ∫_{B(x, r)} γ(Φ(y)) W(|x − y|, r) dy` (Eq. 7.5) with `γ(s) = ρ0 (1 − s/r)` for
//! `s ≤ r` and 0 beyond (Eq. 7.6), the signed distance Φ, and optionally the boundary volume of
//! Bender et al. 2019, on the nodes of a sparse grid of 32-node cubic serendipity cells.
//!
//! Steps:
//!
//! 1. **Classification.** Φ at every cell centre (exact distance), first at the centres of
//!    4³-cell blocks to skip far blocks. Φ is 1-Lipschitz, so `Φ_c ± ρ` (ρ the half diagonal)
//!    bounds Φ over the cell robustly, not only at its corners. A cell is *kept* when
//!    `Φ_min < 2r` and `Φ_max > −r` (the thesis' criterion); it belongs to the *Φ band* when
//!    it lies within one kernel radius of that (`Φ_min < 3r`, `Φ_max > −2r`).
//! 2. **Φ.** The exact distance at every node of the Φ band. Interpolated with the serendipity
//!    shape functions, this cubic field is the Φ that the integrals read (as Discregrid reads
//!    its cubic SDF grid): one exact query per node instead of hundreds per node.
//! 3. **ρB.** Every node of a kept cell is integrated in spherical coordinates around it,
//!    `∫_0^r s² W(s) ∫_{S²} γ(Φ(x + s ω)) dω ds`, by adaptive tensor Gauss–Kronrod (G3/K7 in
//!    each of s, cos θ, φ; the box with the largest error estimate |K7 − G3| is bisected),
//!    starting from one box (the cubic spline is C² at its knot r/2, so the radial direction
//!    needs no break), until the estimated error is below the tolerance or the budget of
//!    `MAX_EVALS` points is spent. Nodes with `Φ ≥ 2r` are exactly zero.
//!
//! Parallel over nodes with rayon, deterministic (every node's result depends only on the
//! node).

use rayon::prelude::*;
use seam_formats::Aabb;
use seam_formats::density_map::{
    self, BRICK, BRICK_OWNERS, DensityMapParts, NO_SLOT, NodeValuesRef, OWNED, brick_counts,
};
use seam_runtime::boundary::DensityMapRef;
use seam_runtime::kernel::CubicSpline;

use crate::hp_fit::SignedDistance;

/// The most cells a bake's grid may have in all (2^32, about 1,625³). The classification keeps
/// two bitmaps of the cells (a bit each, 512 MiB at this size, resident only where bits are
/// set) and then two brick tables (5 bytes per 4³ block each): measured at 1,600³ around a
/// small ball, 14 MB resident after the classification (3.0 GB while every 4³ block kept a
/// list) and 0.85 GB once the tables are built; beyond it a bake would exhaust memory before
/// storing a single node. Node buffers that do not fit give [`DensityError::Memory`]. The
/// format's own limit is [`density_map::MAX_CELLS`] per axis.
pub const MAX_TOTAL_CELLS: u64 = 1 << 32;

/// How the cell size is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellSpec {
    /// Cubic cells of this size; the grid grows to a whole number of cells.
    Size(f64),
    /// This many cells per axis over the padded bounds.
    Resolution([u32; 3]),
}

/// Storage precision of node values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NodePrecision {
    /// 4 bytes per value.
    #[default]
    F32,
    /// 8 bytes per value.
    F64,
}

/// Options of a density-map bake.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityOptions {
    /// Kernel support radius r (mesh units).
    pub radius: f64,
    /// Rest density ρ0.
    pub rest_density: f64,
    /// Cell size or resolution.
    pub cells: CellSpec,
    /// The fluid is inside the mesh (tanks, hollow spheres): Φ changes sign.
    pub invert: bool,
    /// The boundary surface moves by this much into the fluid (Φ ← Φ − T).
    pub thickness: f64,
    /// Also store the volume map.
    pub volume: bool,
    /// Integration error target relative to ρ0 (and to the kernel volume for the volume map).
    pub tolerance: f64,
    /// Storage precision.
    pub precision: NodePrecision,
    /// The cubature rule of every box of the adaptive integration.
    pub rule: CubatureRule,
}

/// The tensor Gauss–Kronrod pair applied per box of the (s, cos θ, φ) parameter space of the
/// kernel ball; the difference between the Kronrod and the embedded Gauss result is the error
/// estimate that drives the adaptive subdivision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CubatureRule {
    /// G2/K5: 125 points per box, 250 per node at least.
    GaussKronrod5,
    /// G3/K7: 343 points per box, 686 per node at least.
    #[default]
    GaussKronrod7,
}

impl Default for DensityOptions {
    fn default() -> Self {
        DensityOptions {
            radius: 0.1,
            rest_density: 1000.0,
            cells: CellSpec::Resolution([50, 50, 50]),
            invert: false,
            thickness: 0.0,
            volume: false,
            tolerance: 0.1,
            precision: NodePrecision::F32,
            rule: CubatureRule::default(),
        }
    }
}

/// Why a bake cannot run.
#[derive(Debug, thiserror::Error)]
pub enum DensityError {
    /// An option is out of range.
    #[error("invalid option: {0}")]
    Options(String),
    /// The signed distance returned a value that is not finite.
    #[error("the signed distance at {0:?} is not finite")]
    NonFinite([f64; 3]),
    /// Internal container error (should not happen).
    #[error(transparent)]
    Format(#[from] seam_formats::Error),
    /// A buffer of the bake cannot be allocated (rather than the abort of an infallible
    /// allocation): the grid keeps too many cells for this machine.
    #[error(
        "the {what} ({gigabytes:.1} GB) cannot be allocated; use a larger cell size or a lower \
         resolution"
    )]
    Memory {
        /// Which buffer.
        what: &'static str,
        /// Its size in GB.
        gigabytes: f64,
    },
}

/// An empty vector with room for `n` values, or [`DensityError::Memory`].
fn room_for<T>(n: usize, what: &'static str) -> Result<Vec<T>, DensityError> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| DensityError::Memory {
        what,
        gigabytes: n as f64 * std::mem::size_of::<T>() as f64 / 1e9,
    })?;
    Ok(v)
}

/// `n` default values, or [`DensityError::Memory`].
fn filled<T: Clone + Default>(n: usize, what: &'static str) -> Result<Vec<T>, DensityError> {
    let mut v = room_for(n, what)?;
    v.resize(n, T::default());
    Ok(v)
}

/// Statistics of a bake.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DensityStats {
    /// Cells in the grid.
    pub cells: u64,
    /// Kept cells.
    pub kept_cells: u64,
    /// Cells of the Φ band.
    pub band_cells: u64,
    /// Stored bricks.
    pub slots: u64,
    /// Nodes integrated.
    pub integrated_nodes: u64,
    /// Exact Φ evaluations.
    pub exact_evaluations: u64,
    /// Integrand evaluations.
    pub integrand_evaluations: u64,
    /// Largest estimated integration error of a node, relative to ρ0.
    pub max_error: f64,
    /// Mean estimated integration error, relative to ρ0.
    pub mean_error: f64,
    /// Nodes whose integration hit the evaluation budget before the tolerance.
    pub unconverged: u64,
}

/// A baked density map in the layout of `seam_formats::density_map`.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityBake {
    /// Grid box.
    pub domain: Aabb,
    /// Cells per axis.
    pub grid: [u32; 3],
    /// Support radius.
    pub radius: f64,
    /// Rest density.
    pub rest_density: f64,
    /// Values per node.
    pub fields: u32,
    /// Slot per brick.
    pub bricks: Vec<u32>,
    /// Kept masks per slot.
    pub kept: Vec<u64>,
    /// Node values per slot (f64; converted on writing when f32 is asked for).
    pub nodes: Vec<f64>,
    /// Storage precision.
    pub precision: NodePrecision,
    /// What happened.
    pub stats: DensityStats,
}

/// The grid geometry and cell classification shared by the steps.
struct Lattice {
    min: [f64; 3],
    h: [f64; 3],
    n: [u32; 3],
}

impl Lattice {
    fn cell_center(&self, c: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.min[a] + (c[a] as f64 + 0.5) * self.h[a])
    }

    /// Position of node `slot` of owner `o`.
    fn node(&self, o: [usize; 3], slot: usize) -> [f64; 3] {
        // Slot 0 is the corner; slots 1, 2 lie on the x edge, 3, 4 on y, 5, 6 on z, at ⅓, ⅔.
        let mut p = [0, 1, 2].map(|a| self.min[a] + o[a] as f64 * self.h[a]);
        if slot > 0 {
            let axis = (slot - 1) / 2;
            let frac = if slot % 2 == 1 { 1.0 / 3.0 } else { 2.0 / 3.0 };
            p[axis] += frac * self.h[axis];
        }
        p
    }
}

/// Which cells of the grid are marked, as a dense bitmap.
struct CellSet {
    n: [usize; 3],
    bits: Vec<u64>,
}

impl CellSet {
    /// An empty set. Zeroed by the allocator (pages stay untouched until a bit is set: far
    /// cells cost nothing resident); at most 512 MiB under [`MAX_TOTAL_CELLS`].
    fn new(n: [usize; 3]) -> CellSet {
        CellSet {
            n,
            bits: vec![0; (n[0] * n[1] * n[2]).div_ceil(64)],
        }
    }
    fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.n[0] * (c[1] + self.n[1] * c[2])
    }
    fn set(&mut self, c: [usize; 3]) {
        let i = self.index(c);
        self.bits[i / 64] |= 1 << (i % 64);
    }
    fn count(&self) -> u64 {
        self.bits.iter().map(|w| u64::from(w.count_ones())).sum()
    }
}

/// Brick storage for the cells of a [`CellSet`]: slots of owners with `fields` values per
/// node, and the nodes the cells need.
struct Bricks {
    counts: [usize; 3],
    map: Vec<u32>,
    kept: Vec<u64>,
    /// Per slot and owner: bit `s` set when node slot `s` is needed.
    needed: Vec<u8>,
}

impl Bricks {
    fn build(cells: &CellSet, grid: [u32; 3]) -> Bricks {
        let counts = brick_counts(grid);
        let mut map = vec![NO_SLOT; counts[0] * counts[1] * counts[2]];
        let brick_of = |o: [usize; 3]| {
            let b = o.map(|v| v / BRICK);
            b[0] + counts[0] * (b[1] + counts[1] * b[2])
        };
        // First pass: which bricks own a node of a marked cell (in brick order → slots).
        let mut used = vec![false; map.len()];
        for_each_cell(cells, |c| {
            for d in 0..8 {
                used[brick_of([c[0] + (d & 1), c[1] + (d >> 1 & 1), c[2] + (d >> 2 & 1)])] = true;
            }
        });
        let mut slots = 0u32;
        for (b, u) in used.iter().enumerate() {
            if *u {
                map[b] = slots;
                slots += 1;
            }
        }
        let mut kept = vec![0u64; slots as usize];
        let mut needed = vec![0u8; slots as usize * BRICK_OWNERS];
        let local = |o: [usize; 3]| o[0] % BRICK + BRICK * (o[1] % BRICK + BRICK * (o[2] % BRICK));
        for_each_cell(cells, |c| {
            let s = map[brick_of(c)] as usize;
            kept[s] |= 1 << local(c);
            for d in 0..8 {
                let (dx, dy, dz) = (d & 1, d >> 1 & 1, d >> 2 & 1);
                let o = [c[0] + dx, c[1] + dy, c[2] + dz];
                let mut bits = 1u8;
                if dx == 0 {
                    bits |= 0b110;
                }
                if dy == 0 {
                    bits |= 0b1_1000;
                }
                if dz == 0 {
                    bits |= 0b110_0000;
                }
                needed[map[brick_of(o)] as usize * BRICK_OWNERS + local(o)] |= bits;
            }
        });
        Bricks {
            counts,
            map,
            kept,
            needed,
        }
    }

    fn slots(&self) -> usize {
        self.kept.len()
    }

    /// The brick coordinates of every slot, in slot order.
    fn slot_bricks(&self) -> Vec<[usize; 3]> {
        let mut out = vec![[0; 3]; self.slots()];
        for (b, &s) in self.map.iter().enumerate() {
            if s != NO_SLOT {
                out[s as usize] = [
                    b % self.counts[0],
                    (b / self.counts[0]) % self.counts[1],
                    b / (self.counts[0] * self.counts[1]),
                ];
            }
        }
        out
    }
}

fn for_each_cell(cells: &CellSet, mut f: impl FnMut([usize; 3])) {
    for (w, &word) in cells.bits.iter().enumerate() {
        let mut bits = word;
        while bits != 0 {
            let b = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let i = w * 64 + b;
            let c = [
                i % cells.n[0],
                (i / cells.n[0]) % cells.n[1],
                i / (cells.n[0] * cells.n[1]),
            ];
            f(c);
        }
    }
}

/// A Gauss–Kronrod pair on [−1, 1]: the Kronrod nodes and weights, and the weights of the
/// embedded Gauss rule on the nodes they share (zero elsewhere).
#[derive(Debug, Clone, Copy)]
struct KronrodPair {
    nodes: &'static [f64],
    kronrod: &'static [f64],
    gauss: &'static [f64],
}

/// G2/K5: 125 evaluations per box.
const GK5: KronrodPair = KronrodPair {
    nodes: &[
        -0.925_820_099_772_551_5,
        -0.577_350_269_189_625_8,
        0.0,
        0.577_350_269_189_625_8,
        0.925_820_099_772_551_5,
    ],
    kronrod: &[
        0.197_979_797_979_798,
        0.490_909_090_909_090_9,
        0.622_222_222_222_222_2,
        0.490_909_090_909_090_9,
        0.197_979_797_979_798,
    ],
    gauss: &[0.0, 1.0, 0.0, 1.0, 0.0],
};

/// G3/K7: 343 evaluations per box.
const GK7: KronrodPair = KronrodPair {
    nodes: &[
        -0.960_491_268_708_020_3,
        -0.774_596_669_241_483_4,
        -0.434_243_749_346_802_6,
        0.0,
        0.434_243_749_346_802_6,
        0.774_596_669_241_483_4,
        0.960_491_268_708_020_3,
    ],
    kronrod: &[
        0.104_656_226_026_467_3,
        0.268_488_089_868_333_4,
        0.401_397_414_775_962_2,
        0.450_916_538_658_474_1,
        0.401_397_414_775_962_2,
        0.268_488_089_868_333_4,
        0.104_656_226_026_467_3,
    ],
    gauss: &[0.0, 5.0 / 9.0, 0.0, 8.0 / 9.0, 0.0, 5.0 / 9.0, 0.0],
};

/// A box of the (s, cos θ, φ) parameter space.
#[derive(Debug, Clone, Copy)]
struct Box3 {
    lo: [f64; 3],
    hi: [f64; 3],
    value: f64,
    error: f64,
    depth: u32,
}

/// Adaptive tensor Gauss–Kronrod integration over the ball of radius `r` around `x` in
/// spherical coordinates `(s, u = cos θ, φ)`: `∫ radial(s) · g(x + s ω(u, φ)) ds du dφ`, over the
/// boxes `start`, until the summed error estimate is below `tol` or `max_evals` evaluations are
/// spent. `radial` carries `s²` and the kernel. Returns the integral, its error estimate and the
/// evaluations used. Directions are computed once per (u, φ) pair of a box, not per point.
fn adaptive(
    pair: KronrodPair,
    x: [f64; 3],
    radial: &dyn Fn(f64) -> f64,
    g: &mut dyn FnMut([f64; 3]) -> f64,
    start: &[([f64; 3], [f64; 3])],
    tol: f64,
    max_evals: usize,
) -> (f64, f64, usize) {
    let m = pair.nodes.len();
    let per_box = m * m * m;
    let mut evals = 0;
    let mut rule = |lo: [f64; 3], hi: [f64; 3], depth: u32, evals: &mut usize| -> Box3 {
        let half = [0, 1, 2].map(|a| 0.5 * (hi[a] - lo[a]));
        let mid = [0, 1, 2].map(|a| 0.5 * (hi[a] + lo[a]));
        let mut radii = [0.0; 7];
        let mut rw = [0.0; 7];
        for i in 0..m {
            radii[i] = mid[0] + half[0] * pair.nodes[i];
            rw[i] = radial(radii[i]);
        }
        let (mut k, mut gs) = (0.0, 0.0);
        for j in 0..m {
            let u = mid[1] + half[1] * pair.nodes[j];
            let sin_t = (1.0 - u * u).max(0.0).sqrt();
            for l in 0..m {
                let phi = mid[2] + half[2] * pair.nodes[l];
                let w = [sin_t * phi.cos(), sin_t * phi.sin(), u];
                let (wk, wg) = (
                    pair.kronrod[j] * pair.kronrod[l],
                    pair.gauss[j] * pair.gauss[l],
                );
                for i in 0..m {
                    let s = radii[i];
                    let v = rw[i] * g([x[0] + s * w[0], x[1] + s * w[1], x[2] + s * w[2]]);
                    k += wk * pair.kronrod[i] * v;
                    gs += wg * pair.gauss[i] * v;
                }
            }
        }
        *evals += per_box;
        let scale = half[0] * half[1] * half[2];
        Box3 {
            lo,
            hi,
            value: k * scale,
            error: ((k - gs) * scale).abs(),
            depth,
        }
    };
    let mut boxes: Vec<Box3> = start
        .iter()
        .map(|&(lo, hi)| rule(lo, hi, 0, &mut evals))
        .collect();
    loop {
        let total_err: f64 = boxes.iter().map(|b| b.error).sum();
        if total_err <= tol || evals + 2 * per_box > max_evals {
            let value = boxes.iter().map(|b| b.value).sum();
            return (value, total_err, evals);
        }
        // Bisect the worst box along the axis its depth selects (s, u, φ in turn).
        let (worst, _) = boxes.iter().enumerate().fold((0, -1.0), |acc, (i, b)| {
            if b.error > acc.1 { (i, b.error) } else { acc }
        });
        let b = boxes.swap_remove(worst);
        let axis = (b.depth % 3) as usize;
        let mid = 0.5 * (b.lo[axis] + b.hi[axis]);
        let (mut hi1, mut lo2) = (b.hi, b.lo);
        hi1[axis] = mid;
        lo2[axis] = mid;
        boxes.push(rule(b.lo, hi1, b.depth + 1, &mut evals));
        boxes.push(rule(lo2, b.hi, b.depth + 1, &mut evals));
    }
}

/// Evaluations one node's integral may spend: a budget of 8 boxes of 343 points, of which the
/// first box and three bisections (7 boxes) are evaluated at most. The interpolated Φ that
/// the integrand reads is only C⁰ across cell faces, so beyond this adaptivity buys little;
/// the estimate |K7 − G3| bounds the error of the cruder G3 rule and is pessimistic for the
/// K7 result that is stored (the tests and docs/results/density-maps.md measure the true
/// error against analytic references).
const MAX_EVALS: usize = 8 * 343;

/// The smoothed indicator of the solid for the volume map: 1 for `Φ ≤ −w/2`, 0 for `Φ ≥ w/2`,
/// a cubic in between (`w = r/10`).
fn solid_indicator(phi: f64, r: f64) -> f64 {
    let w = 0.1 * r;
    let t = ((phi + 0.5 * w) / w).clamp(0.0, 1.0);
    1.0 - t * t * (3.0 - 2.0 * t)
}

/// `ρB` (and the volume) at `x` with the fast Φ `phi`. `tol` is absolute (density units).
// Plain numbers and flags: a struct would only rename them.
#[allow(clippy::too_many_arguments)]
fn integrate_node(
    phi: &dyn Fn([f64; 3]) -> f64,
    x: [f64; 3],
    phi_x: f64,
    kernel: &CubicSpline,
    rest_density: f64,
    tol: f64,
    volume: bool,
    max_evals: usize,
    rule: CubatureRule,
) -> ([f64; 2], f64, usize) {
    let pair = match rule {
        CubatureRule::GaussKronrod5 => GK5,
        CubatureRule::GaussKronrod7 => GK7,
    };
    let r = kernel.radius();
    if phi_x >= 2.0 * r {
        return ([0.0, 0.0], 0.0, 0);
    }
    let gamma = |d: f64| {
        if d <= r {
            rest_density * (1.0 - d / r)
        } else {
            0.0
        }
    };
    // One box: the cubic spline is C² (its pieces meet at r/2 with equal second
    // derivatives), so the radial direction needs no break; the subdivision goes where the
    // surface cuts the ball.
    let start = [([0.0, -1.0, 0.0], [r, 1.0, std::f64::consts::TAU])];
    let radial = |s: f64| s * s * kernel.value(s);
    let mut rho_g = |y: [f64; 3]| gamma(phi(y));
    let (rho, err, mut evals) = adaptive(pair, x, &radial, &mut rho_g, &start, tol, max_evals);
    let mut vol = 0.0;
    if volume {
        let sq = |s: f64| s * s;
        let mut vol_g = |y: [f64; 3]| solid_indicator(phi(y), r);
        // Relative to the ball's volume, at the same relative tolerance as ρB.
        let ball = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let (v, _, e) = adaptive(
            pair,
            x,
            &sq,
            &mut vol_g,
            &[([0.0, -1.0, 0.0], [r, 1.0, std::f64::consts::TAU])],
            tol / rest_density * ball,
            max_evals,
        );
        vol = v;
        evals += e;
    }
    ([rho, vol], err, evals)
}

/// Nodes integrated between two progress reports.
const PROGRESS_CHUNK: usize = 4096;

/// Φ of a density map's model (Sect. 7.4) from the geometry's own signed distance `raw`:
/// the sign flipped for a container (`invert`, the fluid inside the mesh), the surface offset
/// outward by `thickness`. Scene set-up (`simulation`) uses it too, to compare particles with
/// the exact geometry.
pub fn fluid_side(raw: f64, invert: bool, thickness: f64) -> f64 {
    (if invert { -raw } else { raw }) - thickness
}

/// The boundary density ρB(x) of Eq. 7.5 by direct adaptive integration of `phi` (the
/// model's signed distance, the same function a bake takes), without a map: the reference a
/// density map approximates, and the slow path it replaces. `tolerance` is relative to
/// `rest_density`; at most `max_evals` integrand evaluations are spent. Returns ρB, the
/// error estimate (density units) and the evaluations used.
///
/// ```
/// use seam_bake::density_bake::boundary_density;
/// // On the surface of a half-space z < 0.
/// let (rho, err, _) = boundary_density(&|p| p[2], [0.0; 3], 0.1, 1000.0, 1e-4, 1 << 20);
/// assert!(rho > 0.0 && err < 0.1);
/// ```
pub fn boundary_density(
    phi: &dyn Fn([f64; 3]) -> f64,
    x: [f64; 3],
    radius: f64,
    rest_density: f64,
    tolerance: f64,
    max_evals: usize,
) -> (f64, f64, usize) {
    let kernel = CubicSpline::new(radius);
    let ([rho, _], err, evals) = integrate_node(
        phi,
        x,
        phi(x),
        &kernel,
        rest_density,
        tolerance * rest_density,
        false,
        max_evals,
        CubatureRule::GaussKronrod7,
    );
    (rho, err, evals)
}

/// A finite, strictly positive number.
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// Bakes a density map for the boundary whose exact signed distance (mesh units, negative
/// inside) is `exact`, whose surface lies in `bounds`.
pub fn bake(
    exact: &dyn SignedDistance,
    bounds: Aabb,
    o: &DensityOptions,
    progress: &mut dyn FnMut(&str, f64),
) -> Result<DensityBake, DensityError> {
    let r = o.radius;
    if !positive(r) || !positive(o.rest_density) {
        return Err(DensityError::Options(format!(
            "support radius {r} and rest density {} must be positive",
            o.rest_density
        )));
    }
    if !positive(o.tolerance) || !o.thickness.is_finite() {
        return Err(DensityError::Options(format!(
            "tolerance {} must be positive, thickness {} finite",
            o.tolerance, o.thickness
        )));
    }
    if !bounds.is_proper() {
        return Err(DensityError::Options(format!(
            "the boundary's bounds {bounds:?} are empty"
        )));
    }
    let model = |p: [f64; 3]| fluid_side(exact.distance(p), o.invert, o.thickness);
    // Grid over the bounds padded by 2r + |T| and one cell.
    let (lattice, domain) = {
        let pad_base = 2.0 * r + o.thickness.abs();
        let e = bounds.extent();
        let (n, h) = match o.cells {
            CellSpec::Size(h) => {
                if !positive(h) {
                    return Err(DensityError::Options(format!(
                        "cell size {h} must be positive"
                    )));
                }
                let n = e.map(|l| ((l + 2.0 * (pad_base + h)) / h).ceil() as u32);
                (n, [h; 3])
            }
            CellSpec::Resolution(n) => {
                if n.contains(&0) {
                    return Err(DensityError::Options(format!(
                        "resolution {n:?} must be positive"
                    )));
                }
                // Choose h so that n cells cover the bounds plus the padding of 2r + |T| + h.
                let h =
                    [0, 1, 2].map(|a| (e[a] + 2.0 * pad_base) / (f64::from(n[a]) - 2.0).max(1.0));
                (n, h)
            }
        };
        if n.iter().any(|&v| v > density_map::MAX_CELLS) {
            return Err(DensityError::Options(format!(
                "{n:?} cells exceed {} per axis",
                density_map::MAX_CELLS
            )));
        }
        let total: u64 = n.iter().map(|&v| u64::from(v)).product();
        if total > MAX_TOTAL_CELLS {
            return Err(DensityError::Options(format!(
                "{n:?} cells ({total}) exceed the {MAX_TOTAL_CELLS} a bake classifies; use a \
                 larger cell size or a lower resolution"
            )));
        }
        let center = [0, 1, 2].map(|a| 0.5 * (bounds.min[a] + bounds.max[a]));
        let min = [0, 1, 2].map(|a| center[a] - 0.5 * f64::from(n[a]) * h[a]);
        let max = [0, 1, 2].map(|a| min[a] + f64::from(n[a]) * h[a]);
        (Lattice { min, h, n }, Aabb::new(min, max))
    };
    let nn = lattice.n.map(|v| v as usize);
    let half_diag =
        0.5 * (lattice.h[0].powi(2) + lattice.h[1].powi(2) + lattice.h[2].powi(2)).sqrt();
    let mut stats = DensityStats {
        cells: (nn[0] * nn[1] * nn[2]) as u64,
        ..DensityStats::default()
    };

    // 1. Classification, block by block (4³ cells) to skip far regions.
    progress("classifying cells", 0.0);
    let blocks = nn.map(|v| v.div_ceil(BRICK));
    let block_count = blocks[0] * blocks[1] * blocks[2];
    let block_diag = half_diag * BRICK as f64;
    // Only the blocks near the boundary keep a list (a far block costs nothing here: at the
    // 2^32-cell limit a list per block would take 3 GB before a single cell is kept).
    let results: Vec<Vec<([usize; 3], f64)>> = (0..block_count)
        .into_par_iter()
        .filter_map(|id| {
            let b = [
                id % blocks[0],
                (id / blocks[0]) % blocks[1],
                id / (blocks[0] * blocks[1]),
            ];
            let c0 = b.map(|v| v * BRICK);
            let centre = [0, 1, 2]
                .map(|a| lattice.min[a] + (c0[a] as f64 + 0.5 * BRICK as f64) * lattice.h[a]);
            let d = model(centre);
            if d - block_diag >= 3.0 * r + half_diag || d + block_diag <= -2.0 * r - half_diag {
                return None;
            }
            let mut pts = Vec::new();
            let mut ids = Vec::new();
            for k in c0[2]..(c0[2] + BRICK).min(nn[2]) {
                for j in c0[1]..(c0[1] + BRICK).min(nn[1]) {
                    for i in c0[0]..(c0[0] + BRICK).min(nn[0]) {
                        pts.push(lattice.cell_center([i, j, k]));
                        ids.push([i, j, k]);
                    }
                }
            }
            let mut vals = vec![0.0; pts.len()];
            exact.distances(&pts, &mut vals);
            Some(
                ids.into_iter()
                    .zip(vals)
                    .map(|(c, v)| (c, fluid_side(v, o.invert, o.thickness)))
                    .collect(),
            )
        })
        .collect();
    stats.exact_evaluations += block_count as u64;
    let mut kept = CellSet::new(nn);
    let mut band = CellSet::new(nn);
    for list in &results {
        stats.exact_evaluations += list.len() as u64;
        for &(c, d) in list {
            if !d.is_finite() {
                return Err(DensityError::NonFinite(lattice.cell_center(c)));
            }
            if d - half_diag < 3.0 * r && d + half_diag > -2.0 * r {
                band.set(c);
            }
            if d - half_diag < 2.0 * r && d + half_diag > -r {
                kept.set(c);
            }
        }
    }
    stats.kept_cells = kept.count();
    stats.band_cells = band.count();

    // 2. Exact Φ at every node of the Φ band, as a temporary density map (fields Φ, 0).
    progress("signed distance at the nodes", 0.2);
    let band_bricks = Bricks::build(&band, lattice.n);
    let band_nodes = node_values(
        &band_bricks,
        &lattice,
        2,
        |positions: &[[f64; 3]], out: &mut [[f64; 2]]| {
            let mut v = vec![0.0; positions.len()];
            exact.distances(positions, &mut v);
            for (slot, d) in out.iter_mut().zip(v) {
                *slot = [fluid_side(d, o.invert, o.thickness), 0.0];
            }
        },
    )?;
    stats.exact_evaluations += band_bricks
        .needed
        .iter()
        .map(|b| u64::from(b.count_ones()))
        .sum::<u64>();
    if band_nodes.iter().any(|v| !v.is_finite()) {
        return Err(DensityError::NonFinite(domain.min));
    }
    let band_parts = DensityMapParts {
        domain,
        grid: lattice.n,
        radius: r,
        rest_density: o.rest_density,
        fields: 2,
        bricks: &band_bricks.map,
        kept: &band_bricks.kept,
        nodes: NodeValuesRef::F64(&band_nodes),
    };
    let band_bytes = density_map::writer(
        &band_parts,
        &seam_formats::Manifest::new("density-map"),
        Default::default(),
    )?
    .to_bytes()?;
    let band_container = seam_formats::Container::from_bytes(&band_bytes)?;
    // The container holds its own aligned copy; the serialized bytes are not needed again.
    drop(band_bytes);
    let band_map = DensityMapRef::new(&band_container)?;
    let fast_phi = |p: [f64; 3]| {
        band_map
            .phi(&nalgebra::Point3::from(p))
            .unwrap_or_else(|| model(p))
    };

    // 3. ρB (and V) at every node of a kept cell.
    progress("boundary density at the nodes", 0.4);
    let kept_bricks = Bricks::build(&kept, lattice.n);
    let fields = if o.volume { 3 } else { 2 };
    let kernel = CubicSpline::new(r);
    let tol = o.tolerance * o.rest_density;
    let slot_bricks = kept_bricks.slot_bricks();
    let per_slot = BRICK_OWNERS * OWNED * fields;
    let needed_nodes: usize = kept_bricks
        .needed
        .iter()
        .map(|b| b.count_ones() as usize)
        .sum();
    let mut work: Vec<(usize, usize, usize)> = room_for(needed_nodes, "list of nodes")?;
    work.extend(
        (0..kept_bricks.slots())
            .flat_map(|s| (0..BRICK_OWNERS).map(move |k| (s, k)))
            .flat_map(|(s, k)| (0..OWNED).map(move |n| (s, k, n)))
            .filter(|&(s, k, n)| kept_bricks.needed[s * BRICK_OWNERS + k] >> n & 1 == 1),
    );
    // In chunks, so that the progress callback runs while the nodes are integrated (the order
    // of the results, and so the bytes, do not depend on the chunking or the threads).
    let mut results: Vec<([f64; 3], f64, usize)> = room_for(work.len(), "integrated nodes")?;
    for chunk in work.chunks(PROGRESS_CHUNK) {
        results.par_extend(chunk.par_iter().map(|&(s, k, n)| {
            let b = slot_bricks[s];
            let l = [k % BRICK, (k / BRICK) % BRICK, k / (BRICK * BRICK)];
            let owner = [0, 1, 2].map(|a| b[a] * BRICK + l[a]);
            let x = lattice.node(owner, n);
            let phi_x = fast_phi(x);
            let ([rho, vol], err, evals) = integrate_node(
                &fast_phi,
                x,
                phi_x,
                &kernel,
                o.rest_density,
                tol,
                o.volume,
                MAX_EVALS,
                o.rule,
            );
            ([phi_x, rho, vol], err, evals)
        }));
        progress(
            "boundary density at the nodes",
            0.4 + 0.6 * results.len() as f64 / work.len().max(1) as f64,
        );
    }
    let mut nodes = filled(kept_bricks.slots() * per_slot, "node values")?;
    let mut err_sum = 0.0;
    for (&(s, k, n), (v, err, evals)) in work.iter().zip(&results) {
        let base = (s * BRICK_OWNERS + k) * OWNED * fields + n * fields;
        nodes[base..base + fields].copy_from_slice(&v[..fields]);
        stats.integrand_evaluations += *evals as u64;
        let rel = err / o.rest_density;
        err_sum += rel;
        stats.max_error = stats.max_error.max(rel);
        if *err > tol {
            stats.unconverged += 1;
        }
    }
    stats.integrated_nodes = work.len() as u64;
    stats.mean_error = err_sum / work.len().max(1) as f64;
    stats.slots = kept_bricks.slots() as u64;
    progress("done", 1.0);
    Ok(DensityBake {
        domain,
        grid: lattice.n,
        radius: r,
        rest_density: o.rest_density,
        fields: fields as u32,
        bricks: kept_bricks.map,
        kept: kept_bricks.kept,
        nodes,
        precision: o.precision,
        stats,
    })
}

/// Values of every needed node of `bricks`, computed by `f` in batches of one owner's nodes,
/// laid out as the `nodes` section (`fields` values per node).
fn node_values(
    bricks: &Bricks,
    lattice: &Lattice,
    fields: usize,
    f: impl Fn(&[[f64; 3]], &mut [[f64; 2]]) + Sync,
) -> Result<Vec<f64>, DensityError> {
    let slot_bricks = bricks.slot_bricks();
    let per_slot = BRICK_OWNERS * OWNED * fields;
    let mut out = filled(bricks.slots() * per_slot, "signed distance at the nodes")?;
    out.par_chunks_mut(per_slot)
        .enumerate()
        .for_each(|(s, chunk)| {
            let b = slot_bricks[s];
            let mut positions = Vec::with_capacity(BRICK_OWNERS * OWNED);
            let mut where_ = Vec::with_capacity(BRICK_OWNERS * OWNED);
            for k in 0..BRICK_OWNERS {
                let needed = bricks.needed[s * BRICK_OWNERS + k];
                if needed == 0 {
                    continue;
                }
                let l = [k % BRICK, (k / BRICK) % BRICK, k / (BRICK * BRICK)];
                let owner = [0, 1, 2].map(|a| b[a] * BRICK + l[a]);
                for n in 0..OWNED {
                    if needed >> n & 1 == 1 {
                        positions.push(lattice.node(owner, n));
                        where_.push((k * OWNED + n) * fields);
                    }
                }
            }
            let mut vals = vec![[0.0; 2]; positions.len()];
            f(&positions, &mut vals);
            for (w, v) in where_.iter().zip(vals) {
                chunk[*w..*w + fields.min(2)].copy_from_slice(&v[..fields.min(2)]);
            }
        });
    Ok(out)
}

impl DensityBake {
    /// A writer for the map with `manifest` (kind `density-map`); the writer borrows the node
    /// storage that `f` gets.
    pub fn with_writer<R>(
        &self,
        manifest: &seam_formats::Manifest,
        f: impl FnOnce(seam_formats::ContainerWriter<'_>) -> Result<R, seam_formats::Error>,
    ) -> Result<R, seam_formats::Error> {
        let single: Vec<f32>;
        let nodes = match self.precision {
            NodePrecision::F64 => NodeValuesRef::F64(&self.nodes),
            NodePrecision::F32 => {
                single = self.nodes.iter().map(|&v| v as f32).collect();
                NodeValuesRef::F32(&single)
            }
        };
        let parts = DensityMapParts {
            domain: self.domain,
            grid: self.grid,
            radius: self.radius,
            rest_density: self.rest_density,
            fields: self.fields,
            bricks: &self.bricks,
            kept: &self.kept,
            nodes,
        };
        f(density_map::writer(&parts, manifest, Default::default())?)
    }

    /// Bytes of the stored sections (bricks, masks, nodes).
    pub fn bytes(&self) -> usize {
        let v = match self.precision {
            NodePrecision::F32 => 4,
            NodePrecision::F64 => 8,
        };
        self.bricks.len() * 4 + self.kept.len() * 8 + self.nodes.len() * v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_that_cannot_be_allocated_are_errors() {
        let e = filled::<f64>(usize::MAX / 4, "node values").unwrap_err();
        assert!(
            matches!(e, DensityError::Memory { what: "node values", gigabytes } if gigabytes > 1e9),
            "{e}"
        );
        assert!(e.to_string().contains("cannot be allocated"), "{e}");
        assert_eq!(filled::<u64>(3, "cell bitmap").unwrap(), vec![0; 3]);
    }
}
