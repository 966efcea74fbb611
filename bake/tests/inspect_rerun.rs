//! `seam inspect FILE -o OUT.rrd` (cargo feature `rerun`): a recording for each asset kind,
//! read back with rerun's own decoder; the entity paths are the documented ones and the
//! instance counts match the asset (leaf cells, kept cells, boundary triangles, tetrahedra).
//!
//! Run with `cargo test -p seam-bake --features rerun --test inspect_rerun` (CI uses the
//! `ci-rerun` profile, see `.ci/run`).
#![cfg(feature = "rerun")]

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use seam_bake::inspect_rerun::{EntityComponent, read_recording};
use seam_formats::Container;
use serde_json::Value;

mod common;
use common::{cube_density_map, cube_sdf, damage, ok, seam, text};

/// The recording at `path`, decoded: (entity, component) → instances.
fn decode(path: &Path) -> BTreeMap<(String, String), usize> {
    let bytes = std::fs::read(path).unwrap();
    read_recording(&bytes)
        .unwrap()
        .into_iter()
        .map(
            |EntityComponent {
                 path,
                 component,
                 count,
             }| ((path, component), count),
        )
        .collect()
}

fn paths(entities: &BTreeMap<(String, String), usize>) -> BTreeSet<String> {
    entities.keys().map(|k| k.0.clone()).collect()
}

fn count(entities: &BTreeMap<(String, String), usize>, path: &str, component: &str) -> usize {
    *entities
        .get(&(path.to_owned(), component.to_owned()))
        .unwrap_or_else(|| panic!("no {component} on {path}: {entities:?}"))
}

fn set(items: &[&str]) -> BTreeSet<String> {
    items.iter().map(|s| (*s).to_owned()).collect()
}

/// The `--json` listing's entity counts.
fn listed(v: &Value) -> BTreeMap<String, u64> {
    v["recording"]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["path"].as_str().unwrap().to_owned(),
                e["count"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn hp_sdf_recording_has_slices_cells_surface_gradients_mesh_and_histograms() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    cube_sdf(d);
    let out = ok(&seam(
        d,
        &[
            "inspect",
            "cube.seam",
            "-o",
            "cube.rrd",
            "--mesh",
            "cube.obj",
            "--slices",
            "2",
            "--resolution",
            "32",
            "--json",
        ],
    ));
    let v: Value = serde_json::from_str(&out).unwrap();
    assert!(v["images"].is_null(), "{v}");
    let e = decode(&d.join("cube.rrd"));
    let mut want = set(&[
        "sdf/info",
        "sdf/cells",
        "sdf/surface",
        "sdf/gradient",
        "sdf/mesh",
        "sdf/histogram/degree",
        "sdf/histogram/depth",
    ]);
    for k in 0..2 {
        for f in ["distance", "degree", "depth"] {
            want.insert(format!("sdf/slice/z/{k}/{f}"));
        }
    }
    assert_eq!(paths(&e), want);
    // One box per leaf cell of the asset.
    let c = Container::open(d.join("cube.seam")).unwrap();
    let view = seam_formats::hp_sdf::HpSdfView::new(&c).unwrap();
    let leaves = view.leaf_count();
    assert_eq!(count(&e, "sdf/cells", "Boxes3D:half_sizes"), leaves);
    assert_eq!(count(&e, "sdf/cells", "Boxes3D:colors"), leaves);
    // The histograms have one bar per degree (depth) up to the largest, and count every leaf
    // (checked on the same data in the library: bars = largest + 1).
    let cells = seam_bake::inspect_scene::hp_sdf_cells(&view);
    assert_eq!(cells.len(), leaves);
    let max_degree = cells.iter().map(|c| c.degree).max().unwrap() as usize;
    assert_eq!(count(&e, "sdf/histogram/degree", "BarChart:abscissa"), 1);
    assert_eq!(listed(&v)["sdf/histogram/degree"], max_degree as u64 + 1);
    // The source mesh: 8 vertices, 12 triangles.
    assert_eq!(count(&e, "sdf/mesh", "Mesh3D:vertex_positions"), 8);
    assert_eq!(count(&e, "sdf/mesh", "Mesh3D:triangle_indices"), 12);
    // The surface: as many triangles as listed, one normal per vertex.
    let tris = count(&e, "sdf/surface", "Mesh3D:triangle_indices");
    assert!(tris > 500, "{tris}");
    assert_eq!(listed(&v)["sdf/surface"], tris as u64);
    assert_eq!(
        count(&e, "sdf/surface", "Mesh3D:vertex_positions"),
        count(&e, "sdf/surface", "Mesh3D:vertex_normals")
    );
    // Arrows with an origin each; one image buffer per slice picture.
    let arrows = count(&e, "sdf/gradient", "Arrows3D:vectors");
    assert!(arrows > 0);
    assert_eq!(count(&e, "sdf/gradient", "Arrows3D:origins"), arrows);
    assert_eq!(count(&e, "sdf/slice/z/1/distance", "Image:buffer"), 1);
    // The zero isosurface encloses the unit cube's volume (to the lattice's resolution).
    let surface = seam_bake::inspect_scene::hp_sdf_surface(&view, 96);
    let volume = surface.signed_volume();
    assert!((volume - 1.0).abs() < 0.03, "isosurface volume {volume}");
}

#[test]
fn density_map_recording_has_slices_kept_cells_and_the_zero_surface() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    cube_density_map(d);
    // Both outputs at once, y slices.
    let out = ok(&seam(
        d,
        &[
            "inspect",
            "rho.seam",
            "-o",
            "rho.rrd",
            "--png",
            "img",
            "--axis",
            "y",
            "--slices",
            "1",
            "--resolution",
            "32",
            "--json",
        ],
    ));
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["images"].as_array().unwrap().len(), 2, "{v}");
    assert!(d.join("img/density-rho-y-0.png").exists());
    let e = decode(&d.join("rho.rrd"));
    assert_eq!(
        paths(&e),
        set(&[
            "density/info",
            "density/cells",
            "density/surface",
            "density/slice/y/0/rho",
            "density/slice/y/0/phi",
        ])
    );
    let c = Container::open(d.join("rho.seam")).unwrap();
    let view = seam_formats::density_map::DensityMapView::new(&c).unwrap();
    assert_eq!(
        count(&e, "density/cells", "Boxes3D:half_sizes") as u64,
        view.kept_cells()
    );
    // Φ = 0 is the cube's surface: no triangles at the inner edge of the band.
    let map = seam_runtime::boundary::DensityMapRef::new(&c).unwrap();
    let surface = seam_bake::inspect_scene::density_surface(&map, 64);
    assert_eq!(
        count(&e, "density/surface", "Mesh3D:triangle_indices"),
        seam_bake::inspect_scene::density_surface(&map, 96)
            .triangles
            .len()
    );
    // Distance of each vertex to the cube: surface nets round the cube's edges and corners by
    // about a lattice step (here ≈ 0.025), the faces are exact to interpolation.
    let off: Vec<f64> = surface
        .positions
        .iter()
        .map(|p| {
            let q = p.map(|x| f64::from(x.abs()) - 0.5);
            let outside = q.iter().map(|x| x.max(0.0).powi(2)).sum::<f64>().sqrt();
            (outside + q[0].max(q[1]).max(q[2]).min(0.0)).abs()
        })
        .collect();
    let mut off = off;
    off.sort_by(f64::total_cmp);
    let quantile = |q: f64| off[((off.len() - 1) as f64 * q) as usize];
    // Measured: median 0, 90 % 0.019, worst 0.035 (lattice step ≈ 0.028).
    assert!(quantile(0.5) < 2e-3, "median {}", quantile(0.5));
    assert!(quantile(0.9) < 0.03, "90 % {}", quantile(0.9));
    assert!(quantile(1.0) < 0.06, "worst {}", quantile(1.0));
}

#[test]
fn tet_mesh_recording_and_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&seam(
        d,
        &[
            "bake", "tets", "--box", "4", "2", "2", "--size", "4", "2", "2", "-o", "box.seam",
        ],
    ));
    let out = ok(&seam(
        d,
        &["inspect", "box.seam", "-o", "box.rrd", "--slices", "1"],
    ));
    // One line for the file, one per entity.
    assert!(out.starts_with("box.rrd: rerun recording"), "{out}");
    let e = decode(&d.join("box.rrd"));
    assert_eq!(
        paths(&e),
        set(&[
            "tets/info",
            "tets/boundary",
            "tets/quality",
            "tets/generation",
            "tets/histogram/dihedral",
            "tets/slice/z/0/quality",
            "tets/slice/z/0/generation",
        ])
    );
    assert_eq!(out.lines().count(), 1 + 7, "{out}");
    let c = Container::open(d.join("box.seam")).unwrap();
    let mesh = seam_formats::tet_mesh::TetMesh::new(&c).unwrap();
    let nt = mesh.tets().len();
    assert_eq!(nt, 5 * 16);
    assert_eq!(
        count(&e, "tets/boundary", "Mesh3D:triangle_indices"),
        mesh.boundary().len()
    );
    for entity in ["tets/quality", "tets/generation"] {
        assert_eq!(count(&e, entity, "Mesh3D:triangle_indices"), 4 * nt);
        assert_eq!(count(&e, entity, "Mesh3D:vertex_colors"), 12 * nt);
    }

    // A damaged file: exit 1, no recording.
    drop(c);
    damage(d, "box.seam", "tets", "damaged.seam");
    let out = seam(d, &["inspect", "damaged.seam", "-o", "bad.rrd"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(!d.join("bad.rrd").exists());
    // An unreadable --mesh, an unwritable output: exit 2, no recording.
    std::fs::write(d.join("broken.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
    let out = seam(
        d,
        &[
            "inspect",
            "box.seam",
            "-o",
            "bad.rrd",
            "--mesh",
            "broken.obj",
        ],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("broken.obj"),
        "{}",
        text(&out.stderr)
    );
    assert!(!d.join("bad.rrd").exists());
    let out = seam(d, &["inspect", "box.seam", "-o", "no/such/dir/bad.rrd"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    // Not a recording: the decoder's error, not a panic.
    assert!(read_recording(b"not an rrd file").is_err());
}

#[test]
fn run_recording_has_particles_boundaries_and_stats_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = r#"{
  "solver": { "particle_radius": 0.025, "dt_max": 0.005 },
  "fluid": [ { "min": [-0.3, -0.3, -0.3], "max": [0.0, 0.0, 0.0] } ],
  "boundaries": [ { "geometry": { "box": { "half": [0.5, 0.5, 0.5] } }, "invert": true, "cell_size": 0.1 } ],
  "output": { "fps": 20, "until": 0.1, "formats": ["ply"] }
}"#;
    std::fs::write(d.join("tank.json"), scene).unwrap();
    let out = ok(&seam(
        d,
        &[
            "run",
            "tank.json",
            "-o",
            "out",
            "--threads",
            "1",
            "--rrd",
            "tank.rrd",
        ],
    ));
    assert!(out.contains("rerun recording tank.rrd"), "{out}");
    let e = decode(&d.join("tank.rrd"));
    let mut want = set(&["fluid/particles", "boundaries/0", "boundaries/0/surface"]);
    for s in [
        "density_iterations",
        "divergence_iterations",
        "avg_density_error",
        "kinetic_energy",
        "min_boundary_distance",
    ] {
        want.insert(format!("stats/{s}"));
    }
    assert_eq!(paths(&e), want);
    // Frames at t = 0, 0.05, 0.1: 125 particles each; one transform per frame; statistics
    // for the frames after a step.
    assert_eq!(count(&e, "fluid/particles", "Points3D:positions"), 3 * 125);
    assert_eq!(count(&e, "fluid/particles", "Points3D:colors"), 3 * 125);
    assert_eq!(count(&e, "boundaries/0", "Transform3D:translation"), 3);
    assert_eq!(count(&e, "stats/kinetic_energy", "Scalars:scalars"), 2);
    assert!(count(&e, "boundaries/0/surface", "Mesh3D:triangle_indices") > 100);
    // The temporary file is gone; a bad --rrd directory fails before simulating.
    let stray: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
    let out = seam(
        d,
        &["run", "tank.json", "-o", "out2", "--rrd", "no/dir/x.rrd"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("no/dir"),
        "{}",
        text(&out.stderr)
    );
    assert!(!d.join("out2").exists(), "nothing is written");
}
