//! Reproduces the moving-boundary experiments of thesis Sect. 7.6 for `docs/results/bodies.md`.
//!
//! ```text
//! cargo run --release -p seam-benches --example bodies_results -- EXPERIMENT
//! ```
//!
//! EXPERIMENT is one of
//! - `inclined` (Fig. 7.4/7.5): one particle sliding down a frictionless plane inclined by
//!   20°, with a density map and with boundary particles at spacings 0.25 r, 0.125 r and
//!   0.0625 r (the thesis' 0.2, 0.1, 0.05 for r = 0.8); prints the jitter normal to the plane
//!   and writes `docs/results/inclined-plane.png`;
//! - `rotating` (Fig. 7.6): kinetic energy of the fluid in the frictionless rotating sphere over
//!   time, density map vs boundary particles;
//! - `floating` (Fig. 7.12): the floating ball with its density doubled every 3 s: height and
//!   immersion against Archimedes per density;
//! - `scenes`: runs `water_wheels.json` and `hollow_spheres_friction.json` and summarises the
//!   bodies' motion.
//!
//! Baked maps are cached in `target/bodies-results-cache`. Markdown goes to standard output.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;
use plotters::prelude::*;
use seam_bake::scene::{BoundaryModel, Scene};
use seam_bake::simulation::Simulation;

type Res<T = ()> = Result<T, Box<dyn std::error::Error>>;

fn scenes() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes")
}

fn cache() -> PathBuf {
    PathBuf::from("target/bodies-results-cache")
}

fn prepare(scene: &Scene) -> Res<Simulation> {
    Ok(Simulation::new(scene, &scenes(), &cache(), &mut |_, _| {})?)
}

/// One particle on the inclined plane: (distance along the slope, height above it) samples,
/// and the RMS normal velocity while sliding.
/// A slide: (distance along the slope, height) per step, RMS normal velocity, boundary particles.
type Slide = (Vec<(f64, f64)>, f64, usize);

fn slide(model: BoundaryModel, spacing: Option<f64>) -> Res<Slide> {
    let angle = 20f64.to_radians();
    let (t, n) = (
        Vector3::new(angle.cos(), angle.sin(), 0.0),
        Vector3::new(-angle.sin(), angle.cos(), 0.0),
    );
    let start = t * 0.5 + n * (0.05 + 0.06);
    let json = format!(
        r#"{{
        "solver": {{ "particle_radius": 0.025, "viscosity": 0, "boundary_model": "density_map" }},
        "fluid": [ {{ "min": [{}, {}, -0.05], "max": [{}, {}, 0.05] }} ],
        "boundaries": [ {{ "geometry": {{ "box": {{ "half": [0.7, 0.05, 0.12] }} }},
            "rotation": {{ "axis": [0, 0, 1], "angle": 20 }}, "cell_size": 0.025 }} ]
    }}"#,
        start.x - 0.05,
        start.y - 0.05,
        start.x + 0.05,
        start.y + 0.05
    );
    let mut scene = Scene::from_json(&json)?;
    scene.solver.boundary_model = model;
    scene.solver.boundary_spacing = spacing;
    let mut sim = prepare(&scene)?;
    let boundary_particles = sim.boundary_particles[0];
    let mut path = Vec::new();
    let (mut sum, mut count) = (0.0, 0usize);
    while sim.solver.time() < 0.8 {
        sim.step();
        let x = sim.solver.particles.x[0];
        let v = sim.solver.particles.v[0];
        let along = x.dot(&t);
        if along < -0.6 {
            break;
        }
        path.push((0.5 - along, x.dot(&n) - 0.05));
        // After the landing bounces (they die out by 0.45 s on the map).
        if sim.solver.time() > 0.5 {
            sum += v.dot(&n).powi(2);
            count += 1;
        }
    }
    Ok((path, (sum / count.max(1) as f64).sqrt(), boundary_particles))
}

fn inclined() -> Res {
    let r = 0.1;
    let mut curves = Vec::new();
    println!(
        "| boundary | boundary particles | RMS normal velocity after 0.5 s (m/s) | height range over the last quarter of the slide (mm) |"
    );
    println!("|---|---|---|---|");
    for (name, model, spacing) in [
        ("density map (cell r/4)", BoundaryModel::DensityMap, None),
        (
            "particles, spacing 0.25 r",
            BoundaryModel::Particles,
            Some(0.25 * r),
        ),
        (
            "particles, spacing 0.125 r",
            BoundaryModel::Particles,
            Some(0.125 * r),
        ),
        (
            "particles, spacing 0.0625 r",
            BoundaryModel::Particles,
            Some(0.0625 * r),
        ),
    ] {
        let (path, rms, k) = slide(model, spacing)?;
        // Samples after 0.5 s: the path has one entry per step; take the slide's last part.
        let after: Vec<f64> = path.iter().skip(path.len() * 3 / 4).map(|p| p.1).collect();
        let (lo, hi) = after
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        println!("| {name} | {k} | {rms:.2e} | {:.2} |", (hi - lo) * 1e3);
        curves.push((name, path));
    }
    let out = "docs/results/inclined-plane.png";
    let root = BitMapBackend::new(out, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "One particle sliding down a 20° plane (r = 0.1 m)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0f64..1.1, 0.0f64..0.07)?;
    chart
        .configure_mesh()
        .x_desc("distance slid (m)")
        .y_desc("height of the particle centre above the plane (m)")
        .draw()?;
    for ((name, path), color) in curves.iter().zip([BLACK, RED, BLUE, GREEN]) {
        chart
            .draw_series(LineSeries::new(path.iter().copied(), color.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    println!("\nplot: {out}");
    Ok(())
}

fn rotating() -> Res {
    println!(
        "| t (s) | kinetic energy inside the sphere, density map (J) | the same, boundary particles (J) |"
    );
    println!("|---|---|---|");
    let mut runs = Vec::new();
    let mut lowest = Vec::new();
    for model in [BoundaryModel::DensityMap, BoundaryModel::Particles] {
        let mut scene = Scene::load(scenes().join("rotating_sphere.json"))?;
        scene.solver.boundary_model = model;
        let mut sim = prepare(&scene)?;
        let mut samples = Vec::new();
        let mut next = 0.5;
        let mut min_phi = f64::INFINITY;
        while sim.solver.time() < scene.output.until {
            min_phi = min_phi.min(sim.step().min_boundary_distance);
            if sim.solver.time() >= next {
                // Inside the sphere only: a particle that slipped through a sampled wall
                // falls freely and would dominate the sum.
                let s = &sim.solver;
                let (mut e, mut out) = (0.0, 0);
                for (x, v) in s.particles.x.iter().zip(&s.particles.v) {
                    if x.norm() < 0.5 {
                        e += 0.5 * s.mass() * v.norm_squared();
                    } else {
                        out += 1;
                    }
                }
                samples.push((next, e, out));
                next += 0.5;
            }
        }
        runs.push(samples);
        lowest.push(min_phi);
    }
    for (a, b) in runs[0].iter().zip(&runs[1]) {
        println!(
            "| {:.1} | {:.3e} | {:.3e} ({} escaped) |",
            a.0, a.1, b.1, b.2
        );
    }
    println!(
        "\nSmallest Φ at a particle over the run (the sphere's map; for boundary particles measured only): density map {:.4} m, boundary particles {:.4} m.",
        lowest[0], lowest[1]
    );
    Ok(())
}

fn floating() -> Res {
    let scene = Scene::load(scenes().join("floating_ball.json"))?;
    let mut sim = prepare(&scene)?;
    let radius = match scene.boundaries.get(1).map(|b| &b.geometry) {
        Some(seam_bake::scene::Geometry::Sphere { radius }) => *radius,
        _ => return Err("floating_ball.json: the second boundary is not a sphere".into()),
    };
    // The map's buffer: the fluid sees the ball as a sphere of R + r/2 (docs/results/bodies.md).
    let effective = radius + 2.0 * scene.solver.particle_radius;
    println!(
        "| ball density | centre height (m) | immersion of the R + r/2 sphere below the hydrostatic level (m) | Archimedes for it (m) | error | immersion below the top layer + r_p (m) | gap below the ball (m) | gap above the floor (m) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut window = Window::default();
    let mut period = 0;
    let densities = [100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0];
    while sim.solver.time() < scene.output.until {
        sim.step();
        let t = sim.solver.time();
        let p = (t / 3.0).floor() as usize;
        if p != period {
            report(densities[period.min(5)], &window, radius, effective);
            window = Window::default();
            period = p;
        }
        if t - 3.0 * p as f64 > 2.0 {
            let ball = sim.solver.bodies[0].position;
            let top = top_layer(&sim, &ball, effective);
            let far = |x: &Vector3<f64>| (x.x - ball.x).hypot(x.z - ball.z) > effective + 0.1;
            if let Some(level) = sim.solver.hydrostatic_level(far) {
                window.height += ball.y;
                window.immersion += level - (ball.y - effective);
                window.top_immersion += top - (ball.y - effective);
                let (below, floor) = gaps(&sim, &ball, radius);
                window.gap_below += below;
                window.gap_floor += floor;
                window.samples += 1;
            }
        }
    }
    // The last step may already have closed the last period.
    if window.samples > 0 {
        report(densities[period.min(5)], &window, radius, effective);
    }
    Ok(())
}

/// Sums over the last second of one density period.
#[derive(Default)]
struct Window {
    height: f64,
    immersion: f64,
    top_immersion: f64,
    gap_below: f64,
    gap_floor: f64,
    samples: usize,
}

/// Distance between a boundary's surface and the fluid's nearest particle centres: the mean of
/// the 20 nearest centres below the ball's centre, and of the bottom layer (within r_p of the
/// lowest centre) away from the ball. The map's buffer keeps particles farther out where the
/// pressure is low, so the two differ.
fn gaps(sim: &Simulation, ball: &Vector3<f64>, radius: f64) -> (f64, f64) {
    let x = &sim.solver.particles.x;
    let mut below: Vec<f64> = x
        .iter()
        .filter(|x| x.y < ball.y - 0.05)
        .map(|x| (x - ball).norm() - radius)
        .collect();
    below.sort_by(f64::total_cmp);
    let k = below.len().min(20);
    let below = below[..k].iter().sum::<f64>() / k.max(1) as f64;
    let far: Vec<f64> = x
        .iter()
        .filter(|x| (x.x - ball.x).hypot(x.z - ball.z) > radius + 0.1)
        .map(|x| x.y)
        .collect();
    let lowest = far.iter().copied().fold(f64::INFINITY, f64::min);
    let rp = sim.solver.params.particle_radius;
    let layer: Vec<f64> = far.iter().copied().filter(|&y| y < lowest + rp).collect();
    let floor = layer.iter().sum::<f64>() / layer.len().max(1) as f64;
    (below, floor)
}

/// The top layer of particle centres away from the ball, plus r_p: where the particles end
/// (the under-dense layer of SPH's free surface, about r_p below the hydrostatic level).
fn top_layer(sim: &Simulation, ball: &Vector3<f64>, radius: f64) -> f64 {
    let rp = sim.solver.params.particle_radius;
    let far: Vec<f64> = sim
        .solver
        .particles
        .x
        .iter()
        .filter(|x| (x.x - ball.x).hypot(x.z - ball.z) > radius + 0.1)
        .map(|x| x.y)
        .collect();
    let top = far.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let layer: Vec<f64> = far.iter().copied().filter(|&y| y > top - rp).collect();
    layer.iter().sum::<f64>() / layer.len().max(1) as f64 + rp
}

fn report(density: f64, w: &Window, ball: f64, radius: f64) {
    if w.samples == 0 {
        println!("| {density} | no hydrostatic level found in the last second | | | | | | |");
        return;
    }
    let s = density / 1000.0 * (ball / radius).powi(3);
    let n = w.samples as f64;
    let (depth, top) = (w.immersion / n, w.top_immersion / n);
    // A sunk ball has no depth: dashes.
    let (depth, expected, error, top) = if s < 1.0 {
        let (mut lo, mut hi) = (0.0, 2.0 * radius);
        for _ in 0..100 {
            let h = 0.5 * (lo + hi);
            if h * h * (3.0 * radius - h) < 4.0 * s * radius.powi(3) {
                lo = h;
            } else {
                hi = h;
            }
        }
        let e = 0.5 * (lo + hi);
        (
            format!("{depth:.4}"),
            format!("{e:.4}"),
            format!("{:+.1} %", 100.0 * (depth - e) / e),
            format!("{top:.4}"),
        )
    } else {
        ("–".into(), "sinks".into(), "–".into(), "–".into())
    };
    println!(
        "| {density} | {:.4} | {depth} | {expected} | {error} | {top} | {:.4} | {:.4} |",
        w.height / n,
        w.gap_below / n,
        w.gap_floor / n
    );
}

fn run_scene(name: &str) -> Res {
    let scene = Scene::load(scenes().join(name))?;
    let mut sim = prepare(&scene)?;
    let start = Instant::now();
    let mut steps = 0;
    let mut min_phi = f64::INFINITY;
    let report = |sim: &Simulation| {
        let mut cells = Vec::new();
        for (i, b) in sim.solver.boundaries.iter().enumerate() {
            if let Some(body) = sim.solver.body_of(i) {
                let mut l = 0.0;
                // Fluid angular momentum about the body's axis along z (rolling spheres, wheels).
                for (x, v) in sim.solver.particles.x.iter().zip(&sim.solver.particles.v) {
                    let d = x - body.position;
                    if d.norm() < 0.3 {
                        l += sim.solver.mass() * (d.x * v.y - d.y * v.x);
                    }
                }
                cells.push(format!(
                    "b{i}: x {:.3} ω_z {:.2} µ {} L_fluid {:.3}",
                    body.position.x, body.angular_velocity.z, b.friction, l
                ));
            }
        }
        println!("| {:.1} | {} |", sim.solver.time(), cells.join("; "));
    };
    println!("\n{name}\n\n| t (s) | bodies |\n|---|---|");
    let mut next = 0.5;
    while sim.solver.time() < scene.output.until {
        let s = sim.step();
        steps += 1;
        min_phi = min_phi.min(s.min_boundary_distance);
        if sim.solver.time() >= next {
            report(&sim);
            next += 0.5;
        }
    }
    println!(
        "\n{} particles, {steps} steps, {:.1} s wall, smallest Φ at a particle {min_phi:.4} m",
        sim.solver.particles.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> Res {
    seam_benches::register_plot_font()?;
    let what = std::env::args().nth(1).unwrap_or_else(|| "inclined".into());
    std::fs::create_dir_all(Path::new("docs/results"))?;
    match what.as_str() {
        "inclined" => inclined(),
        "rotating" => rotating(),
        "floating" => floating(),
        "scenes" => {
            run_scene("water_wheels.json")?;
            run_scene("hollow_spheres_friction.json")
        }
        other => Err(format!(
            "unknown experiment {other}: inclined | rotating | floating | scenes"
        )
        .into()),
    }
}
