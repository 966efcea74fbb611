//! Degree truncation: a p-coarsening pass after the hp construction (Algorithm 5.1).
//!
//! The construction only ever raises degrees: an h-refined cell passes its degree p to its
//! eight children (Eq. 5.9), so cells that were split because the distance has a kink there (the
//! medial axis, creases) end up with many small leaves of a degree that the kink does not need.
//! Because the basis is orthonormal on every cell (Eq. 5.5), lowering a leaf from degree p to
//! p − 1 (dropping its coefficients of total degree exactly p) raises its squared L2 error by
//! exactly the energy of the dropped shell (Parseval):
//!
//! ```text
//! ‖f − P_{p−1} f‖² = ‖f − P_p f‖² + (V_e / 8) Σ_{|k| = p} ĉ_k²
//! ```
//!
//! with `V_e / 8` the Jacobian of the map from the reference cell [−1, 1]³. The pass refines to
//! a tighter aggregate first and then spends the difference: [`plan`] lowers degrees greedily,
//! the shell with the least error per coefficient saved first (a knapsack heuristic), while the
//! aggregate error stays within the budget. On the bunny this keeps the true RMS error and
//! saves about a third of the coefficients (docs/results/hp-sdf.md, "Degree truncation").
//!
//! ```
//! use seam_bake::degree_truncation::{Leaf, plan};
//! // Two degree-1 leaves (4 coefficients each: c000, c001, c010, c100): the first's linear
//! // part is tiny, the second's is not. A budget that covers the first's shell lowers it only.
//! let a = [1.0, 1e-3, 0.0, 0.0];
//! let b = [1.0, 0.5, 0.0, 0.0];
//! let leaves = [
//!     Leaf { coeffs: &a, degree: 1, weight: 1.0 },
//!     Leaf { coeffs: &b, degree: 1, weight: 1.0 },
//! ];
//! let (degrees, spent) = plan(&leaves, 1e-5, 0);
//! assert_eq!(degrees, vec![0, 1]);
//! assert!((spent - 1e-6).abs() < 1e-18);
//! ```

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use seam_runtime::legendre::coefficient_count;

/// One leaf as the pass sees it.
#[derive(Debug, Clone, Copy)]
pub struct Leaf<'a> {
    /// Its coefficients in the reference basis, in the layout of `seam_runtime::legendre`
    /// (index order `a`, `b`, `c` with `a + b + c ≤ degree`).
    pub coeffs: &'a [f64],
    /// Its degree.
    pub degree: u32,
    /// What one unit of reference-cell energy costs in the aggregate error: `V_e / 8`, times
    /// the nearness weight κ_e when the aggregate is the weighted one.
    pub weight: f64,
}

/// Σ ĉ² over the coefficients of total degree exactly `q ≤ p` of a degree-`p` expansion (for
/// `q = p` the estimate of Eq. 5.6 in reference units). Within the run of each `(a, b)`, the
/// coefficient of degree `q` is the one with `c = q − a − b`.
pub fn shell_energy(coeffs: &[f64], p: u32, q: u32) -> f64 {
    let mut start = 0;
    let mut s = 0.0;
    for a in 0..=p {
        for b in 0..=p - a {
            if a + b <= q
                && let Some(v) = coeffs.get(start + (q - a - b) as usize)
            {
                s += v * v;
            }
            start += (p - a - b + 1) as usize;
        }
    }
    s
}

/// The coefficients of a degree-`p` expansion truncated to degree `q ≤ p`, in the layout of
/// degree `q`.
pub fn truncated(coeffs: &[f64], p: u32, q: u32) -> Vec<f64> {
    let mut out = Vec::with_capacity(coefficient_count(q as usize));
    let mut i = 0;
    for a in 0..=p {
        for b in 0..=p - a {
            for c in 0..=p - a - b {
                if a + b + c <= q
                    && let Some(&v) = coeffs.get(i)
                {
                    out.push(v);
                }
                i += 1;
            }
        }
    }
    out
}

/// A candidate: lower `leaf` from `to + 1` to `to`, adding `cost` to the aggregate.
struct Candidate {
    ratio: f64,
    leaf: usize,
    to: u32,
    cost: f64,
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    fn cmp(&self, o: &Self) -> Ordering {
        // The cheapest error per saved coefficient first (a max-heap: reversed); ties by the
        // lower leaf index, so the plan is deterministic.
        o.ratio.total_cmp(&self.ratio).then(o.leaf.cmp(&self.leaf))
    }
}

fn candidate(leaf: &Leaf<'_>, index: usize, from: u32) -> Candidate {
    let cost = leaf.weight * shell_energy(leaf.coeffs, leaf.degree, from);
    let saved = coefficient_count(from as usize) - coefficient_count(from as usize - 1);
    Candidate {
        ratio: cost / saved as f64,
        leaf: index,
        to: from - 1,
        cost,
    }
}

/// The degree of every leaf after truncation within `budget` (aggregate error units), never
/// below `min_degree`, and the budget spent. Greedy: the shell with the least cost per saved
/// coefficient goes first; the pass stops at the first shell that no longer fits.
pub fn plan(leaves: &[Leaf<'_>], budget: f64, min_degree: u32) -> (Vec<u32>, f64) {
    let mut degrees: Vec<u32> = leaves.iter().map(|l| l.degree).collect();
    let mut heap: BinaryHeap<Candidate> = leaves
        .iter()
        .enumerate()
        .filter(|(_, l)| l.degree > min_degree)
        .map(|(i, l)| candidate(l, i, l.degree))
        .collect();
    let mut spent = 0.0;
    while let Some(c) = heap.pop() {
        if !(c.cost.is_finite() && spent + c.cost <= budget) {
            break;
        }
        spent += c.cost;
        degrees[c.leaf] = c.to;
        if c.to > min_degree {
            heap.push(candidate(&leaves[c.leaf], c.leaf, c.to));
        }
    }
    (degrees, spent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use seam_runtime::legendre::eval_leaf;

    /// A degree-3 expansion with every coefficient set (deterministic pseudo-random values).
    fn expansion(p: u32, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..coefficient_count(p as usize))
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    #[test]
    fn truncation_error_is_the_dropped_shells_energy() {
        // Parseval, checked against the integral over the reference cube of the squared
        // difference between the degree-3 expansion and its truncation to degree 1, by a
        // Gauss-Legendre rule exact for the degree-6 integrand.
        let c = expansion(3, 7);
        let t = truncated(&c, 3, 1);
        assert_eq!(t.len(), coefficient_count(1));
        let g = crate::quadrature::GaussLegendre::new(5);
        let mut integral = 0.0;
        for (i, &x) in g.nodes.iter().enumerate() {
            for (j, &y) in g.nodes.iter().enumerate() {
                for (k, &z) in g.nodes.iter().enumerate() {
                    let d = eval_leaf(3, &c, [x, y, z]) - eval_leaf(1, &t, [x, y, z]);
                    integral += g.weights[i] * g.weights[j] * g.weights[k] * d * d;
                }
            }
        }
        let energy = shell_energy(&c, 3, 2) + shell_energy(&c, 3, 3);
        assert!(
            (integral - energy).abs() < 1e-12 * energy,
            "{integral} vs {energy}"
        );
        // Truncating to the same degree keeps everything.
        assert_eq!(truncated(&c, 3, 3), c);
    }

    #[test]
    fn the_plan_spends_no_more_than_the_budget_and_takes_the_cheapest_shells() {
        let e: Vec<Vec<f64>> = (0..20).map(|i| expansion(2 + i % 3, i as u64)).collect();
        let leaves: Vec<Leaf<'_>> = e
            .iter()
            .enumerate()
            .map(|(i, c)| Leaf {
                coeffs: c,
                degree: 2 + (i % 3) as u32,
                weight: 0.1 + i as f64 * 0.01,
            })
            .collect();
        let full: f64 = leaves
            .iter()
            .map(|l| {
                (1..=l.degree)
                    .map(|q| l.weight * shell_energy(l.coeffs, l.degree, q))
                    .sum::<f64>()
            })
            .sum();
        for budget in [0.0, 0.05 * full, 0.3 * full, 2.0 * full] {
            let (degrees, spent) = plan(&leaves, budget, 1);
            assert!(spent <= budget);
            // The spent budget is exactly the energy of the dropped shells.
            let dropped: f64 = leaves
                .iter()
                .zip(&degrees)
                .map(|(l, &d)| {
                    (d + 1..=l.degree)
                        .map(|q| l.weight * shell_energy(l.coeffs, l.degree, q))
                        .sum::<f64>()
                })
                .sum();
            assert!((dropped - spent).abs() <= 1e-12 * full);
            assert!(degrees.iter().all(|&d| d >= 1));
        }
        let (all, _) = plan(&leaves, 2.0 * full, 1);
        assert!(
            all.iter().all(|&d| d == 1),
            "a large budget lowers every leaf to the minimum"
        );
        let (none, spent) = plan(&leaves, 0.0, 0);
        assert_eq!(spent, 0.0);
        assert!(none.iter().zip(&leaves).all(|(&d, l)| d == l.degree));
    }
}
