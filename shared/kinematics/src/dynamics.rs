//! Link masses of a serial chain: gravity torques and the point-mass
//! inertia matrix.
//!
//! Each link is a point mass at its centre of mass, given in its own joint
//! frame i (Craig's modified DH: frame i moves with joint i). That is enough
//! for gravity compensation, which only needs each link's mass and centre,
//! and gives the simulator a configuration-dependent inertia matrix that is
//! consistent with the same masses (the arm file adds each joint's reflected
//! motor inertia, the armature, on the diagonal).
//!
//! One forward pass, O(N) for gravity and O(N²) for the inertia matrix, all
//! on the stack.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::arm::ArmSpec;
use crate::dh::append_link;
use crate::jacobian::PreparedChain;

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY: f64 = 9.81;

/// Mass and centre of mass of one link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkInertial {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the link's own joint frame i, m.
    pub com: Vector3<f64>,
}

/// The `[[links]]` and `[dynamics]` tables of an arm file, in SI, one entry
/// per joint (lengths checked by the parser).
#[derive(Clone, Debug, PartialEq)]
pub struct ArmDynamicsSpec {
    /// Mass and centre of mass of each link, base first.
    pub links: Vec<LinkInertial>,
    /// Reflected motor and transmission inertia about each joint axis, kg·m².
    pub armature_kg_m2: Vec<f64>,
    /// Viscous friction of each joint, N·m·s/rad.
    pub viscous_nms_per_rad: Vec<f64>,
    /// Coulomb friction of each joint, N·m.
    pub coulomb_nm: Vec<f64>,
    /// Peak torque of each motor (motor side of the transmission), N·m.
    pub motor_torque_limit_nm: Vec<f64>,
}

/// Gravity and point-mass inertia of an N-joint chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GravityModel<const N: usize> {
    chain: PreparedChain<N>,
    links: [LinkInertial; N],
    gravity_in_frame0: Vector3<f64>,
}

/// Per link: the centre of mass, and each joint's axis and origin, in frame 0.
struct Frames<const N: usize> {
    com: [Vector3<f64>; N],
    axes: [Vector3<f64>; N],
    origins: [Vector3<f64>; N],
}

impl<const N: usize> GravityModel<N> {
    /// A model of `chain` carrying `links`, with the gravity acceleration
    /// `gravity_in_frame0` (m/s², frame-0 axes).
    pub fn new(
        chain: PreparedChain<N>,
        links: [LinkInertial; N],
        gravity_in_frame0: Vector3<f64>,
    ) -> Self {
        Self {
            chain,
            links,
            gravity_in_frame0,
        }
    }

    /// The links this model carries.
    pub fn links(&self) -> &[LinkInertial; N] {
        &self.links
    }

    /// The same chain with every link mass multiplied by `scale` (a model of
    /// an arm whose masses are known only approximately).
    pub fn with_mass_scale(&self, scale: f64) -> Self {
        let mut scaled = *self;
        for l in &mut scaled.links {
            l.mass_kg *= scale;
        }
        scaled
    }

    fn frames(&self, q: &SVector<f64, N>) -> Frames<N> {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        let mut out = Frames {
            com: [Vector3::zeros(); N],
            axes: [Vector3::zeros(); N],
            origins: [Vector3::zeros(); N],
        };
        let (sin_alpha, cos_alpha) = self.chain.alpha_trig();
        for i in 0..N {
            append_link(
                &mut r,
                &mut p,
                &self.chain.chain.rows[i],
                sin_alpha[i],
                cos_alpha[i],
                q[i],
            );
            out.axes[i] = r.column(2).into_owned();
            out.origins[i] = p;
            out.com[i] = p + r * self.links[i].com;
        }
        out
    }

    /// The joint torques that hold the arm still against gravity at `q`:
    /// τ_j = −z_j · Σ_{i ≥ j} (c_i − o_j) × m_i g, which is ∂V/∂q_j of the
    /// potential energy [`Self::potential`].
    pub fn compensation(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        let f = self.frames(q);
        let g = self.gravity_in_frame0;
        let mut tau = SVector::<f64, N>::zeros();
        // Running sums from the tip: Σ m_i c_i and Σ m_i of the links beyond j.
        let mut first_moment = Vector3::zeros();
        let mut mass = 0.0;
        for j in (0..N).rev() {
            first_moment += f.com[j] * self.links[j].mass_kg;
            mass += self.links[j].mass_kg;
            let lever = first_moment - f.origins[j] * mass;
            tau[j] = -f.axes[j].dot(&lever.cross(&g));
        }
        tau
    }

    /// Potential energy of the links at `q`, J (zero at the frame-0 origin).
    pub fn potential(&self, q: &SVector<f64, N>) -> f64 {
        let f = self.frames(q);
        (0..N)
            .map(|i| -self.links[i].mass_kg * self.gravity_in_frame0.dot(&f.com[i]))
            .sum()
    }

    /// The inertia matrix of the point-mass links, Σ m_i J_iᵀ J_i with J_i
    /// the linear Jacobian of centre i (armature not included).
    pub fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let f = self.frames(q);
        let mut m = SMatrix::<f64, N, N>::zeros();
        let mut column = [Vector3::zeros(); N];
        for i in 0..N {
            for (j, c) in column.iter_mut().enumerate().take(i + 1) {
                *c = f.axes[j].cross(&(f.com[i] - f.origins[j]));
            }
            let mi = self.links[i].mass_kg;
            for a in 0..=i {
                for b in 0..=a {
                    let v = mi * column[a].dot(&column[b]);
                    m[(a, b)] += v;
                    if a != b {
                        m[(b, a)] += v;
                    }
                }
            }
        }
        m
    }
}

impl GravityModel<7> {
    /// The 7-joint model of an arm file with `[[links]]`, gravity
    /// (0, 0, −g) in World mapped into frame 0, every mass times
    /// `mass_scale`. `None` if the arm is not 7-joint or has no `[[links]]`.
    pub fn from_arm7(spec: &ArmSpec, mass_scale: f64) -> Option<Self> {
        let chain = spec.chain.as_seven()?.prepared();
        let dynamics = spec.dynamics.as_ref()?;
        let links: [LinkInertial; 7] = dynamics.links.as_slice().try_into().ok()?;
        let g_world = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY);
        let g0 = spec.frames.frame0_in_world().rotation.inverse() * g_world;
        Some(Self::new(chain, links, g0).with_mass_scale(mass_scale))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Chain, DhRow, JointLimit};

    fn planar_two_link() -> GravityModel<2> {
        // Two revolute joints about parallel z axes, links 1 m along x; with
        // gravity along −y the arm hangs in the plane like a double pendulum.
        let rows = [
            DhRow {
                alpha_prev: 0.0,
                a_prev: 0.0,
                d: 0.0,
                theta_offset: 0.0,
            },
            DhRow {
                alpha_prev: 0.0,
                a_prev: 1.0,
                d: 0.0,
                theta_offset: 0.0,
            },
        ];
        let lim = JointLimit::from_pair(-3.0, 3.0);
        let links = [
            LinkInertial {
                mass_kg: 2.0,
                com: Vector3::new(0.5, 0.0, 0.0),
            },
            LinkInertial {
                mass_kg: 1.0,
                com: Vector3::new(1.0, 0.0, 0.0),
            },
        ];
        GravityModel::new(
            Chain::new(rows, [lim, lim]).prepared(),
            links,
            Vector3::new(0.0, -9.81, 0.0),
        )
    }

    #[test]
    fn planar_arm_matches_the_closed_form() {
        let m = planar_two_link();
        let (q1, q2) = (0.3_f64, -0.7_f64);
        let tau = m.compensation(&SVector::from([q1, q2]));
        let g = 9.81;
        // τ2 = m2 g l2 cos(q1+q2); τ1 = (m1 l1/2 + m2 l1) g cos q1 + τ2.
        let t2 = 1.0 * g * 1.0 * (q1 + q2).cos();
        let t1 = (2.0 * 0.5 + 1.0 * 1.0) * g * q1.cos() + t2;
        assert!((tau[0] - t1).abs() < 1e-12, "{} vs {t1}", tau[0]);
        assert!((tau[1] - t2).abs() < 1e-12, "{} vs {t2}", tau[1]);
    }

    #[test]
    fn compensation_is_the_gradient_of_the_potential() {
        let m = planar_two_link();
        let q = SVector::from([0.4, 1.1]);
        let tau = m.compensation(&q);
        let h = 1e-6;
        for j in 0..2 {
            let mut qp = q;
            let mut qm = q;
            qp[j] += h;
            qm[j] -= h;
            let d = (m.potential(&qp) - m.potential(&qm)) / (2.0 * h);
            assert!((d - tau[j]).abs() < 1e-6, "joint {j}: {d} vs {}", tau[j]);
        }
    }

    #[test]
    fn planar_mass_matrix_matches_the_closed_form() {
        let m = planar_two_link();
        let q2 = 0.9_f64;
        let mm = m.mass_matrix(&SVector::from([0.2, q2]));
        // Point masses m1 at l/2, m2 at l: M22 = m2 l², M12 = m2 (l² + l² cos q2),
        // M11 = m1 (l/2)² + m2 (2 l² + 2 l² cos q2).
        let m22 = 1.0;
        let m12 = 1.0 + q2.cos();
        let m11 = 2.0 * 0.25 + 2.0 + 2.0 * q2.cos();
        assert!((mm[(1, 1)] - m22).abs() < 1e-12);
        assert!((mm[(0, 1)] - m12).abs() < 1e-12);
        assert!((mm[(1, 0)] - m12).abs() < 1e-12);
        assert!((mm[(0, 0)] - m11).abs() < 1e-12);
    }

    #[test]
    fn mass_scale_scales_the_torques() {
        let m = planar_two_link();
        let q = SVector::from([0.4, -0.2]);
        let a = m.compensation(&q);
        let b = m.with_mass_scale(1.2).compensation(&q);
        assert!((b - a * 1.2).norm() < 1e-12);
    }
}
