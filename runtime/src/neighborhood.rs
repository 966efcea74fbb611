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
//! 4. finds the (up to) 27 neighbour cells of every occupied cell once, through an
//!    open-addressing hash table of the occupied keys;
//! 5. builds compact neighbour lists (CSR: one offset array, one index array) in parallel over
//!    chunks of particles, each list in the z-order of the candidates (deterministic, not
//!    sorted by index), excluding the particle itself.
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

/// Open-addressing hash table from occupied cell keys to their index (linear probing, load
/// factor at most 1/2): the 27 neighbour cells of a cell are found in constant time.
struct CellTable {
    slots: Vec<(u64, u32)>,
    shift: u32,
}

impl CellTable {
    const EMPTY: u64 = u64::MAX;

    fn new(keys: &[u64]) -> CellTable {
        let bits = (2 * keys.len().max(1))
            .next_power_of_two()
            .trailing_zeros()
            .max(1);
        let mut t = CellTable {
            slots: vec![(CellTable::EMPTY, 0); 1 << bits],
            shift: 64 - bits,
        };
        let mask = t.slots.len() - 1;
        for (i, &k) in keys.iter().enumerate() {
            let mut h = t.hash(k);
            while t.slots[h].0 != CellTable::EMPTY {
                h = (h + 1) & mask;
            }
            t.slots[h] = (k, i as u32);
        }
        t
    }

    fn hash(&self, key: u64) -> usize {
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> self.shift) as usize
    }

    fn get(&self, key: u64) -> Option<usize> {
        let mask = self.slots.len() - 1;
        let mut h = self.hash(key);
        loop {
            let (k, i) = self.slots[h];
            if k == key {
                return Some(i as usize);
            }
            if k == CellTable::EMPTY {
                return None;
            }
            h = (h + 1) & mask;
        }
    }
}

/// A fixed point set with radius queries from arbitrary points: the boundary particles of
/// [`crate::particle_boundary`], stored in their body's frame, so that a moving body never
/// rebuilds it. Points are sorted by cell (z-order), and a hash table maps each occupied cell
/// to its run of points.
///
/// ```
/// use seam_runtime::neighborhood::PointGrid;
/// let g = PointGrid::new(&[[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [1.0, 0.0, 0.0]], 0.5);
/// let mut found = Vec::new();
/// g.for_each_within(&[0.1, 0.0, 0.0], |k, _| found.push(k));
/// found.sort();
/// assert_eq!(found, vec![0, 1]);
/// ```
#[derive(Debug, Clone)]
pub struct PointGrid {
    radius: f64,
    inv: f64,
    min: [f64; 3],
    /// Points sorted by cell key, with their original index.
    sorted: Vec<([f64; 3], u32)>,
    table: CellTable,
    /// `starts[c]..starts[c + 1]`: the points of occupied cell `c`.
    starts: Vec<u32>,
}

impl std::fmt::Debug for CellTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CellTable")
            .field("slots", &self.slots.len())
            .finish()
    }
}

impl Clone for CellTable {
    fn clone(&self) -> Self {
        CellTable {
            slots: self.slots.clone(),
            shift: self.shift,
        }
    }
}

impl PointGrid {
    /// The grid of `points` (non-finite ones are dropped) for queries of `radius` (> 0).
    pub fn new(points: &[[f64; 3]], radius: f64) -> PointGrid {
        let radius = if radius.is_finite() && radius > 0.0 {
            radius
        } else {
            1.0
        };
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        let mut min = [f64::INFINITY; 3];
        for p in points.iter().filter(|p| finite(p)) {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
            }
        }
        // One empty cell of margin below the points, so query cells stay non-negative nearby.
        let min = min.map(|m| if m.is_finite() { m - radius } else { 0.0 });
        let inv = 1.0 / radius;
        let key =
            |p: &[f64; 3]| {
                morton([0, 1, 2].map(|a| {
                    (((p[a] - min[a]) * inv).floor() as i64).clamp(0, AXIS_CELLS - 1) as u32
                }))
            };
        let mut keyed: Vec<(u64, u32)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| finite(p))
            .map(|(i, p)| (key(p), i as u32))
            .collect();
        keyed.sort_unstable();
        let mut keys = Vec::new();
        let mut starts = Vec::new();
        for (pos, &(k, _)) in keyed.iter().enumerate() {
            if keys.last() != Some(&k) {
                keys.push(k);
                starts.push(pos as u32);
            }
        }
        starts.push(keyed.len() as u32);
        PointGrid {
            radius,
            inv,
            min,
            sorted: keyed
                .iter()
                .map(|&(_, i)| (points[i as usize], i))
                .collect(),
            table: CellTable::new(&keys),
            starts,
        }
    }

    /// The query radius.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// `true` without points.
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    /// Calls `f(index, x − point)` for every point within the radius of `x` (distance
    /// `< radius`), in a fixed order.
    #[inline]
    pub fn for_each_within(&self, x: &[f64; 3], mut f: impl FnMut(usize, [f64; 3])) {
        if !x.iter().all(|v| v.is_finite()) || self.sorted.is_empty() {
            return;
        }
        let c = [0, 1, 2].map(|a| ((x[a] - self.min[a]) * self.inv).floor() as i64);
        // Entirely outside the grid's key space (beyond one cell): nothing near.
        if c.iter().any(|&v| !(-1..=AXIS_CELLS).contains(&v)) {
            return;
        }
        let r2 = self.radius * self.radius;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                    if q.iter().any(|&v| !(0..AXIS_CELLS).contains(&v)) {
                        continue;
                    }
                    let Some(ci) = self.table.get(morton(q.map(|v| v as u32))) else {
                        continue;
                    };
                    let run = self.starts[ci] as usize..self.starts[ci + 1] as usize;
                    for &(p, i) in &self.sorted[run] {
                        let d = [x[0] - p[0], x[1] - p[1], x[2] - p[2]];
                        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 {
                            f(i as usize, d);
                        }
                    }
                }
            }
        }
    }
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
        // 1. (key, index) pairs; non-finite particles sort last with key u64::MAX.
        let mut pairs: Vec<(u64, u32)> = positions
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let key = cell_of(p).map_or(u64::MAX, |c| morton(c.map(wrap)));
                (key, i as u32)
            })
            .collect();
        // 2. Sort by (key, index): unique, so the order is deterministic; the pairs are
        //    contiguous, and nearly sorted once the solver re-sorts its particles.
        pairs.par_sort_unstable();
        let order: Vec<u32> = pairs.iter().map(|&(_, i)| i).collect();
        // 3. Occupied cells: key and first position in `order`.
        let mut cell_keys = Vec::new();
        let mut cell_start = Vec::new();
        for (pos, &(k, _)) in pairs.iter().enumerate() {
            if k == u64::MAX {
                break;
            }
            if cell_keys.last() != Some(&k) {
                cell_keys.push(k);
                cell_start.push(pos as u32);
            }
        }
        let finite_count = pairs.iter().position(|&(k, _)| k == u64::MAX).unwrap_or(n);
        let table = CellTable::new(&cell_keys);
        cell_start.push(finite_count as u32);
        let r2 = radius * radius;
        // Positions in sorted order, so that the candidates of a cell are contiguous.
        let sorted: Vec<[f64; 3]> = order[..finite_count]
            .par_iter()
            .map(|&i| positions[i as usize])
            .collect();
        // The occupied cell of every finite particle.
        let mut cell_index = vec![u32::MAX; n];
        for (ci, w) in cell_start.windows(2).enumerate() {
            for &i in &order[w[0] as usize..w[1] as usize] {
                cell_index[i as usize] = ci as u32;
            }
        }
        // 4. The (up to) 27 neighbour cells of every occupied cell, as ranges of `sorted`.
        let mut offsets_of_cell: Vec<[(u32, u32); 27]> = vec![[(0, 0); 27]; cell_keys.len()];
        offsets_of_cell
            .par_iter_mut()
            .enumerate()
            .for_each(|(ci, ranges)| {
                let Some(c) = cell_of(&sorted[cell_start[ci] as usize]) else {
                    return;
                };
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
                            if let Some(k) = table.get(key) {
                                seen[m] = key;
                                ranges[m] = (cell_start[k], cell_start[k + 1]);
                                m += 1;
                            }
                        }
                    }
                }
            });
        // 5. Neighbour lists in particle-index order, chunk by chunk in parallel, each chunk
        //    into one flat buffer (no allocation per particle); the chunks are then joined.
        const CHUNK: usize = 256;
        let chunks: Vec<(Vec<u32>, Vec<u32>)> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(n));
                let mut flat = Vec::with_capacity((hi - lo) * 48);
                let mut counts = Vec::with_capacity(hi - lo);
                for i in lo..hi {
                    let before = flat.len();
                    let ci = cell_index[i];
                    if ci != u32::MAX {
                        let p = positions[i];
                        let ranges = &offsets_of_cell[ci as usize];
                        let candidates: usize = ranges.iter().map(|&(a, b)| (b - a) as usize).sum();
                        // Branch-free: write every candidate, advance over the hits only.
                        flat.resize(before + candidates, 0);
                        let mut len = before;
                        for &(a, b) in ranges {
                            for pos in a as usize..b as usize {
                                let q = &sorted[pos];
                                let d2 = (p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2);
                                let j = order[pos];
                                flat[len] = j;
                                len += usize::from(d2 < r2 && j as usize != i);
                            }
                        }
                        flat.truncate(len);
                    }
                    counts.push((flat.len() - before) as u32);
                }
                (flat, counts)
            })
            .collect();
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        let mut total = 0u32;
        for (_, counts) in &chunks {
            for &k in counts {
                total += k;
                offsets.push(total);
            }
        }
        let mut neighbors = Vec::with_capacity(total as usize);
        for (flat, _) in chunks {
            neighbors.extend_from_slice(&flat);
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

    /// The neighbours of particle `i` (in the z-order of their cells, `i` itself excluded);
    /// empty for an index out of range.
    pub fn neighbors(&self, i: usize) -> &[u32] {
        match (self.offsets.get(i), self.offsets.get(i + 1)) {
            (Some(&s), Some(&e)) => &self.neighbors[s as usize..e as usize],
            _ => &[],
        }
    }

    /// Where the neighbours of particle `i` lie in [`NeighborSearch::flat`] (empty out of
    /// range), for per-pair data stored alongside the lists.
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        match (self.offsets.get(i), self.offsets.get(i + 1)) {
            (Some(&s), Some(&e)) => s as usize..e as usize,
            _ => 0..0,
        }
    }

    /// All neighbour lists, concatenated in particle order.
    pub fn flat(&self) -> &[u32] {
        &self.neighbors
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
                let mut got = s.neighbors(i).to_vec();
                got.sort_unstable();
                assert_eq!(got, expected.as_slice(), "particle {i}, seed {seed}");
            }
            assert!(s.pair_count() > 0);
        }
    }

    #[test]
    fn point_grid_equals_brute_force_from_any_query_point() {
        let mut rnd = lcg(5);
        let pts: Vec<[f64; 3]> = (0..800)
            .map(|_| [rnd() * 2.0 - 1.0, rnd(), rnd() * 0.3])
            .collect();
        let r = 0.13;
        let g = PointGrid::new(&pts, r);
        assert_eq!(g.len(), pts.len());
        for _ in 0..300 {
            // Queries inside and well outside the points' box.
            let q = [rnd() * 4.0 - 2.0, rnd() * 2.0 - 0.5, rnd() * 1.0 - 0.35];
            let mut got = Vec::new();
            g.for_each_within(&q, |k, d| {
                let p = pts[k];
                assert!((0..3).all(|a| (q[a] - p[a] - d[a]).abs() < 1e-15));
                got.push(k);
            });
            got.sort_unstable();
            let expected: Vec<usize> = (0..pts.len())
                .filter(|&k| (0..3).map(|a| (q[a] - pts[k][a]).powi(2)).sum::<f64>() < r * r)
                .collect();
            assert_eq!(got, expected, "query {q:?}");
        }
        // Degenerate inputs.
        let empty = PointGrid::new(&[], r);
        empty.for_each_within(&[0.0; 3], |_, _| panic!("no points"));
        g.for_each_within(&[f64::NAN, 0.0, 0.0], |_, _| panic!("NaN query"));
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
