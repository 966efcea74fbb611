//! Plain geometric data shared by asset kinds.

use serde::{Deserialize, Serialize};

/// An axis-aligned box `[min, max]`.
///
/// Stored in binary sections as two `[f64; 3]` elements (min, then max), and in manifests as
/// `{"min": [..], "max": [..]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Aabb {
    /// The box with the given corners.
    pub const fn new(min: [f64; 3], max: [f64; 3]) -> Aabb {
        Aabb { min, max }
    }

    /// `true` when all coordinates are finite and `min < max` on every axis.
    ///
    /// ```
    /// use seam_formats::Aabb;
    /// assert!(Aabb::new([0.0; 3], [1.0; 3]).is_proper());
    /// assert!(!Aabb::new([0.0; 3], [1.0, 0.0, 1.0]).is_proper());
    /// ```
    pub fn is_proper(&self) -> bool {
        (0..3).all(|a| {
            self.min[a].is_finite() && self.max[a].is_finite() && self.min[a] < self.max[a]
        })
    }

    /// Side lengths.
    pub fn extent(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| self.max[a] - self.min[a])
    }

    /// The box enlarged on every side by `fraction` of its side length on that axis
    /// (`0.1` is the thesis' 10 % padding).
    pub fn padded(&self, fraction: f64) -> Aabb {
        let e = self.extent();
        Aabb {
            min: [0, 1, 2].map(|a| self.min[a] - fraction * e[a]),
            max: [0, 1, 2].map(|a| self.max[a] + fraction * e[a]),
        }
    }
}
