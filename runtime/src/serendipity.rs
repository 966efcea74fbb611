//! The 32-node cubic serendipity hexahedron of density maps (thesis Sect. 7.5, Eq. 7.7–7.8).
//!
//! Nodes in isoparametric coordinates `ξ = (ξ, η, ζ) ∈ [−1, 1]³`, in this order:
//!
//! - 0–7: corners, node `i` at `ξ = ±1` by bit 0 of `i`, `η` by bit 1, `ζ` by bit 2
//!   (Eq. 7.7: `N = (1 + ξᵢξ)(1 + ηᵢη)(1 + ζᵢζ) (9(ξ² + η² + ζ²) − 19) / 64`);
//! - 8–15: nodes on the four edges along ξ, at `ξ = −⅓, +⅓` for edge `(η, ζ)` given by bits
//!   0 and 1 of `(i − 8) / 2`: node `8 + 2e + s` at `ξ = (2s − 1)/3`
//!   (Eq. 7.8: `N = 9 (1 − ξ²)(1 + 9ξᵢξ)(1 + ηᵢη)(1 + ζᵢζ) / 64`);
//! - 16–23: the same along η (edge bits: ξ, ζ); 24–31: along ζ (edge bits: ξ, η).
//!
//! The shape functions sum to one, interpolate their nodes, and reproduce every polynomial of
//! the serendipity space (complete cubics and more), so the interpolant is C⁰ across shared
//! faces and third-order accurate.

/// Number of nodes of the element.
pub const NODES: usize = 32;

/// Isoparametric coordinates of node `i`.
pub fn node(i: usize) -> [f64; 3] {
    let sign = |b: usize| if b == 1 { 1.0 } else { -1.0 };
    if i < 8 {
        return [sign(i & 1), sign(i >> 1 & 1), sign(i >> 2 & 1)];
    }
    let axis = (i - 8) / 8;
    let local = (i - 8) % 8;
    let edge = local / 2;
    let along = if local.is_multiple_of(2) {
        -1.0 / 3.0
    } else {
        1.0 / 3.0
    };
    let (u, v) = (sign(edge & 1), sign(edge >> 1 & 1));
    match axis {
        0 => [along, u, v],
        1 => [u, along, v],
        _ => [u, v, along],
    }
}

/// Per-axis factors shared by all 32 shape functions.
struct Factors {
    /// `1 − x`, `1 + x` per axis.
    lin: [[f64; 2]; 3],
    /// `1 − x²`.
    quad: [f64; 3],
    /// `1 − 3x`, `1 + 3x` (= `1 + 9 xᵢ x` for `xᵢ = ∓⅓`).
    cub: [[f64; 2]; 3],
}

impl Factors {
    fn new(x: [f64; 3]) -> Factors {
        Factors {
            lin: x.map(|v| [1.0 - v, 1.0 + v]),
            quad: x.map(|v| 1.0 - v * v),
            cub: x.map(|v| [1.0 - 3.0 * v, 1.0 + 3.0 * v]),
        }
    }
}

/// The 32 shape function values at `x` (isoparametric).
///
/// ```
/// use seam_runtime::serendipity::{node, shape_functions};
/// let n = shape_functions(node(17));
/// assert!((n[17] - 1.0).abs() < 1e-14 && n.iter().sum::<f64>() - 1.0 < 1e-14);
/// ```
pub fn shape_functions(x: [f64; 3]) -> [f64; NODES] {
    let f = Factors::new(x);
    let mut n = [0.0; NODES];
    let r2 = 9.0 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) - 19.0;
    for (i, ni) in n.iter_mut().enumerate().take(8) {
        let (a, b, c) = (i & 1, i >> 1 & 1, i >> 2 & 1);
        *ni = f.lin[0][a] * f.lin[1][b] * f.lin[2][c] * r2 / 64.0;
    }
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        // Edge bits name the two other axes in increasing order.
        let (p, q) = if u < v { (u, v) } else { (v, u) };
        for edge in 0..4 {
            let (bp, bq) = (edge & 1, edge >> 1 & 1);
            let side = f.lin[p][bp] * f.lin[q][bq] * f.quad[axis] * 9.0 / 64.0;
            n[8 + 8 * axis + 2 * edge] = side * f.cub[axis][0];
            n[8 + 8 * axis + 2 * edge + 1] = side * f.cub[axis][1];
        }
    }
    n
}

/// The 32 shape function values and their gradients (isoparametric) at `x`.
pub fn shape_functions_with_gradients(x: [f64; 3]) -> ([f64; NODES], [[f64; 3]; NODES]) {
    let f = Factors::new(x);
    let mut n = [0.0; NODES];
    let mut g = [[0.0; 3]; NODES];
    let r2 = 9.0 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) - 19.0;
    // d/dx of the linear factors: ∓1.
    let dl = [-1.0, 1.0];
    for i in 0..8 {
        let b = [i & 1, i >> 1 & 1, i >> 2 & 1];
        let l = [f.lin[0][b[0]], f.lin[1][b[1]], f.lin[2][b[2]]];
        let prod = l[0] * l[1] * l[2];
        n[i] = prod * r2 / 64.0;
        for a in 0..3 {
            let others = l[(a + 1) % 3] * l[(a + 2) % 3];
            g[i][a] = (dl[b[a]] * others * r2 + prod * 18.0 * x[a]) / 64.0;
        }
    }
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let (p, q) = if u < v { (u, v) } else { (v, u) };
        for edge in 0..4 {
            let (bp, bq) = (edge & 1, edge >> 1 & 1);
            let lp = f.lin[p][bp];
            let lq = f.lin[q][bq];
            for s in 0..2 {
                let idx = 8 + 8 * axis + 2 * edge + s;
                let c = f.cub[axis][s];
                let dc = if s == 0 { -3.0 } else { 3.0 };
                let k = 9.0 / 64.0;
                n[idx] = k * f.quad[axis] * c * lp * lq;
                g[idx][axis] = k * (-2.0 * x[axis] * c + f.quad[axis] * dc) * lp * lq;
                g[idx][p] = k * f.quad[axis] * c * dl[bp] * lq;
                g[idx][q] = k * f.quad[axis] * c * lp * dl[bq];
            }
        }
    }
    (n, g)
}

/// The interpolant `Σᵢ Nᵢ(x) vᵢ` of node values `v` (element node order) at `x`, and with
/// `GRAD` its gradient (isoparametric), without forming the 32 shape functions.
///
/// The shape functions factor per axis (Eq. 7.7–7.8), so the sum splits into a trilinear
/// blend `A` of the corner values times `(9|x|² − 19)/64`, and per axis a bilinear blend
/// `B₀, B₁` of that axis' edge values (one per edge node position) times
/// `9/64 (1 − x²)(1 ∓ 3x)`. That costs about a third of the flops of the shape-function form,
/// and the gradient comes from the same factors.
///
/// ```
/// use seam_runtime::serendipity::{NODES, interpolate, node, shape_functions};
/// let v: [f64; NODES] = std::array::from_fn(|i| (i as f64 * 0.37).sin());
/// let x = [0.2, -0.5, 0.7];
/// let n = shape_functions(x);
/// let direct: f64 = (0..NODES).map(|i| n[i] * v[i]).sum();
/// let (fast, _) = interpolate::<false>(x, &v);
/// assert!((fast - direct).abs() < 1e-13);
/// // Values are interpolated at the nodes.
/// assert!((interpolate::<false>(node(17), &v).0 - v[17]).abs() < 1e-13);
/// ```
#[inline(always)]
pub fn interpolate<const GRAD: bool>(x: [f64; 3], v: &[f64; NODES]) -> (f64, [f64; 3]) {
    let l = x.map(|t| [1.0 - t, 1.0 + t]);
    const DL: [f64; 2] = [-1.0, 1.0];
    // Corners: trilinear blend A and its derivatives.
    let mut a = 0.0;
    let mut da = [0.0; 3];
    for (d, &vd) in v.iter().enumerate().take(8) {
        let (bx, by, bz) = (d & 1, d >> 1 & 1, d >> 2 & 1);
        a += vd * l[0][bx] * l[1][by] * l[2][bz];
        if GRAD {
            da[0] += vd * DL[bx] * l[1][by] * l[2][bz];
            da[1] += vd * l[0][bx] * DL[by] * l[2][bz];
            da[2] += vd * l[0][bx] * l[1][by] * DL[bz];
        }
    }
    let r2 = 9.0 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) - 19.0;
    let mut value = a * r2 / 64.0;
    let mut grad = [0.0; 3];
    if GRAD {
        for k in 0..3 {
            grad[k] = (da[k] * r2 + a * 18.0 * x[k]) / 64.0;
        }
    }
    // Edges along each axis: the other two axes in increasing order name the edge.
    for axis in 0..3 {
        let (p, q) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let mut b = [0.0; 2];
        let mut db = [[0.0; 2]; 2];
        for e in 0..4 {
            let (bp, bq) = (e & 1, e >> 1 & 1);
            let w = l[p][bp] * l[q][bq];
            for (s, bs) in b.iter_mut().enumerate() {
                let ve = v[8 + 8 * axis + 2 * e + s];
                *bs += ve * w;
                if GRAD {
                    db[s][0] += ve * DL[bp] * l[q][bq];
                    db[s][1] += ve * l[p][bp] * DL[bq];
                }
            }
        }
        let t = x[axis];
        let quad = 1.0 - t * t;
        let (c0, c1) = (1.0 - 3.0 * t, 1.0 + 3.0 * t);
        let k = 9.0 / 64.0;
        let blend = c0 * b[0] + c1 * b[1];
        value += k * quad * blend;
        if GRAD {
            grad[axis] += k * (-2.0 * t * blend + quad * 3.0 * (b[1] - b[0]));
            grad[p] += k * quad * (c0 * db[0][0] + c1 * db[1][0]);
            grad[q] += k * quad * (c0 * db[0][1] + c1 * db[1][1]);
        }
    }
    (value, grad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_are_distinct_and_interpolated() {
        for i in 0..NODES {
            let n = shape_functions(node(i));
            for (j, v) in n.iter().enumerate() {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((v - expected).abs() < 1e-13, "N_{j}(x_{i}) = {v}");
            }
            for j in 0..i {
                assert_ne!(node(i), node(j));
            }
        }
    }

    #[test]
    fn cubics_are_reproduced() {
        // Every monomial of total degree ≤ 3 (and the serendipity extras x²yz-free terms).
        let monomials: Vec<[i32; 3]> = (0..=3)
            .flat_map(|a| (0..=3 - a).flat_map(move |b| (0..=3 - a - b).map(move |c| [a, b, c])))
            .chain([
                [3, 1, 0],
                [1, 3, 0],
                [0, 3, 1],
                [0, 1, 3],
                [3, 0, 1],
                [1, 0, 3],
                [1, 1, 1],
            ])
            .collect();
        let x = [0.31, -0.77, 0.12];
        for m in monomials {
            let f = |p: [f64; 3]| p[0].powi(m[0]) * p[1].powi(m[1]) * p[2].powi(m[2]);
            let n = shape_functions(x);
            let interp: f64 = (0..NODES).map(|i| n[i] * f(node(i))).sum();
            assert!(
                (interp - f(x)).abs() < 1e-13,
                "monomial {m:?}: {interp} vs {}",
                f(x)
            );
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let x = [0.21, 0.64, -0.48];
        let (n, g) = shape_functions_with_gradients(x);
        let n0 = shape_functions(x);
        let h = 1e-6;
        for i in 0..NODES {
            assert!((n[i] - n0[i]).abs() < 1e-15);
            for a in 0..3 {
                let (mut lo, mut hi) = (x, x);
                lo[a] -= h;
                hi[a] += h;
                let fd = (shape_functions(hi)[i] - shape_functions(lo)[i]) / (2.0 * h);
                assert!(
                    (fd - g[i][a]).abs() < 1e-8,
                    "node {i} axis {a}: {fd} vs {}",
                    g[i][a]
                );
            }
        }
    }

    #[test]
    fn factored_interpolation_matches_the_shape_functions() {
        let v: [f64; NODES] = std::array::from_fn(|i| ((i * 7 + 3) as f64 * 0.61).cos());
        for x in [
            [0.1, 0.2, 0.3],
            [-0.9, 0.45, -0.05],
            [1.0, -1.0, 0.33],
            [0.0; 3],
        ] {
            let (n, g) = shape_functions_with_gradients(x);
            let value: f64 = (0..NODES).map(|i| n[i] * v[i]).sum();
            let grad: [f64; 3] = [0, 1, 2].map(|a| (0..NODES).map(|i| g[i][a] * v[i]).sum());
            let (fv, fg) = interpolate::<true>(x, &v);
            assert!((fv - value).abs() < 1e-13, "{fv} vs {value}");
            for a in 0..3 {
                assert!(
                    (fg[a] - grad[a]).abs() < 1e-12,
                    "axis {a}: {} vs {}",
                    fg[a],
                    grad[a]
                );
            }
            assert_eq!(interpolate::<false>(x, &v).0, fv);
        }
    }
}
