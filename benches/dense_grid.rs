//! Dense-grid lookups (trilinear, from a mapped file) against evaluating the exact analytic
//! distance of the same torus, in the same process.
//!
//! `cargo bench -p seam-benches --bench dense_grid`.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point3;
use seam_bake::grid::{Precision, bake_dense_grid};
use seam_bake::shapes::Shape;
use seam_formats::{Container, SectionOptions};
use seam_runtime::dense_grid::DenseGridField;

fn lookups(c: &mut Criterion) {
    let shape = Shape::torus();
    let domain = shape.bounds().padded(0.1);
    let grid = bake_dense_grid(&|p| shape.distance(p), domain, 128, Precision::F32).expect("bake");
    let bytes = grid
        .writer(
            &grid.manifest("shape:torus", shape.parameters()),
            SectionOptions::RAW,
        )
        .and_then(|w| w.to_bytes())
        .expect("write");
    let container = Container::from_bytes(&bytes).expect("open");
    let field = DenseGridField::from_container(&container).expect("view");
    // A fixed pseudo-random point cloud in the domain (xorshift, no dependency).
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let points: Vec<Point3<f64>> = (0..4096)
        .map(|_| {
            Point3::from(
                [0, 1, 2].map(|a| domain.min[a] + next() * (domain.max[a] - domain.min[a])),
            )
        })
        .collect();

    let mut group = c.benchmark_group("dense_grid_4096_queries");
    group.bench_function("analytic_torus", |b| {
        b.iter(|| {
            points
                .iter()
                .map(|p| shape.distance([p.x, p.y, p.z]))
                .sum::<f64>()
        })
    });
    group.bench_function("trilinear_value", |b| {
        b.iter(|| points.iter().filter_map(|p| field.value(p)).sum::<f64>())
    });
    group.bench_function("trilinear_value_and_gradient", |b| {
        b.iter(|| {
            points
                .iter()
                .filter_map(|p| field.value_and_gradient(p))
                .map(|(v, g)| v + g.x)
                .sum::<f64>()
        })
    });
    group.finish();
}

criterion_group!(benches, lookups);
criterion_main!(benches);
