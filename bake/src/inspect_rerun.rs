//! Rerun recordings of baked assets (`seam inspect FILE -o OUT.rrd`, cargo feature `rerun`;
//! docs/inspect.md lists every entity).
//!
//! [`record`] logs an asset as static entities under one root per kind (`sdf`, `density`,
//! `tets`) and returns the `.rrd` bytes; no viewer is needed to write them, `rerun OUT.rrd`
//! opens them. [`read_recording`] decodes a recording with rerun's own decoder and lists its
//! entities, components and instance counts, which is how the tests check what was written.
//!
//! The slices are the same images `seam inspect --png` writes ([`crate::inspect`]); the 3-D
//! entities come from [`crate::inspect_scene`].
//!
//! ```
//! use seam_bake::inspect_rerun::{RecordingOptions, read_recording, record};
//! use seam_bake::tet_blocks::box_mesh;
//! use seam_formats::{Container, Manifest, SectionOptions};
//!
//! let tets = box_mesh([2, 1, 1], [2.0, 1.0, 1.0])?;
//! let writer = seam_formats::tet_mesh::writer(
//!     &tets.positions, &tets.tets, None, &Manifest::new("tet-mesh"), SectionOptions::RAW)?;
//! let container = Container::from_bytes(&writer.to_bytes()?)?;
//! let rrd = record(&container, &RecordingOptions::default())?;
//! let entities = read_recording(&rrd.bytes)?;
//! let boundary = entities.iter()
//!     .find(|e| e.path == "tets/boundary" && e.component == "Mesh3D:triangle_indices")
//!     .unwrap();
//! assert_eq!(boundary.count, 2 * 2 * (2 + 2 + 1)); // two triangles per face of the 2 × 1 × 1 box
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;

use rerun::external::arrow::array::Array as _;
use rerun::{
    Arrows3D, BarChart, Boxes3D, Color, Image, Mesh3D, RecordingStream, RecordingStreamBuilder,
    TextDocument,
};
use seam_formats::hp_sdf::HpSdfView;
use seam_formats::tet_mesh::{GENERATION_MASK, TetMesh};
use seam_formats::{AssetKind, Container};
use seam_runtime::boundary::DensityMapRef;
use seam_runtime::tet_quality::REGULAR_DIHEDRAL_DEG;

use crate::inspect::{self, Picture, SliceOptions, categorical, sequential};
use crate::inspect_scene::{self, CellBox, SurfaceMesh};
use crate::mesh::TriangleMesh;

/// What to put into a recording.
#[derive(Debug, Clone)]
pub struct RecordingOptions {
    /// The slices (the same as for the PNG images).
    pub slices: SliceOptions,
    /// Lattice points along the longest axis for the zero isosurface.
    pub surface_resolution: u32,
    /// Lattice points along the longest axis for the gradient arrows of an hp-SDF.
    pub gradient_resolution: u32,
    /// The source mesh, logged for comparison (in the asset's query frame).
    pub mesh: Option<TriangleMesh>,
}

impl Default for RecordingOptions {
    fn default() -> Self {
        RecordingOptions {
            slices: SliceOptions::default(),
            surface_resolution: 96,
            gradient_resolution: 16,
            mesh: None,
        }
    }
}

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The asset is of a kind `seam inspect` does not record.
    #[error(
        "{0} assets have no recording; `seam inspect` records hp-SDFs, density maps and tet meshes"
    )]
    Kind(AssetKind),
    /// The asset's sections are not a valid asset of its kind.
    #[error(transparent)]
    Asset(#[from] seam_formats::Error),
    /// The rerun SDK failed to log or encode.
    #[error("rerun could not write the recording: {0}")]
    Rerun(String),
    /// The bytes are not a readable recording.
    #[error("not a readable rerun recording: {0}")]
    Decode(String),
}

/// A component of a logged entity and its number of instances.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct EntityComponent {
    /// Entity path without the leading `/`, for example `sdf/cells`.
    pub path: String,
    /// Component identifier, for example `Boxes3D:half_sizes`.
    pub component: String,
    /// Instances logged (boxes, vertices, triangles, …; 1 for an image's buffer).
    pub count: usize,
}

/// An encoded recording and what was logged into it.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The `.rrd` bytes.
    pub bytes: Vec<u8>,
    /// The entities logged, in the order they were logged, with their main instance count.
    pub entities: Vec<(String, &'static str, usize)>,
}

/// Logs `container` (an hp-SDF, a density map or a tet mesh) into a new recording.
pub fn record(container: &Container, options: &RecordingOptions) -> Result<Recording, RecordError> {
    let (rec, storage) = RecordingStreamBuilder::new("seam-inspect")
        .default_enabled(true)
        .memory()
        .map_err(|e| RecordError::Rerun(e.to_string()))?;
    let mut log = Logger {
        rec: &rec,
        entities: Vec::new(),
    };
    let root = match container.kind() {
        AssetKind::HpSdf => "sdf",
        AssetKind::DensityMap => "density",
        AssetKind::TetMesh => "tets",
        other => return Err(RecordError::Kind(other)),
    };
    log.text(
        format!("{root}/info"),
        &container.manifest().to_pretty_json(),
    )?;
    match container.kind() {
        AssetKind::HpSdf => record_hp_sdf(&mut log, &HpSdfView::new(container)?, options)?,
        AssetKind::DensityMap => {
            record_density(&mut log, &DensityMapRef::new(container)?, options)?
        }
        AssetKind::TetMesh => record_tets(&mut log, &TetMesh::new(container)?, options)?,
        other => return Err(RecordError::Kind(other)),
    }
    let entities = log.entities;
    rec.flush_blocking()
        .map_err(|e| RecordError::Rerun(e.to_string()))?;
    let bytes = storage
        .drain_as_bytes()
        .map_err(|e| RecordError::Rerun(e.to_string()))?;
    Ok(Recording { bytes, entities })
}

/// Decodes a recording with rerun's decoder and lists every component of every entity with
/// its total instance count, sorted by path and component; rerun's own bookkeeping entities
/// (paths starting with `__`) are left out.
pub fn read_recording(bytes: &[u8]) -> Result<Vec<EntityComponent>, RecordError> {
    use rerun::external::re_log_encoding::DecoderApp;
    let decode = |e: &dyn std::fmt::Display| RecordError::Decode(e.to_string());
    let mut counts: BTreeMap<(String, String), usize> = BTreeMap::new();
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(bytes)) {
        let msg = msg.map_err(|e| decode(&e))?;
        let rerun::log::LogMsg::ArrowMsg(_, arrow) = msg else {
            continue;
        };
        let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).map_err(|e| decode(&e))?;
        let path = chunk.entity_path().to_string();
        let path = path.trim_start_matches('/').to_owned();
        if path.starts_with("__") {
            continue;
        }
        for column in chunk.components().0.values() {
            let key = (path.clone(), column.descriptor.component.to_string());
            *counts.entry(key).or_default() += column.list_array.values().len();
        }
    }
    Ok(counts
        .into_iter()
        .map(|((path, component), count)| EntityComponent {
            path,
            component,
            count,
        })
        .collect())
}

/// Logs static entities under one root and remembers what it logged.
struct Logger<'a> {
    rec: &'a RecordingStream,
    entities: Vec<(String, &'static str, usize)>,
}

impl Logger<'_> {
    fn log(
        &mut self,
        path: String,
        archetype: &'static str,
        count: usize,
        data: &impl rerun::AsComponents,
    ) -> Result<(), RecordError> {
        self.rec
            .log_static(path.as_str(), data)
            .map_err(|e| RecordError::Rerun(e.to_string()))?;
        tracing::debug!(entity = %path, archetype, count, "logged");
        self.entities.push((path, archetype, count));
        Ok(())
    }

    fn text(&mut self, path: String, text: &str) -> Result<(), RecordError> {
        self.log(
            path,
            "TextDocument",
            1,
            &TextDocument::new(format!("```json\n{text}\n```"))
                .with_media_type(rerun::MediaType::markdown()),
        )
    }

    fn picture(&mut self, path: String, p: &Picture) -> Result<(), RecordError> {
        let image = Image::from_rgb24(p.image.rgb().to_vec(), [p.image.width(), p.image.height()]);
        self.log(path, "Image", 1, &image)
    }

    fn surface(
        &mut self,
        path: String,
        mesh: &SurfaceMesh,
        colours: Option<Vec<Color>>,
    ) -> Result<(), RecordError> {
        let mut m = Mesh3D::new(mesh.positions.iter().copied())
            .with_triangle_indices(mesh.triangles.iter().copied())
            .with_vertex_normals(mesh.normals.iter().copied());
        if let Some(c) = colours {
            m = m.with_vertex_colors(c);
        }
        self.log(path, "Mesh3D", mesh.triangles.len(), &m)
    }

    fn boxes(
        &mut self,
        path: String,
        cells: &[CellBox],
        colours: Vec<Color>,
    ) -> Result<(), RecordError> {
        let mins = cells.iter().map(|c| c.min.map(|x| x as f32));
        let sizes = cells
            .iter()
            .map(|c| [0, 1, 2].map(|a| (c.max[a] - c.min[a]) as f32));
        let boxes = Boxes3D::from_mins_and_sizes(mins, sizes).with_colors(colours);
        self.log(path, "Boxes3D", cells.len(), &boxes)
    }

    fn bars(
        &mut self,
        path: String,
        abscissa: Vec<f64>,
        counts: Vec<u64>,
    ) -> Result<(), RecordError> {
        let n = counts.len();
        let chart = BarChart::new(counts).with_abscissa(abscissa);
        self.log(path, "BarChart", n, &chart)
    }

    fn source_mesh(
        &mut self,
        root: &str,
        mesh: &TriangleMesh,
        map: impl Fn([f64; 3]) -> [f64; 3],
    ) -> Result<(), RecordError> {
        let vertices: Vec<[f64; 3]> = mesh.vertices.iter().map(|&p| map(p)).collect();
        let surface = inspect_scene::boundary_surface(&vertices, &mesh.triangles);
        self.surface(format!("{root}/mesh"), &surface, None)
    }
}

fn rgb(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

/// The entity path of a slice picture: `ROOT/slice/AXIS/K/FIELD`, K counting the pictures of
/// the same kind.
fn slice_paths<'p>(
    root: &str,
    pictures: &'p [Picture],
    options: &SliceOptions,
    field: impl Fn(&str) -> Option<&'static str>,
) -> Vec<(String, &'p Picture)> {
    let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
    let mut out = Vec::new();
    for p in pictures {
        let Some(f) = field(p.kind) else {
            continue;
        };
        let k = seen.entry(p.kind).or_default();
        out.push((format!("{root}/slice/{}/{k}/{f}", options.axis.name()), p));
        *k += 1;
    }
    out
}

fn record_hp_sdf(
    log: &mut Logger<'_>,
    view: &HpSdfView<'_>,
    options: &RecordingOptions,
) -> Result<(), RecordError> {
    let pictures = inspect::hp_sdf_pictures(view, &options.slices);
    let field = |kind: &str| match kind {
        "sdf-distance" => Some("distance"),
        "sdf-degree" => Some("degree"),
        "sdf-depth" => Some("depth"),
        _ => None,
    };
    for (path, p) in slice_paths("sdf", &pictures, &options.slices, field) {
        log.picture(path, p)?;
    }
    let cells = inspect_scene::hp_sdf_cells(view);
    let (lo, hi) = cells.iter().fold((u32::MAX, 0), |(lo, hi), c| {
        (lo.min(c.degree), hi.max(c.degree))
    });
    let span = f64::from(hi.saturating_sub(lo).max(1));
    let colours = cells
        .iter()
        .map(|c| rgb(sequential(f64::from(c.degree.saturating_sub(lo)) / span)))
        .collect();
    log.boxes("sdf/cells".to_owned(), &cells, colours)?;
    let surface = inspect_scene::hp_sdf_surface(view, options.surface_resolution);
    log.surface("sdf/surface".to_owned(), &surface, None)?;
    let domain = seam_runtime::sdf::HpSdfRef::from_view(view).domain();
    let e = domain.extent();
    let step = e[0].max(e[1]).max(e[2]) / f64::from(options.gradient_resolution.max(2) - 1);
    let samples = inspect_scene::gradient_samples(view, options.gradient_resolution, 2.0 * step);
    let arrows = Arrows3D::from_vectors(
        samples
            .iter()
            .map(|s| s.gradient.map(|g| (0.5 * step * g) as f32)),
    )
    .with_origins(samples.iter().map(|s| s.point.map(|x| x as f32)))
    .with_colors(
        samples
            .iter()
            .map(|s| rgb(inspect::diverging(s.distance / (2.0 * step)))),
    );
    log.log(
        "sdf/gradient".to_owned(),
        "Arrows3D",
        samples.len(),
        &arrows,
    )?;
    if let Some(mesh) = &options.mesh {
        let to_field = view.mesh_map();
        let to_query = view.query_map().inverse();
        log.source_mesh("sdf", mesh, |p| to_query.apply(to_field.apply(p)))?;
    }
    let degrees = inspect_scene::histogram(cells.iter().map(|c| c.degree));
    let depths = inspect_scene::histogram(cells.iter().map(|c| c.depth));
    let axis = |n: usize| (0..n).map(|v| v as f64).collect();
    log.bars(
        "sdf/histogram/degree".to_owned(),
        axis(degrees.len()),
        degrees,
    )?;
    log.bars("sdf/histogram/depth".to_owned(), axis(depths.len()), depths)?;
    Ok(())
}

fn record_density(
    log: &mut Logger<'_>,
    map: &DensityMapRef<'_>,
    options: &RecordingOptions,
) -> Result<(), RecordError> {
    let pictures = inspect::density_pictures(map, &options.slices);
    let field = |kind: &str| match kind {
        "density-rho" => Some("rho"),
        "density-phi" => Some("phi"),
        _ => None,
    };
    for (path, p) in slice_paths("density", &pictures, &options.slices, field) {
        log.picture(path, p)?;
    }
    let cells = inspect_scene::density_cells(map.view());
    let colours = vec![rgb([70, 130, 180]); cells.len()];
    log.boxes("density/cells".to_owned(), &cells, colours)?;
    let surface = inspect_scene::density_surface(map, options.surface_resolution);
    log.surface("density/surface".to_owned(), &surface, None)?;
    if let Some(mesh) = &options.mesh {
        log.source_mesh("density", mesh, |p| p)?;
    }
    Ok(())
}

fn record_tets(
    log: &mut Logger<'_>,
    mesh: &TetMesh<'_>,
    options: &RecordingOptions,
) -> Result<(), RecordError> {
    let pictures = inspect::tet_pictures(mesh, &options.slices);
    let field = |kind: &str| match kind {
        "tets-min-dihedral" => Some("quality"),
        "tets-generation" => Some("generation"),
        _ => None,
    };
    for (path, p) in slice_paths("tets", &pictures, &options.slices, field) {
        log.picture(path, p)?;
    }
    let vertices = mesh.vertices();
    let tets = mesh.tets();
    log.surface(
        "tets/boundary".to_owned(),
        &inspect_scene::boundary_surface(vertices, mesh.boundary()),
        None,
    )?;
    let angles = inspect::tet_dihedral_angles(mesh);
    let shrunk = inspect_scene::shrunken_tets(vertices, tets, 0.8);
    let per_tet = |colour: &dyn Fn(usize) -> [u8; 3]| -> Vec<Color> {
        (0..tets.len())
            .flat_map(|t| std::iter::repeat_n(rgb(colour(t)), 12))
            .collect()
    };
    let quality = per_tet(&|t| {
        let min = angles[t].iter().copied().fold(f64::INFINITY, f64::min);
        sequential(min / REGULAR_DIHEDRAL_DEG)
    });
    log.surface("tets/quality".to_owned(), &shrunk, Some(quality))?;
    let refinement = mesh.refinement();
    let generation = per_tet(&|t| {
        categorical((refinement.get(t).copied().unwrap_or(0) & GENERATION_MASK) as u32)
    });
    log.surface("tets/generation".to_owned(), &shrunk, Some(generation))?;
    // 2° bins over 0°..180°, as in the PNG histogram.
    let counts = inspect::dihedral_bins(angles.iter().flatten().copied());
    let centres = (0..inspect::DIHEDRAL_BINS)
        .map(|b| 2.0 * b as f64 + 1.0)
        .collect();
    log.bars("tets/histogram/dihedral".to_owned(), centres, counts)?;
    if let Some(source) = &options.mesh {
        log.source_mesh("tets", source, |p| p)?;
    }
    Ok(())
}
