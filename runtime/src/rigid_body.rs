//! Rigid bodies driven by the fluid (thesis Sect. 7.5 "Two-way Coupling with Dynamic Boundaries
//! and Friction").
//!
//! A [`RigidBody`] is the state of one dynamic boundary: mass properties, the pose of its centre
//! of mass, velocities, and an optional [`Joint`]. The fluid solver ([`crate::dfsph`]) gathers
//! the impulses the particles exert on the body (pressure `f_{B←i} = m_i (p_i/ρ_i²) ∇ρ_B` and
//! the friction reaction), applies them with [`RigidBody::apply_impulse`], and advances the body
//! with [`RigidBody::integrate`] between its two pressure solvers; the boundary's density map is
//! then evaluated at `Rᵀ(x − c)`.
//!
//! Integration is symplectic Euler at the fluid's step: `v ← v + Δt (g + F/M)`,
//! `L ← L + Δt τ`, then `c ← c + Δt v`, `q ← exp(Δt ω) q` and `ω = I(q)⁻¹ L` with the
//! world-frame inertia of the new orientation, so torque-free bodies keep their angular
//! momentum exactly.
//! Contacts with other boundaries are resolved with velocity impulses at surface sample points
//! ([`crate::dfsph::Dfsph`] does it, through the other boundary's Φ). It is deliberately small:
//! not a general rigid-body engine.

use nalgebra::{Matrix3, Unit, UnitQuaternion, Vector3};

/// A typed index of a rigid body in [`crate::dfsph::Dfsph::bodies`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct BodyId(pub u32);

/// Mass, centre of mass and inertia of a body, in the frame of its density map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the map's frame.
    pub center: Vector3<f64>,
    /// Inertia tensor about the centre of mass, axes of the map's frame.
    pub inertia: Matrix3<f64>,
}

impl MassProperties {
    /// A solid sphere of `radius` and `density` centred at the origin.
    ///
    /// ```
    /// use seam_runtime::rigid_body::MassProperties;
    /// let m = MassProperties::sphere(0.5, 1000.0);
    /// assert!((m.mass - 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.125).abs() < 1e-9);
    /// ```
    pub fn sphere(radius: f64, density: f64) -> MassProperties {
        let mass = density * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        MassProperties {
            mass,
            center: Vector3::zeros(),
            inertia: Matrix3::identity() * (0.4 * mass * radius * radius),
        }
    }

    /// A solid box of half extents `half` and `density` centred at the origin.
    pub fn cuboid(half: [f64; 3], density: f64) -> MassProperties {
        let [a, b, c] = half.map(|h| 2.0 * h);
        let mass = density * a * b * c;
        MassProperties {
            mass,
            center: Vector3::zeros(),
            inertia: Matrix3::from_diagonal(&Vector3::new(
                mass * (b * b + c * c) / 12.0,
                mass * (a * a + c * c) / 12.0,
                mass * (a * a + b * b) / 12.0,
            )),
        }
    }

    /// The same body with every mass scaled by `factor` (a new density).
    pub fn scaled(&self, factor: f64) -> MassProperties {
        MassProperties {
            mass: self.mass * factor,
            center: self.center,
            inertia: self.inertia * factor,
        }
    }
}

/// How a body is held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Joint {
    /// Free in all six degrees of freedom.
    Free,
    /// Turns about the world axis `axis` through the world point `anchor` only (a water wheel).
    Hinge {
        /// A point on the axis (world).
        anchor: Vector3<f64>,
        /// The axis direction (world).
        axis: Unit<Vector3<f64>>,
    },
    /// Held in place (the fluid's force on it is still gathered).
    Fixed,
}

/// The state of one rigid body.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBody {
    /// Mass properties (map frame).
    pub mass_properties: MassProperties,
    /// Position of the centre of mass (world).
    pub position: Vector3<f64>,
    /// Orientation of the map's frame.
    pub rotation: UnitQuaternion<f64>,
    /// Velocity of the centre of mass.
    pub linear_velocity: Vector3<f64>,
    /// Angular velocity (world frame).
    pub angular_velocity: Vector3<f64>,
    /// How it is held.
    pub joint: Joint,
    /// Points on the body's surface (map frame) tested against the other boundaries' Φ for
    /// contacts (none: the body passes through other bodies and walls).
    pub contact_points: Vec<Vector3<f64>>,
    /// Impulse received from the fluid in the last step (the fluid got the opposite one).
    pub fluid_impulse: Vector3<f64>,
    /// Angular impulse about the centre of mass received from the fluid in the last step.
    pub fluid_angular_impulse: Vector3<f64>,
}

impl RigidBody {
    /// A free body at rest whose map frame is placed at `rotation`, `translation` (the pose a
    /// static boundary of the same map would have).
    ///
    /// ```
    /// use nalgebra::{UnitQuaternion, Vector3};
    /// use seam_runtime::rigid_body::{MassProperties, RigidBody};
    /// let mut b = RigidBody::new(MassProperties::sphere(0.1, 500.0), UnitQuaternion::identity(),
    ///     Vector3::new(0.0, 1.0, 0.0));
    /// b.integrate(0.1, &Vector3::new(0.0, -10.0, 0.0));
    /// assert!((b.linear_velocity.y + 1.0).abs() < 1e-12);
    /// assert!((b.position.y - 0.9).abs() < 1e-12);
    /// ```
    pub fn new(
        mass_properties: MassProperties,
        rotation: UnitQuaternion<f64>,
        translation: Vector3<f64>,
    ) -> RigidBody {
        RigidBody {
            position: translation + rotation * mass_properties.center,
            mass_properties,
            rotation,
            linear_velocity: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            joint: Joint::Free,
            contact_points: Vec::new(),
            fluid_impulse: Vector3::zeros(),
            fluid_angular_impulse: Vector3::zeros(),
        }
    }

    /// The pose of the map's frame: `(R, c − R c_local)`.
    pub fn map_pose(&self) -> (UnitQuaternion<f64>, Vector3<f64>) {
        (
            self.rotation,
            self.position - self.rotation * self.mass_properties.center,
        )
    }

    /// Velocity of the material point at world position `x`: `v + ω × (x − c)`.
    pub fn velocity_at(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.linear_velocity + self.angular_velocity.cross(&(x - self.position))
    }

    /// The inertia tensor about the centre of mass in world axes, `R I Rᵀ`.
    pub fn inertia_world(&self) -> Matrix3<f64> {
        let r = self.rotation.to_rotation_matrix();
        r.matrix() * self.mass_properties.inertia * r.matrix().transpose()
    }

    fn inverse_inertia_world(&self) -> Matrix3<f64> {
        self.inertia_world()
            .try_inverse()
            .unwrap_or_else(Matrix3::zeros)
    }

    /// Linear momentum `M v`.
    pub fn momentum(&self) -> Vector3<f64> {
        self.linear_velocity * self.mass_properties.mass
    }

    /// Angular momentum about the world point `about`: `I ω + (c − about) × M v`.
    pub fn angular_momentum(&self, about: &Vector3<f64>) -> Vector3<f64> {
        self.inertia_world() * self.angular_velocity
            + (self.position - about).cross(&self.momentum())
    }

    /// `1/M + (r × n)ᵀ I⁻¹ (r × n)`: the inverse effective mass for an impulse along `n` at the
    /// world point `x` (0 for fixed bodies), for contact resolution.
    pub fn inverse_mass_along(&self, x: &Vector3<f64>, n: &Vector3<f64>) -> f64 {
        match self.joint {
            Joint::Fixed => 0.0,
            Joint::Free => {
                let rn = (x - self.position).cross(n);
                1.0 / self.mass_properties.mass + rn.dot(&(self.inverse_inertia_world() * rn))
            }
            Joint::Hinge { anchor, axis } => {
                // The point moves with ω_a a × (x − p): effective inertia about the axis.
                let lever = axis.cross(&(x - anchor));
                let t = lever.dot(n);
                t * t / self.axis_inertia(&anchor, &axis)
            }
        }
    }

    /// Moment of inertia about the world axis through `anchor`.
    fn axis_inertia(&self, anchor: &Vector3<f64>, axis: &Unit<Vector3<f64>>) -> f64 {
        let d = self.position - anchor;
        let off = d - axis.into_inner() * d.dot(axis);
        let i = axis.dot(&(self.inertia_world() * axis.into_inner()))
            + self.mass_properties.mass * off.norm_squared();
        i.max(1e-300)
    }

    /// Applies the impulse `j` (N s) and the angular impulse `l` about the centre of mass,
    /// within the joint: a hinge keeps only the part about its axis, a fixed body ignores both.
    pub fn apply_impulse(&mut self, j: &Vector3<f64>, l: &Vector3<f64>) {
        match self.joint {
            Joint::Fixed => {}
            Joint::Free => {
                self.linear_velocity += j / self.mass_properties.mass;
                self.angular_velocity += self.inverse_inertia_world() * l;
            }
            Joint::Hinge { anchor, axis } => {
                let d = self.position - anchor;
                let about_axis = axis.dot(&(l + d.cross(j)));
                let w = axis.dot(&self.angular_velocity)
                    + about_axis / self.axis_inertia(&anchor, &axis);
                self.angular_velocity = axis.into_inner() * w;
                self.linear_velocity = self.angular_velocity.cross(&d);
            }
        }
    }

    /// Applies the impulse `j` at the world point `x`.
    pub fn apply_impulse_at(&mut self, j: &Vector3<f64>, x: &Vector3<f64>) {
        let l = (x - self.position).cross(j);
        self.apply_impulse(j, &l);
    }

    /// One symplectic Euler step of length `dt` under `gravity`: [`RigidBody::update_velocity`]
    /// then [`RigidBody::update_pose`].
    pub fn integrate(&mut self, dt: f64, gravity: &Vector3<f64>) {
        self.update_velocity(dt, gravity);
        self.update_pose(dt);
    }

    /// The velocity half of a step: gravity.
    pub fn update_velocity(&mut self, dt: f64, gravity: &Vector3<f64>) {
        self.apply_impulse(
            &(gravity * (self.mass_properties.mass * dt)),
            &Vector3::zeros(),
        );
    }

    /// The pose half of a step, with the current velocities.
    pub fn update_pose(&mut self, dt: f64) {
        match self.joint {
            Joint::Fixed => {
                self.linear_velocity = Vector3::zeros();
                self.angular_velocity = Vector3::zeros();
            }
            Joint::Free => {
                // The angular momentum is kept, not ω: torque-free motion conserves it exactly
                // (the gyroscopic term is implied by ω = I(t)⁻¹ L).
                let l = self.inertia_world() * self.angular_velocity;
                self.position += self.linear_velocity * dt;
                self.rotation =
                    UnitQuaternion::from_scaled_axis(self.angular_velocity * dt) * self.rotation;
                self.rotation.renormalize();
                self.angular_velocity = self.inverse_inertia_world() * l;
            }
            Joint::Hinge { anchor, axis } => {
                let turn =
                    UnitQuaternion::from_axis_angle(&axis, axis.dot(&self.angular_velocity) * dt);
                self.position = anchor + turn * (self.position - anchor);
                self.rotation = turn * self.rotation;
                self.linear_velocity = self.angular_velocity.cross(&(self.position - anchor));
            }
        }
        self.rotation.renormalize();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_body_conserves_angular_momentum_without_torque() {
        let mut b = RigidBody::new(
            MassProperties::cuboid([0.3, 0.2, 0.1], 500.0),
            UnitQuaternion::identity(),
            Vector3::zeros(),
        );
        b.angular_velocity = Vector3::new(0.1, 2.0, 0.05);
        let l0 = b.angular_momentum(&Vector3::zeros());
        for _ in 0..1000 {
            b.integrate(1e-4, &Vector3::zeros());
        }
        let l1 = b.angular_momentum(&Vector3::zeros());
        assert!((l1 - l0).norm() < 1e-12 * l0.norm(), "{l0} → {l1}");
        // The energy of torque-free rotation stays close too (first order in Δt).
        let e = |b: &RigidBody| {
            b.angular_velocity
                .dot(&(b.inertia_world() * b.angular_velocity))
        };
        let mut c = RigidBody::new(
            b.mass_properties,
            UnitQuaternion::identity(),
            Vector3::zeros(),
        );
        c.angular_velocity = Vector3::new(0.1, 2.0, 0.05);
        assert!((e(&b) - e(&c)).abs() < 1e-2 * e(&c));
    }

    #[test]
    fn hinge_keeps_the_axis_and_the_distance() {
        let mut b = RigidBody::new(
            MassProperties::sphere(0.1, 1000.0),
            UnitQuaternion::identity(),
            Vector3::new(1.0, 0.0, 0.0),
        );
        let axis = Vector3::z_axis();
        b.joint = Joint::Hinge {
            anchor: Vector3::zeros(),
            axis,
        };
        // A pendulum in the x–y plane: gravity along −y.
        let g = Vector3::new(0.0, -9.81, 0.0);
        let mut min_y: f64 = 0.0;
        for _ in 0..2000 {
            b.integrate(1e-3, &g);
            min_y = min_y.min(b.position.y);
            assert!((b.position.norm() - 1.0).abs() < 1e-9);
            assert!(b.position.z.abs() < 1e-12);
            assert!(b.angular_velocity.x.abs() < 1e-12 && b.angular_velocity.y.abs() < 1e-12);
        }
        // It swings down to about −1 (energy: symplectic Euler stays close).
        assert!(min_y < -0.99, "{min_y}");
        // An impulse along the axis does nothing.
        let w = b.angular_velocity;
        b.apply_impulse(&Vector3::new(0.0, 0.0, 5.0), &Vector3::zeros());
        assert!((b.angular_velocity - w).norm() < 1e-12);
    }

    #[test]
    fn impulse_at_a_point_matches_the_effective_mass() {
        let mut b = RigidBody::new(
            MassProperties::cuboid([0.5, 0.25, 0.25], 100.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3),
            Vector3::zeros(),
        );
        let x = Vector3::new(0.4, 0.2, -0.1);
        let n = Vector3::new(0.0, 1.0, 0.0);
        let before = b.velocity_at(&x).dot(&n);
        let k = b.inverse_mass_along(&x, &n);
        b.apply_impulse_at(&(n * 2.0), &x);
        let after = b.velocity_at(&x).dot(&n);
        assert!((after - before - 2.0 * k).abs() < 1e-12);
    }
}
