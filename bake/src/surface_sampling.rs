//! Blue-noise (Poisson-disk) samples of a surface given by a signed distance, for the
//! particle-sampled boundaries of Akinci et al. 2012 and for the contact points of rigid
//! bodies.
//!
//! The thesis samples boundaries with the Poisson-disk method of Corsini et al. 2012 (Sect.
//! 7.6). Here candidates come from a fine grid (a quarter of the spacing): every grid point
//! within one grid cell of the surface is projected onto it along the distance gradient
//! (Newton steps on Φ). Dart throwing then visits the candidates in a fixed pseudo-random
//! order and keeps each one that is at least `spacing` from every kept sample. The result is
//! deterministic (no thread-count dependence) and has the blue-noise property of Poisson-disk
//! sets: no two samples closer than `spacing`, no hole much larger than it.

use std::collections::HashMap;

use rayon::prelude::*;
use seam_formats::Aabb;

/// Samples of the zero level set of `phi` inside `bounds` (which must contain the surface),
/// at least `spacing` apart.
///
/// ```
/// use seam_bake::surface_sampling::poisson_disk;
/// use seam_formats::Aabb;
/// let sphere = |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.5;
/// let pts = poisson_disk(&sphere, Aabb::new([-0.6; 3], [0.6; 3]), 0.1);
/// assert!(pts.iter().all(|p| sphere(*p).abs() < 1e-6));
/// assert!(pts.len() > 200);
/// ```
pub fn poisson_disk(
    phi: &(dyn Fn([f64; 3]) -> f64 + Sync),
    bounds: Aabb,
    spacing: f64,
) -> Vec<[f64; 3]> {
    if !(spacing.is_finite() && spacing > 0.0) {
        return Vec::new();
    }
    let c = 0.25 * spacing;
    let lo = bounds.min.map(|v| v - 2.0 * c);
    let n = [0, 1, 2].map(|a| (((bounds.max[a] + 2.0 * c - lo[a]) / c).ceil() as usize).max(1));
    if n.iter().product::<usize>() > 400_000_000 {
        return Vec::new();
    }
    let eps = 1e-3 * c;
    let gradient = |p: [f64; 3]| {
        let mut g = [0.0; 3];
        for a in 0..3 {
            let (mut u, mut d) = (p, p);
            u[a] += eps;
            d[a] -= eps;
            g[a] = (phi(u) - phi(d)) / (2.0 * eps);
        }
        g
    };
    // 1. Candidates: grid points near the surface, projected onto it.
    let slabs: Vec<Vec<(u64, [f64; 3])>> = (0..n[2])
        .into_par_iter()
        .map(|k| {
            let mut out = Vec::new();
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let mut p = [
                        lo[0] + i as f64 * c,
                        lo[1] + j as f64 * c,
                        lo[2] + k as f64 * c,
                    ];
                    let d = phi(p);
                    if d.is_nan() || d.abs() >= c {
                        continue;
                    }
                    for _ in 0..4 {
                        let d = phi(p);
                        let g = gradient(p);
                        let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                        if g2.is_nan() || g2 <= 1e-12 {
                            break;
                        }
                        for a in 0..3 {
                            p[a] -= d * g[a] / g2;
                        }
                    }
                    if phi(p).abs() < 1e-3 * c {
                        let index = ((k * n[1] + j) * n[0] + i) as u64;
                        out.push((mix(index), p));
                    }
                }
            }
            out
        })
        .collect();
    let mut candidates: Vec<(u64, [f64; 3])> = slabs.into_iter().flatten().collect();
    // 2. Dart throwing in a fixed pseudo-random order.
    candidates.sort_unstable_by_key(|c| c.0);
    let cell = |p: &[f64; 3]| p.map(|v| (v / spacing).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    let mut kept: Vec<[f64; 3]> = Vec::new();
    let s2 = spacing * spacing;
    for (_, p) in candidates {
        let cp = cell(&p);
        let mut free = true;
        'search: for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(list) = grid.get(&[cp[0] + dx, cp[1] + dy, cp[2] + dz]) {
                        for &q in list {
                            let q = kept[q];
                            let d2 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>();
                            if d2 < s2 {
                                free = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
        }
        if free {
            grid.entry(cp).or_default().push(kept.len());
            kept.push(p);
        }
    }
    kept
}

/// SplitMix64: a fixed bijective scramble of the candidate index (the visiting order).
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_the_surface_apart_and_cover_it() {
        let r = 0.5;
        let sphere = |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - r;
        let h = 0.05;
        let pts = poisson_disk(&sphere, Aabb::new([-0.6; 3], [0.6; 3]), h);
        // Apart: no pair closer than the spacing.
        for (i, p) in pts.iter().enumerate() {
            for q in &pts[i + 1..] {
                let d = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt();
                assert!(d >= h * (1.0 - 1e-9));
            }
        }
        // Covering: every surface point has a sample within 2 spacings (maximal sets: < h;
        // dart throwing over finite candidates leaves a few larger holes).
        let mut worst: f64 = 0.0;
        for k in 0..500 {
            let t = k as f64 * 0.618_034 % 1.0;
            let z = 2.0 * ((k as f64 + 0.5) / 500.0) - 1.0;
            let s = (1.0 - z * z).sqrt();
            let angle = std::f64::consts::TAU * t;
            let q = [r * s * angle.cos(), r * s * angle.sin(), r * z];
            let near = pts
                .iter()
                .map(|p| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt())
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(near);
        }
        assert!(worst < 2.0 * h, "largest hole {worst}");
        // Density: between the hexagonal packing bound and half of it.
        let area = 4.0 * std::f64::consts::PI * r * r;
        let dense = area / (h * h * 3f64.sqrt() / 2.0);
        assert!(
            (pts.len() as f64) < dense && (pts.len() as f64) > 0.4 * dense,
            "{} samples, packing bound {dense}",
            pts.len()
        );
        // Deterministic.
        assert_eq!(
            pts,
            poisson_disk(&sphere, Aabb::new([-0.6; 3], [0.6; 3]), h)
        );
    }
}
