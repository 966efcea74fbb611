//! The `dense-grid` asset kind: scalar samples at the nodes of a regular grid.
//!
//! The simplest real kind. It stores a signed distance (or any scalar field) densely, to be
//! interpolated trilinearly (`seam_runtime::dense_grid`), and serves as the naive baseline
//! against which the hp-adaptive SDF of chapter 5 is measured.
//!
//! Sections (layout version 1.0, docs/format.md):
//!
//! | tag       | type   | count            | content                                      |
//! |-----------|--------|------------------|----------------------------------------------|
//! | `domain`  | f64x3  | 2                | the box covered: min corner, max corner       |
//! | `nodes`   | u32    | 3                | nodes per axis `[nx, ny, nz]`, each ≥ 2       |
//! | `samples` | f32 or f64 | nx·ny·nz     | node values, x fastest: `i + nx·(j + ny·k)`   |

use crate::container::Container;
use crate::error::{Error, Result};
use crate::geometry::Aabb;
use crate::kind::AssetKind;
use crate::manifest::Manifest;
use crate::section::{ElementType, Tag};
use crate::view::{self, ViewSpec};
use crate::writer::{ContainerWriter, SectionOptions};

/// Layout version (major, minor) written by this crate.
pub const VERSION: (u16, u16) = (1, 0);
/// `domain`: min and max corner, `f64x3` × 2.
pub const DOMAIN: Tag = Tag::new("domain");
/// `nodes`: node counts per axis, `u32` × 3.
pub const NODES: Tag = Tag::new("nodes");
/// `samples`: node values, `f32` or `f64`.
pub const SAMPLES: Tag = Tag::new("samples");

/// The rules of the kind.
pub const SPEC: ViewSpec = ViewSpec {
    kind: AssetKind::DenseGrid,
    major: VERSION.0,
    required: &[DOMAIN, NODES, SAMPLES],
    optional: &[],
};

/// Node values in the precision they are stored in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Samples<'a> {
    /// Single precision.
    F32(&'a [f32]),
    /// Double precision.
    F64(&'a [f64]),
}

impl Samples<'_> {
    /// Number of samples.
    pub fn len(&self) -> usize {
        match self {
            Samples::F32(s) => s.len(),
            Samples::F64(s) => s.len(),
        }
    }

    /// `true` when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The stored element type.
    pub fn element_type(&self) -> ElementType {
        match self {
            Samples::F32(_) => ElementType::F32,
            Samples::F64(_) => ElementType::F64,
        }
    }
}

/// A validated, zero-copy view of a `dense-grid` container.
///
/// ```
/// use seam_formats::{Aabb, Container, Manifest};
/// use seam_formats::dense_grid::{self, DenseGrid, Samples};
///
/// let domain = Aabb::new([0.0; 3], [1.0; 3]);
/// let values: Vec<f32> = (0..8).map(|i| i as f32).collect();
/// let writer = dense_grid::writer(
///     domain, [2, 2, 2], Samples::F32(&values), &Manifest::new("dense-grid"), Default::default())?;
/// let container = Container::from_bytes(&writer.to_bytes()?)?;
/// let grid = DenseGrid::new(&container)?;
/// assert_eq!(grid.nodes(), [2, 2, 2]);
/// assert_eq!(grid.samples(), Samples::F32(&values));
/// # Ok::<(), seam_formats::Error>(())
/// ```
#[derive(Debug, Clone, Copy)]
pub struct DenseGrid<'a> {
    domain: Aabb,
    nodes: [u32; 3],
    samples: Samples<'a>,
}

impl<'a> DenseGrid<'a> {
    /// Validates `container` as a dense grid and borrows its samples.
    pub fn new(container: &'a Container) -> Result<DenseGrid<'a>> {
        SPEC.check(container)?;
        let invalid = |tag: Tag, problem: String| Error::InvalidAsset {
            kind: AssetKind::DenseGrid,
            tag,
            offset: container.find(tag).map_or(0, |s| s.offset),
            problem,
        };
        let domain = view::read_box(container, AssetKind::DenseGrid, DOMAIN, f64::MAX)?;
        let nodes = container.section::<u32>(NODES)?;
        let &[nx, ny, nz] = nodes else {
            return Err(invalid(
                NODES,
                format!("holds {} counts, expected 3", nodes.len()),
            ));
        };
        let nodes = [nx, ny, nz];
        if nodes.iter().any(|&n| n < 2) {
            return Err(invalid(
                NODES,
                format!("{nodes:?}: every axis needs at least 2 nodes"),
            ));
        }
        let info = container.info(SAMPLES)?;
        let samples = match info.element_type {
            ElementType::F32 => Samples::F32(container.section::<f32>(SAMPLES)?),
            ElementType::F64 => Samples::F64(container.section::<f64>(SAMPLES)?),
            other => {
                return Err(invalid(
                    SAMPLES,
                    format!("holds {other}, expected f32 or f64"),
                ));
            }
        };
        let expected = node_count(nodes);
        if Some(samples.len() as u64) != expected {
            return Err(invalid(
                SAMPLES,
                format!(
                    "holds {} samples, but {nx}×{ny}×{nz} nodes need {}",
                    samples.len(),
                    expected.map_or_else(|| "more than 2^64".to_owned(), |n| n.to_string())
                ),
            ));
        }
        Ok(DenseGrid {
            domain,
            nodes,
            samples,
        })
    }

    /// The box covered by the grid.
    pub fn domain(&self) -> Aabb {
        self.domain
    }

    /// Nodes per axis.
    pub fn nodes(&self) -> [u32; 3] {
        self.nodes
    }

    /// The node values, x fastest.
    pub fn samples(&self) -> Samples<'a> {
        self.samples
    }

    /// Distance between neighbouring nodes on each axis.
    pub fn spacing(&self) -> [f64; 3] {
        let e = self.domain.extent();
        [0, 1, 2].map(|a| e[a] / f64::from(self.nodes[a] - 1))
    }

    /// Index of node `(i, j, k)` in [`DenseGrid::samples`].
    pub fn node_index(&self, i: u32, j: u32, k: u32) -> usize {
        let [nx, ny, _] = self.nodes;
        i as usize + nx as usize * (j as usize + ny as usize * k as usize)
    }
}

/// `nx·ny·nz`, `None` when it overflows (three `u32` can reach 2^96).
fn node_count([nx, ny, nz]: [u32; 3]) -> Option<u64> {
    u64::from(nx)
        .checked_mul(u64::from(ny))?
        .checked_mul(u64::from(nz))
}

/// A writer for a dense grid. `manifest.kind` must be `dense-grid`; the domain is also
/// recorded in the manifest.
pub fn writer<'a>(
    domain: Aabb,
    nodes: [u32; 3],
    samples: Samples<'a>,
    manifest: &Manifest,
    options: SectionOptions,
) -> Result<ContainerWriter<'a>> {
    let expected = node_count(nodes);
    if nodes.iter().any(|&n| n < 2) || Some(samples.len() as u64) != expected || !domain.is_proper()
    {
        return Err(Error::Build {
            problem: format!(
                "a dense grid needs a proper domain and nx·ny·nz samples with every n ≥ 2 \
                 (got nodes {nodes:?}, {} samples, domain {domain:?})",
                samples.len()
            ),
        });
    }
    let mut manifest = manifest.clone();
    manifest.domain = Some(domain);
    let mut w = ContainerWriter::new(AssetKind::DenseGrid, VERSION, &manifest);
    w.add_owned(DOMAIN, vec![domain.min, domain.max], options.critical())?;
    w.add_owned(NODES, nodes.to_vec(), options.critical())?;
    match samples {
        Samples::F32(s) => w.add(SAMPLES, s, options.critical())?,
        Samples::F64(s) => w.add(SAMPLES, s, options.critical())?,
    };
    Ok(w)
}
