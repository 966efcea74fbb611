//! Density-map lookups (thesis chapter 7) against evaluating the boundary integral directly and
//! against a trilinear grid of the same memory, on the same points, in the same process.
//!
//! `cargo bench -p seam-benches --bench density_map`. The boundary is a solid ball of radius
//! 0.5 with support radius r = 0.1 and cells of r/2 (the thesis' setting); queries are uniform
//! in the shell −r < Φ < 2r a fluid particle can reach. The bake at the start takes a few
//! seconds; the errors of both interpolants against the analytic reference are printed before
//! the timings.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use seam_bake::density_bake::{self, CellSpec, DensityOptions, boundary_density};
use seam_formats::{Aabb, Container, Manifest};
use seam_runtime::boundary::{BoundarySample, DensityMapRef};
use seam_tests::density_reference::sphere_density;

const RADIUS: f64 = 0.5;
const R: f64 = 0.1;
const RHO0: f64 = 1000.0;
const QUERIES: usize = 4096;

fn sphere(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - RADIUS
}

/// Uniform points of the shell −r < Φ < 2r (fixed seed).
fn shell_points(n: usize) -> Vec<Point3<f64>> {
    let b = RADIUS + 2.0 * R;
    let domain = Aabb::new([-b; 3], [b; 3]);
    seam_benches::uniform_points_where(&domain, n, 7, |p| {
        let d = sphere(p);
        d > -R && d < 2.0 * R
    })
    .into_iter()
    .map(Point3::from)
    .collect()
}

/// Interleaved bits of three 10-bit coordinates.
fn morton(c: [u32; 3]) -> u64 {
    let mut m = 0u64;
    for bit in 0..10 {
        for (a, v) in c.iter().enumerate() {
            m |= u64::from(v >> bit & 1) << (3 * bit + a);
        }
    }
    m
}

/// The baseline: Φ and ρB sampled on a dense lattice (exact values), trilinearly interpolated,
/// with the gradient of the interpolant.
struct Trilinear {
    min: [f64; 3],
    inv_h: f64,
    n: usize,
    values: Vec<[f32; 2]>,
}

impl Trilinear {
    fn new(domain: Aabb, bytes: usize) -> Trilinear {
        // 8 bytes per lattice point: at least the density map's memory.
        let n = ((bytes as f64 / 8.0).cbrt().ceil() as usize).max(2);
        let h = domain.extent()[0] / (n - 1) as f64;
        let min = domain.min;
        let radial: Vec<f64> = (0..4096)
            .map(|i| sphere_density(i as f64 * 2.0 / 4095.0, RADIUS, R, RHO0))
            .collect();
        let rho_at = |d: f64| {
            // The reference is radial: interpolate a fine 1-D table (error ≪ the grid's).
            let u = (d / (2.0 / 4095.0)).clamp(0.0, 4094.999);
            let i = u as usize;
            radial[i] + (u - i as f64) * (radial[i + 1] - radial[i])
        };
        let mut values = Vec::with_capacity(n * n * n);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let p = [i, j, k].map(|c| c as f64 * h);
                    let p = [p[0] + min[0], p[1] + min[1], p[2] + min[2]];
                    let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    values.push([(d - RADIUS) as f32, rho_at(d) as f32]);
                }
            }
        }
        Trilinear {
            min,
            inv_h: 1.0 / h,
            n,
            values,
        }
    }

    fn bytes(&self) -> usize {
        self.values.len() * 8
    }

    #[inline]
    fn sample(&self, p: &Point3<f64>) -> (f64, Vector3<f64>, f64, Vector3<f64>) {
        let u = [p.x, p.y, p.z];
        let mut c = [0usize; 3];
        let mut t = [0.0; 3];
        for a in 0..3 {
            let x = ((u[a] - self.min[a]) * self.inv_h).clamp(0.0, (self.n - 1) as f64 - 1e-9);
            c[a] = x as usize;
            t[a] = x - c[a] as f64;
        }
        let n = self.n;
        let at = |i: usize, j: usize, k: usize| self.values[i + n * (j + n * k)];
        let mut v = [0.0; 2];
        let mut g = [[0.0; 3]; 2];
        for d in 0..8 {
            let (dx, dy, dz) = (d & 1, d >> 1 & 1, d >> 2 & 1);
            let w = [
                if dx == 1 { t[0] } else { 1.0 - t[0] },
                if dy == 1 { t[1] } else { 1.0 - t[1] },
                if dz == 1 { t[2] } else { 1.0 - t[2] },
            ];
            let s = [dx, dy, dz].map(|b| if b == 1 { 1.0 } else { -1.0 });
            let val = at(c[0] + dx, c[1] + dy, c[2] + dz);
            for f in 0..2 {
                let x = f64::from(val[f]);
                v[f] += w[0] * w[1] * w[2] * x;
                g[f][0] += s[0] * w[1] * w[2] * x;
                g[f][1] += w[0] * s[1] * w[2] * x;
                g[f][2] += w[0] * w[1] * s[2] * x;
            }
        }
        let gv = |g: [f64; 3]| Vector3::new(g[0], g[1], g[2]) * self.inv_h;
        (v[0], gv(g[0]), v[1], gv(g[1]))
    }
}

fn lookups(c: &mut Criterion) {
    let options = DensityOptions {
        radius: R,
        rest_density: RHO0,
        cells: CellSpec::Size(0.5 * R),
        tolerance: 1e-2,
        ..DensityOptions::default()
    };
    let bounds = Aabb::new([-RADIUS; 3], [RADIUS; 3]);
    let Ok(bake) = density_bake::bake(&sphere, bounds, &options, &mut |_, _| {}) else {
        eprintln!("notice: the density map bake failed; skipping");
        return;
    };
    let Ok(bytes) = bake.with_writer(&Manifest::new("density-map"), |w| w.to_bytes()) else {
        return;
    };
    let Ok(container) = Container::from_bytes(&bytes) else {
        return;
    };
    let Ok(map) = DensityMapRef::new(&container) else {
        return;
    };
    let grid = Trilinear::new(bake.domain, bake.bytes());
    let points = shell_points(QUERIES);

    // Accuracy of both at (at least) equal memory, against the analytic reference.
    let mut err = [0.0f64; 2];
    for p in &points {
        let reference = sphere_density(p.coords.norm(), RADIUS, R, RHO0);
        err[0] += ((map.sample(p).rho - reference) / RHO0).abs();
        err[1] += ((grid.sample(p).2 - reference) / RHO0).abs();
    }
    println!(
        "density map: {} bytes, mean relative ρB error {:.3e}; trilinear grid {}³: {} bytes, {:.3e} (ratio {:.1})",
        bake.bytes(),
        err[0] / QUERIES as f64,
        grid.n,
        grid.bytes(),
        err[1] / QUERIES as f64,
        err[1] / err[0]
    );

    let mut g = c.benchmark_group("density_map_lookup");
    g.throughput(criterion::Throughput::Elements(QUERIES as u64));
    g.bench_function("serendipity: phi, grad phi, rho, grad rho", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &points {
                let s = map.sample(std::hint::black_box(p));
                acc += s.phi + s.rho + s.grad_phi.x + s.grad_rho.x;
            }
            acc
        });
    });
    // SPH particles are re-sorted along a space-filling curve, so consecutive lookups hit
    // neighbouring cells: the same points in z-order (cells of r/2).
    let mut sorted = points.clone();
    sorted.sort_by_key(|p| morton([p.x, p.y, p.z].map(|v| ((v + 1.0) / (0.5 * R)) as u32)));
    g.bench_function(
        "serendipity, z-ordered points: phi, grad phi, rho, grad rho",
        |b| {
            b.iter(|| {
                let mut acc = 0.0;
                for p in &sorted {
                    let s = map.sample(std::hint::black_box(p));
                    acc += s.phi + s.rho + s.grad_phi.x + s.grad_rho.x;
                }
                acc
            });
        },
    );
    g.bench_function("trilinear, z-ordered points", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &sorted {
                let s = grid.sample(std::hint::black_box(p));
                acc += s.0 + s.2 + s.1.x + s.3.x;
            }
            acc
        });
    });
    g.bench_function("serendipity: rho only", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|p| map.density(std::hint::black_box(p)))
                .sum::<f64>()
        });
    });
    g.bench_function("trilinear same memory: phi, grad phi, rho, grad rho", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &points {
                let s = grid.sample(std::hint::black_box(p));
                acc += s.0 + s.2 + s.1.x + s.3.x;
            }
            acc
        });
    });
    g.bench_function("serendipity shape functions alone", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|p| {
                    let t = [p.x, p.y, p.z].map(|v| (v * 7.3).sin());
                    seam_runtime::serendipity::shape_functions(std::hint::black_box(t))[5]
                })
                .sum::<f64>()
        });
    });
    g.bench_function("sin only (overhead of the line above)", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|p| {
                    let t = [p.x, p.y, p.z].map(|v| (v * 7.3).sin());
                    std::hint::black_box(t)[1]
                })
                .sum::<f64>()
        });
    });
    let mut out = vec![BoundarySample::OUTSIDE; QUERIES];
    g.bench_function("serendipity batched (sample_many, all threads)", |b| {
        b.iter(|| map.sample_many(std::hint::black_box(&points), &mut out));
    });
    g.finish();

    // The direct integral, the cost a map saves at every particle and step.
    let few = &points[..64];
    let mut g = c.benchmark_group("density_map_direct");
    g.throughput(criterion::Throughput::Elements(few.len() as u64));
    g.sample_size(10);
    g.bench_function("direct integral of Eq. 7.5 (tolerance 1e-2)", |b| {
        b.iter(|| {
            few.iter()
                .map(|p| boundary_density(&sphere, [p.x, p.y, p.z], R, RHO0, 1e-2, 1 << 16).0)
                .sum::<f64>()
        });
    });
    g.finish();
}

criterion_group!(benches, lookups);
criterion_main!(benches);
