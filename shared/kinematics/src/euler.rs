//! Z-Y-X Euler angles in Craig's convention: R = Rz(α) · Ry(β) · Rx(γ).
//!
//! The paper writes a pose as {x y z γ β α} (eq. 1), so every angle triple in
//! this crate is stored in that order: `[γ, β, α]` — index 0 is the rotation
//! about x (applied first, innermost), index 2 the rotation about z.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// Below this value of cos β the angles α and γ are not separable (gimbal
/// lock); Craig's rule then sets α = 0.
const GIMBAL_COS_BETA: f64 = 1e-10;

/// Rotation from Z-Y-X Euler angles `[γ, β, α]` (rad): Rz(α)·Ry(β)·Rx(γ).
pub fn rotation_from_euler_zyx(gba: &Vector3<f64>) -> Rotation3<f64> {
    let (sg, cg) = gba[0].sin_cos();
    let (sb, cb) = gba[1].sin_cos();
    let (sa, ca) = gba[2].sin_cos();
    #[rustfmt::skip]
    let m = Matrix3::new(
        ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg,
        sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg,
        -sb,     cb * sg,                cb * cg,
    );
    Rotation3::from_matrix_unchecked(m)
}

/// Z-Y-X Euler angles `[γ, β, α]` (rad) of a rotation, β ∈ [−π/2, π/2].
///
/// At gimbal lock (β = ±90°) Craig's rule applies: α = 0 and γ is solved
/// from the remaining elements, γ = ±atan2(r12, r22).
pub fn euler_zyx_from_rotation(r: &Rotation3<f64>) -> Vector3<f64> {
    euler_zyx_from_matrix(r.matrix())
}

/// As [`euler_zyx_from_rotation`], from a (proper orthonormal) 3×3 matrix.
pub fn euler_zyx_from_matrix(m: &Matrix3<f64>) -> Vector3<f64> {
    let cb = m[(0, 0)].hypot(m[(1, 0)]);
    let beta = (-m[(2, 0)]).atan2(cb);
    if cb > GIMBAL_COS_BETA {
        let alpha = m[(1, 0)].atan2(m[(0, 0)]);
        let gamma = m[(2, 1)].atan2(m[(2, 2)]);
        Vector3::new(gamma, beta, alpha)
    } else if m[(2, 0)] < 0.0 {
        // β = +90°: r12 = sin γ, r22 = cos γ.
        Vector3::new(m[(0, 1)].atan2(m[(1, 1)]), std::f64::consts::FRAC_PI_2, 0.0)
    } else {
        // β = −90°: r12 = −sin γ, r22 = cos γ.
        Vector3::new(
            (-m[(0, 1)]).atan2(m[(1, 1)]),
            -std::f64::consts::FRAC_PI_2,
            0.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn elementary(gba: &Vector3<f64>) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), gba[2])
            * Rotation3::from_axis_angle(&Vector3::y_axis(), gba[1])
            * Rotation3::from_axis_angle(&Vector3::x_axis(), gba[0])
    }

    #[test]
    fn matches_product_of_elementary_rotations() {
        let gba = Vector3::new(0.3, -0.7, 2.1);
        let diff = rotation_from_euler_zyx(&gba).matrix() - elementary(&gba).matrix();
        assert!(diff.norm() < 1e-14, "{diff}");
    }

    #[test]
    fn round_trip_away_from_gimbal_lock() {
        let mut worst: f64 = 0.0;
        for i in 0..50 {
            for j in 0..20 {
                let g = -3.0 + 6.0 * i as f64 / 49.0;
                let b = -1.5 + 3.0 * j as f64 / 19.0;
                let a = 2.9 - 0.11 * i as f64;
                let gba = Vector3::new(g, b, a);
                let back = euler_zyx_from_rotation(&rotation_from_euler_zyx(&gba));
                worst = worst.max((back - gba).amax());
            }
        }
        assert!(worst < 1e-12, "worst angle error {worst}");
    }

    #[test]
    fn gimbal_lock_plus_90_sets_alpha_zero() {
        // Rz(α)·Ry(90°)·Rx(γ) depends only on γ − α: the rule returns α = 0,
        // γ = γ − α, which must reproduce the same rotation.
        let r = rotation_from_euler_zyx(&Vector3::new(0.9, FRAC_PI_2, 0.4));
        let e = euler_zyx_from_rotation(&r);
        assert_eq!(e[2], 0.0);
        assert!((e[1] - FRAC_PI_2).abs() < 1e-15);
        assert!((e[0] - 0.5).abs() < 1e-12, "{e}");
        let back = rotation_from_euler_zyx(&e);
        assert!((back.matrix() - r.matrix()).norm() < 1e-12);
    }

    #[test]
    fn gimbal_lock_minus_90_sets_alpha_zero() {
        // Rz(α)·Ry(−90°)·Rx(γ) depends only on γ + α.
        let r = rotation_from_euler_zyx(&Vector3::new(0.9, -FRAC_PI_2, 0.4));
        let e = euler_zyx_from_rotation(&r);
        assert_eq!(e[2], 0.0);
        assert!((e[1] + FRAC_PI_2).abs() < 1e-15);
        assert!((e[0] - 1.3).abs() < 1e-12, "{e}");
        let back = rotation_from_euler_zyx(&e);
        assert!((back.matrix() - r.matrix()).norm() < 1e-12);
    }
}
