//! Seam's DFSPH against salva3d's DFSPH (dimforge, particle-sampled boundaries) on the same
//! dam break, in one process: `dam_break.json` (6,859 particles, r_p = 0.025 m) at the same
//! fixed step (2 ms), tolerances (0.05 % density, 0.1 % divergence) and XSPH viscosity.
//!
//! Both start at rest and are advanced to t = 0.3 s outside the measurement; criterion then
//! times single steps of each. Afterwards each configuration's density error is computed the
//! way its own model defines density, with one fluid kernel for both (Seam's cubic spline,
//! support 4 r_p, masses 0.8 ρ0 (2 r_p)³, as both codes use): Seam's `Σ m W + ρ_B` with the
//! density map, salva3d's `Σ m W + Σ_b ρ0 V_b W` with Akinci's boundary volumes
//! `V_b = 1 / Σ_k W_bk` of its wall particles. The average and largest compression
//! `max(ρ/ρ0 − 1, 0)` over all particles are printed next to the throughput.
//!
//! salva3d runs in single precision (its default) with its rayon feature; Seam in double.
//! `cargo bench -p seam-benches --bench salva_comparison`.

use std::cell::RefCell;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use salva3d::LiquidWorld;
use salva3d::kernel::CubicSplineKernel;
use salva3d::object::interaction_groups::InteractionGroups;
use salva3d::object::{Boundary, Fluid};
use salva3d::solver::{DFSPHSolver, DfsphParameters, XSPHViscosity};
use seam_bake::scene::Scene;
use seam_bake::simulation::Simulation;
use seam_runtime::boundary::DensityMap;
use seam_runtime::kernel::CubicSpline;
use seam_runtime::neighborhood::NeighborSearch;

const DT: f64 = 2e-3;
const WARM_UP: f64 = 0.3;

fn scene() -> (Scene, PathBuf, PathBuf) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("assets/scenes");
    let mut scene = Scene::load(dir.join("dam_break.json")).expect("dam_break.json");
    scene.solver.dt_min = DT;
    scene.solver.dt_max = DT;
    (scene, dir, root.join("target/sph-bench-cache"))
}

/// One layer of boundary particles at spacing `h` on the six faces of the tank
/// x ∈ [-2, 2], y ∈ [0, 3], z ∈ [-0.75, 0.75].
fn tank_particles(h: f64) -> Vec<Vector3<f32>> {
    let (lo, hi) = ([-2.0, 0.0, -0.75], [2.0, 3.0, 0.75]);
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).round() as usize);
    let mut out = Vec::new();
    for i in 0..=n[0] {
        for j in 0..=n[1] {
            for k in 0..=n[2] {
                let on_face = i == 0 || i == n[0] || j == 0 || j == n[1] || k == 0 || k == n[2];
                if on_face {
                    out.push(Vector3::new(
                        (lo[0] + i as f64 * h) as f32,
                        (lo[1] + j as f64 * h) as f32,
                        (lo[2] + k as f64 * h) as f32,
                    ));
                }
            }
        }
    }
    out
}

/// Average and largest compression `max(ρ/ρ0 − 1, 0)` of fluid particles `x` whose boundary
/// density at a point is `boundary(i, x_i)`.
fn compression(
    x: &[Vector3<f64>],
    pr: f64,
    rho0: f64,
    boundary: impl Fn(usize, &Vector3<f64>) -> f64,
) -> (f64, f64) {
    let w = CubicSpline::new(4.0 * pr);
    let m = rho0 * 0.8 * (2.0 * pr).powi(3);
    let pos: Vec<[f64; 3]> = x.iter().map(|v| [v.x, v.y, v.z]).collect();
    let s = NeighborSearch::new(&pos, w.radius());
    let (mut sum, mut max) = (0.0, 0.0f64);
    for i in 0..x.len() {
        let mut rho = m * w.value(0.0) + boundary(i, &x[i]);
        for &j in s.neighbors(i) {
            rho += m * w.value((x[i] - x[j as usize]).norm());
        }
        let e = (rho / rho0 - 1.0).max(0.0);
        sum += e;
        max = max.max(e);
    }
    (sum / x.len() as f64, max)
}

/// Akinci et al. 2012 boundary density `Σ_b ρ0 V_b W(x_i − x_b)`, `V_b = 1/Σ_k W_bk`, at every
/// fluid particle (as salva3d computes it for its wall particles).
fn particle_boundary_density(
    fluid: &[Vector3<f64>],
    walls: &[Vector3<f64>],
    pr: f64,
    rho0: f64,
) -> Vec<f64> {
    let w = CubicSpline::new(4.0 * pr);
    let all: Vec<[f64; 3]> = walls.iter().chain(fluid).map(|v| [v.x, v.y, v.z]).collect();
    let s = NeighborSearch::new(&all, w.radius());
    let nb = walls.len();
    let dist = |a: usize, b: usize| {
        let (p, q) = (all[a], all[b]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let volume: Vec<f64> = (0..nb)
        .map(|b| {
            let sum: f64 = w.value(0.0)
                + s.neighbors(b)
                    .iter()
                    .filter(|&&k| (k as usize) < nb)
                    .map(|&k| w.value(dist(b, k as usize)))
                    .sum::<f64>();
            1.0 / sum
        })
        .collect();
    (0..fluid.len())
        .map(|i| {
            let fi = nb + i;
            s.neighbors(fi)
                .iter()
                .filter(|&&k| (k as usize) < nb)
                .map(|&k| rho0 * volume[k as usize] * w.value(dist(fi, k as usize)))
                .sum()
        })
        .collect()
}

fn compare(c: &mut Criterion) {
    let (scene, dir, cache) = scene();
    let pr = scene.solver.particle_radius;
    let rho0 = scene.solver.rest_density;
    let seam = RefCell::new(Simulation::new(&scene, &dir, &cache, &mut |_, _| {}).expect("scene"));
    let n = seam.borrow().solver.particles.len();
    while seam.borrow().solver.time() < WARM_UP - 1e-9 {
        seam.borrow_mut().solver.step();
    }

    // salva3d: the same particles, particle-sampled tank walls.
    let mut solver: DFSPHSolver<CubicSplineKernel, CubicSplineKernel> = DFSPHSolver::new();
    solver.set_parameters(DfsphParameters {
        min_pressure_iter: 2,
        max_pressure_iter: 100,
        max_density_error: scene.solver.density_tolerance as f32,
        min_divergence_iter: 1,
        max_divergence_iter: 100,
        // salva3d counts this one in percent.
        max_divergence_error: (scene.solver.divergence_tolerance * 100.0) as f32,
    });
    let mut world = LiquidWorld::new(solver, pr as f32, 2.0, 1.0);
    let start: Vec<Vector3<f32>> = scene
        .particles()
        .x
        .iter()
        .map(|v| v.map(|c| c as f32))
        .collect();
    let mut fluid = Fluid::new(start, pr as f32, rho0 as f32, InteractionGroups::default());
    fluid.nonpressure_forces.push(Box::new(XSPHViscosity::new(
        scene.solver.viscosity as f32,
        0.0,
    )));
    let fh = world.add_fluid(fluid);
    world.add_boundary(Boundary::new(
        tank_particles(pr),
        InteractionGroups::default(),
    ));
    let gravity = Vector3::new(0.0, -9.81f32, 0.0);
    let steps = (WARM_UP / DT).round() as usize;
    for _ in 0..steps {
        world.step(DT as f32, &gravity);
    }
    let world = RefCell::new(world);

    let mut g = c.benchmark_group("dam break step, 6859 particles, dt 2 ms");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(10));
    g.throughput(criterion::Throughput::Elements(n as u64));
    g.bench_function("seam (f64, density map)", |b| {
        b.iter(|| seam.borrow_mut().solver.step());
    });
    g.bench_function("salva3d (f32, boundary particles)", |b| {
        b.iter(|| world.borrow_mut().step(DT as f32, &gravity));
    });
    g.finish();

    let map = DensityMap::open(&seam.borrow().boundaries[0].path).expect("map");
    // The map is in the tank's frame (centre at y = 1.5).
    let (sa, sm) = compression(&seam.borrow().solver.particles.x, pr, rho0, |_, x| {
        map.sample(&Point3::new(x.x, x.y - 1.5, x.z)).rho
    });
    let salva_x: Vec<Vector3<f64>> = world.borrow().fluids()[fh]
        .positions
        .iter()
        .map(|v| v.map(f64::from))
        .collect();
    let walls: Vec<Vector3<f64>> = tank_particles(pr)
        .iter()
        .map(|v| v.map(f64::from))
        .collect();
    let rho_b = particle_boundary_density(&salva_x, &walls, pr, rho0);
    let (va, vm) = compression(&salva_x, pr, rho0, |i, _| rho_b[i]);
    let outside = salva_x
        .iter()
        .filter(|x| x.x.abs() > 2.0 || x.y < 0.0 || x.y > 3.0 || x.z.abs() > 0.75)
        .count();
    println!(
        "density error at the end, each with its own boundary model: seam average {:.4} % (max {:.3} %), salva3d average {:.4} % (max {:.3} %); salva3d particles outside the tank: {outside}",
        sa * 100.0,
        sm * 100.0,
        va * 100.0,
        vm * 100.0
    );
}

criterion_group!(benches, compare);
criterion_main!(benches);
