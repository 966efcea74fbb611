//! # seam-bake
//!
//! The offline side of Seam: it turns geometry into baked assets. This crate holds everything
//! the runtime must not carry: mesh import, exact distances, fitting, quadrature and writing
//! assets, and the `seam` command line (`src/main.rs`).
//!
//! - [`shapes`]: analytic shapes with exact signed distances (sphere, torus, box), for demos
//!   and tests that need a reference with no mesh in the way.
//! - [`grid`]: baking a dense grid of samples of any signed distance, in parallel and
//!   deterministically.
//! - [`tets`]: tetrahedral meshes (positively oriented, no unused vertices) and their quality,
//!   volume and boundary.
//! - [`tet_blocks`]: structured box meshes of five tetrahedra per cuboid, the beams and slabs of
//!   the fracture experiments (chapter 3).
//! - [`isosurface_stuffing`]: tetrahedral meshes of the inside of any signed distance on a BCC
//!   lattice; on surfaces smooth at the scale of the lattice its dihedral angles keep Labelle
//!   & Shewchuk 2007's bound [10.78°, 164.74°] (see the module for what arbitrary input reaches).
//! - [`inspect`]: pictures of baked assets (slices of hp-SDFs and density maps, tetrahedra by
//!   quality and generation, the dihedral angle histogram) as PNG images, for `seam inspect`.
//!
//! ```
//! use seam_bake::grid::{bake_dense_grid, Precision};
//! use seam_bake::shapes::Shape;
//! use seam_formats::{Container, dense_grid::DenseGrid};
//!
//! let shape = Shape::torus();
//! let baked = bake_dense_grid(&|p| shape.distance(p), shape.bounds().padded(0.1), 16, Precision::F32)?;
//! let bytes = baked.writer(&baked.manifest(&shape.source_name(), shape.parameters()), Default::default())?.to_bytes()?;
//! let container = Container::from_bytes(&bytes)?;
//! // The torus is flat: 16 cells across, fewer along z.
//! assert_eq!(DenseGrid::new(&container)?.nodes(), [17, 17, 6]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    warn(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod coefficient_quantization;
pub mod continuity;
pub mod degree_truncation;
pub mod density_bake;
pub mod distance;
pub mod fluid_placement;
pub mod frames;
pub mod grid;
pub mod hp_fit;
pub mod inspect;
#[cfg(feature = "rerun")]
pub mod inspect_rerun;
pub mod inspect_scene;
pub mod isosurface_stuffing;
pub mod mass_properties;
pub mod mesh;
pub mod mesh_check;
pub mod quadrature;
#[cfg(feature = "rerun")]
pub mod run_recording;
pub mod scene;
pub mod sdf_bake;
pub mod shapes;
pub mod simulation;
pub mod surface_sampling;
pub mod tet_blocks;
pub mod tets;
