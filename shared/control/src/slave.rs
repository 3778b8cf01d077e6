//! The slave Cartesian controller of paper Fig. 7 (docs/architecture.md §5–§6): the pure
//! control law `reflex-merlin-link` runs once per link cycle.
//!
//! Every path is a Cartesian rate of the MRF relative to the CRF, in CRF
//! coordinates, weighted per axis by a diagonal gain and behind a switch:
//! * operator rate (rate mode): Ẋ_R = K_R · Ẋ_HC;
//! * pose (pose mode): Ẋ_P = K_P · [p_cmd − p_act; rotvec(R_cmd R_actᵀ)],
//!   the actual pose ᶜ_M T from FK of the measured joint angles;
//! * wrench: Ẋ_F = K_F · (F_C − F_M), F_M the wrench the slave exerts on the
//!   environment (CRF axes, about the MRF origin).
//!
//! Their sum is resolved to joint rates through [`ResolvedRate`] with the
//! Jacobian of the MRF origin in CRF axes, speed-scaled, acceleration-limited,
//! kept inside the joint limits minus a margin and integrated to commanded
//! angles. Rate control plus force accommodation on the same axes is the
//! NTRFC: in free motion F_M = 0 and the arm moves at K_R Ẋ_HC; in steady
//! contact the sum is zero, so F_M = K_F⁻¹ K_R Ẋ_HC whatever the stiffness
//! of what is touched. Nothing here knows whether the arm is in contact.
//! Hybrid position/force control is zeros in K_R/K_P on the force axes and in
//! K_F on the motion axes.
//!
//! Safety (docs/architecture.md §6): the arm decelerates within the acceleration limits and
//! then holds its commanded angles exactly while the deadman is released, the
//! command is invalid or stale, the wrench is stale (when the wrench path is
//! on), the system reports a fault, or this controller has latched one (a
//! non-finite input or a failed solve). Motion resumes only on engage: deadman
//! pressed, inputs good, and the operator paths asking for nearly zero rate;
//! after a fault the deadman must also have been released since.

use nalgebra::{
    Isometry3, IsometryMatrix3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3, Vector6,
};
use reflex_kinematics::{ArmSpec, PreparedChain, pose_difference, rotate_jacobian};

use crate::config::SolverConfigError;
use crate::resolved_rate::{ResolvedRate, SolveError, SolvePath};
use crate::slave_config::SlaveConfig;

/// Bits of [`SlaveOutputs::status`]: [`reflex_status::SlaveStatus`] (shared with
/// `reflex_msgs::SlaveState::status`, so the service copies the word; bit 4,
/// link down, is the service's own) as raw words.
pub mod status {
    pub use reflex_status::SlaveStatus;

    /// [`SlaveStatus::HOLDING`]: not moving on command (decelerating to, or at, a hold).
    pub const HOLDING: u32 = SlaveStatus::HOLDING.bits();
    /// [`SlaveStatus::JOINT_LIMIT`]: a joint's rate was cut by its position limit.
    pub const JOINT_LIMIT: u32 = SlaveStatus::JOINT_LIMIT.bits();
    /// [`SlaveStatus::STALE_INPUT`]: the command, or the wrench with the wrench path on, was stale.
    pub const STALE_INPUT: u32 = SlaveStatus::STALE_INPUT.bits();
    /// [`SlaveStatus::FAULT`]: a system fault is reported, or this controller has latched one.
    pub const FAULT: u32 = SlaveStatus::FAULT.bits();
    /// [`SlaveStatus::RATE_LIMITED`]: joint rates were scaled down to their rate limits.
    pub const RATE_LIMITED: u32 = SlaveStatus::RATE_LIMITED.bits();
    /// [`SlaveStatus::SINGULAR_DAMPED`]: the damped (singular) solver path was used.
    pub const SINGULAR_DAMPED: u32 = SlaveStatus::SINGULAR_DAMPED.bits();
    /// [`SlaveStatus::INVALID_COMMAND`]: the command was flagged invalid (or its pose quaternion was not unit).
    pub const INVALID_COMMAND: u32 = SlaveStatus::INVALID_COMMAND.bits();
    /// [`SlaveStatus::DEADMAN_RELEASED`]: the deadman is released.
    pub const DEADMAN_RELEASED: u32 = SlaveStatus::DEADMAN_RELEASED.bits();
    /// [`SlaveStatus::AWAITING_ENGAGE`]: inputs are good but engage is refused.
    pub const AWAITING_ENGAGE: u32 = SlaveStatus::AWAITING_ENGAGE.bits();
    /// [`SlaveStatus::ACCEL_LIMITED`]: the change of joint rate was cut to the acceleration limits.
    pub const ACCEL_LIMITED: u32 = SlaveStatus::ACCEL_LIMITED.bits();
    /// Bit 16 + i: joint i's commanded angle is at its limit − margin.
    pub const AT_LIMIT_SHIFT: u32 = SlaveStatus::AT_LIMIT_SHIFT;
    /// [`SlaveStatus::AT_LIMIT`]: every per-joint at-limit bit.
    pub const AT_LIMIT_MASK: u32 = SlaveStatus::AT_LIMIT.bits();

    /// The at-limit bit of joint `joint` (0-based; 0 for `joint` ≥ 6).
    pub const fn at_limit(joint: usize) -> u32 {
        SlaveStatus::at_limit(joint).bits()
    }
}

/// A pose-command quaternion whose norm is further than this from 1 makes the
/// command invalid (a hold, not a fault: it is finite, just wrong).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// The reported condition number is capped here so every output is finite
/// (the solver reports ∞ at an exact singularity).
pub const REPORTED_COND_MAX: f64 = 1e12;

/// A joint this close (rad) to its limit − margin counts as at the limit.
const AT_LIMIT_TOLERANCE: f64 = 1e-9;

/// The operator's command (`TeleopCommand`), in CRF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OperatorCommand {
    /// Rate mode: Ẋ_HC, commanded twist of the MRF, m/s and rad/s.
    Rate(Vector6<f64>),
    /// Pose mode: commanded MRF pose ᶜ_T T; the quaternion must be unit
    /// (within [`QUATERNION_NORM_TOLERANCE`]).
    Pose {
        /// Commanded MRF origin in CRF, m.
        position: Vector3<f64>,
        /// Commanded MRF orientation in CRF (ᶜ_T R as a quaternion).
        orientation: Quaternion<f64>,
    },
}

/// Everything one step reads. Ages are how old the latest sample is at this
/// step (s), measured by the caller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveInputs {
    /// Measured joint angles, rad.
    pub q: Vector6<f64>,
    /// The operator's latest command (rate or pose mode).
    pub command: OperatorCommand,
    /// Deadman switch pressed; released means decelerate and hold.
    pub deadman: bool,
    /// `TeleopCommand::valid`.
    pub command_valid: bool,
    /// Age of the operator command, s; older than `SlaveConfig::command_stale_s`
    /// means hold.
    pub command_age_s: f64,
    /// F_M: the measured wrench the slave exerts on the environment, CRF
    /// axes, about the MRF origin (`Wrench::crf`), N and N·m.
    pub wrench: Vector6<f64>,
    /// Age of the wrench sample, s; with the wrench path on, older than
    /// `SlaveConfig::wrench_stale_s` means hold.
    pub wrench_age_s: f64,
    /// The system is in FAULT (supervisor) or the service saw one.
    pub system_fault: bool,
}

/// Which input was not finite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NonFiniteInput {
    /// [`SlaveInputs::q`], the measured joint angles.
    JointAngles,
    /// [`SlaveInputs::command`]: the rate twist, or the pose position or quaternion.
    Command,
    /// [`SlaveInputs::command_age_s`].
    CommandAge,
    /// [`SlaveInputs::wrench`], the measured wrench F_M.
    Wrench,
    /// [`SlaveInputs::wrench_age_s`].
    WrenchAge,
}

/// A fault latched by the controller; cleared only by
/// [`SlaveController::clear_fault`].
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SlaveFault {
    /// An input was NaN or infinite.
    #[error("non-finite input: {0:?}")]
    NonFinite(NonFiniteInput),
    /// The resolved-rate solve failed.
    #[error("resolved-rate solve failed: {0}")]
    Solver(SolveError),
}

/// One step's result. Field names follow `reflex_msgs::SlaveState`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveOutputs {
    /// Commanded joint angles for the servo CPU, rad.
    pub q_cmd: Vector6<f64>,
    /// Commanded joint rates (what was integrated into `q_cmd`), rad/s.
    pub qd_cmd: Vector6<f64>,
    /// MRF pose in CRF from the measured angles (the last finite one when
    /// this step's angles were not finite).
    pub mrf_pose: Isometry3<f64>,
    /// Ẋ_R = K_R Ẋ_HC (zero unless rate mode and the rate path is on).
    pub xdot_rate: Vector6<f64>,
    /// Ẋ_P = K_P · pose error (zero unless pose mode and the pose path is on).
    pub xdot_pose: Vector6<f64>,
    /// Ẋ_F = K_F (F_C − F_M) (zero when the wrench path is off).
    pub xdot_force: Vector6<f64>,
    /// Their sum, the solver's input (before speed scaling). The paths are
    /// computed even while holding, so a recording shows what is asked.
    pub xdot_total: Vector6<f64>,
    /// Condition number of the scaled Jacobian (see [`ResolvedRate`]),
    /// capped at [`REPORTED_COND_MAX`]; 0 when no solve ran.
    pub condition_number: f64,
    /// Damping λ of the solve (0 on the LU path).
    pub damping: f64,
    /// Speed scale the solver asked for (rate limits × singular slow-down);
    /// 0 when no solve ran.
    pub speed_scale: f64,
    /// The solver path, `None` when no solve ran (non-finite input or error).
    pub solver: Option<SolvePath>,
    /// Bit set of [`status`].
    pub status: u32,
    /// The latched fault, if any.
    pub fault: Option<SlaveFault>,
}

impl SlaveOutputs {
    /// `mrf_pose` orientation as `[x, y, z, w]` (`reflex_msgs::Pose`).
    pub fn mrf_orientation_xyzw(&self) -> [f64; 4] {
        let q = self.mrf_pose.rotation;
        [q.i, q.j, q.k, q.w]
    }

    /// `reflex_msgs::SolverPath` code: 0 LU, 1 damped; `None` if no solve.
    pub fn solver_code(&self) -> Option<u32> {
        self.solver.map(|p| match p {
            SolvePath::Lu | SolvePath::MinNorm => 0,
            SolvePath::Damped => 1,
        })
    }

    /// The arm was not moving on command this step (the [`status::HOLDING`] bit).
    pub fn holding(&self) -> bool {
        self.status & status::HOLDING != 0
    }
}

/// Why a controller could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SlaveSetupError {
    /// The arm's chain does not have exactly 6 joints.
    #[error("{origin}: the slave controller needs a 6-joint arm, this one has {dof}")]
    NotSixJoints {
        /// The path the arm spec was loaded from.
        origin: String,
        /// Number of joints the arm has.
        dof: usize,
    },
    /// A frame the controller needs is absent from the arm spec.
    #[error("{origin}: frames.{frame} is required by the slave controller")]
    MissingFrame {
        /// The path the arm spec was loaded from.
        origin: String,
        /// The missing `frames` entry (`mrf_in_wrist` or `crf_in_world`).
        frame: &'static str,
    },
    /// The link period `dt` (s) is not finite or not > 0.
    #[error("link period {0} s: expected a finite period > 0")]
    Period(f64),
    /// The joint margin leaves no range inside a joint's limits (min + margin ≥ max − margin).
    #[error("joint {joint}: margin {margin} rad leaves no range inside limits [{min}, {max}] rad")]
    Margin {
        /// Joint index, 0-based.
        joint: usize,
        /// The configured joint margin, rad.
        margin: f64,
        /// Lower joint limit, rad.
        min: f64,
        /// Upper joint limit, rad.
        max: f64,
    },
    /// An initial (reset) joint angle is not finite.
    #[error("initial joint angle {joint} is not finite: {value}")]
    InitialAngles {
        /// Joint index, 0-based.
        joint: usize,
        /// The non-finite angle.
        value: f64,
    },
    /// An engage threshold is not a finite rate > 0.
    #[error(
        "engage thresholds {} m/s, {} rad/s: expected finite rates > 0 (safety.engage_max_linear_rate, safety.engage_max_angular_rate)",
        .0.max_linear_rate,
        .0.max_angular_rate
    )]
    EngageLimits(EngageLimits),
    /// The slave config is invalid (file, key and what was expected).
    #[error(transparent)]
    Config(#[from] reflex_config::ConfigError),
    /// The solver's settings are invalid.
    #[error(transparent)]
    Solver(#[from] SolverConfigError),
}

/// The engage rule's thresholds: the controller starts moving only while the
/// operator paths (K_R Ẋ_HC + Ẋ_P) ask for at most these rates, so there is
/// no jump on engage. They are configured once, in `config/system.toml`
/// `[safety]` (the supervisor applies the same rule); the service passes
/// them with [`SlaveController::set_engage_limits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngageLimits {
    /// Largest linear rate to engage on, m/s (`safety.engage_max_linear_rate`).
    pub max_linear_rate: f64,
    /// Largest angular rate to engage on, rad/s (`safety.engage_max_angular_rate`).
    pub max_angular_rate: f64,
}

impl EngageLimits {
    /// The system config's values when `[safety]` omits them (5 mm/s,
    /// 0.01 rad/s): what a controller built without a system config uses.
    pub const DEFAULT: Self = Self {
        max_linear_rate: 0.005,
        max_angular_rate: 0.01,
    };
}

impl Default for EngageLimits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The Fig. 7 slave controller for a 6-joint arm (the Merlin). `step` does
/// no I/O and never allocates.
#[derive(Clone, Debug)]
pub struct SlaveController {
    config: SlaveConfig,
    engage: EngageLimits,
    solver: ResolvedRate<6>,
    chain: PreparedChain<6>,
    mrf_in_wrist: IsometryMatrix3<f64>,
    /// ᶜ₀R and ᶜP₀: frame 0 in CRF.
    crf_from_0_rotation: Matrix3<f64>,
    crf_from_0_translation: Vector3<f64>,
    /// Joint limits with the margin applied.
    lower: [f64; 6],
    upper: [f64; 6],
    dt: f64,
    q_cmd: Vector6<f64>,
    qd_cmd: Vector6<f64>,
    engaged: bool,
    /// Set by a fault, cleared by a deadman release after it: engage needs
    /// a fresh press.
    await_release: bool,
    fault: Option<SlaveFault>,
    last_pose: Isometry3<f64>,
}

impl SlaveController {
    /// Builds the controller for `arm` (its chain, limits, `mrf_in_wrist`
    /// and `crf_in_world`), link period `dt` (s), starting from the measured
    /// angles `q_initial` (commanded = measured, at rest, not engaged).
    pub fn new(
        config: SlaveConfig,
        arm: &ArmSpec,
        dt: f64,
        q_initial: Vector6<f64>,
    ) -> Result<Self, SlaveSetupError> {
        config.validate("slave config")?;
        let solver = ResolvedRate::new(config.resolved_rate_config())?;
        let chain = arm
            .chain
            .as_six()
            .ok_or_else(|| SlaveSetupError::NotSixJoints {
                origin: arm.origin.clone(),
                dof: arm.dof(),
            })?;
        let missing = |frame| SlaveSetupError::MissingFrame {
            origin: arm.origin.clone(),
            frame,
        };
        let mrf = arm
            .frames
            .mrf_in_wrist
            .ok_or_else(|| missing("mrf_in_wrist"))?;
        let crf_from_0 = arm
            .frames
            .frame0_in_crf()
            .ok_or_else(|| missing("crf_in_world"))?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SlaveSetupError::Period(dt));
        }
        let mut lower = [0.0; 6];
        let mut upper = [0.0; 6];
        for (i, limit) in chain.limits.iter().enumerate() {
            lower[i] = limit.min + config.joint_margin;
            upper[i] = limit.max - config.joint_margin;
            if lower[i] >= upper[i] {
                return Err(SlaveSetupError::Margin {
                    joint: i,
                    margin: config.joint_margin,
                    min: limit.min,
                    max: limit.max,
                });
            }
        }
        let mut controller = Self {
            config,
            engage: EngageLimits::DEFAULT,
            solver,
            chain: chain.prepared(),
            mrf_in_wrist: IsometryMatrix3::from_parts(
                mrf.translation,
                mrf.rotation.to_rotation_matrix(),
            ),
            crf_from_0_rotation: crf_from_0.rotation.to_rotation_matrix().into_inner(),
            crf_from_0_translation: crf_from_0.translation.vector,
            lower,
            upper,
            dt,
            q_cmd: q_initial,
            qd_cmd: Vector6::zeros(),
            engaged: false,
            await_release: false,
            fault: None,
            last_pose: Isometry3::identity(),
        };
        controller.reset(q_initial)?;
        Ok(controller)
    }

    /// Restarts from measured angles `q` (e.g. after the link reconnects):
    /// commanded = `q`, at rest, not engaged. A latched fault stays.
    pub fn reset(&mut self, q: Vector6<f64>) -> Result<(), SlaveSetupError> {
        if let Some((joint, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SlaveSetupError::InitialAngles { joint, value });
        }
        self.q_cmd = q;
        self.qd_cmd = Vector6::zeros();
        self.engaged = false;
        self.last_pose = self.mrf_pose(&q).0;
        Ok(())
    }

    /// Clears a latched fault (on `reflex reset`). Motion still needs a
    /// deadman release and a fresh press with near-zero rate.
    pub fn clear_fault(&mut self) {
        self.fault = None;
    }

    /// The validated settings this controller was built with.
    pub fn config(&self) -> &SlaveConfig {
        &self.config
    }

    /// Sets the engage thresholds (the system config's `[safety]`); until
    /// then [`EngageLimits::DEFAULT`] applies. Non-finite or negative values
    /// are refused and the thresholds stay as they were.
    pub fn set_engage_limits(&mut self, limits: EngageLimits) -> Result<(), SlaveSetupError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(limits.max_linear_rate) && ok(limits.max_angular_rate)) {
            return Err(SlaveSetupError::EngageLimits(limits));
        }
        self.engage = limits;
        Ok(())
    }

    /// The engage thresholds in force.
    pub fn engage_limits(&self) -> EngageLimits {
        self.engage
    }

    /// Link period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Commanded joint angles after the last step, rad.
    pub fn q_cmd(&self) -> &Vector6<f64> {
        &self.q_cmd
    }

    /// Commanded joint rates after the last step, rad/s.
    pub fn qd_cmd(&self) -> &Vector6<f64> {
        &self.qd_cmd
    }

    /// Moving on command (engaged and no hold condition at the last step).
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// The latched fault, if any; cleared only by [`Self::clear_fault`].
    pub fn fault(&self) -> Option<SlaveFault> {
        self.fault
    }

    /// The bounds commanded angles stay within: limits ∓ margin, rad.
    pub fn joint_bounds(&self) -> ([f64; 6], [f64; 6]) {
        (self.lower, self.upper)
    }

    /// MRF pose in CRF and the Jacobian of the MRF origin in CRF axes,
    /// ᶜJ = diag(ᶜ₀R, ᶜ₀R) ⁰J (the CRF is fixed relative to frame 0, so the
    /// point's velocity needs no shift).
    pub fn mrf_pose(&self, q: &Vector6<f64>) -> (Isometry3<f64>, nalgebra::Matrix6<f64>) {
        let fk = self.chain.fk_and_jacobian_of(q, &self.mrf_in_wrist);
        let r = self.crf_from_0_rotation * fk.rotation;
        let p = self.crf_from_0_rotation * fk.position + self.crf_from_0_translation;
        let pose = Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        );
        (
            pose,
            rotate_jacobian(&self.crf_from_0_rotation, &fk.jacobian),
        )
    }

    /// One link cycle.
    pub fn step(&mut self, input: &SlaveInputs) -> SlaveOutputs {
        let mut status = 0u32;
        let mut out = SlaveOutputs {
            q_cmd: self.q_cmd,
            qd_cmd: self.qd_cmd,
            mrf_pose: self.last_pose,
            xdot_rate: Vector6::zeros(),
            xdot_pose: Vector6::zeros(),
            xdot_force: Vector6::zeros(),
            xdot_total: Vector6::zeros(),
            condition_number: 0.0,
            damping: 0.0,
            speed_scale: 0.0,
            solver: None,
            status: 0,
            fault: None,
        };

        let finite = match non_finite_input(input) {
            Some(which) => {
                self.latch(SlaveFault::NonFinite(which));
                false
            }
            None => true,
        };

        let mut command_ok = input.command_valid;
        let mut operator_rate = Vector6::zeros();
        let mut solved_qdot = Vector6::zeros();
        let mut solved = false;
        if finite {
            let (pose, jacobian) = self.mrf_pose(&input.q);
            self.last_pose = pose;
            out.mrf_pose = pose;
            let c = &self.config;
            match input.command {
                OperatorCommand::Rate(twist) => {
                    if c.rate_path {
                        out.xdot_rate = c.k_rate.component_mul(&twist);
                    }
                }
                OperatorCommand::Pose {
                    position,
                    orientation,
                } => match unit_quaternion(&orientation) {
                    Some(rotation) => {
                        if c.pose_path {
                            let target = Isometry3::from_parts(position.into(), rotation);
                            out.xdot_pose =
                                c.k_pose.component_mul(&pose_difference(&target, &pose));
                        }
                    }
                    None => command_ok = false,
                },
            }
            if c.force_path {
                out.xdot_force = c.k_force.component_mul(&(c.wrench_cmd - input.wrench));
            }
            operator_rate = out.xdot_rate + out.xdot_pose;
            out.xdot_total = operator_rate + out.xdot_force;

            match self.solver.solve(&jacobian, &out.xdot_total) {
                Ok(sol) => {
                    out.condition_number = sol.cond.min(REPORTED_COND_MAX);
                    out.damping = sol.damping;
                    out.speed_scale = sol.scale;
                    out.solver = Some(sol.path);
                    if sol.path == SolvePath::Damped {
                        status |= status::SINGULAR_DAMPED;
                    }
                    if sol.rate_limit_scale < 1.0 {
                        status |= status::RATE_LIMITED;
                    }
                    solved_qdot = sol.scaled_qdot();
                    solved = true;
                }
                Err(e) => self.latch(SlaveFault::Solver(e)),
            }
        }

        // Hold conditions.
        let stale = finite
            && (input.command_age_s > self.config.command_stale_s
                || (self.config.force_path && input.wrench_age_s > self.config.wrench_stale_s));
        let faulted = self.fault.is_some() || input.system_fault;
        if stale {
            status |= status::STALE_INPUT;
        }
        if !command_ok {
            status |= status::INVALID_COMMAND;
        }
        if !input.deadman {
            status |= status::DEADMAN_RELEASED;
        }
        if faulted {
            status |= status::FAULT;
            self.await_release = true;
        } else if !input.deadman {
            self.await_release = false;
        }
        let hold = !input.deadman || !command_ok || stale || faulted || !solved;
        if hold {
            self.engaged = false;
        } else if !self.engaged {
            let near_zero = operator_rate.fixed_rows::<3>(0).norm() <= self.engage.max_linear_rate
                && operator_rate.fixed_rows::<3>(3).norm() <= self.engage.max_angular_rate;
            if near_zero && !self.await_release {
                self.engaged = true;
            } else {
                status |= status::AWAITING_ENGAGE;
            }
        }
        if !self.engaged {
            status |= status::HOLDING;
        }
        let desired = if self.engaged {
            solved_qdot
        } else {
            Vector6::zeros()
        };

        let qd = self.limit_rates(&desired, &mut status);
        self.integrate(qd, &mut status);
        out.q_cmd = self.q_cmd;
        out.qd_cmd = self.qd_cmd;
        out.status = status;
        out.fault = self.fault;
        out
    }

    fn latch(&mut self, fault: SlaveFault) {
        // The first fault is kept: it is the cause, later ones its echoes.
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
    }

    /// Acceleration, then velocity limits: the change from the last rate is
    /// scaled uniformly so that no joint exceeds its acceleration limit (the
    /// joint-space direction of the change, hence roughly the Cartesian one,
    /// is kept; a hold decelerates along the path it was on).
    fn limit_rates(&self, desired: &Vector6<f64>, status_bits: &mut u32) -> Vector6<f64> {
        let change = desired - self.qd_cmd;
        let mut fraction = 1.0f64;
        for i in 0..6 {
            let max_change = self.config.joint_accel_limits[i] * self.dt;
            let magnitude = change[i].abs();
            if magnitude > max_change {
                fraction = fraction.min(max_change / magnitude);
            }
        }
        if fraction < 1.0 {
            *status_bits |= status::ACCEL_LIMITED;
        }
        let mut qd = self.qd_cmd + change * fraction;
        for i in 0..6 {
            // Both ends are within the rate limits, so is their blend; the
            // clamp only guards against rounding.
            let limit = self.config.joint_rate_limits[i];
            qd[i] = qd[i].clamp(-limit, limit);
        }
        qd
    }

    /// Position limits, then q_cmd += q̇ dt. Toward a bound a joint's rate is
    /// capped by the braking curve √(2 a d) and by d/dt (d: distance left),
    /// so it stops at the bound, never beyond; away from it, it moves freely.
    fn integrate(&mut self, mut qd: Vector6<f64>, status_bits: &mut u32) {
        let dt = self.dt;
        for i in 0..6 {
            let q = self.q_cmd[i];
            let accel = self.config.joint_accel_limits[i];
            let (room, sign) = if qd[i] > 0.0 {
                ((self.upper[i] - q).max(0.0), 1.0)
            } else if qd[i] < 0.0 {
                ((q - self.lower[i]).max(0.0), -1.0)
            } else {
                (f64::INFINITY, 0.0)
            };
            if sign != 0.0 {
                let cap = (2.0 * accel * room).sqrt().min(room / dt);
                if qd[i].abs() > cap {
                    qd[i] = sign * cap;
                    *status_bits |= status::JOINT_LIMIT;
                }
            }
            let mut next = q + qd[i] * dt;
            // Rounding of q + (room/dt)·dt must not step past the bound; a
            // joint already outside (start-up) is not pulled in by a jump.
            if qd[i] > 0.0 {
                next = next.min(self.upper[i].max(q));
            } else if qd[i] < 0.0 {
                next = next.max(self.lower[i].min(q));
            }
            self.q_cmd[i] = next;
            if next >= self.upper[i] - AT_LIMIT_TOLERANCE
                || next <= self.lower[i] + AT_LIMIT_TOLERANCE
            {
                *status_bits |= status::at_limit(i);
            }
        }
        self.qd_cmd = qd;
    }
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn non_finite_input(input: &SlaveInputs) -> Option<NonFiniteInput> {
    let command_finite = match &input.command {
        OperatorCommand::Rate(t) => all_finite(t.as_slice()),
        OperatorCommand::Pose {
            position,
            orientation,
        } => all_finite(position.as_slice()) && all_finite(orientation.coords.as_slice()),
    };
    if !all_finite(input.q.as_slice()) {
        Some(NonFiniteInput::JointAngles)
    } else if !command_finite {
        Some(NonFiniteInput::Command)
    } else if !input.command_age_s.is_finite() {
        Some(NonFiniteInput::CommandAge)
    } else if !all_finite(input.wrench.as_slice()) {
        Some(NonFiniteInput::Wrench)
    } else if !input.wrench_age_s.is_finite() {
        Some(NonFiniteInput::WrenchAge)
    } else {
        None
    }
}

fn unit_quaternion(q: &Quaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let norm = q.norm();
    if (norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE {
        Some(UnitQuaternion::new_unchecked(q / norm))
    } else {
        None
    }
}
