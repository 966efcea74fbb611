//! Fixed-radius neighbourhood search by compact hashing on a uniform grid (Ihmsen et al. 2011,
//! as CompactNSearch does), for the SPH solvers of thesis chapter 6.
//!
//! The grid's cells have the size of the support radius `r`, so the neighbours of a particle
//! lie in its own cell and the 26 around it. A search:
//!
//! 1. computes every particle's cell and its z-order (Morton) key, in parallel;
//! 2. sorts the particle indices by key (stable, so ties keep index order) — the same order
//!    the solver uses to re-sort its particle arrays for cache locality
//!    ([`NeighborSearch::order`]);
//! 3. stores the occupied cells only, compactly: their keys in ascending order and where their
//!    particles start in the sorted index list (memory ∝ particles, not ∝ domain volume);
//! 4. builds compact neighbour lists (CSR: one offset array, one index array) in parallel,
//!    each list in ascending index order, excluding the particle itself.
//!
//! The result does not depend on the thread count. Neighbour lists are reused by every solver
//! iteration of a step; positions that move by less than the search's slack between searches
//! stay valid only if the solver searches with `r + slack` (not done here).

use rayon::prelude::*;

/// A typed particle index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ParticleId(pub u32);

/// Cells per axis of the key space (21 bits per axis in a 63-bit Morton key).
const AXIS_BITS: u32 = 21;
const AXIS_CELLS: i64 = 1 << AXIS_BITS;

/// Spreads the low 21 bits of `v` so that two zero bits follow each bit.
fn spread(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x1f_0000_0000_ffff;
    x = (x | x << 16) & 0x1f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The z-order key of cell coordinates (each in `0..2^21`).
pub fn morton(c: [u32; 3]) -> u64 {
    spread(u64::from(c[0])) | spread(u64::from(c[1])) << 1 | spread(u64::from(c[2])) << 2
}

/// Neighbour lists of a particle set for one radius, in compressed-row form.
#[derive(Debug, Clone, Default)]
pub struct NeighborSearch {
    radius: f64,
    order: Vec<u32>,
    offsets: Vec<u32>,
    neighbors: Vec<u32>,
    cells: usize,
}

impl NeighborSearch {
    /// Finds, for every particle, all others within `radius` (distance `< radius`).
    ///
    /// Positions must be finite; a non-finite position gets no neighbours and is nobody's
    /// neighbour. The grid is anchored at the particles' bounding box, so any coordinates work
    /// as long as the box spans fewer than 2²¹ cells per axis (beyond that, particles far out
    /// share wrapped cells: still correct, only slower).
    ///
    /// ```
    /// use seam_runtime::neighborhood::NeighborSearch;
    /// let x = [[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.5, 0.0, 0.0]];
    /// let s = NeighborSearch::new(&x, 0.1);
    /// assert_eq!(s.neighbors(0), &[1]);
    /// assert_eq!(s.neighbors(2), &[] as &[u32]);
    /// ```
    pub fn new(positions: &[[f64; 3]], radius: f64) -> NeighborSearch {
        let n = positions.len();
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        let mut min = [f64::INFINITY; 3];
        for p in positions.iter().filter(|p| finite(p)) {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
            }
        }
        if !(radius.is_finite() && radius > 0.0) || n == 0 || n > u32::MAX as usize {
            return NeighborSearch {
                radius,
                order: (0..n as u32).collect(),
                offsets: vec![0; n + 1],
                neighbors: Vec::new(),
                cells: 0,
            };
        }
        let inv = 1.0 / radius;
        let cell_of = |p: &[f64; 3]| -> Option<[i64; 3]> {
            finite(p).then(|| [0, 1, 2].map(|a| ((p[a] - min[a]) * inv).floor() as i64))
        };
        let wrap = |c: i64| c.rem_euclid(AXIS_CELLS) as u32;
        // 1. Keys (non-finite particles sort last with key u64::MAX).
        let keys: Vec<u64> = positions
            .par_iter()
            .map(|p| cell_of(p).map_or(u64::MAX, |c| morton(c.map(wrap))))
            .collect();
        // 2. Stable sort of the indices by key.
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.par_sort_by_key(|&i| (keys[i as usize], i));
        // 3. Occupied cells: key and first position in `order`.
        let mut cell_keys = Vec::new();
        let mut cell_start = Vec::new();
        for (pos, &i) in order.iter().enumerate() {
            let k = keys[i as usize];
            if k == u64::MAX {
                break;
            }
            if cell_keys.last() != Some(&k) {
                cell_keys.push(k);
                cell_start.push(pos as u32);
            }
        }
        let finite_count = order
            .iter()
            .position(|&i| keys[i as usize] == u64::MAX)
            .unwrap_or(n);
        cell_start.push(finite_count as u32);
        let r2 = radius * radius;
        // 4. Neighbour lists, per occupied cell in parallel: its (up to) 27 neighbour cells are
        //    looked up once for all of its particles; then placed in particle-index order.
        let cell_coords = |pos: usize| cell_of(&positions[order[pos] as usize]);
        let per_cell: Vec<Vec<(u32, Vec<u32>)>> = (0..cell_keys.len())
            .into_par_iter()
            .map(|ci| {
                let (s, e) = (cell_start[ci] as usize, cell_start[ci + 1] as usize);
                let Some(c) = cell_coords(s) else {
                    return Vec::new();
                };
                let mut ranges = [(0usize, 0usize); 27];
                let mut seen = [u64::MAX; 27];
                let mut m = 0;
                for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let key = morton(
                                [
                                    c[0].wrapping_add(dx),
                                    c[1].wrapping_add(dy),
                                    c[2].wrapping_add(dz),
                                ]
                                .map(wrap),
                            );
                            // Wrapped coordinates may repeat a cell: visit it once.
                            if seen[..m].contains(&key) {
                                continue;
                            }
                            if let Ok(k) = cell_keys.binary_search(&key) {
                                seen[m] = key;
                                ranges[m] = (cell_start[k] as usize, cell_start[k + 1] as usize);
                                m += 1;
                            }
                        }
                    }
                }
                order[s..e]
                    .iter()
                    .map(|&i| {
                        let p = &positions[i as usize];
                        let mut out = Vec::new();
                        for &(a, b) in &ranges[..m] {
                            for &j in &order[a..b] {
                                let q = &positions[j as usize];
                                let d2 = (p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2);
                                if d2 < r2 && j != i {
                                    out.push(j);
                                }
                            }
                        }
                        out.sort_unstable();
                        (i, out)
                    })
                    .collect()
            })
            .collect();
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n];
        for (i, l) in per_cell.into_iter().flatten() {
            lists[i as usize] = l;
        }
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        let mut total = 0u32;
        for l in &lists {
            total += l.len() as u32;
            offsets.push(total);
        }
        let mut neighbors = Vec::with_capacity(total as usize);
        for l in lists {
            neighbors.extend_from_slice(&l);
        }
        NeighborSearch {
            radius,
            order,
            offsets,
            neighbors,
            cells: cell_keys.len(),
        }
    }

    /// The search radius.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// `true` without particles.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The neighbours of particle `i` (ascending indices, `i` itself excluded); empty for an
    /// index out of range.
    pub fn neighbors(&self, i: usize) -> &[u32] {
        match (self.offsets.get(i), self.offsets.get(i + 1)) {
            (Some(&s), Some(&e)) => &self.neighbors[s as usize..e as usize],
            _ => &[],
        }
    }

    /// Total number of neighbour pairs (each pair counted from both sides).
    pub fn pair_count(&self) -> usize {
        self.neighbors.len()
    }

    /// Number of occupied grid cells.
    pub fn occupied_cells(&self) -> usize {
        self.cells
    }

    /// The particle indices in z-order of their cells: permuting the particle arrays by it
    /// puts neighbours close together in memory (the solver re-sorts every so many steps).
    pub fn order(&self) -> &[u32] {
        &self.order
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(x: &[[f64; 3]], r: f64) -> Vec<Vec<u32>> {
        (0..x.len())
            .map(|i| {
                (0..x.len() as u32)
                    .filter(|&j| {
                        j as usize != i && {
                            let q = x[j as usize];
                            let d2: f64 = (0..3).map(|a| (x[i][a] - q[a]).powi(2)).sum();
                            d2 < r * r
                        }
                    })
                    .collect()
            })
            .collect()
    }

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn equals_brute_force_on_random_sets() {
        for (seed, n, r, spread) in [
            (1, 500, 0.1, 1.0),
            (2, 2000, 0.05, 0.5),
            (3, 300, 0.3, 10.0),
        ] {
            let mut rnd = lcg(seed);
            let x: Vec<[f64; 3]> = (0..n)
                .map(|_| [rnd() * spread - 3.0, rnd() * spread, rnd() * spread * 0.5])
                .collect();
            let s = NeighborSearch::new(&x, r);
            let reference = brute_force(&x, r);
            for (i, expected) in reference.iter().enumerate() {
                assert_eq!(
                    s.neighbors(i),
                    expected.as_slice(),
                    "particle {i}, seed {seed}"
                );
            }
            assert!(s.pair_count() > 0);
        }
    }

    #[test]
    fn order_is_a_permutation_in_z_order_and_independent_of_threads() {
        let mut rnd = lcg(9);
        let x: Vec<[f64; 3]> = (0..3000).map(|_| [rnd(), rnd(), rnd()]).collect();
        let s1 = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| NeighborSearch::new(&x, 0.07));
        let s2 = NeighborSearch::new(&x, 0.07);
        assert_eq!(s1.order(), s2.order());
        assert_eq!(s1.neighbors, s2.neighbors);
        let mut seen = vec![false; x.len()];
        for &i in s1.order() {
            assert!(!seen[i as usize]);
            seen[i as usize] = true;
        }
        // Consecutive particles in the order are mostly close: far fewer than half the steps
        // jump more than a few cells.
        let jumps = s1
            .order()
            .windows(2)
            .filter(|w| {
                let (a, b) = (x[w[0] as usize], x[w[1] as usize]);
                (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>() > (0.3f64).powi(2)
            })
            .count();
        assert!(jumps < x.len() / 10, "{jumps} long jumps");
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        assert!(NeighborSearch::new(&[], 0.1).is_empty());
        let x = [
            [0.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0],
            [0.01, 0.0, 0.0],
            [1e300, 0.0, 0.0],
        ];
        let s = NeighborSearch::new(&x, 0.1);
        assert_eq!(s.neighbors(0), &[2]);
        assert_eq!(s.neighbors(1), &[] as &[u32]);
        assert_eq!(s.neighbors(9), &[] as &[u32]);
        let s = NeighborSearch::new(&x, -1.0);
        assert_eq!(s.pair_count(), 0);
        assert_eq!(morton([1, 0, 0]), 1);
        assert_eq!(morton([0, 1, 0]), 2);
        assert_eq!(morton([0, 0, 1]), 4);
        assert_eq!(morton([3, 3, 3]), 63);
    }
}
