//! The FreFlex's rigid-body dynamics: point-mass links on the 7-joint chain
//! of the arm file, joint-side armature, viscous and Coulomb friction, and
//! stiff, damped joint-limit stops.
//!
//! (M(q) + diag(armature)) q̈ + h(q, q̇) = τ − τ_g(q) − b q̇ − c tanh(q̇/ε) + τ_stop,
//! with M and τ_g of [`GravityModel`] (τ_g is the torque that holds the arm)
//! and h the Coriolis and centrifugal torques of the same point masses
//! (Σ m_i J_iᵀ J̇_i q̇), without which the kinetic energy of a free arm
//! would not be conserved. Semi-implicit Euler: q̇ first, then q with the
//! new q̇.

use nalgebra::{Cholesky, Isometry3, IsometryMatrix3, SMatrix, SVector, Vector3, Vector6};
use reflex_config::ConfigError;
use reflex_kinematics::dynamics::STANDARD_GRAVITY;
use reflex_kinematics::{
    ArmSpec, Chain, Coupling, GravityModel, Jacobian, JointLimit, PreparedChain, rotate_jacobian,
};

/// Joints of the FreFlex.
pub const N: usize = 7;
/// Joint-space vectors of the FreFlex.
pub type Vector7 = SVector<f64, N>;

/// Default regularisation of the Coulomb law, rad/s: smooth through zero
/// velocity so that a holding joint does not chatter.
pub const COULOMB_SMOOTHING_RAD_S: f64 = 0.01;
/// Default stiffness of the joint-limit stops, N·m/rad (a rubber bumper: the
/// lightest joint, 0.003 kg·m², rings at 400 rad/s, well inside the substep).
pub const STOP_STIFFNESS_NM_PER_RAD: f64 = 500.0;
/// Default damping of the joint-limit stops, N·m·s/rad (acts only while in
/// the stop and never pulls the joint into it).
pub const STOP_DAMPING_NMS_PER_RAD: f64 = 3.0;
/// Default dynamics steps per system tick (the hand spring and the stops are
/// stiff against the light wrist joints).
pub const SUBSTEPS: u32 = 4;

/// The physical parameters of the simulated FreFlex, per joint (joint side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreflexParams {
    /// Reflected motor and transmission inertia about each joint axis, kg·m².
    pub armature_kg_m2: [f64; N],
    /// Viscous friction, N·m·s/rad.
    pub viscous_nms_per_rad: [f64; N],
    /// Coulomb friction level, N·m.
    pub coulomb_nm: [f64; N],
    /// ε of the Coulomb law `c · tanh(q̇ / ε)`, rad/s.
    pub coulomb_smoothing_rad_s: f64,
    /// Peak torque of each motor (motor side), N·m: the amplifiers saturate here.
    pub motor_torque_limit_nm: [f64; N],
    /// Joint-limit stop stiffness, N·m/rad.
    pub stop_stiffness_nm_per_rad: f64,
    /// Joint-limit stop damping, N·m·s/rad.
    pub stop_damping_nms_per_rad: f64,
    /// Dynamics steps per system tick (≥ 1).
    pub substeps: u32,
    /// Gravity in World, m/s² (z up: (0, 0, −9.81)).
    pub gravity_world: Vector3<f64>,
}

fn seven(v: &[f64], origin: &str, key: &str) -> Result<[f64; N], ConfigError> {
    v.try_into().map_err(|_| {
        ConfigError::new(
            origin,
            key,
            format!(
                "the simulated FreFlex needs {N} values, one per joint, got {}",
                v.len()
            ),
        )
    })
}

impl FreflexParams {
    /// The arm file's `[dynamics]` with the sim's defaults for the rest.
    pub fn from_arm(arm: &ArmSpec) -> Result<Self, ConfigError> {
        let o = arm.origin.as_str();
        let d = arm.dynamics.as_ref().ok_or_else(|| {
            ConfigError::new(
                o,
                "links",
                "the simulated FreFlex needs the link masses ([[links]] and [dynamics])",
            )
        })?;
        Ok(Self {
            armature_kg_m2: seven(&d.armature_kg_m2, o, "dynamics.armature_kg_m2")?,
            viscous_nms_per_rad: seven(&d.viscous_nms_per_rad, o, "dynamics.viscous_nms_per_rad")?,
            coulomb_nm: seven(&d.coulomb_nm, o, "dynamics.coulomb_nm")?,
            coulomb_smoothing_rad_s: COULOMB_SMOOTHING_RAD_S,
            motor_torque_limit_nm: seven(
                &d.motor_torque_limit_nm,
                o,
                "dynamics.motor_torque_limit_nm",
            )?,
            stop_stiffness_nm_per_rad: STOP_STIFFNESS_NM_PER_RAD,
            stop_damping_nms_per_rad: STOP_DAMPING_NMS_PER_RAD,
            substeps: SUBSTEPS,
            gravity_world: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        })
    }
}

/// The grip at one instant, World axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripState {
    /// ^World_Grip T.
    pub pose: Isometry3<f64>,
    /// `[v; ω]` of the grip point, World axes.
    pub twist: Vector6<f64>,
    /// Geometric Jacobian of the grip point, World axes (6×7).
    pub jacobian: Jacobian<N>,
}

/// The exoskeleton's joints: state and dynamics.
#[derive(Clone, Debug)]
pub struct FreflexArm {
    chain: PreparedChain<N>,
    gravity: GravityModel<N>,
    grip_in_wrist: IsometryMatrix3<f64>,
    frame0_in_world: Isometry3<f64>,
    coupling: Coupling,
    limits: [JointLimit; N],
    params: FreflexParams,
    q: Vector7,
    qd: Vector7,
}

impl FreflexArm {
    /// The arm of `arm` (7 joints, `[coupling]`, a grip frame and link
    /// masses) with `params`, at rest at `initial_q` (rad).
    pub fn new(
        arm: &ArmSpec,
        params: &FreflexParams,
        initial_q: [f64; N],
    ) -> Result<Self, ConfigError> {
        let o = arm.origin.as_str();
        let chain: &Chain<N> = arm.chain.as_seven().ok_or_else(|| {
            ConfigError::new(
                o,
                "joints",
                format!(
                    "the simulated FreFlex needs a 7-joint arm, this one has {}",
                    arm.dof()
                ),
            )
        })?;
        let coupling = arm.coupling.ok_or_else(|| {
            ConfigError::new(
                o,
                "coupling",
                "the simulated FreFlex needs the motor-to-joint [coupling] table",
            )
        })?;
        let grip = arm.frames.grip_in_wrist.ok_or_else(|| {
            ConfigError::new(
                o,
                "frames.grip_in_wrist",
                "the simulated FreFlex needs the grip frame",
            )
        })?;
        // from_arm7 checks the [[links]] count; gravity is set below.
        let model = GravityModel::from_arm7(arm, 1.0).ok_or_else(|| {
            ConfigError::new(
                o,
                "links",
                "the simulated FreFlex needs one [[links]] entry per joint",
            )
        })?;
        let prepared = chain.prepared();
        let frame0_in_world = arm.frames.frame0_in_world();
        let mut this = Self {
            chain: prepared,
            gravity: model,
            grip_in_wrist: IsometryMatrix3::from_parts(
                grip.translation,
                grip.rotation.to_rotation_matrix(),
            ),
            frame0_in_world,
            coupling,
            limits: chain.limits,
            params: *params,
            q: Vector7::from(initial_q),
            qd: Vector7::zeros(),
        };
        this.set_gravity(params.gravity_world);
        Ok(this)
    }

    /// Sets gravity (World axes, m/s²); zero gives an arm in free space.
    pub fn set_gravity(&mut self, gravity_world: Vector3<f64>) {
        self.params.gravity_world = gravity_world;
        let g0 = self.frame0_in_world.rotation.inverse() * gravity_world;
        self.gravity = GravityModel::new(self.chain, *self.gravity.links(), g0);
    }

    /// The parameters in use.
    pub fn params(&self) -> &FreflexParams {
        &self.params
    }

    /// Joint angles, rad.
    pub fn q(&self) -> &Vector7 {
        &self.q
    }

    /// Joint rates, rad/s.
    pub fn qd(&self) -> &Vector7 {
        &self.qd
    }

    /// Sets the joint state (tests, diagnostics).
    pub fn set_state(&mut self, q: Vector7, qd: Vector7) {
        self.q = q;
        self.qd = qd;
    }

    /// The motor↔joint coupling of the arm file.
    pub fn coupling(&self) -> &Coupling {
        &self.coupling
    }

    /// The gravity model the dynamics use (World gravity in frame 0).
    pub fn gravity_model(&self) -> &GravityModel<N> {
        &self.gravity
    }

    /// The joint limits of the arm file.
    pub fn limits(&self) -> &[JointLimit; N] {
        &self.limits
    }

    /// ^World_0 T.
    pub fn frame0_in_world(&self) -> &Isometry3<f64> {
        &self.frame0_in_world
    }

    /// ^Wrist_Grip T.
    pub fn grip_in_wrist(&self) -> &IsometryMatrix3<f64> {
        &self.grip_in_wrist
    }

    /// The grip's pose, twist and Jacobian at the current state.
    pub fn grip(&self) -> GripState {
        let fj = self.chain.fk_and_jacobian_of(&self.q, &self.grip_in_wrist);
        let r0 = self.frame0_in_world.rotation.to_rotation_matrix();
        let jacobian = rotate_jacobian(r0.matrix(), &fj.jacobian);
        let pose = self.frame0_in_world * fj.pose();
        GripState {
            pose,
            twist: jacobian * self.qd,
            jacobian,
        }
    }

    /// The full inertia matrix M(q) + diag(armature).
    pub fn inertia(&self, q: &Vector7) -> SMatrix<f64, N, N> {
        let mut m = self.gravity.mass_matrix(q);
        for j in 0..N {
            m[(j, j)] += self.params.armature_kg_m2[j];
        }
        m
    }

    /// Kinetic energy ½ q̇ᵀ (M + A) q̇, J.
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.qd.dot(&(self.inertia(&self.q) * self.qd))
    }

    /// Potential energy of the links in the current gravity, J.
    pub fn potential_energy(&self) -> f64 {
        self.gravity.potential(&self.q)
    }

    /// Coriolis and centrifugal torques h = Σ m_i J_iᵀ (J̇_i q̇) of the
    /// point-mass links: the bias acceleration of each centre of mass,
    /// from the joint frames' axes and origins.
    fn velocity_torques(&self) -> Vector7 {
        let frames = self.chain.chain.frames(&self.q);
        let links = self.gravity.links();
        let mut axes = [Vector3::zeros(); N];
        let mut origins = [Vector3::zeros(); N];
        for (i, f) in frames.iter().enumerate() {
            axes[i] = f.rotation * Vector3::z();
            origins[i] = f.translation.vector;
        }
        // ω_i: angular velocity of link i; v(o_i): velocity of origin i.
        let mut omega = [Vector3::zeros(); N];
        let mut v_origin = [Vector3::zeros(); N];
        let mut w = Vector3::zeros();
        for i in 0..N {
            let mut v = Vector3::zeros();
            for k in 0..i {
                v += axes[k].cross(&(origins[i] - origins[k])) * self.qd[k];
            }
            v_origin[i] = v;
            w += axes[i] * self.qd[i];
            omega[i] = w;
        }
        let mut h = Vector7::zeros();
        for i in 0..N {
            let m = links[i].mass_kg;
            if m == 0.0 {
                continue;
            }
            let c = frames[i] * nalgebra::Point3::from(links[i].com);
            let c = c.coords;
            let mut v_c = Vector3::zeros();
            for k in 0..=i {
                v_c += axes[k].cross(&(c - origins[k])) * self.qd[k];
            }
            // J̇_i q̇ = Σ_k q̇_k d/dt[z_k × (c − o_k)], with ż_k = ω_k × z_k.
            let mut bias = Vector3::zeros();
            for k in 0..=i {
                let zd = omega[k].cross(&axes[k]);
                let d = zd.cross(&(c - origins[k])) + axes[k].cross(&(v_c - v_origin[k]));
                bias += d * self.qd[k];
            }
            for k in 0..=i {
                h[k] += m * axes[k].cross(&(c - origins[k])).dot(&bias);
            }
        }
        h
    }

    /// Torques of the joint-limit stops at the current state.
    fn stop_torques(&self) -> Vector7 {
        let (k, d) = (
            self.params.stop_stiffness_nm_per_rad,
            self.params.stop_damping_nms_per_rad,
        );
        Vector7::from_fn(|j, _| {
            let (q, qd, lim) = (self.q[j], self.qd[j], self.limits[j]);
            if q > lim.max {
                -(k * (q - lim.max) + d * qd).max(0.0)
            } else if q < lim.min {
                (k * (lim.min - q) - d * qd).max(0.0)
            } else {
                0.0
            }
        })
    }

    /// Joint acceleration under the external joint torque `tau` (motors
    /// and hand), at the current state.
    pub fn acceleration(&self, tau: &Vector7) -> Vector7 {
        let p = &self.params;
        let friction = Vector7::from_fn(|j, _| {
            let qd = self.qd[j];
            p.viscous_nms_per_rad[j] * qd
                + p.coulomb_nm[j] * (qd / p.coulomb_smoothing_rad_s).tanh()
        });
        let net = tau - self.gravity.compensation(&self.q) - self.velocity_torques() - friction
            + self.stop_torques();
        let m = self.inertia(&self.q);
        match Cholesky::new(m) {
            Some(ch) => ch.solve(&net),
            // M + A is positive definite with positive armature; fall back to
            // the diagonal rather than fail a step.
            None => Vector7::from_fn(|j, _| net[j] / m[(j, j)].max(1e-9)),
        }
    }

    /// One semi-implicit Euler step of `dt` seconds.
    pub fn integrate(&mut self, dt: f64, tau: &Vector7) {
        let qdd = self.acceleration(tau);
        self.qd += qdd * dt;
        self.q += self.qd * dt;
    }
}
