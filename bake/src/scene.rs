//! Scene files: fluid blocks, boundary objects and solver settings in JSON, the input of
//! `seam run` (documented in `docs/scenes.md`).
//!
//! A scene is close in spirit to SPlisHSPlasH's: blocks of fluid particles, boundary objects
//! (an analytic shape, a mesh, an hp-SDF or an already baked density map, each with a
//! transform, static or animated), the solver's parameters and the output settings. Unknown
//! keys, wrong types and out-of-range values are refused with the key's path and, for syntax
//! and type errors, the line and column.
//!
//! ```
//! use seam_bake::scene::Scene;
//! let scene = Scene::from_json(r#"{
//!     "solver": { "particle_radius": 0.025 },
//!     "fluid": [ { "min": [-0.5, 0.0, -0.5], "max": [0.0, 0.5, 0.0] } ],
//!     "boundaries": [ { "geometry": { "box": { "half": [1.0, 1.0, 1.0] } }, "invert": true } ]
//! }"#)?;
//! assert_eq!(scene.params().particle_radius, 0.025);
//! assert!(Scene::from_json(r#"{ "solver": { "particle_radius": 0.025, "viscosty": 0.1 } }"#)
//!     .unwrap_err().to_string().contains("unknown field `viscosty`"));
//! # Ok::<(), seam_bake::scene::SceneError>(())
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Unit, UnitQuaternion, Vector3};
use seam_runtime::dfsph::{BoundaryPrediction, DfsphParams, Particles, WarmStartScheme};
use serde::{Deserialize, Serialize};

use crate::shapes::Shape;

/// Why a scene cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file cannot be read.
    #[error("cannot read the scene {path}: {source}")]
    Io {
        /// The scene file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid JSON, an unknown key or a wrong type.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The scene file (`<string>` for text).
        path: PathBuf,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A value out of range or inconsistent with another.
    #[error("{path}: `{key}`: {message}")]
    Invalid {
        /// The scene file (`<string>` for text).
        path: PathBuf,
        /// The key's path in the scene, for example `fluid[1].max`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

fn default_rest_density() -> f64 {
    1000.0
}
fn default_gravity() -> [f64; 3] {
    [0.0, -9.81, 0.0]
}
fn default_density_tolerance() -> f64 {
    1e-4
}
fn default_divergence_tolerance() -> f64 {
    1e-3
}
fn default_cfl() -> f64 {
    1.0
}
fn default_dt_min() -> f64 {
    1e-5
}
fn default_dt_max() -> f64 {
    5e-3
}
fn default_viscosity() -> f64 {
    0.01
}
fn default_true() -> bool {
    true
}
fn default_max_iterations() -> usize {
    100
}
fn default_resort() -> usize {
    100
}

/// Solver settings (`"solver"`). Only `particle_radius` is required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// Particle radius r_p (m); the kernel support is 4 r_p.
    pub particle_radius: f64,
    /// Rest density ρ0 (kg/m³).
    #[serde(default = "default_rest_density")]
    pub rest_density: f64,
    /// Gravity (m/s²).
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 3],
    /// Average density error target η_ρ, relative to ρ0 (0.0005 = 0.05 %).
    #[serde(default = "default_density_tolerance")]
    pub density_tolerance: f64,
    /// Average divergence error target η_div, relative to ρ0 per step.
    #[serde(default = "default_divergence_tolerance")]
    pub divergence_tolerance: f64,
    /// CFL factor λ: Δt = λ · 0.4 · 2 r_p / ‖v_max‖.
    #[serde(default = "default_cfl")]
    pub cfl_factor: f64,
    /// Smallest time step (s).
    #[serde(default = "default_dt_min")]
    pub dt_min: f64,
    /// Largest time step (s). `dt_min = dt_max` fixes the step.
    #[serde(default = "default_dt_max")]
    pub dt_max: f64,
    /// XSPH viscosity coefficient.
    #[serde(default = "default_viscosity")]
    pub viscosity: f64,
    /// Run the divergence-free solver.
    #[serde(default = "default_true")]
    pub divergence_solver: bool,
    /// Warm-start both solvers.
    #[serde(default = "default_true")]
    pub warm_start: bool,
    /// What the warm starts reuse: `"half_total"` (the default) or `"thesis_gated"`.
    #[serde(default)]
    pub warm_start_scheme: WarmStartSchemeSpec,
    /// Iteration limit of each solver.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// Re-sort particles along the z-order curve every this many steps (0: never).
    #[serde(default = "default_resort")]
    pub resort_interval: usize,
    /// Surface tension coefficient γ of Akinci et al. 2013 (0: off).
    #[serde(default)]
    pub surface_tension: f64,
    /// How the fluid sees every boundary: `"density_map"` (chapter 7) or `"particles"` (the
    /// particle-sampled boundaries of Akinci et al. 2012, the baseline).
    #[serde(default)]
    pub boundary_model: BoundaryModel,
    /// Spacing of boundary particles (m) for `"particles"`; default the particle diameter
    /// 2 r_p, the sampling the thesis compares against.
    #[serde(default)]
    pub boundary_spacing: Option<f64>,
    /// Coulomb friction coefficient of contacts between rigid bodies and walls.
    #[serde(default = "default_contact_friction")]
    pub contact_friction: f64,
    /// Evaluate the kernel through the lookup tables of thesis Sect. 6.7 instead of directly
    /// (docs/results/sph.md measures both).
    #[serde(default)]
    pub kernel_tables: bool,
    /// How the density solver predicts ρ_B at `t + Δt`: `"linear"` (first order, the default;
    /// stable where particles cross features thinner than r within a step or are squeezed
    /// between two boundaries) or `"advected"` (the map re-sampled at the advected position,
    /// the thesis' choice).
    #[serde(default)]
    pub boundary_prediction: BoundaryPredictionSpec,
}

/// `"solver.boundary_prediction"`: see [`seam_runtime::dfsph::BoundaryPrediction`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryPredictionSpec {
    /// Re-sample the maps at the advected position (thesis Sect. 7.4).
    Advected,
    /// First-order Taylor prediction (the default).
    #[default]
    Linear,
}

/// `"solver.warm_start_scheme"`: see [`seam_runtime::dfsph::WarmStartScheme`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmStartSchemeSpec {
    /// Half the last step's total stiffness, at every particle (the default).
    #[default]
    HalfTotal,
    /// The thesis' last solve's sum in full, at particles predicted to compress.
    ThesisGated,
}

fn default_contact_friction() -> f64 {
    0.3
}

/// How the fluid sees the boundaries (`"solver.boundary_model"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryModel {
    /// Density maps (thesis chapter 7).
    #[default]
    DensityMap,
    /// Boundary particles with pseudo masses (Akinci et al. 2012).
    Particles,
}

/// A block of fluid particles on a cubic lattice of spacing 2 r_p (`"fluid"` entries), filled
/// as SPlisHSPlasH fills one: [`Particles::lattice`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidBlock {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    /// Initial velocity (m/s).
    #[serde(default)]
    pub velocity: [f64; 3],
    /// What happens to the block's particles that start inside a boundary's solid.
    #[serde(default)]
    pub inside: StartInside,
}

impl FluidBlock {
    /// The block's particles at radius `particle_radius`, moving at its velocity.
    pub fn particles(&self, particle_radius: f64) -> Particles {
        let mut p = Particles::lattice(self.min, self.max, particle_radius);
        p.v.fill(Vector3::from(self.velocity));
        p
    }
}

/// What happens to fluid particles that start inside a boundary's solid (`"inside"` of a
/// fluid block); see [`crate::fluid_placement`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartInside {
    /// Pushed out to the fluid side, mirrored across the surface (the fluid's volume is kept).
    #[default]
    PushOut,
    /// Removed (the solid takes the place of the fluid it overlaps: a body placed into a
    /// pool without raising its level).
    Remove,
}

/// The geometry of a boundary object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Geometry {
    /// An axis-aligned box centred at the origin.
    Box {
        /// Half the side lengths.
        half: [f64; 3],
    },
    /// A sphere centred at the origin.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A torus around the z axis.
    Torus {
        /// Distance from the centre to the tube's centre line.
        major: f64,
        /// Tube radius.
        minor: f64,
    },
    /// A capsule around the z axis.
    Capsule {
        /// Half the length of the axis segment.
        half_length: f64,
        /// Radius.
        radius: f64,
    },
    /// A closed triangle mesh (OBJ, PLY, STL), path relative to the scene file.
    Mesh {
        /// The mesh file.
        path: PathBuf,
        /// Merge vertices closer than this before validation.
        #[serde(default)]
        weld: Option<f64>,
        /// Uniform scale applied to the mesh's coordinates (before the object's transform).
        #[serde(default)]
        scale: Option<f64>,
    },
    /// A paddle wheel around the z axis (Fig. 7.9): hub, paddles reaching to `radius`,
    /// extruded over `width` ([`crate::shapes::paddle_wheel_mesh`]).
    PaddleWheel {
        /// Hub radius.
        hub: f64,
        /// Outer radius of the paddles.
        radius: f64,
        /// Number of paddles (≥ 3).
        paddles: u32,
        /// Paddle thickness.
        thickness: f64,
        /// Extent along the axis.
        width: f64,
    },
    /// An hp-SDF asset (`seam bake sdf`), path relative to the scene file.
    Sdf {
        /// The asset.
        path: PathBuf,
    },
    /// A density map baked beforehand (`seam bake density-map`) for this scene's support
    /// radius and rest density.
    DensityMap {
        /// The asset.
        path: PathBuf,
    },
}

impl Geometry {
    /// The analytic shape, for the four shape variants.
    pub fn shape(&self) -> Option<Shape> {
        Some(match *self {
            Geometry::Box { half } => Shape::Box { half },
            Geometry::Sphere { radius } => Shape::Sphere { radius },
            Geometry::Torus { major, minor } => Shape::Torus { major, minor },
            Geometry::Capsule {
                half_length,
                radius,
            } => Shape::Capsule {
                half_length,
                radius,
            },
            _ => return None,
        })
    }
}

/// A rotation as axis and angle in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    /// Axis (need not be normalised).
    pub axis: [f64; 3],
    /// Angle in degrees.
    pub angle: f64,
}

/// How a boundary moves.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Motion {
    /// It does not move.
    #[default]
    Static,
    /// Prescribed rigid motion at constant velocities (a rotating drum, a moving wall).
    Animated {
        /// Linear velocity of the object's origin (m/s).
        #[serde(default)]
        linear_velocity: [f64; 3],
        /// Angular velocity (rad/s, world frame).
        #[serde(default)]
        angular_velocity: [f64; 3],
    },
    /// Prescribed rigid motion through keyframes (a wave paddle, a piston): the pose is
    /// interpolated at constant velocity between consecutive keyframes (straight line, and
    /// spherical linear interpolation of the orientation, the shorter way round), rests before
    /// the first and after the last, or loops with `repeat` (first keyframe at time 0, last
    /// one on the first pose; time wraps modulo the last keyframe's time). The keyframes'
    /// poses replace the boundary's `translation` and `rotation`, which must be left out
    /// ([`seam_runtime::keyframes`]).
    Keyframed {
        /// The poses, in increasing time.
        keyframes: Vec<KeyframeSpec>,
        /// Loop the track.
        #[serde(default)]
        repeat: bool,
    },
    /// A rigid body moved by the fluid, gravity and contacts (two-way coupling).
    Dynamic {
        /// Density of the body's material (kg/m³).
        density: f64,
        /// Wall thickness (m) of a hollow body (`invert: true`): its solid is the shell
        /// between the surface and this far outside it. Default twice the support radius,
        /// 8 r_p: a density map's ρ_B reaches 2r from its surface (γ of Eq. 7.6 spans r, the
        /// kernel another r), so fluid inside never sees the boundaries outside.
        #[serde(default)]
        wall: Option<f64>,
        /// Initial velocity of the centre of mass (m/s).
        #[serde(default)]
        linear_velocity: [f64; 3],
        /// Initial angular velocity (rad/s, world frame).
        #[serde(default)]
        angular_velocity: [f64; 3],
        /// How it is held.
        #[serde(default)]
        joint: JointSpec,
        /// Density changes `[time, density]` in increasing time (Fig. 7.12 doubles it every
        /// 3 s).
        #[serde(default)]
        density_schedule: Vec<[f64; 2]>,
    },
}

impl Motion {
    /// The wall thickness of a dynamic body whose `wall` key says `wall`: that, or the
    /// default 8 r_p for particle radius `particle_radius`.
    pub fn wall_thickness(wall: Option<f64>, particle_radius: f64) -> f64 {
        wall.unwrap_or(8.0 * particle_radius)
    }

    /// The wall thickness of a dynamic body ([`Motion::wall_thickness`]); `None` for a
    /// boundary that is not dynamic.
    pub fn dynamic_wall(&self, particle_radius: f64) -> Option<f64> {
        match self {
            Motion::Dynamic { wall, .. } => Some(Motion::wall_thickness(*wall, particle_radius)),
            _ => None,
        }
    }
}

/// One pose of a keyframed boundary (`"keyframes"` entries).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeyframeSpec {
    /// Time (s).
    pub time: f64,
    /// Position of the object's origin (m).
    #[serde(default)]
    pub translation: [f64; 3],
    /// Orientation (none: the identity).
    #[serde(default)]
    pub rotation: Option<Rotation>,
}

impl Motion {
    /// The keyframe track of a keyframed motion; `None` for the other motions.
    pub fn track(
        &self,
    ) -> Option<
        Result<seam_runtime::keyframes::KeyframeTrack, seam_runtime::keyframes::KeyframeError>,
    > {
        let Motion::Keyframed { keyframes, repeat } = self else {
            return None;
        };
        let keys = keyframes
            .iter()
            .map(|k| seam_runtime::keyframes::Keyframe {
                time: k.time,
                translation: Vector3::from(k.translation),
                rotation: k
                    .rotation
                    .map_or(UnitQuaternion::identity(), |r| r.quaternion()),
            })
            .collect();
        Some(seam_runtime::keyframes::KeyframeTrack::new(keys, *repeat))
    }
}

/// How a dynamic body is held (`"joint"`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum JointSpec {
    /// Free.
    #[default]
    Free,
    /// Turns about a world axis only.
    Hinge {
        /// A point on the axis (m, world).
        anchor: [f64; 3],
        /// The axis direction (world).
        axis: [f64; 3],
    },
    /// Held in place (the fluid's force on it is still measured).
    Fixed,
}

/// A boundary object (`"boundaries"` entries).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    /// Its geometry.
    pub geometry: Geometry,
    /// The fluid is inside the geometry (tanks).
    #[serde(default)]
    pub invert: bool,
    /// Surface offset into the fluid (m).
    #[serde(default)]
    pub thickness: f64,
    /// Position of the object's origin (m).
    #[serde(default)]
    pub translation: [f64; 3],
    /// Orientation.
    #[serde(default)]
    pub rotation: Option<Rotation>,
    /// Motion.
    #[serde(default)]
    pub motion: Motion,
    /// Density-map cell size (m); default half the support radius.
    #[serde(default)]
    pub cell_size: Option<f64>,
    /// Density-map integration tolerance relative to ρ0.
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Friction coefficient µ of the fluid on this boundary (Sect. 7.5; 0: frictionless).
    #[serde(default)]
    pub friction: f64,
}

/// A rotation or hinge axis that normalises: a finite, non-zero length (which also rules out
/// non-finite components).
fn usable_axis(a: &[f64; 3]) -> bool {
    let n = Vector3::from(*a).norm();
    n.is_finite() && n > 0.0
}

impl Rotation {
    /// An axis that normalises and a finite angle.
    fn is_valid(&self) -> bool {
        usable_axis(&self.axis) && self.angle.is_finite()
    }
}

impl BoundarySpec {
    /// The orientation as a quaternion.
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        self.rotation
            .map_or(UnitQuaternion::identity(), |r| r.quaternion())
    }
}

impl Rotation {
    /// The rotation as a quaternion (the identity for a zero axis).
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        let axis = Vector3::from(self.axis);
        if axis.norm() > 0.0 {
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), self.angle.to_radians())
        } else {
            UnitQuaternion::identity()
        }
    }
}

/// Output formats of particle frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameFormat {
    /// Legacy binary VTK polydata (ParaView), with velocity, density, pressure and id.
    Vtk,
    /// Binary PLY point cloud (splashsurf reads it for surface reconstruction).
    Ply,
}

fn default_fps() -> f64 {
    25.0
}
fn default_until() -> f64 {
    2.0
}
fn default_formats() -> Vec<FrameFormat> {
    vec![FrameFormat::Vtk]
}

/// Output settings (`"output"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Frames per simulated second (0: no frames).
    #[serde(default = "default_fps")]
    pub fps: f64,
    /// Simulated time to stop at (s).
    #[serde(default = "default_until")]
    pub until: f64,
    /// Frame formats.
    #[serde(default = "default_formats")]
    pub formats: Vec<FrameFormat>,
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec {
            fps: default_fps(),
            until: default_until(),
            formats: default_formats(),
        }
    }
}

/// The most fluid particles a scene may hold (identifiers are `u32`).
pub const MAX_PARTICLES: u32 = u32::MAX;

/// A scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// A name for outputs.
    #[serde(default)]
    pub name: Option<String>,
    /// A free-form description.
    #[serde(default)]
    pub description: Option<String>,
    /// Solver settings.
    pub solver: SolverSpec,
    /// Fluid blocks.
    #[serde(default)]
    pub fluid: Vec<FluidBlock>,
    /// Boundary objects.
    #[serde(default)]
    pub boundaries: Vec<BoundarySpec>,
    /// Output settings.
    #[serde(default)]
    pub output: OutputSpec,
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Scene {
    /// Parses and validates a scene from JSON text.
    pub fn from_json(text: &str) -> Result<Scene, SceneError> {
        Scene::parse(text, Path::new("<string>"))
    }

    /// Reads, parses and validates a scene file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Scene::parse(&text, path)
    }

    fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
        let scene: Scene = serde_json::from_str(text).map_err(|e| SceneError::Parse {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        scene.validate(path)?;
        Ok(scene)
    }

    /// Checks ranges and consistency; `path` names the scene in errors.
    pub fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let bad = |key: String, message: String| SceneError::Invalid {
            path: path.to_path_buf(),
            key,
            message,
        };
        let s = &self.solver;
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(
                    format!("solver.{key}"),
                    format!("must be a positive number, is {v}"),
                ))
            }
        };
        positive("particle_radius", s.particle_radius)?;
        positive("rest_density", s.rest_density)?;
        positive("density_tolerance", s.density_tolerance)?;
        positive("divergence_tolerance", s.divergence_tolerance)?;
        positive("cfl_factor", s.cfl_factor)?;
        positive("dt_min", s.dt_min)?;
        positive("dt_max", s.dt_max)?;
        if s.dt_min > s.dt_max {
            return Err(bad(
                "solver.dt_min".into(),
                format!("{} is larger than dt_max = {}", s.dt_min, s.dt_max),
            ));
        }
        if s.cfl_factor > 1.0 {
            return Err(bad(
                "solver.cfl_factor".into(),
                format!(
                    "{} is above 1: a step could carry particles across a boundary's band",
                    s.cfl_factor
                ),
            ));
        }
        if !(s.viscosity.is_finite() && (0.0..=1.0).contains(&s.viscosity)) {
            return Err(bad(
                "solver.viscosity".into(),
                format!("must lie in [0, 1], is {}", s.viscosity),
            ));
        }
        if !(s.surface_tension.is_finite() && s.surface_tension >= 0.0) {
            return Err(bad(
                "solver.surface_tension".into(),
                format!("must be ≥ 0, is {}", s.surface_tension),
            ));
        }
        if !finite3(&s.gravity) {
            return Err(bad("solver.gravity".into(), "must be finite".into()));
        }
        if let Some(h) = s.boundary_spacing
            && !(h.is_finite() && h > 0.0 && h >= 0.1 * s.particle_radius)
        {
            return Err(bad(
                "solver.boundary_spacing".into(),
                format!("must be a positive number of at least r_p / 10, is {h}"),
            ));
        }
        if !(s.contact_friction.is_finite() && s.contact_friction >= 0.0) {
            return Err(bad(
                "solver.contact_friction".into(),
                format!("must be ≥ 0, is {}", s.contact_friction),
            ));
        }
        if s.max_iterations == 0 {
            return Err(bad(
                "solver.max_iterations".into(),
                "must be at least 1".into(),
            ));
        }
        if self.fluid.is_empty() {
            return Err(bad("fluid".into(), "the scene has no fluid block".into()));
        }
        for (i, b) in self.fluid.iter().enumerate() {
            if !finite3(&b.min) || !finite3(&b.max) || !finite3(&b.velocity) {
                return Err(bad(format!("fluid[{i}]"), "values must be finite".into()));
            }
            if (0..3).any(|a| b.max[a] - b.min[a] < 2.0 * s.particle_radius) {
                return Err(bad(
                    format!("fluid[{i}].max"),
                    format!(
                        "the block {:?}–{:?} is thinner than one particle (2 r_p = {}) on some axis",
                        b.min,
                        b.max,
                        2.0 * s.particle_radius
                    ),
                ));
            }
        }
        // Particle identifiers are 32-bit; a larger request is refused here rather than
        // aborting on an allocation of its size.
        let count = self.particle_count();
        if count > f64::from(MAX_PARTICLES) {
            return Err(bad(
                "fluid".into(),
                format!(
                    "the blocks hold {count:.3e} particles of radius {}; at most {MAX_PARTICLES} \
(particle identifiers are 32-bit)",
                    s.particle_radius
                ),
            ));
        }
        if self.boundaries.is_empty() {
            return Err(bad(
                "boundaries".into(),
                "the scene has no boundary: the fluid would fall forever".into(),
            ));
        }
        for (i, b) in self.boundaries.iter().enumerate() {
            let key = |k: &str| format!("boundaries[{i}].{k}");
            if let Some(shape) = b.geometry.shape() {
                let ok = match shape {
                    Shape::Box { half } => half.iter().all(|&h| h.is_finite() && h > 0.0),
                    Shape::Sphere { radius } => radius.is_finite() && radius > 0.0,
                    Shape::Torus { major, minor } => {
                        minor.is_finite() && minor > 0.0 && major.is_finite() && major > minor
                    }
                    Shape::Capsule {
                        half_length,
                        radius,
                    } => {
                        half_length.is_finite()
                            && half_length >= 0.0
                            && radius.is_finite()
                            && radius > 0.0
                    }
                };
                if !ok {
                    return Err(bad(
                        key("geometry"),
                        format!("the {} has non-positive or non-finite sizes", shape.name()),
                    ));
                }
            }
            if let Geometry::PaddleWheel {
                hub,
                radius,
                paddles,
                thickness,
                width,
            } = b.geometry
                && !(hub > 0.0
                    && radius > hub
                    && radius.is_finite()
                    && paddles >= 3
                    && thickness > 0.0
                    && thickness < 2.0 * hub
                    && width > 0.0
                    && width.is_finite())
            {
                return Err(bad(
                    key("geometry.paddle_wheel"),
                    "needs 0 < hub < radius, paddles ≥ 3, 0 < thickness < 2 hub, width > 0".into(),
                ));
            }
            if let Geometry::Mesh { weld: Some(w), .. } = b.geometry
                && !(w.is_finite() && w >= 0.0)
            {
                return Err(bad(key("geometry.mesh.weld"), format!("{w} is negative")));
            }
            if let Geometry::Mesh { scale: Some(v), .. } = b.geometry
                && !(v.is_finite() && v > 0.0)
            {
                return Err(bad(
                    key("geometry.mesh.scale"),
                    format!("must be a positive number, is {v}"),
                ));
            }
            if !finite3(&b.translation) || !b.thickness.is_finite() {
                return Err(bad(
                    key("translation"),
                    "translation and thickness must be finite".into(),
                ));
            }
            if let Some(r) = b.rotation
                && !r.is_valid()
            {
                return Err(bad(
                    key("rotation"),
                    "the axis must be finite and non-zero, the angle finite".into(),
                ));
            }
            match &b.motion {
                Motion::Static => {}
                Motion::Animated {
                    linear_velocity,
                    angular_velocity,
                } => {
                    if !finite3(linear_velocity) || !finite3(angular_velocity) {
                        return Err(bad(key("motion"), "velocities must be finite".into()));
                    }
                }
                Motion::Keyframed { keyframes, .. } => {
                    if b.translation != [0.0; 3] || b.rotation.is_some() {
                        return Err(bad(
                            key("translation"),
                            "a keyframed boundary takes its pose from its keyframes: give \
                             translation and rotation there"
                                .into(),
                        ));
                    }
                    for (k, f) in keyframes.iter().enumerate() {
                        if let Some(r) = f.rotation
                            && !r.is_valid()
                        {
                            return Err(bad(
                                key(&format!("motion.keyframed.keyframes[{k}].rotation")),
                                "the axis must be finite and non-zero, the angle finite".into(),
                            ));
                        }
                    }
                    if let Some(Err(e)) = b.motion.track() {
                        let at = match e {
                            seam_runtime::keyframes::KeyframeError::Invalid { index, .. } => {
                                format!("motion.keyframed.keyframes[{index}]")
                            }
                            _ => "motion.keyframed".into(),
                        };
                        return Err(bad(key(&at), e.to_string()));
                    }
                }
                Motion::Dynamic {
                    density,
                    wall,
                    linear_velocity,
                    angular_velocity,
                    joint,
                    density_schedule,
                } => {
                    let key = |k: &str| format!("boundaries[{i}].motion.dynamic.{k}");
                    if !(density.is_finite() && *density > 0.0) {
                        return Err(bad(
                            key("density"),
                            format!("must be positive, is {density}"),
                        ));
                    }
                    if let Some(w) = wall
                        && !(w.is_finite() && *w > 0.0)
                    {
                        return Err(bad(key("wall"), format!("must be positive, is {w}")));
                    }
                    if !finite3(linear_velocity) || !finite3(angular_velocity) {
                        return Err(bad(
                            key("linear_velocity"),
                            "velocities must be finite".into(),
                        ));
                    }
                    if let JointSpec::Hinge { anchor, axis } = joint
                        && (!finite3(anchor) || !usable_axis(axis))
                    {
                        return Err(bad(
                            key("joint.hinge"),
                            "the anchor must be finite, the axis finite and non-zero".into(),
                        ));
                    }
                    let mut last = f64::NEG_INFINITY;
                    for (k, [t, d]) in density_schedule.iter().enumerate() {
                        if !(t.is_finite() && *t > last && d.is_finite() && *d > 0.0) {
                            return Err(bad(
                                key(&format!("density_schedule[{k}]")),
                                "needs [time, density] with increasing times and positive \
                                 densities"
                                    .into(),
                            ));
                        }
                        last = *t;
                    }
                }
            }
            if !(b.friction.is_finite() && b.friction >= 0.0) {
                return Err(bad(
                    key("friction"),
                    format!("must be ≥ 0, is {}", b.friction),
                ));
            }
            for (k, v) in [("cell_size", b.cell_size), ("tolerance", b.tolerance)] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0)
                {
                    return Err(bad(key(k), format!("must be a positive number, is {v}")));
                }
            }
        }
        let o = &self.output;
        if !(o.fps.is_finite() && o.fps >= 0.0) {
            return Err(bad(
                "output.fps".into(),
                format!("must be ≥ 0, is {}", o.fps),
            ));
        }
        if !(o.until.is_finite() && o.until > 0.0) {
            return Err(bad(
                "output.until".into(),
                format!("must be positive, is {}", o.until),
            ));
        }
        Ok(())
    }

    /// The solver parameters.
    pub fn params(&self) -> DfsphParams {
        let s = &self.solver;
        DfsphParams {
            particle_radius: s.particle_radius,
            rest_density: s.rest_density,
            gravity: s.gravity,
            density_tolerance: s.density_tolerance,
            divergence_tolerance: s.divergence_tolerance,
            max_iterations: s.max_iterations,
            cfl_factor: s.cfl_factor,
            dt_range: [s.dt_min, s.dt_max],
            viscosity: s.viscosity,
            divergence: s.divergence_solver,
            warm_start: s.warm_start,
            warm_start_scheme: match s.warm_start_scheme {
                WarmStartSchemeSpec::HalfTotal => WarmStartScheme::HalfTotal,
                WarmStartSchemeSpec::ThesisGated => WarmStartScheme::ThesisGated,
            },
            resort_interval: s.resort_interval,
            surface_tension: s.surface_tension,
            contact_friction: s.contact_friction,
            kernel_tables: s.kernel_tables,
            boundary_prediction: match s.boundary_prediction {
                BoundaryPredictionSpec::Advected => BoundaryPrediction::Advected,
                BoundaryPredictionSpec::Linear => BoundaryPrediction::Linear,
            },
            // Boundary particles do not give Φ: measure it on the maps for the statistics.
            sampled_distance: s.boundary_model == BoundaryModel::Particles,
        }
    }

    /// The support radius r = 4 r_p.
    pub fn support_radius(&self) -> f64 {
        4.0 * self.solver.particle_radius
    }

    /// How many particles [`Scene::particles`] makes, computed without making them (a float:
    /// an unvalidated scene may ask for more than 64 bits count).
    pub fn particle_count(&self) -> f64 {
        self.fluid
            .iter()
            .map(|b| Particles::lattice_len(b.min, b.max, self.solver.particle_radius))
            .sum()
    }

    /// The fluid particles of every block, in block order.
    pub fn particles(&self) -> Particles {
        let mut all = Particles::default();
        for b in &self.fluid {
            all.append(b.particles(self.solver.particle_radius));
        }
        all
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"{
        "solver": { "particle_radius": 0.025 },
        "fluid": [ { "min": [0, 0, 0], "max": [0.5, 0.5, 0.5] } ],
        "boundaries": [ { "geometry": { "box": { "half": [1, 1, 1] } }, "invert": true } ]
    }"#;

    #[test]
    fn a_minimal_scene_gets_the_documented_defaults() {
        let s = Scene::from_json(MINIMAL).unwrap();
        let p = s.params();
        assert_eq!(p.rest_density, 1000.0);
        assert_eq!(p.dt_range, [1e-5, 5e-3]);
        assert_eq!(s.output.fps, 25.0);
        assert_eq!(s.particles().len(), 9 * 9 * 9);
        assert_eq!(s.particle_count(), 729.0);
        assert_eq!(s.fluid[0].inside, StartInside::PushOut);
        assert_eq!(p.warm_start_scheme, WarmStartScheme::HalfTotal);
    }

    #[test]
    fn the_warm_start_scheme_is_read_and_a_wrong_one_named() {
        let with = |v: &str| {
            MINIMAL.replace(
                "\"particle_radius\": 0.025 }",
                &format!("\"particle_radius\": 0.025, \"warm_start_scheme\": {v} }}"),
            )
        };
        let s = Scene::from_json(&with("\"thesis_gated\"")).unwrap();
        assert_eq!(s.params().warm_start_scheme, WarmStartScheme::ThesisGated);
        let s = Scene::from_json(&with("\"half_total\"")).unwrap();
        assert_eq!(s.params().warm_start_scheme, WarmStartScheme::HalfTotal);
        let e = Scene::from_json(&with("\"full\"")).unwrap_err().to_string();
        assert!(
            e.contains("unknown variant `full`") && e.contains("thesis_gated"),
            "{e}"
        );
    }

    #[test]
    fn a_block_says_what_happens_to_particles_inside_a_solid() {
        let with = |v: &str| {
            MINIMAL.replace(
                "[0.5, 0.5, 0.5] }",
                &format!("[0.5, 0.5, 0.5], \"inside\": {v} }}"),
            )
        };
        let s = Scene::from_json(&with("\"remove\"")).unwrap();
        assert_eq!(s.fluid[0].inside, StartInside::Remove);
        let s = Scene::from_json(&with("\"push_out\"")).unwrap();
        assert_eq!(s.fluid[0].inside, StartInside::PushOut);
        let e = Scene::from_json(&with("\"keep\"")).unwrap_err().to_string();
        assert!(
            e.contains("unknown variant `keep`") && e.contains("push_out"),
            "{e}"
        );
    }

    #[test]
    fn absurd_particle_counts_are_refused_before_anything_is_allocated() {
        // A 40 km cube at r = 0.025: 5.1e17 particles (an allocation of this size aborted).
        let huge = MINIMAL.replace("[0.5, 0.5, 0.5] }", "[40000, 40000, 40000] }");
        let e = Scene::from_json(&huge).unwrap_err().to_string();
        assert!(
            e.contains("`fluid`") && e.contains("5.120e17 particles") && e.contains("32-bit"),
            "{e}"
        );
        // The count is the lattice's: just under the cap passes validation, just over fails.
        let edge = |n: u64| {
            let side = 0.05 * (n + 1) as f64;
            MINIMAL.replace("[0.5, 0.5, 0.5] }", &format!("[{side}, {side}, 0.1] }}"))
        };
        assert!(Scene::from_json(&edge(65_535)).is_ok());
        assert!(Scene::from_json(&edge(65_536)).is_err());
    }

    #[test]
    fn errors_name_the_key_and_the_place() {
        let e = Scene::from_json(&MINIMAL.replace("\"invert\"", "\"inverted\"")).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("unknown field `inverted`") && m.contains("<string>:4:"),
            "{m}"
        );
        let e = Scene::from_json(&MINIMAL.replace("0.025", "\"small\"")).unwrap_err();
        assert!(e.to_string().contains("invalid type"), "{e}");
        let e = Scene::from_json(&MINIMAL.replace("0.025", "-1")).unwrap_err();
        assert!(e.to_string().contains("`solver.particle_radius`"), "{e}");
        let e =
            Scene::from_json(&MINIMAL.replace("[0.5, 0.5, 0.5]", "[0.01, 0.5, 0.5]")).unwrap_err();
        assert!(e.to_string().contains("`fluid[0].max`"), "{e}");
        let e = Scene::from_json(&MINIMAL.replace(
            "\"box\": { \"half\": [1, 1, 1] }",
            "\"box\": { \"half\": [1, 0, 1] }",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("`boundaries[0].geometry`"), "{e}");
        let e = Scene::from_json(&MINIMAL.replace("\"invert\": true", "\"motion\": \"flying\""))
            .unwrap_err();
        assert!(e.to_string().contains("unknown variant `flying`"), "{e}");
        let dynamic = r#""motion": { "dynamic": { "density": -5 } }"#;
        let e = Scene::from_json(&MINIMAL.replace("\"invert\": true", dynamic)).unwrap_err();
        assert!(
            e.to_string()
                .contains("`boundaries[0].motion.dynamic.density`"),
            "{e}"
        );
        let keyframed = |keys: &str, repeat: bool| {
            MINIMAL.replace(
                "\"invert\": true",
                &format!(r#""motion": {{ "keyframed": {{ "keyframes": [{keys}], "repeat": {repeat} }} }}"#),
            )
        };
        let good = r#"{ "time": 0 }, { "time": 1, "translation": [0.1, 0, 0],
            "rotation": { "axis": [0, 1, 0], "angle": 30 } }"#;
        let scene = Scene::from_json(&keyframed(good, false)).unwrap();
        let track = scene.boundaries[0].motion.track().unwrap().unwrap();
        assert!((track.pose(0.5).1.x - 0.05).abs() < 1e-12);
        // A loop must close.
        let e = Scene::from_json(&keyframed(good, true)).unwrap_err();
        assert!(e.to_string().contains("closed loop"), "{e}");
        let looped = r#"{ "time": 0 }, { "time": 1, "translation": [0.1, 0, 0] }, { "time": 2 }"#;
        assert!(Scene::from_json(&keyframed(looped, true)).is_ok());
        let huge = r#"{ "time": 0, "rotation": { "axis": [1e200, 1e200, 0], "angle": 3 } }"#;
        let e = Scene::from_json(&keyframed(huge, false)).unwrap_err();
        assert!(e.to_string().contains("keyframes[0].rotation"), "{e}");
        let e = Scene::from_json(&keyframed(r#"{ "time": 0 }, { "time": 0 }"#, false)).unwrap_err();
        assert!(
            e.to_string()
                .contains("`boundaries[0].motion.keyframed.keyframes[1]`")
                && e.to_string().contains("do not increase"),
            "{e}"
        );
        let e =
            Scene::from_json(&keyframed(r#"{ "time": 0.5 }, { "time": 1 }"#, true)).unwrap_err();
        assert!(
            e.to_string().contains("`boundaries[0].motion.keyframed`"),
            "{e}"
        );
        let e = Scene::from_json(&keyframed("", false)).unwrap_err();
        assert!(e.to_string().contains("at least one keyframe"), "{e}");
        let spin = r#"{ "time": 0, "rotation": { "axis": [0, 0, 0], "angle": 3 } }"#;
        let e = Scene::from_json(&keyframed(spin, false)).unwrap_err();
        assert!(
            e.to_string()
                .contains("`boundaries[0].motion.keyframed.keyframes[0].rotation`"),
            "{e}"
        );
    }
}
