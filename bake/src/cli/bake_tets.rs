//! `seam bake tets`: a tetrahedral mesh (thesis chapter 3) of a solid given by a closed
//! triangle mesh or an hp-SDF asset (isosurface stuffing), or of a box (blocks of 5
//! tetrahedra), written as a `tet-mesh` asset.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use nalgebra::Point3;
use seam_bake::distance::{MeshDistance, SignMode};
use seam_bake::isosurface_stuffing;
use seam_bake::mesh::TriangleMesh;
use seam_bake::mesh_check;
use seam_bake::tet_blocks;
use seam_bake::tets::{TetGenError, Tets};
use seam_formats::tet_mesh;
use seam_formats::{AssetKind, Compression, Container, Manifest, SectionOptions, Source};
use seam_runtime::sdf::HpSdf;
use serde_json::{Map, Value, json};

use super::{CliResult, Failure, write_error};

#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("solid").required(true).args(["input", "box_cells"])),
    after_help = "Two input forms, exactly one of which must be given:\n\n\
  MESH|SDF_ASSET --cell-size H: isosurface stuffing (Labelle & Shewchuk 2007) of the solid on a \
body-centred cubic lattice of spacing H. The solid is a closed, consistently oriented triangle \
mesh (.obj, .ply, .stl; φ is its exact signed distance, sign from pseudo-normals) or an hp-SDF \
asset baked by `seam bake sdf` (φ from the field, in its query frame). Open or non-manifold \
meshes are refused with exit code 2 and a list of what is wrong; bake an hp-SDF with \
`seam bake sdf --sign winding` first for those. On surfaces smooth at the scale of H every \
dihedral angle lies in [10.78°, 164.74°], the paper's bound (an arbitrary φ can reach 10.2°; \
see the isosurface_stuffing module documentation).\n\n\
  --box NX NY NZ --size SX SY SZ: the box from the origin to (SX, SY, SZ), cut into NX×NY×NZ \
blocks of 5 tetrahedra each.\n\n\
The asset stores the vertices, the positively oriented tetrahedra, their face adjacency, the \
outward boundary triangles and a zero refinement state per tetrahedron (docs/format.md, \
\"Asset kind tet-mesh\"). The manifest records counts, the dihedral angle range, the volume \
and, for a mesh, the mesh's own volume and the relative volume error.\n\n\
Examples:\n  seam bake tets bunny.obj -o bunny-tets.seam --cell-size 0.2\n  \
seam bake tets bunny-sdf.seam -o bunny-tets.seam --cell-size 0.2\n  \
seam bake tets --box 4 2 2 --size 2 1 1 -o beam.seam"
)]
pub(crate) struct TetsArgs {
    /// The solid: a closed triangle mesh (.obj, .ply, .stl) or an hp-SDF asset (.seam).
    #[arg(value_name = "MESH|SDF_ASSET", requires = "cell_size")]
    input: Option<PathBuf>,
    /// Where to write the asset.
    #[arg(short, long)]
    output: PathBuf,
    /// Print the summary as one JSON object (output, bytes, kind, source, parameters,
    /// stats) instead of text.
    #[arg(long)]
    json: bool,
    /// Lattice spacing of isosurface stuffing (mesh units, or the hp-SDF's query frame).
    #[arg(
        long,
        value_name = "H",
        conflicts_with = "box_cells",
        allow_negative_numbers = true
    )]
    cell_size: Option<f64>,
    /// A box of NX×NY×NZ blocks of 5 tetrahedra instead of a solid.
    #[arg(
        long = "box",
        num_args = 3,
        value_names = ["NX", "NY", "NZ"],
        requires = "size",
        conflicts_with = "input"
    )]
    box_cells: Option<Vec<u32>>,
    /// Side lengths of the box (from the origin).
    #[arg(
        long,
        num_args = 3,
        value_names = ["SX", "SY", "SZ"],
        requires = "box_cells",
        allow_negative_numbers = true
    )]
    size: Option<Vec<f64>>,
    /// Merge mesh vertices closer than EPS (mesh units) before validation.
    #[arg(long, value_name = "EPS")]
    weld: Option<f64>,
    /// Store the sections zstd-compressed (smaller file, decompressed at open).
    #[arg(long)]
    compress: bool,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

/// What the mesh was made from, for the manifest and the summary.
struct Origin {
    source: Source,
    units: String,
    parameters: Map<String, Value>,
    /// The triangle mesh's own volume, for mesh input.
    mesh_volume: Option<f64>,
}

pub(crate) fn run(args: &TetsArgs) -> CliResult {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .map_err(Failure::input)?;
    }
    let bar = ProgressBar::with_draw_target(None, super::progress_target());
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} {spinner} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    let start = std::time::Instant::now();
    let result = generate(args, &bar);
    bar.finish_and_clear();
    let (tets, origin) = result?;
    let seconds = start.elapsed().as_secs_f64();

    let (_, boundary) = tet_mesh::face_adjacency(&tets.tets).map_err(|e| {
        Failure::input(
            anyhow::Error::new(e).context("the generated tetrahedra do not form a manifold mesh"),
        )
    })?;
    let quality = tets.quality();
    let volume = tets.volume();
    let volume_error = origin
        .mesh_volume
        .map(|v| (volume - v).abs() / v.abs().max(f64::MIN_POSITIVE));

    let mut manifest = Manifest::new("tet-mesh");
    manifest.units = origin.units.clone();
    manifest.source = Some(origin.source.clone());
    manifest.parameters = origin.parameters.clone();
    manifest.options = object(json!({
        "command": "bake tets",
        "input": args.input.as_ref().map(|p| p.display().to_string()),
        "cell_size": args.cell_size,
        "box": args.box_cells,
        "size": args.size,
        "weld": args.weld,
        "compress": args.compress,
    }));
    let mut stats = object(json!({
        "vertices": tets.positions.len(),
        "tetrahedra": tets.tets.len(),
        "boundary_triangles": boundary.len(),
        "min_dihedral_deg": quality.worst_min_angle,
        "max_dihedral_deg": quality.max_angle,
        "average_min_dihedral_deg": quality.average_min_angle,
        "average_valence": quality.average_valence,
        "max_valence": quality.max_valence,
        "volume": volume,
    }));
    if let (Some(v), Some(e)) = (origin.mesh_volume, volume_error) {
        stats.insert("mesh_volume".into(), json!(v));
        stats.insert("volume_error_rel".into(), json!(e));
    }
    manifest.stats = stats;

    let options = SectionOptions::RAW.with_compression(if args.compress {
        Compression::Zstd
    } else {
        Compression::None
    });
    let written = tet_mesh::writer(&tets.positions, &tets.tets, None, &manifest, options)
        .map_err(|e| {
            Failure::input(anyhow::Error::new(e).context("the generated tetrahedra are invalid"))
        })?
        .write_atomic(&args.output)
        .map_err(write_error(&args.output))?;
    if !super::report_written(&args.output, written, &manifest, args.json) {
        return Ok(());
    }
    println!(
        "baked {} into {} ({}) in {seconds:.1} s: {} vertices, {} tetrahedra, {} boundary triangles",
        origin.source.name,
        args.output.display(),
        HumanBytes(written),
        tets.positions.len(),
        tets.tets.len(),
        boundary.len()
    );
    let volume_line = match (origin.mesh_volume, volume_error) {
        (Some(v), Some(e)) => format!(
            "volume {volume:.6e} (mesh {v:.6e}, error {:.3} %)",
            100.0 * e
        ),
        _ => format!("volume {volume:.6e}"),
    };
    println!(
        "  dihedral angles {:.2}°–{:.2}° (mean minimum {:.2}°); {volume_line}",
        quality.worst_min_angle, quality.max_angle, quality.average_min_angle
    );
    Ok(())
}

/// Generates the tetrahedra from whichever input form was given.
fn generate(args: &TetsArgs, bar: &ProgressBar) -> CliResult<(Tets, Origin)> {
    if let (Some(cells), Some(size)) = (&args.box_cells, &args.size) {
        let (cells, size) = ([cells[0], cells[1], cells[2]], [size[0], size[1], size[2]]);
        bar.set_message("cutting the box into blocks of 5 tetrahedra");
        let tets = tet_blocks::box_mesh(cells, size)
            .map_err(|e| Failure::input(anyhow::Error::new(e).context("--box/--size")))?;
        let origin = Origin {
            source: Source {
                name: format!(
                    "box {}×{}×{} of {}×{}×{}",
                    cells[0], cells[1], cells[2], size[0], size[1], size[2]
                ),
                content_hash: None,
            },
            units: "unitless".into(),
            parameters: object(json!({
                "generator": "box blocks of 5 tetrahedra",
                "cells": cells,
                "size": size,
            })),
            mesh_volume: None,
        };
        return Ok((tets, origin));
    }
    let (Some(input), Some(h)) = (&args.input, args.cell_size) else {
        // clap enforces one complete input form; this is the message if that ever changes.
        return Err(Failure::input(anyhow::anyhow!(
            "give MESH|SDF_ASSET with --cell-size H, or --box NX NY NZ --size SX SY SZ"
        )));
    };
    if !(h.is_finite() && h > 0.0) {
        return Err(Failure::input(anyhow::anyhow!(
            "--cell-size {h} must be a positive number"
        )));
    }
    let bytes = std::fs::read(input).map_err(|e| {
        Failure::input(anyhow::Error::new(e).context(format!("cannot read {}", input.display())))
    })?;
    let name = input.file_name().map_or_else(
        || input.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let source = Source {
        name,
        content_hash: Some(seam_formats::content_hash(&bytes)),
    };
    let stuffing_error = |e: TetGenError| {
        Failure::input(
            anyhow::Error::new(e).context(format!("isosurface stuffing of {}", input.display())),
        )
    };
    if bytes.starts_with(&seam_formats::layout::MAGIC) {
        let container = Container::from_bytes(&bytes).map_err(|e| Failure::container(e, input))?;
        if container.kind() != AssetKind::HpSdf {
            return Err(Failure::input(anyhow::anyhow!(
                "{} is a {} asset; a tet mesh is baked from a mesh or an hp-SDF",
                input.display(),
                container.kind()
            )));
        }
        let units = container.manifest().units.clone();
        let sdf =
            HpSdf::from_container(Arc::new(container)).map_err(|e| Failure::container(e, input))?;
        let bounds = sdf.get().domain();
        let leaves = sdf.get().leaf_count();
        bar.set_message(format!("isosurface stuffing of the hp-SDF, cell size {h}"));
        let phi = |p: [f64; 3]| sdf.distance(&Point3::from(p));
        let tets = isosurface_stuffing::stuff(&phi, bounds, h).map_err(stuffing_error)?;
        let origin = Origin {
            source,
            units: if units == "normalized" {
                units
            } else {
                "mesh".into()
            },
            parameters: object(json!({
                "generator": "isosurface stuffing",
                "cell_size": h,
                "phi_source": "hp-sdf",
                "bounds": bounds,
                "source_details": { "leaves": leaves },
            })),
            mesh_volume: None,
        };
        return Ok((tets, origin));
    }
    let mut mesh = TriangleMesh::load(input).map_err(Failure::input)?;
    let weld = args.weld.map(|eps| mesh.weld(eps));
    let report = mesh_check::check(&mesh);
    if !report.is_usable() || !report.is_closed_manifold() {
        return Err(Failure::input(anyhow::anyhow!(
            "{} is not a closed, consistently oriented mesh, so its inside is not defined \
             (bake an hp-SDF with `seam bake sdf --sign winding` and mesh that instead):\n{report}",
            input.display()
        )));
    }
    let no_vertices = || Failure::input(anyhow::anyhow!("{} has no vertices", input.display()));
    // The bounding box holds the whole inside; stuffing adds its own margin of a cell.
    let bounds = mesh.bounds().ok_or_else(no_vertices)?;
    let mesh_volume = mesh.signed_volume();
    let distance = MeshDistance::new(&mesh, SignMode::PseudoNormal);
    bar.set_message(format!(
        "isosurface stuffing of {} triangles, cell size {h}",
        report.triangles
    ));
    let phi = |p: [f64; 3]| distance.signed_distance(p);
    let tets = isosurface_stuffing::stuff(&phi, bounds, h).map_err(stuffing_error)?;
    let origin = Origin {
        source,
        units: "mesh".into(),
        parameters: object(json!({
            "generator": "isosurface stuffing",
            "cell_size": h,
            "phi_source": "mesh",
            "bounds": bounds,
            "source_details": {
                "vertices": report.vertices,
                "triangles": report.triangles,
                "welded_vertices": weld.map(|w| w.merged_vertices),
            },
        })),
        mesh_volume: Some(mesh_volume),
    };
    Ok((tets, origin))
}

fn object(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}
