//! Gauss–Legendre quadrature rules on `[−1, 1]`.
//!
//! An `n`-point rule integrates polynomials of degree ≤ `2n − 1` exactly. Nodes are the roots
//! of `L_n`, found by Newton's method from the classical cosine estimates; weights are
//! `2 / ((1 − x²) L_n'(x)²)`.

/// One rule: nodes and weights, ascending nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussLegendre {
    /// Nodes in `(−1, 1)`.
    pub nodes: Vec<f64>,
    /// Positive weights summing to 2.
    pub weights: Vec<f64>,
}

/// Most points per axis a rule may have.
pub const MAX_POINTS: usize = 512;

impl GaussLegendre {
    /// The `n`-point rule (`1 ≤ n ≤ MAX_POINTS`; other values are clamped into that range).
    ///
    /// ```
    /// let rule = seam_bake::quadrature::GaussLegendre::new(3);
    /// // Exact for x⁴: ∫ x⁴ = 2/5.
    /// let s: f64 = rule.nodes.iter().zip(&rule.weights).map(|(x, w)| w * x.powi(4)).sum();
    /// assert!((s - 0.4).abs() < 1e-15);
    /// ```
    pub fn new(n: usize) -> GaussLegendre {
        let n = n.clamp(1, MAX_POINTS);
        let mut nodes = vec![0.0; n];
        let mut weights = vec![0.0; n];
        let half = n.div_ceil(2);
        for i in 0..half {
            // Root i (descending from +1) of L_n.
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 1.0;
            for _ in 0..100 {
                let (p, d) = legendre_and_derivative(n, x);
                dp = d;
                let dx = p / d;
                x -= dx;
                if dx.abs() <= 1e-16 * x.abs().max(1.0) {
                    break;
                }
            }
            let (_, d) = legendre_and_derivative(n, x);
            if d.is_finite() && d != 0.0 {
                dp = d;
            }
            let w = 2.0 / ((1.0 - x * x) * dp * dp);
            nodes[n - 1 - i] = x;
            nodes[i] = -x;
            weights[n - 1 - i] = w;
            weights[i] = w;
        }
        if n % 2 == 1 {
            nodes[n / 2] = 0.0;
        }
        GaussLegendre { nodes, weights }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// `true` for an empty rule (never: rules have at least one point).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
}

/// `L_n(x)` and `L_n'(x)` by the three-term recurrence.
fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    // L_n' = n (x L_n − L_{n−1}) / (x² − 1)
    let d = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_are_exact_to_degree_2n_minus_1() {
        for n in [1usize, 2, 3, 5, 8, 13, 24, 40, 64] {
            let r = GaussLegendre::new(n);
            assert_eq!(r.len(), n);
            assert!((r.weights.iter().sum::<f64>() - 2.0).abs() < 1e-13, "n={n}");
            assert!(
                r.nodes.windows(2).all(|w| w[0] < w[1]),
                "n={n}: nodes not ascending"
            );
            for deg in 0..2 * n {
                let s: f64 = r
                    .nodes
                    .iter()
                    .zip(&r.weights)
                    .map(|(x, w)| w * x.powi(deg as i32))
                    .sum();
                let exact = if deg % 2 == 1 {
                    0.0
                } else {
                    2.0 / (deg as f64 + 1.0)
                };
                assert!(
                    (s - exact).abs() < 1e-12,
                    "n={n} degree {deg}: {s} vs {exact}"
                );
            }
            // Not exact beyond: for x^(2n) the rule misses by the classical remainder
            // E_n = 2^(2n+1) (n!)^4 / ((2n+1) ((2n)!)^2) (exact minus rule, positive).
            // Checked only where E_n is far above rounding (it decays like 4^-n).
            if n <= 13 {
                let s: f64 = r
                    .nodes
                    .iter()
                    .zip(&r.weights)
                    .map(|(x, w)| w * x.powi(2 * n as i32))
                    .sum();
                let fact = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
                let e_n = 2f64.powi(2 * n as i32 + 1) * fact(n).powi(4)
                    / ((2 * n + 1) as f64 * fact(2 * n).powi(2));
                let miss = 2.0 / (2.0 * n as f64 + 1.0) - s;
                assert!(
                    (miss - e_n).abs() <= 1e-6 * e_n + 1e-15,
                    "n={n}: remainder {miss} vs {e_n}"
                );
            }
        }
    }

    #[test]
    fn large_rules_stay_accurate() {
        let r = GaussLegendre::new(400);
        assert!((r.weights.iter().sum::<f64>() - 2.0).abs() < 1e-12);
        let s: f64 = r
            .nodes
            .iter()
            .zip(&r.weights)
            .map(|(x, w)| w * (3.0 * x).cos())
            .sum();
        assert!((s - 2.0 * 3f64.sin() / 3.0).abs() < 1e-13);
    }
}
