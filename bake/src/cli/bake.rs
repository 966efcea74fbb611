//! `seam bake`: produce assets.

use std::path::PathBuf;

use clap::{Subcommand, ValueEnum};
use indicatif::HumanBytes;
use seam_bake::grid::{Precision, bake_dense_grid};
use seam_bake::shapes::Shape;
use seam_formats::{Compression, SectionOptions};
use serde_json::json;

use super::{CliResult, Failure, write_error};

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Bake a triangle mesh into an hp-adaptive signed distance field (thesis chapter 5).
    Sdf(super::bake_sdf::SdfArgs),
    /// Bake a boundary (mesh or hp-SDF) into a density map for SPH fluids (thesis chapter 7).
    DensityMap(super::bake_density::DensityArgs),
    /// Bake a dense grid of signed distance samples (the naive baseline of the hp-SDF).
    Grid(GridArgs),
    /// Bake a tetrahedral mesh of a solid (mesh or hp-SDF) or a box (thesis chapter 3).
    Tets(super::bake_tets::TetsArgs),
}

/// Analytic shapes with exact signed distances.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ShapeArg {
    /// Sphere of radius 0.8.
    Sphere,
    /// Torus around z, major radius 0.6, tube radius 0.25.
    Torus,
    /// Box of 1.6 × 1.0 × 0.6.
    Box,
    /// Capsule around z, axis length 1.0, radius 0.3.
    Capsule,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum PrecisionArg {
    /// 4 bytes per sample.
    F32,
    /// 8 bytes per sample.
    F64,
}

#[derive(Debug, clap::Args)]
#[command(
    after_help = "The domain is the shape's bounding box enlarged by --padding on every \
                        side; the longest axis gets --resolution cells and the others as many \
                        as keep cells near cubic. Samples are exact signed distances (negative \
                        inside).\n\n\
                        Example:\n  seam bake grid --shape torus --resolution 64 -o torus.seam"
)]
pub(crate) struct GridArgs {
    /// The analytic shape to sample.
    #[arg(long, value_enum)]
    shape: ShapeArg,
    /// Cells along the longest axis of the domain (1 to 4096).
    #[arg(long, default_value_t = 64)]
    resolution: u32,
    /// Where to write the asset.
    #[arg(short, long)]
    output: PathBuf,
    /// Print the summary as one JSON object (output, bytes, kind, source, parameters,
    /// stats) instead of text.
    #[arg(long)]
    json: bool,
    /// Storage precision of the samples.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    precision: PrecisionArg,
    /// Padding around the shape's bounding box, as a fraction of its size per axis.
    #[arg(long, default_value_t = 0.1)]
    padding: f64,
    /// Store the sections zstd-compressed (smaller file, decompressed at open).
    #[arg(long)]
    compress: bool,
}

pub(crate) fn run(cmd: Command) -> CliResult {
    match cmd {
        Command::Sdf(args) => super::bake_sdf::run(&args),
        Command::DensityMap(args) => super::bake_density::run(&args),
        Command::Tets(args) => super::bake_tets::run(&args),
        Command::Grid(args) => {
            bake_grid(&args)?;
            Ok(())
        }
    }
}

/// Bakes a grid and returns the written length.
pub(crate) fn bake_grid(args: &GridArgs) -> CliResult<u64> {
    let shape = match args.shape {
        ShapeArg::Sphere => Shape::sphere(),
        ShapeArg::Torus => Shape::torus(),
        ShapeArg::Box => Shape::cuboid(),
        ShapeArg::Capsule => Shape::capsule(),
    };
    if !(args.padding.is_finite() && args.padding >= 0.0 && args.padding <= 10.0) {
        return Err(Failure::input(anyhow::anyhow!(
            "--padding {} must be a number in 0..=10",
            args.padding
        )));
    }
    let precision = match args.precision {
        PrecisionArg::F32 => Precision::F32,
        PrecisionArg::F64 => Precision::F64,
    };
    let domain = shape.bounds().padded(args.padding);
    let grid = bake_dense_grid(&|p| shape.distance(p), domain, args.resolution, precision)
        .map_err(Failure::input)?;
    let mut manifest = grid.manifest(&shape.source_name(), shape.parameters());
    manifest
        .parameters
        .insert("padding".into(), json!(args.padding));
    manifest.options = match json!({
        "command": "bake grid",
        "shape": shape.name(),
        "resolution": args.resolution,
        "precision": match precision { Precision::F32 => "f32", Precision::F64 => "f64" },
        "padding": args.padding,
        "compress": args.compress,
    }) {
        serde_json::Value::Object(m) => m,
        _ => serde_json::Map::new(),
    };
    let options = SectionOptions::RAW.with_compression(if args.compress {
        Compression::Zstd
    } else {
        Compression::None
    });
    let written = grid
        .writer(&manifest, options)
        .map_err(Failure::input)?
        .write_atomic(&args.output)
        .map_err(write_error(&args.output))?;
    if !super::report_written(&args.output, written, &manifest, args.json) {
        return Ok(written);
    }
    println!(
        "baked {} grid of {}×{}×{} nodes into {} ({})",
        shape.name(),
        grid.nodes[0],
        grid.nodes[1],
        grid.nodes[2],
        args.output.display(),
        HumanBytes(written)
    );
    Ok(written)
}
