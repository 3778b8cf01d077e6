//! What one step of the [`SlaveController`](super::SlaveController) reads
//! and writes, why a controller cannot be built, and the checks of its
//! inputs: the controller's interface, apart from the control law.

use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3, Vector6};

use crate::config::SolverConfigError;
use crate::resolved_rate::{SolveError, SolvePath};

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
/// [`SlaveController::clear_fault`](super::SlaveController::clear_fault).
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
    /// Condition number of the scaled Jacobian (see
    /// [`ResolvedRate`](crate::resolved_rate::ResolvedRate)), capped at
    /// [`REPORTED_COND_MAX`]; 0 when no solve ran.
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
/// them with [`SlaveController::set_engage_limits`](super::SlaveController::set_engage_limits).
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

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

pub(super) fn non_finite_input(input: &SlaveInputs) -> Option<NonFiniteInput> {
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

pub(super) fn unit_quaternion(q: &Quaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let norm = q.norm();
    if (norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE {
        Some(UnitQuaternion::new_unchecked(q / norm))
    } else {
        None
    }
}
