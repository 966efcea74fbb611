//! Divergence-free SPH (thesis chapter 6, Algorithms 6.1–6.3) with density-map boundaries
//! (chapter 7, Sect. 7.5 "Incorporation into Existing Pressure Solvers").
//!
//! Particles are stored as structure of arrays ([`Particles`]). One [`Dfsph::step`]:
//!
//! 1. non-pressure accelerations (gravity, XSPH viscosity) and the CFL time step
//!    `Δt = λ · 2 r_p / ‖v_max‖` within `[Δt_min, Δt_max]`; predicted velocities `v*`;
//! 2. the constant-density solver (Algorithm 6.3): at least 2 Jacobi iterations, until the
//!    average predicted density error `(ρ* − ρ0)/ρ0` is below `η_ρ`; the prediction splits
//!    fluid and boundary (Sect. 7.5): `ρ* = ρ_F + Δt Dρ_F/Dt + ρ_B(x + Δt v*)`; negative
//!    pressures are clamped (`ρ* ≥ ρ0`) for free surfaces; warm started;
//! 3. positions `x += Δt v*`, neighbourhoods, densities `ρ = Σ m_j W_ij + ρ_B` and factors
//!    `α_i = ρ_i / max(|Σ m_j ∇W_ij + ∇ρ_B|² + Σ |m_j ∇W_ij|², 10⁻⁶)` (Eq. 6.10);
//! 4. the divergence-free solver (Algorithm 6.2): at least 1 iteration, until the average
//!    `Dρ/Dt · Δt / ρ0` is below `η_div`; warm started; optional ([`DfsphParams::divergence`]).
//!
//! A static density-map boundary acts on the fluid through `ρ_B` and `∇ρ_B` only, like a
//! neighbour that receives no force (`f_{j←i} = 0` in Eq. 6.10): its pressure acceleration is
//! `−(k_i/ρ_i) ∇ρ_B`. Boundaries are `(shared map, rigid transform)` pairs, so many instances
//! of one map cost one map.
//!
//! Every per-particle loop runs in parallel with rayon and writes only its own particle, so the
//! result does not depend on the thread count (sums over neighbours run in neighbour-list order,
//! which the search fixes).

use std::sync::Arc;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::boundary::DensityMap;
use crate::kernel::CubicSpline;
use crate::neighborhood::NeighborSearch;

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
}

impl Particles {
    /// A block of particles on a cubic lattice of spacing `2 · radius`, filling the box
    /// `min..max` (at least one particle per axis).
    pub fn block(min: [f64; 3], max: [f64; 3], radius: f64) -> Particles {
        let d = 2.0 * radius;
        let n = [0, 1, 2].map(|a| (((max[a] - min[a]) / d + 1e-9).floor() as usize).max(1));
        let mut x = Vec::with_capacity(n[0] * n[1] * n[2]);
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    x.push(Vector3::new(
                        min[0] + (i as f64 + 0.5) * d,
                        min[1] + (j as f64 + 0.5) * d,
                        min[2] + (k as f64 + 0.5) * d,
                    ));
                }
            }
        }
        Particles::at(x)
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
        }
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

/// A boundary object: a shared density map placed by a rigid transform.
#[derive(Clone)]
pub struct Boundary {
    /// The map (shared between instances).
    pub map: Arc<DensityMap>,
    /// Orientation of the map's frame in the world.
    pub rotation: UnitQuaternion<f64>,
    /// Position of the map's origin in the world.
    pub translation: Vector3<f64>,
}

impl Boundary {
    /// A boundary in the map's own frame.
    pub fn fixed(map: Arc<DensityMap>) -> Boundary {
        Boundary {
            map,
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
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
    /// Average density error target of the constant-density solver, relative to ρ0.
    pub density_tolerance: f64,
    /// Average divergence error target (Dρ/Dt · Δt / ρ0).
    pub divergence_tolerance: f64,
    /// Iteration limit of each solver.
    pub max_iterations: usize,
    /// CFL factor λ.
    pub cfl: f64,
    /// Smallest and largest time step.
    pub dt_range: [f64; 2],
    /// XSPH viscosity coefficient.
    pub viscosity: f64,
    /// Run the divergence-free solver (off reproduces the comparison of Fig. 6.4).
    pub divergence: bool,
    /// Warm-start both solvers from the previous step's stiffness.
    pub warm_start: bool,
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
            cfl: 0.4,
            dt_range: [1e-5, 5e-3],
            viscosity: 0.01,
            divergence: true,
            warm_start: true,
        }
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
    /// Smallest Φ over particles and boundaries (+∞ far from every boundary).
    pub min_boundary_distance: f64,
}

/// The DFSPH solver state.
pub struct Dfsph {
    /// Parameters.
    pub params: DfsphParams,
    /// The fluid.
    pub particles: Particles,
    /// Static boundaries.
    pub boundaries: Vec<Boundary>,
    kernel: CubicSpline,
    mass: f64,
    search: NeighborSearch,
    boundary_rho: Vec<f64>,
    boundary_grad: Vec<Vector3<f64>>,
    phi: Vec<f64>,
    time: f64,
    last_dt: f64,
}

impl Dfsph {
    /// A solver for `particles` between `boundaries`. Particle masses are `ρ0 · 0.8 (2 r_p)³`,
    /// as in SPlisHSPlasH (a lattice block then starts at about ρ0).
    pub fn new(params: DfsphParams, particles: Particles, boundaries: Vec<Boundary>) -> Dfsph {
        let d = 2.0 * params.particle_radius;
        let mut s = Dfsph {
            kernel: CubicSpline::new(4.0 * params.particle_radius),
            mass: params.rest_density * 0.8 * d * d * d,
            search: NeighborSearch::default(),
            boundary_rho: vec![0.0; particles.len()],
            boundary_grad: vec![Vector3::zeros(); particles.len()],
            phi: vec![f64::INFINITY; particles.len()],
            params,
            particles,
            boundaries,
            time: 0.0,
            last_dt: params.dt_range[1],
        };
        s.update_neighbors_and_factors();
        s
    }

    /// Simulated time.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Particle mass.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Pressure of every particle (`p_i = κ_i ρ_i`, from the constant-density solver).
    pub fn pressures(&self) -> Vec<f64> {
        let p = &self.particles;
        p.kappa.iter().zip(&p.density).map(|(k, r)| k * r).collect()
    }

    /// ρ_B, ∇ρ_B and the smallest Φ at `x`, summed over the boundaries.
    fn sample_boundaries(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>, f64) {
        let mut rho = 0.0;
        let mut grad = Vector3::zeros();
        let mut phi = f64::INFINITY;
        for b in &self.boundaries {
            let s = b
                .map
                .get()
                .sample_rigid(&Point3::from(*x), &b.rotation, &b.translation);
            rho += s.rho;
            grad += s.grad_rho;
            phi = phi.min(s.phi);
        }
        (rho, grad, phi)
    }

    fn update_neighbors_and_factors(&mut self) {
        let pos: Vec<[f64; 3]> = self.particles.x.iter().map(|v| [v.x, v.y, v.z]).collect();
        self.search = NeighborSearch::new(&pos, self.kernel.radius());
        let samples: Vec<(f64, Vector3<f64>, f64)> = self
            .particles
            .x
            .par_iter()
            .map(|x| self.sample_boundaries(x))
            .collect();
        for (i, (r, g, phi)) in samples.into_iter().enumerate() {
            self.boundary_rho[i] = r;
            self.boundary_grad[i] = g;
            self.phi[i] = phi;
        }
        let (w, m, s) = (&self.kernel, self.mass, &self.search);
        let x = &self.particles.x;
        let (brho, bgrad) = (&self.boundary_rho, &self.boundary_grad);
        let out: Vec<(f64, f64)> = (0..x.len())
            .into_par_iter()
            .map(|i| {
                let mut rho = m * w.value(0.0) + brho[i];
                let mut sum = bgrad[i];
                let mut sq = 0.0;
                for &j in s.neighbors(i) {
                    let r = x[i] - x[j as usize];
                    let d = r.norm();
                    rho += m * w.value(d);
                    let g = r * (m * w.gradient_factor(d));
                    sum += g;
                    sq += g.norm_squared();
                }
                let denom = sum.norm_squared() + sq;
                (rho, rho / denom.max(1e-6))
            })
            .collect();
        for (i, (rho, alpha)) in out.into_iter().enumerate() {
            self.particles.density[i] = rho;
            self.particles.alpha[i] = alpha;
        }
    }

    /// `Σ m_j (v_i − v_j)·∇W_ij` (the fluid part of Dρ/Dt) for every particle.
    fn fluid_density_rate(&self, v: &[Vector3<f64>]) -> Vec<f64> {
        let (w, m, s, x) = (&self.kernel, self.mass, &self.search, &self.particles.x);
        (0..x.len())
            .into_par_iter()
            .map(|i| {
                let mut rate = 0.0;
                for &j in s.neighbors(i) {
                    let r = x[i] - x[j as usize];
                    let g = r * (m * w.gradient_factor(r.norm()));
                    rate += (v[i] - v[j as usize]).dot(&g);
                }
                rate
            })
            .collect()
    }

    /// `v_i −= Δt (Σ m_j (k_i/ρ_i + k_j/ρ_j) ∇W_ij + (k_i/ρ_i) ∇ρ_B)` for stiffness `k`.
    fn apply_stiffness(&self, k: &[f64], dt: f64, v: &mut [Vector3<f64>]) {
        let (w, m, s, x) = (&self.kernel, self.mass, &self.search, &self.particles.x);
        let rho = &self.particles.density;
        let bgrad = &self.boundary_grad;
        v.par_iter_mut().enumerate().for_each(|(i, vi)| {
            let ki = k[i] / rho[i];
            let mut dv = bgrad[i] * ki;
            for &j in s.neighbors(i) {
                let j = j as usize;
                let r = x[i] - x[j];
                let g = r * (m * w.gradient_factor(r.norm()));
                dv += g * (ki + k[j] / rho[j]);
            }
            *vi -= dv * dt;
        });
    }

    /// One simulation step (Algorithm 6.1, from line 8).
    pub fn step(&mut self) -> StepStats {
        let n = self.particles.len();
        let p = self.params;
        let mut stats = StepStats::default();
        if n == 0 {
            return stats;
        }
        let rho0 = p.rest_density;
        // 1. Non-pressure accelerations, CFL step, predicted velocities.
        let gravity = Vector3::from(p.gravity);
        let vmax = self
            .particles
            .v
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        let dt_cfl = if vmax > 0.0 {
            p.cfl * 2.0 * p.particle_radius / vmax
        } else {
            p.dt_range[1]
        };
        let dt = dt_cfl.clamp(p.dt_range[0], p.dt_range[1]);
        stats.dt = dt;
        let mut v: Vec<Vector3<f64>> = {
            let (w, m, s, x) = (&self.kernel, self.mass, &self.search, &self.particles.x);
            let (vel, rho) = (&self.particles.v, &self.particles.density);
            (0..n)
                .into_par_iter()
                .map(|i| {
                    let mut xsph = Vector3::zeros();
                    for &j in s.neighbors(i) {
                        let j = j as usize;
                        let d = (x[i] - x[j]).norm();
                        xsph += (vel[j] - vel[i]) * (m / rho[j] * w.value(d));
                    }
                    vel[i] + xsph * p.viscosity + gravity * dt
                })
                .collect()
        };
        // 2. Constant-density solver (Algorithm 6.3).
        let inv_dt2 = 1.0 / (dt * dt);
        let mut k_sum = vec![0.0; n];
        if p.warm_start {
            // k scales with 1/Δt²: rescale the last step's stiffness to this step.
            let s = 0.5 * (self.last_dt / dt).powi(2);
            let warm: Vec<f64> = self.particles.kappa.iter().map(|k| k * s).collect();
            self.apply_stiffness(&warm, dt, &mut v);
            k_sum.clone_from(&warm);
        }
        let mut iter = 0;
        loop {
            let rate = self.fluid_density_rate(&v);
            let predicted: Vec<f64> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let x = &self.particles.x[i];
                    let rho_f = self.particles.density[i] - self.boundary_rho[i];
                    let (rho_b, _, _) = self.sample_boundaries(&(x + v[i] * dt));
                    (rho_f + dt * rate[i] + rho_b).max(rho0)
                })
                .collect();
            let avg = predicted.iter().map(|r| r - rho0).sum::<f64>() / n as f64 / rho0;
            iter += 1;
            if (avg <= p.density_tolerance && iter > 2) || iter > p.max_iterations {
                break;
            }
            let k: Vec<f64> = (0..n)
                .map(|i| (predicted[i] - rho0) * inv_dt2 * self.particles.alpha[i])
                .collect();
            self.apply_stiffness(&k, dt, &mut v);
            for (s, ki) in k_sum.iter_mut().zip(&k) {
                *s += ki;
            }
        }
        stats.density_iterations = iter - 1;
        self.particles.kappa = k_sum;
        // 3. Advection, neighbourhoods, densities and factors.
        for (x, vi) in self.particles.x.iter_mut().zip(&v) {
            *x += vi * dt;
        }
        self.update_neighbors_and_factors();
        // 4. Divergence-free solver (Algorithm 6.2).
        if p.divergence {
            let mut kv_sum = vec![0.0; n];
            if p.warm_start {
                let s = 0.5 * self.last_dt / dt;
                let warm: Vec<f64> = self.particles.kappa_v.iter().map(|k| k * s).collect();
                self.apply_stiffness(&warm, dt, &mut v);
                kv_sum.clone_from(&warm);
            }
            let mut iter = 0;
            loop {
                let fluid = self.fluid_density_rate(&v);
                let rates: Vec<f64> = (0..n)
                    .map(|i| {
                        let r = fluid[i] + v[i].dot(&self.boundary_grad[i]);
                        // Only compression is corrected, and not at sparse free surfaces.
                        if self.search.neighbors(i).len() < 20 {
                            0.0
                        } else {
                            r.max(0.0)
                        }
                    })
                    .collect();
                let avg = rates.iter().sum::<f64>() / n as f64 * dt / rho0;
                stats.avg_divergence_error = avg;
                iter += 1;
                if (avg <= p.divergence_tolerance && iter > 1) || iter > p.max_iterations {
                    break;
                }
                let k: Vec<f64> = (0..n)
                    .map(|i| rates[i] / dt * self.particles.alpha[i])
                    .collect();
                self.apply_stiffness(&k, dt, &mut v);
                for (s, ki) in kv_sum.iter_mut().zip(&k) {
                    *s += ki;
                }
            }
            stats.divergence_iterations = iter - 1;
            self.particles.kappa_v = kv_sum;
        }
        self.particles.v = v;
        self.time += dt;
        self.last_dt = dt;
        // Statistics.
        let errs: Vec<f64> = self
            .particles
            .density
            .iter()
            .map(|r| ((r - rho0) / rho0).max(0.0))
            .collect();
        stats.avg_density_error = errs.iter().sum::<f64>() / n as f64;
        stats.max_density_error = errs.iter().copied().fold(0.0, f64::max);
        stats.kinetic_energy = 0.5
            * self.mass
            * self
                .particles
                .v
                .iter()
                .map(|v| v.norm_squared())
                .sum::<f64>();
        stats.min_boundary_distance = self.phi.iter().copied().fold(f64::INFINITY, f64::min);
        stats
    }
}
