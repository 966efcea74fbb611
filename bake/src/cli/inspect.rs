//! `seam inspect`: slices and maps of an asset as PNG images, and a rerun recording of it
//! (feature `rerun`) (docs/inspect.md).

use std::path::PathBuf;

use seam_bake::inspect::{self, Axis, Image, Picture, SliceOptions};
use seam_formats::AssetKind;
use seam_formats::hp_sdf::HpSdfView;
use seam_formats::tet_mesh::TetMesh;
use seam_runtime::boundary::DensityMapRef;
use serde_json::{Value, json};

use super::{CliResult, Failure, open};

/// The axis slices are perpendicular to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum AxisArg {
    X,
    Y,
    Z,
}

#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("outputs").required(true).multiple(true).args(["png", "output"])),
    after_help = "With --png, writes PNG images of the asset into DIR (created when missing; every file is \
written atomically). Slices are perpendicular to --axis, evenly spaced strictly inside the \
asset's domain (slice K of N at min + (K+1)/(N+1) · extent); the image shows the other two axes \
(x right and y up for z slices, x and z for y, y and z for x), --resolution pixels along the \
longer side.\n\
  hp-SDF:      sdf-slice-A-K.png (distance: blue inside, white at 0, red outside, symmetric \
scale max |d| on the slice, zero contour in black), sdf-degree-A-K.png and sdf-depth-A-K.png \
(the leaf cell's polynomial degree and octree depth, colours spanning the asset's smallest to \
largest, cell boundaries in black)\n\
  density map: density-rho-A-K.png (ρB, 0..ρ0), density-phi-A-K.png (Φ, diverging, zero \
contour); grey outside the kept cells\n\
  tet mesh:    tets-quality-A-K.png (tetrahedra cut by the plane, by minimum dihedral angle \
0°..70.53°), tets-generation-A-K.png (by refinement generation), tets-dihedral-histogram.png \
(all dihedral angles, 2° bins, red lines at 10.78° and 164.74°)\n\
With --colour-bar every slice image is 16 pixels taller: a black line and a bar running \
through its colour map from the low end of its scale (left) to the high end (right).\n\
Prints one line per image (path, what it shows, the smallest and largest value, its size), or \
with --json an array of {path, kind, min, max, width, height, scale, position}. The same asset \
and options give the same bytes.\n\
With -o OUT.rrd (a seam built with the cargo feature `rerun`), writes a rerun recording (open \
it with `rerun OUT.rrd`; no viewer is needed to write it): the same slices as images at \
ROOT/slice/AXIS/K/FIELD, and in 3-D  hp-SDF: sdf/cells (leaf boxes coloured by degree), \
sdf/surface (the zero isosurface, --surface-resolution lattice points along the longest \
axis), sdf/gradient (gradient arrows near the surface), sdf/histogram/degree and \
sdf/histogram/depth;  density map: density/cells (kept cells), density/surface (Φ = 0);  tet \
mesh: tets/boundary, tets/quality and tets/generation (every tetrahedron shrunk to 80 %, \
coloured), tets/histogram/dihedral; every kind ROOT/info (the manifest) and, with --mesh, \
ROOT/mesh (the source mesh). Prints the file and one line per entity with its instance count; \
with --json (and -o) one object {recording: {path, bytes, entities: [{path, archetype, count}]}, \
images: the array above or null}.\n\
Exit codes: 0 success, 1 a damaged file, 2 a usage or input error (an asset of another kind, \
a missing file, an unwritable DIR or OUT.rrd, an unreadable --mesh, -o from a seam built without \
the `rerun` feature).\n\n\
Examples:\n  seam inspect bunny.seam --png bunny-images\n  \
seam inspect bunny-rho.seam --png images --axis y --slices 5 --resolution 1024\n  \
seam inspect beam.seam --png images --json --colour-bar\n  \
seam inspect bunny.seam -o bunny.rrd --mesh bunny.obj && rerun bunny.rrd"
)]
pub(crate) struct InspectArgs {
    /// The asset: an hp-SDF, a density map or a tet mesh.
    file: PathBuf,
    /// Write PNG images into this directory.
    #[arg(long, value_name = "DIR")]
    png: Option<PathBuf>,
    /// Write a rerun recording to this file (needs a seam built with `--features rerun`).
    #[arg(short, long, value_name = "OUT.rrd")]
    output: Option<PathBuf>,
    /// The source mesh (OBJ, PLY or STL), added to the recording for comparison.
    #[arg(long, value_name = "MESH", requires = "output")]
    mesh: Option<PathBuf>,
    /// Lattice points along the longest axis for the zero isosurface of the recording (at
    /// most 256: about 24 bytes per lattice point, 400 MB at 256).
    #[arg(long, value_name = "N", default_value_t = 96,
          value_parser = clap::value_parser!(u32).range(4..=256))]
    surface_resolution: u32,
    /// The axis the slices are perpendicular to.
    #[arg(long, value_enum, default_value_t = AxisArg::Z)]
    axis: AxisArg,
    /// Number of slices.
    #[arg(long, value_name = "N", default_value_t = 3,
          value_parser = clap::value_parser!(u32).range(1..=256))]
    slices: u32,
    /// Pixels along the longer side of a slice.
    #[arg(long, value_name = "PIXELS", default_value_t = 512,
          value_parser = clap::value_parser!(u32).range(8..=8192))]
    resolution: u32,
    /// Add a colour bar below every slice image (16 pixels: a black line, then the colour map
    /// from the low end of the scale on the left to the high end on the right).
    #[arg(long)]
    colour_bar: bool,
    /// Print the list of images (and of the recording's entities) as JSON.
    #[arg(long)]
    json: bool,
}

/// The most slice pixels one run may draw (`--slices` × `--resolution`²): every image of a run
/// is held in memory (3 bytes a pixel, up to three images a slice), so this bounds it by about
/// 2.4 GB.
const MAX_SLICE_PIXELS: u64 = 1 << 28;

pub(crate) fn run(args: &InspectArgs) -> CliResult {
    let pixels = u64::from(args.slices) * u64::from(args.resolution).pow(2);
    if pixels > MAX_SLICE_PIXELS {
        return Err(Failure::input(anyhow::anyhow!(
            "--slices {} at --resolution {} asks for {pixels} pixels per image kind, more than the \
{MAX_SLICE_PIXELS} one run draws (every image is held in memory); use fewer slices or a lower \
resolution, for example --slices {} at this resolution",
            args.slices,
            args.resolution,
            (MAX_SLICE_PIXELS / u64::from(args.resolution).pow(2)).max(1)
        )));
    }
    #[cfg(not(feature = "rerun"))]
    if let Some(out) = &args.output {
        return Err(Failure::input(anyhow::anyhow!(
            "this seam was built without rerun recordings, so it cannot write {}; rebuild it \
with the cargo feature `rerun` (`cargo install --path bake --features rerun`), or draw PNG \
images with --png DIR",
            out.display()
        )));
    }
    let container = open(&args.file)?;
    // Draw nothing from a damaged file.
    container
        .verify()
        .map_err(|e| Failure::container(e, &args.file))?;
    let kind = container.kind();
    if !matches!(
        kind,
        AssetKind::HpSdf | AssetKind::DensityMap | AssetKind::TetMesh
    ) {
        return Err(Failure::input(anyhow::anyhow!(
            "{} is a {kind} asset; `seam inspect` draws hp-SDFs, density maps and tet meshes",
            args.file.display()
        )));
    }
    let options = SliceOptions {
        axis: match args.axis {
            AxisArg::X => Axis::X,
            AxisArg::Y => Axis::Y,
            AxisArg::Z => Axis::Z,
        },
        slices: args.slices as usize,
        resolution: args.resolution,
    };
    let recording = match &args.output {
        Some(out) => Some(record(args, &container, &options, out)?),
        None => None,
    };
    let images = match &args.png {
        Some(dir) => Some(write_images(args, &container, &options, dir)?),
        None => None,
    };
    if args.json {
        // --png alone: the array of images (as before recordings existed); with -o an object.
        let value = match (recording, images) {
            (None, Some(images)) => Value::Array(images),
            (recording, images) => json!({ "recording": recording, "images": images }),
        };
        let text = serde_json::to_string_pretty(&value).map_err(Failure::input)?;
        println!("{text}");
    }
    Ok(())
}

/// Writes the PNG images into `dir`; returns their `--json` descriptions (printing one line
/// per image instead without --json).
fn write_images(
    args: &InspectArgs,
    container: &seam_formats::Container,
    options: &SliceOptions,
    dir: &std::path::Path,
) -> CliResult<Vec<Value>> {
    let invalid = |e| Failure::container(e, &args.file);
    let pictures = match container.kind() {
        AssetKind::HpSdf => {
            inspect::hp_sdf_pictures(&HpSdfView::new(container).map_err(invalid)?, options)
        }
        AssetKind::DensityMap => {
            inspect::density_pictures(&DensityMapRef::new(container).map_err(invalid)?, options)
        }
        _ => inspect::tet_pictures(&TetMesh::new(container).map_err(invalid)?, options),
    };
    std::fs::create_dir_all(dir).map_err(|e| {
        Failure::input(anyhow::Error::new(e).context(format!("creating {}", dir.display())))
    })?;
    let mut listing = Vec::with_capacity(pictures.len());
    for p in &pictures {
        let path = dir.join(&p.name);
        let image = if args.colour_bar {
            p.with_colour_bar()
        } else {
            p.image.clone()
        };
        image.write_png(&path).map_err(|e| {
            Failure::input(anyhow::Error::new(e).context(format!("writing {}", path.display())))
        })?;
        tracing::info!(path = %path.display(), kind = p.kind, "image written");
        if args.json {
            listing.push(describe(&path.display().to_string(), p, &image));
        } else if !super::quiet() {
            println!(
                "{}: {}, min {}, max {} ({}×{})",
                path.display(),
                p.kind,
                p.min,
                p.max,
                image.width(),
                image.height()
            );
        }
    }
    Ok(listing)
}

/// One element of the `--json` listing; NaN (no data) becomes `null`.
fn describe(path: &str, p: &Picture, image: &Image) -> Value {
    let num = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    json!({
        "path": path,
        "kind": p.kind,
        "min": num(p.min),
        "max": num(p.max),
        "width": image.width(),
        "height": image.height(),
        "scale": [num(p.scale[0]), num(p.scale[1])],
        "position": num(p.position),
    })
}

#[cfg(feature = "rerun")]
fn record(
    args: &InspectArgs,
    container: &seam_formats::Container,
    options: &SliceOptions,
    out: &std::path::Path,
) -> CliResult<Value> {
    use seam_bake::inspect_rerun::{self, RecordError, RecordingOptions};
    let mesh = match &args.mesh {
        Some(path) => Some(seam_bake::mesh::TriangleMesh::load(path).map_err(Failure::input)?),
        None => None,
    };
    let recording_options = RecordingOptions {
        slices: *options,
        surface_resolution: args.surface_resolution,
        mesh,
        ..RecordingOptions::default()
    };
    let recording = inspect_rerun::record(container, &recording_options).map_err(|e| match e {
        RecordError::Asset(e) => Failure::container(e, &args.file),
        e => Failure::input(e),
    })?;
    seam_bake::frames::write_atomic(out, |w| std::io::Write::write_all(w, &recording.bytes))
        .map_err(|e| {
            Failure::input(anyhow::Error::new(e).context(format!("writing {}", out.display())))
        })?;
    tracing::info!(path = %out.display(), bytes = recording.bytes.len(), "recording written");
    if !args.json && !super::quiet() {
        println!(
            "{}: rerun recording, {} bytes",
            out.display(),
            recording.bytes.len()
        );
        for (path, archetype, count) in &recording.entities {
            println!("  {path}: {archetype} ×{count}");
        }
    }
    let entities: Vec<Value> = recording
        .entities
        .iter()
        .map(|(path, archetype, count)| json!({"path": path, "archetype": archetype, "count": count}))
        .collect();
    Ok(json!({
        "path": out.display().to_string(),
        "bytes": recording.bytes.len(),
        "entities": entities,
    }))
}

#[cfg(not(feature = "rerun"))]
fn record(
    _: &InspectArgs,
    _: &seam_formats::Container,
    _: &SliceOptions,
    _: &std::path::Path,
) -> CliResult<Value> {
    // `run` refuses -o before getting here when the feature is off.
    Ok(Value::Null)
}
