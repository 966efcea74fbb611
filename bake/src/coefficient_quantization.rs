//! Quantized coefficients: an hp-SDF in about 40 % of its f32 memory for 0.5 % more RMS error.
//!
//! Not from the thesis: transform coding of the fitted coefficients. On the orthonormal basis
//! an error `δ_k` in coefficient `k` adds `Σ δ_k² / 8` to the mean squared error over its leaf
//! (Parseval, reference cell `[−1, 1]³` of volume 8), whatever the leaf's size. Rounding every
//! coefficient of a leaf of `n` coefficients to a multiple of a step `Δ` adds on average
//! `n Δ² / 96`; the step `Δ = σ √(96 / n)` makes that `σ²` in every leaf, a noise of RMS `σ`
//! over the domain, uncorrelated with the fit's own error, so the two add in quadrature. The
//! bake sets `σ` to [`NOISE_FRACTION`] of the field's estimated RMS error (0.5 % on the RMS).
//!
//! The integers `q = round(c / Δ)` are large only in the low total-degree shells (the mean
//! and the slope of the distance), small in the high ones (their magnitude is near the fit's
//! error): each leaf stores its shells in 32, 16 or 8 bits, the narrowest split into three runs
//! of shells (32 bits, then 16, then 8) that holds every shell's largest integer
//! (`seam_formats::hp_sdf::QuantizedLeaf`).

use seam_formats::hp_sdf::{
    LEAF_BIT, coefficient_count, coefficient_index, coefficients_below, pack_leaf, shell_major,
    unpack_leaf,
};

use crate::hp_fit::HpField;

/// The quantization noise's RMS as a fraction of the field's estimated RMS error: in
/// quadrature it adds `√(1 + 0.1²) − 1 = 0.5 %` to the error.
pub const NOISE_FRACTION: f64 = 0.1;

/// A field's leaves quantized: the nodes with byte offsets and the `coeffs` bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QuantizedField {
    /// The octree nodes, leaf records pointing into `bytes`.
    pub nodes: Vec<u64>,
    /// The quantized leaves, depth-first.
    pub bytes: Vec<u8>,
}

/// The noise level `σ` the bake uses for `field`: [`NOISE_FRACTION`] of the RMS of the
/// field's unweighted error estimate over its domain.
pub fn noise_for(field: &HpField) -> f64 {
    let volume: f64 = field.domain.extent().iter().product();
    NOISE_FRACTION * (field.stats.unweighted_error.max(0.0) / volume).sqrt()
}

/// Quantizes every leaf of `field` with noise RMS `sigma` (field units; 0 or not finite: as
/// fine as 32-bit integers allow). Fails, naming the leaf, when a coefficient is not finite or
/// beyond what a 32-bit integer times an f32 step can hold (about 7e47).
///
/// ```
/// use seam_bake::coefficient_quantization::quantize;
/// use seam_bake::hp_fit::{HpOptions, build};
/// use seam_formats::Aabb;
///
/// let sphere = |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.5;
/// let o = HpOptions { base_grid: [2, 2, 2], tolerance: 1e-6, ..HpOptions::default() };
/// let field = build(&sphere, Aabb::new([-1.0; 3], [1.0; 3]), &o, &mut |_| {}).unwrap();
/// let q = quantize(&field, 1e-5).unwrap();
/// // Fewer than 4 bytes per coefficient (f32), and as many nodes.
/// assert!(q.bytes.len() < 4 * field.coeffs.len());
/// assert_eq!(q.nodes.len(), field.nodes.len());
/// ```
pub fn quantize(field: &HpField, sigma: f64) -> Result<QuantizedField, String> {
    // Leaves in the order of their coefficients, which is depth-first.
    let mut leaves: Vec<(u64, u32, usize)> = field
        .nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| **n & LEAF_BIT != 0)
        .map(|(i, &n)| {
            let (offset, degree) = unpack_leaf(n);
            (offset, degree, i)
        })
        .collect();
    leaves.sort_unstable();
    let mut nodes = field.nodes.clone();
    let mut bytes = Vec::new();
    for (offset, degree, node) in leaves {
        let n = coefficient_count(degree) as usize;
        let start = offset as usize;
        let coeffs = field.coeffs.get(start..start + n).unwrap_or(&[]);
        nodes[node] = pack_leaf(bytes.len() as u64, degree);
        encode_leaf(coeffs, degree, sigma, &mut bytes)
            .map_err(|e| format!("leaf node {node} (degree {degree}): {e}"))?;
    }
    Ok(QuantizedField { nodes, bytes })
}

/// Appends the quantized leaf of `coeffs` (degree `degree`) to `out`.
fn encode_leaf(coeffs: &[f64], degree: u32, sigma: f64, out: &mut Vec<u8>) -> Result<(), String> {
    let n = coeffs.len().max(1);
    let largest = coeffs.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    let wanted = if sigma.is_finite() && sigma > 0.0 {
        sigma * (96.0 / n as f64).sqrt()
    } else {
        0.0
    };
    // No integer beyond i32; a step that rounds to zero in f32 would too.
    let mut step = wanted.max(largest / f64::from(i32::MAX)) as f32;
    if step == 0.0 && largest > 0.0 {
        step = f32::MIN_POSITIVE;
    }
    while step.is_finite() && f64::from(step) * f64::from(i32::MAX) < largest {
        step = step.next_up();
    }
    if !step.is_finite() {
        return Err(format!(
            "a coefficient of magnitude {largest:e} cannot be quantized (at most about 7e47)"
        ));
    }
    let step64 = f64::from(step);
    // The integers in shell-major order, and the largest of each shell.
    let mut q = Vec::with_capacity(n);
    let mut widest = vec![0u32; degree as usize + 1];
    for (a, b, c) in shell_major(degree) {
        let v = coeffs
            .get(coefficient_index(degree, a, b, c))
            .copied()
            .unwrap_or(0.0);
        let v = if step64 > 0.0 {
            (v / step64).round() as i32
        } else {
            0
        };
        let shell = (a + b + c) as usize;
        widest[shell] = widest[shell].max(v.unsigned_abs());
        q.push(v);
    }
    // The narrowest class for each shell; wider classes hold the lower shells.
    let needs = |bits: u32| -> u32 {
        widest
            .iter()
            .rposition(|&w| w > (1u32 << (bits - 1)) - 1)
            .map_or(0, |s| s as u32 + 1)
    };
    let wide = needs(16);
    let medium = needs(8).max(wide);
    out.extend(step.to_le_bytes());
    out.extend([wide as u8, medium as u8]);
    let n32 = coefficients_below(wide) as usize;
    let n16 = coefficients_below(medium) as usize - n32;
    for &v in &q[..n32] {
        out.extend(v.to_le_bytes());
    }
    for &v in &q[n32..n32 + n16] {
        out.extend((v as i16).to_le_bytes());
    }
    for &v in &q[n32 + n16..] {
        out.push(v as i8 as u8);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hp_fit::{HpOptions, build};
    use seam_formats::Aabb;
    use seam_formats::hp_sdf::QuantizedLeaf;

    fn torus_field() -> HpField {
        let torus = |p: [f64; 3]| {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt() - 0.5;
            (r * r + p[2] * p[2]).sqrt() - 0.2
        };
        let o = HpOptions {
            base_grid: [3, 3, 3],
            tolerance: 1e-7,
            ..HpOptions::default()
        };
        build(&torus, Aabb::new([-1.0; 3], [1.0; 3]), &o, &mut |_| {}).unwrap()
    }

    /// Every leaf decodes to within half a step of every coefficient, the widths are the
    /// narrowest that hold each shell, and the noise is the σ asked for.
    #[test]
    fn leaves_decode_within_half_a_step_and_the_noise_is_sigma() {
        let field = torus_field();
        let sigma = 2e-5;
        let q = quantize(&field, sigma).unwrap();
        let (mut se, mut n_leaves, mut narrow) = (0.0, 0usize, 0usize);
        let mut end = 0u64;
        for (i, &node) in field.nodes.iter().enumerate() {
            if node & LEAF_BIT == 0 {
                assert_eq!(q.nodes[i], node);
                continue;
            }
            let (offset, degree) = unpack_leaf(node);
            let (qoffset, qdegree) = unpack_leaf(q.nodes[i]);
            assert_eq!(qdegree, degree);
            let leaf = QuantizedLeaf::parse(&q.bytes, qoffset, degree).unwrap();
            end = end.max(qoffset + leaf.len());
            let n = coefficient_count(degree) as usize;
            let exact = &field.coeffs[offset as usize..offset as usize + n];
            let decoded = leaf.coefficients();
            let step = f64::from(leaf.step);
            assert!((step - sigma * (96.0 / n as f64).sqrt()).abs() <= 1e-6 * step);
            for (d, c) in decoded.iter().zip(exact) {
                assert!((d - c).abs() <= 0.5 * step * (1.0 + 1e-12), "{d} vs {c}");
                se += (d - c) * (d - c) / 8.0;
            }
            // A narrower class would not hold shell `medium − 1`'s largest integer.
            if leaf.medium > leaf.wide {
                let s = leaf.medium - 1;
                let mut k = 0;
                let mut largest = 0i64;
                for a in 0..=degree {
                    for b in 0..=degree - a {
                        for c in 0..=degree - a - b {
                            if a + b + c == s {
                                largest = largest.max((decoded[k] / step).round().abs() as i64);
                            }
                            k += 1;
                        }
                    }
                }
                assert!(largest > 127, "shell {s} would fit in 8 bits: {largest}");
            }
            // Likewise shell `wide − 1` would not fit in 16 bits.
            if leaf.wide > 0 {
                let s = leaf.wide - 1;
                let largest = shell_major(degree)
                    .filter(|&(a, b, c)| a + b + c == s)
                    .map(|(a, b, c)| {
                        (decoded[coefficient_index(degree, a, b, c)] / step)
                            .round()
                            .abs() as i64
                    })
                    .max()
                    .unwrap_or(0);
                assert!(largest > 32767, "shell {s} would fit in 16 bits: {largest}");
            }
            narrow += usize::from(leaf.medium <= degree);
            n_leaves += 1;
        }
        assert_eq!(end, q.bytes.len() as u64, "the leaves tile the bytes");
        // The mean over leaves of the per-leaf noise is σ² (uniform rounding, many leaves).
        let noise = (se / n_leaves as f64).sqrt();
        assert!(
            (noise / sigma - 1.0).abs() < 0.15,
            "noise {noise:.3e} vs σ {sigma:.1e} over {n_leaves} leaves"
        );
        assert!(narrow * 2 > n_leaves, "most leaves keep a shell in 8 bits");
    }

    #[test]
    fn zero_noise_and_zero_leaves_stay_exact_enough() {
        let field = torus_field();
        let q = quantize(&field, 0.0).unwrap();
        for (i, &node) in field.nodes.iter().enumerate() {
            if node & LEAF_BIT != 0 {
                let (offset, degree) = unpack_leaf(node);
                let leaf =
                    QuantizedLeaf::parse(&q.bytes, unpack_leaf(q.nodes[i]).0, degree).unwrap();
                let n = coefficient_count(degree) as usize;
                let exact = &field.coeffs[offset as usize..offset as usize + n];
                let largest = exact.iter().fold(0.0f64, |m, c| m.max(c.abs()));
                for (d, c) in leaf.coefficients().iter().zip(exact) {
                    assert!((d - c).abs() <= largest * 1e-9, "{d} vs {c}");
                }
            }
        }
        let mut bytes = Vec::new();
        encode_leaf(&[0.0; 4], 1, 1e-3, &mut bytes).unwrap();
        let leaf = QuantizedLeaf::parse(&bytes, 0, 1).unwrap();
        assert_eq!(leaf.coefficients(), vec![0.0; 4]);
        assert_eq!(leaf.len(), bytes.len() as u64);
        // Beyond 32-bit integers times an f32 step, or not finite: an error, no output.
        for bad in [1e60, f64::INFINITY] {
            let mut bytes = Vec::new();
            let err = encode_leaf(&[bad, 0.0, 0.0, 0.0], 1, 1e-3, &mut bytes).unwrap_err();
            assert!(err.contains("cannot be quantized"), "{err}");
        }
        // A leaf spanning all three classes: shell 0 needs 32 bits, shell 1 16, shell 2 8.
        let sigma = 1e-3;
        let step = sigma * (96.0f64 / 10.0).sqrt();
        let mut c = vec![0.0; 10];
        c[0] = 1e6 * step; // (0,0,0)
        c[1] = 1e3 * step; // (0,0,1)
        c[2] = 5.0 * step; // (0,0,2)
        let mut bytes = Vec::new();
        encode_leaf(&c, 2, sigma, &mut bytes).unwrap();
        let leaf = QuantizedLeaf::parse(&bytes, 0, 2).unwrap();
        assert_eq!((leaf.wide, leaf.medium), (1, 2));
        assert_eq!(leaf.len(), bytes.len() as u64);
        for (d, e) in leaf.coefficients().iter().zip(&c) {
            assert!((d - e).abs() <= 0.5 * f64::from(leaf.step), "{d} vs {e}");
        }
    }
}
