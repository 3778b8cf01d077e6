//! Recorded reflex samples read back: serde mirrors of the `reflex_msgs`
//! sample types, decoded from a recording's CDR bodies by field order (the
//! recorded schema mirrors each struct field by field, `records`), for the
//! tools and tests that read recordings (`reflex report`, the e2e tests).
//! Each field means what the same field of the `reflex_msgs` type means.
//! To get the `reflex_msgs` types themselves back, bit for bit (`reflex
//! replay`), use [`crate::records::decode_sample`].

// The fields are the sample types' own, documented there; repeating 80 field
// docs here would only drift from them.
#![allow(missing_docs)]

use serde::Deserialize;

/// `reflex_msgs/msg/Header`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Header {
    pub seq: u64,
    pub tick: u64,
    pub stamp_ns: u64,
    pub source_stamp_ns: u64,
}

impl Header {
    /// `stamp_ns` in s (simulated time in lockstep).
    pub fn t(&self) -> f64 {
        self.stamp_ns as f64 * 1e-9
    }
}

/// `reflex_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

/// `reflex_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Twist {
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

/// `reflex_msgs/msg/Wrench6`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Wrench6 {
    pub force: [f64; 3],
    pub torque: [f64; 3],
}

/// `reflex_msgs/msg/SimTruth`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct SimTruth {
    pub header: Header,
    pub contact_wrench_crf: Wrench6,
    pub hand_wrench: Wrench6,
    pub merlin_q: [f64; 6],
    pub merlin_qd: [f64; 6],
    pub freflex_q: [f64; 7],
    pub freflex_qd: [f64; 7],
    pub mrf_pose: Pose,
    pub in_contact: bool,
    pub servo_tx_bytes: u64,
}

/// `reflex_msgs/msg/Wrench` (the JR3 reader's output).
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Wrench {
    pub header: Header,
    pub s: Wrench6,
    pub mrf: Wrench6,
    pub crf: Wrench6,
    pub status: u32,
}

/// `reflex_msgs/msg/SlaveState`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct SlaveState {
    pub header: Header,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub q_cmd: [f64; 6],
    pub qd_cmd: [f64; 6],
    pub mrf_pose: Pose,
    pub xdot_rate: Twist,
    pub xdot_pose: Twist,
    pub xdot_force: Twist,
    pub xdot_total: Twist,
    pub condition_number: f64,
    pub damping: f64,
    pub speed_scale: f64,
    pub solver: u32,
    pub status: u32,
    pub crc_errors: u32,
    pub framing_errors: u32,
    pub sequence_errors: u32,
    pub host_tx_bytes: u64,
}

/// `reflex_msgs/msg/TeleopCommand`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct TeleopCommand {
    pub header: Header,
    pub mode: u32,
    pub twist: Twist,
    pub pose: Pose,
    pub deadman: bool,
    pub valid: bool,
}

/// `reflex_msgs/msg/MasterTorque`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct MasterTorque {
    pub header: Header,
    pub tau: [f64; 7],
    pub task: [f64; 7],
    pub gravity: [f64; 7],
    pub return_to_centre: [f64; 7],
    pub walls: [f64; 7],
    pub damping: [f64; 7],
    pub reflection_scale: f64,
    pub status: u32,
}

/// `reflex_msgs/msg/SystemState`.
#[derive(Debug, Clone, Deserialize)]
pub struct SystemState {
    pub header: Header,
    pub state: u32,
    pub deadman: bool,
    pub transition: u64,
    pub fault_reason: String,
}

/// `reflex_msgs/msg/Health`.
#[derive(Debug, Clone, Deserialize)]
pub struct Health {
    pub header: Header,
    pub pid: u32,
    pub status: u32,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub max_cycle_ns: u64,
    pub mean_cycle_ns: u64,
    pub lost_samples: u64,
    pub service: String,
    pub last_fault: String,
}

/// `reflex_msgs/msg/MasterState`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct MasterState {
    pub header: Header,
    pub q: [f64; 7],
    pub qd: [f64; 7],
    pub grip_pose: Pose,
    pub reference_pose: Pose,
    pub deadman: bool,
    pub index: bool,
    pub reflect: bool,
    pub status: u32,
}

/// `reflex_msgs/msg/MotorCommand`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct MotorCommand {
    pub header: Header,
    pub torque: [f64; 7],
    pub enable: bool,
}
