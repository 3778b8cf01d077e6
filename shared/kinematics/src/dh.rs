//! Serial chain from a Craig (modified) DH table, paper eq. (2) and (3).

use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};

use crate::limits::JointLimit;

/// One row of a modified-DH table: α_{i-1}, a_{i-1}, d_i and the constant
/// offset added to the joint variable θ_i. SI units (m, rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhRow {
    pub alpha_prev: f64,
    pub a_prev: f64,
    pub d: f64,
    pub theta_offset: f64,
}

impl DhRow {
    /// ^{i-1}_i T for joint variable `q` (paper eq. 2):
    /// Rot_x(α_{i-1}) · Trans_x(a_{i-1}) · Rot_z(θ_i) · Trans_z(d_i).
    #[inline]
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        let theta = q + self.theta_offset;
        let (sa, ca) = self.alpha_prev.sin_cos();
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha_prev)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta);
        let translation = Translation3::new(self.a_prev, -self.d * sa, self.d * ca);
        Isometry3::from_parts(translation, rotation)
    }
}

/// An n-joint serial chain (n = 6 for the Merlin, 7 for the FreFlex) with the
/// limits of each joint variable. Evaluation never allocates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chain<const N: usize> {
    pub rows: [DhRow; N],
    pub limits: [JointLimit; N],
}

impl<const N: usize> Chain<N> {
    pub fn new(rows: [DhRow; N], limits: [JointLimit; N]) -> Self {
        Self { rows, limits }
    }

    /// ⁰_N T: the last joint frame (the Wrist) in frame 0 (paper eq. 3).
    pub fn fk(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (row, &qi) in self.rows.iter().zip(q.iter()) {
            t *= row.transform(qi);
        }
        t
    }

    /// ⁰_i T for i = 1..=N (index i-1 holds frame i).
    pub fn frames(&self, q: &SVector<f64, N>) -> [Isometry3<f64>; N] {
        let mut out = [Isometry3::identity(); N];
        let mut t = Isometry3::identity();
        for (i, (row, &qi)) in self.rows.iter().zip(q.iter()).enumerate() {
            t *= row.transform(qi);
            out[i] = t;
        }
        out
    }

    /// True when every joint variable lies within its limit.
    pub fn within_limits(&self, q: &SVector<f64, N>) -> bool {
        self.limits
            .iter()
            .zip(q.iter())
            .all(|(l, &qi)| l.contains(qi))
    }
}
