//! One DFSPH step of a dam break at about 29k particles, split into the parts of thesis
//! Table 6.3 (neighbourhood search, α with the boundary lookups, non-pressure accelerations,
//! constant-density solver, divergence-free solver). Criterion times whole steps; the split is
//! measured inside the same steps and printed as shares of the step.
//!
//! `cargo bench -p seam-benches --bench sph_step` (bakes the tank's density map into
//! `target/sph-bench-cache` on the first run, about 15 s).

use std::cell::RefCell;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use seam_bake::scene::{FluidBlock, Scene};
use seam_bake::simulation::Simulation;
use seam_runtime::dfsph::StepTimings;

fn dam_break_29k() -> Simulation {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("assets/scenes");
    let mut scene = Scene::load(dir.join("dam_break.json")).expect("dam_break.json");
    scene.fluid = vec![FluidBlock {
        min: [-1.95, 0.05, -0.7],
        max: [-0.05, 1.55, 0.7],
        velocity: [0.0; 3],
        inside: Default::default(),
    }];
    let cache = root.join("target/sph-bench-cache");
    let mut sim = Simulation::new(&scene, &dir, &cache, &mut |_, _| {}).expect("scene");
    // Into the flow: the column has collapsed and runs along the floor.
    while sim.solver.time() < 0.3 {
        sim.step();
    }
    sim
}

fn step(c: &mut Criterion) {
    let sim = RefCell::new(dam_break_29k());
    let n = sim.borrow().solver.particles.len();
    let parts = RefCell::new((StepTimings::default(), 0usize, 0usize, 0usize));
    let mut g = c.benchmark_group("dfsph");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.throughput(criterion::Throughput::Elements(n as u64));
    g.bench_function(format!("dam break step, {n} particles"), |b| {
        b.iter_custom(|iters| {
            let mut sim = sim.borrow_mut();
            let mut p = parts.borrow_mut();
            let start = std::time::Instant::now();
            for _ in 0..iters {
                let s = sim.step();
                let t = s.timings;
                p.0.neighborhood += t.neighborhood;
                p.0.factors += t.factors + t.boundary;
                p.0.non_pressure += t.non_pressure;
                p.0.density_solver += t.density_solver;
                p.0.divergence_solver += t.divergence_solver;
                p.1 += 1;
                p.2 += s.density_iterations;
                p.3 += s.divergence_iterations;
            }
            start.elapsed()
        });
    });
    g.finish();
    let (t, steps, it_d, it_v) = *parts.borrow();
    let total = t.total();
    let share = |x: f64| 100.0 * x / total;
    println!(
        "{n} particles, {steps} steps measured, {:.2} ms per step, {:.0} particle-steps/s, iterations {:.2}/{:.2}",
        1e3 * total / steps as f64,
        (n * steps) as f64 / total,
        it_d as f64 / steps as f64,
        it_v as f64 / steps as f64,
    );
    println!(
        "shares: neighbourhood {:.1} %, α + boundary {:.1} %, non-pressure {:.1} %, constant density {:.1} %, divergence-free {:.1} %",
        share(t.neighborhood),
        share(t.factors),
        share(t.non_pressure),
        share(t.density_solver),
        share(t.divergence_solver)
    );
}

criterion_group!(benches, step);
criterion_main!(benches);
