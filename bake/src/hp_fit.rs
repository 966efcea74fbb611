//! hp-adaptive construction of signed distance fields (thesis Sect. 5.3, Algorithm 5.1).
//!
//! On every cell the signed distance Φ is projected onto the orthonormal tensor-product
//! Legendre basis of total degree ≤ p (Eq. 5.4): thanks to orthonormality the least-squares
//! fit of Eq. 5.2/5.3 is the projection `c = ∫ P Φ` (Eq. 5.5), computed here with a
//! tensor-product Gauss–Legendre rule and sum factorization. The error of a cell is estimated
//! from its highest-degree coefficients (Eq. 5.6), or, with [`ErrorEstimate::Residual`], by
//! the squared L2 residual of the fit itself. A global priority queue refines the worst
//! cells first, choosing between a higher degree (p) and an octree split (h) with the
//! criterion of Eq. 5.7–5.9, until the aggregate estimate falls below the tolerance τ.
//!
//! Coefficients are stored for the *reference* basis `φ_a(t_x) φ_b(t_y) φ_c(t_z)` on
//! `[−1, 1]³` (see `seam_runtime::legendre`); the thesis' coefficients of the cell-normalized
//! basis `P_ρ` are `√(V/8)` times these, so the thesis' cell error
//! `ε_e = Σ_{|ρ|=p} (c_ρ)²` is `V/8 · Σ_{|ρ|=p} ĉ_ρ²` here.
//!
//! Parallel and deterministic: the worst `batch_size` cells are refined together, their
//! candidate fits evaluated in parallel with rayon, and the results applied in queue order.
//! The batch size is a fixed option, not the thread count, so the output is the same for any
//! number of threads.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};

use rayon::prelude::*;
use seam_formats::Aabb;
use seam_formats::hp_sdf::{LEAF_BIT, MAX_DEGREE, MAX_DEPTH, coefficient_count, pack_leaf};
use seam_runtime::legendre::{self, NORM};

use crate::degree_truncation;
use crate::quadrature::GaussLegendre;

/// A signed distance function to fit: negative inside, positive outside.
pub trait SignedDistance: Sync {
    /// The signed distance at `p`.
    fn distance(&self, p: [f64; 3]) -> f64;

    /// The signed distances of many points, which lie close together (the quadrature points
    /// of one cell); implementations may exploit that coherence.
    fn distances(&self, points: &[[f64; 3]], out: &mut [f64]) {
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = self.distance(*p);
        }
    }
}

impl<F: Fn([f64; 3]) -> f64 + Sync> SignedDistance for F {
    fn distance(&self, p: [f64; 3]) -> f64 {
        self(p)
    }
}

/// Nearness weighting of the error estimate (Sect. 5.3 "Nearness Weighting"): the error of a
/// cell is scaled by `κ_e`, computed from the mean of the cell's approximation `m_e` and the
/// domain diagonal `d`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Nearness {
    /// `κ = 1`.
    #[default]
    None,
    /// `κ = (1 − |m_e|/d)^θ`, the base clamped to `[0, 1]`.
    Polynomial {
        /// The exponent θ.
        theta: f64,
    },
    /// `κ = exp(−θ |m_e|/d)`.
    Exponential {
        /// The rate θ.
        theta: f64,
    },
}

impl Nearness {
    fn kappa(&self, mean: f64, diagonal: f64) -> f64 {
        let r = mean.abs() / diagonal;
        match *self {
            Nearness::None => 1.0,
            Nearness::Polynomial { theta } => (1.0 - r).clamp(0.0, 1.0).powf(theta),
            Nearness::Exponential { theta } => (-theta * r).exp(),
        }
    }
}

/// How many Gauss–Legendre points per axis fit a polynomial of degree `p`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuadratureRule {
    /// `p + 1 + k` points per axis: exact for integrands of degree `2p + 2k + 1`, so the
    /// projection of any polynomial of degree ≤ p is exact already for `k = 0`; larger `k`
    /// reduces the aliasing of higher-degree content into the coefficients. On the bunny,
    /// `k = 0` gives the same true error as `k = 4` or the thesis' 4p rule at a fraction of the
    /// cost (docs/results/hp-sdf.md, "Quadrature points per axis"), so it is the default.
    Extra(u32),
    /// `4p` points per axis, the thesis' heuristic.
    Thesis,
}

impl QuadratureRule {
    /// Points per axis for degree `p`.
    pub fn points(&self, p: u32) -> usize {
        match *self {
            QuadratureRule::Extra(k) => p as usize + 1 + k as usize,
            QuadratureRule::Thesis => (4 * p).max(2) as usize,
        }
    }
}

/// How the error ε_e of a cell's fit is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ErrorEstimate {
    /// Eq. 5.6, the thesis: the energy of the fit's degree-p shell, `Σ_{|ρ|=p} c_ρ²`. It
    /// measures how much the last degree added, a proxy for what is still missing: pessimistic
    /// where the coefficients decay fast (smooth cells) and optimistic where they do not (cells
    /// cut by a crease of the distance, where the error sits in all degrees).
    #[default]
    TopShell,
    /// The squared L2 residual of the fit, `∫ (Φ − Σ c_ρ P_ρ)² = ∫ Φ² − Σ c_ρ²` (Parseval on the
    /// orthonormal basis), with `∫ Φ²` by the cell's Gauss rule, which then has at least p + 2
    /// points per axis so that it sees the next degree along every axis. It estimates the
    /// fit's own error, so the aggregate is the squared L2 error of the field and an RMS
    /// target means the RMS the field has. Pair it with α ≈ 1.5 (Eq. 5.8): α = 8 compensates
    /// for the lag of Eq. 5.6, which this estimate does not have.
    Residual,
}

/// Options of the construction (Algorithm 5.1).
#[derive(Debug, Clone, PartialEq)]
pub struct HpOptions {
    /// Base cells per axis `n_ξ, n_η, n_ζ`.
    pub base_grid: [u32; 3],
    /// Target τ of the aggregate (weighted) error estimate Σ κ_e ε_e.
    pub tolerance: f64,
    /// Degree of the initial fit (2 in the thesis).
    pub initial_degree: u32,
    /// Largest degree p_max.
    pub max_degree: u32,
    /// Deepest octree level l_max.
    pub max_depth: u32,
    /// Error scaling α of Eq. 5.8 (8 in the thesis, for [`ErrorEstimate::TopShell`]; about 1.5
    /// suits [`ErrorEstimate::Residual`]).
    pub alpha: f64,
    /// Nearness weighting.
    pub nearness: Nearness,
    /// Quadrature points per axis as a function of the degree (at least p + 2 with
    /// [`ErrorEstimate::Residual`], see [`HpOptions::points`]).
    pub quadrature: QuadratureRule,
    /// How a cell's error is estimated. The default is the thesis' Eq. 5.6; `seam bake sdf`
    /// uses [`ErrorEstimate::Residual`] with α = 1.5 for its RMS tolerance.
    pub estimate: ErrorEstimate,
    /// Cells refined per parallel step (fixed, so results do not depend on the thread count).
    pub batch_size: usize,
    /// Stop refining when the field would exceed this many coefficients.
    pub max_coefficients: u64,
    /// Recompute the aggregate error from the cells every this many refinements (1000 in the
    /// thesis), so that accumulated round-off cannot drift.
    pub recompute_every: usize,
    /// Which aggregate is compared with τ.
    pub stop_on: StopMeasure,
    /// Degree truncation ([`crate::degree_truncation`]): refinement stops at `truncation × τ`,
    /// then leaf degrees are lowered, cheapest error per saved coefficient first, while the
    /// aggregate stays ≤ τ. In (0, 1]; 1 turns it off (the thesis' algorithm).
    pub truncation: f64,
}

/// The aggregate that the tolerance bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StopMeasure {
    /// Σ κ_e ε_e, the thesis' criterion: nearness weighting decides both where to refine and
    /// when to stop.
    #[default]
    Weighted,
    /// Σ ε_e, the plain squared L2 error estimate: nearness weighting only decides where to
    /// refine; τ bounds the error over the whole domain, so `τ = e² · V` targets an RMS error
    /// `e` over a domain of volume `V`.
    Unweighted,
}

impl Default for HpOptions {
    /// The thesis' settings of Table 5.2 (base grid 6³, τ = 10⁻⁶, p_max 30, l_max 10,
    /// polynomial nearness weighting θ = 4, α = 8).
    fn default() -> Self {
        HpOptions {
            base_grid: [6, 6, 6],
            tolerance: 1e-6,
            initial_degree: 2,
            max_degree: 30,
            max_depth: 10,
            alpha: 8.0,
            nearness: Nearness::Polynomial { theta: 4.0 },
            quadrature: QuadratureRule::Extra(0),
            estimate: ErrorEstimate::TopShell,
            batch_size: 64,
            max_coefficients: 200_000_000,
            recompute_every: 1000,
            stop_on: StopMeasure::Weighted,
            truncation: 1.0,
        }
    }
}

impl HpOptions {
    /// Gauss–Legendre points per axis of a degree-`p` fit: the quadrature rule's, and at
    /// least `p + 2` for [`ErrorEstimate::Residual`].
    pub fn points(&self, p: u32) -> usize {
        let n = self.quadrature.points(p);
        match self.estimate {
            ErrorEstimate::TopShell => n,
            ErrorEstimate::Residual => n.max(p as usize + 2),
        }
    }
}

/// Why the construction cannot run or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum HpError {
    /// An option is out of range.
    #[error("invalid option: {0}")]
    Options(String),
    /// Φ returned a value that is not finite.
    #[error("the signed distance at {point:?} is {value} (not finite)")]
    NonFinite {
        /// The point.
        point: [f64; 3],
        /// The value returned.
        value: f64,
    },
}

/// What the progress callback sees after every parallel step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Refinements so far.
    pub iteration: u64,
    /// Current aggregate error estimate.
    pub error: f64,
    /// Target τ.
    pub tolerance: f64,
    /// Current leaf count.
    pub leaves: usize,
    /// Current coefficient count.
    pub coefficients: u64,
    /// Evaluations of Φ so far.
    pub evaluations: u64,
}

impl Progress {
    /// Bytes the field would take if written now (f64 coefficients).
    pub fn memory_bytes(&self) -> u64 {
        // One 8-byte node per leaf, and the internal nodes: a seventh as many.
        self.coefficients * 8 + self.leaves as u64 * 8 * 8 / 7
    }
}

/// Why refinement ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The aggregate estimate reached τ.
    Tolerance,
    /// Every cell is at p_max and l_max.
    Exhausted,
    /// The coefficient limit was reached first.
    CoefficientLimit,
}

/// One point of the convergence history (Fig. 5.2/5.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// Coefficients (#DOF) at this point.
    pub coefficients: u64,
    /// Aggregate error estimate.
    pub error: f64,
}

/// Statistics of a construction.
#[derive(Debug, Clone, PartialEq)]
pub struct HpStats {
    /// Refinements applied.
    pub iterations: u64,
    /// Of which p-refinements.
    pub p_refinements: u64,
    /// Of which h-refinements.
    pub h_refinements: u64,
    /// Final aggregate error estimate (weighted).
    pub estimated_error: f64,
    /// Final aggregate error estimate without nearness weights.
    pub unweighted_error: f64,
    /// Evaluations of Φ.
    pub evaluations: u64,
    /// Why refinement ended.
    pub stop: StopReason,
    /// Leaves per degree (index = degree) and the fraction of the domain's volume they cover.
    pub degree_histogram: Vec<(u64, f64)>,
    /// Leaves per depth and their volume fraction.
    pub depth_histogram: Vec<(u64, f64)>,
    /// Convergence history, one point per parallel step.
    pub history: Vec<HistoryPoint>,
}

impl HpStats {
    /// The lowest and highest degree any leaf has (`None` without leaves).
    ///
    /// ```
    /// use seam_bake::hp_fit::{HpOptions, build};
    /// use seam_formats::Aabb;
    ///
    /// // A plane is linear: the initial degree-2 fit is exact, nothing is refined.
    /// let plane = |p: [f64; 3]| p[2];
    /// let o = HpOptions { base_grid: [2, 2, 2], ..HpOptions::default() };
    /// let field = build(&plane, Aabb::new([-1.0; 3], [1.0; 3]), &o, &mut |_| {}).unwrap();
    /// assert_eq!(field.stats.degree_span(), Some((2, 2)));
    /// ```
    pub fn degree_span(&self) -> Option<(usize, usize)> {
        let mut used = (0..self.degree_histogram.len()).filter(|&d| self.degree_histogram[d].0 > 0);
        let lo = used.next()?;
        Some((lo, used.next_back().unwrap_or(lo)))
    }
}

/// A constructed field in the layout of the `hp-sdf` asset (see `seam_formats::hp_sdf`).
#[derive(Debug, Clone, PartialEq)]
pub struct HpField {
    /// The construction domain (field frame).
    pub domain: Aabb,
    /// Base cells per axis.
    pub grid: [u32; 3],
    /// `[p_max, l_max]`.
    pub limits: [u32; 2],
    /// Octree nodes with the leaf records as `seam_formats::hp_sdf` lays them out: roots
    /// first, subtrees in depth-first order.
    pub nodes: Vec<u64>,
    /// Reference-basis coefficients of every leaf.
    pub coeffs: Vec<f64>,
    /// What happened.
    pub stats: HpStats,
}

impl HpField {
    /// Number of leaves.
    pub fn leaf_count(&self) -> usize {
        self.nodes.iter().filter(|&&n| n & LEAF_BIT != 0).count()
    }
}

/// The fitted polynomial of one cell.
#[derive(Debug, Clone)]
struct Fit {
    coeffs: Vec<f64>,
    /// ε_e of Eq. 5.6 (physical units: squared distance × volume).
    error: f64,
    /// Nearness weight κ_e.
    kappa: f64,
}

impl Fit {
    fn weighted(&self) -> f64 {
        self.kappa * self.error
    }
}

#[derive(Debug)]
struct Cell {
    lo: [f64; 3],
    size: [f64; 3],
    level: u32,
    degree: u32,
    fit: Fit,
    /// Index of the first of 8 children; 0 for a leaf (cell 0 is a root, never a child).
    first_child: u32,
}

/// A queue entry; stale entries (the cell changed since) are skipped when popped.
#[derive(Debug, Clone, Copy)]
struct Entry {
    key: f64,
    cell: u32,
    degree: u32,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        // Largest error first; ties broken by the lower cell index, for determinism.
        self.key.total_cmp(&o.key).then(o.cell.cmp(&self.cell))
    }
}

enum Action {
    P(Fit),
    H(Vec<Fit>),
}

/// The machinery shared by all fits of one construction.
struct Fitter<'a> {
    phi: &'a dyn SignedDistance,
    rules: Vec<Option<Rule>>,
    nearness: Nearness,
    estimate: ErrorEstimate,
    diagonal: f64,
    evaluations: AtomicU64,
}

/// A quadrature rule with the weighted basis values `w_i φ_a(t_i)` precomputed.
struct Rule {
    nodes: Vec<f64>,
    weights: Vec<f64>,
    /// `table[a * n + i] = w_i φ_a(t_i)` for `a ≤ max degree`.
    table: Vec<f64>,
}

impl Fitter<'_> {
    fn rule(&self, n: usize) -> Option<&Rule> {
        self.rules.get(n).and_then(Option::as_ref)
    }

    /// Fits a polynomial of degree `p` to Φ on the box `[lo, lo + size]` (Eq. 5.5).
    fn fit(&self, lo: [f64; 3], size: [f64; 3], p: u32, n: usize) -> Result<Fit, HpError> {
        let rule = self
            .rule(n)
            .ok_or_else(|| HpError::Options(format!("no {n}-point rule")))?;
        let p = p as usize;
        let mut points = Vec::with_capacity(n * n * n);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let t = [rule.nodes[i], rule.nodes[j], rule.nodes[k]];
                    points.push([0, 1, 2].map(|a| lo[a] + 0.5 * (t[a] + 1.0) * size[a]));
                }
            }
        }
        let mut f = vec![0.0; points.len()];
        self.phi.distances(&points, &mut f);
        self.evaluations
            .fetch_add(points.len() as u64, AtomicOrdering::Relaxed);
        if let Some(bad) = f.iter().position(|v| !v.is_finite()) {
            return Err(HpError::NonFinite {
                point: points[bad],
                value: f[bad],
            });
        }
        let w = |a: usize, i: usize| rule.table[a * n + i];
        // Sum factorization: contract x, then y, then z.
        // A[a][j][k] = Σ_i w_i φ_a(x_i) F[i, j, k]
        let mut a_tab = vec![0.0; (p + 1) * n * n];
        for a in 0..=p {
            for jk in 0..n * n {
                let row = &f[jk * n..(jk + 1) * n];
                let mut s = 0.0;
                for (i, &v) in row.iter().enumerate() {
                    s += w(a, i) * v;
                }
                a_tab[a * n * n + jk] = s;
            }
        }
        let mut coeffs = Vec::with_capacity(coefficient_count(p as u32) as usize);
        let mut b_tab = vec![0.0; n];
        for a in 0..=p {
            for b in 0..=p - a {
                // B[k] = Σ_j w_j φ_b(y_j) A[a][j][k]
                for (k, bk) in b_tab.iter_mut().enumerate() {
                    let mut s = 0.0;
                    for j in 0..n {
                        s += w(b, j) * a_tab[a * n * n + k * n + j];
                    }
                    *bk = s;
                }
                for c in 0..=p - a - b {
                    let mut s = 0.0;
                    for (k, &bk) in b_tab.iter().enumerate() {
                        s += w(c, k) * bk;
                    }
                    coeffs.push(s);
                }
            }
        }
        let volume = size[0] * size[1] * size[2];
        let error = volume / 8.0
            * match self.estimate {
                // Eq. 5.6 in reference units: the energy of the top-degree shell.
                ErrorEstimate::TopShell => {
                    degree_truncation::shell_energy(&coeffs, p as u32, p as u32)
                }
                // ∫ Φ² − Σ ĉ² on the reference cube (the rule has ≥ p + 2 points per axis).
                ErrorEstimate::Residual => {
                    let mut energy = 0.0;
                    for (k, &wk) in rule.weights.iter().enumerate() {
                        for (j, &wj) in rule.weights.iter().enumerate() {
                            let row = &f[(k * n + j) * n..(k * n + j + 1) * n];
                            let s: f64 =
                                row.iter().zip(&rule.weights).map(|(v, w)| w * v * v).sum();
                            energy += wk * wj * s;
                        }
                    }
                    (energy - coeffs.iter().map(|c| c * c).sum::<f64>()).max(0.0)
                }
            };
        let mean = coeffs.first().copied().unwrap_or(0.0) * NORM[0] * NORM[0] * NORM[0];
        Ok(Fit {
            coeffs,
            error,
            kappa: self.nearness.kappa(mean, self.diagonal),
        })
    }
}

fn check_options(o: &HpOptions, domain: &Aabb) -> Result<(), HpError> {
    let bad = |m: String| Err(HpError::Options(m));
    if !domain.is_proper() {
        return bad(format!("the domain {domain:?} is not a proper box"));
    }
    if o.base_grid.iter().any(|&n| n == 0 || n > 1024) {
        return bad(format!(
            "base grid {:?}: every axis needs 1..=1024 cells",
            o.base_grid
        ));
    }
    if !(o.tolerance.is_finite() && o.tolerance > 0.0) {
        return bad(format!(
            "tolerance {} must be a positive number",
            o.tolerance
        ));
    }
    if o.max_degree > MAX_DEGREE - 1 || o.initial_degree > o.max_degree {
        return bad(format!(
            "degrees: need initial ({}) ≤ p_max ({}) ≤ {}",
            o.initial_degree,
            o.max_degree,
            MAX_DEGREE - 1
        ));
    }
    if o.max_depth > MAX_DEPTH {
        return bad(format!("l_max {} exceeds {MAX_DEPTH}", o.max_depth));
    }
    if !(o.alpha.is_finite() && o.alpha > 0.0) {
        return bad(format!("alpha {} must be positive", o.alpha));
    }
    let points = o.points(o.max_degree + 1);
    if points > crate::quadrature::MAX_POINTS {
        return bad(format!(
            "degree {} needs a {points}-point rule; at most {} points per axis",
            o.max_degree + 1,
            crate::quadrature::MAX_POINTS
        ));
    }
    match o.nearness {
        Nearness::Polynomial { theta } | Nearness::Exponential { theta }
            if !(theta.is_finite() && theta >= 0.0) =>
        {
            return bad(format!("nearness θ {theta} must be ≥ 0"));
        }
        _ => {}
    }
    if !(o.truncation > 0.0 && o.truncation <= 1.0) {
        return bad(format!(
            "truncation {} must lie in (0, 1] (1: off)",
            o.truncation
        ));
    }
    if o.batch_size == 0 || o.recompute_every == 0 {
        return bad("batch size and recompute interval must be positive".to_owned());
    }
    Ok(())
}

/// Runs Algorithm 5.1 for `phi` on `domain`. `progress` is called after every parallel step.
pub fn build(
    phi: &dyn SignedDistance,
    domain: Aabb,
    options: &HpOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<HpField, HpError> {
    check_options(options, &domain)?;
    let o = options;
    let e = domain.extent();
    let diagonal = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    let max_points = o.points(o.max_degree + 1);
    let mut rules = Vec::new();
    rules.resize_with(max_points + 1, || None);
    for p in 0..=o.max_degree + 1 {
        let n = o.points(p);
        if rules[n].is_none() {
            let gl = GaussLegendre::new(n);
            let deg = (o.max_degree + 1) as usize;
            let mut table = vec![0.0; (deg + 1) * n];
            let mut v = vec![0.0; legendre::MAX_DEGREE + 1];
            for i in 0..n {
                legendre::eval(deg, gl.nodes[i], &mut v);
                for a in 0..=deg {
                    table[a * n + i] = gl.weights[i] * v[a];
                }
            }
            rules[n] = Some(Rule {
                weights: gl.weights.clone(),
                nodes: gl.nodes,
                table,
            });
        }
    }
    let fitter = Fitter {
        phi,
        rules,
        nearness: o.nearness,
        estimate: o.estimate,
        diagonal,
        evaluations: AtomicU64::new(0),
    };
    let n_points = |p: u32| o.points(p);

    // Lines 1–9: fit degree-2 polynomials on every base cell, in parallel.
    let [nx, ny, nz] = o.base_grid;
    let base = [0, 1, 2].map(|a| e[a] / f64::from(o.base_grid[a]));
    let roots: Vec<[u32; 3]> = (0..nz)
        .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| [i, j, k])))
        .collect();
    let p0 = o.initial_degree;
    let fits: Vec<Fit> = roots
        .par_iter()
        .map(|ijk| {
            let lo = [0, 1, 2].map(|a| domain.min[a] + base[a] * f64::from(ijk[a]));
            fitter.fit(lo, base, p0, n_points(p0))
        })
        .collect::<Result<_, _>>()?;
    let mut cells: Vec<Cell> = roots
        .iter()
        .zip(fits)
        .map(|(ijk, fit)| Cell {
            lo: [0, 1, 2].map(|a| domain.min[a] + base[a] * f64::from(ijk[a])),
            size: base,
            level: 0,
            degree: p0,
            fit,
            first_child: 0,
        })
        .collect();
    let refinable = |c: &Cell| c.degree < o.max_degree || c.level < o.max_depth;
    let mut queue = BinaryHeap::new();
    for (i, c) in cells.iter().enumerate() {
        if refinable(c) {
            queue.push(Entry {
                key: c.fit.weighted(),
                cell: i as u32,
                degree: c.degree,
            });
        }
    }
    let measure = |f: &Fit| match o.stop_on {
        StopMeasure::Weighted => f.weighted(),
        StopMeasure::Unweighted => f.error,
    };
    let mut total: f64 = cells.iter().map(|c| measure(&c.fit)).sum();
    let mut n_coeffs = cells.len() as u64 * coefficient_count(p0);
    let mut n_leaves = cells.len();
    let mut stats = HpStats {
        iterations: 0,
        p_refinements: 0,
        h_refinements: 0,
        estimated_error: total,
        unweighted_error: 0.0,
        evaluations: 0,
        stop: StopReason::Exhausted,
        degree_histogram: Vec::new(),
        depth_histogram: Vec::new(),
        history: vec![HistoryPoint {
            coefficients: n_coeffs,
            error: total,
        }],
    };
    let mut since_recompute = 0usize;

    // Lines 10–30, a batch of the worst cells at a time, to the tighter target when the
    // degree truncation spends the difference afterwards.
    let target = o.tolerance * o.truncation;
    'refine: while total > target {
        let mut batch = Vec::with_capacity(o.batch_size);
        while batch.len() < o.batch_size {
            let Some(entry) = queue.pop() else { break };
            let c = &cells[entry.cell as usize];
            if c.first_child == 0 && c.degree == entry.degree {
                batch.push(entry.cell);
            }
        }
        if batch.is_empty() {
            stats.stop = StopReason::Exhausted;
            break;
        }
        let decisions: Vec<Result<Action, HpError>> = batch
            .par_iter()
            .map(|&id| decide(&fitter, &cells[id as usize], o))
            .collect();
        for (&id, decision) in batch.iter().zip(decisions) {
            let action = decision?;
            let idx = id as usize;
            let old = measure(&cells[idx].fit);
            match action {
                Action::P(fit) => {
                    let c = &mut cells[idx];
                    n_coeffs += fit.coeffs.len() as u64 - c.fit.coeffs.len() as u64;
                    total += measure(&fit) - old;
                    c.degree += 1;
                    c.fit = fit;
                    stats.p_refinements += 1;
                    if refinable(c) {
                        queue.push(Entry {
                            key: c.fit.weighted(),
                            cell: id,
                            degree: c.degree,
                        });
                    }
                }
                Action::H(children) => {
                    let first = cells.len() as u32;
                    let (lo, size, level, degree) = {
                        let c = &cells[idx];
                        (c.lo, c.size, c.level, c.degree)
                    };
                    let half = size.map(|s| 0.5 * s);
                    total -= old;
                    n_coeffs -= cells[idx].fit.coeffs.len() as u64;
                    for (k, fit) in children.into_iter().enumerate() {
                        total += measure(&fit);
                        n_coeffs += fit.coeffs.len() as u64;
                        let child = Cell {
                            lo: [0, 1, 2]
                                .map(|a| lo[a] + if k >> a & 1 == 1 { half[a] } else { 0.0 }),
                            size: half,
                            level: level + 1,
                            degree,
                            fit,
                            first_child: 0,
                        };
                        if refinable(&child) {
                            queue.push(Entry {
                                key: child.fit.weighted(),
                                cell: first + k as u32,
                                degree,
                            });
                        }
                        cells.push(child);
                    }
                    let c = &mut cells[idx];
                    c.first_child = first;
                    c.fit.coeffs = Vec::new();
                    n_leaves += 7;
                    stats.h_refinements += 1;
                }
            }
            stats.iterations += 1;
            since_recompute += 1;
            if since_recompute >= o.recompute_every {
                since_recompute = 0;
                total = leaf_sum(&cells, measure);
            }
            if total <= target {
                stats.stop = StopReason::Tolerance;
                break 'refine;
            }
            if n_coeffs > o.max_coefficients {
                stats.stop = StopReason::CoefficientLimit;
                break 'refine;
            }
        }
        stats.history.push(HistoryPoint {
            coefficients: n_coeffs,
            error: total,
        });
        progress(&Progress {
            iteration: stats.iterations,
            error: total,
            tolerance: o.tolerance,
            leaves: n_leaves,
            coefficients: n_coeffs,
            evaluations: fitter.evaluations.load(AtomicOrdering::Relaxed),
        });
    }
    if total <= target {
        stats.stop = StopReason::Tolerance;
    }
    if o.truncation < 1.0 {
        let total = leaf_sum(&cells, measure);
        n_coeffs = truncate_degrees(&mut cells, o, o.tolerance - total);
    }
    stats.history.push(HistoryPoint {
        coefficients: n_coeffs,
        error: leaf_sum(&cells, measure),
    });
    stats.estimated_error = leaf_sum(&cells, Fit::weighted);
    stats.unweighted_error = leaf_sum(&cells, |f| f.error);
    stats.evaluations = fitter.evaluations.load(AtomicOrdering::Relaxed);
    let volume = e[0] * e[1] * e[2];
    let mut degree_h = vec![(0u64, 0.0); o.max_degree as usize + 1];
    let mut depth_h = vec![(0u64, 0.0); o.max_depth as usize + 1];
    for c in cells.iter().filter(|c| c.first_child == 0) {
        let v = c.size[0] * c.size[1] * c.size[2] / volume;
        degree_h[c.degree as usize].0 += 1;
        degree_h[c.degree as usize].1 += v;
        depth_h[c.level as usize].0 += 1;
        depth_h[c.level as usize].1 += v;
    }
    stats.degree_histogram = degree_h;
    stats.depth_histogram = depth_h;
    let (nodes, coeffs) = flatten(&cells, roots.len());
    Ok(HpField {
        domain,
        grid: o.base_grid,
        limits: [o.max_degree, o.max_depth],
        nodes,
        coeffs,
        stats,
    })
}

/// The degree truncation of [`HpOptions::truncation`] on the leaves of `cells`, spending at
/// most `budget` of the aggregate error; returns the coefficient count after it. A truncated
/// leaf's error estimate grows by the energy it dropped (its estimate stays the estimate of
/// its remaining error), and its nearness weight stays (the mean, ĉ_000, is kept).
fn truncate_degrees(cells: &mut [Cell], o: &HpOptions, budget: f64) -> u64 {
    let leaf_ids: Vec<usize> = (0..cells.len())
        .filter(|&i| cells[i].first_child == 0)
        .collect();
    let jacobian = |c: &Cell| c.size[0] * c.size[1] * c.size[2] / 8.0;
    let degrees = {
        let leaves: Vec<degree_truncation::Leaf<'_>> = leaf_ids
            .iter()
            .map(|&i| {
                let c = &cells[i];
                let kappa = match o.stop_on {
                    StopMeasure::Weighted => c.fit.kappa,
                    StopMeasure::Unweighted => 1.0,
                };
                degree_truncation::Leaf {
                    coeffs: &c.fit.coeffs,
                    degree: c.degree,
                    weight: kappa * jacobian(c),
                }
            })
            .collect();
        degree_truncation::plan(&leaves, budget.max(0.0), 0).0
    };
    let mut n = 0;
    for (&i, &q) in leaf_ids.iter().zip(&degrees) {
        let c = &mut cells[i];
        if q < c.degree {
            let dropped: f64 = (q + 1..=c.degree)
                .map(|d| degree_truncation::shell_energy(&c.fit.coeffs, c.degree, d))
                .sum();
            c.fit.error += jacobian(c) * dropped;
            c.fit.coeffs = degree_truncation::truncated(&c.fit.coeffs, c.degree, q);
            c.degree = q;
        }
        n += c.fit.coeffs.len() as u64;
    }
    n
}

/// Lines 12–16: estimate the improvement of p- and h-refinement (Eq. 5.7–5.9, with the
/// nearness weights applied to every error) and compute the chosen refinement's fits.
fn decide(fitter: &Fitter<'_>, c: &Cell, o: &HpOptions) -> Result<Action, HpError> {
    let p = c.degree;
    let can_p = p < o.max_degree;
    let can_h = c.level < o.max_depth;
    let p_fit = if can_p {
        Some(fitter.fit(c.lo, c.size, p + 1, o.points(p + 1))?)
    } else {
        None
    };
    let h_fits = if can_h {
        let half = c.size.map(|s| 0.5 * s);
        let mut fits = Vec::with_capacity(8);
        for k in 0..8 {
            let lo = [0, 1, 2].map(|a| c.lo[a] + if k >> a & 1 == 1 { half[a] } else { 0.0 });
            fits.push(fitter.fit(lo, half, p, o.points(p))?);
        }
        Some(fits)
    } else {
        None
    };
    let eps = c.fit.weighted();
    let nc = |d: u32| coefficient_count(d) as f64;
    let choose_p = match (&p_fit, &h_fits) {
        (Some(pf), Some(hf)) => {
            // Eq. 5.8 and 5.9.
            let mu = (eps - o.alpha * pf.weighted()) / (nc(p + 1) - nc(p));
            let worst_child = hf.iter().map(Fit::weighted).fold(0.0, f64::max);
            let nu = (eps - 8.0 * worst_child) / (7.0 * nc(p));
            mu > nu
        }
        (Some(_), None) => true,
        _ => false,
    };
    match (choose_p, p_fit, h_fits) {
        (true, Some(pf), _) => Ok(Action::P(pf)),
        (_, _, Some(hf)) => Ok(Action::H(hf)),
        // Unreachable: only refinable cells are queued, so one of the two fits exists.
        (_, Some(pf), None) => Ok(Action::P(pf)),
        (_, None, None) => Err(HpError::Options("a final cell was queued".to_owned())),
    }
}

fn leaf_sum(cells: &[Cell], f: impl Fn(&Fit) -> f64) -> f64 {
    cells
        .iter()
        .filter(|c| c.first_child == 0)
        .map(|c| f(&c.fit))
        .sum()
}

/// Lays the octree out as in `seam_formats::hp_sdf`: roots first, then each subtree in
/// depth-first order with the 8 children of a node consecutive.
fn flatten(cells: &[Cell], n_roots: usize) -> (Vec<u64>, Vec<f64>) {
    let mut nodes = vec![0u64; n_roots];
    let mut coeffs = Vec::new();
    let mut stack = Vec::new();
    for root in 0..n_roots {
        stack.push((root, root));
        while let Some((cid, slot)) = stack.pop() {
            let c = &cells[cid];
            if c.first_child == 0 {
                nodes[slot] = pack_leaf(coeffs.len() as u64, c.degree);
                coeffs.extend_from_slice(&c.fit.coeffs);
            } else {
                let first = nodes.len();
                nodes.resize(first + 8, 0);
                nodes[slot] = first as u64;
                for k in (0..8).rev() {
                    stack.push((c.first_child as usize + k, first + k));
                }
            }
        }
    }
    (nodes, coeffs)
}
