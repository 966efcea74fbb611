//! Prescribed rigid motion through keyframes: an animated boundary (a wave paddle, a piston,
//! a stirrer) whose pose is given at times and interpolated between them.
//!
//! Between consecutive keyframes `k` and `k + 1` the motion is a screw at constant velocity:
//! the origin moves on the straight line, `x(t) = x_k + v (t − t_k)` with
//! `v = (x_{k+1} − x_k) / (t_{k+1} − t_k)`, and the orientation turns at the constant
//! world-frame angular velocity `ω = log(q_{k+1} q_k⁻¹) / (t_{k+1} − t_k)`, that is
//! `q(t) = exp(ω (t − t_k)) q_k` (spherical linear interpolation, the shorter way round: give
//! keyframes less than half a turn apart). This is exactly the motion the solver extrapolates
//! within a step from a boundary's pose and velocities ([`crate::dfsph::Boundary::pose_after`]),
//! so a step inside one segment follows the track exactly.
//!
//! A track that does not repeat rests at the first pose before the first keyframe and at the
//! last one after it. A repeating track starts at time 0, ends on its first pose (a closed
//! loop, checked) and wraps every time, negative ones too, modulo the last keyframe's time.

use nalgebra::{UnitQuaternion, Vector3};

/// One pose of a keyframed boundary: where the map's origin is and how the map is turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keyframe {
    /// Time (s).
    pub time: f64,
    /// Position of the map's origin (world).
    pub translation: Vector3<f64>,
    /// Orientation of the map's frame (world).
    pub rotation: UnitQuaternion<f64>,
}

/// Why a track was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KeyframeError {
    /// No keyframes.
    #[error("a keyframe track needs at least one keyframe")]
    Empty,
    /// A time or position that is not finite, or times that do not increase.
    #[error("keyframe {index}: {problem}")]
    Invalid {
        /// The keyframe.
        index: usize,
        /// What is wrong.
        problem: &'static str,
    },
    /// A repeating track must start at time 0, last a positive time and end where it starts.
    #[error(
        "a repeating track needs a first keyframe at time 0 and a later last one with the \
         first one's pose (a closed loop)"
    )]
    BadLoop,
}

/// Linear velocity of the origin and world angular velocity.
type Velocities = (Vector3<f64>, Vector3<f64>);

/// A validated keyframe track.
///
/// ```
/// use nalgebra::{UnitQuaternion, Vector3};
/// use seam_runtime::keyframes::{Keyframe, KeyframeTrack};
/// let at = |time: f64, x: f64| Keyframe {
///     time,
///     translation: Vector3::new(x, 0.0, 0.0),
///     rotation: UnitQuaternion::identity(),
/// };
/// // A paddle pushed 0.2 m forward in half a second and back, over and over.
/// let track = KeyframeTrack::new(vec![at(0.0, 0.0), at(0.5, 0.2), at(1.0, 0.0)], true)?;
/// let (_, x) = track.pose(1.25);
/// assert!((x.x - 0.1).abs() < 1e-12);
/// let (v, _) = track.velocity(1.25);
/// assert!((v.x - 0.4).abs() < 1e-12);
/// # Ok::<(), seam_runtime::keyframes::KeyframeError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeTrack {
    keys: Vec<Keyframe>,
    repeat: bool,
}

impl KeyframeTrack {
    /// The track through `keys` (times strictly increasing, everything finite); `repeat`
    /// loops it (at least two keyframes, the first at time 0, the last on the first's pose).
    pub fn new(keys: Vec<Keyframe>, repeat: bool) -> Result<KeyframeTrack, KeyframeError> {
        if keys.is_empty() {
            return Err(KeyframeError::Empty);
        }
        let mut last = f64::NEG_INFINITY;
        for (index, k) in keys.iter().enumerate() {
            let invalid = |problem| Err(KeyframeError::Invalid { index, problem });
            if !k.time.is_finite() {
                return invalid("the time is not finite");
            }
            if k.time <= last {
                return invalid("the times do not increase");
            }
            if !k.translation.iter().all(|v| v.is_finite())
                || !k.rotation.coords.iter().all(|v| v.is_finite())
            {
                return invalid("the pose is not finite");
            }
            last = k.time;
        }
        if repeat {
            let (first, last) = (&keys[0], &keys[keys.len() - 1]);
            let closed = (last.translation - first.translation).norm()
                <= 1e-9 * (1.0 + first.translation.norm())
                && last.rotation.angle_to(&first.rotation) <= 1e-9;
            if keys.len() < 2 || first.time != 0.0 || !closed {
                return Err(KeyframeError::BadLoop);
            }
        }
        Ok(KeyframeTrack { keys, repeat })
    }

    /// The keyframes.
    pub fn keys(&self) -> &[Keyframe] {
        &self.keys
    }

    /// Whether the track loops.
    pub fn repeats(&self) -> bool {
        self.repeat
    }

    /// The segment at time `t`: its start keyframe, the time since it, and its velocities;
    /// `None` for the velocities where the boundary rests (before the first keyframe, after
    /// the last one of a track that does not loop).
    fn segment(&self, t: f64) -> (&Keyframe, f64, Option<Velocities>) {
        let keys = &self.keys;
        let first = &keys[0];
        let last = &keys[keys.len() - 1];
        let t = if self.repeat {
            t.rem_euclid(last.time)
        } else {
            t
        };
        // NaN times rest at the first pose.
        if t.is_nan() || t < first.time {
            return (first, 0.0, None);
        }
        if t >= last.time {
            return (last, 0.0, None);
        }
        // The last keyframe at or before t.
        let k = keys.partition_point(|key| key.time <= t) - 1;
        let (a, b) = (&keys[k], &keys[k + 1]);
        let span = b.time - a.time;
        let v = (b.translation - a.translation) / span;
        let omega = (b.rotation * a.rotation.inverse()).scaled_axis() / span;
        (a, t - a.time, Some((v, omega)))
    }

    /// The pose `(rotation, translation)` at time `t`.
    pub fn pose(&self, t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        match self.segment(t) {
            (key, s, Some((v, omega))) => (
                UnitQuaternion::from_scaled_axis(omega * s) * key.rotation,
                key.translation + v * s,
            ),
            (key, _, None) => (key.rotation, key.translation),
        }
    }

    /// The velocities `(linear velocity of the origin, world angular velocity)` at time `t`:
    /// those of the segment that starts at or before `t`.
    pub fn velocity(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.segment(t)
            .2
            .unwrap_or((Vector3::zeros(), Vector3::zeros()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Unit;

    fn key(time: f64, x: [f64; 3], angle: f64) -> Keyframe {
        Keyframe {
            time,
            translation: Vector3::from(x),
            rotation: UnitQuaternion::from_axis_angle(
                &Unit::new_normalize(Vector3::new(0.3, 1.0, -0.2)),
                angle,
            ),
        }
    }

    #[test]
    fn poses_hit_the_keyframes_and_interpolate_between_them() {
        let keys = vec![
            key(0.5, [0.0, 0.0, 0.0], 0.0),
            key(1.5, [1.0, 2.0, -1.0], 1.0),
            key(2.0, [1.0, 0.0, 0.0], -0.5),
        ];
        let track = KeyframeTrack::new(keys.clone(), false).unwrap();
        for k in &keys {
            let (q, x) = track.pose(k.time);
            assert!((x - k.translation).norm() < 1e-12);
            assert!(q.angle_to(&k.rotation) < 1e-12);
        }
        // Halfway: the midpoint and half the relative turn (slerp).
        let (q, x) = track.pose(1.0);
        assert!((x - Vector3::new(0.5, 1.0, -0.5)).norm() < 1e-12);
        assert!(q.angle_to(&keys[0].rotation.slerp(&keys[1].rotation, 0.5)) < 1e-12);
        // Resting before and after.
        assert_eq!(track.pose(-3.0), (keys[0].rotation, keys[0].translation));
        assert_eq!(track.pose(9.0), (keys[2].rotation, keys[2].translation));
        assert_eq!(track.velocity(9.0), (Vector3::zeros(), Vector3::zeros()));
        assert_eq!(
            track.pose(f64::NAN),
            (keys[0].rotation, keys[0].translation)
        );
    }

    #[test]
    fn velocities_are_the_derivatives_of_the_poses() {
        let track = KeyframeTrack::new(
            vec![
                key(0.0, [0.0, 0.0, 0.0], 0.0),
                key(1.0, [0.4, -0.2, 0.1], 0.8),
                key(3.0, [0.0, 0.3, 0.0], -0.4),
            ],
            false,
        )
        .unwrap();
        let h = 1e-6;
        for t in [0.2, 0.7, 1.3, 2.9] {
            let (v, omega) = track.velocity(t);
            let ((q0, x0), (q1, x1)) = (track.pose(t - h), track.pose(t + h));
            assert!(((x1 - x0) / (2.0 * h) - v).norm() < 1e-8, "v at {t}");
            let turn = (q1 * q0.inverse()).scaled_axis() / (2.0 * h);
            assert!((turn - omega).norm() < 1e-6, "ω at {t}");
            // One step of the solver's extrapolation stays on the track within a segment.
            let (q, x) = track.pose(t);
            let dt = 0.05;
            let (qe, xe) = (UnitQuaternion::from_scaled_axis(omega * dt) * q, x + v * dt);
            let (qt, xt) = track.pose(t + dt);
            assert!(
                (xe - xt).norm() < 1e-12 && qe.angle_to(&qt) < 1e-12,
                "at {t}"
            );
        }
    }

    #[test]
    fn repeating_tracks_wrap_and_bad_tracks_are_refused() {
        let keys = vec![
            key(0.0, [0.0, 0.0, 0.0], 0.0),
            key(0.5, [0.2, 0.0, 0.0], 0.3),
            key(1.0, [0.0, 0.0, 0.0], 0.0),
        ];
        let track = KeyframeTrack::new(keys.clone(), true).unwrap();
        for t in [0.1, 0.6, 0.99] {
            let (q, x) = track.pose(t);
            let (qr, xr) = track.pose(t + 3.0);
            assert!((x - xr).norm() < 1e-12 && q.angle_to(&qr) < 1e-12);
        }
        assert_eq!(
            KeyframeTrack::new(Vec::new(), false),
            Err(KeyframeError::Empty)
        );
        let mut late = keys.clone();
        late[0].time = 0.1;
        assert_eq!(KeyframeTrack::new(late, true), Err(KeyframeError::BadLoop));
        let mut open = keys.clone();
        open[2].translation.x = 0.01;
        assert_eq!(
            KeyframeTrack::new(open.clone(), true),
            Err(KeyframeError::BadLoop)
        );
        assert!(KeyframeTrack::new(open, false).is_ok());
        let mut unordered = keys.clone();
        unordered[2].time = 0.5;
        assert!(matches!(
            KeyframeTrack::new(unordered, false),
            Err(KeyframeError::Invalid { index: 2, .. })
        ));
        let mut nan = keys;
        nan[1].translation.y = f64::NAN;
        assert!(matches!(
            KeyframeTrack::new(nan, false),
            Err(KeyframeError::Invalid { index: 1, .. })
        ));
    }
}
