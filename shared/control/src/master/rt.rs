//! The master real-time unit's law ([`MasterRt`]), run once per FreFlex I/O
//! sample by `reflex-master-rt`:
//!
//! * motor pot angles θ → joint angles q = C θ (the cable coupling), joint
//!   rates by a windowed difference, the grip pose by the 7-dof FK;
//! * debounced switches; the reference pose is the grip's pose at the
//!   deadman press;
//! * rate mode: the grip's offset from the reference (translation and the
//!   difference rotation, in master axes) through a radial deadband, a
//!   per-axis scale and a saturation, rotated into the CRF by R;
//! * pose mode: the grip's scaled pose relative to the reference, rotated
//!   into the CRF and applied to the slave's MRF pose captured at the press.
//!   The index switch clutches: while held the command freezes; on release
//!   the reference re-anchors to the grip and the base pose to the frozen
//!   command, so motion continues from where the slave is, without a jump;
//! * the command is valid only while the deadman is held and the system is
//!   engaged (a zero rate otherwise); its deadman flag is always the debounced
//!   switch (the supervisor engages on it);
//! * the latest torque command goes through τ_motor = Cᵀ τ with per-motor
//!   limits. A stale (older than `torque_stale_s`) or non-finite command
//!   ramps, over `fallback_ramp_s`, from the last good command to the
//!   gravity-only torque computed here, so the arm never drops even when the
//!   force-reflection process is gone; a fresh command ramps back the same way.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use reflex_kinematics::dynamics::GravityModel;
use reflex_kinematics::{ArmSpec, Coupling, pose_difference};
use reflex_status::FREFLEX_JOINTS;

use super::{
    GripKinematics, Joints, MAX_VELOCITY_WINDOW, MasterConfig, MasterMode, MasterSetupError,
    SupervisorState, approach, clip_norm, elapsed_s, gravity_model, rotate6,
};

/// Bits of [`MasterRtOutputs::status`].
pub mod rt_status {
    /// The torque command is stale or non-finite: the fallback ramp is on.
    pub const TORQUE_STALE: u32 = 1 << 0;
    /// At least one motor torque was clipped to its limit.
    pub const MOTOR_LIMITED: u32 = 1 << 1;
    /// A motor angle was not finite: the last good joint angles are used and
    /// the command is invalid.
    pub const BAD_IO: u32 = 1 << 2;
    /// Pose mode with the deadman held but no slave pose to start from yet.
    pub const NO_SLAVE_POSE: u32 = 1 << 3;
    /// Pose mode, index held: the command is frozen.
    pub const CLUTCHED: u32 = 1 << 4;
    /// The rate command was saturated.
    pub const RATE_SATURATED: u32 = 1 << 5;
}

/// The latest `master/{master}/torque` sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorqueCommand {
    /// Total commanded joint torque, N·m.
    pub tau: [f64; FREFLEX_JOINTS],
    /// Its `header.stamp_ns`.
    pub stamp_ns: u64,
}

/// Everything one step reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterRtInputs {
    /// The step's time, ns (`StepContext::now_ns`).
    pub now_ns: u64,
    /// Motor pot angles θ, rad.
    pub motor_angles: [f64; FREFLEX_JOINTS],
    /// Raw deadman switch.
    pub deadman: bool,
    /// Raw index switch.
    pub index: bool,
    /// Raw reflect switch.
    pub reflect: bool,
    /// The latest torque command, if any has arrived.
    pub torque: Option<TorqueCommand>,
    /// The slave's latest MRF pose in CRF (`slave/{slave}/state.mrf_pose`).
    pub slave_pose: Option<Isometry3<f64>>,
    /// The system state.
    pub system: SupervisorState,
}

/// The teleop command of one step (`teleop/{slave}/command`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeleopOutput {
    /// Rate or pose mode.
    pub mode: MasterMode,
    /// Rate mode: the commanded MRF twist in CRF, m/s and rad/s; zero when
    /// invalid and in pose mode.
    pub twist: Vector6<f64>,
    /// Pose mode: the target MRF pose in CRF (the slave's pose while no
    /// command can be formed; identity before any slave pose arrived).
    pub pose: Isometry3<f64>,
    /// The debounced deadman switch.
    pub deadman: bool,
    /// The command may move the slave.
    pub valid: bool,
}

/// One step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterRtOutputs {
    /// Joint angles q = C θ, rad.
    pub q: Joints,
    /// Joint rates (windowed difference), rad/s.
    pub qd: Joints,
    /// Grip pose in World.
    pub grip_pose: Isometry3<f64>,
    /// Grip twist in World axes (J q̇), m/s and rad/s.
    pub grip_twist: Vector6<f64>,
    /// Reference grip pose in World.
    pub reference_pose: Isometry3<f64>,
    /// Debounced deadman.
    pub deadman: bool,
    /// Debounced index.
    pub index: bool,
    /// Debounced reflect.
    pub reflect: bool,
    /// The teleop command.
    pub command: TeleopOutput,
    /// The joint torque applied (before the motor limits), N·m.
    pub joint_torque: Joints,
    /// Motor torques sent to the amplifiers, N·m.
    pub motor_torque: Joints,
    /// Share of the own gravity-only torque in `joint_torque`: 0 while the
    /// torque command is fresh, 1 on full fallback.
    pub fallback: f64,
    /// Bit set of [`rt_status`].
    pub status: u32,
}

/// A debounced switch: the state follows the raw value once it has held
/// for the debounce time.
#[derive(Clone, Copy, Debug, Default)]
struct Debounced {
    state: bool,
    /// When the raw value started to differ from `state`.
    since_ns: Option<u64>,
}

impl Debounced {
    fn update(&mut self, raw: bool, now_ns: u64, bound_ns: u64) -> bool {
        if raw == self.state {
            self.since_ns = None;
        } else {
            let since = *self.since_ns.get_or_insert(now_ns);
            if now_ns.saturating_sub(since) >= bound_ns {
                self.state = raw;
                self.since_ns = None;
            }
        }
        self.state
    }
}

/// Joint rates as the difference over a window of samples.
#[derive(Clone, Copy, Debug)]
struct VelocityWindow {
    q: [Joints; MAX_VELOCITY_WINDOW + 1],
    t_ns: [u64; MAX_VELOCITY_WINDOW + 1],
    /// Index of the newest sample.
    head: usize,
    len: usize,
    window: usize,
}

impl VelocityWindow {
    fn new(window: usize) -> Self {
        Self {
            q: [Joints::zeros(); MAX_VELOCITY_WINDOW + 1],
            t_ns: [0; MAX_VELOCITY_WINDOW + 1],
            head: 0,
            len: 0,
            window: window.clamp(1, MAX_VELOCITY_WINDOW),
        }
    }

    fn push(&mut self, q: &Joints, t_ns: u64) -> Joints {
        let cap = MAX_VELOCITY_WINDOW + 1;
        self.head = (self.head + 1) % cap;
        self.q[self.head] = *q;
        self.t_ns[self.head] = t_ns;
        self.len = (self.len + 1).min(cap);
        let back = self.window.min(self.len - 1);
        if back == 0 {
            return Joints::zeros();
        }
        let old = (self.head + cap - back) % cap;
        let dt = t_ns.saturating_sub(self.t_ns[old]) as f64 * 1e-9;
        if dt > 0.0 {
            (q - self.q[old]) / dt
        } else {
            Joints::zeros()
        }
    }
}

/// The master real-time unit's law for the FreFlex. `step` does no I/O and
/// never allocates.
#[derive(Clone, Debug)]
pub struct MasterRt {
    config: MasterConfig,
    kinematics: GripKinematics,
    coupling: Coupling,
    gravity: GravityModel<FREFLEX_JOINTS>,
    motor_limits: [f64; FREFLEX_JOINTS],
    period_s: f64,
    /// R⁻¹_WB then R: World-axis vectors to CRF axes.
    crf_from_world: UnitQuaternion<f64>,
    base_from_world: UnitQuaternion<f64>,
    velocity: VelocityWindow,
    deadman: Debounced,
    index: Debounced,
    reflect: Debounced,
    last_now_ns: Option<u64>,
    q: Joints,
    reference: Option<Isometry3<f64>>,
    /// Pose mode: the slave pose the relative grip pose is applied to.
    base: Option<Isometry3<f64>>,
    /// Pose mode: the command frozen while index is held.
    frozen: Option<Isometry3<f64>>,
    last_pose_command: Option<Isometry3<f64>>,
    /// The last good torque command.
    held_tau: Option<Joints>,
    fallback: f64,
}

impl MasterRt {
    /// Builds the unit for the FreFlex `arm` (its chain, `grip_in_wrist`,
    /// coupling, link masses and motor limits) at control period `period_s`.
    pub fn new(
        config: MasterConfig,
        arm: &ArmSpec,
        period_s: f64,
    ) -> Result<Self, MasterSetupError> {
        config.validate("master config")?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(MasterSetupError::Period(period_s));
        }
        let kinematics = GripKinematics::from_arm(arm)?;
        let coupling = arm.coupling.ok_or_else(|| MasterSetupError::Missing {
            origin: arm.origin.clone(),
            what: "[coupling]",
        })?;
        let gravity = gravity_model(arm, config.gravity_mass_scale)?;
        let limits = arm
            .dynamics
            .as_ref()
            .map(|d| d.motor_torque_limit_nm.clone())
            .unwrap_or_default();
        let motor_limits: [f64; FREFLEX_JOINTS] = limits
            .as_slice()
            .try_into()
            .ok()
            .filter(|l: &[f64; FREFLEX_JOINTS]| l.iter().all(|v| v.is_finite() && *v > 0.0))
            .ok_or_else(|| MasterSetupError::MotorLimits {
                origin: arm.origin.clone(),
                got: limits.clone(),
            })?;
        let base_from_world = kinematics.world_from_base().inverse();
        Ok(Self {
            crf_from_world: config.command_rotation * base_from_world,
            base_from_world,
            velocity: VelocityWindow::new(config.velocity_window),
            config,
            kinematics,
            coupling,
            gravity,
            motor_limits,
            period_s,
            deadman: Debounced::default(),
            index: Debounced::default(),
            reflect: Debounced::default(),
            last_now_ns: None,
            q: Joints::zeros(),
            reference: None,
            base: None,
            frozen: None,
            last_pose_command: None,
            held_tau: None,
            fallback: 1.0,
        })
    }

    /// The validated settings this unit was built with.
    pub fn config(&self) -> &MasterConfig {
        &self.config
    }

    /// The grip kinematics (FK + Jacobian of the grip in World).
    pub fn kinematics(&self) -> &GripKinematics {
        &self.kinematics
    }

    /// The gravity-only joint torque at `q` (what the fallback ramps to).
    pub fn gravity_torque(&self, q: &Joints) -> Joints {
        self.gravity.compensation(q)
    }

    /// One I/O cycle.
    pub fn step(&mut self, input: &MasterRtInputs) -> MasterRtOutputs {
        let c = &self.config;
        let now = input.now_ns;
        let dt = elapsed_s(self.last_now_ns, now, self.period_s);
        self.last_now_ns = Some(now);
        let mut status = 0u32;

        let theta = Joints::from(input.motor_angles);
        let io_ok = theta.iter().all(|v| v.is_finite());
        if io_ok {
            self.q = self.coupling.joints_from_motors(&theta);
        } else {
            status |= rt_status::BAD_IO;
        }
        let q = self.q;
        let qd = self.velocity.push(&q, now);
        let (grip, jacobian) = self.kinematics.grip(&q);
        let grip_twist = jacobian * qd;

        let bound_ns = (c.switch_debounce_s * 1e9).round() as u64;
        let was_deadman = self.deadman.state;
        let was_index = self.index.state;
        let deadman = self.deadman.update(input.deadman, now, bound_ns);
        let index = self.index.update(input.index, now, bound_ns);
        let reflect = self.reflect.update(input.reflect, now, bound_ns);

        let reference = *self.reference.get_or_insert(grip);
        if deadman && !was_deadman {
            self.reference = Some(grip);
            self.base = input.slave_pose;
            self.frozen = None;
        }
        let pose_mode = c.mode == MasterMode::Pose;
        if pose_mode && deadman && self.base.is_none() && input.slave_pose.is_some() {
            // The slave's pose arrived after the press: start from here.
            self.base = input.slave_pose;
            self.reference = Some(grip);
        }
        if pose_mode && self.base.is_some() {
            if index && !was_index {
                self.frozen = self.last_pose_command.or(self.base);
            } else if !index && was_index && self.frozen.is_some() {
                self.reference = Some(grip);
                self.base = self.frozen.take();
            }
        }
        let reference = self.reference.unwrap_or(reference);

        let mut twist = Vector6::zeros();
        let mut pose = input
            .slave_pose
            .or(self.last_pose_command)
            .unwrap_or_else(Isometry3::identity);
        let formed = match c.mode {
            MasterMode::Rate => {
                twist = self.rate_command(&grip, &reference, &mut status);
                true
            }
            MasterMode::Pose => {
                if let Some(frozen) = self.frozen {
                    status |= rt_status::CLUTCHED;
                    pose = frozen;
                    true
                } else if let Some(base) = self.base {
                    pose = self.pose_command(&grip, &reference, &base);
                    self.last_pose_command = Some(pose);
                    true
                } else {
                    if deadman {
                        status |= rt_status::NO_SLAVE_POSE;
                    }
                    false
                }
            }
        };
        let valid = deadman && input.system.engaged() && formed && io_ok;
        if !valid {
            twist = Vector6::zeros();
        }

        // Torque: the latest command while fresh, else ramp to own gravity.
        let fresh = input.torque.and_then(|t| {
            let age_s = now.saturating_sub(t.stamp_ns) as f64 * 1e-9;
            let tau = Joints::from(t.tau);
            (age_s <= self.config.torque_stale_s && tau.iter().all(|v| v.is_finite()))
                .then_some(tau)
        });
        if let Some(tau) = fresh {
            self.held_tau = Some(tau);
        } else {
            status |= rt_status::TORQUE_STALE;
        }
        let target = if fresh.is_some() { 0.0 } else { 1.0 };
        self.fallback = approach(self.fallback, target, dt / self.config.fallback_ramp_s);
        let held = self.held_tau.unwrap_or_else(Joints::zeros);
        let joint_torque = if self.held_tau.is_none() || self.fallback >= 1.0 {
            self.fallback = 1.0;
            self.gravity.compensation(&q)
        } else if self.fallback > 0.0 {
            held * (1.0 - self.fallback) + self.gravity.compensation(&q) * self.fallback
        } else {
            held
        };
        let mut motor_torque = self.coupling.motor_torques(&joint_torque);
        for (m, &limit) in motor_torque.iter_mut().zip(&self.motor_limits) {
            if m.abs() > limit {
                *m = m.clamp(-limit, limit);
                status |= rt_status::MOTOR_LIMITED;
            }
        }

        MasterRtOutputs {
            q,
            qd,
            grip_pose: grip,
            grip_twist,
            reference_pose: reference,
            deadman,
            index,
            reflect,
            command: TeleopOutput {
                mode: c.mode,
                twist,
                pose,
                deadman,
                valid,
            },
            joint_torque,
            motor_torque,
            fallback: self.fallback,
            status,
        }
    }

    /// Rate mode: offset (master axes) → deadband → scale → saturation → CRF.
    fn rate_command(
        &self,
        grip: &Isometry3<f64>,
        reference: &Isometry3<f64>,
        status: &mut u32,
    ) -> Vector6<f64> {
        let c = &self.config;
        let offset = rotate6(&self.base_from_world, &pose_difference(grip, reference));
        let lin = deadband(offset.fixed_rows::<3>(0).into_owned(), c.rate_deadband_m);
        let ang = deadband(offset.fixed_rows::<3>(3).into_owned(), c.rate_deadband_rad);
        let s = &c.rate_scale;
        let (lin, sat_l) = clip_norm(
            Vector3::new(lin.x * s[0], lin.y * s[1], lin.z * s[2]),
            c.rate_max_linear,
        );
        let (ang, sat_a) = clip_norm(
            Vector3::new(ang.x * s[3], ang.y * s[4], ang.z * s[5]),
            c.rate_max_angular,
        );
        if sat_l || sat_a {
            *status |= rt_status::RATE_SATURATED;
        }
        let r = &c.command_rotation;
        let (lin, ang) = (r * lin, r * ang);
        Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
    }

    /// Pose mode: the scaled grip pose relative to the reference, rotated
    /// into the CRF, applied to the base pose.
    fn pose_command(
        &self,
        grip: &Isometry3<f64>,
        reference: &Isometry3<f64>,
        base: &Isometry3<f64>,
    ) -> Isometry3<f64> {
        let c = &self.config;
        let d = rotate6(&self.crf_from_world, &pose_difference(grip, reference));
        let dp = d.fixed_rows::<3>(0) * c.pose_scale;
        let dr = UnitQuaternion::from_scaled_axis(d.fixed_rows::<3>(3) * c.pose_rotation_scale);
        Isometry3::from_parts(
            Translation3::from(base.translation.vector + dp),
            dr * base.rotation,
        )
    }
}

/// Radial deadband: the vector shortened by `band`, zero inside it
/// (continuous at the edge, so the command never steps).
fn deadband(v: Vector3<f64>, band: f64) -> Vector3<f64> {
    let n = v.norm();
    if n <= band {
        Vector3::zeros()
    } else {
        v * ((n - band) / n)
    }
}
