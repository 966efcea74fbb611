//! `seam bake density-map`: a boundary (mesh or hp-SDF asset) into a density map (chapter 7).

use std::path::PathBuf;
use std::sync::Arc;

use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use nalgebra::Point3;
use seam_bake::density_bake::{
    self, CellSpec, CubatureRule, DensityBake, DensityOptions, NodePrecision,
};
use seam_bake::distance::{MeshDistance, SignMode};
use seam_bake::mesh::TriangleMesh;
use seam_bake::mesh_check;
use seam_bake::sdf_bake;
use seam_formats::{AssetKind, Container, Manifest, Source};
use seam_runtime::sdf::HpSdf;
use serde_json::{Map, Value, json};

use super::bake_sdf::SignArg;
use super::{CliResult, Failure, write_error};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "The boundary is a closed triangle mesh (.obj, .ply, .stl; Φ from the exact \
distance, sign from pseudo-normals or --sign winding) or an hp-SDF asset baked by `seam bake sdf` \
(Φ from the field: much cheaper, and as accurate as the field; docs/results/density-maps.md). \
Units are the mesh's own (or the hp-SDF's query frame).\n\n\
The grid covers the boundary's bounding box padded by 2r + |T| + one cell on every side; only \
cells with Φ_min < 2r and Φ_max > −r are stored, each cell's Φ range bounded from its centre value \
and the 1-Lipschitz property of a distance, so no cell a particle can reach is culled. ρB (Eq. 7.5, \
γ of Eq. 7.6, cubic spline kernel of support r) is integrated at every node of a kept cell by \
adaptive Gauss–Kronrod quadrature in spherical coordinates, to --tolerance × ρ0 per node \
within a budget of 7 boxes of 343 points (nodes left above it are counted in the summary).\n\n\
The tolerance bounds the error estimate |K7 − G3| of each node's tensor Gauss–Kronrod \
cubature, which is the error of the cruder G3 result; the stored K7 result is about ten times \
more accurate (docs/results/density-maps.md: on the bunny at r = 0.1 and 50³ cells, 0.1 gives a \
mean total error of 0.15 % of ρ0, against 0.12 % at 0.01 for 2.2× the time).\n\n\
Defaults: ρ0 = 1000, cells of size r/2 (the thesis' inclined plane used r/4), tolerance 0.1, \
f32 storage.\n\n\
Examples:\n  seam bake density-map bunny.obj -o bunny-density.seam --support-radius 0.1\n  \
seam bake density-map bunny-sdf.seam -o bunny-density.seam --support-radius 0.1 --resolution 50 50 50\n  \
seam bake density-map tank.obj -o tank.seam --support-radius 0.02 --invert --volume-map"
)]
pub(crate) struct DensityArgs {
    /// The boundary: a mesh (.obj, .ply, .stl) or an hp-SDF asset (.seam).
    input: PathBuf,
    /// Where to write the asset.
    #[arg(short, long)]
    output: PathBuf,
    /// Print the summary as one JSON object (output, bytes, kind, source, parameters,
    /// stats) instead of text.
    #[arg(long)]
    json: bool,
    /// Kernel support radius r of the fluid (mesh units).
    #[arg(long, value_name = "R")]
    support_radius: f64,
    /// Cubic cells of this size (default: r / 2).
    #[arg(long, value_name = "H", conflicts_with = "resolution")]
    cell_size: Option<f64>,
    /// Cells per axis over the padded bounding box instead of --cell-size.
    #[arg(long, num_args = 3, value_names = ["NX", "NY", "NZ"])]
    resolution: Option<Vec<u32>>,
    /// Rest density ρ0 of the fluid.
    #[arg(long, value_name = "RHO0", default_value_t = 1000.0)]
    rest_density: f64,
    /// The fluid lives inside the mesh (tanks, hollow spheres): Φ changes sign.
    #[arg(long)]
    invert: bool,
    /// Move the boundary surface by T into the fluid (thin walls get a thickness).
    #[arg(long, value_name = "T", default_value_t = 0.0)]
    thickness: f64,
    /// Also store the volume map of Bender et al. 2019 (SPlisHSPlasH's boundary volume).
    #[arg(long)]
    volume_map: bool,
    /// Integration error target per node, relative to ρ0 (each node spends at most 7 boxes of
    /// 343 points; the summary counts the nodes left above the target).
    #[arg(long, value_name = "EPS", default_value_t = 0.1)]
    tolerance: f64,
    /// Node storage precision.
    #[arg(long, value_enum, default_value_t = super::bake::PrecisionArg::F32)]
    precision: super::bake::PrecisionArg,
    /// Sign of a mesh's distance (ignored for an hp-SDF input).
    #[arg(long, value_enum, default_value_t = SignArg::PseudoNormal)]
    sign: SignArg,
    /// Merge mesh vertices closer than EPS (mesh units) before validation.
    #[arg(long, value_name = "EPS")]
    weld: Option<f64>,
    /// Scale and centre a mesh so the longest side of its bounding box spans [-1, 1] (the
    /// thesis setup); lengths (r, H, T) are then in that frame.
    #[arg(long)]
    normalize: bool,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

/// Where Φ came from, for the manifest.
struct Origin {
    source: Source,
    units: String,
    kind: &'static str,
    details: Value,
}

pub(crate) fn run(args: &DensityArgs) -> CliResult {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .map_err(Failure::input)?;
    }
    let r = args.support_radius;
    if !(r.is_finite() && r > 0.0) {
        return Err(Failure::input(anyhow::anyhow!(
            "--support-radius {r} must be a positive number"
        )));
    }
    let cells = match (&args.resolution, args.cell_size) {
        (Some(n), _) => CellSpec::Resolution([n[0], n[1], n[2]]),
        (None, Some(h)) => CellSpec::Size(h),
        (None, None) => CellSpec::Size(0.5 * r),
    };
    let options = DensityOptions {
        radius: r,
        rest_density: args.rest_density,
        cells,
        invert: args.invert,
        thickness: args.thickness,
        volume: args.volume_map,
        tolerance: args.tolerance,
        precision: match args.precision {
            super::bake::PrecisionArg::F32 => NodePrecision::F32,
            super::bake::PrecisionArg::F64 => NodePrecision::F64,
        },
        rule: CubatureRule::GaussKronrod7,
    };
    let bytes = std::fs::read(&args.input).map_err(|e| {
        Failure::input(
            anyhow::Error::new(e).context(format!("cannot read {}", args.input.display())),
        )
    })?;
    let name = args.input.file_name().map_or_else(
        || args.input.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let source = Source {
        name,
        content_hash: Some(seam_formats::content_hash(&bytes)),
    };

    let bar = ProgressBar::with_draw_target(Some(1000), super::progress_target());
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let mut stages = super::StageLog::new();
    let mut progress = |stage: &str, f: f64| {
        stages.stage(stage);
        bar.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64);
        bar.set_message(stage.to_owned());
    };
    let start = std::time::Instant::now();
    let input_error = |e: anyhow::Error| {
        Failure::input(e.context(format!("baking a density map of {}", args.input.display())))
    };
    let (baked, origin) = if bytes.starts_with(&seam_formats::layout::MAGIC) {
        let container =
            Container::from_bytes(&bytes).map_err(|e| Failure::container(e, &args.input))?;
        if container.kind() != AssetKind::HpSdf {
            return Err(Failure::input(anyhow::anyhow!(
                "{} is a {} asset; a density map is baked from a mesh or an hp-SDF",
                args.input.display(),
                container.kind()
            )));
        }
        let units = container.manifest().units.clone();
        let sdf = HpSdf::from_container(Arc::new(container))
            .map_err(|e| Failure::container(e, &args.input))?;
        let phi = |p: [f64; 3]| sdf.distance(&Point3::from(p));
        let bounds = sdf.get().domain();
        let baked = density_bake::bake(&phi, bounds, &options, &mut progress)
            .map_err(|e| input_error(e.into()))?;
        let details = json!({ "leaves": sdf.get().leaf_count(), "units": units });
        (
            baked,
            Origin {
                source,
                units: if units == "normalized" {
                    units
                } else {
                    "mesh".into()
                },
                kind: "hp-sdf",
                details,
            },
        )
    } else {
        let mut mesh = TriangleMesh::load(&args.input).map_err(Failure::input)?;
        let weld = args.weld.map(|eps| mesh.weld(eps));
        let report = mesh_check::check(&mesh);
        let sign = match args.sign {
            SignArg::PseudoNormal => SignMode::PseudoNormal,
            SignArg::Winding => SignMode::Winding,
        };
        if !report.is_usable() || (sign == SignMode::PseudoNormal && !report.is_closed_manifold()) {
            return Err(Failure::input(anyhow::anyhow!(
                "{} is not a closed, consistently oriented mesh (use --sign winding for open or \
                 messy meshes):\n{report}",
                args.input.display()
            )));
        }
        let no_vertices =
            || Failure::input(anyhow::anyhow!("{} has no vertices", args.input.display()));
        let mut bounds = mesh.bounds().ok_or_else(no_vertices)?;
        let map = args.normalize.then(|| sdf_bake::normalization(&bounds));
        if let Some(n) = map {
            mesh.transform(n.scale, n.translation);
            bounds = mesh.bounds().ok_or_else(no_vertices)?;
        }
        let distance = MeshDistance::new(&mesh, sign);
        let baked = density_bake::bake(&distance, bounds, &options, &mut progress)
            .map_err(|e| input_error(e.into()))?;
        let details = json!({
            "vertices": report.vertices,
            "triangles": report.triangles,
            "sign": format!("{:?}", args.sign),
            "welded_vertices": weld.map(|w| w.merged_vertices),
            "mesh_to_normalized": map.map(|n| json!({ "scale": n.scale, "translation": n.translation })),
        });
        (
            baked,
            Origin {
                source,
                units: if args.normalize { "normalized" } else { "mesh" }.into(),
                kind: "mesh",
                details,
            },
        )
    };
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let manifest = manifest(args, &options, &baked, origin);
    let written = baked
        .with_writer(&manifest, |w| w.write_atomic(&args.output))
        .map_err(write_error(&args.output))?;
    if !super::report_written(&args.output, written, &manifest, args.json) {
        return Ok(());
    }
    let s = &baked.stats;
    println!(
        "baked {} into {} ({}) in {seconds:.1} s: grid {}×{}×{}, {} of {} cells kept ({:.1} %), {} nodes integrated",
        args.input.display(),
        args.output.display(),
        HumanBytes(written),
        baked.grid[0],
        baked.grid[1],
        baked.grid[2],
        s.kept_cells,
        s.cells,
        100.0 * s.kept_cells as f64 / s.cells.max(1) as f64,
        s.integrated_nodes,
    );
    println!(
        "  {:.1} bytes per kept cell; integration error (relative to ρ0) mean {:.2e}, max {:.2e}, {} nodes over the tolerance",
        baked.bytes() as f64 / s.kept_cells.max(1) as f64,
        s.mean_error,
        s.max_error,
        s.unconverged
    );
    Ok(())
}

fn manifest(
    args: &DensityArgs,
    o: &DensityOptions,
    baked: &DensityBake,
    origin: Origin,
) -> Manifest {
    let mut m = Manifest::new("density-map");
    m.units = origin.units;
    m.domain = Some(baked.domain);
    m.source = Some(origin.source);
    let h = [0, 1, 2].map(|a| baked.domain.extent()[a] / f64::from(baked.grid[a]));
    m.parameters = object(json!({
        "support_radius": o.radius,
        "rest_density": o.rest_density,
        "grid": baked.grid,
        "cell_size": h,
        "invert": o.invert,
        "thickness": o.thickness,
        "volume_map": o.volume,
        "tolerance": o.tolerance,
        "cubature": format!("{:?}", o.rule),
        "precision": format!("{:?}", o.precision).to_lowercase(),
        "kernel": "cubic spline (Monaghan 1992)",
        "gamma": "rho0 (1 - phi / r) for phi <= r (Eq. 7.6)",
        "phi_source": origin.kind,
        "source_details": origin.details,
    }));
    m.options = object(json!({
        "command": "bake density-map",
        "input": args.input.display().to_string(),
    }));
    let s = &baked.stats;
    m.stats = object(json!({
        "cells": s.cells,
        "kept_cells": s.kept_cells,
        "culled_cells": s.cells - s.kept_cells,
        "band_cells": s.band_cells,
        "bricks_stored": s.slots,
        "integrated_nodes": s.integrated_nodes,
        "phi_evaluations": s.exact_evaluations,
        "integrand_evaluations": s.integrand_evaluations,
        "mean_integration_error": s.mean_error,
        "max_integration_error": s.max_error,
        "unconverged_nodes": s.unconverged,
        "field_bytes": baked.bytes(),
        "bytes_per_kept_cell": baked.bytes() as f64 / s.kept_cells.max(1) as f64,
    }));
    m
}

fn object(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}
