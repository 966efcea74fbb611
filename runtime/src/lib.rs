//! # seam-runtime
//!
//! The lean runtime of Seam: it maps baked assets (through [`seam_formats`]) and answers
//! queries and simulations from them. It has no mesh import, no bake code and no viewer;
//! a game or simulator links only this crate and `seam-formats`.
//!
//! Modules are named after the concept they implement:
//!
//! - [`legendre`]: normalized Legendre polynomials and the tensor-product basis (Eq. 5.4).
//! - [`sdf`]: constant-time queries of hp-adaptive signed distance fields (chapter 5).
//! - [`dense_grid`]: trilinear lookup in a dense grid, the naive baseline for the
//!   hp-adaptive SDF.
//! - [`kernel`]: the cubic spline SPH kernel and its lookup tables (Sect. 6.7).
//! - [`neighborhood`]: fixed-radius neighbour search by compact hashing with z-order sorting,
//!   for the SPH solvers (chapter 6).
//! - [`serendipity`]: the 32-node cubic serendipity element (Eq. 7.7–7.8).
//! - [`dfsph`]: the divergence-free SPH solver (Algorithms 6.1–6.3) on density-map
//!   boundaries.
//! - [`particle_boundary`]: particle-sampled boundaries (Akinci et al. 2012), the baseline
//!   of chapter 7.
//! - [`rigid_body`]: rigid bodies moved by the fluid (two-way coupling, Sect. 7.5), with
//!   hinges and contacts.
//! - [`refinement`]: the reversible refinement scheme for tetrahedral meshes (Sect. 3.4).
//! - [`tet_quality`]: dihedral angles and the quality statistics of Table 3.1.
//! - [`boundary`]: density-map boundaries: ρB, Φ, their gradients and the boundary volume
//!   in constant time (chapter 7).
//!
//! ```
//! use nalgebra::Point3;
//! use seam_formats::{Aabb, Container, Manifest};
//! use seam_formats::dense_grid::{self, Samples};
//! use seam_runtime::dense_grid::DenseGridField;
//!
//! // f(x, y, z) = x on a 2×2×2 grid over the unit cube.
//! let values = [0.0f32, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0];
//! let bytes = dense_grid::writer(Aabb::new([0.0; 3], [1.0; 3]), [2, 2, 2],
//!     Samples::F32(&values), &Manifest::new("dense-grid"), Default::default())?.to_bytes()?;
//! let container = Container::from_bytes(&bytes)?;
//! let field = DenseGridField::from_container(&container)?;
//! assert_eq!(field.value(&Point3::new(0.25, 0.5, 0.5)), Some(0.25));
//! # Ok::<(), seam_formats::Error>(())
//! ```

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    warn(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod boundary;
pub mod dense_grid;
pub mod dfsph;
pub mod kernel;
pub mod keyframes;
pub mod legendre;
pub mod neighborhood;
pub mod particle_boundary;
pub mod refinement;
pub mod rigid_body;
pub mod sdf;
pub mod serendipity;
pub mod tet_quality;

pub use seam_formats;
