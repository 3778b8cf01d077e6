//! Serial chain from a Craig (modified) DH table, paper eq. (2) and (3).

use nalgebra::{Isometry3, Matrix3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3};

use crate::limits::JointLimit;

/// One row of a modified-DH table: α_{i-1}, a_{i-1}, d_i and the constant
/// offset added to the joint variable θ_i. SI units (m, rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhRow {
    /// α_{i-1}: twist about x_{i-1} from z_{i-1} to z_i, rad.
    pub alpha_prev: f64,
    /// a_{i-1}: distance along x_{i-1} from z_{i-1} to z_i, m.
    pub a_prev: f64,
    /// d_i: offset along z_i from x_{i-1} to x_i, m.
    pub d: f64,
    /// Constant added to the joint variable to give θ_i, rad.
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
    /// Modified-DH rows, joint 1 (base) first.
    pub rows: [DhRow; N],
    /// Limits of each joint variable θ_i (without the DH offset), rad.
    pub limits: [JointLimit; N],
}

impl<const N: usize> Chain<N> {
    /// A chain from its DH rows (base to wrist) and the limits of each joint variable.
    pub fn new(rows: [DhRow; N], limits: [JointLimit; N]) -> Self {
        Self { rows, limits }
    }

    /// ⁰_N T: the last joint frame (the Wrist) in frame 0 (paper eq. 3).
    pub fn fk(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (row, &qi) in self.rows.iter().zip(q.iter()) {
            let (sa, ca) = row.alpha_prev.sin_cos();
            append_link(&mut r, &mut p, row, sa, ca, qi);
        }
        isometry(&r, &p)
    }

    /// ⁰_i T for i = 1..=N (index i-1 holds frame i).
    pub fn frames(&self, q: &SVector<f64, N>) -> [Isometry3<f64>; N] {
        let mut out = [Isometry3::identity(); N];
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (i, (row, &qi)) in self.rows.iter().zip(q.iter()).enumerate() {
            let (sa, ca) = row.alpha_prev.sin_cos();
            append_link(&mut r, &mut p, row, sa, ca, qi);
            out[i] = isometry(&r, &p);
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

/// Quaternion isometry from an (orthonormal) rotation matrix and a position.
#[inline]
pub(crate) fn isometry(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
    )
}

/// Appends one DH link to (r, p) = ⁰_{i-1}T, giving ⁰_iT.
///
/// With X, Y, Z the columns of ⁰_{i-1}R, the link rotation
/// Rot_x(α)·Rot_z(θ) gives W = cα·Y + sα·Z, then
/// X' = cθ·X + sθ·W, Y' = −sθ·X + cθ·W, Z' = −sα·Y + cα·Z,
/// and the origin moves by a·X + d·Z' (paper eq. 2).
#[inline(always)]
pub(crate) fn append_link(
    r: &mut Matrix3<f64>,
    p: &mut Vector3<f64>,
    row: &DhRow,
    sa: f64,
    ca: f64,
    q: f64,
) {
    let (st, ct) = (q + row.theta_offset).sin_cos();
    let x = r.column(0).into_owned();
    let y = r.column(1).into_owned();
    let z = r.column(2).into_owned();
    let w = y * ca + z * sa;
    let z_new = z * ca - y * sa;
    let x_new = x * ct + w * st;
    let y_new = w * ct - x * st;
    *p += x * row.a_prev + z_new * row.d;
    r.set_column(0, &x_new);
    r.set_column(1, &y_new);
    r.set_column(2, &z_new);
}
