//! Where fluid particles start: a particle that a scene places inside a boundary's solid is
//! pushed out to the fluid side, never dropped.
//!
//! Each boundary contributes its fluid-side signed distance Φ (positive in the fluid, the
//! function its density map was baked from) and the open interval of Φ that is solid for the
//! fluid: `(−∞, 0)` for a wall or an obstacle, `(−∞, c)` for a dynamic body that keeps a
//! clearance `c`, `(−w − c, c)` for the wall of thickness `w` of a hollow body. A particle at
//! depth `δ` inside an interval is *mirrored* across its nearer end: moved along ∇Φ until Φ lies
//! `δ + margin` beyond it. Mirroring keeps distinct particles distinct (projecting every
//! particle of a normal line onto one point would stack them, and coincident SPH particles
//! exert no force on each other, so they would never separate); the fluid that overlapped the
//! solid then sits, at about twice the rest density, in a layer as thick as the overlap, and the
//! first pressure solves spread it. A particle pushed out of one boundary into another is pushed
//! again, a few rounds at most; after the first round pushes only project to `margin` beyond
//! the surface (mirroring between two walls that touch could go back and forth).
//!
//! ```
//! use nalgebra::Vector3;
//! use seam_bake::fluid_placement::{Phi, SolidInterval, place};
//! // A unit ball as an obstacle: Φ = |x| − 1.
//! let ball = |x: &Vector3<f64>| Some(x.norm() - 1.0);
//! let solid = [(&ball as Phi<'_>, SolidInterval::SOLID)];
//! let x = place(Vector3::new(0.7, 0.0, 0.0), &solid, 0.01, 0.005).unwrap();
//! // Depth 0.3 inside: mirrored to Φ = 0.3 + 0.01 outside, along the same ray.
//! assert!((x.norm() - 1.31).abs() < 1e-6 && x.y.abs() < 1e-9);
//! ```

use nalgebra::Vector3;

/// The fluid-side signed distance of one boundary at a world point; `None` where it is not
/// known (outside a density map's band).
pub type Phi<'a> = &'a (dyn Fn(&Vector3<f64>) -> Option<f64> + Sync);

/// An owned [`Phi`].
pub type BoxedPhi<'a> = Box<dyn Fn(&Vector3<f64>) -> Option<f64> + Sync + 'a>;

/// The open interval `(lo, hi)` of a boundary's fluid-side Φ in which no particle may start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidInterval {
    /// Lower end (`−∞` for a solid without an inner side).
    pub lo: f64,
    /// Upper end (0 at the surface, the clearance for dynamic bodies).
    pub hi: f64,
}

impl SolidInterval {
    /// Φ < 0: a wall, container or obstacle.
    pub const SOLID: SolidInterval = SolidInterval {
        lo: f64::NEG_INFINITY,
        hi: 0.0,
    };

    /// Whether `phi` lies in the interval.
    pub fn contains(&self, phi: f64) -> bool {
        phi > self.lo && phi < self.hi
    }
}

/// Iterations of the projection onto one level set.
const STEPS: usize = 32;
/// Rounds over all boundaries (a particle pushed out of one into another is pushed again).
const ROUNDS: usize = 8;

/// `x` moved out of every boundary's solid interval, each push mirroring the particle's depth
/// across the nearer end of the interval plus `margin` (see the module documentation); `x`
/// itself when it lies in no solid. `h` is the step of the central differences that give ∇Φ
/// (a fraction of the particle radius). `None` when Φ becomes unknown on the way or the
/// particle is still inside a solid after a few rounds (the caller reports it).
pub fn place(
    x: Vector3<f64>,
    boundaries: &[(Phi<'_>, SolidInterval)],
    margin: f64,
    h: f64,
) -> Option<Vector3<f64>> {
    let mut x = x;
    for round in 0..ROUNDS {
        let mut moved = false;
        for &(phi, solid) in boundaries {
            let Some(p) = phi(&x) else { continue };
            if p.is_nan() {
                return None;
            }
            if solid.contains(p) {
                x = push_out(x, phi, solid, p, margin, h, round == 0)?;
                moved = true;
            }
        }
        if !moved {
            return Some(x);
        }
    }
    None
}

/// One boundary's push: from `x` with Φ(x) = `p` inside `solid` to `margin` beyond the nearer
/// end of the interval, plus the depth when `mirror`.
fn push_out(
    mut x: Vector3<f64>,
    phi: Phi<'_>,
    solid: SolidInterval,
    p: f64,
    margin: f64,
    h: f64,
    mirror: bool,
) -> Option<Vector3<f64>> {
    let up = solid.hi - p <= p - solid.lo;
    let depth = if up { solid.hi - p } else { p - solid.lo };
    let beyond = margin + if mirror { depth } else { 0.0 };
    let target = if up {
        solid.hi + beyond
    } else {
        solid.lo - beyond
    };
    let tolerance = 0.05 * margin;
    let mut p = p;
    for _ in 0..STEPS {
        let reached = if up {
            p >= target - tolerance
        } else {
            p <= target + tolerance
        };
        if reached {
            return Some(x);
        }
        let g = gradient(phi, &x, h)?;
        let norm = g.norm();
        // On the medial axis the central difference may vanish: any direction leaves it.
        let n = if norm.is_finite() && norm > 1e-9 {
            g / norm
        } else {
            Vector3::y()
        };
        // Φ is a distance: a step along its unit gradient changes it by the step's length.
        x += n * (target - p);
        p = phi(&x)?;
        if !p.is_finite() {
            return None;
        }
    }
    (!solid.contains(p)).then_some(x)
}

/// Central differences of `phi` at `x` with step `h`.
fn gradient(phi: Phi<'_>, x: &Vector3<f64>, h: f64) -> Option<Vector3<f64>> {
    let mut g = Vector3::zeros();
    for a in 0..3 {
        let mut e = Vector3::zeros();
        e[a] = h;
        g[a] = (phi(&(x + e))? - phi(&(x - e))?) / (2.0 * h);
    }
    Some(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(x: &Vector3<f64>) -> Option<f64> {
        // The fluid-side distance of a closed box container [-1, 1]³ (fluid inside).
        let q = x.map(f64::abs) - Vector3::repeat(1.0);
        let outside = q.map(|v| v.max(0.0)).norm();
        let inside = q.max().min(0.0);
        Some(-(outside + inside))
    }

    #[test]
    fn particles_outside_every_solid_stay_where_they_are() {
        let ball = |x: &Vector3<f64>| Some(x.norm() - 0.5);
        let b = [(&ball as Phi<'_>, SolidInterval::SOLID)];
        let x = Vector3::new(0.6, 0.1, -0.2);
        assert_eq!(place(x, &b, 0.01, 0.005), Some(x));
    }

    #[test]
    fn a_column_of_particles_inside_a_ball_lands_on_distinct_mirrored_levels() {
        // Particles at depths 0.05, 0.15, …, 0.45 along one ray come out at 0.06, 0.16, …:
        // distinct, in the same order, none on another.
        let ball = |x: &Vector3<f64>| Some(x.norm() - 0.5);
        let b = [(&ball as Phi<'_>, SolidInterval::SOLID)];
        let dir = Vector3::new(1.0, 2.0, -0.5).normalize();
        let mut last = 0.0;
        for k in 0..5 {
            let depth = 0.05 + 0.1 * f64::from(k);
            let x = place(dir * (0.5 - depth), &b, 0.01, 0.002).unwrap();
            let out = x.norm() - 0.5;
            assert!(
                (out - (depth + 0.01)).abs() < 1e-3,
                "depth {depth}: Φ {out}"
            );
            assert!((x.normalize() - dir).norm() < 5e-3, "left its ray: {x:?}");
            assert!(out > last);
            last = out;
        }
    }

    #[test]
    fn the_centre_of_a_ball_is_pushed_out_too() {
        // ∇Φ vanishes at the centre (central differences of |x| are 0 there).
        let ball = |x: &Vector3<f64>| Some(x.norm() - 0.5);
        let b = [(&ball as Phi<'_>, SolidInterval::SOLID)];
        let x = place(Vector3::zeros(), &b, 0.01, 0.002).unwrap();
        assert!((x.norm() - 1.01).abs() < 1e-3, "{x:?}");
    }

    #[test]
    fn particles_outside_a_container_come_in_and_out_of_an_obstacle_inside_it() {
        // Outside the box container (Φ < 0 for the fluid) the particle is mirrored in; an
        // obstacle ball at the wall catches the mirrored particle, which is pushed again.
        let ball = |x: &Vector3<f64>| Some((x - Vector3::new(0.9, 0.0, 0.0)).norm() - 0.3);
        let b = [
            (&boxed as Phi<'_>, SolidInterval::SOLID),
            (&ball as Phi<'_>, SolidInterval::SOLID),
        ];
        let x = place(Vector3::new(1.05, 0.1, 0.0), &b, 0.01, 0.002).unwrap();
        assert!(boxed(&x).unwrap() > 0.0 && ball(&x).unwrap() > 0.0, "{x:?}");
        let y = place(Vector3::new(0.2, 1.2, 0.3), &b, 0.01, 0.002).unwrap();
        assert!((boxed(&y).unwrap() - 0.21).abs() < 1e-3, "{y:?}");
    }

    #[test]
    fn a_hollow_wall_sends_particles_to_its_nearer_side() {
        // A spherical shell of inner radius 0.5 (Φ = 0.5 − |x| inside, fluid inside) with a
        // wall 0.1 thick and clearance 0.02: solid for Φ in (−0.12, 0.02).
        let shell = |x: &Vector3<f64>| Some(0.5 - x.norm());
        let solid = SolidInterval {
            lo: -0.12,
            hi: 0.02,
        };
        let b = [(&shell as Phi<'_>, solid)];
        let inner = place(Vector3::new(0.49, 0.0, 0.0), &b, 0.01, 0.002).unwrap();
        assert!((shell(&inner).unwrap() - (0.02 + 0.01 + 0.01)).abs() < 1e-3);
        let outer = place(Vector3::new(0.0, 0.61, 0.0), &b, 0.01, 0.002).unwrap();
        assert!((shell(&outer).unwrap() + (0.12 + 0.01 + 0.01)).abs() < 1e-3);
    }

    #[test]
    fn an_unknown_distance_gives_none() {
        let band = |x: &Vector3<f64>| (x.norm() > 0.45).then(|| x.norm() - 0.5);
        let b = [(&band as Phi<'_>, SolidInterval::SOLID)];
        // Inside the band: pushed; the centre is culled (no Φ) and is not seen as inside.
        assert!(place(Vector3::new(0.48, 0.0, 0.0), &b, 0.01, 0.002).is_some());
        let nan = |_: &Vector3<f64>| Some(f64::NAN);
        let b = [(&nan as Phi<'_>, SolidInterval::SOLID)];
        assert_eq!(place(Vector3::zeros(), &b, 0.01, 0.002), None);
    }
}
