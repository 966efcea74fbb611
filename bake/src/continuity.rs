//! Weak continuity post-process for hp-SDFs (thesis Sect. 5.4, Eq. 5.10–5.11).
//!
//! Per-cell fits jump across cell interfaces. The interface error
//! `E = Σ_i ½ ∫_Γi (f_l − f_r)² dA` (Eq. 5.10) plus the regularization
//! `β Ψ = β/2 Σ_e ∫_Ωe (f_e − f'_e)² dx` that keeps the field close to the original fit `f'`
//! is minimized by solving `(M + β I) c = β c'` (Eq. 5.11). Here the unknowns are the
//! reference-basis coefficients ĉ, in which `Ψ_e = V_e/16 |ĉ_e − ĉ'_e|²`, so the system reads
//! `(M̂ + β D) ĉ = β D ĉ'` with `D = diag(V_e/8)`: the same minimizer.
//!
//! The matrix is never assembled: a product `M̂ x` evaluates, for every leaf, the jumps at
//! Gauss points of each of its interfaces (exact for the polynomial degrees involved) and
//! accumulates `Bᵀ W j`. Each leaf gathers only its own rows, so the product is parallel
//! (rayon) and deterministic. The system is solved with faer's preconditioned conjugate
//! gradients and a Jacobi preconditioner, starting from ĉ'.
//!
//! Interfaces include faces between leaves of different octree levels (the smaller face is
//! the interface) and between neighbouring base cells; faces on the domain boundary have
//! none.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::matrix_free::conjugate_gradient::{
    CgParams, conjugate_gradient, conjugate_gradient_scratch,
};
use faer::matrix_free::{InitialGuessStatus, LinOp, Precond};
use faer::{Mat, MatMut, MatRef, Par};
use rayon::prelude::*;
use seam_formats::hp_sdf::{LEAF_BIT, coefficient_count, unpack_leaf};
use seam_runtime::legendre::{self, MAX_DEGREE};

use crate::hp_fit::HpField;
use crate::quadrature::GaussLegendre;

/// What the post-process did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuityReport {
    /// The regularization parameter β.
    pub beta: f64,
    /// Interior interfaces.
    pub interfaces: usize,
    /// Unknowns (coefficients).
    pub unknowns: usize,
    /// Conjugate-gradient iterations.
    pub iterations: usize,
    /// Relative residual reached.
    pub residual: f64,
    /// RMS jump over all interfaces before, `√(Σ ∫ (f_l − f_r)² dA / Σ |Γ|)`.
    pub jump_before: f64,
    /// RMS jump after.
    pub jump_after: f64,
    /// RMS change of the field over the domain, `√(∫ (f − f')² dx / V)`.
    pub change: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

#[derive(Debug, Clone, Copy)]
struct Leaf {
    lo: [f64; 3],
    size: [f64; 3],
    level: u32,
    degree: usize,
    offset: usize,
}

/// A face shared by two leaves: the face of `small` (the smaller or equal leaf) on `axis`,
/// at its upper side if `upper`.
#[derive(Debug, Clone, Copy)]
struct Interface {
    small: u32,
    big: u32,
    axis: usize,
    upper: bool,
}

/// Leaf boxes from the flattened octree.
/// The leaves, and for every node the index of its leaf in that list (`u32::MAX` for internal
/// nodes).
fn leaves_of(field: &HpField) -> (Vec<Leaf>, Vec<u32>) {
    let e = field.domain.extent();
    let base = [0, 1, 2].map(|a| e[a] / f64::from(field.grid[a]));
    let mut out = Vec::new();
    let mut leaf_of_node = vec![u32::MAX; field.nodes.len()];
    let [nx, ny, _] = field.grid.map(|g| g as usize);
    let mut stack = Vec::new();
    for root in 0..field.grid.iter().map(|&g| g as usize).product() {
        let ijk = [root % nx, (root / nx) % ny, root / (nx * ny)];
        let lo = [0, 1, 2].map(|a| field.domain.min[a] + base[a] * ijk[a] as f64);
        stack.push((root, lo, base, 0u32));
        while let Some((node, lo, size, level)) = stack.pop() {
            let n = field.nodes[node];
            if n & LEAF_BIT != 0 {
                let (offset, degree) = unpack_leaf(n);
                leaf_of_node[node] = out.len() as u32;
                out.push(Leaf {
                    lo,
                    size,
                    level,
                    degree: degree as usize,
                    offset: offset as usize,
                });
            } else {
                let half = size.map(|s| 0.5 * s);
                // Reversed, so that leaves are listed in coefficient order.
                for k in (0..8).rev() {
                    let clo =
                        [0, 1, 2].map(|a| lo[a] + if k >> a & 1 == 1 { half[a] } else { 0.0 });
                    stack.push((n as usize + k, clo, half, level + 1));
                }
            }
        }
    }
    (out, leaf_of_node)
}

/// The leaf containing `p` (its index in `leaves_of`), if `p` is inside the domain.
fn locate(field: &HpField, leaf_of_node: &[u32], p: [f64; 3]) -> Option<u32> {
    let e = field.domain.extent();
    let mut cell = [0usize; 3];
    let mut u = [0.0; 3];
    for a in 0..3 {
        if !(p[a] >= field.domain.min[a] && p[a] <= field.domain.max[a]) {
            return None;
        }
        let x = (p[a] - field.domain.min[a]) / e[a] * f64::from(field.grid[a]);
        let c = (x as usize).min(field.grid[a] as usize - 1);
        cell[a] = c;
        u[a] = x - c as f64;
    }
    let [nx, ny, _] = field.grid.map(|g| g as usize);
    let mut index = cell[0] + nx * (cell[1] + ny * cell[2]);
    let mut node = field.nodes[index];
    while node & LEAF_BIT == 0 {
        let mut child = node as usize;
        for (a, ua) in u.iter_mut().enumerate() {
            let upper = usize::from(*ua >= 0.5);
            child += upper << a;
            *ua = 2.0 * *ua - upper as f64;
        }
        index = child;
        node = field.nodes[child];
    }
    Some(leaf_of_node[index])
}

fn interfaces_of(field: &HpField, leaves: &[Leaf], leaf_of_node: &[u32]) -> Vec<Interface> {
    let mut out = Vec::new();
    for (i, l) in leaves.iter().enumerate() {
        for axis in 0..3 {
            for upper in [false, true] {
                let mut p = [0, 1, 2].map(|a| l.lo[a] + 0.5 * l.size[a]);
                let eps = 1e-7 * l.size[axis];
                p[axis] = if upper {
                    l.lo[axis] + l.size[axis] + eps
                } else {
                    l.lo[axis] - eps
                };
                let Some(j) = locate(field, leaf_of_node, p) else {
                    continue;
                };
                let r = &leaves[j as usize];
                // Count each interface once: from the smaller leaf, or from the lower leaf of
                // two equal ones.
                if r.level < l.level || (r.level == l.level && upper) {
                    out.push(Interface {
                        small: i as u32,
                        big: j,
                        axis,
                        upper,
                    });
                }
            }
        }
    }
    out
}

/// Reference coordinates of `p` in `leaf`.
fn reference(leaf: &Leaf, p: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|a| (2.0 * (p[a] - leaf.lo[a]) / leaf.size[a] - 1.0).clamp(-1.0, 1.0))
}

/// All basis values `φ_a(t_x) φ_b(t_y) φ_c(t_z)` of degree `p` at `t`, in coefficient order.
fn basis_vector(p: usize, t: [f64; 3], out: &mut Vec<f64>) {
    let mut v = [[0.0; MAX_DEGREE + 1]; 3];
    for a in 0..3 {
        legendre::eval(p, t[a], &mut v[a]);
    }
    out.clear();
    for a in 0..=p {
        for b in 0..=p - a {
            let ab = v[0][a] * v[1][b];
            for c in 0..=p - a - b {
                out.push(ab * v[2][c]);
            }
        }
    }
}

/// Gauss points and weights (area element included) of an interface's face.
fn face_points(f: &Interface, leaves: &[Leaf], rules: &[GaussLegendre]) -> Vec<([f64; 3], f64)> {
    let s = &leaves[f.small as usize];
    let b = &leaves[f.big as usize];
    let m = s.degree.max(b.degree) + 1;
    let rule = &rules[m.min(rules.len() - 1)];
    let (u, v) = ((f.axis + 1) % 3, (f.axis + 2) % 3);
    let x = if f.upper {
        s.lo[f.axis] + s.size[f.axis]
    } else {
        s.lo[f.axis]
    };
    let area = s.size[u] * s.size[v] / 4.0;
    let mut out = Vec::with_capacity(m * m);
    for i in 0..m {
        for j in 0..m {
            let mut p = [0.0; 3];
            p[f.axis] = x;
            p[u] = s.lo[u] + 0.5 * (rule.nodes[i] + 1.0) * s.size[u];
            p[v] = s.lo[v] + 0.5 * (rule.nodes[j] + 1.0) * s.size[v];
            out.push((p, area * rule.weights[i] * rule.weights[j]));
        }
    }
    out
}

/// The matrix-free operator `M̂ + β D`.
struct System<'a> {
    leaves: &'a [Leaf],
    interfaces: &'a [Interface],
    /// Per leaf: its interfaces and whether it is the small side.
    incident: Vec<Vec<(u32, bool)>>,
    rules: Vec<GaussLegendre>,
    beta: f64,
    n: usize,
}

impl std::fmt::Debug for System<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "System({} unknowns, {} interfaces)",
            self.n,
            self.interfaces.len()
        )
    }
}

impl System<'_> {
    fn value(&self, leaf: &Leaf, x: &[f64], p: [f64; 3]) -> f64 {
        let c = x
            .get(leaf.offset..leaf.offset + coefficient_count(leaf.degree as u32) as usize)
            .unwrap_or(&[]);
        legendre::eval_leaf(leaf.degree, c, reference(leaf, p))
    }

    /// `y = (M̂ + β D) x`, leaf by leaf.
    fn apply_to(&self, x: &[f64], y: &mut [f64]) {
        let rows: Vec<Vec<f64>> = (0..self.leaves.len())
            .into_par_iter()
            .map(|li| {
                let leaf = &self.leaves[li];
                let nc = coefficient_count(leaf.degree as u32) as usize;
                let mut row = vec![0.0; nc];
                let mut phi = Vec::with_capacity(nc);
                for &(fi, is_small) in &self.incident[li] {
                    let f = &self.interfaces[fi as usize];
                    let other = &self.leaves[if is_small { f.big } else { f.small } as usize];
                    for (p, w) in face_points(f, self.leaves, &self.rules) {
                        let jump = self.value(leaf, x, p) - self.value(other, x, p);
                        basis_vector(leaf.degree, reference(leaf, p), &mut phi);
                        for (r, b) in row.iter_mut().zip(&phi) {
                            *r += w * jump * b;
                        }
                    }
                }
                let d = self.beta * leaf.size[0] * leaf.size[1] * leaf.size[2] / 8.0;
                for (r, xv) in row.iter_mut().zip(&x[leaf.offset..leaf.offset + nc]) {
                    *r += d * xv;
                }
                row
            })
            .collect();
        for (leaf, row) in self.leaves.iter().zip(rows) {
            y[leaf.offset..leaf.offset + row.len()].copy_from_slice(&row);
        }
    }

    /// The diagonal of `M̂ + β D`.
    fn diagonal(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.n];
        let parts: Vec<Vec<f64>> = (0..self.leaves.len())
            .into_par_iter()
            .map(|li| {
                let leaf = &self.leaves[li];
                let nc = coefficient_count(leaf.degree as u32) as usize;
                let d = self.beta * leaf.size[0] * leaf.size[1] * leaf.size[2] / 8.0;
                let mut diag = vec![d; nc];
                let mut phi = Vec::with_capacity(nc);
                for &(fi, _) in &self.incident[li] {
                    for (p, w) in
                        face_points(&self.interfaces[fi as usize], self.leaves, &self.rules)
                    {
                        basis_vector(leaf.degree, reference(leaf, p), &mut phi);
                        for (g, b) in diag.iter_mut().zip(&phi) {
                            *g += w * b * b;
                        }
                    }
                }
                diag
            })
            .collect();
        for (leaf, part) in self.leaves.iter().zip(parts) {
            out[leaf.offset..leaf.offset + part.len()].copy_from_slice(&part);
        }
        out
    }

    /// `Σ ∫ (f_l − f_r)² dA` and `Σ |Γ|` over all interfaces.
    fn jump_energy(&self, x: &[f64]) -> (f64, f64) {
        self.interfaces
            .par_iter()
            .map(|f| {
                let (s, b) = (&self.leaves[f.small as usize], &self.leaves[f.big as usize]);
                let mut e = 0.0;
                let mut area = 0.0;
                for (p, w) in face_points(f, self.leaves, &self.rules) {
                    let j = self.value(s, x, p) - self.value(b, x, p);
                    e += w * j * j;
                    area += w;
                }
                (e, area)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
    }
}

fn column(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, 0)]).collect()
}

fn store(mut out: MatMut<'_, f64>, v: &[f64]) {
    for (i, x) in v.iter().enumerate() {
        out[(i, 0)] = *x;
    }
}

impl LinOp<f64> for System<'_> {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        self.n
    }
    fn ncols(&self) -> usize {
        self.n
    }
    fn apply(&self, out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, _par: Par, _stack: &mut MemStack) {
        let x = column(rhs);
        let mut y = vec![0.0; self.n];
        self.apply_to(&x, &mut y);
        store(out, &y);
    }
    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.apply(out, rhs, par, stack);
    }
}

/// Jacobi preconditioner: multiplication by the inverse diagonal.
#[derive(Debug)]
struct Jacobi(Vec<f64>);

impl LinOp<f64> for Jacobi {
    fn apply_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn nrows(&self) -> usize {
        self.0.len()
    }
    fn ncols(&self) -> usize {
        self.0.len()
    }
    fn apply(
        &self,
        mut out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        _par: Par,
        _stack: &mut MemStack,
    ) {
        for (i, d) in self.0.iter().enumerate() {
            out[(i, 0)] = rhs[(i, 0)] * d;
        }
    }
    fn conj_apply(
        &self,
        out: MatMut<'_, f64>,
        rhs: MatRef<'_, f64>,
        par: Par,
        stack: &mut MemStack,
    ) {
        self.apply(out, rhs, par, stack);
    }
}

impl Precond<f64> for Jacobi {
    fn apply_in_place_scratch(&self, _rhs_ncols: usize, _par: Par) -> StackReq {
        StackReq::EMPTY
    }
    fn apply_in_place(&self, mut rhs: MatMut<'_, f64>, _par: Par, _stack: &mut MemStack) {
        for (i, d) in self.0.iter().enumerate() {
            rhs[(i, 0)] *= d;
        }
    }
    fn conj_apply_in_place(&self, rhs: MatMut<'_, f64>, par: Par, stack: &mut MemStack) {
        self.apply_in_place(rhs, par, stack);
    }
}

/// Replaces the coefficients of `field` by the weakly continuous solution for `beta`.
pub fn enforce(field: &mut HpField, beta: f64) -> Result<ContinuityReport, String> {
    if !(beta.is_finite() && beta > 0.0) {
        return Err(format!(
            "the continuity parameter β = {beta} must be a positive number"
        ));
    }
    let start = std::time::Instant::now();
    let (leaves, leaf_of_node) = leaves_of(field);
    let interfaces = interfaces_of(field, &leaves, &leaf_of_node);
    let mut incident = vec![Vec::new(); leaves.len()];
    for (i, f) in interfaces.iter().enumerate() {
        incident[f.small as usize].push((i as u32, true));
        incident[f.big as usize].push((i as u32, false));
    }
    let max_m = leaves.iter().map(|l| l.degree).max().unwrap_or(0) + 2;
    let rules: Vec<GaussLegendre> = (0..=max_m).map(GaussLegendre::new).collect();
    let n = field.coeffs.len();
    let system = System {
        leaves: &leaves,
        interfaces: &interfaces,
        incident,
        rules,
        beta,
        n,
    };
    let original = field.coeffs.clone();
    let (e0, area) = system.jump_energy(&original);
    // Right-hand side β D ĉ'.
    let mut rhs = Mat::<f64>::zeros(n, 1);
    for l in &leaves {
        let d = beta * l.size[0] * l.size[1] * l.size[2] / 8.0;
        let nc = coefficient_count(l.degree as u32) as usize;
        for k in l.offset..l.offset + nc {
            rhs[(k, 0)] = d * original[k];
        }
    }
    let precond = Jacobi(
        system
            .diagonal()
            .iter()
            .map(|d| if *d > 0.0 { 1.0 / d } else { 1.0 })
            .collect(),
    );
    let mut x = Mat::<f64>::zeros(n, 1);
    store(x.as_mut(), &original);
    let params = CgParams {
        initial_guess: InitialGuessStatus::MaybeNonZero,
        rel_tolerance: 1e-8,
        max_iters: 2000,
        ..CgParams::default()
    };
    let req = conjugate_gradient_scratch(&precond, &system, 1, Par::Seq);
    let mut buf = MemBuffer::new(req);
    let stack = MemStack::new(&mut buf);
    let info = conjugate_gradient(
        x.as_mut(),
        &precond,
        &system,
        rhs.as_ref(),
        params,
        |_| {},
        Par::Seq,
        stack,
    )
    .map_err(|e| format!("the continuity solve failed: {e:?}"))?;
    let solution = column(x.as_ref());
    let (e1, _) = system.jump_energy(&solution);
    let mut change = 0.0;
    for l in &leaves {
        let nc = coefficient_count(l.degree as u32) as usize;
        let v = l.size[0] * l.size[1] * l.size[2] / 8.0;
        for k in l.offset..l.offset + nc {
            change += v * (solution[k] - original[k]).powi(2);
        }
    }
    let ext = field.domain.extent();
    let volume = ext[0] * ext[1] * ext[2];
    field.coeffs = solution;
    Ok(ContinuityReport {
        beta,
        interfaces: interfaces.len(),
        unknowns: n,
        iterations: info.iter_count,
        residual: info.rel_residual,
        jump_before: (e0 / area.max(f64::MIN_POSITIVE)).sqrt(),
        jump_after: (e1 / area.max(f64::MIN_POSITIVE)).sqrt(),
        change: (change / volume).sqrt(),
        seconds: start.elapsed().as_secs_f64(),
    })
}
