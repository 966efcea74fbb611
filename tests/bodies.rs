//! Moving boundaries (thesis Sect. 7.5–7.6): two-way coupling with rigid bodies, friction,
//! and the particle-sampled boundaries of Akinci et al. 2012 as the baseline. Every scene is
//! built from JSON through the same path `seam run` takes.

use std::path::PathBuf;

use nalgebra::Vector3;
use seam_bake::scene::Scene;
use seam_bake::simulation::Simulation;

fn simulate(json: &str, cache: &tempfile::TempDir) -> Simulation {
    let scene = Scene::from_json(json).expect("scene");
    Simulation::new(&scene, cache.path(), cache.path(), &mut |_, _| {}).expect("prepare")
}

/// Linear momentum of fluid and bodies, and angular momentum about the origin.
fn momenta(sim: &Simulation) -> (Vector3<f64>, Vector3<f64>) {
    let s = &sim.solver;
    let m = s.mass();
    let mut p = Vector3::zeros();
    let mut l = Vector3::zeros();
    for (x, v) in s.particles.x.iter().zip(&s.particles.v) {
        p += v * m;
        l += x.cross(&(v * m));
    }
    for b in &s.bodies {
        p += b.momentum();
        l += b.angular_momentum(&Vector3::zeros());
    }
    (p, l)
}

#[test]
fn fluid_and_a_free_body_conserve_momentum_without_gravity() {
    // A block of fluid thrown at a free, frictional box; nothing else in the world. Also a box
    // lighter than the fluid (density 200): the friction exchange once pumped energy into such
    // a body until the run blew up (kinetic energy 13 J -> 2.9e3 J at density 400).
    for density in [1000, 200] {
        let json = r#"{
            "solver": { "particle_radius": 0.025, "gravity": [0, 0, 0], "viscosity": 0 },
            "fluid": [ { "min": [-0.45, -0.1, -0.1], "max": [-0.2, 0.15, 0.15], "velocity": [2, 0.3, 0] } ],
            "boundaries": [ {
                "geometry": { "box": { "half": [0.1, 0.15, 0.15] } },
                "translation": [0.0, 0.05, 0.03],
                "rotation": { "axis": [0, 0, 1], "angle": 20 },
                "friction": 200,
                "cell_size": 0.05,
                "motion": { "dynamic": { "density": DENSITY } }
            } ]
        }"#
        .replace("DENSITY", &density.to_string());
        let cache = tempfile::tempdir().unwrap();
        let mut sim = simulate(&json, &cache);
        let (p0, l0) = momenta(&sim);
        let body_energy = |sim: &Simulation| {
            let b = &sim.solver.bodies[0];
            0.5 * b.mass_properties.mass * b.linear_velocity.norm_squared()
        };
        let mut hit = 0.0f64;
        let mut e0 = None;
        for _ in 0..150 {
            let s = sim.step();
            assert_eq!(s.projected, 0, "a projection would inject momentum");
            hit = hit.max(sim.solver.bodies[0].fluid_impulse.norm());
            // Without gravity nothing adds energy: the fluid's and the body's translation
            // stay below the fluid's initial kinetic energy (plus the solver's small error).
            let e = s.kinetic_energy + body_energy(&sim);
            let e0 = *e0.get_or_insert(s.kinetic_energy.max(e));
            assert!(
                e < 1.05 * e0,
                "density {density}: kinetic energy {e} J from {e0} J"
            );
        }
        let (p1, l1) = momenta(&sim);
        let body = &sim.solver.bodies[0];
        println!(
            "density {density}: P {p0:?} → {p1:?}; L {l0:?} → {l1:?}; body v {:?} ω {:?}; largest impulse per step {hit:.3e}",
            body.linear_velocity, body.angular_velocity
        );
        // The body was hit hard: it moves and turns.
        assert!(body.linear_velocity.x > 0.05 * p0.x / (body.mass_properties.mass + 1.0));
        assert!(body.angular_velocity.norm() > 1e-3);
        // Exchanged exactly: only rounding remains.
        assert!((p1 - p0).norm() < 1e-9 * p0.norm(), "{p0} → {p1}");
        assert!(
            (l1 - l0).norm() < 1e-9 * (l0.norm() + p0.norm()),
            "{l0} → {l1}"
        );
    }
}

/// Immersion depth of a sphere of radius `r` floating with density ratio `s` (< 1): the cap
/// height `h` with `π h² (3r − h) / 3 = s · 4/3 π r³`, by bisection.
fn archimedes_depth(r: f64, s: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 2.0 * r);
    for _ in 0..100 {
        let h = 0.5 * (lo + hi);
        if h * h * (3.0 * r - h) < 4.0 * s * r.powi(3) {
            lo = h;
        } else {
            hi = h;
        }
    }
    0.5 * (lo + hi)
}

/// A ball of radius 0.12 m (the shipped Fig. 7.12 scene's is 0.3 m) at one density and
/// particle radius `rp`, with the given `"boundary_prediction"`.
///
/// The density map's basis density γ = ρ0 (1 − Φ/r) reaches r into the fluid (Eq. 7.6): for
/// the fluid, a wall's surface lies r/2 out (∫₀^r γ = ρ0 r/2), so the ball displaces like a
/// sphere of radius R + r/2. Returns that sphere's immersion depth (the hydrostatic level away
/// from the ball, [`seam_runtime::dfsph::Dfsph::hydrostatic_level`], minus the sphere's lowest
/// point) averaged over the last second, its Archimedes depth for the ball's mass, and the
/// ball's final height.
fn floating_ball(
    density: f64,
    until: f64,
    rp: f64,
    prediction: &str,
    cache: &tempfile::TempDir,
) -> (f64, f64, f64) {
    let radius = 0.12;
    let json = format!(
        r#"{{
        "solver": {{ "particle_radius": {rp}, "viscosity": 0.05,
                     "boundary_prediction": "{prediction}" }},
        "fluid": [ {{ "min": [-0.38, 0.02, -0.38], "max": [0.38, 0.38, 0.38] }} ],
        "boundaries": [
            {{ "geometry": {{ "box": {{ "half": [0.4, 0.4, 0.4] }} }}, "translation": [0, 0.4, 0],
               "invert": true, "cell_size": {tank_cell} }},
            {{ "geometry": {{ "sphere": {{ "radius": {radius} }} }}, "translation": [0, 0.4, 0],
               "cell_size": {cell}, "motion": {{ "dynamic": {{ "density": {density} }} }} }}
        ]
    }}"#,
        cell = 2.0 * rp,
        tank_cell = 4.0 * rp
    );
    let mut sim = simulate(&json, cache);
    let effective = radius + 2.0 * rp;
    let mut depths = Vec::new();
    while sim.solver.time() < until {
        let s = sim.step();
        assert!(s.kinetic_energy.is_finite() && s.min_boundary_distance > 0.0);
        if sim.solver.time() > until - 1.0 {
            let ball = sim.solver.bodies[0].position;
            // Depth from the hydrostatic level away from the ball (where the pressure profile
            // reaches zero), the level Archimedes measures from.
            let surface = sim
                .solver
                .hydrostatic_level(|x| (x.x - ball.x).hypot(x.z - ball.z) > effective + 0.08)
                .unwrap_or_else(|| panic!("no hydrostatic level at t = {}", sim.solver.time()));
            depths.push(surface - (ball.y - effective));
        }
    }
    let depth = depths.iter().sum::<f64>() / depths.len() as f64;
    let ratio = density / 1000.0 * (radius / effective).powi(3);
    let expected = archimedes_depth(effective, ratio);
    let y = sim.solver.bodies[0].position.y;
    println!(
        "r_p {rp}, density {density}, {prediction}: immersion of the R + r/2 sphere {depth:.4} m, Archimedes {expected:.4} m ({:+.1} %); ball at y = {y:.4}",
        100.0 * (depth - expected) / expected
    );
    (depth, expected, y)
}

#[test]
fn a_floating_ball_floats_at_the_archimedes_depth_and_sinks_when_dense() {
    let cache = tempfile::tempdir().unwrap();
    let mut last = f64::NEG_INFINITY;
    // +4.3 % and −1.0 % at r_p = 0.02 (a sixth of the ball's radius per particle). Measured
    // from the top layer of particle centres plus r_p instead, the depths were 16.9 % and
    // 12.8 % short: SPH's free surface is under-dense and carries no pressure, so the
    // hydrostatic level lies about r_p above it.
    for density in [500.0, 800.0] {
        let (depth, expected, _) = floating_ball(density, 3.0, 0.02, "linear", &cache);
        assert!(depth > last, "{density}: {depth} after {last}");
        assert!(
            (depth - expected).abs() < 0.05 * expected,
            "{density}: {depth} vs {expected}"
        );
        last = depth;
    }
    // Much denser than water: it sinks and rests on the floor through its contact points.
    let (_, _, y) = floating_ball(3000.0, 2.0, 0.02, "linear", &cache);
    assert!(
        (y - 0.12).abs() < 0.01,
        "the ball's centre is at {y}, its radius 0.12"
    );
}

/// The thesis' advected boundary prediction (no longer the default) still parses from a scene
/// and floats the ball of density 800 near its Archimedes depth (measured +2.5 %).
#[test]
fn the_advected_boundary_prediction_still_floats_the_ball() {
    let cache = tempfile::tempdir().unwrap();
    let (depth, expected, _) = floating_ball(800.0, 3.0, 0.02, "advected", &cache);
    assert!(
        (depth - expected).abs() < 0.05 * expected,
        "{depth} vs {expected}"
    );
}

/// `cargo test --release -p seam-tests --test bodies -- --ignored fine` (about 2 minutes after the build):
/// at r_p = 0.01 the ball of density 500 floats within 5 % of Archimedes (measured −3.9 %;
/// +4.3 % at r_p = 0.02).
#[test]
#[ignore]
fn fine_floating_ball_floats_within_a_few_percent_of_archimedes() {
    let cache = tempfile::tempdir().unwrap();
    let (depth, expected, _) = floating_ball(500.0, 3.0, 0.01, "linear", &cache);
    assert!(
        (depth - expected).abs() < 0.05 * expected,
        "{depth} vs {expected}"
    );
}

/// Fluid in the hollow sphere of `rotating_sphere.json` turning at `omega` about x: returns
/// the fluid's angular momentum about the axis and that of the fluid turning rigidly with it,
/// and the kinetic energy at the end of the particles still inside the sphere.
fn rotating_sphere(friction: f64, model: &str, omega: f64, until: f64) -> (f64, f64, f64) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../assets/scenes/rotating_sphere.json");
    let mut scene = Scene::load(&path).expect("scene");
    scene.solver.boundary_model = match model {
        "particles" => seam_bake::scene::BoundaryModel::Particles,
        _ => seam_bake::scene::BoundaryModel::DensityMap,
    };
    scene.boundaries[0].friction = friction;
    scene.boundaries[0].cell_size = Some(0.08);
    scene.boundaries[0].motion = seam_bake::scene::Motion::Animated {
        linear_velocity: [0.0; 3],
        angular_velocity: [omega, 0.0, 0.0],
    };
    let cache = tempfile::tempdir().unwrap();
    let mut sim =
        Simulation::new(&scene, cache.path(), cache.path(), &mut |_, _| {}).expect("prepare");
    while sim.solver.time() < until {
        sim.step();
    }
    let s = &sim.solver;
    let m = s.mass();
    // Inside the sphere only: a particle that slipped through a sampled wall falls freely.
    let energy: f64 = s
        .particles
        .x
        .iter()
        .zip(&s.particles.v)
        .filter(|(x, _)| x.norm() < 0.5)
        .map(|(_, v)| 0.5 * m * v.norm_squared())
        .sum();
    let (mut l, mut rigid) = (0.0, 0.0);
    for (x, v) in s.particles.x.iter().zip(&s.particles.v) {
        l += m * (x.y * v.z - x.z * v.y);
        rigid += m * omega * (x.y * x.y + x.z * x.z);
    }
    (l, rigid, energy)
}

#[test]
fn friction_makes_the_fluid_follow_a_rotating_sphere() {
    let (l0, rigid0, _) = rotating_sphere(0.0, "density_map", 3.0, 1.0);
    let (l1, rigid1, _) = rotating_sphere(500.0, "density_map", 3.0, 1.0);
    println!(
        "angular momentum about the axis: µ = 0: {l0:.4} ({:.3} of rigid), µ = 500: {l1:.4} ({:.3} of rigid)",
        l0 / rigid0,
        l1 / rigid1
    );
    // Frictionless: the rotation-invariant map does not drag the fluid at all.
    assert!(l0.abs() < 0.01 * rigid0, "{l0} vs {rigid0}");
    // With friction it follows (in the sense of the rotation).
    assert!(
        l1 > 0.1 * rigid1 && l1 > 10.0 * l0.abs(),
        "{l1} vs {rigid1}"
    );
}

#[test]
fn a_frictionless_rotating_sphere_does_not_stir_the_fluid() {
    // Rotation invariance (Fig. 7.6): turning the sphere must not change what the fluid does.
    let (l_map, rigid, map) = rotating_sphere(0.0, "density_map", 1.0, 2.0);
    let (_, _, map_still) = rotating_sphere(0.0, "density_map", 0.0, 2.0);
    let (_, _, sampled) = rotating_sphere(0.0, "particles", 1.0, 2.0);
    let (_, _, sampled_still) = rotating_sphere(0.0, "particles", 0.0, 2.0);
    println!(
        "kinetic energy after 2 s inside the sphere: density map {map:.4e} J (still sphere {map_still:.4e} J), \
         boundary particles {sampled:.4e} J (still {sampled_still:.4e} J); map angular momentum {:.4} of rigid",
        l_map / rigid
    );
    // The fluid settles (the fall's sloshing peaks at about 5 J) and is not dragged along.
    assert!(map < 1.0, "{map}");
    assert!(l_map.abs() < 0.03 * rigid, "{l_map} vs {rigid}");
    assert!(
        (map - map_still).abs() < 0.2 * map_still,
        "{map} vs {map_still}"
    );
}

#[test]
fn coupled_runs_are_identical_for_one_and_two_threads() {
    // The floating ball with friction, sampled boundaries and a free body: every sum over
    // particles that reaches a body runs in particle order.
    let json = r#"{
        "solver": { "particle_radius": 0.025, "boundary_model": "particles" },
        "fluid": [ { "min": [-0.3, 0.02, -0.3], "max": [0.3, 0.3, 0.3] } ],
        "boundaries": [
            { "geometry": { "box": { "half": [0.35, 0.35, 0.35] } }, "translation": [0, 0.35, 0],
              "invert": true, "cell_size": 0.1 },
            { "geometry": { "sphere": { "radius": 0.1 } }, "translation": [0.05, 0.33, 0],
              "cell_size": 0.05, "friction": 100,
              "motion": { "dynamic": { "density": 600, "angular_velocity": [0, 0, 2] } } }
        ]
    }"#;
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let cache = tempfile::tempdir().unwrap();
            let mut sim = simulate(json, &cache);
            // Energy: the fluid can gain at most the potential energy of its fall (the block
            // is 0.28 m high) and the ball's spin. Explicit friction coupling once pumped a
            // light body here until the run blew up (1e10 J), identically for any thread count.
            let fluid_mass = sim.solver.mass() * sim.solver.particles.len() as f64;
            let bound = fluid_mass * 9.81 * 0.28 + 1.0;
            for _ in 0..60 {
                let s = sim.step();
                assert!(
                    s.kinetic_energy < bound,
                    "kinetic energy {} J exceeds {bound} J at t = {}",
                    s.kinetic_energy,
                    sim.solver.time()
                );
            }
            let b = &sim.solver.bodies[0];
            (
                b.position,
                b.rotation,
                b.linear_velocity,
                b.angular_velocity,
                sim.solver.particles.x.clone(),
            )
        })
    };
    let (one, two) = (run(1), run(2));
    assert!(one.2.norm() > 0.0, "the body moved");
    assert_eq!(one, two);
}

/// Water wheels with paddles of 0.03 m (the shipped 0.06 m halved; r = 0.08 m, map cells
/// 0.04 m): with the thesis' advected boundary prediction the hinged wheels blow up at
/// t = 0.21 s (one particle near a paddle tip is corrected towards 280 m/s: the prediction
/// re-samples the map where the step would carry the particle, the correction is linear in
/// ∇ρ_B at the particle). The first-order prediction, consistent with the correction, keeps
/// the scene stable (`seam run` with `"boundary_prediction": "linear"`: 3 s, kinetic energy at
/// most 250 J).
#[test]
fn thin_paddles_stay_stable_with_the_linear_boundary_prediction() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    let mut scene = Scene::load(dir.join("water_wheels.json")).expect("scene");
    let mut wheels = 0;
    for b in &mut scene.boundaries {
        if let seam_bake::scene::Geometry::PaddleWheel { thickness, .. } = &mut b.geometry {
            *thickness = 0.03;
            wheels += 1;
        }
    }
    assert_eq!(wheels, 3);
    scene.solver.boundary_prediction = seam_bake::scene::BoundaryPredictionSpec::Linear;
    let cache = tempfile::tempdir().unwrap();
    let mut sim = Simulation::new(&scene, &dir, cache.path(), &mut |_, _| {}).expect("prepare");
    let mut peak = 0.0f64;
    while sim.solver.time() < 0.5 {
        let s = sim.step();
        peak = peak.max(s.kinetic_energy);
        assert!(
            s.kinetic_energy.is_finite() && s.kinetic_energy < 500.0,
            "t = {}: {s:?}",
            sim.solver.time()
        );
        assert!(s.min_boundary_distance > 0.0, "t = {}", sim.solver.time());
    }
    println!("thin paddles, linear prediction: peak kinetic energy {peak:.1} J to 0.5 s");
}

#[test]
fn a_density_schedule_changes_its_own_body_only() {
    // Two free balls; only the second has a schedule. The schedules were once numbered in
    // schedule order instead of body order, so this one changed the first ball's mass.
    let json = r#"{
        "solver": { "particle_radius": 0.025, "gravity": [0, 0, 0] },
        "fluid": [ { "min": [-0.32, -0.05, -0.05], "max": [-0.22, 0.05, 0.05] } ],
        "boundaries": [
            { "geometry": { "sphere": { "radius": 0.05 } }, "translation": [-0.5, 0, 0],
              "cell_size": 0.05, "motion": { "dynamic": { "density": 500 } } },
            { "geometry": { "sphere": { "radius": 0.05 } }, "translation": [0.5, 0, 0],
              "cell_size": 0.05,
              "motion": { "dynamic": { "density": 500, "density_schedule": [[0.001, 2000]] } } }
        ]
    }"#;
    let cache = tempfile::tempdir().unwrap();
    let mut sim = simulate(json, &cache);
    let volume = 4.0 / 3.0 * std::f64::consts::PI * 0.05f64.powi(3);
    while sim.solver.time() <= 0.001 {
        sim.step();
    }
    sim.step();
    let mass = |k: usize| sim.solver.bodies[k].mass_properties.mass;
    let first = sim
        .solver
        .bodies
        .iter()
        .position(|b| b.position.x < 0.0)
        .unwrap();
    assert!(
        (mass(first) - 500.0 * volume).abs() < 1e-9 * mass(first),
        "{}",
        mass(first)
    );
    assert!(
        (mass(1 - first) - 2000.0 * volume).abs() < 1e-9 * mass(1 - first),
        "{}",
        mass(1 - first)
    );
}

/// Runs the wave paddle for 2 s (with `still`, its track reduced to its first keyframe),
/// checking every step that the paddle is where its track says and no particle entered a
/// boundary. Returns the fluid's mean x-momentum during the first forward stroke.
fn wave_paddle(still: bool) -> f64 {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    let mut scene = Scene::load(dir.join("wave_paddle.json")).expect("scene");
    if still
        && let seam_bake::scene::Motion::Keyframed { keyframes, repeat } =
            &mut scene.boundaries[1].motion
    {
        keyframes.truncate(1);
        *repeat = false;
    }
    let cache = tempfile::tempdir().unwrap();
    let mut sim = Simulation::new(&scene, &dir, cache.path(), &mut |_, _| {}).expect("prepare");
    let m = sim.solver.mass();
    // The track in closed form: 0.15 m forward in 0.6 s and back, repeated every 1.2 s.
    let expected = |t: f64| {
        if still {
            return (-0.9, 0.0);
        }
        let s = t.rem_euclid(1.2);
        if s < 0.6 {
            (-0.9 + 0.25 * s, 0.25)
        } else {
            (-0.9 + 0.25 * (1.2 - s), -0.25)
        }
    };
    let (mut push, mut samples) = (0.0, 0);
    while sim.solver.time() < 1.3 {
        let s = sim.step();
        let t = sim.solver.time();
        assert!(
            s.min_boundary_distance > 0.0,
            "a particle entered a boundary at t = {t}"
        );
        let b = &sim.solver.boundaries[1];
        let (x, v) = expected(t);
        assert!(
            (b.translation - Vector3::new(x, 0.21, 0.0)).norm() < 1e-12
                && (b.linear_velocity - Vector3::new(v, 0.0, 0.0)).norm() < 1e-12
                && b.rotation.angle() < 1e-12,
            "t = {t}: {:?} {:?}",
            b.translation,
            b.linear_velocity
        );
        if (0.1..0.6).contains(&t) {
            push += sim.solver.particles.v.iter().map(|v| m * v.x).sum::<f64>();
            samples += 1;
        }
    }
    push / samples as f64
}

#[test]
fn a_keyframed_paddle_follows_its_track_and_pushes_the_fluid() {
    // The shallow-water estimate of a piston wave maker, ρ w h c U t averaged over the stroke
    // (U = 0.25 m/s, c = √(g h) = 1.37 m/s, the fluid's mass density 800 kg/m³: particle mass
    // 0.8 ρ0 (2 r_p)³), is 6.6 kg m/s; measured 4.3 at this coarse resolution (five particle
    // layers), and -0.5 with the paddle at rest (the water settling).
    let push = wave_paddle(false);
    let rest = wave_paddle(true);
    println!("fluid x-momentum during the stroke: {push:.3} kg m/s; paddle at rest: {rest:.3}");
    assert!(
        push > 2.5 && push < 8.0 && rest.abs() < 1.0,
        "{push} {rest}"
    );
}

#[test]
fn sampled_boundaries_report_the_maps_distance_without_projecting() {
    // A block resting on the floor of a tank seen through boundary particles: the statistics
    // measure Φ on the tank's map (a particle on the floor sits about r_p above it), but
    // nothing is projected; without the diagnostic Φ is not evaluated at all.
    let json = r#"{
        "solver": { "particle_radius": 0.025, "boundary_model": "particles" },
        "fluid": [ { "min": [-0.2, 0.03, -0.2], "max": [0.2, 0.3, 0.2] } ],
        "boundaries": [ { "geometry": { "box": { "half": [0.3, 0.4, 0.3] } },
            "translation": [0, 0.4, 0], "invert": true, "cell_size": 0.05 } ]
    }"#;
    let cache = tempfile::tempdir().unwrap();
    let mut sim = simulate(json, &cache);
    assert!(sim.solver.params.sampled_distance);
    let mut lowest = f64::INFINITY;
    while sim.solver.time() < 0.3 {
        let s = sim.step();
        assert_eq!(s.projected, 0);
        lowest = lowest.min(s.min_boundary_distance);
    }
    let floor = sim
        .solver
        .particles
        .x
        .iter()
        .map(|x| x.y)
        .fold(f64::INFINITY, f64::min);
    println!("smallest Φ over the run {lowest:.4}, lowest particle now at y = {floor:.4}");
    assert!(lowest.is_finite() && lowest < 0.05, "{lowest}");
    // Inside the tank Φ is the distance to the nearest wall, exactly.
    let s = sim.step();
    let exact = sim
        .solver
        .particles
        .x
        .iter()
        .map(|x| x.y.min(0.8 - x.y).min(0.3 - x.x.abs()).min(0.3 - x.z.abs()))
        .fold(f64::INFINITY, f64::min);
    assert!(
        (s.min_boundary_distance - exact).abs() < 2e-3,
        "{} vs {exact}",
        s.min_boundary_distance
    );
    sim.solver.params.sampled_distance = false;
    assert_eq!(sim.step().min_boundary_distance, f64::INFINITY);
}

#[test]
fn the_advected_prediction_sees_a_keyframed_boundary_where_the_step_puts_it() {
    // A paddle whose track turns at t = 0.05 (out, and back by 0.11; no repeat): the pose the
    // advected density prediction uses for t + Δt (`Boundary::pose_at_step_end`) must be the
    // pose the step leaves, across the turn too, where the explicit pose at the current
    // velocity (what the prediction used before) is off.
    let json = r#"{
        "solver": { "particle_radius": 0.025, "boundary_prediction": "advected" },
        "fluid": [ { "min": [-0.15, 0.03, -0.15], "max": [0.2, 0.15, 0.2] } ],
        "boundaries": [
            { "geometry": { "box": { "half": [0.3, 0.4, 0.3] } },
              "translation": [0, 0.4, 0], "invert": true, "cell_size": 0.05 },
            { "geometry": { "box": { "half": [0.03, 0.1, 0.1] } }, "cell_size": 0.05,
              "motion": { "keyframed": { "keyframes": [
                  { "time": 0.0, "translation": [-0.24, 0.15, 0.0] },
                  { "time": 0.05, "translation": [-0.22, 0.15, 0.0] },
                  { "time": 0.11, "translation": [-0.24, 0.15, 0.0] } ] } } }
        ]
    }"#;
    let cache = tempfile::tempdir().unwrap();
    let mut sim = simulate(json, &cache);
    let dt = 0.004;
    sim.solver.params.dt_range = [dt, dt];
    let paddle = sim
        .solver
        .boundaries
        .iter()
        .position(|b| b.track.is_some())
        .expect("the keyframed paddle");
    let mut explicit_off = 0;
    for _ in 0..30 {
        let time = sim.solver.time();
        let b = &sim.solver.boundaries[paddle];
        let predicted = b.pose_at_step_end(time, dt);
        let explicit = b.pose_after(dt);
        if (explicit.1 - predicted.1).norm() > 1e-9 {
            explicit_off += 1;
        }
        sim.solver.step();
        let b = &sim.solver.boundaries[paddle];
        assert_eq!((b.rotation, b.translation), predicted, "t = {time}");
    }
    // The turn at 0.05 and the stop at 0.11 each fall inside a step (of 0.004).
    assert!(explicit_off >= 2, "{explicit_off}");
}
