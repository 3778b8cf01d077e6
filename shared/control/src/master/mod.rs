//! The master site's control cores (paper Fig. 8): [`MasterRt`](rt::MasterRt),
//! the master real-time unit's law (pots → joints → grip pose → teleop
//! command; torque command → motor torques, with its own gravity-only
//! fallback), and [`ForceReflection`](reflection::ForceReflection), the
//! force-reflection processor's law (slave wrench → grip wrench → joint
//! torques, plus gravity, return-to-centre, walls and damping, ramped and
//! rate limited). Pure: no I/O, no heap in `step`.
//!
//! Frames: World (z up); the FreFlex Base, whose axes are the "master axes"
//! (parallel to World in the shipped arm file); the slave's CRF. R, the
//! command rotation, maps master-axis vectors to CRF-axis vectors.

pub mod config;
pub mod reflection;
pub mod rt;

use nalgebra::{Isometry3, SVector, UnitQuaternion, Vector3, Vector6};
use reflex_kinematics::dynamics::GravityModel;
use reflex_kinematics::{ArmSpec, Jacobian, ToolInFixedFrame};
use reflex_status::FREFLEX_JOINTS;

pub use config::{MAX_VELOCITY_WINDOW, MasterConfig, MasterMode, MasterOverrides};

/// Joint-space vector of the FreFlex.
pub type Joints = SVector<f64, FREFLEX_JOINTS>;

/// The system state as a master core sees it (`system/state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SupervisorState {
    /// No `system/state` received yet: treated as not engaged.
    Unknown,
    /// Disabled: the slave holds.
    Disabled,
    /// Engaged: the slave follows the operator.
    Engaged,
    /// Fault latched: the master goes to gravity-only.
    Fault,
}

impl SupervisorState {
    /// The system is engaged.
    pub fn engaged(self) -> bool {
        self == SupervisorState::Engaged
    }

    /// The system is in fault.
    pub fn fault(self) -> bool {
        self == SupervisorState::Fault
    }
}

/// Why a master core could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MasterSetupError {
    /// The arm's chain does not have exactly 7 joints.
    #[error("{origin}: the master cores need a 7-joint arm, this one has {dof}")]
    NotSevenJoints {
        /// The path the arm spec was loaded from.
        origin: String,
        /// Number of joints the arm has.
        dof: usize,
    },
    /// Something the cores need is absent from the arm file.
    #[error("{origin}: {what} is required by the master cores")]
    Missing {
        /// The path the arm spec was loaded from.
        origin: String,
        /// The missing table or key (`frames.grip_in_wrist`, `[coupling]`, …).
        what: &'static str,
    },
    /// A per-motor torque limit of the arm file is not finite and > 0, or
    /// there are not 7 of them.
    #[error("{origin}: dynamics.motor_torque_limit_nm: expected 7 finite limits > 0, got {got:?}")]
    MotorLimits {
        /// The path the arm spec was loaded from.
        origin: String,
        /// The limits given.
        got: Vec<f64>,
    },
    /// The control period `dt` (s) is not finite or not > 0.
    #[error("control period {0} s: expected a finite period > 0")]
    Period(f64),
    /// The master config is invalid (file, key and what was expected).
    #[error(transparent)]
    Config(#[from] reflex_config::ConfigError),
}

/// The grip's pose and Jacobian in World from the 7 joint angles: the arm's
/// chain, `grip_in_wrist` and frame 0's placement in World.
#[derive(Clone, Copy, Debug)]
pub struct GripKinematics {
    grip: ToolInFixedFrame<FREFLEX_JOINTS>,
    world_from_base: UnitQuaternion<f64>,
}

impl GripKinematics {
    /// From the FreFlex arm file.
    pub fn from_arm(arm: &ArmSpec) -> Result<Self, MasterSetupError> {
        let chain = arm
            .chain
            .as_seven()
            .ok_or_else(|| MasterSetupError::NotSevenJoints {
                origin: arm.origin.clone(),
                dof: arm.dof(),
            })?;
        let grip = arm
            .frames
            .grip_in_wrist
            .ok_or_else(|| MasterSetupError::Missing {
                origin: arm.origin.clone(),
                what: "frames.grip_in_wrist",
            })?;
        Ok(Self {
            grip: ToolInFixedFrame::new(chain, &grip, &arm.frames.frame0_in_world()),
            world_from_base: arm.frames.base_in_world.rotation,
        })
    }

    /// The grip's pose in World and the 6×7 Jacobian of the grip point, World axes.
    #[inline]
    pub fn grip(&self, q: &Joints) -> (Isometry3<f64>, Jacobian<FREFLEX_JOINTS>) {
        self.grip.pose_and_jacobian(q)
    }

    /// The rotation from master (Base) axes to World axes.
    pub fn world_from_base(&self) -> &UnitQuaternion<f64> {
        &self.world_from_base
    }
}

/// The arm's gravity model with the config's mass scale; an error when the
/// arm file has no dynamics.
pub fn gravity_model(
    arm: &ArmSpec,
    mass_scale: f64,
) -> Result<GravityModel<FREFLEX_JOINTS>, MasterSetupError> {
    GravityModel::from_arm7(arm, mass_scale).ok_or_else(|| MasterSetupError::Missing {
        origin: arm.origin.clone(),
        what: "[[links]] and [dynamics] (link masses for the gravity model)",
    })
}

/// Both halves of a 6-vector rotated by `r`.
#[inline]
pub(crate) fn rotate6(r: &UnitQuaternion<f64>, v: &Vector6<f64>) -> Vector6<f64> {
    let a = r * v.fixed_rows::<3>(0).into_owned();
    let b = r * v.fixed_rows::<3>(3).into_owned();
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// `v` scaled down so its norm is at most `max` (direction kept).
#[inline]
pub(crate) fn clip_norm(v: Vector3<f64>, max: f64) -> (Vector3<f64>, bool) {
    let n = v.norm();
    if n > max {
        (v * (max / n), true)
    } else {
        (v, false)
    }
}

/// Moves `current` toward `target` by at most `step` (a ramp that never steps).
#[inline]
pub(crate) fn approach(current: f64, target: f64, step: f64) -> f64 {
    if current < target {
        (current + step).min(target)
    } else {
        (current - step).max(target)
    }
}

/// Elapsed seconds between two step times, the nominal period on the first
/// step; capped so a stall does not finish a ramp at once.
#[inline]
pub(crate) fn elapsed_s(last_ns: Option<u64>, now_ns: u64, period_s: f64) -> f64 {
    match last_ns {
        None => period_s,
        Some(last) => (now_ns.saturating_sub(last) as f64 * 1e-9).min(MAX_STEP_S),
    }
}

/// The longest step a ramp or a rate limit accounts for, s.
pub const MAX_STEP_S: f64 = 0.05;
