//! From a [`Scene`] to a running [`Dfsph`] simulation: every boundary gets its density map
//! (baked on demand and cached by a hash of its geometry and parameters, or read from a baked
//! asset), fluid blocks are checked against the boundaries, and particles that start inside a
//! boundary are removed.
//!
//! ```no_run
//! use seam_bake::scene::Scene;
//! use seam_bake::simulation::Simulation;
//! let scene = Scene::load("assets/scenes/dam_break.json")?;
//! let mut sim = Simulation::new(&scene, "assets/scenes".as_ref(), "cache".as_ref(), &mut |_, _| {})?;
//! while sim.solver.time() < 0.1 {
//!     let stats = sim.solver.step();
//!     assert!(stats.min_boundary_distance > 0.0);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use seam_formats::{AssetKind, Container, Manifest, Source};
use seam_runtime::boundary::DensityMap;
use seam_runtime::dfsph::{Boundary, Dfsph};
use seam_runtime::sdf::HpSdf;
use serde_json::json;

use crate::density_bake::{self, CellSpec, CubatureRule, DensityOptions};
use crate::distance::{MeshDistance, SignMode};
use crate::hp_fit::SignedDistance;
use crate::mesh::TriangleMesh;
use crate::mesh_check;
use crate::scene::{BoundarySpec, Geometry, Motion, Scene};

/// Why a scene cannot be simulated.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    /// A boundary's input cannot be read or used.
    #[error("boundaries[{index}] ({what}): {message}")]
    Boundary {
        /// The boundary's index in the scene.
        index: usize,
        /// Its geometry, in words.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// A fluid block has no boundary near it.
    #[error(
        "fluid[{index}] ({min:?} to {max:?}) lies outside every boundary's density map: its \
         particles would never meet a wall"
    )]
    FluidOutside {
        /// The block's index.
        index: usize,
        /// Its lower corner.
        min: [f64; 3],
        /// Its upper corner.
        max: [f64; 3],
    },
    /// No particle is left.
    #[error("every fluid particle starts inside a boundary")]
    NoFluid,
}

/// What happened to one boundary while preparing the scene.
#[derive(Debug, Clone)]
pub struct PreparedBoundary {
    /// The density-map asset used.
    pub path: PathBuf,
    /// `true` when it was baked now, `false` when it came from the cache or the scene.
    pub baked: bool,
    /// Seconds spent baking.
    pub seconds: f64,
    /// Bytes of the asset.
    pub bytes: u64,
}

/// A scene ready to step.
pub struct Simulation {
    /// The solver with the scene's fluid and boundaries.
    pub solver: Dfsph,
    /// One entry per scene boundary.
    pub boundaries: Vec<PreparedBoundary>,
    /// Particles of the fluid blocks that started inside a boundary and were removed.
    pub removed_particles: usize,
}

/// The exact signed distance of a boundary in its own frame, when the scene has its source.
type Exact = Box<dyn SignedDistance>;

struct ShapeDistance(crate::shapes::Shape);

impl SignedDistance for ShapeDistance {
    fn distance(&self, p: [f64; 3]) -> f64 {
        self.0.distance(p)
    }
}

struct SdfDistance(HpSdf);

impl SignedDistance for SdfDistance {
    fn distance(&self, p: [f64; 3]) -> f64 {
        self.0.distance(&Point3::from(p))
    }
}

fn describe(g: &Geometry) -> String {
    match g {
        Geometry::Mesh { path, .. } => format!("mesh {}", path.display()),
        Geometry::Sdf { path } => format!("hp-SDF {}", path.display()),
        Geometry::DensityMap { path } => format!("density map {}", path.display()),
        other => other
            .shape()
            .map_or_else(|| "shape".into(), |s| s.name().to_owned()),
    }
}

impl Simulation {
    /// Prepares `scene`: paths in it are relative to `scene_dir`; baked maps are cached in
    /// `cache_dir` (created if missing). `progress(stage, fraction)` reports baking.
    pub fn new(
        scene: &Scene,
        scene_dir: &Path,
        cache_dir: &Path,
        progress: &mut dyn FnMut(&str, f64),
    ) -> Result<Simulation, SimulationError> {
        let mut boundaries = Vec::new();
        let mut prepared = Vec::new();
        let mut exacts: Vec<Option<(Exact, f64, bool)>> = Vec::new();
        for (index, spec) in scene.boundaries.iter().enumerate() {
            let (map, info, exact) = prepare(scene, index, spec, scene_dir, cache_dir, progress)?;
            let mut b = Boundary::placed(map, spec.orientation(), Vector3::from(spec.translation));
            if let Motion::Animated {
                linear_velocity,
                angular_velocity,
            } = spec.motion
            {
                b.linear_velocity = Vector3::from(linear_velocity);
                b.angular_velocity = Vector3::from(angular_velocity);
            }
            boundaries.push(b);
            prepared.push(info);
            exacts.push(exact.map(|e| (e, spec.thickness, spec.invert)));
        }
        // Every block must lie (at least partly) in some boundary's map.
        let local = |b: &Boundary, x: &Vector3<f64>| -> Point3<f64> {
            Point3::from(b.rotation.inverse_transform_vector(&(x - b.translation)))
        };
        for (index, block) in scene.fluid.iter().enumerate() {
            let p = seam_runtime::dfsph::Particles::lattice(
                block.min,
                block.max,
                scene.solver.particle_radius,
            );
            let near = p.x.iter().any(|x| {
                boundaries.iter().any(|b| {
                    let d = b.map.get().domain();
                    let q = local(b, x);
                    (0..3).all(|a| q[a] >= d.min[a] && q[a] <= d.max[a])
                })
            });
            if !near {
                return Err(SimulationError::FluidOutside {
                    index,
                    min: block.min,
                    max: block.max,
                });
            }
        }
        let mut particles = scene.particles();
        let before = particles.len();
        particles.retain(|x| {
            boundaries.iter().zip(&exacts).all(|(b, e)| match e {
                Some((d, thickness, invert)) => {
                    let raw = d.distance(local(b, x).coords.into());
                    let phi = if *invert { -raw } else { raw } - thickness;
                    phi >= 0.0
                }
                // A prebaked map: the solver projects particles inside its band.
                None => true,
            })
        });
        let removed = before - particles.len();
        if particles.is_empty() {
            return Err(SimulationError::NoFluid);
        }
        Ok(Simulation {
            solver: Dfsph::new(scene.params(), particles, boundaries),
            boundaries: prepared,
            removed_particles: removed,
        })
    }
}

/// The density map of one boundary: from the scene's asset, the cache, or a fresh bake.
fn prepare(
    scene: &Scene,
    index: usize,
    spec: &BoundarySpec,
    scene_dir: &Path,
    cache_dir: &Path,
    progress: &mut dyn FnMut(&str, f64),
) -> Result<(Arc<DensityMap>, PreparedBoundary, Option<Exact>), SimulationError> {
    let what = describe(&spec.geometry);
    let fail = |message: String| SimulationError::Boundary {
        index,
        what: what.clone(),
        message,
    };
    let r = scene.support_radius();
    let rho0 = scene.solver.rest_density;
    let open_map = |path: &Path| -> Result<(Arc<DensityMap>, u64), SimulationError> {
        let map = DensityMap::open(path).map_err(|e| fail(format!("{}: {e}", path.display())))?;
        let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        Ok((Arc::new(map), bytes))
    };
    if let Geometry::DensityMap { path } = &spec.geometry {
        let path = scene_dir.join(path);
        let (map, bytes) = open_map(&path)?;
        let (mr, mrho) = (map.get().radius(), map.get().rest_density());
        if (mr - r).abs() > 1e-9 * r || (mrho - rho0).abs() > 1e-9 * rho0 {
            return Err(fail(format!(
                "the map was baked for support radius {mr} and rest density {mrho}, the scene \
                 needs {r} (4 × particle_radius) and {rho0}"
            )));
        }
        let info = PreparedBoundary {
            path,
            baked: false,
            seconds: 0.0,
            bytes,
        };
        return Ok((map, info, None));
    }
    // The exact distance and what identifies it.
    let (exact, bounds, source, content): (Exact, seam_formats::Aabb, Source, Vec<u8>) =
        match &spec.geometry {
            Geometry::Mesh { path, weld, scale } => {
                let path = scene_dir.join(path);
                let bytes = std::fs::read(&path)
                    .map_err(|e| fail(format!("cannot read {}: {e}", path.display())))?;
                let mut mesh = TriangleMesh::load(&path).map_err(|e| fail(e.to_string()))?;
                if let Some(eps) = weld {
                    mesh.weld(*eps);
                }
                if let Some(s) = scale {
                    mesh.transform(*s, [0.0; 3]);
                }
                let report = mesh_check::check(&mesh);
                if !report.is_usable() || !report.is_closed_manifold() {
                    return Err(fail(format!(
                        "not a closed, consistently oriented mesh:\n{report}"
                    )));
                }
                let bounds = mesh.bounds().ok_or_else(|| fail("no vertices".into()))?;
                let hash = seam_formats::content_hash(&bytes);
                (
                    Box::new(MeshDistance::new(&mesh, SignMode::PseudoNormal)),
                    bounds,
                    Source {
                        name: path.display().to_string(),
                        content_hash: Some(hash.clone()),
                    },
                    hash.into_bytes(),
                )
            }
            Geometry::Sdf { path } => {
                let path = scene_dir.join(path);
                let bytes = std::fs::read(&path)
                    .map_err(|e| fail(format!("cannot read {}: {e}", path.display())))?;
                let container = Container::from_bytes(&bytes).map_err(|e| fail(e.to_string()))?;
                if container.kind() != AssetKind::HpSdf {
                    return Err(fail(format!("a {} asset, not an hp-SDF", container.kind())));
                }
                let sdf =
                    HpSdf::from_container(Arc::new(container)).map_err(|e| fail(e.to_string()))?;
                let bounds = sdf.get().domain();
                let hash = seam_formats::content_hash(&bytes);
                (
                    Box::new(SdfDistance(sdf)),
                    bounds,
                    Source {
                        name: path.display().to_string(),
                        content_hash: Some(hash.clone()),
                    },
                    hash.into_bytes(),
                )
            }
            other => {
                let shape = other
                    .shape()
                    .ok_or_else(|| fail("unknown geometry".into()))?;
                (
                    Box::new(ShapeDistance(shape)),
                    shape.bounds(),
                    Source {
                        name: shape.source_name(),
                        content_hash: None,
                    },
                    Vec::new(),
                )
            }
        };
    let options = DensityOptions {
        radius: r,
        rest_density: rho0,
        cells: CellSpec::Size(spec.cell_size.unwrap_or(0.5 * r)),
        invert: spec.invert,
        thickness: spec.thickness,
        volume: false,
        tolerance: spec.tolerance.unwrap_or(0.1),
        rule: CubatureRule::GaussKronrod7,
        ..DensityOptions::default()
    };
    // The cache key: the map's inputs, not where the object is placed.
    let key = {
        let mut text = json!({
            "format": "seam density-map cache 1",
            "geometry": match &spec.geometry {
                Geometry::Mesh { weld, scale, .. } => {
                    json!({ "mesh": { "weld": weld, "scale": scale } })
                }
                Geometry::Sdf { .. } => json!("sdf"),
                g => serde_json::to_value(g).unwrap_or_default(),
            },
            "support_radius": r,
            "rest_density": rho0,
            "cell_size": spec.cell_size.unwrap_or(0.5 * r),
            "invert": spec.invert,
            "thickness": spec.thickness,
            "tolerance": options.tolerance,
        })
        .to_string()
        .into_bytes();
        text.extend_from_slice(&content);
        xxhash_rust::xxh3::xxh3_64(&text)
    };
    let stem = match &spec.geometry {
        Geometry::Mesh { path, .. } | Geometry::Sdf { path } => path
            .file_stem()
            .map_or_else(|| "boundary".into(), |s| s.to_string_lossy().into_owned()),
        g => g.shape().map_or("boundary", |s| s.name()).to_owned(),
    };
    let path = cache_dir.join(format!("{stem}-{key:016x}.seam"));
    if path.exists()
        && let Ok((map, bytes)) = open_map(&path)
    {
        let info = PreparedBoundary {
            path,
            baked: false,
            seconds: 0.0,
            bytes,
        };
        return Ok((map, info, Some(exact)));
    }
    std::fs::create_dir_all(cache_dir).map_err(|e| {
        fail(format!(
            "cannot create the cache {}: {e}",
            cache_dir.display()
        ))
    })?;
    let start = Instant::now();
    let stage = format!("baking the density map of boundaries[{index}] ({what})");
    let baked = density_bake::bake(&*exact, bounds, &options, &mut |s, f| {
        progress(&format!("{stage}: {s}"), f)
    })
    .map_err(|e| fail(e.to_string()))?;
    let seconds = start.elapsed().as_secs_f64();
    let mut manifest = Manifest::new("density-map");
    manifest.source = Some(source);
    manifest.domain = Some(baked.domain);
    if let serde_json::Value::Object(m) = json!({
        "support_radius": r,
        "rest_density": rho0,
        "grid": baked.grid,
        "invert": spec.invert,
        "thickness": spec.thickness,
        "tolerance": options.tolerance,
        "baked_by": "seam run (scene cache)",
    }) {
        manifest.parameters = m;
    }
    let bytes = baked
        .with_writer(&manifest, |w| w.write_atomic(&path))
        .map_err(|e| fail(format!("writing {}: {e}", path.display())))?;
    let (map, _) = open_map(&path)?;
    let info = PreparedBoundary {
        path,
        baked: true,
        seconds,
        bytes,
    };
    Ok((map, info, Some(exact)))
}

/// The orientation of a boundary as `[w, x, y, z]`.
pub fn quaternion_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}
