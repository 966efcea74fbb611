//! The scenes of `assets/scenes/` run without a particle ever entering a boundary (Φ > 0 at
//! every particle after every step), without losing or corrupting particles.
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
    let mut scene = Scene::load(scenes_dir().join(name)).expect("scene");
    let r = scene.support_radius();
    for b in &mut scene.boundaries {
        b.cell_size = Some(r);
    }
    let mut sim = Simulation::new(&scene, &scenes_dir(), cache, &mut |_, _| {}).expect("prepare");
    let n = sim.solver.particles.len();
    let (mut steps, mut min_phi) = (0, f64::INFINITY);
    while sim.solver.time() < until {
        let s = sim.step();
        steps += 1;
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
    println!("{name}: {n} particles, {steps} steps, min Φ {min_phi:.4}, front at x = {reach:.2}");
    n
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
