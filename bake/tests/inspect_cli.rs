//! End-to-end tests of `seam inspect FILE --png DIR`: the images written for an hp-SDF, a
//! density map and a tet mesh, their sizes and colours, determinism, and the exit codes of bad
//! input.

use std::collections::BTreeSet;
use std::path::Path;

use image::RgbImage;
use serde_json::Value;

mod common;
use common::{cube_density_map, cube_sdf, damage, ok, seam, seam_in, text};

fn files_in(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn load(path: &Path) -> RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

/// The names `seam inspect` writes for `kinds` along `axis` on `n` slices, plus `extra`.
fn expected(kinds: &[&str], axis: &str, n: usize, extra: &[&str]) -> BTreeSet<String> {
    let mut v: BTreeSet<String> = kinds
        .iter()
        .flat_map(|k| (0..n).map(move |i| format!("{k}-{axis}-{i}.png")))
        .collect();
    v.extend(extra.iter().map(|s| (*s).to_owned()));
    v
}

const BLACK: [u8; 3] = [0, 0, 0];
const GREY: [u8; 3] = [128, 128, 128];

fn count(img: &RgbImage, colour: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == colour).count()
}

#[test]
fn hp_sdf_slices_show_inside_outside_contour_and_cells() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    cube_sdf(d);
    let stdout = ok(&seam(
        d,
        &["inspect", "cube.seam", "--png", "img", "--resolution", "64"],
    ));
    let img = d.join("img");
    let kinds = ["sdf-slice", "sdf-degree", "sdf-depth"];
    assert_eq!(files_in(&img), expected(&kinds, "z", 3, &[]));
    // One line per image: path, what, min, max.
    assert_eq!(stdout.lines().count(), 9, "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.contains("sdf-slice-z-1.png: sdf-distance, min -")),
        "{stdout}"
    );
    for name in files_in(&img) {
        let im = load(&img.join(&name));
        assert_eq!(im.dimensions(), (64, 64), "{name}");
    }

    // The middle slice cuts the cube through its centre: blue inside, red outside at the
    // domain's corner, and the zero contour between them.
    let slice = load(&img.join("sdf-slice-z-1.png"));
    let centre = slice.get_pixel(32, 32).0;
    assert!(centre[2] > centre[0] + 50, "centre {centre:?}");
    let corner = slice.get_pixel(0, 0).0;
    assert!(corner[0] > corner[2], "corner {corner:?}");
    assert!(count(&slice, BLACK) > 4 * 32, "no zero contour");
    // Degree and depth maps: the cells' boundaries and at least one cell between them.
    for name in ["sdf-degree-z-1.png", "sdf-depth-z-1.png"] {
        let im = load(&img.join(name));
        let black = count(&im, BLACK);
        assert!(black > 0 && black < 64 * 64 / 2, "{name}: {black}");
    }

    // Deterministic: the same bytes again, on one thread; --json lists every image.
    let out = seam_in(
        d,
        &[("RAYON_NUM_THREADS", "1")],
        &[
            "inspect",
            "cube.seam",
            "--png",
            "again",
            "--resolution",
            "64",
            "--json",
        ],
    );
    let v: Value = serde_json::from_str(&ok(&out)).unwrap();
    let list = v.as_array().unwrap();
    assert_eq!(list.len(), 9);
    for (e, name) in list.iter().zip(files_in(&img)) {
        assert!(e["path"].as_str().unwrap().ends_with(".png"));
        assert_eq!(
            (e["width"].as_u64(), e["height"].as_u64()),
            (Some(64), Some(64))
        );
        assert!(
            e["min"].as_f64().unwrap() <= e["max"].as_f64().unwrap(),
            "{e}"
        );
        assert!(e["kind"].as_str().unwrap().starts_with("sdf-"));
        assert_eq!(
            std::fs::read(img.join(&name)).unwrap(),
            std::fs::read(d.join("again").join(&name)).unwrap(),
            "{name}"
        );
    }
    let first = &list[0];
    assert_eq!(first["kind"], "sdf-distance");
    assert!(first["min"].as_f64().unwrap() < 0.0 && first["max"].as_f64().unwrap() > 0.0);

    // With a colour bar: 16 rows more, a black line, then blue (low) to red (high).
    ok(&seam(
        d,
        &[
            "inspect",
            "cube.seam",
            "--png",
            "bar",
            "--resolution",
            "64",
            "--colour-bar",
        ],
    ));
    let bar = load(&d.join("bar/sdf-slice-z-1.png"));
    assert_eq!(bar.dimensions(), (64, 80));
    assert_eq!(bar.get_pixel(10, 64).0, BLACK);
    let (low, high) = (bar.get_pixel(0, 79).0, bar.get_pixel(63, 79).0);
    assert!(
        low[2] > low[0] + 50 && high[0] > high[2] + 50,
        "{low:?} {high:?}"
    );
    // The image above the bar is the one without.
    let plain = load(&img.join("sdf-slice-z-1.png"));
    for y in 0..64 {
        for x in 0..64 {
            assert_eq!(bar.get_pixel(x, y), plain.get_pixel(x, y));
        }
    }

    // Another axis and slice count.
    ok(&seam(
        d,
        &[
            "inspect",
            "cube.seam",
            "--png",
            "x",
            "--axis",
            "x",
            "--slices",
            "1",
            "--resolution",
            "16",
        ],
    ));
    assert_eq!(files_in(&d.join("x")), expected(&kinds, "x", 1, &[]));
}

#[test]
fn density_map_slices_show_rho_phi_and_grey_outside_the_kept_cells() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    cube_density_map(d);
    ok(&seam(
        d,
        &[
            "inspect",
            "rho.seam",
            "--png",
            "img",
            "--axis",
            "y",
            "--resolution",
            "48",
        ],
    ));
    let img = d.join("img");
    assert_eq!(
        files_in(&img),
        expected(&["density-rho", "density-phi"], "y", 3, &[])
    );
    let rho = load(&img.join("density-rho-y-1.png"));
    assert_eq!(rho.dimensions(), (48, 48));
    // The cube's core (Φ < −r) is not kept: grey at the centre; the surface band has colour.
    assert_eq!(rho.get_pixel(24, 24).0, GREY);
    assert!(rho.pixels().filter(|p| p.0 != GREY).count() > 48 * 48 / 4);
    let phi = load(&img.join("density-phi-y-1.png"));
    assert!(count(&phi, BLACK) > 4 * 12, "no zero contour");
    assert_eq!(phi.get_pixel(24, 24).0, GREY);
}

#[test]
fn tet_mesh_slices_histogram_and_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(&seam(
        d,
        &[
            "bake", "tets", "--box", "4", "2", "2", "--size", "4", "2", "2", "-o", "box.seam",
        ],
    ));
    let out = seam(
        d,
        &[
            "inspect",
            "box.seam",
            "--png",
            "img",
            "--resolution",
            "64",
            "--json",
        ],
    );
    let v: Value = serde_json::from_str(&ok(&out)).unwrap();
    let img = d.join("img");
    assert_eq!(
        files_in(&img),
        expected(
            &["tets-quality", "tets-generation"],
            "z",
            3,
            &["tets-dihedral-histogram.png"]
        )
    );
    assert_eq!(v.as_array().unwrap().len(), 7);
    for k in 0..3 {
        for kind in ["quality", "generation"] {
            let im = load(&img.join(format!("tets-{kind}-z-{k}.png")));
            // The box is 4 × 2 across the z slices.
            assert_eq!(im.dimensions(), (64, 32));
            assert!(count(&im, BLACK) > 0, "no tetrahedron edges");
        }
        // Every tetrahedron is of generation 0: one colour besides the edges.
        let im = load(&img.join(format!("tets-generation-z-{k}.png")));
        let colours: BTreeSet<[u8; 3]> = im.pixels().map(|p| p.0).filter(|c| *c != BLACK).collect();
        assert_eq!(colours.len(), 1, "{colours:?}");
        assert!(!colours.contains(&GREY));
    }
    let generation = v
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "tets-generation")
        .unwrap();
    assert_eq!(
        (generation["min"].as_f64(), generation["max"].as_f64()),
        (Some(0.0), Some(0.0))
    );
    let hist = v
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["kind"] == "tets-dihedral-histogram")
        .unwrap();
    // The 5-tet block's dihedral angles lie between 54.7° and 90°.
    assert!(
        (hist["min"].as_f64().unwrap() - 54.7356).abs() < 1e-3,
        "{hist}"
    );
    assert!(
        (hist["max"].as_f64().unwrap() - 90.0).abs() < 1e-6,
        "{hist}"
    );
    let h = load(&img.join("tets-dihedral-histogram.png"));
    assert_eq!(h.dimensions(), (690, 400));

    // A damaged file: exit 1, no images.
    damage(d, "box.seam", "vertices", "damaged.seam");
    let out = seam(d, &["inspect", "damaged.seam", "--png", "bad"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("vertices"),
        "{}",
        text(&out.stderr)
    );
    assert!(!d.join("bad").exists());

    // Not an asset at all: a failed check or an input error, with a message.
    std::fs::write(d.join("notes.txt"), "not a Seam container\n").unwrap();
    let out = seam(d, &["inspect", "notes.txt", "--png", "bad"]);
    assert!(matches!(out.status.code(), Some(1 | 2)), "{out:?}");
    assert!(!text(&out.stderr).is_empty());
    assert!(!d.join("bad").exists());

    // An asset of a kind `seam inspect` does not draw: exit 2, naming the kind.
    ok(&seam(
        d,
        &[
            "bake",
            "grid",
            "--shape",
            "sphere",
            "--resolution",
            "4",
            "-o",
            "grid.seam",
        ],
    ));
    let out = seam(d, &["inspect", "grid.seam", "--png", "bad"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("dense-grid"),
        "{}",
        text(&out.stderr)
    );
    assert!(!d.join("bad").exists());

    // An output directory that cannot be made (a file is in the way): exit 2.
    let out = seam(d, &["inspect", "box.seam", "--png", "notes.txt"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("notes.txt"));

    // Missing file, bad options: exit 2.
    let out = seam(d, &["inspect", "missing.seam", "--png", "bad"]);
    assert_eq!(out.status.code(), Some(2));
    // More pixels than one run holds in memory: refused before drawing, naming a fix.
    let out = seam(
        d,
        &[
            "inspect",
            "box.seam",
            "--png",
            "bad",
            "--slices",
            "256",
            "--resolution",
            "8192",
        ],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("--slices 4 at this resolution"),
        "{}",
        text(&out.stderr)
    );
    for bad in [["--slices", "0"], ["--resolution", "2"], ["--axis", "w"]] {
        let out = seam(d, &["inspect", "box.seam", "--png", "bad", bad[0], bad[1]]);
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
    }
    assert!(!d.join("bad").exists());

    // Neither --png nor -o, or --mesh without -o: usage errors.
    for bad in [
        &["inspect", "box.seam"][..],
        &["inspect", "box.seam", "--png", "bad", "--mesh", "cube.obj"],
    ] {
        let out = seam(d, bad);
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
    }
    assert!(!d.join("bad").exists());
    // A recording from a seam built without rerun: exit 2, saying how to get one; no file.
    #[cfg(not(feature = "rerun"))]
    {
        let out = seam(d, &["inspect", "box.seam", "-o", "box.rrd"]);
        assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
        assert!(
            text(&out.stderr).contains("--features rerun"),
            "{}",
            text(&out.stderr)
        );
        assert!(!d.join("box.rrd").exists());
    }
}

#[test]
fn refined_tetrahedra_get_the_colour_of_their_generation() {
    use seam_runtime::refinement::{RefinableMesh, TetId};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let block = seam_bake::tet_blocks::box_mesh([2, 2, 2], [2.0, 2.0, 2.0]).unwrap();
    let mut mesh = RefinableMesh::new(block.positions, block.tets).unwrap();
    mesh.refine(&[TetId(0)]).unwrap();
    let (positions, tets, states) = mesh.to_parts();
    assert!(states.iter().any(|s| s & 0x3f > 0));
    seam_formats::tet_mesh::writer(
        &positions,
        &tets,
        Some(&states),
        &seam_formats::Manifest::new("tet-mesh"),
        seam_formats::SectionOptions::RAW,
    )
    .unwrap()
    .write_atomic(d.join("refined.seam"))
    .unwrap();
    let out = seam(
        d,
        &[
            "inspect",
            "refined.seam",
            "--png",
            "img",
            "--resolution",
            "64",
            "--json",
        ],
    );
    let v: Value = serde_json::from_str(&ok(&out)).unwrap();
    // Some slice cuts a refined tetrahedron: two generations, two colours besides the edges.
    let refined: Vec<&Value> = v
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "tets-generation" && e["max"].as_f64() > Some(0.0))
        .collect();
    assert!(!refined.is_empty(), "{v}");
    for e in refined {
        let im = load(Path::new(&d.join(e["path"].as_str().unwrap())));
        let colours: BTreeSet<[u8; 3]> = im
            .pixels()
            .map(|p| p.0)
            .filter(|c| *c != BLACK && *c != GREY)
            .collect();
        assert!(colours.len() >= 2, "{e}: {colours:?}");
    }
}

#[test]
fn the_3d_views_tile_the_domain_and_match_the_asset() {
    use seam_bake::inspect_scene::{density_cells, density_surface, hp_sdf_cells, hp_sdf_surface};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    cube_sdf(d);
    cube_density_map(d);
    // The leaf boxes of the hp-SDF tile its domain: one per leaf, volumes summing to the
    // domain's, each inside it, depths within l_max.
    let c = seam_formats::Container::open(d.join("cube.seam")).unwrap();
    let view = seam_formats::hp_sdf::HpSdfView::new(&c).unwrap();
    let domain = seam_runtime::sdf::HpSdfRef::from_view(&view).domain();
    let cells = hp_sdf_cells(&view);
    assert_eq!(cells.len(), view.leaf_count());
    let volume = |min: [f64; 3], max: [f64; 3]| (0..3).map(|a| max[a] - min[a]).product::<f64>();
    let total: f64 = cells.iter().map(|c| volume(c.min, c.max)).sum();
    let whole = volume(domain.min, domain.max);
    assert!((total - whole).abs() < 1e-9 * whole, "{total} vs {whole}");
    for cell in &cells {
        assert!(cell.depth <= view.l_max() && cell.degree <= view.p_max());
        for a in 0..3 {
            assert!(cell.min[a] >= domain.min[a] - 1e-12 && cell.max[a] <= domain.max[a] + 1e-12);
        }
    }
    // The zero isosurface of the cube's hp-SDF encloses its unit volume.
    let v = hp_sdf_surface(&view, 96).signed_volume();
    assert!((v - 1.0).abs() < 0.03, "{v}");
    // One box per kept cell of the density map, all of the grid's cell size; its Φ = 0
    // surface encloses the cube too.
    let c = seam_formats::Container::open(d.join("rho.seam")).unwrap();
    let map = seam_runtime::boundary::DensityMapRef::new(&c).unwrap();
    let kept = density_cells(map.view());
    assert_eq!(kept.len() as u64, map.view().kept_cells());
    let h = volume(kept[0].min, kept[0].max);
    assert!(
        kept.iter()
            .all(|k| (volume(k.min, k.max) - h).abs() < 1e-12)
    );
    let surface = density_surface(&map, 96);
    let mut edges = std::collections::HashMap::new();
    for t in &surface.triangles {
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    let open = edges
        .keys()
        .filter(|&&(a, b)| edges.get(&(b, a)) != Some(&1))
        .count();
    let v = surface.signed_volume();
    assert_eq!(open, 0, "the Φ = 0 surface of the map is closed");
    // Measured 0.965: the map's cubic Φ on cells of 0.15 rounds the cube's edges (a rounding
    // radius of 0.12 takes 12 · (1 − π/4) · 0.12² = 0.035), the faces are exact.
    assert!((v - 0.965).abs() < 0.01, "{v}");
}
