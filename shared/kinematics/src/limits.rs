//! Joint limits on the joint variable θ_i (the DH offset is not included).

/// Closed interval `[min, max]` of one joint variable, in rad (or m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimit {
    /// Lower bound, rad (or m).
    pub min: f64,
    /// Upper bound, rad (or m).
    pub max: f64,
}

impl JointLimit {
    /// Builds a limit from two bounds given in either order (the paper's
    /// tables print them as `+56,-230`, `-3,-166`, `18,-28`).
    pub fn from_pair(a: f64, b: f64) -> Self {
        Self {
            min: a.min(b),
            max: a.max(b),
        }
    }

    /// Whether `q` lies within `[min, max]` (bounds included).
    pub fn contains(&self, q: f64) -> bool {
        q >= self.min && q <= self.max
    }

    /// `q` moved to the nearest bound when outside `[min, max]`.
    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.min, self.max)
    }
}
