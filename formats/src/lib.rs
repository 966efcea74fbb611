//! # seam-formats
//!
//! The versioned on-disk container of Seam, and typed zero-copy views of the asset kinds
//! stored in it. Every baked asset (dense grids, hp-adaptive SDFs, density maps, tetrahedral
//! meshes) is one container file:
//!
//! ```text
//! [ fixed header, 128 B ][ section table, 64 B per section ][ section data, 64 B aligned ... ]
//! ```
//!
//! - [`Container::open`] maps a file read-only and validates every offset, length,
//!   alignment, count and element size, so no later access can read out of bounds.
//!   Uncompressed sections are then read as `&[T]` straight from the map
//!   ([`Container::section`]); zstd sections are decompressed at open into owned, aligned
//!   buffers.
//! - [`Container::verify`] checks the xxh3-64 checksum of every section.
//! - [`ContainerWriter`] builds a container from typed sections and writes it atomically.
//! - Typed views such as [`dense_grid::DenseGrid`] validate the sections of their kind;
//!   [`tet_mesh::TetMesh`] is the tetrahedral mesh of chapter 3 (positions, tetrahedra, face
//!   adjacency, outward boundary, refinement state words).
//!
//! The byte layout and the versioning rules are in `docs/format.md`; this crate is their
//! reference implementation. It is the only crate of Seam that contains `unsafe`:
//! the memory map in `storage.rs` and the two-lane arithmetic of lookups in [`lanes`].
//!
//! ```
//! use seam_formats::{Aabb, Container, Manifest};
//! use seam_formats::dense_grid::{self, DenseGrid, Samples};
//!
//! let values = vec![0.5f64; 27];
//! let bytes = dense_grid::writer(
//!     Aabb::new([-1.0; 3], [1.0; 3]), [3, 3, 3], Samples::F64(&values),
//!     &Manifest::new("dense-grid"), Default::default(),
//! )?.to_bytes()?;
//! let container = Container::from_bytes(&bytes)?;
//! container.verify()?;
//! let grid = DenseGrid::new(&container)?;
//! assert_eq!(grid.spacing(), [1.0, 1.0, 1.0]);
//! # Ok::<(), seam_formats::Error>(())
//! ```

#![cfg_attr(
    not(test),
    warn(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod container;
pub mod dense_grid;
pub mod density_map;
pub mod error;
pub mod geometry;
pub mod hp_sdf;
pub mod kind;
pub mod lanes;
pub mod layout;
pub mod manifest;
pub mod section;
mod storage;
pub mod tet_mesh;
pub mod view;
pub mod writer;

pub use container::{Container, ReadOptions};
pub use error::{Error, Result};
pub use geometry::Aabb;
pub use kind::AssetKind;
pub use layout::Header;
pub use manifest::{Manifest, Source, Tool, content_hash};
pub use section::{Compression, Element, ElementType, Scalar, SectionFlags, SectionInfo, Tag};
pub use view::ViewSpec;
pub use writer::{ContainerWriter, SectionOptions};
