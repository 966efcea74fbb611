//! Density maps against particle-sampled boundaries (Akinci et al. 2012) on the obstacle scene
//! (the dragon benchmark of thesis Fig. 7.8, Sect. 7.6: 1.5× faster steps, 2× faster
//! neighbourhood search with density maps), and the cost of a boundary lookup for a moving
//! body against a static one.
//!
//! `cargo bench -p seam-benches --bench bodies` (needs `../shared/assets/meshes/dragon.obj`;
//! bakes into `target/bodies-bench-cache` on the first run). Boundary particles are sampled at
//! the particle diameter, the sampling the thesis compares against. Besides criterion's step
//! times it prints, per model, the mean time per step of the neighbourhood search plus the
//! boundary lookups (for particles: the search of boundary neighbours and their sums).

use std::cell::RefCell;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use seam_bake::scene::{BoundaryModel, Scene};
use seam_bake::simulation::Simulation;

fn obstacle(model: BoundaryModel) -> Option<Simulation> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("assets/scenes");
    let mut scene = Scene::load(dir.join("obstacle.json")).expect("obstacle.json");
    if !dir
        .join("../../../shared/assets/meshes/dragon.obj")
        .exists()
    {
        eprintln!("skipping: ../shared/assets/meshes/dragon.obj is absent");
        return None;
    }
    scene.solver.boundary_model = model;
    let cache = root.join("target/bodies-bench-cache");
    let mut sim = Simulation::new(&scene, &dir, &cache, &mut |_, _| {}).expect("scene");
    // The map lookups that measure Φ at particles for a sampled scene's statistics are not
    // part of Akinci et al.'s method: a timing of the baseline leaves them out.
    sim.solver.params.sampled_distance = false;
    // Into the flow: the column has collapsed and reaches the dragon.
    while sim.solver.time() < 0.4 {
        sim.step();
    }
    Some(sim)
}

fn step(c: &mut Criterion) {
    let (Some(maps), Some(particles)) = (
        obstacle(BoundaryModel::DensityMap),
        obstacle(BoundaryModel::Particles),
    ) else {
        return;
    };
    let n = maps.solver.particles.len();
    println!(
        "boundary particles: tank {}, dragon {}",
        particles.boundary_particles[0], particles.boundary_particles[1]
    );
    let mut g = c.benchmark_group("obstacle");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.throughput(criterion::Throughput::Elements(n as u64));
    for (name, sim) in [("density maps", maps), ("boundary particles", particles)] {
        let sim = RefCell::new(sim);
        // Per-part time summed over every step criterion ran, and the number of steps.
        let parts = RefCell::new(([0.0f64; 7], 0usize));
        g.bench_function(format!("step, {name}, {n} fluid particles"), |b| {
            b.iter_custom(|iters| {
                let mut sim = sim.borrow_mut();
                let mut p = parts.borrow_mut();
                let start = std::time::Instant::now();
                for _ in 0..iters {
                    let each = sim.step().timings.parts();
                    for (sum, v) in p.0.iter_mut().zip(each) {
                        *sum += v;
                    }
                    p.1 += 1;
                }
                start.elapsed()
            })
        });
        let p = parts.borrow();
        let ms = p.0.map(|v| v / p.1.max(1) as f64 * 1e3);
        println!(
            "{name}: neighbourhood search + boundary lookups {:.2} ms of {:.2} ms per step \
             (neighbourhood {:.2}, boundary {:.2}, densities and factors {:.2}, non-pressure \
             {:.2}, density solver {:.2}, divergence solver {:.2}, bodies {:.2}; mean over {} steps)",
            ms[0] + ms[1],
            ms.iter().sum::<f64>(),
            ms[0],
            ms[1],
            ms[2],
            ms[3],
            ms[4],
            ms[5],
            ms[6],
            p.1
        );
    }
    g.finish();
}

fn lookup(c: &mut Criterion) {
    let Some(sim) = obstacle(BoundaryModel::DensityMap) else {
        return;
    };
    let dragon = &sim.solver.boundaries[1];
    let points: Vec<Point3<f64>> = sim
        .solver
        .particles
        .x
        .iter()
        .map(|x| Point3::from(*x))
        .collect();
    let map = dragon.map.get();
    let (rot, trans) = (dragon.rotation, dragon.translation);
    // The same placement expressed as a moving body's pose: a rotation by a tiny angle and
    // back, so both lookups visit the same cells.
    let turned = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1e-9) * rot;
    let mut g = c.benchmark_group("boundary lookup");
    g.throughput(criterion::Throughput::Elements(points.len() as u64));
    g.bench_function("static boundary (translated frame)", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for p in &points {
                sum += map.sample(&Point3::from(p.coords - trans)).rho;
            }
            sum
        })
    });
    g.bench_function("moving body (rotated frame, gradients rotated back)", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for p in &points {
                sum += map.sample_rigid(p, &turned, &trans).grad_rho.x;
            }
            sum
        })
    });
    g.finish();
}

criterion_group!(benches, step, lookup);
criterion_main!(benches);
