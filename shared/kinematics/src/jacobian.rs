//! Geometric Jacobian (paper eq. 5) fused with forward kinematics.
//!
//! Column i of ᵏJ is the velocity of the point of interest due to joint rate
//! i alone: linear part ᵏz_i × (ᵏp − ᵏo_i), angular part ᵏz_i, where z_i and
//! o_i are the axis and origin of joint frame i. Rows are
//! vx vy vz ωx ωy ωz; linear rows are in m/rad (SI chains).
//!
//! Everything is computed with rotation matrices on the stack: one forward
//! pass builds every joint frame, then the columns follow. No heap.

use nalgebra::{
    Isometry3, IsometryMatrix3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector3,
};

use crate::dh::{Chain, append_link};

/// 6×N geometric Jacobian, rows vx vy vz ωx ωy ωz.
pub type Jacobian<const N: usize> = SMatrix<f64, 6, N>;

/// Result of one fused FK + Jacobian evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FkJacobian<const N: usize> {
    /// ⁰R of the frame of interest (the Wrist, or the tool frame given).
    pub rotation: Matrix3<f64>,
    /// ⁰P of the frame of interest's origin.
    pub position: Vector3<f64>,
    /// ⁰J of that origin (expressed in frame 0).
    pub jacobian: Jacobian<N>,
}

impl<const N: usize> FkJacobian<N> {
    /// The pose ⁰T of the frame of interest as a quaternion isometry.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rotation)),
        )
    }

    /// The pose ⁰T as a rotation-matrix isometry (no conversion cost).
    pub fn pose_matrix(&self) -> IsometryMatrix3<f64> {
        IsometryMatrix3::from_parts(
            Translation3::from(self.position),
            Rotation3::from_matrix_unchecked(self.rotation),
        )
    }

    /// The pose ᵏT and the Jacobian ᵏJ of the frame of interest in a frame
    /// k fixed relative to frame 0, given ᵏ₀R and ᵏP₀ (k does not move, so
    /// the point's velocity needs no shift): the slave's MRF in its CRF, the
    /// master's grip in World.
    #[inline]
    pub fn in_fixed_frame(
        &self,
        k_from_0_rotation: &Matrix3<f64>,
        k_from_0_translation: &Vector3<f64>,
    ) -> (Isometry3<f64>, Jacobian<N>) {
        let pose = crate::dh::isometry(
            &(k_from_0_rotation * self.rotation),
            &(k_from_0_rotation * self.position + k_from_0_translation),
        );
        (pose, rotate_jacobian(k_from_0_rotation, &self.jacobian))
    }

    /// The Jacobian expressed in the frame of interest itself
    /// (e.g. ᵂJ for the Wrist): diag(⁰Rᵀ, ⁰Rᵀ)·⁰J.
    pub fn jacobian_in_own_frame(&self) -> Jacobian<N> {
        rotate_jacobian(&self.rotation.transpose(), &self.jacobian)
    }
}

/// ᵏJ = diag(ᵏ₀R, ᵏ₀R) · ⁰J: re-expresses a Jacobian in frame k, given the
/// rotation `k_from_0` = ᵏ₀R (frame-0 vectors to frame-k vectors).
/// The point of interest does not change (use [`crate::pose`] to move it).
pub fn rotate_jacobian<const N: usize>(k_from_0: &Matrix3<f64>, j: &Jacobian<N>) -> Jacobian<N> {
    let mut out = Jacobian::<N>::zeros();
    for c in 0..N {
        let v = k_from_0 * j.fixed_view::<3, 1>(0, c);
        let w = k_from_0 * j.fixed_view::<3, 1>(3, c);
        out.fixed_view_mut::<3, 1>(0, c).copy_from(&v);
        out.fixed_view_mut::<3, 1>(3, c).copy_from(&w);
    }
    out
}

/// A tool frame on a chain seen from a frame k fixed to the chain's frame 0:
/// the slave's MRF from its CRF, the master's grip from World. Everything
/// the per-cycle evaluation needs, prepared once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolInFixedFrame<const N: usize> {
    chain: PreparedChain<N>,
    tool_in_wrist: IsometryMatrix3<f64>,
    /// ᵏ₀R and ᵏP₀: frame 0 in frame k.
    k_from_0_rotation: Matrix3<f64>,
    k_from_0_translation: Vector3<f64>,
}

impl<const N: usize> ToolInFixedFrame<N> {
    /// The tool `tool_in_wrist` (ᵂT) of `chain`, seen from the frame k in
    /// which frame 0 stands at `k_from_0` (ᵏ₀T).
    pub fn new(
        chain: &Chain<N>,
        tool_in_wrist: &Isometry3<f64>,
        k_from_0: &Isometry3<f64>,
    ) -> Self {
        Self {
            chain: PreparedChain::new(*chain),
            tool_in_wrist: IsometryMatrix3::from_parts(
                tool_in_wrist.translation,
                tool_in_wrist.rotation.to_rotation_matrix(),
            ),
            k_from_0_rotation: k_from_0.rotation.to_rotation_matrix().into_inner(),
            k_from_0_translation: k_from_0.translation.vector,
        }
    }

    /// The tool's pose ᵏT and the Jacobian ᵏJ of its origin, frame k axes.
    #[inline]
    pub fn pose_and_jacobian(&self, q: &SVector<f64, N>) -> (Isometry3<f64>, Jacobian<N>) {
        self.chain
            .fk_and_jacobian_of(q, &self.tool_in_wrist)
            .in_fixed_frame(&self.k_from_0_rotation, &self.k_from_0_translation)
    }
}

/// Sine and cosine of every α_{i-1}, precomputed once per chain so that the
/// per-cycle evaluation only pays for the joint angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreparedChain<const N: usize> {
    /// The chain the cache was built from. Read it freely; to change it,
    /// build a new `PreparedChain` (the cached α trigonometry would go stale).
    pub chain: Chain<N>,
    sin_alpha: [f64; N],
    cos_alpha: [f64; N],
}

impl<const N: usize> PreparedChain<N> {
    /// Caches sin α_{i-1} and cos α_{i-1} of every row of `chain`.
    pub fn new(chain: Chain<N>) -> Self {
        let sin_alpha = std::array::from_fn(|i| chain.rows[i].alpha_prev.sin());
        let cos_alpha = std::array::from_fn(|i| chain.rows[i].alpha_prev.cos());
        Self {
            chain,
            sin_alpha,
            cos_alpha,
        }
    }

    /// The cached sin α_{i-1} and cos α_{i-1} of every row.
    pub(crate) fn alpha_trig(&self) -> (&[f64; N], &[f64; N]) {
        (&self.sin_alpha, &self.cos_alpha)
    }

    /// ⁰_N T as rotation matrix and position.
    #[inline]
    pub fn fk_matrix(&self, q: &SVector<f64, N>) -> (Matrix3<f64>, Vector3<f64>) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for i in 0..N {
            append_link(
                &mut r,
                &mut p,
                &self.chain.rows[i],
                self.sin_alpha[i],
                self.cos_alpha[i],
                q[i],
            );
        }
        (r, p)
    }

    /// ⁰_N T (the Wrist in frame 0), identical to [`Chain::fk`].
    pub fn fk(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let (r, p) = self.fk_matrix(q);
        crate::dh::isometry(&r, &p)
    }

    /// ⁰_N T and ⁰J of the Wrist origin in one pass.
    #[inline]
    pub fn fk_and_jacobian(&self, q: &SVector<f64, N>) -> FkJacobian<N> {
        let (r, p, axes, origins) = self.joint_frames(q);
        FkJacobian {
            rotation: r,
            position: p,
            jacobian: columns(&p, &axes, &origins),
        }
    }

    /// Pose ⁰T and ⁰J of a frame rigidly attached to the Wrist, given as
    /// ᵂT (e.g. `mrf_in_wrist`): the Jacobian is that of its origin.
    #[inline]
    pub fn fk_and_jacobian_of(
        &self,
        q: &SVector<f64, N>,
        tool_in_wrist: &IsometryMatrix3<f64>,
    ) -> FkJacobian<N> {
        let (r, p, axes, origins) = self.joint_frames(q);
        let point = p + r * tool_in_wrist.translation.vector;
        FkJacobian {
            rotation: r * tool_in_wrist.rotation.matrix(),
            position: point,
            jacobian: columns(&point, &axes, &origins),
        }
    }

    /// One forward pass: ⁰_N R, ⁰P_N and the axis z_i and origin o_i of every
    /// joint frame, all in frame 0.
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn joint_frames(
        &self,
        q: &SVector<f64, N>,
    ) -> (
        Matrix3<f64>,
        Vector3<f64>,
        [Vector3<f64>; N],
        [Vector3<f64>; N],
    ) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        let mut axes = [Vector3::zeros(); N];
        let mut origins = [Vector3::zeros(); N];
        for i in 0..N {
            append_link(
                &mut r,
                &mut p,
                &self.chain.rows[i],
                self.sin_alpha[i],
                self.cos_alpha[i],
                q[i],
            );
            axes[i] = r.column(2).into_owned();
            origins[i] = p;
        }
        (r, p, axes, origins)
    }
}

/// Eq. 5 in frame 0: column i = [z_i × (point − o_i); z_i].
#[inline(always)]
fn columns<const N: usize>(
    point: &Vector3<f64>,
    axes: &[Vector3<f64>; N],
    origins: &[Vector3<f64>; N],
) -> Jacobian<N> {
    let mut jacobian = Jacobian::<N>::zeros();
    for i in 0..N {
        let z = axes[i];
        let v = z.cross(&(point - origins[i]));
        jacobian.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        jacobian.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    jacobian
}

impl<const N: usize> Chain<N> {
    /// Prepares the chain for repeated evaluation (caches sin/cos of α).
    pub fn prepared(&self) -> PreparedChain<N> {
        PreparedChain::new(*self)
    }

    /// ⁰_N T and ⁰J of the Wrist origin. Convenience for one-off use: it
    /// recomputes sin/cos of every α; cyclic callers hold a [`PreparedChain`].
    pub fn fk_and_jacobian(&self, q: &SVector<f64, N>) -> FkJacobian<N> {
        self.prepared().fk_and_jacobian(q)
    }

    /// ⁰J of the origin of joint frame `frame` (1..=N) expressed in frame 0;
    /// columns of joints beyond `frame` are zero. `None` if `frame` is out of
    /// range.
    pub fn jacobian_of_frame_origin(
        &self,
        q: &SVector<f64, N>,
        frame: usize,
    ) -> Option<Jacobian<N>> {
        if frame == 0 || frame > N {
            return None;
        }
        let frames = self.frames(q);
        let point = frames[frame - 1].translation.vector;
        let mut j = jacobian_of_point(&frames, &point);
        for c in frame..N {
            j.column_mut(c).fill(0.0);
        }
        Some(j)
    }
}

/// ⁰J of an arbitrary point `point` (in frame 0) moving with the last link,
/// from the joint frames ⁰_iT returned by [`Chain::frames`].
pub fn jacobian_of_point<const N: usize>(
    frames: &[Isometry3<f64>; N],
    point: &Vector3<f64>,
) -> Jacobian<N> {
    let mut j = Jacobian::<N>::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        let v = z.cross(&(point - f.translation.vector));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}
