//! DFSPH (thesis chapter 6) on density-map boundaries (chapter 7): a resting column of water in
//! a closed tank, whose walls are an inverted density map of a box.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use seam_bake::density_bake::{self, CellSpec, DensityOptions};
use seam_bake::shapes::Shape;
use seam_formats::{Aabb, Container, Manifest};
use seam_runtime::boundary::DensityMap;
use seam_runtime::dfsph::{Boundary, Dfsph, DfsphParams, Particles, StepStats, WarmStartScheme};

/// An inverted density map of the box `[-half, half]` (a closed tank) for support radius `r`.
fn tank_map(half: [f64; 3], r: f64) -> Arc<DensityMap> {
    let tank = Shape::Box { half };
    let o = DensityOptions {
        radius: r,
        cells: CellSpec::Size(0.5 * r),
        invert: true,
        ..DensityOptions::default()
    };
    let bake = density_bake::bake(
        &|p| tank.distance(p),
        Aabb::new(half.map(|v| -v), half),
        &o,
        &mut |_, _| {},
    )
    .expect("bake");
    let bytes = bake
        .with_writer(&Manifest::new("density-map"), |w| w.to_bytes())
        .unwrap();
    Arc::new(DensityMap::from_container(Arc::new(Container::from_bytes(&bytes).unwrap())).unwrap())
}

/// A column at rest in a closed tank for 2 s with warm-start `scheme`: the last step, the peak
/// kinetic energy, the interior pressure against ρ0 g depth and the mean constant-density
/// iterations per step, both over the last 0.5 s. Asserts Φ > 0 and finite positions every step.
fn resting_column(scheme: WarmStartScheme) -> (StepStats, f64, f64, f64) {
    let pr = 0.025;
    let r = 4.0 * pr;
    let map = tank_map([0.35, 0.45, 0.35], r);
    let height = 0.6;
    // The boundary's density reaches ρ0 at the surface and extends r into the fluid side
    // (Sect. 7.4), so fluid rests about r/2 away from the walls: start it there.
    let inset = 0.5 * r;
    let fluid = Particles::block(
        [-0.35 + inset, -0.45 + inset, -0.35 + inset],
        [0.35 - inset, -0.45 + inset + height, 0.35 - inset],
        pr,
    );
    let n = fluid.len();
    // Enough viscosity that the column comes to rest within the 2 s simulated.
    let params = DfsphParams {
        particle_radius: pr,
        viscosity: 0.05,
        warm_start_scheme: scheme,
        ..DfsphParams::default()
    };
    let mut sim = Dfsph::new(params, fluid, vec![Boundary::fixed(map)]);
    let mut peak_energy: f64 = 0.0;
    let mut last = None;
    // Pressure p = (κ + κᵛ)ρ against ρ0 g depth, averaged over the last 0.5 s (single steps are
    // noisy), for particles out of the boundary's reach (ρ_B = 0) and at least two particle
    // spacings below the surface: the layer within r of a wall carries the column through the
    // one-sided boundary force and has a larger pressure by design (see `dfsph`).
    let (mut num, mut den) = (0.0, 0.0);
    let (mut iterations, mut late_steps) = (0, 0);
    while sim.time() < 2.0 {
        let s = sim.step();
        assert!(
            s.min_boundary_distance > 0.0,
            "{scheme:?}: a particle entered the wall at t = {}: {s:?}",
            sim.time()
        );
        assert!(
            sim.particles
                .x
                .iter()
                .all(|x| x.iter().all(|v| v.is_finite()))
        );
        peak_energy = peak_energy.max(s.kinetic_energy);
        if sim.time() > 1.5 {
            iterations += s.density_iterations;
            late_steps += 1;
            // The free surface where the column actually settled: the particle masses
            // (0.8 ρ0 (2r_p)³) make it lower than the block's initial top.
            let top = sim.particles.x.iter().map(|x| x.y).fold(f64::MIN, f64::max) + pr;
            let rho_b: Vec<f64> = sim.boundary_density().collect();
            for ((x, pi), rb) in sim.particles.x.iter().zip(sim.pressures()).zip(rho_b) {
                let depth = top - x.y;
                if rb == 0.0 && depth > 4.0 * pr {
                    num += pi;
                    den += 1000.0 * 9.81 * depth;
                }
            }
        }
        last = Some(s);
    }
    let s = last.unwrap();
    let mean_iterations = iterations as f64 / late_steps.max(1) as f64;
    println!(
        "{scheme:?}: {n} particles, last step {s:?}, peak kinetic energy {peak_energy}, \
         pressure / (ρ0 g depth) in the interior {}, density iterations over the last 0.5 s \
         {mean_iterations:.2}",
        num / den
    );
    (s, peak_energy, num / den, mean_iterations)
}

#[test]
fn a_resting_column_reaches_hydrostatic_equilibrium_and_never_enters_the_walls() {
    let mut iterations = Vec::new();
    for scheme in [WarmStartScheme::HalfTotal, WarmStartScheme::ThesisGated] {
        let (s, peak_energy, ratio, mean) = resting_column(scheme);
        assert!(s.avg_density_error < 2e-3, "{scheme:?}: {s:?}");
        assert!(
            s.kinetic_energy < 0.2 * peak_energy.max(1e-12) || s.kinetic_energy < 1e-4,
            "{scheme:?}: {s:?}"
        );
        assert!(
            (ratio - 1.0).abs() < 0.05,
            "{scheme:?}: pressure ratio {ratio}"
        );
        iterations.push(mean);
    }
    // At rest the thesis' warm start carries the hydrostatic pressure over whole; half the
    // total has to rebuild half of it every step (docs/results/sph.md, "Warm-start schemes").
    assert!(
        iterations[1] < 0.75 * iterations[0],
        "density iterations at rest: half total {}, thesis gated {}",
        iterations[0],
        iterations[1]
    );
}

#[test]
fn particles_placed_inside_a_wall_are_pushed_out_and_runs_do_not_depend_on_threads() {
    let pr = 0.025;
    let r = 4.0 * pr;
    let map = tank_map([0.3, 0.3, 0.3], r);
    // A block resting on the floor, plus three particles placed inside the walls (Φ < 0, but
    // within the band of depth r): below the floor, behind a side wall and in a corner.
    let mut fluid = Particles::block([-0.2, -0.25, -0.2], [0.2, 0.0, 0.2], pr);
    let inside = [
        Vector3::new(0.0, -0.33, 0.0),
        Vector3::new(0.34, -0.1, 0.0),
        Vector3::new(-0.33, -0.33, 0.33),
    ];
    for x in inside {
        assert!(map.sample(&Point3::from(x)).phi < 0.0);
    }
    fluid.append(Particles::at(inside.to_vec()));
    let n = fluid.len();
    let params = DfsphParams {
        particle_radius: pr,
        resort_interval: 7,
        ..DfsphParams::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Dfsph::new(params, fluid.clone(), vec![Boundary::fixed(map.clone())]);
            // The constructor already pushed the three particles out.
            let phi: Vec<f64> = sim.boundary_distance().collect();
            assert!(
                phi.iter().all(|&p| p > 0.0),
                "min Φ {:?}",
                phi.iter().copied().fold(f64::INFINITY, f64::min)
            );
            for _ in 0..40 {
                let s = sim.step();
                assert!(s.min_boundary_distance > 0.0, "{s:?}");
            }
            sim
        })
    };
    let a = run(1);
    let b = run(2);
    assert_eq!(a.particles.len(), n, "no particle is lost");
    assert!(
        a.particles
            .x
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite()))
    );
    // Re-sorting (every 7 steps here) keeps every particle exactly once.
    let mut ids = a.particles.id.clone();
    ids.sort_unstable();
    assert_eq!(ids, (0..n as u32).collect::<Vec<_>>());
    // Bit-identical for 1 and 2 threads.
    assert_eq!(a.particles.x, b.particles.x);
    assert_eq!(a.particles.v, b.particles.v);
    assert_eq!(a.particles.id, b.particles.id);
}

/// The warm starts reuse the last step's stiffness, which is a pressure (`p = κρ`, the
/// hydrostatic pressure at rest whatever the step): when the step shrinks it must not be scaled
/// up. Scaled by `(Δt_old/Δt)²`, as SPlisHSPlasH does, the warm start after a drop from 5 ms
/// to 1 ms applies 12.5 times the stiffness the settled column needs (half of it, 25 times),
/// and the column jumps: kinetic energy 0.07 → 0.44 J; without the scaling it stays at 0.08 J.
#[test]
fn a_settled_column_stays_at_rest_when_the_time_step_drops() {
    let pr = 0.025;
    let r = 4.0 * pr;
    let map = tank_map([0.2, 0.3, 0.2], r);
    let inset = 0.5 * r;
    let fluid = Particles::block(
        [-0.2 + inset, -0.3 + inset, -0.2 + inset],
        [0.2 - inset, -0.3 + inset + 0.3, 0.2 - inset],
        pr,
    );
    let params = DfsphParams {
        particle_radius: pr,
        viscosity: 0.05,
        ..DfsphParams::default()
    };
    let mut sim = Dfsph::new(params, fluid, vec![Boundary::fixed(map)]);
    let mut settled = 0.0;
    while sim.time() < 1.0 {
        settled = sim.step().kinetic_energy;
    }
    let weight = sim.mass() * sim.particles.len() as f64 * 9.81;
    sim.params.dt_range = [1e-3, 1e-3];
    let mut peak: f64 = 0.0;
    for _ in 0..10 {
        let s = sim.step();
        assert_eq!(s.dt, 1e-3);
        peak = peak.max(s.kinetic_energy);
    }
    println!("settled {settled} J, after the drop at most {peak} J (weight {weight} N)");
    // The fluid may gain no more than the energy of lifting it by 0.2 mm.
    assert!(
        peak < 2.0 * settled + 2e-4 * weight,
        "settled {settled} J, after the drop {peak} J"
    );
}

/// `max |x − c| / rms |x − c|` over the particles: √3 for a solid cube (1.57 for this 10³
/// lattice), √(5/3) ≈ 1.29 for a solid ball.
fn corner_ratio(x: &[Vector3<f64>]) -> f64 {
    let c = x.iter().sum::<Vector3<f64>>() / x.len() as f64;
    let max = x.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
    let rms = (x.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / x.len() as f64).sqrt();
    max / rms
}

#[test]
fn surface_tension_rounds_a_weightless_cube() {
    let pr = 0.01;
    let run = |gamma: f64| {
        let fluid = Particles::block([0.0; 3], [0.2; 3], pr);
        let params = DfsphParams {
            particle_radius: pr,
            gravity: [0.0; 3],
            surface_tension: gamma,
            viscosity: 0.05,
            ..DfsphParams::default()
        };
        let mut sim = Dfsph::new(params, fluid, vec![]);
        let start = corner_ratio(&sim.particles.x);
        while sim.time() < 0.4 {
            sim.step();
        }
        (start, corner_ratio(&sim.particles.x))
    };
    let (cube, without) = run(0.0);
    let (_, with) = run(2.0);
    println!(
        "corner ratio: cube {cube:.3}, after 0.4 s without tension {without:.3}, with {with:.3}"
    );
    assert!(cube > 1.5, "{cube}");
    assert!(
        without > 0.98 * cube,
        "without surface tension the cube keeps its corners: {without}"
    );
    assert!(with < 1.35, "surface tension pulls the corners in: {with}");
}

#[test]
fn an_animated_tank_carries_its_fluid_and_keeps_it_inside() {
    let pr = 0.025;
    let r = 4.0 * pr;
    let map = tank_map([0.3, 0.3, 0.3], r);
    // Galilean invariance: in a tank rising at constant speed the fluid (starting with the
    // tank's velocity) must do what it does in a static tank, shifted by the tank's motion.
    let run = |lift: f64| {
        let mut fluid = Particles::block([-0.2, -0.25, -0.2], [0.2, -0.05, 0.2], pr);
        fluid.v.fill(Vector3::new(0.0, lift, 0.0));
        let params = DfsphParams {
            particle_radius: pr,
            viscosity: 0.05,
            ..DfsphParams::default()
        };
        let mut tank = Boundary::fixed(map.clone());
        tank.linear_velocity = Vector3::new(0.0, lift, 0.0);
        let mut sim = Dfsph::new(params, fluid, vec![tank]);
        let mean_y =
            |s: &Dfsph| s.particles.x.iter().map(|x| x.y).sum::<f64>() / s.particles.len() as f64;
        let y0 = mean_y(&sim);
        while sim.time() < 0.6 {
            let s = sim.step();
            assert!(
                s.min_boundary_distance > 0.0,
                "a particle left the tank (lift {lift}): {s:?}"
            );
        }
        let c = sim.boundaries[0].translation.y;
        assert!(
            (c - lift * sim.time()).abs() < 1e-9,
            "the tank moved by v·t"
        );
        (mean_y(&sim) - y0, c)
    };
    let (fall, _) = run(0.0);
    let (moved, rise) = run(0.4);
    let carried = (moved - fall) / rise;
    println!(
        "static tank: fluid mean moved {fall:.4} m; rising tank: {moved:.4} m while it rose {rise:.4} m (ratio {carried:.3})"
    );
    assert!((carried - 1.0).abs() < 0.05, "carried ratio {carried}");
}

#[test]
fn the_kernel_lookup_tables_give_the_direct_kernels_flow() {
    // Sect. 6.7: the tables (1000 samples of W and g) change a dam break's densities and
    // paths by no more than their interpolation error, far below the solver tolerance.
    let pr = 0.025;
    let map = tank_map([0.4, 0.4, 0.3], 4.0 * pr);
    let run = |kernel_tables: bool| {
        let fluid = Particles::block([-0.35, -0.35, -0.25], [0.0, 0.1, 0.25], pr);
        let params = DfsphParams {
            particle_radius: pr,
            kernel_tables,
            ..DfsphParams::default()
        };
        let mut sim = Dfsph::new(params, fluid, vec![Boundary::fixed(map.clone())]);
        let first = sim.particles.density.clone();
        while sim.time() < 0.1 {
            sim.step();
        }
        (first, sim)
    };
    let ((rho_direct, direct), (rho_table, table)) = (run(false), run(true));
    let density_gap = rho_direct
        .iter()
        .zip(&rho_table)
        .map(|(a, b)| (a - b).abs() / 1000.0)
        .fold(0.0, f64::max);
    assert!(density_gap < 1e-5, "densities differ by {density_gap} ρ0");
    assert_eq!(direct.steps(), table.steps());
    let path_gap = direct
        .particles
        .x
        .iter()
        .zip(&table.particles.x)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    println!(
        "tables vs direct: densities {density_gap:.1e} ρ0, paths after 0.1 s {path_gap:.1e} m"
    );
    // The fluid fell about 5 cm; the tables move no particle by more than 1 % of a radius.
    assert!(path_gap < 0.01 * pr, "paths differ by {path_gap} m");
}

#[test]
fn a_particle_far_faster_than_the_cfl_step_allows_stays_in_the_tank() {
    // A particle thrown at 1e6 m/s at the wall: the CFL step falls to Δt_min = 1e-5 s, where it
    // would still fly 10 m in one step, far over the map's band (r deep) and out of the
    // projection's reach. Advection moves it at most r/2, so the projection catches it.
    let pr = 0.025;
    let half = [0.4, 0.4, 0.3];
    let map = tank_map(half, 4.0 * pr);
    let mut fluid = Particles::block([-0.3, -0.35, -0.2], [0.0, -0.1, 0.2], pr);
    let fast = fluid.len() / 2;
    fluid.v[fast] = Vector3::new(1e6, 0.0, 0.0);
    let params = DfsphParams {
        particle_radius: pr,
        ..DfsphParams::default()
    };
    let mut sim = Dfsph::new(params, fluid, vec![Boundary::fixed(map)]);
    for _ in 0..20 {
        let s = sim.step();
        assert!(s.min_boundary_distance > 0.0, "{s:?}");
        for x in &sim.particles.x {
            assert!(
                (0..3).all(|a| x[a].is_finite() && x[a].abs() < half[a]),
                "a particle left the tank: {x:?}"
            );
        }
    }
}
