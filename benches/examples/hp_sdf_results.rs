//! Reproduces the experiments of thesis chapter 5 for `docs/results/hp-sdf.md`.
//!
//! ```text
//! cargo run --release -p seam-benches --example hp_sdf_results -- EXPERIMENT [MESH_DIR]
//! ```
//!
//! EXPERIMENT is one of `convergence`, `table52`, `table51`, `quadrature`, `precision`,
//! `continuity`, `dense`, `truncation`, `alpha`, `breakdown`, `estimate`, `quantized` (these
//! three not in `all`) or `all`; MESH_DIR defaults to `../shared/assets/meshes`.
//! Markdown goes to standard output, plots to `docs/results/*.png`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;
use plotters::prelude::*;
use seam_bake::distance::{MeshDistance, SignMode};
use seam_bake::grid::{self, bake_dense_grid};
use seam_bake::hp_fit::{
    self, ErrorEstimate, HpField, HpOptions, Nearness, QuadratureRule, SignedDistance, StopMeasure,
};
use seam_bake::mesh::TriangleMesh;
use seam_bake::sdf_bake::{self, Precision, uniform_points};
use seam_bake::shapes::Shape;
use seam_formats::hp_sdf::FrameMap;
use seam_formats::{Aabb, Container, Manifest, SectionOptions};
use seam_runtime::dense_grid::DenseGridField;
use seam_runtime::sdf::HpSdfRef;

type Res<T = ()> = Result<T, Box<dyn std::error::Error>>;

fn main() -> Res {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map(String::as_str).unwrap_or("all");
    let meshes = PathBuf::from(
        args.get(2)
            .map(String::as_str)
            .unwrap_or("../shared/assets/meshes"),
    );
    seam_benches::register_plot_font()?;
    let all = what == "all";
    if all || what == "table51" {
        table51()?;
    }
    if all || what == "quadrature" {
        quadrature(&meshes)?;
    }
    if all || what == "precision" {
        precision(&meshes)?;
    }
    if all || what == "continuity" {
        continuity(&meshes)?;
    }
    if all || what == "dense" {
        dense(&meshes)?;
    }
    if all || what == "truncation" {
        truncation(&meshes)?;
    }
    if what == "breakdown" {
        breakdown(&meshes)?;
    }
    if what == "quantized" {
        quantized(&meshes)?;
    }
    if what == "estimate" {
        estimate(&meshes)?;
    }
    if all || what == "alpha" {
        alpha(&meshes)?;
    }
    if all || what == "convergence" {
        convergence(&meshes)?;
    }
    if all || what == "table52" {
        table52(&meshes)?;
    }
    Ok(())
}

/// A mesh scaled into the normalized frame, its exact distance and the padded domain.
struct Normalized {
    distance: MeshDistance,
    domain: Aabb,
    triangles: usize,
    vertices: usize,
}

fn normalized(dir: &Path, name: &str) -> Res<Normalized> {
    let mut m = TriangleMesh::load(dir.join(name))?;
    let b = m.bounds().ok_or("empty mesh")?;
    let n = sdf_bake::normalization(&b);
    m.transform(n.scale, n.translation);
    let nb = m.bounds().ok_or("empty mesh")?;
    Ok(Normalized {
        distance: MeshDistance::new(&m, SignMode::PseudoNormal),
        domain: Aabb::new(nb.min.map(|v| v - 0.1), nb.max.map(|v| v + 0.1)),
        triangles: m.triangles.len(),
        vertices: m.vertices.len(),
    })
}

impl Normalized {
    /// The field of `o` over the mesh, its bake time (s), and its container in `precision`.
    fn bake(&self, o: &HpOptions, precision: Precision) -> Res<(HpField, f64, Container)> {
        let t = Instant::now();
        let f = hp_fit::build(&self.distance, self.domain, o, &mut |_| {})?;
        let secs = t.elapsed().as_secs_f64();
        let c = container(&f, precision)?;
        Ok((f, secs, c))
    }
}

fn volume(d: &Aabb) -> f64 {
    d.extent().iter().product()
}

fn container(field: &HpField, precision: Precision) -> Res<Container> {
    let bytes = sdf_bake::with_writer(
        field,
        FrameMap::IDENTITY,
        FrameMap::IDENTITY,
        precision,
        &Manifest::new("hp-sdf"),
        |w| w.to_bytes(),
    )?;
    Ok(Container::from_bytes(&bytes)?)
}

/// Bytes the field's sections take (coefficients, leaves, nodes).
fn field_bytes(field: &HpField, precision: Precision) -> usize {
    sdf_bake::field_bytes(field, precision)
}

/// True RMS and max error against `exact` on `n` uniform points (in parallel).
fn true_error(
    sdf: &HpSdfRef<'_>,
    exact: &dyn SignedDistance,
    domain: &Aabb,
    n: usize,
) -> (f64, f64) {
    use rayon::prelude::*;
    let pts = uniform_points(domain, n, 0xabcdef);
    let (se, max) = pts
        .par_iter()
        .map(|p| {
            let e = sdf.field_distance(*p) - exact.distance(*p);
            (e * e, e.abs())
        })
        .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1)));
    ((se / n as f64).sqrt(), max)
}

/// Minimum over repetitions of the mean time per call, in ns.
fn time_ns(n: usize, reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    let mut best = f64::INFINITY;
    let mut sink = 0.0;
    for _ in 0..reps {
        let t = Instant::now();
        sink += f();
        best = best.min(t.elapsed().as_nanos() as f64 / n as f64);
    }
    std::hint::black_box(sink);
    best
}

/// Single-threaded value and value+gradient query times on uniform random points.
fn query_times(sdf: &HpSdfRef<'_>, domain: &Aabb) -> (f64, f64) {
    let pts: Vec<Point3<f64>> = uniform_points(domain, 1 << 20, 77)
        .into_iter()
        .map(Point3::from)
        .collect();
    let v = time_ns(pts.len(), 9, || pts.iter().map(|p| sdf.distance(p)).sum());
    let g = time_ns(pts.len(), 9, || {
        pts.iter().map(|p| sdf.distance_and_gradient(p).1.x).sum()
    });
    (v, g)
}

fn rms_options(rms: f64, domain: &Aabb) -> HpOptions {
    HpOptions {
        tolerance: rms * rms * volume(domain),
        nearness: Nearness::None,
        stop_on: StopMeasure::Unweighted,
        ..HpOptions::default()
    }
}

fn table51() -> Res {
    println!("\n## Table 5.1: query time of a single refined cell\n");
    println!(
        "One base cell over [-1.1, 1.1]³ (distance of a torus moved off-centre, so that no coefficient vanishes by symmetry), uniformly refined in h with degree 1, or in p at level 0; uniform random queries, single thread, min of 9 runs.\n"
    );
    println!(
        "| h-level | leaves | value (ns) | value+gradient (ns) | | p-level | coefficients | value (ns) | value+gradient (ns) |"
    );
    println!("|---:|---:|---:|---:|---|---:|---:|---:|---:|");
    let shape = Shape::torus();
    let domain = Aabb::new([-1.1; 3], [1.1; 3]);
    let phi = |p: [f64; 3]| shape.distance([p[0] - 0.13, p[1] + 0.07, p[2] - 0.05]);
    let mut rows_h = Vec::new();
    for level in 0..=7u32 {
        let o = HpOptions {
            base_grid: [1, 1, 1],
            tolerance: 1e-300,
            initial_degree: 1,
            max_degree: 1,
            max_depth: level,
            nearness: Nearness::None,
            batch_size: 4096,
            ..HpOptions::default()
        };
        let f = hp_fit::build(&phi, domain, &o, &mut |_| {})?;
        let c = container(&f, Precision::F64)?;
        let sdf = HpSdfRef::new(&c)?;
        let (v, g) = query_times(&sdf, &domain);
        rows_h.push((level, f.leaf_count(), v, g));
    }
    let mut rows_p = Vec::new();
    for p in 1..=9u32 {
        let o = HpOptions {
            base_grid: [1, 1, 1],
            tolerance: 1e-300,
            initial_degree: 1,
            max_degree: p,
            max_depth: 0,
            nearness: Nearness::None,
            ..HpOptions::default()
        };
        let f = hp_fit::build(&phi, domain, &o, &mut |_| {})?;
        let c = container(&f, Precision::F64)?;
        let sdf = HpSdfRef::new(&c)?;
        let (v, g) = query_times(&sdf, &domain);
        rows_p.push((p, f.coeffs.len(), v, g));
    }
    for i in 0..rows_h.len().max(rows_p.len()) {
        let h = rows_h.get(i).map_or("| | | |".to_owned(), |r| {
            format!("{} | {} | {:.0} | {:.0} |", r.0, r.1, r.2, r.3)
        });
        let p = rows_p.get(i).map_or("| | | |".to_owned(), |r| {
            format!("{} | {} | {:.0} | {:.0} |", r.0, r.1, r.2, r.3)
        });
        println!("| {h} | {p}");
    }
    Ok(())
}

fn quadrature(meshes: &Path) -> Res {
    println!("\n## Quadrature points per axis\n");
    let m = normalized(meshes, "bunny.obj")?;
    println!(
        "bunny.obj, base grid 6³, RMS target 1e-3 (τ = 1e-6·V), no nearness weighting, α = 8. True error on 200k uniform points.\n"
    );
    println!(
        "| rule | points for degree 2 / 4 | bake (s) | Φ evaluations | leaves | coefficients | true RMS | true max |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    for rule in [
        QuadratureRule::Extra(0),
        QuadratureRule::Extra(1),
        QuadratureRule::Extra(2),
        QuadratureRule::Extra(4),
        QuadratureRule::Thesis,
    ] {
        let o = HpOptions {
            quadrature: rule,
            ..rms_options(1e-3, &m.domain)
        };
        let (f, secs, c) = m.bake(&o, Precision::F64)?;
        let sdf = HpSdfRef::new(&c)?;
        let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 200_000);
        let name = match rule {
            QuadratureRule::Extra(k) => format!("p + 1 + {k}"),
            QuadratureRule::Thesis => "4p (thesis)".to_owned(),
        };
        println!(
            "| {name} | {} / {} | {secs:.1} | {} | {} | {} | {rms:.3e} | {max:.3e} |",
            rule.points(2),
            rule.points(4),
            f.stats.evaluations,
            f.leaf_count(),
            f.coeffs.len()
        );
    }
    Ok(())
}

fn precision(meshes: &Path) -> Res {
    println!("\n## Coefficient precision\n");
    let m = normalized(meshes, "bunny.obj")?;
    let f = hp_fit::build(
        &m.distance,
        m.domain,
        &rms_options(5e-4, &m.domain),
        &mut |_| {},
    )?;
    println!("bunny.obj, RMS target 5e-4. True error on 200k uniform points.\n");
    println!("| precision | field bytes | true RMS | true max |");
    println!("|---|---:|---:|---:|");
    for p in [Precision::F64, Precision::F32] {
        let c = container(&f, p)?;
        let sdf = HpSdfRef::new(&c)?;
        let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 200_000);
        println!("| {p:?} | {} | {rms:.6e} | {max:.6e} |", field_bytes(&f, p));
    }
    Ok(())
}

fn continuity(meshes: &Path) -> Res {
    println!("\n## Weak continuity (Sect. 5.4)\n");
    let m = normalized(meshes, "bunny.obj")?;
    let f0 = hp_fit::build(
        &m.distance,
        m.domain,
        &rms_options(3e-3, &m.domain),
        &mut |_| {},
    )?;
    let c = container(&f0, Precision::F64)?;
    let (rms0, max0) = true_error(&HpSdfRef::new(&c)?, &m.distance, &m.domain, 200_000);
    println!(
        "bunny.obj, a coarse field (RMS target 3e-3): {} leaves, {} coefficients; before the post-process: true RMS {rms0:.3e}, max {max0:.3e}.\n",
        f0.leaf_count(),
        f0.coeffs.len()
    );
    println!(
        "| β | interfaces | CG iterations | time (s) | RMS jump before | RMS jump after | field change (RMS) | true RMS after | true max after |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for beta in [0.3, 3.0, 30.0, 300.0] {
        let mut f = f0.clone();
        let r = seam_bake::continuity::enforce(&mut f, beta)?;
        let c = container(&f, Precision::F64)?;
        let (rms, max) = true_error(&HpSdfRef::new(&c)?, &m.distance, &m.domain, 200_000);
        println!(
            "| {beta} | {} | {} | {:.1} | {:.3e} | {:.3e} | {:.3e} | {rms:.3e} | {max:.3e} |",
            r.interfaces, r.iterations, r.seconds, r.jump_before, r.jump_after, r.change
        );
    }
    Ok(())
}

fn dense(meshes: &Path) -> Res {
    println!("\n## hp-SDF against the dense trilinear grid of the same memory\n");
    let m = normalized(meshes, "bunny.obj")?;
    println!(
        "bunny.obj (normalized frame). For each hp-SDF, a dense f32 grid with at least as many bytes of samples; true errors on 200k uniform points, single-thread query times.\n"
    );
    println!(
        "| hp-SDF | bytes | RMS | max | value (ns) | dense grid | bytes | RMS | max | value (ns) | RMS ratio grid/hp |"
    );
    println!("|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|");
    // `DENSE_ONLY=residual`: only the rows of the residual estimate.
    let only_residual = std::env::var("DENSE_ONLY").is_ok_and(|v| v == "residual");
    for (target, truncation, residual) in [
        (2e-3, 1.0, false),
        (2e-3, 0.7, false),
        (5e-4, 1.0, false),
        (5e-4, 0.7, false),
        (2e-4, 1.0, false),
        (2e-4, 0.7, false),
        (5e-4, 0.7, true),
        (2e-4, 0.7, true),
    ] {
        if only_residual && !residual {
            continue;
        }
        let o = HpOptions {
            truncation,
            ..if residual {
                residual_options(target, &m.domain, 1.5)
            } else {
                rms_options(target, &m.domain)
            }
        };
        let (f, _, c) = m.bake(&o, Precision::F32)?;
        let bytes = field_bytes(&f, Precision::F32);
        let sdf = HpSdfRef::new(&c)?;
        let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 200_000);
        let (v, _) = query_times(&sdf, &m.domain);
        let (nodes, grms, gmax, gv) = dense_grid_of(&m, bytes)?;
        println!(
            "| RMS target {target:.0e}{}{}, {} leaves | {bytes} | {rms:.3e} | {max:.3e} | {v:.0} | {}×{}×{} | {} | {grms:.3e} | {gmax:.3e} | {gv:.0} | {:.1} |",
            if truncation < 1.0 {
                ", truncation 0.7"
            } else {
                ""
            },
            if residual { ", residual estimate" } else { "" },
            f.leaf_count(),
            nodes[0],
            nodes[1],
            nodes[2],
            nodes[0] as usize * nodes[1] as usize * nodes[2] as usize * 4,
            grms / rms
        );
    }
    Ok(())
}

/// The dense f32 grid over `m`'s domain with at least `bytes` bytes of samples: its nodes per
/// axis, true RMS and max error on 200k uniform points, and its value query time (ns).
fn dense_grid_of(m: &Normalized, bytes: usize) -> Res<([u32; 3], f64, f64, f64)> {
    // Cells along the longest axis such that the node count × 4 bytes ≥ the hp bytes.
    let e = m.domain.extent();
    let longest = e[0].max(e[1]).max(e[2]);
    let mut cells = 8u32;
    loop {
        let n = e.map(|l| ((l / longest * f64::from(cells)).round().max(1.0) + 1.0) as usize);
        if n[0] * n[1] * n[2] * 4 >= bytes {
            break;
        }
        cells += 1;
    }
    let g = bake_dense_grid(
        &|p| m.distance.distance(p),
        m.domain,
        cells,
        grid::Precision::F32,
    )?;
    let gbytes = g
        .writer(
            &g.manifest("bunny", Default::default()),
            SectionOptions::RAW,
        )?
        .to_bytes()?;
    let gc = Container::from_bytes(&gbytes)?;
    let field = DenseGridField::from_container(&gc)?;
    let pts = uniform_points(&m.domain, 200_000, 0xabcdef);
    let (mut se, mut gmax) = (0.0, 0.0f64);
    for p in &pts {
        let e = field.value(&Point3::from(*p)).unwrap_or(f64::NAN) - m.distance.distance(*p);
        se += e * e;
        gmax = gmax.max(e.abs());
    }
    let grms = (se / pts.len() as f64).sqrt();
    let qp: Vec<Point3<f64>> = uniform_points(&m.domain, 1 << 20, 77)
        .into_iter()
        .map(Point3::from)
        .collect();
    let gv = time_ns(qp.len(), 9, || {
        qp.iter().filter_map(|p| field.value(p)).sum()
    });
    Ok((g.nodes, grms, gmax, gv))
}

/// Quantized coefficients (`coefficient_quantization`) against f32 on the same fields: the
/// residual estimate, α = 1.5, truncation 0.7, bunny, at the RMS targets of `QUANT_TARGETS`
/// (comma-separated; default 2e-4 and 9.8e-5, the second chosen so that the quantized field
/// stays at or below 1e-4), with the dense grid of the quantized field's memory.
fn quantized(meshes: &Path) -> Res {
    println!("\n## Quantized coefficients\n");
    let m = normalized(meshes, "bunny.obj")?;
    let targets: Vec<f64> = std::env::var("QUANT_TARGETS")
        .unwrap_or_else(|_| "2e-4,9.8e-5".into())
        .split(',')
        .map(|t| t.trim().parse())
        .collect::<Result<_, _>>()?;
    println!(
        "bunny.obj, base grid 6³, residual estimate α = 1.5, no nearness, truncation 0.7; one bake per target stored both ways; true errors on 200k uniform points; queries single thread on 2²⁰ uniform points (min of 9 passes in each of 5 rounds interleaved over the two stores); the dense f32 grid with the quantized field's bytes.\n"
    );
    println!(
        "| RMS target | leaves | bake (s) | storage | bytes | true RMS | true max | value (ns) | value+gradient (ns) |"
    );
    println!("|---:|---:|---:|---|---:|---:|---:|---:|---:|");
    let mut grids = Vec::new();
    for &target in &targets {
        let o = HpOptions {
            truncation: 0.7,
            ..residual_options(target, &m.domain, 1.5)
        };
        let (f, secs, c32) = m.bake(&o, Precision::F32)?;
        let cq = container(&f, Precision::Quantized)?;
        let stores = [
            ("f32", Precision::F32, &c32),
            ("quantized", Precision::Quantized, &cq),
        ];
        let mut best = [(f64::INFINITY, f64::INFINITY); 2];
        for _ in 0..5 {
            for ((_, _, c), b) in stores.iter().zip(best.iter_mut()) {
                let (v, g) = query_times(&HpSdfRef::new(c)?, &m.domain);
                *b = (b.0.min(v), b.1.min(g));
            }
        }
        for ((name, precision, c), (v, g)) in stores.iter().zip(best) {
            let sdf = HpSdfRef::new(c)?;
            let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 200_000);
            let bytes = sdf_bake::field_bytes(&f, *precision);
            println!(
                "| {target:.2e} | {} | {secs:.0} | {name} | {bytes} | {rms:.3e} | {max:.3e} | {v:.0} | {g:.0} |",
                f.leaf_count()
            );
            if *precision == Precision::Quantized {
                grids.push((target, bytes, rms));
            }
        }
    }
    println!(
        "\n| RMS target | quantized bytes | hp RMS | dense grid | grid RMS | grid max | grid value (ns) | RMS ratio grid/hp |\n|---:|---:|---:|---|---:|---:|---:|---:|"
    );
    for (target, bytes, rms) in grids {
        let (n, grms, gmax, gv) = dense_grid_of(&m, bytes)?;
        println!(
            "| {target:.2e} | {bytes} | {rms:.3e} | {}×{}×{} | {grms:.3e} | {gmax:.3e} | {gv:.0} | {:.1} |",
            n[0],
            n[1],
            n[2],
            grms / rms
        );
    }
    Ok(())
}

/// Degree truncation (`degree_truncation`): the same targets with and without it, a sweep of
/// the factor, and the thesis settings.
fn truncation(meshes: &Path) -> Res {
    println!("\n## Degree truncation\n");
    let m = normalized(meshes, "bunny.obj")?;
    println!(
        "bunny.obj, base grid 6³, α = 8, f64 coefficients; refinement to F × τ, then leaf degrees lowered (cheapest error per saved coefficient first) back up to τ. True errors on 200k uniform points, query times single thread on 1M uniform points (min of 9).\n"
    );
    println!(
        "| settings | F | bake (s) | leaves | coefficients | bytes | degrees | estimated RMS | true RMS | true max | value (ns) | value+grad (ns) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|");
    let v = volume(&m.domain);
    let rows: Vec<(String, HpOptions, f64)> = [1e-3, 5e-4, 3e-4]
        .into_iter()
        .flat_map(|t| {
            let m = &m;
            [1.0, 0.9, 0.7, 0.5]
                .into_iter()
                .filter(move |&f| t == 5e-4 || f == 1.0 || f == 0.7)
                .map(move |f| {
                    (
                        format!("RMS target {t:.0e}, no nearness"),
                        HpOptions {
                            truncation: f,
                            ..rms_options(t, &m.domain)
                        },
                        f,
                    )
                })
        })
        .chain([1.0, 0.7].into_iter().map(|f| {
            (
                "thesis (τ = 1e-6, θ = 4)".to_owned(),
                HpOptions {
                    truncation: f,
                    ..HpOptions::default()
                },
                f,
            )
        }))
        .collect();
    for (name, o, f) in rows {
        let (field, secs, c) = m.bake(&o, Precision::F64)?;
        let sdf = HpSdfRef::new(&c)?;
        let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 200_000);
        let (qv, qg) = query_times(&sdf, &m.domain);
        println!(
            "| {name} | {f} | {secs:.1} | {} | {} | {} | {} | {:.3e} | {rms:.3e} | {max:.3e} | {qv:.0} | {qg:.0} |",
            field.leaf_count(),
            field.coeffs.len(),
            field_bytes(&field, Precision::F64),
            degrees(&field),
            (field.stats.unweighted_error / v).sqrt(),
        );
    }
    Ok(())
}

fn alpha(meshes: &Path) -> Res {
    println!("\n## The hp bias α (Eq. 5.8)\n");
    let m = normalized(meshes, "bunny.obj")?;
    println!(
        "bunny.obj, base grid 6³, no nearness weighting, RMS targets 1e-3 and 3e-4; f64 bytes; true errors on 200k points.\n"
    );
    println!(
        "| α | target | leaves | degrees | bytes | estimated RMS | true RMS | value query (ns) |"
    );
    println!("|---:|---:|---:|---|---:|---:|---:|---:|");
    for a in [1.0, 2.0, 4.0, 8.0, 16.0] {
        for target in [1e-3, 3e-4] {
            let o = HpOptions {
                alpha: a,
                ..rms_options(target, &m.domain)
            };
            let (f, _, c) = m.bake(&o, Precision::F64)?;
            let sdf = HpSdfRef::new(&c)?;
            let (rms, _) = true_error(&sdf, &m.distance, &m.domain, 200_000);
            let (v, _) = query_times(&sdf, &m.domain);
            let est = (f.stats.unweighted_error / volume(&m.domain)).sqrt();
            println!(
                "| {a} | {target:.0e} | {} | {} | {} | {est:.3e} | {rms:.3e} | {v:.0} |",
                f.leaf_count(),
                degrees(&f),
                field_bytes(&f, Precision::F64)
            );
        }
    }
    Ok(())
}

fn residual_options(rms: f64, domain: &Aabb, alpha: f64) -> HpOptions {
    HpOptions {
        estimate: ErrorEstimate::Residual,
        alpha,
        ..rms_options(rms, domain)
    }
}

/// The error estimate: Eq. 5.6 (top shell, α = 8) against the fit's residual with a sweep of
/// α, on the bunny (f32, truncation 0.7, as the dense-grid comparison), at the RMS targets
/// 5e-4 (the command line's default) and 2e-4 (nearest the accuracy target).
fn estimate(meshes: &Path) -> Res {
    println!("\n## Residual error estimate\n");
    let m = normalized(meshes, "bunny.obj")?;
    println!(
        "bunny.obj, base grid 6³, no nearness weighting, truncation 0.7, f32 bytes; true errors on 200k uniform points; bake times on 2 threads; queries single thread on 2²⁰ uniform points (min of 9 passes in each of 5 rounds interleaved over the fields, in this process).\n"
    );
    println!(
        "| estimate | α | RMS target | leaves | degrees | bytes | estimated RMS | true RMS | bake (s) | value (ns) | value+gradient (ns) |"
    );
    println!("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|");
    // `ESTIMATE_TARGET=5e-4`: one target only.
    let targets: Vec<f64> = match std::env::var("ESTIMATE_TARGET") {
        Ok(v) => vec![v.parse()?],
        Err(_) => vec![5e-4, 2e-4],
    };
    for &target in &targets {
        let runs =
            std::iter::once((false, 8.0)).chain([1.25, 1.5, 2.0, 3.0, 4.0, 8.0].map(|a| (true, a)));
        let mut rows = Vec::new();
        for (residual, a) in runs {
            let o = HpOptions {
                truncation: 0.7,
                ..if residual {
                    residual_options(target, &m.domain, a)
                } else {
                    rms_options(target, &m.domain)
                }
            };
            let (f, secs, c) = m.bake(&o, Precision::F32)?;
            let sdf = HpSdfRef::new(&c)?;
            let (rms, _) = true_error(&sdf, &m.distance, &m.domain, 200_000);
            let est = (f.stats.unweighted_error / volume(&m.domain)).sqrt();
            let row = format!(
                "| {} | {a} | {target:.0e} | {} | {} | {} | {est:.3e} | {rms:.3e} | {secs:.0} |",
                if residual {
                    "residual"
                } else {
                    "top shell (Eq. 5.6)"
                },
                f.leaf_count(),
                degrees(&f),
                field_bytes(&f, Precision::F32)
            );
            rows.push((row, c));
        }
        // Query times interleaved over the fields, minimum of 5 rounds: the machine's speed
        // drifts between bakes.
        let mut best = vec![(f64::INFINITY, f64::INFINITY); rows.len()];
        for _ in 0..5 {
            for ((_, c), b) in rows.iter().zip(best.iter_mut()) {
                let (v, g) = query_times(&HpSdfRef::new(c)?, &m.domain);
                *b = (b.0.min(v), b.1.min(g));
            }
        }
        for ((row, _), (v, g)) in rows.iter().zip(best) {
            println!("{row} {v:.0} | {g:.0} |");
        }
    }
    Ok(())
}

fn degrees(f: &HpField) -> String {
    match f.stats.degree_span() {
        Some((a, b)) => format!("{a}–{b}"),
        None => "-".into(),
    }
}

fn convergence(meshes: &Path) -> Res {
    println!("\n## Convergence (Fig. 5.2/5.3)\n");
    let bunny = normalized(meshes, "bunny.obj")?;
    let torus = Shape::torus();
    let torus_domain = Aabb::new([-1.1, -1.1, -0.5], [1.1, 1.1, 0.5]);
    let torus_phi = |p: [f64; 3]| torus.distance(p);
    let cases: [(&str, &dyn SignedDistance, Aabb, &[f64]); 2] = [
        (
            "torus",
            &torus_phi,
            torus_domain,
            &[1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5],
        ),
        (
            "bunny",
            &bunny.distance,
            bunny.domain,
            &[1e-2, 3e-3, 1e-3, 5e-4, 3e-4],
        ),
    ];
    for (name, phi, domain, targets) in cases {
        println!("### {name}\n");
        println!(
            "Squared L2 error over the domain (Σε_e estimated, and measured on 100k points × volume) against the number of coefficients; no nearness weighting, base grid 4³ (torus) or 6³ (bunny).\n"
        );
        println!("| method | RMS target | coefficients | estimated L2² | true L2² | bake (s) |");
        println!("|---|---:|---:|---:|---:|---:|");
        let mut series: Vec<Series> = Vec::new();
        for (method, p0, pmax) in [("hp", 2u32, 30u32), ("h2", 2, 2), ("h1", 1, 1)] {
            let mut est = Vec::new();
            let mut truth = Vec::new();
            for &t in targets {
                let mut o = rms_options(t, &domain);
                o.initial_degree = p0;
                o.max_degree = pmax;
                o.base_grid = if name == "torus" {
                    [4, 4, 4]
                } else {
                    [6, 6, 6]
                };
                o.max_coefficients = 6_000_000;
                let start = Instant::now();
                let f = hp_fit::build(phi, domain, &o, &mut |_| {})?;
                let secs = start.elapsed().as_secs_f64();
                let c = container(&f, Precision::F64)?;
                let sdf = HpSdfRef::new(&c)?;
                let (rms, _) = true_error(&sdf, phi, &domain, 100_000);
                let true_l2 = rms * rms * volume(&domain);
                println!(
                    "| {method} | {t:.0e} | {} | {:.3e} | {true_l2:.3e} | {secs:.1} |",
                    f.coeffs.len(),
                    f.stats.unweighted_error
                );
                est.push((f.coeffs.len() as f64, f.stats.unweighted_error));
                truth.push((f.coeffs.len() as f64, true_l2));
                if f.stats.stop == hp_fit::StopReason::CoefficientLimit {
                    break;
                }
            }
            series.push((method.to_owned(), est, truth));
        }
        plot_convergence(name, &series)?;
        println!("\n![convergence {name}](convergence-{name}.png)\n");
    }
    Ok(())
}

/// One method's convergence curve: name, (coefficients, estimated L2²), (coefficients, true L2²).
type Series = (String, Vec<(f64, f64)>, Vec<(f64, f64)>);

fn plot_convergence(name: &str, series: &[Series]) -> Res {
    let path = format!("docs/results/convergence-{name}.png");
    let root = BitMapBackend::new(&path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.1.iter().chain(&s.2).copied())
        .collect();
    let (xmin, xmax) = all
        .iter()
        .fold((f64::INFINITY, 0.0f64), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (ymin, ymax) = all
        .iter()
        .fold((f64::INFINITY, 0.0f64), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{name}: squared L2 error vs coefficients"),
            ("sans-serif", 24),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (xmin * 0.8..xmax * 1.25).log_scale(),
            (ymin * 0.5..ymax * 2.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("#DOF (coefficients)")
        .y_desc("squared L2 error")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    let colors = [RED, BLUE, GREEN];
    for (i, (method, est, truth)) in series.iter().enumerate() {
        let c = colors[i % colors.len()];
        chart
            .draw_series(LineSeries::new(truth.iter().copied(), c.stroke_width(2)))?
            .label(format!("{method} true"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        chart.draw_series(truth.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
        chart
            .draw_series(LineSeries::new(est.iter().copied(), c.mix(0.5)))?
            .label(format!("{method} estimated"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.mix(0.5)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn table52(meshes: &Path) -> Res {
    println!("\n## Table 5.2 (thesis settings)\n");
    println!(
        "Normalized to [-1,1] (longest side), domain +0.1 on every side, p_max 30, l_max 10, polynomial nearness weighting θ = 4, thesis stopping criterion Σκε ≤ τ, α = 8, f64 coefficients, 2 threads. True errors on 500k uniform points; query times single thread on 1M uniform points (min of 9), batched = `distances` over 1M points on 2 threads.\n"
    );
    println!(
        "| mesh | base grid | τ | bake (s) | leaves | memory | degrees (leaves) | depths (leaves) | true RMS | true max | value (ns) | value+grad (ns) | batched value (ns/point) |"
    );
    println!("|---|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|");
    for (name, base, tau) in [("bunny.obj", 6u32, 1e-6), ("dragon.obj", 10, 1e-7)] {
        let m = normalized(meshes, name)?;
        let o = HpOptions {
            base_grid: [base; 3],
            tolerance: tau,
            ..HpOptions::default()
        };
        let (f, secs, c) = m.bake(&o, Precision::F64)?;
        let sdf = HpSdfRef::new(&c)?;
        let (rms, max) = true_error(&sdf, &m.distance, &m.domain, 500_000);
        let (v, g) = query_times(&sdf, &m.domain);
        let pts: Vec<Point3<f64>> = uniform_points(&m.domain, 1 << 20, 5)
            .into_iter()
            .map(Point3::from)
            .collect();
        let mut out = vec![0.0; pts.len()];
        let batched = time_ns(pts.len(), 9, || {
            sdf.distances(&pts, &mut out);
            out[0]
        });
        let hist = |h: &[(u64, f64)]| {
            h.iter()
                .enumerate()
                .filter(|(_, x)| x.0 > 0)
                .map(|(d, x)| format!("{d}: {} ({:.0} %)", x.0, 100.0 * x.1))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "| {name} ({} v / {} f) | {base}³ | {tau:.0e} | {secs:.1} | {} | {:.2} MB | {} | {} | {rms:.3e} | {max:.3e} | {v:.0} | {g:.0} | {batched:.0} |",
            m.vertices,
            m.triangles,
            f.leaf_count(),
            field_bytes(&f, Precision::F64) as f64 / 1e6,
            hist(&f.stats.degree_histogram),
            hist(&f.stats.depth_histogram),
        );
        // The exact BVH query on the same points, for the ratio.
        let exact = time_ns(100_000, 3, || {
            pts[..100_000]
                .iter()
                .map(|p| m.distance.distance([p.x, p.y, p.z]))
                .sum()
        });
        println!(
            "\n{name}: exact BVH query {exact:.0} ns per point (single thread) → hp-SDF value query is {:.0}× faster.\n",
            exact / v
        );
    }
    Ok(())
}

/// Where the true error of an RMS-targeted bunny field sits: the share of the squared error
/// carried by the worst points, by points near the medial axis or creases (the exact
/// distance's second difference over ±0.01 along some axis, divided by 0.01, above 0.2:
/// within about 0.01 of a kink), and by distance to the surface. The target is
/// `BREAKDOWN_RMS` (default 2e-4), truncation 0.7, f32, as in the dense-grid comparison.
fn breakdown(meshes: &Path) -> Res {
    use rayon::prelude::*;
    let m = normalized(meshes, "bunny.obj")?;
    let target: f64 = std::env::var("BREAKDOWN_RMS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2e-4);
    // BREAKDOWN_ESTIMATE=residual: the residual estimate with α = 1.5.
    let residual = std::env::var("BREAKDOWN_ESTIMATE").is_ok_and(|v| v == "residual");
    let o = HpOptions {
        truncation: 0.7,
        ..if residual {
            residual_options(target, &m.domain, 1.5)
        } else {
            rms_options(target, &m.domain)
        }
    };
    let (f, _, c) = m.bake(&o, Precision::F32)?;
    let sdf = HpSdfRef::new(&c)?;
    let pts = uniform_points(&m.domain, 200_000, 0xabcdef);
    let h = 0.01;
    // (squared error, exact distance, kink indicator) per point.
    let rows: Vec<(f64, f64, f64)> = pts
        .par_iter()
        .map(|p| {
            let d = m.distance.distance(*p);
            let e = sdf.field_distance(*p) - d;
            let mut k = 0.0f64;
            for a in 0..3 {
                let (mut q1, mut q2) = (*p, *p);
                q1[a] += h;
                q2[a] -= h;
                k = k.max((m.distance.distance(q1) + m.distance.distance(q2) - 2.0 * d).abs() / h);
            }
            (e * e, d, k)
        })
        .collect();
    let total: f64 = rows.iter().map(|r| r.0).sum();
    let n = rows.len() as f64;
    println!(
        "\n## Where the error sits (RMS target {target:.0e}, truncation 0.7, f32)\n\nbunny.obj, {} leaves, {} bytes, true RMS {:.3e} on {} uniform points.\n",
        f.leaf_count(),
        field_bytes(&f, Precision::F32),
        (total / n).sqrt(),
        rows.len()
    );
    let mut es: Vec<f64> = rows.iter().map(|r| r.0).collect();
    es.sort_by(|a, b| b.total_cmp(a));
    println!("| worst points | share of the squared error |\n|---:|---:|");
    for frac in [0.001, 0.01, 0.1, 0.5] {
        let k = (frac * n) as usize;
        println!(
            "| {} % | {:.1} % |",
            frac * 100.0,
            es[..k].iter().sum::<f64>() / total * 100.0
        );
    }
    let share = |keep: &dyn Fn(&(f64, f64, f64)) -> bool| {
        let sel: Vec<&(f64, f64, f64)> = rows.iter().filter(|r| keep(r)).collect();
        let se: f64 = sel.iter().map(|r| r.0).sum();
        (
            sel.len() as f64 / n * 100.0,
            se / total * 100.0,
            (se / sel.len().max(1) as f64).sqrt(),
        )
    };
    println!(
        "\n| points | share of points | share of the squared error | RMS there |\n|---|---:|---:|---:|"
    );
    let (a, b, r) = share(&|r| r.2 < 0.2);
    println!("| smooth within ±0.01 (indicator < 0.2) | {a:.1} % | {b:.1} % | {r:.2e} |");
    let (a, b, r) = share(&|r| r.2 >= 0.2);
    println!("| within about 0.01 of a kink | {a:.1} % | {b:.1} % | {r:.2e} |");
    for (lo, hi) in [(0.0, 0.02), (0.02, 0.1), (0.1, 0.3), (0.3, 10.0)] {
        let (a, b, r) = share(&|r| r.1.abs() >= lo && r.1.abs() < hi);
        println!("| {lo} ≤ abs(d) < {hi} | {a:.1} % | {b:.1} % | {r:.2e} |");
    }
    Ok(())
}
