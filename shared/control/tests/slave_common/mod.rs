//! Helpers of the slave-controller tests: the Merlin arm file, the shipped
//! control config, and a kinematic plant (the arm follows q_cmd exactly, one
//! link period late) with an optional frictionless plane contact.
#![allow(dead_code)]

use nalgebra::{Isometry3, Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveConfig, SlaveController, SlaveInputs, SlaveOutputs};
use reflex_kinematics::ArmSpec;

pub const DEG: f64 = std::f64::consts::PI / 180.0;

pub fn merlin() -> ArmSpec {
    ArmSpec::from_toml_str(
        include_str!("../../../../config/arms/merlin.toml"),
        "config/arms/merlin.toml",
    )
    .expect("the shipped arm file parses")
}

pub fn shipped_config() -> SlaveConfig {
    SlaveConfig::from_toml_str(
        include_str!("../../../../config/control.toml"),
        "config/control.toml",
    )
    .expect("the shipped control config parses")
}

/// The scenario start, [0, −45, 30, 0, 45, 0] deg.
pub fn home() -> Vector6<f64> {
    Vector6::new(0.0, -45.0, 30.0, 0.0, 45.0, 0.0) * DEG
}

pub fn controller(config: SlaveConfig, dt: f64, q0: Vector6<f64>) -> SlaveController {
    SlaveController::new(config, &merlin(), dt, q0).expect("valid setup")
}

/// A plane the MRF origin cannot pass without force: the slave pushes it
/// with F = −k_e·pen·n where pen is the depth behind the plane.
#[derive(Clone, Copy, Debug)]
pub struct Plane {
    /// Outward normal (unit, CRF).
    pub normal: Vector3<f64>,
    pub point: Vector3<f64>,
    pub stiffness: f64,
}

impl Plane {
    pub fn penetration(&self, p: &Vector3<f64>) -> f64 {
        (self.point - p).dot(&self.normal).max(0.0)
    }

    /// F_M: wrench the slave exerts on the plane, CRF axes, about the MRF
    /// origin (the contact point, so no moment).
    pub fn wrench(&self, p: &Vector3<f64>) -> Vector6<f64> {
        let f = -self.normal * (self.stiffness * self.penetration(p));
        Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0)
    }
}

/// Kinematic plant: measured angles are the previous commanded ones.
pub struct Plant {
    pub controller: SlaveController,
    pub q: Vector6<f64>,
    pub plane: Option<Plane>,
    pub t: f64,
}

impl Plant {
    pub fn new(controller: SlaveController, q0: Vector6<f64>) -> Self {
        Self {
            controller,
            q: q0,
            plane: None,
            t: 0.0,
        }
    }

    pub fn dt(&self) -> f64 {
        self.controller.dt()
    }

    /// MRF pose of the plant's (measured) angles.
    pub fn pose(&self) -> Isometry3<f64> {
        self.controller.mrf_pose(&self.q).0
    }

    pub fn position(&self) -> Vector3<f64> {
        self.pose().translation.vector
    }

    pub fn wrench(&self) -> Vector6<f64> {
        match self.plane {
            Some(plane) => plane.wrench(&self.position()),
            None => Vector6::zeros(),
        }
    }

    /// Good inputs for `command` at the plant's state (deadman on, valid,
    /// fresh, measured wrench from the plane).
    pub fn inputs(&self, command: OperatorCommand) -> SlaveInputs {
        SlaveInputs {
            q: self.q,
            command,
            deadman: true,
            command_valid: true,
            command_age_s: 0.0,
            wrench: self.wrench(),
            wrench_age_s: 0.0,
            system_fault: false,
        }
    }

    /// Steps the controller on `inputs`; the arm then follows q_cmd.
    pub fn step_with(&mut self, inputs: &SlaveInputs) -> SlaveOutputs {
        let out = self.controller.step(inputs);
        self.q = out.q_cmd;
        self.t += self.dt();
        out
    }

    pub fn step(&mut self, command: OperatorCommand) -> SlaveOutputs {
        let inputs = self.inputs(command);
        self.step_with(&inputs)
    }

    /// A rate command that is zero at first (engage) then `twist`.
    pub fn rate(&mut self, twist: Vector6<f64>) -> SlaveOutputs {
        self.step(OperatorCommand::Rate(twist))
    }
}

pub fn rate(twist: [f64; 6]) -> OperatorCommand {
    OperatorCommand::Rate(Vector6::from(twist))
}

pub fn assert_finite(out: &SlaveOutputs) {
    let vectors = [
        out.q_cmd,
        out.qd_cmd,
        out.xdot_rate,
        out.xdot_pose,
        out.xdot_force,
        out.xdot_total,
    ];
    for v in vectors {
        assert!(v.iter().all(|x| x.is_finite()), "non-finite output {v}");
    }
    assert!(
        out.mrf_pose
            .translation
            .vector
            .iter()
            .all(|x| x.is_finite())
    );
    assert!(out.mrf_pose.rotation.coords.iter().all(|x| x.is_finite()));
    assert!(out.condition_number.is_finite() && out.damping.is_finite());
    assert!(out.speed_scale.is_finite());
}
