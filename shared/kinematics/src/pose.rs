//! Pose differences and twist / wrench transforms between frames.
//!
//! Conventions (all SI, 6-vectors stacked linear part first):
//! - twist  V = [v; ω]: v is the velocity of the *reference point*, ω the
//!   angular velocity of the body, both in the axes of the frame named;
//! - wrench F = [f; n]: force and the moment *about the reference point*.
//!   The transforms preserve whatever sense the caller uses (force exerted on
//!   or by the body); they never flip a sign.
//!
//! `a_from_b` = ᴬ_B T (the pose of frame B in frame A, `b_in_a` in the arm
//! files): it maps B coordinates to A coordinates. The power Fᵀ·V of a wrench
//! acting on a moving body is the same whichever frame both are given in.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, UnitQuaternion, Vector3, Vector6};

/// Rotation vector (axis · angle, |angle| ≤ π) of a rotation.
pub fn rotation_vector(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    r.scaled_axis()
}

/// Rotation vector of a rotation matrix (robust near 0 and π: goes through
/// the quaternion).
pub fn rotation_vector_of_matrix(r: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)).scaled_axis()
}

/// Pose difference `commanded` − `actual`, both poses given in the same
/// reference frame, result expressed in that frame (the paper's pose error):
/// `[p_cmd − p_act; rotvec(R_cmd · R_actᵀ)]`.
///
/// The orientation part is the rotation that carries the actual orientation
/// onto the commanded one, as axis·angle in the reference axes — never a
/// difference of Euler angles. For small errors it equals ω·dt that would
/// close the error.
pub fn pose_difference(commanded: &Isometry3<f64>, actual: &Isometry3<f64>) -> Vector6<f64> {
    let dp = commanded.translation.vector - actual.translation.vector;
    let dr = rotation_vector(&(commanded.rotation * actual.rotation.inverse()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Applies a pose difference `delta` (as returned by [`pose_difference`]) to
/// `actual`: translation added, rotation exp(δθ) pre-multiplied. Inverse of
/// [`pose_difference`] for |δθ| < π.
pub fn apply_pose_difference(actual: &Isometry3<f64>, delta: &Vector6<f64>) -> Isometry3<f64> {
    let dp = delta.fixed_rows::<3>(0).into_owned();
    let dr = UnitQuaternion::from_scaled_axis(delta.fixed_rows::<3>(3).into_owned());
    Isometry3::from_parts(
        (actual.translation.vector + dp).into(),
        dr * actual.rotation,
    )
}

/// The skew matrix \[p\]× with \[p\]× v = p × v.
pub fn skew(p: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0)
}

/// 6×6 twist transform ᴬX_B: ᴬV = ᴬX_B · ᴮV, with V about each frame's origin.
/// ᴬX_B = [R, \[p\]×R; 0, R] for ᴬ_B T = (R, p).
pub fn twist_transform(a_from_b: &Isometry3<f64>) -> Matrix6<f64> {
    let r = a_from_b.rotation.to_rotation_matrix().into_inner();
    let pr = skew(&a_from_b.translation.vector) * r;
    let mut x = Matrix6::zeros();
    x.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    x.fixed_view_mut::<3, 3>(0, 3).copy_from(&pr);
    x.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    x
}

/// 6×6 wrench transform ᴬX*_B: ᴬF = ᴬX*_B · ᴮF, with moments about each
/// frame's origin. ᴬX*_B = [R, 0; \[p\]×R, R] = (ᴬX_B)⁻ᵀ.
pub fn wrench_transform(a_from_b: &Isometry3<f64>) -> Matrix6<f64> {
    let r = a_from_b.rotation.to_rotation_matrix().into_inner();
    let pr = skew(&a_from_b.translation.vector) * r;
    let mut x = Matrix6::zeros();
    x.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    x.fixed_view_mut::<3, 3>(3, 0).copy_from(&pr);
    x.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    x
}

fn split(v: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        v.fixed_rows::<3>(0).into_owned(),
        v.fixed_rows::<3>(3).into_owned(),
    )
}

fn join(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// ᴮV (about B's origin, B axes) → ᴬV (about A's origin, A axes):
/// ω_A = R ω_B, v_A = R v_B + p × ω_A.
pub fn transform_twist(a_from_b: &Isometry3<f64>, twist_b: &Vector6<f64>) -> Vector6<f64> {
    let (v, w) = split(twist_b);
    let w_a = a_from_b.rotation * w;
    let v_a = a_from_b.rotation * v + a_from_b.translation.vector.cross(&w_a);
    join(&v_a, &w_a)
}

/// ᴮF (about B's origin, B axes) → ᴬF (about A's origin, A axes):
/// f_A = R f_B, n_A = R n_B + p × f_A.
pub fn transform_wrench(a_from_b: &Isometry3<f64>, wrench_b: &Vector6<f64>) -> Vector6<f64> {
    let (f, n) = split(wrench_b);
    let f_a = a_from_b.rotation * f;
    let n_a = a_from_b.rotation * n + a_from_b.translation.vector.cross(&f_a);
    join(&f_a, &n_a)
}

/// Re-expresses a twist or a wrench in other axes without moving its
/// reference point: both halves rotated by `r` (ᴬ_B R).
pub fn rotate_6(r: &UnitQuaternion<f64>, v: &Vector6<f64>) -> Vector6<f64> {
    let (a, b) = split(v);
    join(&(r * a), &(r * b))
}

/// Moves a twist's reference point by `offset` (new point − old point, same
/// axes as the twist): v' = v + ω × offset, ω unchanged.
pub fn shift_twist(twist: &Vector6<f64>, offset: &Vector3<f64>) -> Vector6<f64> {
    let (v, w) = split(twist);
    join(&(v + w.cross(offset)), &w)
}

/// Moves a wrench's reference point by `offset` (new point − old point, same
/// axes): n' = n − offset × f, f unchanged.
pub fn shift_wrench(wrench: &Vector6<f64>, offset: &Vector3<f64>) -> Vector6<f64> {
    let (f, n) = split(wrench);
    join(&f, &(n - offset.cross(&f)))
}

/// Moves the point of interest of a Jacobian by `offset` (new point − old
/// point, in the Jacobian's axes): each column is shifted as a twist.
pub fn shift_jacobian<const N: usize>(
    j: &SMatrix<f64, 6, N>,
    offset: &Vector3<f64>,
) -> SMatrix<f64, 6, N> {
    let mut out = *j;
    for c in 0..N {
        let w = j.fixed_view::<3, 1>(3, c).into_owned();
        let v = j.fixed_view::<3, 1>(0, c) + w.cross(offset);
        out.fixed_view_mut::<3, 1>(0, c).copy_from(&v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn frame() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.7),
            UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
        )
    }

    #[test]
    fn pose_difference_round_trips_and_is_not_euler_subtraction() {
        let act = frame();
        let delta = Vector6::new(0.01, -0.02, 0.03, 0.2, -0.4, 0.1);
        let cmd = apply_pose_difference(&act, &delta);
        let back = pose_difference(&cmd, &act);
        assert!((back - delta).amax() < 1e-12, "{back}");
        // Same orientation → zero rotation part, whatever the Euler branch.
        assert!(pose_difference(&act, &act).amax() < 1e-15);
    }

    #[test]
    fn wrench_transform_is_inverse_transpose_of_twist_transform() {
        let t = frame();
        let x = twist_transform(&t);
        let xs = wrench_transform(&t);
        let prod = xs.transpose() * x;
        assert!((prod - Matrix6::identity()).amax() < 1e-12);
        // The inverse pose gives the inverse twist transform.
        let xi = twist_transform(&t.inverse());
        assert!((xi * x - Matrix6::identity()).amax() < 1e-12);
    }

    #[test]
    fn functions_match_matrices_and_power_is_frame_independent() {
        let t = frame();
        let v_b = Vector6::new(0.1, 0.5, -0.3, 0.7, -0.2, 0.4);
        let f_b = Vector6::new(3.0, -1.0, 2.0, 0.5, 0.25, -0.75);
        let v_a = transform_twist(&t, &v_b);
        let f_a = transform_wrench(&t, &f_b);
        assert!((v_a - twist_transform(&t) * v_b).amax() < 1e-12);
        assert!((f_a - wrench_transform(&t) * f_b).amax() < 1e-12);
        assert!((f_a.dot(&v_a) - f_b.dot(&v_b)).abs() < 1e-12);
    }

    #[test]
    fn shifting_the_reference_point_matches_rigid_body_velocity() {
        // A body spinning about z through the origin: a point at (1, 0, 0)
        // moves along +y.
        let spin = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 2.0);
        let at_x = shift_twist(&spin, &Vector3::new(1.0, 0.0, 0.0));
        assert!((at_x - Vector6::new(0.0, 2.0, 0.0, 0.0, 0.0, 2.0)).amax() < 1e-15);
        // A force +y applied at the origin has moment −z about (1, 0, 0).
        let push = Vector6::new(0.0, 3.0, 0.0, 0.0, 0.0, 0.0);
        let about_x = shift_wrench(&push, &Vector3::new(1.0, 0.0, 0.0));
        assert!((about_x - Vector6::new(0.0, 3.0, 0.0, 0.0, 0.0, -3.0)).amax() < 1e-15);
        // Power conserved when both are shifted to the same point.
        let v = Vector6::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6);
        let f = Vector6::new(1.0, -2.0, 3.0, -0.5, 0.5, 1.5);
        let r = Vector3::new(0.3, -0.7, 0.2);
        let p0 = f.dot(&v);
        let p1 = shift_wrench(&f, &r).dot(&shift_twist(&v, &r));
        assert!((p0 - p1).abs() < 1e-12);
    }

    #[test]
    fn transform_equals_rotate_then_shift() {
        let t = frame();
        let v_b = Vector6::new(0.1, 0.5, -0.3, 0.7, -0.2, 0.4);
        // About B's origin in A axes, then moved to A's origin (offset −p).
        let rotated = rotate_6(&t.rotation, &v_b);
        let shifted = shift_twist(&rotated, &(-t.translation.vector));
        assert!((shifted - transform_twist(&t, &v_b)).amax() < 1e-12);
    }

    #[test]
    fn rotation_vector_near_pi() {
        let axis = Vector3::new(1.0, 2.0, -2.0).normalize();
        let angle = std::f64::consts::PI - 1e-9;
        let q = UnitQuaternion::from_scaled_axis(axis * angle);
        let rv = rotation_vector_of_matrix(q.to_rotation_matrix().matrix());
        assert!((rv.norm() - angle).abs() < 1e-8);
        assert!((rv.normalize() - axis).norm() < 1e-7);
    }
}
