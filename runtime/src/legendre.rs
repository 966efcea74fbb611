//! Normalized Legendre polynomials and the tensor-product basis of the hp-SDF (thesis
//! Sect. 5.3, Eq. 5.4).
//!
//! On the reference interval `[−1, 1]` the basis functions are `φ_k(t) = √((2k+1)/2) L_k(t)`,
//! orthonormal: `∫ φ_j φ_k dt = δ_jk`. A cell `[a, b]` maps to the reference interval by
//! `t = 2 (x − a)/(b − a) − 1`; the thesis' shifted, normalized polynomials `P_ρ` of Eq. 5.4 are
//! `√(2/(b − a)) φ_ρ(t)` per axis, so coefficients of the reference basis differ from the
//! thesis' by the constant factor `√(V/8)` of the cell volume `V` (see `seam_bake::hp_fit`).
//!
//! The three-term recurrence of Eq. 5.4, `k L_k = (2k−1) t L_{k−1} − (k−1) L_{k−2}`, and the
//! derivative recurrence `L'_k = L'_{k−2} + (2k−1) L_{k−1}` evaluate all degrees `0..=p` in
//! `O(p)`, sharing the terms between value and gradient (Table 5.1).

use seam_formats::hp_sdf::{QuantizedLeaf, coefficient_index, shell_major};

/// Highest degree the fixed-size evaluation buffers hold.
pub const MAX_DEGREE: usize = 32;

/// Number of coefficients of a polynomial of total degree ≤ `p` in three variables,
/// `nc(p) = (p+1)(p+2)(p+3)/6` (Sect. 5.3).
///
/// ```
/// assert_eq!(seam_runtime::legendre::coefficient_count(3), 20);
/// ```
pub const fn coefficient_count(p: usize) -> usize {
    (p + 1) * (p + 2) * (p + 3) / 6
}

/// `√((2k+1)/2)`, the normalization of `φ_k`.
pub const NORM: [f64; MAX_DEGREE + 1] = [
    std::f64::consts::FRAC_1_SQRT_2,
    1.224744871391589,
    1.5811388300841898,
    1.8708286933869707,
    2.1213203435596424,
    2.345207879911715,
    2.5495097567963922,
    2.7386127875258306,
    2.9154759474226504,
    3.082207001484488,
    3.24037034920393,
    3.391164991562634,
    3.5355339059327378,
    3.6742346141747673,
    3.8078865529319543,
    3.9370039370059056,
    4.06201920231798,
    4.183300132670378,
    4.301162633521313,
    4.415880433163924,
    4.527692569068709,
    4.636809247747852,
    4.743416490252569,
    4.847679857416329,
    4.949747468305833,
    5.049752469181039,
    5.1478150704935,
    5.244044240850758,
    5.338539126015656,
    5.431390245600108,
    5.522680508593631,
    5.612486080160912,
    5.70087712549569,
];

/// `(2k−1)/k` and `(k−1)/k` of the recurrence, index `k` (entries 0 and 1 unused).
const REC: [(f64, f64); MAX_DEGREE + 1] = {
    let mut t = [(0.0, 0.0); MAX_DEGREE + 1];
    let mut k = 2;
    while k <= MAX_DEGREE {
        t[k] = ((2 * k - 1) as f64 / k as f64, (k - 1) as f64 / k as f64);
        k += 1;
    }
    t
};

/// Writes `φ_0(t) ..= φ_p(t)` into `out[..=p]` (`p ≤ MAX_DEGREE`, `out.len() > p`).
///
/// ```
/// use seam_runtime::legendre::eval;
/// let mut v = [0.0; 3];
/// eval(2, 0.5, &mut v);
/// // φ_2(t) = √(5/2) (3t² − 1)/2
/// assert!((v[2] - (2.5f64).sqrt() * (3.0 * 0.25 - 1.0) / 2.0).abs() < 1e-15);
/// ```
#[inline]
pub fn eval(p: usize, t: f64, out: &mut [f64]) {
    let p = p.min(MAX_DEGREE).min(out.len().saturating_sub(1));
    let (mut l0, mut l1) = (1.0, t);
    out[0] = NORM[0];
    if p >= 1 {
        out[1] = NORM[1] * t;
    }
    for k in 2..=p {
        let (a, b) = REC[k];
        let l2 = a * t * l1 - b * l0;
        out[k] = NORM[k] * l2;
        l0 = l1;
        l1 = l2;
    }
}

/// Writes `φ_k(t)` into `value[k]` and `φ'_k(t)` into `deriv[k]` for `k = 0..=p`.
///
/// ```
/// use seam_runtime::legendre::eval_with_derivative;
/// let (mut v, mut d) = ([0.0; 4], [0.0; 4]);
/// eval_with_derivative(3, 1.0, &mut v, &mut d);
/// // L_k(1) = 1 and L'_k(1) = k(k+1)/2.
/// assert!((v[3] - (3.5f64).sqrt()).abs() < 1e-14);
/// assert!((d[3] - 6.0 * (3.5f64).sqrt()).abs() < 1e-13);
/// ```
#[inline]
pub fn eval_with_derivative(p: usize, t: f64, value: &mut [f64], deriv: &mut [f64]) {
    let p = p
        .min(MAX_DEGREE)
        .min(value.len().saturating_sub(1))
        .min(deriv.len().saturating_sub(1));
    // Unnormalized L_k and L'_k, two back.
    let (mut l0, mut l1) = (1.0, t);
    let (mut d0, mut d1) = (0.0, 1.0);
    value[0] = NORM[0];
    deriv[0] = 0.0;
    if p >= 1 {
        value[1] = NORM[1] * t;
        deriv[1] = NORM[1];
    }
    for k in 2..=p {
        let (a, b) = REC[k];
        let l2 = a * t * l1 - b * l0;
        let d2 = d0 + (2 * k - 1) as f64 * l1;
        value[k] = NORM[k] * l2;
        deriv[k] = NORM[k] * d2;
        l0 = l1;
        l1 = l2;
        d0 = d1;
        d1 = d2;
    }
}

/// Evaluates `Σ c_abc φ_a(x) φ_b(y) φ_c(z)` over `a + b + c ≤ p`, coefficients in the order
/// `for a in 0..=p, for b in 0..=p−a, for c in 0..=p−a−b`, from the per-axis basis values.
/// `coeffs.len()` must be `nc(p)`; missing coefficients count as zero.
#[inline]
pub fn sum<C: Copy + Into<f64>>(p: usize, coeffs: &[C], vx: &[f64], vy: &[f64], vz: &[f64]) -> f64 {
    let mut i = 0;
    let mut total = 0.0;
    for a in 0..=p {
        let mut sy = 0.0;
        for b in 0..=p - a {
            let n = p - a - b + 1;
            let cs = coeffs.get(i..i + n).unwrap_or(&[]);
            let mut sz = 0.0;
            for (&c, v) in cs.iter().zip(vz) {
                sz += c.into() * v;
            }
            sy += vy[b] * sz;
            i += n;
        }
        total += vx[a] * sy;
    }
    total
}

/// Like [`sum`], also returning the gradient with respect to the reference coordinates.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn sum_with_gradient<C: Copy + Into<f64>>(
    p: usize,
    coeffs: &[C],
    vx: &[f64],
    vy: &[f64],
    vz: &[f64],
    dx: &[f64],
    dy: &[f64],
    dz: &[f64],
) -> (f64, [f64; 3]) {
    let mut i = 0;
    let (mut f, mut gx, mut gy, mut gz) = (0.0, 0.0, 0.0, 0.0);
    for a in 0..=p {
        let (mut sy, mut sy_dy, mut sy_dz) = (0.0, 0.0, 0.0);
        for b in 0..=p - a {
            let n = p - a - b + 1;
            let cs = coeffs.get(i..i + n).unwrap_or(&[]);
            let (mut sz, mut sz_dz) = (0.0, 0.0);
            for ((&c, v), d) in cs.iter().zip(vz).zip(dz) {
                let c: f64 = c.into();
                sz += c * v;
                sz_dz += c * d;
            }
            sy += vy[b] * sz;
            sy_dy += dy[b] * sz;
            sy_dz += vy[b] * sz_dz;
            i += n;
        }
        f += vx[a] * sy;
        gx += dx[a] * sy;
        gy += vx[a] * sy_dy;
        gz += vx[a] * sy_dz;
    }
    (f, [gx, gy, gz])
}

/// `φ_0(t) ..= φ_{N−1}(t)` into a fixed-size array, so that callers specialized on the degree
/// get fully unrolled code.
#[inline(always)]
pub fn basis<const N: usize>(t: f64) -> [f64; N] {
    let mut out = [0.0; N];
    let (mut l0, mut l1) = (1.0, t);
    if N > 0 {
        out[0] = NORM[0];
    }
    if N > 1 {
        out[1] = NORM[1] * t;
    }
    let mut k = 2;
    while k < N && k <= MAX_DEGREE {
        let (a, b) = REC[k];
        let l2 = a * t * l1 - b * l0;
        out[k] = NORM[k] * l2;
        l0 = l1;
        l1 = l2;
        k += 1;
    }
    out
}

/// Values and derivatives of `φ_0 ..= φ_{N−1}` at `t`, fixed size.
#[inline(always)]
pub fn basis_with_derivative<const N: usize>(t: f64) -> ([f64; N], [f64; N]) {
    let mut v = [0.0; N];
    let mut d = [0.0; N];
    let (mut l0, mut l1) = (1.0, t);
    let (mut d0, mut d1) = (0.0, 1.0);
    if N > 0 {
        v[0] = NORM[0];
    }
    if N > 1 {
        v[1] = NORM[1] * t;
        d[1] = NORM[1];
    }
    let mut k = 2;
    while k < N && k <= MAX_DEGREE {
        let (a, b) = REC[k];
        let l2 = a * t * l1 - b * l0;
        let d2 = d0 + (2 * k - 1) as f64 * l1;
        v[k] = NORM[k] * l2;
        d[k] = NORM[k] * d2;
        l0 = l1;
        l1 = l2;
        d0 = d1;
        d1 = d2;
        k += 1;
    }
    (v, d)
}

/// [`sum`] for degree `N − 1` known at compile time; `coeffs.len()` must be at least
/// `nc(N − 1)` (shorter slices evaluate to 0).
#[inline(always)]
pub fn sum_fixed<const N: usize, C: Copy + Into<f64>>(coeffs: &[C], t: [f64; 3]) -> f64 {
    let n = coefficient_count(N.saturating_sub(1));
    let Some(cs) = coeffs.get(..n) else {
        return 0.0;
    };
    let vx = basis::<N>(t[0]);
    let vy = basis::<N>(t[1]);
    let vz = basis::<N>(t[2]);
    let mut i = 0;
    let mut total = 0.0;
    for a in 0..N {
        let mut sy = 0.0;
        for b in 0..N - a {
            let mut sz = 0.0;
            for vzc in vz.iter().take(N - a - b) {
                sz += cs[i].into() * vzc;
                i += 1;
            }
            sy += vy[b] * sz;
        }
        total += vx[a] * sy;
    }
    total
}

/// [`sum_with_gradient`] for degree `N − 1` known at compile time; the gradient is with
/// respect to the reference coordinates.
#[inline(always)]
pub fn sum_with_gradient_fixed<const N: usize, C: Copy + Into<f64>>(
    coeffs: &[C],
    t: [f64; 3],
) -> (f64, [f64; 3]) {
    let n = coefficient_count(N.saturating_sub(1));
    let Some(cs) = coeffs.get(..n) else {
        return (0.0, [0.0; 3]);
    };
    let (vx, dx) = basis_with_derivative::<N>(t[0]);
    let (vy, dy) = basis_with_derivative::<N>(t[1]);
    let (vz, dz) = basis_with_derivative::<N>(t[2]);
    let mut i = 0;
    let (mut f, mut gx, mut gy, mut gz) = (0.0, 0.0, 0.0, 0.0);
    for a in 0..N {
        let (mut sy, mut sy_dy, mut sy_dz) = (0.0, 0.0, 0.0);
        for b in 0..N - a {
            let (mut sz, mut sz_dz) = (0.0, 0.0);
            for c in 0..N - a - b {
                let k: f64 = cs[i].into();
                sz += k * vz[c];
                sz_dz += k * dz[c];
                i += 1;
            }
            sy += vy[b] * sz;
            sy_dy += dy[b] * sz;
            sy_dz += vy[b] * sz_dz;
        }
        f += vx[a] * sy;
        gx += dx[a] * sy;
        gy += vx[a] * sy_dy;
        gz += vx[a] * sy_dz;
    }
    (f, [gx, gy, gz])
}

/// Evaluates a leaf of degree `p` at reference point `t`, dispatching to code specialized
/// for the degree (0 to 15) or to the general loop beyond.
#[inline]
pub fn eval_leaf<C: Copy + Into<f64>>(p: usize, coeffs: &[C], t: [f64; 3]) -> f64 {
    match p {
        0 => sum_fixed::<1, C>(coeffs, t),
        1 => sum_fixed::<2, C>(coeffs, t),
        2 => sum_fixed::<3, C>(coeffs, t),
        3 => sum_fixed::<4, C>(coeffs, t),
        4 => sum_fixed::<5, C>(coeffs, t),
        5 => sum_fixed::<6, C>(coeffs, t),
        6 => sum_fixed::<7, C>(coeffs, t),
        7 => sum_fixed::<8, C>(coeffs, t),
        8 => sum_fixed::<9, C>(coeffs, t),
        9 => sum_fixed::<10, C>(coeffs, t),
        10 => sum_fixed::<11, C>(coeffs, t),
        11 => sum_fixed::<12, C>(coeffs, t),
        12 => sum_fixed::<13, C>(coeffs, t),
        13 => sum_fixed::<14, C>(coeffs, t),
        14 => sum_fixed::<15, C>(coeffs, t),
        15 => sum_fixed::<16, C>(coeffs, t),
        _ => {
            let p = p.min(MAX_DEGREE);
            let mut v = [[0.0; MAX_DEGREE + 1]; 3];
            for a in 0..3 {
                eval(p, t[a], &mut v[a]);
            }
            sum(p, coeffs, &v[0], &v[1], &v[2])
        }
    }
}

/// Like [`eval_leaf`], with the gradient with respect to the reference coordinates.
#[inline]
pub fn eval_leaf_with_gradient<C: Copy + Into<f64>>(
    p: usize,
    coeffs: &[C],
    t: [f64; 3],
) -> (f64, [f64; 3]) {
    match p {
        0 => sum_with_gradient_fixed::<1, C>(coeffs, t),
        1 => sum_with_gradient_fixed::<2, C>(coeffs, t),
        2 => sum_with_gradient_fixed::<3, C>(coeffs, t),
        3 => sum_with_gradient_fixed::<4, C>(coeffs, t),
        4 => sum_with_gradient_fixed::<5, C>(coeffs, t),
        5 => sum_with_gradient_fixed::<6, C>(coeffs, t),
        6 => sum_with_gradient_fixed::<7, C>(coeffs, t),
        7 => sum_with_gradient_fixed::<8, C>(coeffs, t),
        8 => sum_with_gradient_fixed::<9, C>(coeffs, t),
        9 => sum_with_gradient_fixed::<10, C>(coeffs, t),
        10 => sum_with_gradient_fixed::<11, C>(coeffs, t),
        11 => sum_with_gradient_fixed::<12, C>(coeffs, t),
        12 => sum_with_gradient_fixed::<13, C>(coeffs, t),
        13 => sum_with_gradient_fixed::<14, C>(coeffs, t),
        14 => sum_with_gradient_fixed::<15, C>(coeffs, t),
        15 => sum_with_gradient_fixed::<16, C>(coeffs, t),
        _ => {
            let p = p.min(MAX_DEGREE);
            let mut v = [[0.0; MAX_DEGREE + 1]; 3];
            let mut d = [[0.0; MAX_DEGREE + 1]; 3];
            for a in 0..3 {
                eval_with_derivative(p, t[a], &mut v[a], &mut d[a]);
            }
            sum_with_gradient(p, coeffs, &v[0], &v[1], &v[2], &d[0], &d[1], &d[2])
        }
    }
}

/// The integers of a quantized leaf (`seam_formats::hp_sdf::QuantizedLeaf`) as f64, in the
/// leaf's shell-major order; `NC` must be the leaf's coefficient count (missing integers are 0).
#[inline(always)]
fn decode_quantized<const NC: usize>(leaf: &QuantizedLeaf<'_>) -> [f64; NC] {
    let mut c = [0.0; NC];
    let n32 = leaf.q32.len() / 4;
    let n16 = leaf.q16.len() / 2;
    for (d, q) in c.iter_mut().zip(leaf.q32.chunks_exact(4)) {
        *d = f64::from(i32::from_le_bytes([q[0], q[1], q[2], q[3]]));
    }
    let rest = c.get_mut(n32..).unwrap_or(&mut []);
    for (d, q) in rest.iter_mut().zip(leaf.q16.chunks_exact(2)) {
        *d = f64::from(i16::from_le_bytes([q[0], q[1]]));
    }
    let rest = c.get_mut(n32 + n16..).unwrap_or(&mut []);
    for (d, &q) in rest.iter_mut().zip(leaf.q8) {
        *d = f64::from(q as i8);
    }
    c
}

/// Where each coefficient of a degree-`p` leaf's shell-major order (`seam_formats::hp_sdf::
/// shell_major`) goes in the order of f64 leaves; `NC = nc(p)`.
const fn shell_major_to_lex<const NC: usize>(p: usize) -> [usize; NC] {
    let mut out = [0; NC];
    let mut k = 0;
    let mut s = 0;
    while s <= p {
        let mut a = 0;
        while a <= s {
            let mut b = 0;
            while b <= s - a {
                out[k] = coefficient_index(p as u32, a as u32, b as u32, (s - a - b) as u32);
                k += 1;
                b += 1;
            }
            a += 1;
        }
        s += 1;
    }
    out
}

/// For each coefficient of a degree-`p` leaf in the order of f64 leaves, its position in the
/// shell-major order of quantized leaves; `NC = nc(p)`.
const fn lex_to_shell_major<const NC: usize>(p: usize) -> [usize; NC] {
    let fwd = shell_major_to_lex::<NC>(p);
    let mut inv = [0; NC];
    let mut k = 0;
    while k < NC {
        inv[fwd[k]] = k;
        k += 1;
    }
    inv
}

/// [`sum_fixed`] over the decoded integers of a quantized leaf (degree `N − 1`, shell-major
/// order), read through the constant permutation into the f64 leaves' order: after inlining
/// every read has a constant offset, so the permutation costs nothing.
#[inline(always)]
fn sum_fixed_permuted<const N: usize, const NC: usize>(sm: &[f64; NC], t: [f64; 3]) -> f64 {
    let inv = const {
        assert!(NC == coefficient_count(N - 1));
        lex_to_shell_major::<NC>(N - 1)
    };
    let vx = basis::<N>(t[0]);
    let vy = basis::<N>(t[1]);
    let vz = basis::<N>(t[2]);
    let mut i = 0;
    let mut total = 0.0;
    for a in 0..N {
        let mut sy = 0.0;
        for b in 0..N - a {
            let mut sz = 0.0;
            for vzc in vz.iter().take(N - a - b) {
                sz += sm[inv[i]] * vzc;
                i += 1;
            }
            sy += vy[b] * sz;
        }
        total += vx[a] * sy;
    }
    total
}

#[inline(always)]
fn quantized_fixed<const N: usize, const NC: usize>(leaf: &QuantizedLeaf<'_>, t: [f64; 3]) -> f64 {
    sum_fixed_permuted::<N, NC>(&decode_quantized::<NC>(leaf), t) * f64::from(leaf.step)
}

/// [`sum_with_gradient_fixed`] through the same permutation as [`sum_fixed_permuted`].
#[inline(always)]
fn sum_with_gradient_fixed_permuted<const N: usize, const NC: usize>(
    sm: &[f64; NC],
    t: [f64; 3],
) -> (f64, [f64; 3]) {
    let inv = const {
        assert!(NC == coefficient_count(N - 1));
        lex_to_shell_major::<NC>(N - 1)
    };
    let (vx, dx) = basis_with_derivative::<N>(t[0]);
    let (vy, dy) = basis_with_derivative::<N>(t[1]);
    let (vz, dz) = basis_with_derivative::<N>(t[2]);
    let mut i = 0;
    let (mut f, mut gx, mut gy, mut gz) = (0.0, 0.0, 0.0, 0.0);
    for a in 0..N {
        let (mut sy, mut sy_dy, mut sy_dz) = (0.0, 0.0, 0.0);
        for b in 0..N - a {
            let (mut sz, mut sz_dz) = (0.0, 0.0);
            for c in 0..N - a - b {
                let k = sm[inv[i]];
                sz += k * vz[c];
                sz_dz += k * dz[c];
                i += 1;
            }
            sy += vy[b] * sz;
            sy_dy += dy[b] * sz;
            sy_dz += vy[b] * sz_dz;
        }
        f += vx[a] * sy;
        gx += dx[a] * sy;
        gy += vx[a] * sy_dy;
        gz += vx[a] * sy_dz;
    }
    (f, [gx, gy, gz])
}

#[inline(always)]
fn quantized_with_gradient_fixed<const N: usize, const NC: usize>(
    leaf: &QuantizedLeaf<'_>,
    t: [f64; 3],
) -> (f64, [f64; 3]) {
    let (f, g) = sum_with_gradient_fixed_permuted::<N, NC>(&decode_quantized::<NC>(leaf), t);
    let step = f64::from(leaf.step);
    (f * step, g.map(|v| v * step))
}

/// Degrees above 15: the integers one by one in shell-major order, each with its three basis
/// values (`v` and `d` hold values and derivatives per axis; without `d`, no gradient).
fn quantized_general(
    leaf: &QuantizedLeaf<'_>,
    v: &[[f64; MAX_DEGREE + 1]; 3],
    d: Option<&[[f64; MAX_DEGREE + 1]; 3]>,
) -> (f64, [f64; 3]) {
    let p = leaf.degree.min(MAX_DEGREE as u32);
    let abc = shell_major(p).map(|(a, b, c)| (a as usize, b as usize, c as usize));
    let (mut f, mut g) = (0.0, [0.0; 3]);
    for (q, (a, b, c)) in leaf.integers().zip(abc) {
        let q = f64::from(q);
        f += q * v[0][a] * v[1][b] * v[2][c];
        if let Some(d) = d {
            g[0] += q * d[0][a] * v[1][b] * v[2][c];
            g[1] += q * v[0][a] * d[1][b] * v[2][c];
            g[2] += q * v[0][a] * v[1][b] * d[2][c];
        }
    }
    let step = f64::from(leaf.step);
    (f * step, g.map(|x| x * step))
}

/// [`eval_leaf`] for a quantized leaf (its degree is `leaf.degree`, at most [`MAX_DEGREE`]
/// evaluated; code specialized for degrees 0 to 15).
///
/// ```
/// use seam_formats::hp_sdf::{QuantizedLeaf, coefficient_index, shell_major};
/// use seam_runtime::legendre::{eval_leaf, eval_leaf_quantized};
/// let mut bytes = 0.125f32.to_le_bytes().to_vec();
/// bytes.extend([1, 2]); // shell 0 in 32 bits, shell 1 in 16, shell 2 in 8
/// bytes.extend(9i32.to_le_bytes());
/// bytes.extend([-3i16, 5, 7].iter().flat_map(|q| q.to_le_bytes()));
/// bytes.extend([1u8, 2, 3, 4, 5, 0xfa]);
/// let leaf = QuantizedLeaf::parse(&bytes, 0, 2).unwrap();
/// let t = [0.3, -0.2, 0.7];
/// let f = eval_leaf_quantized(&leaf, t);
/// assert!((f - eval_leaf(2, &leaf.coefficients(), t)).abs() < 1e-14);
/// ```
#[inline]
pub fn eval_leaf_quantized(leaf: &QuantizedLeaf<'_>, t: [f64; 3]) -> f64 {
    match leaf.degree {
        0 => quantized_fixed::<1, 1>(leaf, t),
        1 => quantized_fixed::<2, 4>(leaf, t),
        2 => quantized_fixed::<3, 10>(leaf, t),
        3 => quantized_fixed::<4, 20>(leaf, t),
        4 => quantized_fixed::<5, 35>(leaf, t),
        5 => quantized_fixed::<6, 56>(leaf, t),
        6 => quantized_fixed::<7, 84>(leaf, t),
        7 => quantized_fixed::<8, 120>(leaf, t),
        8 => quantized_fixed::<9, 165>(leaf, t),
        9 => quantized_fixed::<10, 220>(leaf, t),
        10 => quantized_fixed::<11, 286>(leaf, t),
        11 => quantized_fixed::<12, 364>(leaf, t),
        12 => quantized_fixed::<13, 455>(leaf, t),
        13 => quantized_fixed::<14, 560>(leaf, t),
        14 => quantized_fixed::<15, 680>(leaf, t),
        15 => quantized_fixed::<16, 816>(leaf, t),
        p => {
            let p = (p as usize).min(MAX_DEGREE);
            let mut v = [[0.0; MAX_DEGREE + 1]; 3];
            for a in 0..3 {
                eval(p, t[a], &mut v[a]);
            }
            quantized_general(leaf, &v, None).0
        }
    }
}

/// [`eval_leaf_with_gradient`] for a quantized leaf.
#[inline]
pub fn eval_leaf_quantized_with_gradient(leaf: &QuantizedLeaf<'_>, t: [f64; 3]) -> (f64, [f64; 3]) {
    match leaf.degree {
        0 => quantized_with_gradient_fixed::<1, 1>(leaf, t),
        1 => quantized_with_gradient_fixed::<2, 4>(leaf, t),
        2 => quantized_with_gradient_fixed::<3, 10>(leaf, t),
        3 => quantized_with_gradient_fixed::<4, 20>(leaf, t),
        4 => quantized_with_gradient_fixed::<5, 35>(leaf, t),
        5 => quantized_with_gradient_fixed::<6, 56>(leaf, t),
        6 => quantized_with_gradient_fixed::<7, 84>(leaf, t),
        7 => quantized_with_gradient_fixed::<8, 120>(leaf, t),
        8 => quantized_with_gradient_fixed::<9, 165>(leaf, t),
        9 => quantized_with_gradient_fixed::<10, 220>(leaf, t),
        10 => quantized_with_gradient_fixed::<11, 286>(leaf, t),
        11 => quantized_with_gradient_fixed::<12, 364>(leaf, t),
        12 => quantized_with_gradient_fixed::<13, 455>(leaf, t),
        13 => quantized_with_gradient_fixed::<14, 560>(leaf, t),
        14 => quantized_with_gradient_fixed::<15, 680>(leaf, t),
        15 => quantized_with_gradient_fixed::<16, 816>(leaf, t),
        p => {
            let p = (p as usize).min(MAX_DEGREE);
            let mut v = [[0.0; MAX_DEGREE + 1]; 3];
            let mut d = [[0.0; MAX_DEGREE + 1]; 3];
            for a in 0..3 {
                eval_with_derivative(p, t[a], &mut v[a], &mut d[a]);
            }
            quantized_general(leaf, &v, Some(&d))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quantized leaves of degrees 0–18 and 32 (the fixed-size paths and the general one beyond 15)
    /// and every split into 32-, 16- and 8-bit shells evaluate like their decoded coefficients.
    #[test]
    fn quantized_leaves_evaluate_like_their_coefficients() {
        let mut state = 0x1234_5678_9abc_def1u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for degree in (0..=18u32).chain([32]) {
            for (wide, medium) in [
                (0, 0),
                (1, 1),
                (1, degree + 1),
                (degree / 2, degree / 2 + 1),
                (degree + 1, degree + 1),
            ] {
                let (wide, medium) = (
                    wide.min(degree + 1),
                    medium.min(degree + 1).max(wide.min(degree + 1)),
                );
                let mut bytes = 0.001f32.to_le_bytes().to_vec();
                bytes.extend([wide as u8, medium as u8]);
                let n32 = seam_formats::hp_sdf::coefficients_below(wide) as usize;
                let n16 = seam_formats::hp_sdf::coefficients_below(medium) as usize - n32;
                let n = coefficient_count(degree as usize);
                for _ in 0..n32 {
                    bytes.extend((next() as i32 >> 8).to_le_bytes());
                }
                for _ in 0..n16 {
                    bytes.extend((next() as i16).to_le_bytes());
                }
                for _ in 0..n - n32 - n16 {
                    bytes.push(next() as u8);
                }
                let leaf = QuantizedLeaf::parse(&bytes, 0, degree).unwrap();
                let c = leaf.coefficients();
                for _ in 0..5 {
                    let t =
                        [0, 1, 2].map(|_| (next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0);
                    let f = eval_leaf(degree as usize, &c, t);
                    let (fg, g) = eval_leaf_with_gradient(degree as usize, &c, t);
                    let scale = 1.0 + f.abs();
                    assert!(
                        (eval_leaf_quantized(&leaf, t) - f).abs() < 1e-10 * scale,
                        "degree {degree}"
                    );
                    let (fq, gq) = eval_leaf_quantized_with_gradient(&leaf, t);
                    assert!((fq - fg).abs() < 1e-10 * scale, "degree {degree}");
                    for a in 0..3 {
                        assert!(
                            (gq[a] - g[a]).abs() < 1e-9 * (1.0 + g[a].abs()),
                            "degree {degree}"
                        );
                    }
                }
            }
        }
    }

    /// Gauss–Legendre-free check of orthonormality: composite Simpson with many panels.
    #[test]
    fn basis_is_orthonormal_on_the_reference_interval() {
        let p = 12;
        let n = 20_000;
        let mut gram = vec![vec![0.0; p + 1]; p + 1];
        let mut v = [0.0; MAX_DEGREE + 1];
        for i in 0..=n {
            let t = -1.0 + 2.0 * i as f64 / n as f64;
            let w = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            eval(p, t, &mut v);
            for j in 0..=p {
                for k in 0..=p {
                    gram[j][k] += w * v[j] * v[k] * (2.0 / n as f64) / 3.0;
                }
            }
        }
        for j in 0..=p {
            for k in 0..=p {
                let expected = if j == k { 1.0 } else { 0.0 };
                assert!(
                    (gram[j][k] - expected).abs() < 1e-9,
                    "({j},{k}) = {}",
                    gram[j][k]
                );
            }
        }
    }

    #[test]
    fn matches_the_explicit_formula_of_eq_5_4() {
        // L_p(x) = 2^-p Σ_l C(p,l)² (x−1)^(p−l) (x+1)^l
        let binom =
            |n: u64, k: u64| (1..=k).fold(1.0, |acc, i| acc * (n - k + i) as f64 / i as f64);
        let mut v = [0.0; MAX_DEGREE + 1];
        for &t in &[-1.0, -0.73, -0.2, 0.0, 0.31, 0.9, 1.0] {
            eval(16, t, &mut v);
            for p in 0..=16u64 {
                let lp: f64 = (0..=p)
                    .map(|l| {
                        binom(p, l).powi(2)
                            * (t - 1.0f64).powi((p - l) as i32)
                            * (t + 1.0f64).powi(l as i32)
                    })
                    .sum::<f64>()
                    / 2f64.powi(p as i32);
                assert!(
                    (v[p as usize] - NORM[p as usize] * lp).abs() < 1e-9,
                    "p={p} t={t}"
                );
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let (mut v, mut d) = ([0.0; MAX_DEGREE + 1], [0.0; MAX_DEGREE + 1]);
        let (mut lo, mut hi) = ([0.0; MAX_DEGREE + 1], [0.0; MAX_DEGREE + 1]);
        let h = 1e-6;
        for &t in &[-0.99, -0.5, 0.1, 0.77] {
            eval_with_derivative(20, t, &mut v, &mut d);
            eval(20, t - h, &mut lo);
            eval(20, t + h, &mut hi);
            for k in 0..=20 {
                let fd = (hi[k] - lo[k]) / (2.0 * h);
                assert!(
                    (fd - d[k]).abs() < 1e-5 * (1.0 + d[k].abs()),
                    "k={k} t={t}: {fd} vs {}",
                    d[k]
                );
                let mut only = [0.0; MAX_DEGREE + 1];
                eval(20, t, &mut only);
                assert_eq!(only[k], v[k]);
            }
        }
    }

    #[test]
    fn sums_agree_with_a_direct_triple_loop() {
        let p = 5;
        let coeffs: Vec<f64> = (0..coefficient_count(p))
            .map(|i| (i as f64 * 0.37).sin())
            .collect();
        let t = [0.3, -0.8, 0.55];
        let mut v = [[0.0; MAX_DEGREE + 1]; 3];
        let mut d = [[0.0; MAX_DEGREE + 1]; 3];
        for a in 0..3 {
            eval_with_derivative(p, t[a], &mut v[a], &mut d[a]);
        }
        let mut direct = 0.0;
        let mut grad = [0.0; 3];
        let mut i = 0;
        for a in 0..=p {
            for b in 0..=p - a {
                for c in 0..=p - a - b {
                    direct += coeffs[i] * v[0][a] * v[1][b] * v[2][c];
                    grad[0] += coeffs[i] * d[0][a] * v[1][b] * v[2][c];
                    grad[1] += coeffs[i] * v[0][a] * d[1][b] * v[2][c];
                    grad[2] += coeffs[i] * v[0][a] * v[1][b] * d[2][c];
                    i += 1;
                }
            }
        }
        assert_eq!(i, coeffs.len());
        let s = sum(p, &coeffs, &v[0], &v[1], &v[2]);
        let (s2, g) = sum_with_gradient(p, &coeffs, &v[0], &v[1], &v[2], &d[0], &d[1], &d[2]);
        assert!((s - direct).abs() < 1e-12 && (s2 - direct).abs() < 1e-12);
        for a in 0..3 {
            assert!((g[a] - grad[a]).abs() < 1e-12);
        }
    }

    #[test]
    fn specialized_evaluation_matches_the_general_loop_for_every_degree() {
        let t = [0.37, -0.61, 0.93];
        for p in 0..=24 {
            let coeffs: Vec<f64> = (0..coefficient_count(p))
                .map(|i| ((i * 7 + 3) as f64).sin())
                .collect();
            let mut v = [[0.0; MAX_DEGREE + 1]; 3];
            let mut d = [[0.0; MAX_DEGREE + 1]; 3];
            for a in 0..3 {
                eval_with_derivative(p, t[a], &mut v[a], &mut d[a]);
            }
            let general = sum(p, &coeffs, &v[0], &v[1], &v[2]);
            let (gf, gg) = sum_with_gradient(p, &coeffs, &v[0], &v[1], &v[2], &d[0], &d[1], &d[2]);
            let fast = eval_leaf(p, &coeffs, t);
            let (ff, fg) = eval_leaf_with_gradient(p, &coeffs, t);
            let scale = 1.0 + general.abs();
            assert!((fast - general).abs() < 1e-12 * scale, "degree {p}");
            assert!((ff - gf).abs() < 1e-12 * scale, "degree {p}");
            for a in 0..3 {
                assert!(
                    (fg[a] - gg[a]).abs() < 1e-10 * (1.0 + gg[a].abs()),
                    "degree {p} axis {a}"
                );
            }
            // f32 storage evaluates the same polynomial with rounded coefficients.
            let single: Vec<f32> = coeffs.iter().map(|&c| c as f32).collect();
            assert!(
                (eval_leaf(p, &single, t) - general).abs() < 1e-5 * scale * coeffs.len() as f64
            );
        }
    }
}
