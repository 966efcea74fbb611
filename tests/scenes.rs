//! The scenes of `assets/scenes/` run without a particle ever entering a boundary (Φ > 0 at
//! every particle after every step), without losing or corrupting particles, and no particle
//! path crosses out of the kept cells of a density map where the boundary matters: every few
//! steps, each particle that a map reports outside its kept cells lies at least 2r from that
//! boundary by the exact distance of the geometry the map was baked from (the culling keeps
//! every cell that reaches below Φ = 2r). Inside the kept cells the exact distance also
//! bounds how far the map's interpolation error lets a particle into the true geometry:
//! less than r_p/4 (measured: 3.3 mm = 0.13 r_p into a thin part of the dragon in the
//! obstacle scene, whose maps this test bakes at cells of r instead of r/2; every other scene
//! keeps its particles on the fluid side of the exact surface, by at least 3.9 mm; both
//! measured with the advected boundary prediction, the default until 2026-12-20).
//!
//! The boundary maps are baked with cells of size r instead of the scenes' r/2 to keep the
//! test fast; the solver and the scenes are otherwise as shipped.

use std::path::{Path, PathBuf};

use seam_bake::scene::{Geometry, Scene};
use seam_bake::simulation::Simulation;

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes")
}

/// Runs `name` for `until` simulated seconds; returns the particle count.
fn run(name: &str, until: f64, cache: &Path) -> usize {
    run_scene(name, until, cache, true).solver.particles.len()
}

/// Runs `name` for `until` simulated seconds, checking every step; returns the simulation.
/// With `coarse`, maps are baked with cells of size r.
fn run_scene(name: &str, until: f64, cache: &Path, coarse: bool) -> Simulation {
    let mut scene = Scene::load(scenes_dir().join(name)).expect("scene");
    let r = scene.support_radius();
    for b in scene.boundaries.iter_mut().filter(|_| coarse) {
        b.cell_size = Some(r);
    }
    let mut sim = Simulation::new(&scene, &scenes_dir(), cache, &mut |_, _| {}).expect("prepare");
    let n = sim.solver.particles.len();
    let (mut steps, mut min_phi) = (0, f64::INFINITY);
    let (mut checked, mut deepest) = (0usize, f64::INFINITY);
    while sim.solver.time() < until {
        let s = sim.step();
        steps += 1;
        if steps % 5 == 0 {
            let (outside, exact_min) = check_culling(name, &scene, &sim);
            checked += outside;
            deepest = deepest.min(exact_min);
        }
        min_phi = min_phi.min(s.min_boundary_distance);
        assert!(
            s.min_boundary_distance > 0.0,
            "{name}: a particle entered a boundary at t = {}: {s:?}",
            sim.solver.time()
        );
        assert!(
            sim.solver
                .particles
                .x
                .iter()
                .all(|x| x.iter().all(|v| v.is_finite())),
            "{name}: non-finite position at t = {}",
            sim.solver.time()
        );
    }
    assert_eq!(sim.solver.particles.len(), n);
    // The fluid reached the far wall: something actually happened.
    let reach = sim
        .solver
        .particles
        .x
        .iter()
        .map(|x| x.x)
        .fold(f64::MIN, f64::max);
    println!(
        "{name}: {n} particles, {steps} steps, min Φ {min_phi:.4}, front at x = {reach:.2}, \
         {checked} particle positions outside kept cells checked against the exact distance, \
         smallest exact distance in kept cells {deepest:.2e}"
    );
    sim
}

/// Checks every particle against every boundary with an exact distance: outside the kept
/// cells it must be at least 2r (support radius r) away; inside them, on the fluid's side.
/// Hollow bodies (inverted and dynamic) are left out: fluid also lies beyond their wall, at
/// Φ < −wall, where their maps keep no cells by design. Returns how many (particle,
/// boundary) pairs lay outside the kept cells, and the smallest exact distance of a particle
/// inside them.
fn check_culling(name: &str, scene: &Scene, sim: &Simulation) -> (usize, f64) {
    let r = scene.support_radius();
    let rp = scene.solver.particle_radius;
    let (mut outside, mut smallest) = (0, f64::INFINITY);
    for (i, b) in sim.solver.boundaries.iter().enumerate() {
        let spec = &scene.boundaries[i];
        if spec.invert && spec.motion.dynamic_wall(0.0).is_some() {
            continue;
        }
        let map = b.map.get();
        for x in &sim.solver.particles.x {
            let Some(exact) = sim.exact_distance(i, x) else {
                continue;
            };
            let sample = map.sample_rigid(&nalgebra::Point3::from(*x), &b.rotation, &b.translation);
            if sample.in_band {
                smallest = smallest.min(exact);
                assert!(
                    exact > -0.25 * rp,
                    "{name}: a particle at {x:?} is inside boundaries[{i}] by the exact \
                     distance {exact:.3e} (map Φ {:.3e}) at t = {}",
                    sample.phi,
                    sim.solver.time()
                );
            } else {
                outside += 1;
                assert!(
                    exact >= 2.0 * r * (1.0 - 1e-9),
                    "{name}: a particle at {x:?}, {exact:.4} from boundaries[{i}] (< 2r = {}), \
                     lies outside the map's kept cells at t = {}",
                    2.0 * r,
                    sim.solver.time()
                );
            }
        }
    }
    (outside, smallest)
}

#[test]
fn water_wheels_turn_on_their_hinges() {
    let cache = tempfile::tempdir().unwrap();
    let sim = run_scene("water_wheels.json", 1.2, cache.path(), true);
    let first = sim.solver.body_of(1).expect("the first wheel");
    // The angle turned about z (the hinge axis): q = (cos θ/2, 0, 0, sin θ/2).
    let q = first.rotation.quaternion();
    let angle = 2.0 * q.k.atan2(q.w);
    println!(
        "first wheel: turned {:.1}°, ω = {:?}",
        angle.to_degrees(),
        first.angular_velocity.as_slice()
    );
    // The flow turns the wheel, on its hinge. Neither the sense nor the angular velocity at
    // one instant is asserted: at this resolution (paddles 0.06 m, thinner than r = 0.08 m, and
    // the test's coarse maps) both change with perturbations of a part in 10⁵ — viscosity 0.01
    // vs 0.0100001 gave +22.4° (ω_z = +0.98 rad/s) and −43.0° (ω_z = −0.09 rad/s) at t = 1.2 s
    // (with the advected boundary prediction, the default until 2026-12-20).
    assert!(
        angle.abs() > 5f64.to_radians(),
        "turned {:.1}°",
        angle.to_degrees()
    );
    assert!(q.i.abs() < 1e-9 && q.j.abs() < 1e-9, "{q:?}");
    assert!(first.angular_velocity.x.abs() < 1e-9 && first.angular_velocity.y.abs() < 1e-9);
    // Its centre of mass (on the axis up to the grid integration's error) stays there.
    assert!((first.position - nalgebra::Vector3::new(-0.2, 0.23, 0.0)).norm() < 2e-3);
}

#[test]
fn hollow_spheres_roll_down_the_slope_with_their_fluid_inside() {
    let cache = tempfile::tempdir().unwrap();
    let scene = Scene::load(scenes_dir().join("hollow_spheres_friction.json")).unwrap();
    let start: Vec<f64> = scene.boundaries[1..]
        .iter()
        .map(|b| b.translation[0])
        .collect();
    // Cells of r, like the other scene tests. (Until the contacts knew the walls' thickness,
    // this blew up at t = 0.46 s: at cells of r the map's kept cells reach past a shell's
    // outer surface, where Φ ≈ −wall, and a neighbouring sphere's contact points there read as
    // 0.12 m deep inside it; the two spheres flew apart at 2.6 m/s.)
    let sim = run_scene("hollow_spheres_friction.json", 1.0, cache.path(), true);
    for (k, x0) in start.iter().enumerate() {
        let body = sim.solver.body_of(k + 1).expect("a sphere");
        println!(
            "sphere {k}: x {x0:.3} → {:.3}, ω_z {:.2}",
            body.position.x, body.angular_velocity.z
        );
        // Down the slope (+x), rolling (clockwise about z), resting on the floor's surface.
        assert!(
            body.position.x > x0 + 0.05,
            "sphere {k} at {:?}",
            body.position
        );
        assert!(
            body.angular_velocity.z < -0.2,
            "sphere {k}: ω {:?}",
            body.angular_velocity
        );
        // Every particle is still inside its sphere.
    }
    // The fluid's angular momentum about its sphere's centre (z, velocities relative to the
    // centre's): friction makes it follow
    // the rolling (Fig. 7.11), without friction it stays at the bottom.
    let m = sim.solver.mass();
    let l: Vec<f64> = (1..4)
        .map(|b| {
            let body = sim.solver.body_of(b).expect("a sphere");
            let (c, vc) = (body.position, body.linear_velocity);
            sim.solver
                .particles
                .x
                .iter()
                .zip(&sim.solver.particles.v)
                .filter(|(x, _)| (*x - c).norm() < 0.2)
                .map(|(x, v)| m * ((x.x - c.x) * (v.y - vc.y) - (x.y - c.y) * (v.x - vc.x)))
                .sum()
        })
        .collect();
    println!(
        "fluid angular momentum about each centre: µ = 0: {:.4}, 250: {:.4}, 500: {:.4}",
        l[0], l[1], l[2]
    );
    // With friction the fluid follows the rolling more than without (its rotation is the
    // sphere's sense, ω_z < 0). Between µ = 250 and 500 the order is not asserted: the two
    // differ by less than the run-to-run spread of this short, coarse scene (the controlled
    // friction experiment is `--test bodies friction`).
    assert!(
        l[1] < l[0] && l[2] < l[0],
        "with friction, more rotation with the sphere: {l:?}"
    );
    for x in &sim.solver.particles.x {
        let inside = (1..4).any(|b| {
            let body = sim.solver.body_of(b).expect("a sphere");
            (x - body.position).norm() < 0.2
        });
        assert!(inside, "a particle escaped: {x:?}");
    }
}

#[test]
fn body_scenes_keep_particles_out_of_every_boundary() {
    let cache = tempfile::tempdir().unwrap();
    for (name, until) in [
        ("floating_ball.json", 0.6),
        ("rotating_sphere.json", 0.6),
        ("inclined_plane.json", 0.5),
    ] {
        run(name, until, cache.path());
    }
}

#[test]
fn dam_break_never_enters_the_tank() {
    let cache = tempfile::tempdir().unwrap();
    assert_eq!(run("dam_break.json", 1.0, cache.path()), 6859);
}

#[test]
fn double_dam_break_never_enters_the_tank() {
    let cache = tempfile::tempdir().unwrap();
    assert_eq!(run("double_dam_break.json", 0.8, cache.path()), 2 * 6859);
}

#[test]
fn obstacle_scene_never_enters_the_dragon_or_the_tank() {
    let scene = Scene::load(scenes_dir().join("obstacle.json")).unwrap();
    let Some(Geometry::Mesh { path, .. }) = scene.boundaries.get(1).map(|b| &b.geometry) else {
        panic!("the obstacle scene's second boundary is the dragon mesh");
    };
    if !scenes_dir().join(path).is_file() {
        eprintln!(
            "notice: {} is absent; skipping the obstacle scene",
            path.display()
        );
        return;
    }
    let cache = tempfile::tempdir().unwrap();
    run("obstacle.json", 1.2, cache.path());
}

#[test]
fn every_shipped_scene_parses() {
    for entry in std::fs::read_dir(scenes_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

/// A tank with a ball fixed in it, and a fluid block that fills the ball's place.
fn overlapping_scene(inside: &str) -> Scene {
    Scene::from_json(&format!(
        r#"{{
        "solver": {{ "particle_radius": 0.025 }},
        "fluid": [ {{ "min": [-0.35, -0.38, -0.35], "max": [0.35, 0.1, 0.35], "inside": "{inside}" }} ],
        "boundaries": [
            {{ "geometry": {{ "box": {{ "half": [0.4, 0.4, 0.4] }} }}, "invert": true, "cell_size": 0.1 }},
            {{ "geometry": {{ "sphere": {{ "radius": 0.15 }} }}, "translation": [0.0, -0.1, 0.0], "cell_size": 0.1 }}
        ]
    }}"#
    ))
    .expect("scene")
}

#[test]
fn particles_that_start_inside_a_solid_are_pushed_out_and_never_lost() {
    let cache = tempfile::tempdir().unwrap();
    let centre = nalgebra::Vector3::new(0.0, -0.1, 0.0);
    let lattice =
        seam_runtime::dfsph::Particles::lattice([-0.35, -0.38, -0.35], [0.35, 0.1, 0.35], 0.025);
    // Independently: the lattice points inside the ball.
    let inside = lattice
        .x
        .iter()
        .filter(|x| (*x - centre).norm() < 0.15)
        .count();
    assert!(inside > 100, "{inside}");

    let removed = Simulation::new(
        &overlapping_scene("remove"),
        &scenes_dir(),
        cache.path(),
        &mut |_, _| {},
    )
    .expect("prepare");
    assert_eq!(removed.removed_particles, inside);
    assert_eq!(removed.solver.particles.len(), lattice.len() - inside);

    let mut sim = Simulation::new(
        &overlapping_scene("push_out"),
        &scenes_dir(),
        cache.path(),
        &mut |_, _| {},
    )
    .expect("prepare");
    assert_eq!((sim.pushed_particles, sim.removed_particles), (inside, 0));
    assert_eq!(sim.solver.particles.len(), lattice.len());
    // Set-up pushed them out and relaxed the doubled layer: every particle is outside the
    // ball by its exact distance, none coincide, and the density is near rest everywhere.
    let p = &sim.solver.particles;
    assert!(p.x.iter().all(|x| (x - centre).norm() > 0.15));
    let rho0 = 1000.0;
    let worst = p
        .density
        .iter()
        .map(|r| (r - rho0) / rho0)
        .fold(0.0, f64::max);
    assert!(worst <= 0.01, "largest density error after set-up {worst}");
    let closest = (0..p.len())
        .flat_map(|i| (i + 1..p.len()).map(move |j| (i, j)))
        .map(|(i, j)| (p.x[i] - p.x[j]).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(closest > 0.2 * 0.025, "two particles start {closest} apart");
    // Without the relaxation the first steps blow the layer apart (measured: 4e12 m/s).
    let mut peak = 0.0f64;
    while sim.solver.time() < 0.3 {
        let s = sim.step();
        assert!(s.min_boundary_distance > 0.0, "entered a boundary: {s:?}");
        let vmax = sim
            .solver
            .particles
            .v
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        assert!(vmax.is_finite());
        peak = peak.max(vmax);
    }
    assert_eq!(sim.solver.particles.len(), lattice.len());
    println!("{inside} particles pushed out; peak speed {peak:.2} m/s in 0.3 s");
    // Free fall over the block's height would give about 2.2 m/s.
    assert!(peak < 5.0, "peak speed {peak} m/s");
}
