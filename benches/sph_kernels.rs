//! Building blocks of the SPH solver (thesis chapter 6): the kernel lookup tables of Sect. 6.7
//! against the direct cubic spline, and the compact-hashing neighbour search against the
//! brute-force search, in the same process.
//!
//! `cargo bench -p seam-benches --bench sph_kernels`.

use criterion::{Criterion, criterion_group, criterion_main};
use seam_runtime::kernel::{CubicSpline, KernelTable};
use seam_runtime::neighborhood::NeighborSearch;

/// A block of particles on a cubic lattice of spacing `2 · radius` (SPlisHSPlasH's fluid block).
fn block(n: [usize; 3], particle_radius: f64) -> Vec<[f64; 3]> {
    let d = 2.0 * particle_radius;
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                out.push([i as f64 * d, j as f64 * d, k as f64 * d]);
            }
        }
    }
    out
}

fn kernels(c: &mut Criterion) {
    let r = 0.1;
    let w = CubicSpline::new(r);
    let table = KernelTable::new(w, 1000);
    let d: Vec<f64> = (0..4096)
        .map(|i| r * ((i * 7919) % 4096) as f64 / 4096.0)
        .collect();
    let mut g = c.benchmark_group("kernel");
    g.throughput(criterion::Throughput::Elements(d.len() as u64));
    g.bench_function("direct W + g", |b| {
        b.iter(|| {
            d.iter()
                .map(|&x| {
                    let x = std::hint::black_box(x);
                    w.value(x) + w.gradient_factor(x)
                })
                .sum::<f64>()
        });
    });
    g.bench_function("table W + g (1000 samples)", |b| {
        b.iter(|| {
            d.iter()
                .map(|&x| {
                    let x = std::hint::black_box(x);
                    table.value(x) + table.gradient_factor(x)
                })
                .sum::<f64>()
        });
    });
    g.finish();

    // 30k particles (radius 0.025, support 4 × radius), the size of the step bench.
    let x = block([40, 30, 25], 0.025);
    let mut g = c.benchmark_group("neighborhood");
    g.sample_size(10);
    g.throughput(criterion::Throughput::Elements(x.len() as u64));
    g.bench_function("compact hashing, 30k particles", |b| {
        b.iter(|| NeighborSearch::new(std::hint::black_box(&x), 0.1).pair_count());
    });
    let small = &x[..3000];
    g.throughput(criterion::Throughput::Elements(small.len() as u64));
    g.bench_function("compact hashing, 3k particles", |b| {
        b.iter(|| NeighborSearch::new(std::hint::black_box(small), 0.1).pair_count());
    });
    g.bench_function("brute force O(n²), 3k particles", |b| {
        b.iter(|| {
            let mut pairs = 0usize;
            for p in small {
                for q in small {
                    let d2: f64 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum();
                    if d2 < 0.01 && d2 > 0.0 {
                        pairs += 1;
                    }
                }
            }
            pairs
        });
    });
    g.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
