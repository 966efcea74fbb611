//! Divergence-free SPH (thesis chapter 6, Algorithms 6.1–6.3) with density-map boundaries
//! (chapter 7, Sect. 7.5 "Incorporation into Existing Pressure Solvers").
//!
//! Particles are stored as structure of arrays ([`Particles`]). One [`Dfsph::step`]
//! (Algorithm 6.1, lines 8–23):
//!
//! 1. non-pressure accelerations (gravity, XSPH viscosity) and the CFL time step
//!    `Δt = λ · 0.4 · 2 r_p / ‖v_max‖` within `[Δt_min, Δt_max]` (λ = [`DfsphParams::cfl_factor`]);
//!    predicted velocities `v*`;
//! 2. the constant-density solver (Algorithm 6.3): at least 2 Jacobi iterations, until the
//!    average of the clamped predicted density errors `max(ρ* − ρ0, 0)/ρ0` is below `η_ρ`
//!    (the thesis averages `ρ* − ρ0` unclamped; clamped, under-dense free-surface particles
//!    cannot hide compression elsewhere); the prediction splits
//!    fluid and boundary (Sect. 7.5): `ρ* = ρ_F + Δt Dρ_F/Dt + ρ_B*`, with `ρ_B*` the first-order
//!    `ρ_B + Δt (v*·∇ρ_B − ∇ρ_B·v_B)` by default, or the thesis' `ρ_B(x + Δt (v* − v_B))` with
//!    each boundary advanced to `t + Δt` ([`BoundaryPrediction`]); negative pressures are clamped (`ρ* ≥ ρ0`) for free
//!    surfaces; warm started from half the last step's total stiffness (the thesis reuses the
//!    last solve's own sum in full), not rescaled when the step changes (see
//!    [Warm starts](#warm-starts));
//! 3. positions `x += Δt v*`; a particle that crossed a boundary surface (Φ < 0) is projected
//!    back along ∇Φ (see [Penetration](#penetration)); every [`DfsphParams::resort_interval`]
//!    steps the particle arrays are re-sorted along the z-order curve; neighbourhoods, densities
//!    `ρ = Σ m_j W_ij + ρ_B` and factors `α_i = ρ_i / max(|Σ m_j ∇W_ij + ∇ρ_B|² + Σ |m_j ∇W_ij|², 10⁻⁶)`
//!    (Eq. 6.10 with `f_{j←i} = 0` for the boundary);
//! 4. the divergence-free solver (Algorithm 6.2): at least 1 iteration, until the average of
//!    `max(Dρ/Dt, 0) · Δt / ρ0` is below `η_div`; a particle with fewer than 20 fluid
//!    neighbours counts as 0 and is not corrected (SPlisHSPlasH's rule for sparse free
//!    surfaces, not in the thesis; density-map boundaries add no neighbours, so it also
//!    leaves out wall particles with fewer than 20 fluid neighbours; counting the boundary as
//!    neighbours was measured and not adopted: docs/results/sph.md); warm started from half
//!    the last step's stiffness, likewise not rescaled; optional ([`DfsphParams::divergence`]).
//!
//! A density-map boundary acts on the fluid through `ρ_B` and `∇ρ_B` only, like a neighbour
//! that receives no force: its pressure acceleration is `−(κ_i/ρ_i) ∇ρ_B`, and the force the
//! particle exerts on it is `m_i (p_i/ρ_i²) ∇ρ_B` with `p_i = κ_i ρ_i` (Sect. 7.5).
//! Boundaries are `(shared map, rigid transform, velocity)` ([`Boundary`]), so many instances
//! of one map cost one map, and moving bodies use the same interface.
//!
//! # Warm starts
//!
//! Both stiffness values are pressures: `p_i = (κ_i + κ^v_i) ρ_i` (below), the hydrostatic
//! pressure of a resting column whatever the step size, since a step's density error grows
//! with `Δt²` (`Δt` for the divergence error) while the stiffness divides it by `Δt²` (`Δt`).
//! So the warm start reuses them as they are when the step changes (the thesis' "line 7 is
//! evaluated once ... using the resulting values"). SPlisHSPlasH rescales them by
//! `(Δt_old/Δt)²` and `Δt_old/Δt`, which treats them as impulses: when the CFL step shrinks
//! because a particle sped up, that scaling multiplies the warm start's velocity change by
//! `Δt_old²/Δt²`, so the particle speeds up further and the step shrinks again. With a
//! variant of the neighbour rule below it blew up a scene with thin paddles, where a lone
//! particle pressed against a paddle had its stiffness grow by exactly that factor, tenfold in
//! four steps (with the rule as it is the same happened, milder), and it makes a settled column
//! jump when the step drops from 5 to 1 ms (tested); see docs/results/sph.md.
//!
//! What is reused is half the last step's total stiffness, its own warm start included
//! (`κ_n = ½ κ_{n−1} + C_n`, `C_n` the stiffness the iterations add), so a pressure no longer
//! needed decays geometrically. The thesis reuses the last solve's own sum in full
//! (`κ_n = C_{n−1} + C_n`); SPlisHSPlasH does too but applies it only to particles predicted
//! to compress. Measured (docs/results/sph.md, "Warm-start schemes"): the full total ratchets
//! up, since both solvers correct compression only (`k_i ≥ 0`), and is unstable; the thesis'
//! scheme needs 2.00 instead of 3.11 density iterations on the dam break at 4 ms, but a resting
//! column keeps oscillating (`C_n` and `C_{n−1}` alternate); with SPlisHSPlasH's gate it
//! settles and cuts the fast spray, but the yes/no gate amplifies small perturbations
//! tenfold (a gate on Seam's total also weakens friction, which follows the last step's
//! pressure). None was better on every count, so ½ of the total stays the default; the
//! thesis' scheme with the gate is [`WarmStartScheme::ThesisGated`].
//!
//! # Pressure
//!
//! [`Dfsph::pressures`] is `p_i = (κ_i + κ^v_i) ρ_i`, the stiffness of both solvers in the last
//! step. In the interior of a resting column it is hydrostatic, `ρ0 g depth` within a few
//! percent (tested). The layer of particles near a boundary (`ρ_B > 0` up to `Φ < 2r`: γ of
//! Eq. 7.6 reaches `r` beyond the surface and the kernel another `r`; its bulk lies within
//! `Φ < r`) carries the column's weight through the one-sided boundary force
//! `(κ_i/ρ_i) ∇ρ_B`, whose integral over the layer is only the part of `ρ_B` the particles
//! see, so its pressure is larger (about 3× for `r = 4 r_p`); it is a property of the boundary
//! model, not of the fluid.
//!
//! # Penetration
//!
//! No particle may end up inside a boundary. After advection every particle with `Φ < 0`
//! (inside a boundary, within the map's band) is moved along `∇Φ` to `Φ = r_p / 2` and loses the
//! velocity component into the boundary. The CFL step bounds a step's displacement by
//! `0.8 λ r_p`, less than the band's depth `r = 4 r_p` for `λ ≤ 1`, so a moving particle cannot
//! jump over the band; should a pressure solve produce speeds far beyond the CFL estimate, the
//! advection moves no particle farther than `0.9 r` in one step (which only acts when the CFL
//! condition is violated 4.5-fold; it never does in the shipped scenes). A particle *placed* deeper than `r` inside a boundary lies in a culled
//! cell, where the map reports nothing: scene loading (`seam_bake::fluid_placement`) pushes
//! particles that start inside a solid out by the exact distance, and [`Dfsph::relax`] spreads
//! the compressed fluid before time starts. Particles are never NaN: positions stay finite
//! because every division is guarded.
//!
//! # Determinism
//!
//! Every per-particle loop runs in parallel with rayon and writes only its own particle; sums
//! over neighbours run in neighbour-list order (fixed by the search) and reductions over all
//! particles run sequentially. The result therefore does not depend on the thread count at
//! all: runs are bit-identical for 1 or N threads.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::boundary::DensityMap;
use crate::kernel::{CubicSpline, Kernel, KernelTable};
use crate::keyframes::KeyframeTrack;
use crate::neighborhood::NeighborSearch;
use crate::particle_boundary::ParticleBoundary;
use crate::rigid_body::{BodyId, RigidBody};

/// The share of the last step's total stiffness a solver starts from when warm starts are on,
/// reused as it is whatever the step (module docs, "Warm starts"; ¼, ¾, 1 and the thesis'
/// scheme measured in docs/results/sph.md, "Warm-start schemes").
const WARM_START_FRACTION: f64 = 0.5;

/// Fluid particles, structure of arrays.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Positions.
    pub x: Vec<Vector3<f64>>,
    /// Velocities.
    pub v: Vec<Vector3<f64>>,
    /// Densities (after the last step).
    pub density: Vec<f64>,
    /// DFSPH factors α.
    pub alpha: Vec<f64>,
    /// Accumulated stiffness of the constant-density solver (warm start; `p = κ ρ`).
    pub kappa: Vec<f64>,
    /// Accumulated stiffness of the divergence-free solver (warm start).
    pub kappa_v: Vec<f64>,
    /// A stable identifier per particle, kept through re-sorting (the index at creation).
    pub id: Vec<u32>,
}

impl Particles {
    /// Bytes of one particle's state in the arrays of [`Particles`] (the solver's own
    /// per-particle arrays and neighbour lists come on top).
    pub const BYTES_PER_PARTICLE: usize = 2 * std::mem::size_of::<Vector3<f64>>()
        + 4 * std::mem::size_of::<f64>()
        + std::mem::size_of::<u32>();

    /// A block of particles on a cubic lattice of spacing `2 · radius`, filling the box
    /// `min..max` (at least one particle per axis).
    ///
    /// ```
    /// use seam_runtime::dfsph::Particles;
    /// let p = Particles::block([0.0; 3], [1.0; 3], 0.05);
    /// assert_eq!(p.len(), 10 * 10 * 10);
    /// ```
    pub fn block(min: [f64; 3], max: [f64; 3], radius: f64) -> Particles {
        let d = 2.0 * radius;
        let n = [0, 1, 2].map(|a| (((max[a] - min[a]) / d + 1e-9).floor() as usize).max(1));
        Particles::grid(min, n, d, 0.5)
    }

    /// `n[0] × n[1] × n[2]` particles at rest at `min + (i + offset) · d`, x fastest.
    fn grid(min: [f64; 3], n: [usize; 3], d: f64, offset: f64) -> Particles {
        let mut x = Vec::with_capacity(n[0] * n[1] * n[2]);
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    let at = |a: usize, c: usize| min[a] + (c as f64 + offset) * d;
                    x.push(Vector3::new(at(0, i), at(1, j), at(2, k)));
                }
            }
        }
        Particles::at(x)
    }

    /// A block as SPlisHSPlasH fills one (its regular mode): `round(extent / 2r) − 1` particles
    /// per axis (at least one) at `min + (i + 1) · 2r`, so the block keeps a gap of one particle
    /// diameter to its faces. A 1 m cube at r = 0.025 gets 19³ = 6,859 particles.
    ///
    /// ```
    /// use seam_runtime::dfsph::Particles;
    /// assert_eq!(Particles::lattice([0.0; 3], [1.0; 3], 0.025).len(), 6859);
    /// assert_eq!(Particles::lattice([0.0; 3], [1.0; 3], 0.0125).len(), 59319);
    /// ```
    pub fn lattice(min: [f64; 3], max: [f64; 3], radius: f64) -> Particles {
        let n = Particles::lattice_shape(min, max, radius).map(|c| c as usize);
        Particles::grid(min, n, 2.0 * radius, 1.0)
    }

    /// How many particles [`Particles::lattice`] puts in the block, as a float so that a
    /// block of any size can be checked before it is filled (the count of an absurd block does
    /// not fit in memory, nor in 64 bits).
    ///
    /// ```
    /// use seam_runtime::dfsph::Particles;
    /// assert_eq!(Particles::lattice_len([0.0; 3], [1.0; 3], 0.025), 6859.0);
    /// assert!(Particles::lattice_len([0.0; 3], [1e9; 3], 0.025) > 1e30);
    /// ```
    pub fn lattice_len(min: [f64; 3], max: [f64; 3], radius: f64) -> f64 {
        Particles::lattice_shape(min, max, radius).iter().product()
    }

    /// Particles per axis of [`Particles::lattice`]: `round(extent / 2r) − 1`, at least one.
    fn lattice_shape(min: [f64; 3], max: [f64; 3], radius: f64) -> [f64; 3] {
        [0, 1, 2].map(|a| (((max[a] - min[a]) / (2.0 * radius)).round() - 1.0).max(1.0))
    }

    /// Particles at rest at `x`.
    pub fn at(x: Vec<Vector3<f64>>) -> Particles {
        let n = x.len();
        Particles {
            x,
            v: vec![Vector3::zeros(); n],
            density: vec![0.0; n],
            alpha: vec![0.0; n],
            kappa: vec![0.0; n],
            kappa_v: vec![0.0; n],
            id: (0..n as u32).collect(),
        }
    }

    /// Appends `other`, giving its particles identifiers after the existing ones.
    pub fn append(&mut self, mut other: Particles) {
        let base = self.id.iter().copied().max().map_or(0, |m| m + 1);
        for id in &mut other.id {
            *id += base;
        }
        self.x.append(&mut other.x);
        self.v.append(&mut other.v);
        self.density.append(&mut other.density);
        self.alpha.append(&mut other.alpha);
        self.kappa.append(&mut other.kappa);
        self.kappa_v.append(&mut other.kappa_v);
        self.id.append(&mut other.id);
    }

    /// Keeps the particles for which `keep` is true.
    pub fn retain(&mut self, mut keep: impl FnMut(&Vector3<f64>) -> bool) {
        let mask: Vec<bool> = self.x.iter().map(&mut keep).collect();
        fn filter<T: Copy>(v: &mut Vec<T>, mask: &[bool]) {
            let mut it = mask.iter();
            v.retain(|_| *it.next().unwrap_or(&false));
        }
        filter(&mut self.x, &mask);
        filter(&mut self.v, &mask);
        filter(&mut self.density, &mask);
        filter(&mut self.alpha, &mask);
        filter(&mut self.kappa, &mask);
        filter(&mut self.kappa_v, &mask);
        filter(&mut self.id, &mask);
    }

    /// Reorders every array so that new particle `i` is old particle `order[i]` (`order` a
    /// permutation of `0..len`).
    fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy + Send + Sync>(v: &mut Vec<T>, order: &[u32]) {
            *v = order.par_iter().map(|&i| v[i as usize]).collect();
        }
        apply(&mut self.x, order);
        apply(&mut self.v, order);
        apply(&mut self.density, order);
        apply(&mut self.alpha, order);
        apply(&mut self.kappa, order);
        apply(&mut self.kappa_v, order);
        apply(&mut self.id, order);
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// `true` without particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// A boundary object: a shared density map placed by a rigid transform and moving with a
/// rigid velocity (zero for static boundaries), optionally sampled by particles (Akinci et al.
/// 2012) and optionally driven by a rigid body.
#[derive(Clone)]
pub struct Boundary {
    /// The map (shared between instances). With [`Boundary::sampled`] unset, the fluid sees
    /// its ρ_B and ∇ρ_B; it always provides Φ for contacts between bodies.
    pub map: Arc<DensityMap>,
    /// Boundary particles (Akinci et al. 2012): when set, the fluid sees these instead of the
    /// map's ρ_B (the baseline of chapter 7); nothing then pushes a particle that crossed the
    /// surface back out (Φ is evaluated for the statistics only, with
    /// [`DfsphParams::sampled_distance`]).
    pub sampled: Option<Arc<ParticleBoundary>>,
    /// Orientation of the map's frame in the world.
    pub rotation: UnitQuaternion<f64>,
    /// Position of the map's origin in the world.
    pub translation: Vector3<f64>,
    /// Linear velocity of the map's origin.
    pub linear_velocity: Vector3<f64>,
    /// Angular velocity (world frame).
    pub angular_velocity: Vector3<f64>,
    /// Friction coefficient µ of Sect. 7.5 (0: frictionless).
    pub friction: f64,
    /// The rigid body that moves this boundary ([`Dfsph::attach_body`]), if any.
    pub body: Option<BodyId>,
    /// For a hollow body (an inverted map, fluid inside): the thickness `w` of its wall. Its
    /// solid is then only `−w < Φ < 0`; beyond the wall (`Φ ≤ −w`) lies the outside, which
    /// contacts with other bodies must not take for a deep penetration. `None`: the solid is
    /// all of `Φ < 0`.
    pub wall: Option<f64>,
    /// A prescribed keyframed motion ([`Boundary::with_track`]): [`Dfsph::new`] puts the
    /// boundary on the track at time 0, and every step ends on the track's pose and
    /// velocities at its end time (no drift). [`Dfsph::attach_body`] clears it: a body moves
    /// its boundary itself.
    pub track: Option<Arc<KeyframeTrack>>,
}

impl Boundary {
    /// A static boundary in the map's own frame.
    pub fn fixed(map: Arc<DensityMap>) -> Boundary {
        Boundary::placed(map, UnitQuaternion::identity(), Vector3::zeros())
    }

    /// A static boundary placed by a rigid transform.
    pub fn placed(
        map: Arc<DensityMap>,
        rotation: UnitQuaternion<f64>,
        translation: Vector3<f64>,
    ) -> Boundary {
        Boundary {
            map,
            sampled: None,
            rotation,
            translation,
            linear_velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            friction: 0.0,
            body: None,
            wall: None,
            track: None,
        }
    }

    /// The same boundary moved along a keyframe track, starting at its pose and velocities
    /// at time 0.
    ///
    /// ```
    /// use std::sync::Arc;
    /// use nalgebra::{UnitQuaternion, Vector3};
    /// use seam_runtime::boundary::DensityMap;
    /// use seam_runtime::dfsph::Boundary;
    /// use seam_runtime::keyframes::{Keyframe, KeyframeTrack};
    /// # fn demo(map: Arc<DensityMap>) -> Result<(), seam_runtime::keyframes::KeyframeError> {
    /// let at = |time: f64, x: f64| Keyframe {
    ///     time,
    ///     translation: Vector3::new(x, 0.0, 0.0),
    ///     rotation: UnitQuaternion::identity(),
    /// };
    /// let track = KeyframeTrack::new(vec![at(0.0, -0.8), at(0.5, -0.6), at(1.0, -0.8)], true)?;
    /// let paddle = Boundary::fixed(map).with_track(Arc::new(track));
    /// // At time 0 the paddle is at the first keyframe, moving at 0.4 m/s along x.
    /// assert!((paddle.translation.x + 0.8).abs() < 1e-12);
    /// assert!((paddle.linear_velocity.x - 0.4).abs() < 1e-12);
    /// # Ok(()) }
    /// ```
    pub fn with_track(mut self, track: Arc<KeyframeTrack>) -> Boundary {
        self.track = Some(track);
        self.follow_track(0.0);
        self
    }

    /// Sets the pose and velocities from the track at time `t` (nothing without a track).
    fn follow_track(&mut self, t: f64) {
        if let Some(track) = &self.track {
            (self.rotation, self.translation) = track.pose(t);
            (self.linear_velocity, self.angular_velocity) = track.velocity(t);
        }
    }

    /// The same boundary seen by the fluid through boundary particles (Akinci et al. 2012).
    pub fn with_particles(mut self, particles: Arc<ParticleBoundary>) -> Boundary {
        self.sampled = Some(particles);
        self
    }

    /// `true` when the boundary moves.
    pub fn is_moving(&self) -> bool {
        self.linear_velocity != Vector3::zeros() || self.angular_velocity != Vector3::zeros()
    }

    /// The velocity of the boundary's material at world point `x`: `v + ω × (x − c)`.
    pub fn velocity_at(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.linear_velocity + self.angular_velocity.cross(&(x - self.translation))
    }

    /// The pose after `dt` at the current velocities (explicit, for the density prediction).
    pub fn pose_after(&self, dt: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let rotation = UnitQuaternion::from_scaled_axis(self.angular_velocity * dt) * self.rotation;
        (rotation, self.translation + self.linear_velocity * dt)
    }

    /// The pose at `time + dt` that the advected density prediction uses
    /// ([`BoundaryPrediction::Advected`], thesis Sect. 7.4: the boundary at `t + Δt`): for a
    /// keyframed boundary without a body the track's pose then, which is where
    /// [`Dfsph::step`] puts it even where the track turns within the step; otherwise
    /// [`Boundary::pose_after`] (exact for constant velocities; a body is integrated after
    /// the solve, so this is its prediction).
    pub fn pose_at_step_end(&self, time: f64, dt: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        match &self.track {
            Some(track) if self.body.is_none() => track.pose(time + dt),
            _ => self.pose_after(dt),
        }
    }
}

/// Solver parameters (defaults of the thesis and SPlisHSPlasH).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DfsphParams {
    /// Particle radius r_p; the kernel's support is 4 r_p.
    pub particle_radius: f64,
    /// Rest density ρ0.
    pub rest_density: f64,
    /// Gravity.
    pub gravity: [f64; 3],
    /// Average density error target η_ρ of the constant-density solver, relative to ρ0.
    pub density_tolerance: f64,
    /// Average divergence error target η_div (`Dρ/Dt · Δt / ρ0`).
    pub divergence_tolerance: f64,
    /// Iteration limit of each solver.
    pub max_iterations: usize,
    /// CFL factor λ: `Δt = λ · 0.4 · 2 r_p / ‖v_max‖`.
    pub cfl_factor: f64,
    /// Smallest and largest time step. Equal values give a fixed step.
    pub dt_range: [f64; 2],
    /// XSPH viscosity coefficient.
    pub viscosity: f64,
    /// Run the divergence-free solver (off reproduces the comparison of Fig. 6.4).
    pub divergence: bool,
    /// Warm-start both solvers from half the previous step's total stiffness (the thesis
    /// reuses the last solve's own sum in full), not rescaled with the step (see
    /// [Warm starts](crate::dfsph#warm-starts)).
    pub warm_start: bool,
    /// What a warm start reuses and where: Seam's half of the total (the default) or the
    /// thesis' last solve's sum, gated as in SPlisHSPlasH ([`WarmStartScheme`]).
    pub warm_start_scheme: WarmStartScheme,
    /// Re-sort the particle arrays along the z-order curve every this many steps (0: never).
    pub resort_interval: usize,
    /// Surface tension coefficient γ of Akinci et al. 2013 (cohesion and curvature; 0: off).
    pub surface_tension: f64,
    /// Coulomb friction coefficient of contacts between rigid bodies (and with static
    /// boundaries).
    pub contact_friction: f64,
    /// Evaluate the kernel through the lookup tables of Sect. 6.7 (1000 samples each of W and
    /// g) instead of directly. The solver evaluates the kernel once per pair and step and keeps
    /// the values for every solver iteration, so the choice only changes that one pass.
    pub kernel_tables: bool,
    /// How the constant-density solver predicts the boundary density at `t + Δt`.
    pub boundary_prediction: BoundaryPrediction,
    /// Also evaluate the maps' Φ at every particle for particle-sampled boundaries, for
    /// [`StepStats::min_boundary_distance`] only (nothing is projected: the baseline stays
    /// Akinci et al.'s). Off by default: it costs one map lookup per particle and step, which
    /// a timing of the baseline must not include.
    pub sampled_distance: bool,
}

/// How the constant-density solver predicts a particle's boundary density ρ_B at `t + Δt`
/// (thesis Sect. 7.4, "Density Advection").
///
/// The default is [`BoundaryPrediction::Linear`]: the thesis' advected prediction blew up in
/// two measured configurations (below), the linear one in none.
///
/// ```
/// use seam_runtime::dfsph::{BoundaryPrediction, DfsphParams};
/// assert_eq!(DfsphParams::default().boundary_prediction, BoundaryPrediction::Linear);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundaryPrediction {
    /// The map re-sampled at the advected position, moving boundaries advanced to `t + Δt`:
    /// exact, the thesis' choice. The solver's correction is still linear (∇ρ_B at the
    /// particle), so where ρ_B is far from linear over one step the Jacobi iteration
    /// overshoots and can diverge. Measured: water wheels with 0.03 m paddles at r = 0.08 m
    /// (a particle near a paddle tip shot off at 280 m/s), and a ball of radius 0.3 m and
    /// density 1600 sinking onto the floor (fluid squeezed between two maps: the ball reached
    /// 2.4e6 m/s within one step).
    Advected,
    /// The first-order Taylor prediction `ρ_B + Δt (v_i·∇ρ_B − ∇ρ_B·v_B)` at the particle's
    /// position: consistent with the linear correction, and stable in both cases above.
    /// (Particle-sampled boundaries are always predicted this way, so with boundary
    /// particles the two choices are the same.)
    #[default]
    Linear,
}

/// What the warm start of both solvers reuses ([`DfsphParams::warm_start_scheme`]; module
/// docs, "Warm starts"). `C_n` is the stiffness the iterations of step n's solve add, `κ_n` the
/// total applied in step n; pressures ([`Dfsph::pressures`]), friction and the impulses on
/// bodies use `κ_n` either way. Measured against each other in docs/results/sph.md,
/// "Warm-start schemes".
///
/// ```
/// use seam_runtime::dfsph::{DfsphParams, WarmStartScheme};
/// assert_eq!(DfsphParams::default().warm_start_scheme, WarmStartScheme::HalfTotal);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WarmStartScheme {
    /// Half the last step's total, its own warm start included, at every particle:
    /// `κ_n = ½ κ_{n−1} + C_n`. A pressure no longer needed decays geometrically.
    #[default]
    HalfTotal,
    /// The thesis' scheme (Sect. 6.5: the stiffness "summed up ... during the iterative
    /// process", applied once before the next solve): the last solve's own sum in full,
    /// `κ_n = C_{n−1} + C_n`, but only at particles predicted to compress at the start of the
    /// solve (SPlisHSPlasH's gate; without it a resting column keeps oscillating). Fewer
    /// iterations where the fluid rests and less fast spray; costs one more neighbour pass per
    /// solve and two more numbers per particle, and the yes/no gate makes the flow more
    /// sensitive to small perturbations.
    ThesisGated,
}

impl Default for DfsphParams {
    fn default() -> Self {
        DfsphParams {
            particle_radius: 0.025,
            rest_density: 1000.0,
            gravity: [0.0, -9.81, 0.0],
            density_tolerance: 1e-4,
            divergence_tolerance: 1e-3,
            max_iterations: 100,
            cfl_factor: 1.0,
            dt_range: [1e-5, 5e-3],
            viscosity: 0.01,
            divergence: true,
            warm_start: true,
            warm_start_scheme: WarmStartScheme::HalfTotal,
            resort_interval: 100,
            surface_tension: 0.0,
            contact_friction: 0.3,
            kernel_tables: false,
            boundary_prediction: BoundaryPrediction::Linear,
            sampled_distance: false,
        }
    }
}

/// Wall-clock seconds of the parts of one step (the breakdown of Table 6.3).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTimings {
    /// Neighbourhood search (and the z-order re-sort when it happens).
    pub neighborhood: f64,
    /// Boundary lookups at every particle: density-map samples, or the neighbour search and
    /// sums over boundary particles for sampled boundaries; the projection out of boundaries.
    pub boundary: f64,
    /// Densities and factors α (and the per-pair kernel values the solvers reuse).
    pub factors: f64,
    /// Non-pressure accelerations and the time step.
    pub non_pressure: f64,
    /// The constant-density solver.
    pub density_solver: f64,
    /// The divergence-free solver.
    pub divergence_solver: f64,
    /// Rigid bodies: impulses from the fluid, integration and contacts.
    pub bodies: f64,
}

impl StepTimings {
    /// The parts in declaration order: neighbourhood, boundary, factors, non-pressure,
    /// density solver, divergence solver, bodies (the column order of `stats.csv`).
    ///
    /// ```
    /// use seam_runtime::dfsph::StepTimings;
    /// let t = StepTimings { boundary: 2.0, bodies: 0.5, ..StepTimings::default() };
    /// assert_eq!(t.parts(), [0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.5]);
    /// assert_eq!(t.total(), 2.5);
    /// ```
    pub fn parts(&self) -> [f64; 7] {
        [
            self.neighborhood,
            self.boundary,
            self.factors,
            self.non_pressure,
            self.density_solver,
            self.divergence_solver,
            self.bodies,
        ]
    }

    /// The sum of the parts.
    pub fn total(&self) -> f64 {
        self.parts().iter().sum()
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepStats {
    /// Time step used.
    pub dt: f64,
    /// Iterations of the constant-density solver.
    pub density_iterations: usize,
    /// Iterations of the divergence-free solver.
    pub divergence_iterations: usize,
    /// Average density error (ρ − ρ0)/ρ0 over particles (compression only) after the step.
    pub avg_density_error: f64,
    /// Largest density error after the step.
    pub max_density_error: f64,
    /// Average divergence error at the end of the divergence solver.
    pub avg_divergence_error: f64,
    /// Kinetic energy.
    pub kinetic_energy: f64,
    /// Smallest Φ over particles and boundaries after the step (+∞ far from every boundary).
    /// Particle-sampled boundaries count only with [`DfsphParams::sampled_distance`].
    pub min_boundary_distance: f64,
    /// Particles projected out of a boundary in this step.
    pub projected: usize,
    /// Where the time went.
    pub timings: StepTimings,
}

/// A stored single-precision vector as a double-precision one.
#[inline]
fn widen(g: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(g[0]), f64::from(g[1]), f64::from(g[2]))
}

/// The cohesion spline `C` of Akinci et al. 2013 for support radius `h`.
#[derive(Debug, Clone, Copy)]
struct Cohesion {
    h: f64,
    sigma: f64,
    offset: f64,
}

impl Cohesion {
    fn new(h: f64) -> Cohesion {
        Cohesion {
            h,
            sigma: 32.0 / (std::f64::consts::PI * h.powi(9)),
            offset: h.powi(6) / 64.0,
        }
    }

    /// `C(r)`: attraction in `(h/2, h]`, repulsion near 0.
    fn value(&self, r: f64) -> f64 {
        if r > self.h || r <= 0.0 {
            return 0.0;
        }
        let c = (self.h - r).powi(3) * r.powi(3);
        if 2.0 * r > self.h {
            self.sigma * c
        } else {
            self.sigma * (2.0 * c - self.offset)
        }
    }
}

/// Per-particle boundary lookups, summed over the boundaries.
#[derive(Debug, Clone, Copy)]
struct BoundaryAt {
    rho: f64,
    grad: Vector3<f64>,
    /// Smallest Φ and the ∇Φ of that boundary.
    phi: f64,
    grad_phi: Vector3<f64>,
    /// `∇ρ_B · v_B` summed over the boundaries (0 for static ones).
    rate: f64,
    /// The part of `rho`, `grad` and `rate` from particle-sampled boundaries: the density
    /// prediction extrapolates it to first order instead of re-sampling.
    sampled_rho: f64,
    sampled_grad: Vector3<f64>,
    sampled_rate: f64,
    /// Smallest map Φ of the particle-sampled boundaries (with
    /// [`DfsphParams::sampled_distance`]; +∞ otherwise): statistics only.
    sampled_phi: f64,
}

impl BoundaryAt {
    const NONE: BoundaryAt = BoundaryAt {
        rho: 0.0,
        grad: Vector3::new(0.0, 0.0, 0.0),
        phi: f64::INFINITY,
        grad_phi: Vector3::new(0.0, 0.0, 0.0),
        rate: 0.0,
        sampled_rho: 0.0,
        sampled_grad: Vector3::new(0.0, 0.0, 0.0),
        sampled_rate: 0.0,
        sampled_phi: f64::INFINITY,
    };
}

/// One boundary's contribution at one point.
#[derive(Debug, Clone, Copy)]
struct OneBoundary {
    rho: f64,
    grad: Vector3<f64>,
    rate: f64,
    phi: f64,
    grad_phi: Vector3<f64>,
}

/// The buffers a pressure solve works in (taken from the solver for the solve and put back, so
/// that no solver iteration allocates).
#[derive(Default)]
struct Work {
    /// Velocities being corrected.
    v: Vec<Vector3<f64>>,
    /// Per-particle error (density or divergence).
    rate: Vec<f64>,
    /// Stiffness of the current iteration.
    k: Vec<f64>,
    /// Stiffness summed over the iterations (warm start included).
    k_sum: Vec<f64>,
}

/// The DFSPH solver state.
pub struct Dfsph {
    /// Parameters.
    pub params: DfsphParams,
    /// The fluid.
    pub particles: Particles,
    /// Boundaries.
    pub boundaries: Vec<Boundary>,
    /// Rigid bodies driving boundaries ([`Dfsph::attach_body`]).
    pub bodies: Vec<RigidBody>,
    kernel: CubicSpline,
    /// The kernel's lookup tables (used when `params.kernel_tables`).
    table: KernelTable,
    mass: f64,
    search: NeighborSearch,
    at: Vec<BoundaryAt>,
    /// `m ∇W_ij` for every neighbour pair, aligned with the search's flat lists: computed
    /// once per step with the factors, read by every solver iteration. Stored in single
    /// precision (relative error 6e-8, far below the solver tolerances): the solver passes are
    /// bound by memory bandwidth, and this halves what they stream.
    grad_w: Vec<[f32; 3]>,
    /// `W_ij` for every neighbour pair (for XSPH), single precision.
    w_pair: Vec<f32>,
    /// Predicted velocities (between the solvers) and the solver buffers.
    v: Vec<Vector3<f64>>,
    work: Work,
    /// The last density and divergence solves' own sums `C` for
    /// [`WarmStartScheme::ThesisGated`]; empty otherwise, or when the particles changed.
    density_sums: Vec<f64>,
    divergence_sums: Vec<f64>,
    time: f64,
    steps: usize,
}

impl Dfsph {
    /// A solver for `particles` between `boundaries`. Particle masses are `ρ0 · 0.8 (2 r_p)³`,
    /// as in SPlisHSPlasH (a lattice block then starts at about ρ0).
    ///
    /// ```
    /// use seam_runtime::dfsph::{Dfsph, DfsphParams, Particles};
    /// // A falling block, no boundaries.
    /// let fluid = Particles::block([0.0; 3], [0.2; 3], 0.025);
    /// let mut sim = Dfsph::new(DfsphParams::default(), fluid, vec![]);
    /// let s = sim.step();
    /// assert!(s.dt > 0.0 && sim.particles.v[0].y < 0.0);
    /// ```
    pub fn new(params: DfsphParams, particles: Particles, boundaries: Vec<Boundary>) -> Dfsph {
        let d = 2.0 * params.particle_radius;
        let n = particles.len();
        let mut s = Dfsph {
            kernel: CubicSpline::new(4.0 * params.particle_radius),
            table: KernelTable::new(CubicSpline::new(4.0 * params.particle_radius), 1000),
            mass: params.rest_density * 0.8 * d * d * d,
            search: NeighborSearch::default(),
            at: vec![BoundaryAt::NONE; n],
            grad_w: Vec::new(),
            w_pair: Vec::new(),
            v: vec![Vector3::zeros(); n],
            work: Work {
                v: Vec::new(),
                rate: vec![0.0; n],
                k: vec![0.0; n],
                k_sum: vec![0.0; n],
            },
            density_sums: Vec::new(),
            divergence_sums: Vec::new(),
            params,
            particles,
            boundaries,
            bodies: Vec::new(),
            time: 0.0,
            steps: 0,
        };
        let mut t = StepTimings::default();
        s.v.clone_from(&s.particles.v);
        for b in &mut s.boundaries {
            if b.body.is_none() {
                b.follow_track(0.0);
            }
        }
        s.update_neighbors_and_factors(&mut t);
        s.particles.v.clone_from(&s.v);
        s
    }

    /// Simulated time.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Particle mass.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// The kernel.
    pub fn kernel(&self) -> &CubicSpline {
        &self.kernel
    }

    /// The neighbour lists of the current positions.
    pub fn neighbors(&self) -> &NeighborSearch {
        &self.search
    }

    /// Pressure of every particle: `p_i = (κ_i + κ^v_i) ρ_i`, the stiffness both solvers
    /// applied in the last step (warm starts included), so that `−Σ m_j (p_i/ρ_i² + p_j/ρ_j²)
    /// ∇W_ij` is the pressure acceleration the step applied.
    pub fn pressures(&self) -> Vec<f64> {
        let p = &self.particles;
        (0..p.len())
            .map(|i| (p.kappa[i] + p.kappa_v[i]) * p.density[i])
            .collect()
    }

    /// The boundary density `ρ_B` at every particle (summed over boundaries).
    pub fn boundary_density(&self) -> impl ExactSizeIterator<Item = f64> + '_ {
        self.at.iter().map(|a| a.rho)
    }

    /// The smallest Φ over the boundaries at every particle (+∞ outside every band).
    pub fn boundary_distance(&self) -> impl ExactSizeIterator<Item = f64> + '_ {
        self.at.iter().map(|a| a.phi)
    }

    /// The hydrostatic free-surface height of the particles that `keep` selects: the
    /// coordinate along −g (for gravity along −y, the y coordinate) where a least-squares line
    /// through their pressures ([`Dfsph::pressures`]) against height reaches zero.
    ///
    /// Only the fluid's interior enters the fit: particles farther than the kernel support `r`
    /// from every boundary (the layer within `r` of a wall carries most of the boundary force
    /// and a larger pressure, see [Pressure](#pressure); `ρ_B` reaches on to `2r`, where it is
    /// small, and those particles stay in the fit), and more than `4 r_p` below the highest of
    /// those, so that the free surface's under-dense layers (whose pressure the solvers clamp
    /// at zero) do not bend the line. The highest is taken after dropping the top 0.5 %, so a
    /// few splashes do not move it.
    ///
    /// This is the level Archimedes' principle measures depth from: the pressure a body feels
    /// at depth `d` below it is `ρ0 |g| d` up to the discretization. The top layer of particle
    /// centres plus `r_p` lies lower (measured `r_p/2` to `r_p`: SPH's free surface is
    /// under-dense).
    /// `None` with fewer than 8 particles in the fit, without gravity, or where pressure does
    /// not fall with height.
    ///
    /// ```
    /// use seam_runtime::dfsph::{Dfsph, DfsphParams, Particles};
    /// let fluid = Particles::block([0.0; 3], [0.4; 3], 0.02);
    /// // Gravity along −x: "height" is x. Impose the hydrostatic pressure of a surface at
    /// // x = 0.34, zero beyond it as at a free surface: p = ρ0 g max(0.34 − x, 0) = κ ρ.
    /// let params = DfsphParams { gravity: [-9.81, 0.0, 0.0], ..DfsphParams::default() };
    /// let mut sim = Dfsph::new(params, fluid, vec![]);
    /// for i in 0..sim.particles.len() {
    ///     let p = 1000.0 * 9.81 * (0.34 - sim.particles.x[i].x).max(0.0);
    ///     sim.particles.kappa[i] = p / sim.particles.density[i];
    ///     sim.particles.kappa_v[i] = 0.0;
    /// }
    /// let level = sim.hydrostatic_level(|_| true).unwrap();
    /// assert!((level - 0.34).abs() < 1e-9, "{level}");
    /// // Nothing selected, or no gravity: no level.
    /// assert!(sim.hydrostatic_level(|_| false).is_none());
    /// sim.params.gravity = [0.0; 3];
    /// assert!(sim.hydrostatic_level(|_| true).is_none());
    /// ```
    pub fn hydrostatic_level(&self, keep: impl Fn(&Vector3<f64>) -> bool) -> Option<f64> {
        let g = Vector3::from(self.params.gravity);
        let up = -g.try_normalize(0.0)?;
        let pressure = self.pressures();
        let reach = self.kernel.radius();
        let mut selected: Vec<(f64, f64)> = (0..self.particles.len())
            .filter(|&i| self.at[i].phi > reach && keep(&self.particles.x[i]))
            .map(|i| (self.particles.x[i].dot(&up), pressure[i]))
            .filter(|(y, _)| y.is_finite())
            .collect();
        if selected.is_empty() {
            return None;
        }
        selected.sort_by(|a, b| a.0.total_cmp(&b.0));
        let high = selected[selected.len() - 1 - selected.len() / 200].0;
        let margin = 4.0 * self.params.particle_radius;
        let fit: Vec<(f64, f64)> = selected
            .into_iter()
            .filter(|&(y, _)| y < high - margin)
            .collect();
        if fit.len() < 8 {
            return None;
        }
        let n = fit.len() as f64;
        let (my, mp) = fit
            .iter()
            .fold((0.0, 0.0), |(a, b), &(y, p)| (a + y / n, b + p / n));
        let (sxy, sxx) = fit.iter().fold((0.0, 0.0), |(a, b), &(y, p)| {
            (a + (y - my) * (p - mp), b + (y - my) * (y - my))
        });
        let slope = sxy / sxx;
        (slope < 0.0 && slope.is_finite()).then(|| my - mp / slope)
    }

    /// The force every particle exerts on boundary `b`, summed, and its torque about the
    /// boundary's origin: `f_{B←i} = m_i (p_i/ρ_i²) ∇ρ_B` (Sect. 7.5), with the pressures of
    /// [`Dfsph::pressures`]. A body attached with [`Dfsph::attach_body`] receives exactly the
    /// impulses its boundary terms took from the fluid (see [`RigidBody::fluid_impulse`]).
    pub fn boundary_force(&self, b: usize) -> (Vector3<f64>, Vector3<f64>) {
        let Some(bd) = self.boundaries.get(b) else {
            return (Vector3::zeros(), Vector3::zeros());
        };
        let p = &self.particles;
        let mut f = Vector3::zeros();
        let mut torque = Vector3::zeros();
        for i in 0..p.len() {
            if let Some(s) = Dfsph::sample_one(bd, &bd.rotation, &bd.translation, &p.x[i]) {
                let k = p.kappa[i] + p.kappa_v[i];
                let fi = s.grad * (self.mass * k / p.density[i]);
                f += fi;
                torque += (p.x[i] - bd.translation).cross(&fi);
            }
        }
        (f, torque)
    }

    /// Attaches `body` to boundary `b`: from now on the body's pose and velocity move the
    /// boundary, and the fluid's pressure and friction impulses on the boundary move the body
    /// (two-way coupling, Sect. 7.5). Returns the body's id, or `None` for a bad index.
    ///
    /// ```no_run
    /// # use std::sync::Arc;
    /// # use nalgebra::Vector3;
    /// use seam_runtime::boundary::DensityMap;
    /// use seam_runtime::dfsph::{Boundary, Dfsph, DfsphParams, Particles};
    /// use seam_runtime::rigid_body::{MassProperties, RigidBody};
    /// let tank = Arc::new(DensityMap::open("tank.seam")?);
    /// let ball = Arc::new(DensityMap::open("ball.seam")?);
    /// let at = Vector3::new(0.0, 0.6, 0.0);
    /// let fluid = Particles::lattice([-0.5, 0.0, -0.5], [0.5, 0.5, 0.5], 0.02);
    /// let mut sim = Dfsph::new(DfsphParams::default(), fluid,
    ///     vec![Boundary::fixed(tank), Boundary::placed(ball, Default::default(), at)]);
    /// let body = RigidBody::new(MassProperties::sphere(0.1, 500.0), Default::default(), at);
    /// sim.attach_body(1, body);
    /// sim.step();
    /// # Ok::<(), seam_formats::Error>(())
    /// ```
    pub fn attach_body(&mut self, b: usize, body: RigidBody) -> Option<BodyId> {
        if b >= self.boundaries.len() {
            return None;
        }
        let id = BodyId(self.bodies.len() as u32);
        self.bodies.push(body);
        self.boundaries[b].body = Some(id);
        // The body moves the boundary from now on, not a prescribed track.
        self.boundaries[b].track = None;
        self.sync_boundary(b);
        Some(id)
    }

    /// The body attached to boundary `b`.
    pub fn body_of(&self, b: usize) -> Option<&RigidBody> {
        let id = self.boundaries.get(b)?.body?;
        self.bodies.get(id.0 as usize)
    }

    /// Copies the pose and velocity of boundary `b`'s body to the boundary.
    fn sync_boundary(&mut self, b: usize) {
        let Some(id) = self.boundaries[b].body else {
            return;
        };
        let body = &self.bodies[id.0 as usize];
        let (rotation, translation) = body.map_pose();
        let bd = &mut self.boundaries[b];
        bd.rotation = rotation;
        bd.translation = translation;
        bd.linear_velocity = body.velocity_at(&translation);
        bd.angular_velocity = body.angular_velocity;
    }

    /// Boundary `b`'s ρ_B, ∇ρ_B, the boundary part of Dρ/Dt and (maps only) Φ at world point
    /// `x`, with the boundary at pose `(rot, trans)`; `None` beyond its reach.
    #[inline]
    fn sample_one(
        b: &Boundary,
        rot: &UnitQuaternion<f64>,
        trans: &Vector3<f64>,
        x: &Vector3<f64>,
    ) -> Option<OneBoundary> {
        match &b.sampled {
            None => {
                let s = b.map.get().sample_rigid(&Point3::from(*x), rot, trans);
                if !s.in_band {
                    return None;
                }
                let rate = if b.is_moving() {
                    s.grad_rho.dot(&b.velocity_at(x))
                } else {
                    0.0
                };
                Some(OneBoundary {
                    rho: s.rho,
                    grad: s.grad_rho,
                    rate,
                    phi: s.phi,
                    grad_phi: s.grad_phi,
                })
            }
            Some(particles) => {
                let local = rot.inverse_transform_vector(&(x - trans));
                let velocity = b.is_moving().then(|| {
                    (
                        rot.inverse_transform_vector(&b.linear_velocity),
                        rot.inverse_transform_vector(&b.angular_velocity),
                    )
                });
                let s = particles.sample(&local, velocity);
                (s.neighbors > 0).then(|| OneBoundary {
                    rho: s.rho,
                    grad: rot * s.grad_rho,
                    rate: s.rate,
                    phi: f64::INFINITY,
                    grad_phi: Vector3::zeros(),
                })
            }
        }
    }

    /// Boundary lookups at `x` with the boundaries at their current poses; with
    /// `sampled_distance`, also the maps' Φ of particle-sampled boundaries.
    fn lookup(boundaries: &[Boundary], x: &Vector3<f64>, sampled_distance: bool) -> BoundaryAt {
        let mut out = BoundaryAt::NONE;
        for b in boundaries {
            if sampled_distance && b.sampled.is_some() {
                let s = b
                    .map
                    .get()
                    .sample_rigid(&Point3::from(*x), &b.rotation, &b.translation);
                if s.in_band {
                    out.sampled_phi = out.sampled_phi.min(s.phi);
                }
            }
            let Some(s) = Dfsph::sample_one(b, &b.rotation, &b.translation, x) else {
                continue;
            };
            out.rho += s.rho;
            out.grad += s.grad;
            out.rate += s.rate;
            if b.sampled.is_some() {
                out.sampled_rho += s.rho;
                out.sampled_grad += s.grad;
                out.sampled_rate += s.rate;
            }
            if s.phi < out.phi {
                out.phi = s.phi;
                out.grad_phi = s.grad_phi;
            }
        }
        out
    }

    /// Boundary lookups at every particle; a particle with Φ < 0 is moved to Φ = r_p/2 along
    /// ∇Φ and loses its velocity (in `self.v`) into the boundary. Returns how many moved.
    fn lookup_and_project(&mut self) -> usize {
        let gap = 0.5 * self.params.particle_radius;
        let sampled_distance = self.params.sampled_distance;
        let boundaries = &self.boundaries;
        self.particles
            .x
            .par_iter_mut()
            .zip(self.v.par_iter_mut())
            .zip(self.at.par_iter_mut())
            .map(|((x, v), a)| {
                *a = Dfsph::lookup(boundaries, x, sampled_distance);
                let mut moved = false;
                // The linearisation may fall short near corners: a few passes.
                for _ in 0..4 {
                    if a.phi.is_nan() || a.phi >= 0.0 {
                        break;
                    }
                    let norm = a.grad_phi.norm();
                    if !norm.is_finite() || norm <= 1e-12 {
                        break;
                    }
                    let n = a.grad_phi / norm;
                    *x += n * ((gap - a.phi) / norm);
                    let vn = v.dot(&n);
                    if vn < 0.0 {
                        *v -= n * vn;
                    }
                    moved = true;
                    *a = Dfsph::lookup(boundaries, x, sampled_distance);
                }
                usize::from(moved)
            })
            .sum()
    }

    /// Adds, to the body of every body-driven boundary, the impulse its boundary term gave the
    /// fluid in a solve with summed stiffness `k` and step `dt`:
    /// `J = Σ_i m Δt (k_i/ρ_i) ∇ρ_B(x_i)`, and its angular impulse about the centre of mass.
    /// Sums run sequentially in particle order (thread-count independent).
    fn gather_impulses(&mut self, k: &[f64], dt: f64) {
        for b in 0..self.boundaries.len() {
            let Some(id) = self.boundaries[b].body else {
                continue;
            };
            let bd = &self.boundaries[b];
            let c = self.bodies[id.0 as usize].position;
            let (x, rho, at) = (&self.particles.x, &self.particles.density, &self.at);
            let m = self.mass;
            let parts: Vec<(Vector3<f64>, Vector3<f64>)> = (0..x.len())
                .into_par_iter()
                .with_min_len(512)
                .map(|i| {
                    if at[i].rho <= 0.0 || k[i] == 0.0 {
                        return (Vector3::zeros(), Vector3::zeros());
                    }
                    match Dfsph::sample_one(bd, &bd.rotation, &bd.translation, &x[i]) {
                        Some(s) => {
                            let j = s.grad * (m * dt * k[i] / rho[i]);
                            (j, (x[i] - c).cross(&j))
                        }
                        None => (Vector3::zeros(), Vector3::zeros()),
                    }
                })
                .collect();
            let (mut j, mut l) = (Vector3::zeros(), Vector3::zeros());
            for (pj, pl) in parts {
                j += pj;
                l += pl;
            }
            self.give_impulse(b, &j, &l);
        }
    }

    /// Gives boundary `b`'s body (if any) the impulse `j` and angular impulse `l` (about its
    /// centre of mass) from the fluid, and moves the boundary with the new velocities.
    fn give_impulse(&mut self, b: usize, j: &Vector3<f64>, l: &Vector3<f64>) {
        let Some(id) = self.boundaries[b].body else {
            return;
        };
        let body = &mut self.bodies[id.0 as usize];
        body.fluid_impulse += j;
        body.fluid_angular_impulse += l;
        body.apply_impulse(j, l);
        self.sync_boundary(b);
    }

    /// The Coulomb-like friction of Sect. 7.5 on the predicted velocities `self.v`, for every
    /// boundary with µ > 0: `f_{i,f} = −µ m_i (p_i/ρ_i²) ‖∇ρ_B‖ t_i` with the tangential
    /// relative velocity `t_i = Δv_i − (Δv_i·n_i) n_i`, `Δv_i = v_i − v_B`, `n_i = ∇ρ_B/‖∇ρ_B‖`,
    /// clamped (`f'_{i,f}`) so that it never reverses the tangential velocity; the opposite
    /// impulse goes to the boundary's body. The pressures are the last step's.
    fn friction(&mut self, dt: f64) {
        for b in 0..self.boundaries.len() {
            let mu = self.boundaries[b].friction;
            if mu <= 0.0 {
                continue;
            }
            let bd = &self.boundaries[b];
            let p = &self.particles;
            let at = &self.at;
            let dv: Vec<(Vector3<f64>, f64)> = (0..p.len())
                .into_par_iter()
                .with_min_len(512)
                .map(|i| {
                    let k = p.kappa[i] + p.kappa_v[i];
                    if at[i].rho <= 0.0 || k <= 0.0 {
                        return (Vector3::zeros(), 0.0);
                    }
                    let Some(s) = Dfsph::sample_one(bd, &bd.rotation, &bd.translation, &p.x[i])
                    else {
                        return (Vector3::zeros(), 0.0);
                    };
                    let g = s.grad.norm();
                    if g <= 0.0 {
                        return (Vector3::zeros(), 0.0);
                    }
                    let n = s.grad / g;
                    let rel = self.v[i] - bd.velocity_at(&p.x[i]);
                    let t = rel - n * rel.dot(&n);
                    // Δt µ (p/ρ²) ‖∇ρ_B‖, with p/ρ² = κ/ρ; at most the whole slip.
                    let c = (dt * mu * k / p.density[i] * g).min(1.0);
                    (-t * c, c)
                })
                .collect();
            // The clamp above keeps friction from reversing a particle's slip against a body
            // of infinite mass. A body of finite mass moves too: the whole exchange is scaled by
            // λ = 1 / (1 + Σ m c_i k_i), with k_i the body's inverse effective mass along the
            // slip at x_i, so that neither side overshoots the common velocity even when all
            // contacts push the body the same way (without it a light body with strong
            // friction gains speed from the exchange each step and the coupling blows up).
            let body = bd.body.map(|id| &self.bodies[id.0 as usize]);
            let lambda = match body {
                Some(body) => {
                    let load: f64 = dv
                        .iter()
                        .zip(&self.particles.x)
                        .map(|((d, c), x)| {
                            let n = d.norm();
                            if n > 0.0 {
                                self.mass * c * body.inverse_mass_along(x, &(d / n))
                            } else {
                                0.0
                            }
                        })
                        .sum();
                    1.0 / (1.0 + load)
                }
                None => 1.0,
            };
            let mut j = Vector3::zeros();
            let mut l = Vector3::zeros();
            let c = body.map(|body| body.position).unwrap_or_default();
            for (i, (d, _)) in dv.iter().enumerate() {
                let d = d * lambda;
                self.v[i] += d;
                let ji = -d * self.mass;
                j += ji;
                l += (self.particles.x[i] - c).cross(&ji);
            }
            self.give_impulse(b, &j, &l);
        }
    }

    /// Advances every body by `dt` (gravity, contacts, then the pose with the new velocities)
    /// and moves its boundary with it.
    fn advance_bodies(&mut self, dt: f64) {
        let g = Vector3::from(self.params.gravity);
        for body in &mut self.bodies {
            body.update_velocity(dt, &g);
        }
        self.resolve_contacts(dt);
        for body in &mut self.bodies {
            body.update_pose(dt);
        }
        for b in 0..self.boundaries.len() {
            self.sync_boundary(b);
        }
    }

    /// Velocity impulses at the contact points of every body (its [`RigidBody::contact_points`])
    /// that lie inside another boundary's solid (Φ < 0 there, or within the wall of a hollow
    /// body: [`Boundary::wall`]; only where its map has cells): the normal velocity is raised to push
    /// the point out by a fifth of the depth per step, with Coulomb friction
    /// ([`DfsphParams::contact_friction`]); a few sequential passes.
    fn resolve_contacts(&mut self, dt: f64) {
        struct Contact {
            body: usize,
            other: Option<usize>,
            other_boundary: usize,
            x: Vector3<f64>,
            n: Vector3<f64>,
            depth: f64,
            total: f64,
        }
        let mut contacts = Vec::new();
        for (a, ba) in self.boundaries.iter().enumerate() {
            let Some(ida) = ba.body else { continue };
            let body = &self.bodies[ida.0 as usize];
            let (rot, trans) = body.map_pose();
            for p in &body.contact_points {
                let x = rot * p + trans;
                for (o, bo) in self.boundaries.iter().enumerate() {
                    if o == a || bo.body == Some(ida) {
                        continue;
                    }
                    let s =
                        bo.map
                            .get()
                            .sample_rigid(&Point3::from(x), &bo.rotation, &bo.translation);
                    if !s.in_band {
                        continue;
                    }
                    let Some((n, depth)) = solid_contact(s.phi, &s.grad_phi, bo.wall) else {
                        continue;
                    };
                    contacts.push(Contact {
                        body: ida.0 as usize,
                        other: bo.body.map(|id| id.0 as usize),
                        other_boundary: o,
                        x,
                        n,
                        depth,
                        total: 0.0,
                    });
                }
            }
        }
        if contacts.is_empty() {
            return;
        }
        let mu = self.params.contact_friction;
        for _ in 0..8 {
            for c in &mut contacts {
                let va = self.bodies[c.body].velocity_at(&c.x);
                let vb = match c.other {
                    Some(o) => self.bodies[o].velocity_at(&c.x),
                    None => self.boundaries[c.other_boundary].velocity_at(&c.x),
                };
                let rel = va - vb;
                let k = self.bodies[c.body].inverse_mass_along(&c.x, &c.n)
                    + c.other
                        .map_or(0.0, |o| self.bodies[o].inverse_mass_along(&c.x, &c.n));
                if k <= 0.0 {
                    continue;
                }
                let target = 0.2 * c.depth / dt;
                // Accumulated impulses stay non-negative.
                let lambda = ((target - rel.dot(&c.n)) / k).max(-c.total);
                c.total += lambda;
                let mut j = c.n * lambda;
                // Friction against the tangential slip, at most µ times the normal impulse.
                let t = rel - c.n * rel.dot(&c.n);
                let tn = t.norm();
                if tn > 1e-12 && c.total > 0.0 {
                    let dir = t / tn;
                    let kt = self.bodies[c.body].inverse_mass_along(&c.x, &dir)
                        + c.other
                            .map_or(0.0, |o| self.bodies[o].inverse_mass_along(&c.x, &dir));
                    if kt > 0.0 {
                        j -= dir * (tn / kt).min(mu * c.total);
                    }
                }
                self.bodies[c.body].apply_impulse_at(&j, &c.x);
                if let Some(o) = c.other {
                    self.bodies[o].apply_impulse_at(&-j, &c.x);
                }
            }
        }
    }

    /// Boundary lookups (and projection out of boundaries), neighbourhoods (with the z-order
    /// re-sort when due), densities and factors α at the current positions, with `self.v`
    /// the velocities that go with them. Returns the number of projected particles.
    fn update_neighbors_and_factors(&mut self, t: &mut StepTimings) -> usize {
        let start = Instant::now();
        let projected = if self.boundaries.is_empty() {
            0
        } else {
            self.lookup_and_project()
        };
        t.boundary += start.elapsed().as_secs_f64();
        let start = Instant::now();
        let search = |x: &[Vector3<f64>], r: f64| {
            let pos: Vec<[f64; 3]> = x.iter().map(|v| [v.x, v.y, v.z]).collect();
            NeighborSearch::new(&pos, r)
        };
        self.search = search(&self.particles.x, self.kernel.radius());
        let interval = self.params.resort_interval;
        if interval > 0 && self.steps.is_multiple_of(interval) {
            let order = self.search.order().to_vec();
            self.particles.permute(&order);
            let v = std::mem::take(&mut self.v);
            self.v = order.iter().map(|&i| v[i as usize]).collect();
            let at = std::mem::take(&mut self.at);
            self.at = order.iter().map(|&i| at[i as usize]).collect();
            for sums in [&mut self.density_sums, &mut self.divergence_sums] {
                if sums.len() == order.len() {
                    *sums = order.iter().map(|&i| sums[i as usize]).collect();
                }
            }
            self.search = search(&self.particles.x, self.kernel.radius());
        }
        t.neighborhood += start.elapsed().as_secs_f64();
        let start = Instant::now();
        let (m, s) = (self.mass, &self.search);
        let (x, at) = (&self.particles.x, &self.at);
        let pairs = s.pair_count();
        self.grad_w.resize(pairs, [0.0; 3]);
        self.w_pair.resize(pairs, 0.0);
        let out = PairOutput {
            grads: &mut self.grad_w,
            values: &mut self.w_pair,
            density: &mut self.particles.density,
            alpha: &mut self.particles.alpha,
        };
        if self.params.kernel_tables {
            pair_pass(&self.table, m, s, x, at, out);
        } else {
            pair_pass(&self.kernel, m, s, x, at, out);
        }
        t.factors += start.elapsed().as_secs_f64();
        projected
    }

    /// `out_i = Σ m_j (v_i − v_j)·∇W_ij` (the fluid part of Dρ/Dt) for every particle.
    fn fluid_density_rate(&self, v: &[Vector3<f64>], out: &mut [f64]) {
        let (s, g) = (&self.search, &self.grad_w);
        out.par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, rate)| {
                let mut sum = 0.0;
                for (&j, gij) in s.neighbors(i).iter().zip(&g[s.range(i)]) {
                    sum += (v[i] - v[j as usize]).dot(&widen(gij));
                }
                *rate = sum;
            });
    }

    /// `v_i −= Δt (Σ m_j (k_i/ρ_i + k_j/ρ_j) ∇W_ij + (k_i/ρ_i) ∇ρ_B)` for stiffness `k`.
    fn apply_stiffness(&self, k: &[f64], dt: f64, v: &mut [Vector3<f64>]) {
        let (s, g) = (&self.search, &self.grad_w);
        let (rho, at) = (&self.particles.density, &self.at);
        v.par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, vi)| {
                let ki = k[i] / rho[i];
                let mut dv = at[i].grad * ki;
                for (&j, gij) in s.neighbors(i).iter().zip(&g[s.range(i)]) {
                    let j = j as usize;
                    dv += widen(gij) * (ki + k[j] / rho[j]);
                }
                *vi -= dv * dt;
            });
    }

    /// The time step from the CFL condition.
    fn time_step(&self) -> f64 {
        let p = &self.params;
        let fluid = self
            .particles
            .v
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        // Bodies: the fastest contact point (their surface), so a body moves less than the
        // fluid's CFL distance per step too.
        let vmax = self.bodies.iter().fold(fluid, |m, b| {
            let (rot, trans) = b.map_pose();
            b.contact_points
                .iter()
                .map(|p| b.velocity_at(&(rot * p + trans)).norm())
                .fold(m.max(b.linear_velocity.norm()), f64::max)
        });
        // Prescribed motions: the fastest point of the map's box, so an animated or
        // keyframed boundary moves less than the CFL distance per step too.
        let vmax = self
            .boundaries
            .iter()
            .filter(|b| b.body.is_none() && b.is_moving())
            .fold(vmax, |m, b| {
                let d = b.map.get().domain();
                let reach = (0..8)
                    .map(|k| {
                        Vector3::from(
                            [0, 1, 2].map(|a| if k >> a & 1 == 1 { d.max[a] } else { d.min[a] }),
                        )
                        .norm()
                    })
                    .fold(0.0, f64::max);
                m.max(b.linear_velocity.norm() + b.angular_velocity.norm() * reach)
            });
        let dt = if vmax > 0.0 {
            p.cfl_factor * 0.4 * 2.0 * p.particle_radius / vmax
        } else {
            p.dt_range[1]
        };
        dt.clamp(p.dt_range[0], p.dt_range[1])
    }

    /// Predicted velocities `v* = v + Δt (g + surface tension)`, then the XSPH blend
    /// `v* += c Σ_j (m_j/ρ_j)(v_j − v_i) W_ij` (a velocity correction, no `Δt`), into `self.v`.
    ///
    /// Surface tension (Akinci et al. 2013), when γ > 0: with normals
    /// `n_i = r Σ_j (m_j/ρ_j) ∇W_ij` and `K_ij = 2ρ0/(ρ_i + ρ_j)`,
    /// `a_i = −γ Σ_j K_ij (m_j C(|x_ij|) x_ij/|x_ij| + n_i − n_j)` with their cohesion spline `C`.
    fn non_pressure(&mut self, dt: f64) {
        let gravity = Vector3::from(self.params.gravity);
        let visc = self.params.viscosity;
        let gamma = self.params.surface_tension;
        let (m, s, wp, gw) = (self.mass, &self.search, &self.w_pair, &self.grad_w);
        let (x, vel, rho) = (
            &self.particles.x,
            &self.particles.v,
            &self.particles.density,
        );
        let h = self.kernel.radius();
        let rho0 = self.params.rest_density;
        let normals: Vec<Vector3<f64>> = if gamma > 0.0 {
            (0..x.len())
                .into_par_iter()
                .map(|i| {
                    let mut n = Vector3::zeros();
                    for (&j, g) in s.neighbors(i).iter().zip(&gw[s.range(i)]) {
                        n += widen(g) * (h / rho[j as usize]);
                    }
                    n
                })
                .collect()
        } else {
            Vec::new()
        };
        let cohesion = Cohesion::new(h);
        self.v
            .par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, out)| {
                let mut xsph = Vector3::zeros();
                let mut st = Vector3::zeros();
                for (&j, wij) in s.neighbors(i).iter().zip(&wp[s.range(i)]) {
                    let j = j as usize;
                    xsph += (vel[j] - vel[i]) * (m / rho[j] * f64::from(*wij));
                    if gamma > 0.0 {
                        let d = x[i] - x[j];
                        let dist = d.norm();
                        let k = 2.0 * rho0 / (rho[i] + rho[j]);
                        let mut f = normals[i] - normals[j];
                        if dist > 1e-12 * h {
                            f += d * (m * cohesion.value(dist) / dist);
                        }
                        st -= f * (gamma * k);
                    }
                }
                *out = vel[i] + (xsph * visc) + (gravity + st) * dt;
            });
    }

    /// Takes the solver buffers, with `self.v` as the velocities to correct and `k_sum` zero.
    fn begin_solve(&mut self) -> Work {
        let mut w = std::mem::take(&mut self.work);
        w.v = std::mem::take(&mut self.v);
        w.k_sum.fill(0.0);
        w
    }

    /// Applies a solve's warm start to `w.v` and sets `w.k_sum` to it. `total` is the last
    /// step's total stiffness; for [`WarmStartScheme::ThesisGated`], `sums` is the last solve's
    /// own sum, `w.rate` holds the errors before the warm start, and the returned buffer (`sums`
    /// reused) the warm start applied, for [`Dfsph::solve_sum`].
    fn warm_start(&self, w: &mut Work, total: &[f64], mut sums: Vec<f64>, dt: f64) -> Vec<f64> {
        let n = total.len();
        match self.params.warm_start_scheme {
            WarmStartScheme::HalfTotal => {
                for (ks, kp) in w.k_sum.iter_mut().zip(total) {
                    *ks = kp * WARM_START_FRACTION;
                }
            }
            WarmStartScheme::ThesisGated => {
                // A solve that never ran, or particles added or removed since: no warm start.
                if sums.len() != n {
                    sums.clear();
                    sums.resize(n, 0.0);
                }
                for ((ks, c), r) in w.k_sum.iter_mut().zip(&mut sums).zip(&w.rate) {
                    *ks = if *r > 0.0 { *c } else { 0.0 };
                    *c = *ks;
                }
            }
        }
        self.apply_stiffness(&w.k_sum, dt, &mut w.v);
        sums
    }

    /// The solve's own sum (`k_sum` minus the warm start in `applied`, reusing its buffer), the
    /// next warm start of [`WarmStartScheme::ThesisGated`]; empty for the other scheme or when
    /// no warm start was applied.
    fn solve_sum(&self, k_sum: &[f64], mut applied: Vec<f64>) -> Vec<f64> {
        if self.params.warm_start_scheme != WarmStartScheme::ThesisGated
            || applied.len() != k_sum.len()
        {
            applied.clear();
            return applied;
        }
        for (c, k) in applied.iter_mut().zip(k_sum) {
            *c = k - *c;
        }
        applied
    }

    /// One Jacobi update of a solve: `k_i = rate_i · factor · α_i`, applied to the velocities
    /// and summed.
    fn pressure_iteration(&self, w: &mut Work, factor: f64, dt: f64) {
        let (alpha, rate) = (&self.particles.alpha, &w.rate);
        w.k.par_iter_mut()
            .enumerate()
            .for_each(|(i, ki)| *ki = rate[i] * factor * alpha[i]);
        self.apply_stiffness(&w.k, dt, &mut w.v);
        for (s, ki) in w.k_sum.iter_mut().zip(&w.k) {
            *s += ki;
        }
    }

    /// Puts the buffers back, with `spare` (the consumed warm start) as the next `k_sum`
    /// buffer; returns the summed stiffness (the next warm start).
    fn end_solve(&mut self, mut w: Work, spare: Vec<f64>) -> Vec<f64> {
        self.v = std::mem::take(&mut w.v);
        let k_sum = std::mem::replace(&mut w.k_sum, spare);
        self.work = w;
        k_sum
    }

    /// The constant-density solver (Algorithm 6.3) on `self.v`; returns the iterations.
    fn solve_density(&mut self, dt: f64) -> usize {
        let n = self.particles.len();
        let p = self.params;
        let rho0 = p.rest_density;
        // κ is a pressure: reused as it is whatever the step (module docs, "Warm starts").
        let warm = std::mem::take(&mut self.particles.kappa);
        let mut w = self.begin_solve();
        let time = self.time;
        let poses: Vec<_> = self
            .boundaries
            .iter()
            .map(|b| b.pose_at_step_end(time, dt))
            .collect();
        let linear = p.boundary_prediction == BoundaryPrediction::Linear;
        let mut applied = Vec::new();
        if p.warm_start {
            if p.warm_start_scheme == WarmStartScheme::ThesisGated {
                self.density_errors(&mut w, &poses, linear, dt);
            }
            let sums = std::mem::take(&mut self.density_sums);
            applied = self.warm_start(&mut w, &warm, sums, dt);
        }
        let mut iter = 0;
        loop {
            self.density_errors(&mut w, &poses, linear, dt);
            let avg = w.rate.iter().sum::<f64>() / n as f64;
            iter += 1;
            if (avg <= p.density_tolerance && iter > 2) || iter > p.max_iterations {
                break;
            }
            self.pressure_iteration(&mut w, rho0 / (dt * dt), dt);
        }
        if !self.bodies.is_empty() {
            self.gather_impulses(&w.k_sum, dt);
        }
        self.density_sums = self.solve_sum(&w.k_sum, applied);
        self.particles.kappa = self.end_solve(w, warm);
        iter - 1
    }

    /// `w.rate` ← the predicted density error `ρ*/ρ0 − 1 ≥ 0` of every particle at the
    /// velocities `w.v` (Sect. 7.5: `ρ* = ρ_F + Δt Dρ_F/Dt + ρ_B*`).
    fn density_errors(
        &self,
        w: &mut Work,
        poses: &[(UnitQuaternion<f64>, Vector3<f64>)],
        linear: bool,
        dt: f64,
    ) {
        let rho0 = self.params.rest_density;
        self.fluid_density_rate(&w.v, &mut w.rate);
        let (x, at, dens) = (&self.particles.x, &self.at, &self.particles.density);
        let (boundaries, v) = (&self.boundaries, &w.v);
        w.rate.par_iter_mut().enumerate().for_each(|(i, r)| {
            let rho_f = dens[i] - at[i].rho;
            let xp = x[i] + v[i] * dt;
            let a = &at[i];
            // Advected: maps are re-sampled at the advected position (boundaries advanced
            // too), sampled boundaries extrapolated to first order. Linear: every boundary
            // extrapolated to first order.
            let rho_b = if linear {
                a.rho + dt * (v[i].dot(&a.grad) - a.rate)
            } else {
                let mut rho_b = a.sampled_rho + dt * (v[i].dot(&a.sampled_grad) - a.sampled_rate);
                for (b, (rot, trans)) in boundaries.iter().zip(poses) {
                    if b.sampled.is_none() {
                        let local = rot.inverse_transform_vector(&(xp - trans));
                        rho_b += b.map.get().density(&Point3::from(local));
                    }
                }
                rho_b
            };
            *r = ((rho_f + dt * *r + rho_b) / rho0 - 1.0).max(0.0);
        });
    }

    /// The divergence-free solver (Algorithm 6.2) on `self.v`; returns the iterations and the
    /// final average error.
    fn solve_divergence(&mut self, dt: f64) -> (usize, f64) {
        let n = self.particles.len();
        let p = self.params;
        let rho0 = p.rest_density;
        let warm = std::mem::take(&mut self.particles.kappa_v);
        let mut w = self.begin_solve();
        let mut applied = Vec::new();
        if p.warm_start {
            if p.warm_start_scheme == WarmStartScheme::ThesisGated {
                self.divergence_errors(&mut w);
            }
            let sums = std::mem::take(&mut self.divergence_sums);
            applied = self.warm_start(&mut w, &warm, sums, dt);
        }
        let mut iter = 0;
        let mut avg;
        loop {
            self.divergence_errors(&mut w);
            avg = w.rate.iter().sum::<f64>() / n as f64 * dt / rho0;
            iter += 1;
            if (avg <= p.divergence_tolerance && iter > 1) || iter > p.max_iterations {
                break;
            }
            self.pressure_iteration(&mut w, 1.0 / dt, dt);
        }
        if !self.bodies.is_empty() {
            self.gather_impulses(&w.k_sum, dt);
        }
        self.divergence_sums = self.solve_sum(&w.k_sum, applied);
        self.particles.kappa_v = self.end_solve(w, warm);
        (iter - 1, avg)
    }

    /// `w.rate` ← the density change rate `max(Dρ/Dt, 0)` of every particle at the velocities
    /// `w.v`, zero where a particle has fewer than 20 fluid neighbours (module docs, step 4).
    fn divergence_errors(&self, w: &mut Work) {
        self.fluid_density_rate(&w.v, &mut w.rate);
        let (at, s, v) = (&self.at, &self.search, &w.v);
        w.rate.par_iter_mut().enumerate().for_each(|(i, r)| {
            let total = *r + v[i].dot(&at[i].grad) - at[i].rate;
            // Only compression is corrected, and not at sparse free surfaces.
            *r = if s.neighbors(i).len() < 20 {
                0.0
            } else {
                total.max(0.0)
            };
        });
    }

    /// Spreads fluid that starts compressed (particles pushed out of a solid at set-up sit at
    /// up to twice the rest density) before time starts: pseudo-steps of the constant-density
    /// solver alone (Algorithm 6.3 with Δt = Δt_max, no gravity, viscosity, divergence solve
    /// or warm start), each particle moving at most 0.4 r_p per pseudo-step (the CFL distance),
    /// until the largest density error is at most `tolerance` (relative to ρ0) or after
    /// `max_iterations`. Boundaries and bodies do not move and receive no impulse; time does not
    /// advance; the particles keep their velocities. Returns the pseudo-steps taken and the
    /// largest density error left.
    ///
    /// ```
    /// use std::sync::Arc;
    /// use seam_runtime::dfsph::{Dfsph, DfsphParams, Particles};
    /// // Two layers of particles at half the spacing: twice the rest density, no boundary.
    /// use nalgebra::Vector3;
    /// let mut p = Particles::block([0.0; 3], [0.5, 0.5, 0.5], 0.025);
    /// p.append(Particles::block([0.025, 0.025, 0.025], [0.525, 0.525, 0.525], 0.025));
    /// let v0 = Vector3::new(0.3, 0.0, -0.1);
    /// p.v.fill(v0);
    /// let mut sim = Dfsph::new(DfsphParams::default(), p, Vec::new());
    /// let (_, before) = sim.relax(0, 0.0);
    /// let (steps, after) = sim.relax(400, 0.05);
    /// assert!(before > 0.5 && after <= 0.05 && steps > 0, "{before} -> {after} in {steps}");
    /// assert_eq!(sim.time(), 0.0);
    /// assert!(sim.particles.v.iter().all(|v| *v == v0));
    /// ```
    pub fn relax(&mut self, max_iterations: usize, tolerance: f64) -> (usize, f64) {
        let n = self.particles.len();
        let rho0 = self.params.rest_density;
        let max_error = |d: &[f64]| d.iter().map(|r| (r - rho0) / rho0).fold(0.0, f64::max);
        if n == 0 {
            return (0, 0.0);
        }
        let dt = self.params.dt_range[1];
        let reach = 0.4 * self.params.particle_radius;
        // The pseudo-steps work on the predicted velocities (`self.v`) only; the particles'
        // own velocities are re-sorted with them and otherwise untouched.
        let bodies = std::mem::take(&mut self.bodies);
        let motions: Vec<_> = self
            .boundaries
            .iter_mut()
            .map(|b| {
                (
                    std::mem::take(&mut b.linear_velocity),
                    std::mem::take(&mut b.angular_velocity),
                )
            })
            .collect();
        let warm_start = self.params.warm_start;
        self.params.warm_start = false;
        let mut timings = StepTimings::default();
        let mut steps = 0;
        let mut error = max_error(&self.particles.density);
        while steps < max_iterations && error > tolerance {
            self.v.clear();
            self.v.resize(n, Vector3::zeros());
            self.solve_density(dt);
            self.advect(dt, reach);
            self.update_neighbors_and_factors(&mut timings);
            error = max_error(&self.particles.density);
            steps += 1;
        }
        self.bodies = bodies;
        for (b, (lin, ang)) in self.boundaries.iter_mut().zip(motions) {
            b.linear_velocity = lin;
            b.angular_velocity = ang;
        }
        self.params.warm_start = warm_start;
        self.particles.kappa.iter_mut().for_each(|k| *k = 0.0);
        self.particles.kappa_v.iter_mut().for_each(|k| *k = 0.0);
        self.density_sums.clear();
        self.divergence_sums.clear();
        (steps, error)
    }

    /// `x += Δt v` with the predicted velocities, each displacement at most `reach` long.
    fn advect(&mut self, dt: f64, reach: f64) {
        let v = &self.v;
        self.particles
            .x
            .par_iter_mut()
            .zip(v)
            .for_each(|(x, vi)| *x += clamp_length(vi * dt, reach));
    }

    /// One simulation step (Algorithm 6.1, lines 8–23).
    pub fn step(&mut self) -> StepStats {
        let n = self.particles.len();
        let p = self.params;
        let mut stats = StepStats::default();
        if n == 0 {
            return stats;
        }
        let rho0 = p.rest_density;
        let mut t = StepTimings::default();
        // 1. Non-pressure accelerations, CFL step, predicted velocities.
        let start = Instant::now();
        let dt = self.time_step();
        stats.dt = dt;
        for body in &mut self.bodies {
            body.fluid_impulse = Vector3::zeros();
            body.fluid_angular_impulse = Vector3::zeros();
        }
        self.non_pressure(dt);
        self.friction(dt);
        t.non_pressure = start.elapsed().as_secs_f64();
        // 2. Constant-density solver (Algorithm 6.3).
        let start = Instant::now();
        stats.density_iterations = self.solve_density(dt);
        t.density_solver = start.elapsed().as_secs_f64();
        // 3. Bodies take the solve's impulses and move (symplectic Euler); the fluid is
        //    advected; projection, neighbourhoods, densities, factors.
        let start = Instant::now();
        for b in &mut self.boundaries {
            if b.body.is_none() {
                match &b.track {
                    // Pose and velocities at the step's end, so the lookups after the step
                    // (and the divergence solve) see the segment the boundary is in then.
                    Some(_) => b.follow_track(self.time + dt),
                    None => (b.rotation, b.translation) = b.pose_after(dt),
                }
            }
        }
        self.advance_bodies(dt);
        t.bodies = start.elapsed().as_secs_f64();
        // The CFL step comes from the last step's speeds; a pressure solve that produces far
        // faster ones (a badly compressed start, an extreme body impact) could carry a
        // particle over a boundary's band, beyond the projection's reach. A step therefore
        // moves no particle farther than 0.9 r, still inside the band: a bound that only acts
        // when the CFL condition is violated 4.5-fold (λ ≤ 1), and then the next step shortens
        // (r/2 acted when a paddle struck the fluid in water_wheels.json and held a particle
        // back where the paddle then caught it).
        self.advect(dt, 0.9 * self.kernel.radius());
        self.steps += 1;
        stats.projected = self.update_neighbors_and_factors(&mut t);
        // 4. Divergence-free solver (Algorithm 6.2).
        let start = Instant::now();
        if p.divergence {
            (stats.divergence_iterations, stats.avg_divergence_error) = self.solve_divergence(dt);
        }
        t.divergence_solver = start.elapsed().as_secs_f64();
        std::mem::swap(&mut self.particles.v, &mut self.v);
        self.time += dt;
        // Statistics.
        let (mut sum, mut max) = (0.0, 0.0f64);
        for r in &self.particles.density {
            let e = ((r - rho0) / rho0).max(0.0);
            sum += e;
            max = max.max(e);
        }
        stats.avg_density_error = sum / n as f64;
        stats.max_density_error = max;
        stats.kinetic_energy = 0.5
            * self.mass
            * self
                .particles
                .v
                .iter()
                .map(|v| v.norm_squared())
                .sum::<f64>();
        stats.min_boundary_distance = self
            .at
            .iter()
            .map(|a| a.phi.min(a.sampled_phi))
            .fold(f64::INFINITY, f64::min);
        stats.timings = t;
        stats
    }
}

/// `d`, shortened to length `reach` if longer.
#[inline]
fn clamp_length(d: Vector3<f64>, reach: f64) -> Vector3<f64> {
    let l2 = d.norm_squared();
    if l2 > reach * reach {
        d * (reach / l2.sqrt())
    } else {
        d
    }
}

/// The contact of a point at fluid-side distance `phi` (gradient `grad`) with a boundary's
/// solid: the unit normal out of the solid and the depth, or `None` outside it. A hollow
/// body's solid is its wall `−w < Φ < 0` only: a point beyond the wall (`Φ ≤ −w`) is outside,
/// and one inside the wall leaves through the nearer of its two surfaces.
fn solid_contact(phi: f64, grad: &Vector3<f64>, wall: Option<f64>) -> Option<(Vector3<f64>, f64)> {
    let norm = grad.norm();
    // Also refuses NaN: every comparison with NaN is false.
    if !(phi < 0.0 && norm > 1e-12 && norm.is_finite()) {
        return None;
    }
    match wall {
        Some(w) if phi <= -w => None,
        Some(w) if phi + w < -phi => Some((-grad / norm, (phi + w) / norm)),
        _ => Some((grad / norm, -phi / norm)),
    }
}

/// Where [`pair_pass`] writes: per pair `m ∇W_ij` and `W_ij`, per particle ρ and α.
struct PairOutput<'a> {
    grads: &'a mut Vec<[f32; 3]>,
    values: &'a mut Vec<f32>,
    density: &'a mut Vec<f64>,
    alpha: &'a mut Vec<f64>,
}

/// One pass over the neighbour pairs, in parallel over chunks of particles: per-pair kernel
/// values and gradients (kept for the solvers and XSPH), densities and factors α (Eq. 6.10).
fn pair_pass<K: Kernel>(
    w: &K,
    m: f64,
    s: &NeighborSearch,
    x: &[Vector3<f64>],
    at: &[BoundaryAt],
    out: PairOutput<'_>,
) {
    // One pass over the pairs, in parallel over chunks of particles: per-pair kernel values
    // and gradients (kept for the solvers and XSPH), densities and factors.
    let mut grads = &mut out.grads[..];
    let mut values = &mut out.values[..];
    let mut dens = &mut out.density[..];
    let mut alphas = &mut out.alpha[..];
    let mut pieces = Vec::new();
    const CHUNK: usize = 512;
    for c in 0..x.len().div_ceil(CHUNK) {
        let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(x.len()));
        let len = s.range(hi - 1).end - s.range(lo).start;
        let (g, g_rest) = std::mem::take(&mut grads).split_at_mut(len);
        let (v, v_rest) = std::mem::take(&mut values).split_at_mut(len);
        let (d, d_rest) = std::mem::take(&mut dens).split_at_mut(hi - lo);
        let (a, a_rest) = std::mem::take(&mut alphas).split_at_mut(hi - lo);
        pieces.push((lo, g, v, d, a));
        (grads, values, dens, alphas) = (g_rest, v_rest, d_rest, a_rest);
    }
    pieces
        .into_par_iter()
        .for_each(|(lo, g_out, w_out, d_out, a_out)| {
            let base = s.range(lo).start;
            for (k, (rho_i, alpha_i)) in d_out.iter_mut().zip(a_out.iter_mut()).enumerate() {
                let i = lo + k;
                let r = s.range(i);
                let mut rho = m * w.value(0.0) + at[i].rho;
                let mut sum = at[i].grad;
                let mut sq = 0.0;
                for (q, &j) in s.neighbors(i).iter().enumerate() {
                    let d = x[i] - x[j as usize];
                    let dist = d.norm();
                    let wij = w.value(dist);
                    let g = d * (m * w.gradient_factor(dist));
                    g_out[r.start - base + q] = [g.x as f32, g.y as f32, g.z as f32];
                    w_out[r.start - base + q] = wij as f32;
                    rho += m * wij;
                    sum += g;
                    sq += g.norm_squared();
                }
                let denom = sum.norm_squared() + sq;
                *rho_i = rho;
                *alpha_i = rho / denom.max(1e-6);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contacts_with_a_hollow_wall_leave_through_the_nearer_side() {
        let g = Vector3::new(0.0, 2.0, 0.0);
        // A solid body: every Φ < 0 is inside, leaving along ∇Φ.
        let (n, d) = solid_contact(-0.3, &g, None).unwrap();
        assert_eq!((n, d), (Vector3::new(0.0, 1.0, 0.0), 0.15));
        assert!(solid_contact(0.1, &g, None).is_none());
        assert!(solid_contact(f64::NAN, &g, None).is_none());
        assert!(solid_contact(-0.1, &Vector3::zeros(), None).is_none());
        // A wall of 0.12: near its inner surface the point leaves into the cavity (along ∇Φ),
        // near its outer surface it leaves outwards (against ∇Φ), beyond it there is no contact.
        let w = Some(0.12);
        let (n, d) = solid_contact(-0.02, &g, w).unwrap();
        assert_eq!(n, Vector3::new(0.0, 1.0, 0.0));
        assert!((d - 0.01).abs() < 1e-15);
        let (n, d) = solid_contact(-0.10, &g, w).unwrap();
        assert_eq!(n, Vector3::new(0.0, -1.0, 0.0));
        assert!((d - 0.01).abs() < 1e-15);
        assert!(solid_contact(-0.12, &g, w).is_none());
        assert!(solid_contact(-0.13, &g, w).is_none());
    }
}
