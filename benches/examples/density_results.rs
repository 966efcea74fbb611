//! Reproduces the density-map experiments of thesis chapter 7 for `docs/results/density-maps.md`.
//!
//! ```text
//! cargo run --release -p seam-benches --example density_results -- EXPERIMENT [MESH_DIR]
//! ```
//!
//! EXPERIMENT is `linear-cubic`, `linear-cubic-2d`, `bunny`, `dragon` or `all`; MESH_DIR defaults to
//! `../shared/assets/meshes`. Markdown goes to standard output, the plot to
//! `docs/results/density-linear-vs-cubic.png`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;
use plotters::prelude::*;
use seam_bake::density_bake::{
    self, CellSpec, CubatureRule, DensityBake, DensityOptions, boundary_density,
};
use seam_bake::distance::{MeshDistance, SignMode};
use seam_bake::hp_fit::SignedDistance;
use seam_bake::mesh::TriangleMesh;
use seam_bake::sdf_bake;
use seam_formats::{Aabb, Container, Manifest};
use seam_runtime::boundary::DensityMapRef;
use seam_tests::density_reference::{
    circle_density, serendipity_12, serendipity_12_node, sphere_density,
};

type Res<T = ()> = Result<T, Box<dyn std::error::Error>>;

const RHO0: f64 = 1000.0;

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
    if all || what == "linear-cubic" {
        linear_cubic()?;
    }
    if all || what == "linear-cubic-2d" {
        linear_cubic_2d()?;
    }
    if all || what == "bunny" {
        bunny(&meshes)?;
    }
    if all || what == "dragon" {
        dragon(&meshes)?;
    }
    Ok(())
}

/// Uniform points of `domain` where `band(p)` holds.
fn band_points(
    domain: &Aabb,
    n: usize,
    seed: u64,
    band: impl Fn([f64; 3]) -> bool,
) -> Vec<[f64; 3]> {
    seam_benches::uniform_points_where(domain, n, seed, band)
}

fn open(bake: &DensityBake) -> Res<Container> {
    let bytes = bake.with_writer(&Manifest::new("density-map"), |w| w.to_bytes())?;
    Ok(Container::from_bytes(&bytes)?)
}

/// Trilinear interpolation of a lattice of exact ρB values (spacing `h` from `min`).
struct Linear {
    min: [f64; 3],
    h: f64,
    n: [usize; 3],
    rho: Vec<f64>,
}

impl Linear {
    fn sample(&self, p: [f64; 3]) -> f64 {
        let mut c = [0usize; 3];
        let mut t = [0.0; 3];
        for a in 0..3 {
            let x = ((p[a] - self.min[a]) / self.h).clamp(0.0, (self.n[a] - 1) as f64 - 1e-9);
            c[a] = x as usize;
            t[a] = x - c[a] as f64;
        }
        let mut v = 0.0;
        for d in 0..8 {
            let b = [d & 1, d >> 1 & 1, d >> 2 & 1];
            let w: f64 = (0..3)
                .map(|a| if b[a] == 1 { t[a] } else { 1.0 - t[a] })
                .product();
            let i = c[0] + b[0] + self.n[0] * (c[1] + b[1] + self.n[1] * (c[2] + b[2]));
            v += w * self.rho[i];
        }
        v
    }
}

/// "Linear vs. Cubic Density Maps": a ball of radius 1, r = 0.1, at equal node counts.
fn linear_cubic() -> Res {
    let (radius, r) = (1.0, 0.1);
    let sphere = |p: [f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - radius;
    // Fine radial table of the reference (its own error ≪ what is measured).
    let table: Vec<f64> = (0..=8192)
        .map(|i| sphere_density(i as f64 * 2.0 / 8192.0, radius, r, RHO0))
        .collect();
    let reference = |d: f64| {
        let u = (d / (2.0 / 8192.0)).clamp(0.0, 8191.999);
        let i = u as usize;
        table[i] + (u - i as f64) * (table[i + 1] - table[i])
    };
    let bounds = Aabb::new([-radius; 3], [radius; 3]);
    let points = band_points(&Aabb::new([-1.25; 3], [1.25; 3]), 20_000, 7, |p| {
        let d = sphere(p);
        d > -r && d < 2.0 * r
    });
    println!("## Linear vs. cubic density maps\n");
    println!(
        "Solid ball of radius 1, support radius r = 0.1, ρ0 = 1000. Cubic: the density map \
(32-node serendipity cells, bake tolerance 1e-3). Linear: trilinear interpolation of *exact* ρB \
values on a lattice with the same number of nodes (7 nodes per cubic owner ⇒ linear spacing \
h/7^(1/3)) — the best case for linear. Errors on 20 000 uniform points of the shell −r < Φ < 2r, \
against the analytic reference; relative error |e|/ρ0.\n"
    );
    println!(
        "| cubic h | cubic nodes stored | cubic mean rel. error | cubic max | linear h | linear nodes (in band) | linear mean rel. error | linear max | linear / cubic |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut series = (Vec::new(), Vec::new());
    for h in [0.2, 0.1, 0.0667, 0.05] {
        let o = DensityOptions {
            radius: r,
            rest_density: RHO0,
            cells: CellSpec::Size(h),
            tolerance: 1e-3,
            ..DensityOptions::default()
        };
        let bake = density_bake::bake(&sphere, bounds, &o, &mut |_, _| {})?;
        let c = open(&bake)?;
        let map = DensityMapRef::new(&c)?;
        let hl = h / 7f64.cbrt();
        let lo = bake.domain.min;
        let n = bake.domain.extent().map(|e| (e / hl).ceil() as usize + 1);
        let mut rho = Vec::with_capacity(n[0] * n[1] * n[2]);
        let mut band_nodes = 0usize;
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let p = [
                        lo[0] + i as f64 * hl,
                        lo[1] + j as f64 * hl,
                        lo[2] + k as f64 * hl,
                    ];
                    let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    if d - radius < 2.0 * r + hl && d - radius > -r - hl {
                        band_nodes += 1;
                    }
                    rho.push(reference(d));
                }
            }
        }
        let lin = Linear {
            min: lo,
            h: hl,
            n,
            rho,
        };
        let (mut ec, mut el, mut mc, mut ml) = (0.0, 0.0, 0.0f64, 0.0f64);
        for p in &points {
            let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let exact = reference(d);
            let a = (map.sample(&Point3::from(*p)).rho - exact).abs() / RHO0;
            let b = (lin.sample(*p) - exact).abs() / RHO0;
            ec += a;
            el += b;
            mc = mc.max(a);
            ml = ml.max(b);
        }
        let m = points.len() as f64;
        let nodes_stored = bake.stats.slots * 64 * 7;
        println!(
            "| {h} | {} ({} integrated) | {:.3e} | {mc:.2e} | {hl:.4} | {band_nodes} | {:.3e} | {ml:.2e} | {:.1} |",
            nodes_stored,
            bake.stats.integrated_nodes,
            ec / m,
            el / m,
            el / ec
        );
        series.0.push((h, ec / m));
        series.1.push((h, el / m));
    }
    plot(&series)?;
    println!("\n![linear vs cubic](density-linear-vs-cubic.png)\n");
    Ok(())
}

/// The thesis' 2-D experiment ("Linear vs. Cubic Density Maps"): the solid disc of radius 1,
/// r = 0.1, over [−1.3, 1.3]²; cubic: 12-node serendipity cells of exact node values; linear:
/// bilinear cells of exact node values on a lattice with the same node count.
fn linear_cubic_2d() -> Res {
    let (radius, r) = (1.0, 0.1);
    let (lo_d, hi_d, samples) = (0.6, 1.5, 8192);
    let t = Instant::now();
    let table: Vec<f64> = (0..=samples)
        .map(|i| {
            circle_density(
                lo_d + (hi_d - lo_d) * i as f64 / samples as f64,
                radius,
                r,
                RHO0,
            )
        })
        .collect();
    let table_secs = t.elapsed().as_secs_f64();
    let reference = |p: [f64; 2]| {
        let d = (p[0] * p[0] + p[1] * p[1]).sqrt();
        if d >= radius + 2.0 * r {
            return 0.0;
        }
        let u = ((d - lo_d) / (hi_d - lo_d) * samples as f64).clamp(0.0, samples as f64 - 1e-9);
        let i = u as usize;
        table[i] + (u - i as f64) * (table[i + 1] - table[i])
    };
    let (min, side) = (-1.3, 2.6);
    // Uniform points of the band in the plane z = 0.
    let plane = Aabb::new([min, min, 0.0], [min + side, min + side, 0.0]);
    let points: Vec<[f64; 2]> = band_points(&plane, 20_000, 13, |p| {
        let phi = (p[0] * p[0] + p[1] * p[1]).sqrt() - radius;
        phi > -r && phi < 2.0 * r
    })
    .into_iter()
    .map(|p| [p[0], p[1]])
    .collect();
    // The cell of p on a grid of `cells`² cells, p's coordinates in it on [0, 1)², the size.
    let locate = |cells: usize, p: [f64; 2]| {
        let h = side / cells as f64;
        let mut cell = [0usize; 2];
        let mut x = [0.0; 2];
        for a in 0..2 {
            let u = ((p[a] - min) / h).clamp(0.0, cells as f64 - 1e-9);
            cell[a] = u as usize;
            x[a] = u - cell[a] as f64;
        }
        (cell, x, h)
    };
    // Cubic: the 12 nodes' exact values.
    let cubic = |n: usize, p: [f64; 2]| {
        let (cell, x, h) = locate(n, p);
        let shape = serendipity_12(2.0 * x[0] - 1.0, 2.0 * x[1] - 1.0);
        (0..12)
            .map(|i| {
                let q = serendipity_12_node(i);
                let at = [0, 1].map(|a| min + h * (cell[a] as f64 + 0.5 * (q[a] + 1.0)));
                shape[i] * reference(at)
            })
            .sum::<f64>()
    };
    let bilinear = |m: usize, p: [f64; 2]| {
        let (cell, x, h) = locate(m, p);
        let at = |i: usize, j: usize| {
            reference([
                min + h * (cell[0] + i) as f64,
                min + h * (cell[1] + j) as f64,
            ])
        };
        (1.0 - x[1]) * ((1.0 - x[0]) * at(0, 0) + x[0] * at(1, 0))
            + x[1] * ((1.0 - x[0]) * at(0, 1) + x[0] * at(1, 1))
    };
    println!("## Linear vs. cubic density maps in 2-D (the thesis' experiment)\n");
    println!(
        "Solid disc of radius 1, support radius r = 0.1, ρ0 = 1000, 2-D cubic spline kernel, grid over \
[−1.3, 1.3]². Cubic: 12-node serendipity quadrilaterals (2-D form of Eq. 7.7–7.8) on n² cells; linear: \
bilinear cells on m² cells with the same number of nodes ((m + 1)² ≈ (n + 1)² + 4n(n + 1)). Both \
interpolate *exact* node values (a radial table of Eq. 7.5 by nested Gauss–Legendre, {} entries, \
{table_secs:.1} s), so the errors are the interpolants' own. 20 000 uniform points of the band \
−r < Φ < 2r; error |e| / ρ0. The thesis reports 1.06e-2 (linear, 101² cells) and 3.04e-3 \
(cubic, 45² cells).\n",
        samples + 1
    );
    println!(
        "| cubic cells | cubic h / r | nodes | cubic mean error | cubic max | linear cells | linear nodes | linear mean error | linear max | linear / cubic |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut series = (Vec::new(), Vec::new());
    for n in [15usize, 23, 30, 45, 60, 90] {
        let nodes = (n + 1) * (n + 1) + 4 * n * (n + 1);
        let m = ((nodes as f64).sqrt().round() as usize)
            .saturating_sub(1)
            .max(1);
        let (mut ec, mut el, mut mc, mut ml) = (0.0, 0.0, 0.0f64, 0.0f64);
        for &p in &points {
            let exact = reference(p);
            let a = (cubic(n, p) - exact).abs() / RHO0;
            let b = (bilinear(m, p) - exact).abs() / RHO0;
            ec += a;
            el += b;
            mc = mc.max(a);
            ml = ml.max(b);
        }
        let k = points.len() as f64;
        let h = side / n as f64;
        println!(
            "| {n}² | {:.2} | {nodes} | {:.3e} | {mc:.2e} | {m}² | {} | {:.3e} | {ml:.2e} | {:.1} |",
            h / r,
            ec / k,
            (m + 1) * (m + 1),
            el / k,
            el / ec
        );
        series.0.push((h, ec / k));
        series.1.push((h, el / k));
    }
    plot_curves(
        &series,
        "docs/results/density-linear-vs-cubic-2d.png",
        "Disc R = 1, r = 0.1 (2-D): mean |ρB error| / ρ0",
        "cubic cell size h (linear cells: equal node count)",
        ("cubic serendipity (12 nodes)", "bilinear"),
        (0.02, 0.2),
    )?;
    println!("\n![linear vs cubic, 2-D](density-linear-vs-cubic-2d.png)\n");
    Ok(())
}

/// (cell size, mean error) points: cubic, then linear.
type Curves = (Vec<(f64, f64)>, Vec<(f64, f64)>);

fn plot(series: &Curves) -> Res {
    plot_curves(
        series,
        "docs/results/density-linear-vs-cubic.png",
        "Sphere R = 1, r = 0.1: mean |ρB error| / ρ0",
        "cubic cell size h (linear spacing h / 7^(1/3), equal nodes)",
        ("cubic serendipity", "trilinear, exact nodes"),
        (0.04, 0.25),
    )
}

/// A log–log plot of the two curves of `series` to `path`.
fn plot_curves(
    series: &Curves,
    path: &str,
    caption: &str,
    x_desc: &str,
    names: (&str, &str),
    x_range: (f64, f64),
) -> Res {
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let all: Vec<f64> = series.0.iter().chain(&series.1).map(|p| p.1).collect();
    let (lo, hi) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (x_range.0..x_range.1).log_scale(),
            (lo * 0.5..hi * 2.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("mean relative error")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    for (data, name, color) in [(&series.0, names.0, BLUE), (&series.1, names.1, RED)] {
        chart
            .draw_series(LineSeries::new(data.iter().copied(), color.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart.draw_series(data.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// A closed mesh normalized to [-1, 1] (longest side) and its exact distance.
fn normalized(path: &Path) -> Res<(MeshDistance, Aabb)> {
    let mut mesh = TriangleMesh::load(path)?;
    let b = mesh.bounds().ok_or("empty mesh")?;
    let n = sdf_bake::normalization(&b);
    mesh.transform(n.scale, n.translation);
    let nb = mesh.bounds().ok_or("empty mesh")?;
    Ok((MeshDistance::new(&mesh, SignMode::PseudoNormal), nb))
}

/// Bunny, normalized, r = 0.1, 50³ cells (Discregrid's comparison setting).
fn bunny(meshes: &Path) -> Res {
    let path = meshes.join("bunny.obj");
    let (exact, bounds) = normalized(&path)?;
    let r = 0.1;
    println!("## Bunny, 50³ cells, r = 0.1 (normalized)\n");
    println!(
        "bunny.obj normalized to [-1, 1] (longest side), support radius 0.1, 50³ cells over the \
padded box, f32 nodes, 2 threads. Reference: direct adaptive integration of Eq. 7.5 with the \
exact mesh distance (tolerance 1e-4 relative, up to 3·10⁵ evaluations) at 100 uniform points of \
the band −r < Φ < 2r. Error = |map − reference| / ρ0.\n"
    );
    let reference_points = band_points(
        &Aabb::new(
            bounds.min.map(|v| v - 2.0 * r),
            bounds.max.map(|v| v + 2.0 * r),
        ),
        100,
        11,
        |p| {
            let d = exact.distance(p);
            d > -r && d < 2.0 * r
        },
    );
    let phi = |p: [f64; 3]| exact.distance(p);
    let t = Instant::now();
    let reference: Vec<f64> = {
        use rayon::prelude::*;
        reference_points
            .par_iter()
            .map(|&p| boundary_density(&phi, p, r, RHO0, 1e-4, 300_000).0)
            .collect()
    };
    let ref_s = t.elapsed().as_secs_f64();
    println!("(reference: {ref_s:.0} s)\n");
    println!(
        "| Φ source | tolerance | bake (s) | kept cells | integrated nodes | evaluations / node | bytes | bytes / kept cell | mean error | max error | mean estimate |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (rule, tol) in [
        (CubatureRule::GaussKronrod5, 1e-1),
        (CubatureRule::GaussKronrod5, 1e-2),
        (CubatureRule::GaussKronrod7, 1e-1),
        (CubatureRule::GaussKronrod7, 1e-2),
    ] {
        let o = DensityOptions {
            radius: r,
            rest_density: RHO0,
            cells: CellSpec::Resolution([50, 50, 50]),
            tolerance: tol,
            rule,
            ..DensityOptions::default()
        };
        let t = Instant::now();
        let bake = density_bake::bake(&exact, bounds, &o, &mut |_, _| {})?;
        let secs = t.elapsed().as_secs_f64();
        let name = format!("exact mesh distance, {rule:?}");
        report_row(&name, tol, secs, &bake, &reference_points, &reference)?;
    }
    // Φ from an hp-SDF of the bunny (RMS 5e-4, the `seam bake sdf` default) instead of the
    // exact distance.
    let domain = Aabb::new(bounds.min.map(|v| v - 0.1), bounds.max.map(|v| v + 0.1));
    let t = Instant::now();
    let field = seam_bake::hp_fit::build(
        &exact,
        domain,
        &seam_tests::rms_options(5e-4, &domain),
        &mut |_| {},
    )?;
    let sdf_secs = t.elapsed().as_secs_f64();
    let bytes = sdf_bake::with_writer(
        &field,
        seam_formats::hp_sdf::FrameMap::IDENTITY,
        seam_formats::hp_sdf::FrameMap::IDENTITY,
        sdf_bake::Precision::F32,
        &Manifest::new("hp-sdf"),
        |w| w.to_bytes(),
    )?;
    let container = Container::from_bytes(&bytes)?;
    let sdf = seam_runtime::sdf::HpSdfRef::new(&container)?;
    let hp_phi = |p: [f64; 3]| sdf.distance(&Point3::from(p));
    for tol in [1e-1, 1e-2] {
        let o = DensityOptions {
            radius: r,
            rest_density: RHO0,
            cells: CellSpec::Resolution([50, 50, 50]),
            tolerance: tol,
            ..DensityOptions::default()
        };
        let t = Instant::now();
        let bake = density_bake::bake(&hp_phi, bounds, &o, &mut |_, _| {})?;
        let secs = t.elapsed().as_secs_f64();
        report_row(
            &format!("hp-SDF (RMS 5e-4, baked in {sdf_secs:.0} s), GaussKronrod7"),
            tol,
            secs,
            &bake,
            &reference_points,
            &reference,
        )?;
    }
    Ok(())
}

fn report_row(
    source: &str,
    tol: f64,
    secs: f64,
    bake: &DensityBake,
    points: &[[f64; 3]],
    reference: &[f64],
) -> Res {
    let c = open(bake)?;
    let map = DensityMapRef::new(&c)?;
    let (mut mean, mut max) = (0.0, 0.0f64);
    for (p, r) in points.iter().zip(reference) {
        let e = (map.sample(&Point3::from(*p)).rho - r).abs() / RHO0;
        mean += e;
        max = max.max(e);
    }
    mean /= points.len() as f64;
    let s = &bake.stats;
    println!(
        "| {source} | {tol:.0e} | {secs:.1} | {} | {} | {:.0} | {} | {:.1} | {mean:.2e} | {max:.2e} | {:.2e} |",
        s.kept_cells,
        s.integrated_nodes,
        s.integrand_evaluations as f64 / s.integrated_nodes.max(1) as f64,
        bake.bytes(),
        bake.bytes() as f64 / s.kept_cells.max(1) as f64,
        s.mean_error
    );
    Ok(())
}

/// Dragon at 200 × 160 × 100 cells (thesis Fig. 7.8).
fn dragon(meshes: &Path) -> Res {
    let path = meshes.join("dragon.obj");
    let (exact, bounds) = normalized(&path)?;
    let r = 0.05;
    let o = DensityOptions {
        radius: r,
        rest_density: RHO0,
        cells: CellSpec::Resolution([200, 160, 100]),
        tolerance: 0.1,
        ..DensityOptions::default()
    };
    let t = Instant::now();
    let bake = density_bake::bake(&exact, bounds, &o, &mut |_, _| {})?;
    let secs = t.elapsed().as_secs_f64();
    let s = &bake.stats;
    let [nx, ny, nz] = bake.grid.map(|v| v as u64);
    let owners = (nx + 1) * (ny + 1) * (nz + 1);
    // Without culling: every owner's 7 nodes × 2 f32 fields.
    let dense = owners * 7 * 2 * 4;
    // Discregrid's layout: 32 u32 node indices per cell plus a dense cell map (u32), and the
    // nodes of the kept cells (2 f64 fields per node in its density map).
    let discregrid_kept = s.kept_cells * 32 * 4 + nx * ny * nz * 4 + s.integrated_nodes * 2 * 8;
    let discregrid_dense = nx * ny * nz * 32 * 4 + owners * 7 * 2 * 8;
    println!("## Dragon, 200 × 160 × 100 cells\n");
    println!(
        "dragon.obj normalized to [-1, 1], r = {r}, bake tolerance 0.1 (the default), f32 nodes, 2 threads: \
bake {secs:.1} s; {} of {} cells kept ({:.1} %), {} nodes integrated, {:.0} evaluations per node.\n",
        s.kept_cells,
        s.cells,
        100.0 * s.kept_cells as f64 / s.cells as f64,
        s.integrated_nodes,
        s.integrand_evaluations as f64 / s.integrated_nodes.max(1) as f64
    );
    println!("| layout | bytes | bytes / kept cell |");
    println!("|---|---:|---:|");
    let row = |name: &str, b: u64| {
        println!(
            "| {name} | {b} ({:.1} MB) | {:.1} |",
            b as f64 / 1e6,
            b as f64 / s.kept_cells as f64
        );
    };
    row(
        "Seam, culled (bricks of 4³ owners, no per-cell indices)",
        bake.bytes() as u64,
    );
    row("Seam layout without culling (every owner, f32)", dense);
    row(
        "Discregrid layout, culled (32 u32 per kept cell + dense cell map + f64 nodes)",
        discregrid_kept,
    );
    row("Discregrid layout without culling", discregrid_dense);
    println!();
    Ok(())
}
