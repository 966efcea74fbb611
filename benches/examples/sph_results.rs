//! Reproduces the DFSPH experiments of thesis chapter 6 for `docs/results/sph.md`.
//!
//! ```text
//! cargo run --release -p seam-benches --example sph_results -- EXPERIMENT [SCENE] [SECONDS]
//! ```
//!
//! EXPERIMENT is `table61` (average solver iterations at fixed Δt = 4, 2, 1, 0.5 ms, with the
//! divergence solver and warm starts on, the divergence solver off, and the warm starts off;
//! thesis Table 6.1) or `breakdown` (time per step split as in Table 6.3, adaptive Δt).
//! SCENE defaults to `assets/scenes/dam_break.json`, SECONDS (simulated) to 1. The density
//! tolerance is the thesis' 0.01 % for `table61`. Baked boundary maps are cached in
//! `target/sph-results-cache`. Markdown goes to standard output.

use std::path::{Path, PathBuf};
use std::time::Instant;

use seam_bake::scene::Scene;
use seam_bake::simulation::Simulation;

type Res<T = ()> = Result<T, Box<dyn std::error::Error>>;

struct Outcome {
    steps: usize,
    density_iterations: f64,
    divergence_iterations: f64,
    max_avg_density_error: f64,
    wall: f64,
    stable: bool,
    timings: [f64; 5],
}

fn simulate(scene: &Scene, dir: &Path, seconds: f64) -> Res<Outcome> {
    let cache = PathBuf::from("target/sph-results-cache");
    let mut sim = Simulation::new(scene, dir, &cache, &mut |_, _| {})?;
    let n = sim.solver.particles.len();
    let (mut steps, mut it_d, mut it_v, mut err) = (0usize, 0usize, 0usize, 0.0f64);
    let mut timings = [0.0; 5];
    let start = Instant::now();
    let mut stable = true;
    while sim.solver.time() < seconds - 1e-9 {
        let s = sim.step();
        steps += 1;
        it_d += s.density_iterations;
        it_v += s.divergence_iterations;
        err = err.max(s.avg_density_error);
        let t = s.timings;
        for (a, b) in timings.iter_mut().zip([
            t.neighborhood,
            t.boundary + t.factors,
            t.non_pressure,
            t.density_solver,
            t.divergence_solver,
        ]) {
            *a += b;
        }
        let finite = sim
            .solver
            .particles
            .x
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite()));
        if !finite || s.min_boundary_distance <= 0.0 || s.avg_density_error > 0.1 {
            stable = false;
            break;
        }
    }
    let _ = n;
    Ok(Outcome {
        steps,
        density_iterations: it_d as f64 / steps.max(1) as f64,
        divergence_iterations: it_v as f64 / steps.max(1) as f64,
        max_avg_density_error: err,
        wall: start.elapsed().as_secs_f64(),
        stable,
        timings: timings.map(|t| t / steps.max(1) as f64),
    })
}

fn table61(scene: &Scene, dir: &Path, seconds: f64) -> Res {
    let n = scene.particles().len();
    println!(
        "Table 6.1 for DFSPH: {n} particles (r_p = {} m), {seconds} s simulated, density tolerance \
         0.01 %, divergence tolerance 0.1 %, {} threads.\n",
        scene.solver.particle_radius,
        rayon::current_num_threads()
    );
    println!(
        "| Δt (ms) | variant | iterations (cd/df) | steps | worst avg. density error | wall (s) |"
    );
    println!("|---|---|---|---|---|---|");
    for dt in [4e-3, 2e-3, 1e-3, 0.5e-3] {
        for (name, divergence, warm) in [
            ("DFSPH", true, true),
            ("divergence solver off", false, true),
            ("warm starts off", true, false),
        ] {
            let mut s = scene.clone();
            s.solver.dt_min = dt;
            s.solver.dt_max = dt;
            s.solver.density_tolerance = 1e-4;
            s.solver.divergence_tolerance = 1e-3;
            s.solver.divergence_solver = divergence;
            s.solver.warm_start = warm;
            let o = simulate(&s, dir, seconds)?;
            println!(
                "| {} | {name} | {:.2}/{:.2} | {}{} | {:.4} % | {:.1} |",
                dt * 1e3,
                o.density_iterations,
                o.divergence_iterations,
                o.steps,
                if o.stable { "" } else { " (unstable, stopped)" },
                o.max_avg_density_error * 100.0,
                o.wall
            );
        }
    }
    Ok(())
}

fn breakdown(scene: &Scene, dir: &Path, seconds: f64) -> Res {
    let n = scene.particles().len();
    let o = simulate(scene, dir, seconds)?;
    let t = o.timings;
    let total: f64 = t.iter().sum();
    println!(
        "Step breakdown (Table 6.3): {n} particles, adaptive Δt, {} steps over {seconds} s, {} threads; \
         {:.2}/{:.2} iterations; {:.0} particle-steps/s.\n",
        o.steps,
        rayon::current_num_threads(),
        o.density_iterations,
        o.divergence_iterations,
        (n * o.steps) as f64 / o.wall
    );
    println!(
        "| neighbourhood search | α (and boundary lookups) | non-pressure | constant density | divergence-free | total |"
    );
    println!("|---|---|---|---|---|---|");
    println!(
        "| {:.2} ms ({:.0} %) | {:.2} ms ({:.0} %) | {:.2} ms ({:.0} %) | {:.2} ms ({:.0} %) | {:.2} ms ({:.0} %) | {:.2} ms |",
        t[0] * 1e3,
        100.0 * t[0] / total,
        t[1] * 1e3,
        100.0 * t[1] / total,
        t[2] * 1e3,
        100.0 * t[2] / total,
        t[3] * 1e3,
        100.0 * t[3] / total,
        t[4] * 1e3,
        100.0 * t[4] / total,
        total * 1e3
    );
    Ok(())
}

fn main() -> Res {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map(String::as_str).unwrap_or("table61");
    let path = PathBuf::from(
        args.get(2)
            .map(String::as_str)
            .unwrap_or("assets/scenes/dam_break.json"),
    );
    let seconds: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let scene = Scene::load(&path)?;
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    match what {
        "table61" => table61(&scene, &dir, seconds),
        "breakdown" => breakdown(&scene, &dir, seconds),
        other => Err(format!("unknown experiment {other}: table61 or breakdown").into()),
    }
}
