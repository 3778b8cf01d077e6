//! Helpers of the master-core tests: the FreFlex arm file, the shipped
//! `[master]` config, a start pose and input builders.
#![allow(dead_code)]

use nalgebra::{Isometry3, Vector6};
use reflex_control::{
    ForceReflection, Joints, MasterConfig, MasterRt, MasterRtInputs, ReflectionInputs,
    SlaveWrenchInput, SupervisorState, TorqueCommand,
};
use reflex_kinematics::ArmSpec;

pub const DEG: f64 = std::f64::consts::PI / 180.0;
/// The 1 kHz haptic period.
pub const DT: f64 = 0.001;
pub const DT_NS: u64 = 1_000_000;

pub fn freflex() -> ArmSpec {
    ArmSpec::from_toml_str(
        include_str!("../../../../config/arms/freflex.toml"),
        "config/arms/freflex.toml",
    )
    .expect("the shipped arm file parses")
}

pub fn shipped_master() -> MasterConfig {
    MasterConfig::from_toml_str(
        include_str!("../../../../config/control.toml"),
        "config/control.toml",
    )
    .expect("the shipped control config parses")
}

/// The FreFlex start, [−5, 40, 10, −90, 10, 100, 0] deg.
pub fn start_q() -> Joints {
    Joints::from([-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]) * DEG
}

/// Motor angles that give joint angles `q` (θ = C⁻¹ q).
pub fn motors_for(q: &Joints) -> [f64; 7] {
    let c = freflex().coupling.expect("coupling");
    c.motors_from_joints(q).into()
}

pub fn rt(config: MasterConfig) -> MasterRt {
    MasterRt::new(config, &freflex(), DT).expect("valid master-rt setup")
}

pub fn reflection(config: MasterConfig) -> ForceReflection {
    ForceReflection::new(config, &freflex(), DT).expect("valid force-reflection setup")
}

/// Inputs of tick `k` at joint angles `q`, switches as given, no torque.
pub fn rt_inputs(k: u64, q: &Joints, deadman: bool, system: SupervisorState) -> MasterRtInputs {
    MasterRtInputs {
        now_ns: k * DT_NS,
        motor_angles: motors_for(q),
        deadman,
        index: false,
        reflect: true,
        torque: None,
        slave_pose: None,
        system,
    }
}

/// A torque command stamped at tick `k`.
pub fn torque_at(k: u64, tau: Joints) -> TorqueCommand {
    TorqueCommand {
        tau: tau.into(),
        stamp_ns: k * DT_NS,
    }
}

/// Reflection inputs of tick `k` at rest at `q`, reference `reference`,
/// slave wrench `crf` fresh at this tick.
pub fn fr_inputs(
    k: u64,
    q: &Joints,
    reference: Isometry3<f64>,
    crf: Vector6<f64>,
    deadman: bool,
    system: SupervisorState,
) -> ReflectionInputs {
    ReflectionInputs {
        now_ns: k * DT_NS,
        q: *q,
        qd: Joints::zeros(),
        reference,
        deadman,
        reflect: true,
        wrench: Some(SlaveWrenchInput {
            crf,
            stamp_ns: k * DT_NS,
            ok: true,
        }),
        system,
    }
}

/// A config with only the task and gravity terms (no assists).
pub fn task_only() -> MasterConfig {
    let mut c = shipped_master();
    c.rtc_force_n = 0.0;
    c.wall_stiffness_n_per_m = 0.0;
    c.damping_ns_per_m = 0.0;
    c.damping_nms_per_rad = 0.0;
    c
}
