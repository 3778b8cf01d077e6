//! The sample types of docs/architecture.md §3. Every one is `#[repr(C)]`, `Copy`, zeroed by
//! `Default`, starts with a [`Header`], uses SI units (m, rad, N, N·m, s), and
//! carries a versioned iceoryx2 type name: bump the `@vN` suffix on any layout
//! change so that two builds with different layouts refuse to connect.
//!
//! Conventions: quaternions are `[x, y, z, w]` (ROS / nalgebra storage order);
//! twists and wrenches are split into linear/angular (force/torque) triples;
//! joint arrays are ordered base → tip (Merlin: 6 joints, FreFlex: 7).

use iceoryx2::prelude::ZeroCopySend;

use crate::text::FixedText;

use reflex_status::{FREFLEX_JOINTS, MERLIN_JOINTS};
/// The typed views of the `status` words below (one definition per word,
/// shared with the controller and the JR3 model).
pub use reflex_status::{
    HealthStatus, Jr3RawStatus, MasterTorqueStatus, SlaveStatus, WrenchStatus,
};

/// JR3 channels (Fx, Fy, Fz, Mx, My, Mz).
pub const JR3_CHANNELS: usize = 6;
/// Capacity of fault-reason texts.
pub const REASON_CAPACITY: usize = 160;
/// Capacity of service-name texts.
pub const NAME_CAPACITY: usize = 48;

/// Fault reason text.
pub type ReasonText = FixedText<REASON_CAPACITY>;
/// Service name text.
pub type NameText = FixedText<NAME_CAPACITY>;

/// First field of every sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("reflex_msgs::Header@v1")]
pub struct Header {
    /// Per publisher, +1 each sample (filled by the runtime's publisher).
    pub seq: u64,
    /// The control tick this sample belongs to.
    pub tick: u64,
    /// System clock when produced: CLOCK_MONOTONIC (realtime) or tick × period (lockstep), ns.
    pub stamp_ns: u64,
    /// Stamp of the hardware sample this one derives from (end-to-end latency), ns.
    pub source_stamp_ns: u64,
}

/// A rigid-body pose: position (m) and unit quaternion `[x, y, z, w]`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::Pose@v1")]
pub struct Pose {
    /// Position, m.
    pub position: [f64; 3],
    /// Unit quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

/// A Cartesian rate: linear (m/s) and angular (rad/s).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::Twist@v1")]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: [f64; 3],
    /// Angular rate, rad/s.
    pub angular: [f64; 3],
}

/// A wrench: force (N) and moment (N·m).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::Wrench6@v1")]
pub struct Wrench6 {
    /// Force, N.
    pub force: [f64; 3],
    /// Moment, N·m, about the point named where the wrench is used.
    pub torque: [f64; 3],
}

impl Twist {
    /// `[vx, vy, vz, wx, wy, wz]`.
    pub fn to_array(&self) -> [f64; 6] {
        let (l, a) = (self.linear, self.angular);
        [l[0], l[1], l[2], a[0], a[1], a[2]]
    }
    /// From `[vx, vy, vz, wx, wy, wz]`.
    pub fn from_array(v: [f64; 6]) -> Self {
        Self {
            linear: [v[0], v[1], v[2]],
            angular: [v[3], v[4], v[5]],
        }
    }
}

impl Wrench6 {
    /// `[fx, fy, fz, mx, my, mz]`.
    pub fn to_array(&self) -> [f64; 6] {
        let (f, m) = (self.force, self.torque);
        [f[0], f[1], f[2], m[0], m[1], m[2]]
    }
    /// From `[fx, fy, fz, mx, my, mz]`.
    pub fn from_array(v: [f64; 6]) -> Self {
        Self {
            force: [v[0], v[1], v[2]],
            torque: [v[3], v[4], v[5]],
        }
    }
}

/// `hw/{master}/io`: FreFlex inputs as read by the I/O board (sim or driver).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::FreflexIo@v1")]
pub struct FreflexIo {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Motor pot angles, rad (motor side of the cable transmission).
    pub motor_angle: [f64; FREFLEX_JOINTS],
    /// Deadman switch held.
    pub deadman: bool,
    /// Index switch (re-anchors the reference pose in pose mode).
    pub index: bool,
    /// Reflect switch (operator enables force reflection).
    pub reflect: bool,
}

/// `hw/{master}/motor`: FreFlex motor torques sent to the amplifiers.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::MotorCommand@v1")]
pub struct MotorCommand {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Motor torques, N·m.
    pub torque: [f64; FREFLEX_JOINTS],
    /// Amplifiers enabled; when false the device applies no torque.
    pub enable: bool,
}

/// `hw/jr3/raw`: raw JR3 counts.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("reflex_msgs::Jr3Raw@v1")]
pub struct Jr3Raw {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Raw counts Fx, Fy, Fz, Mx, My, Mz (before decoupling and scaling).
    pub counts: [i32; JR3_CHANNELS],
    /// Bit set of [`Jr3RawStatus`].
    pub status: u32,
}

impl Jr3Raw {
    /// [`Jr3RawStatus::SATURATED`] as a raw word.
    pub const STATUS_SATURATED: u32 = Jr3RawStatus::SATURATED.bits();
    /// [`Jr3RawStatus::SENSOR_ERROR`] as a raw word.
    pub const STATUS_SENSOR_ERROR: u32 = Jr3RawStatus::SENSOR_ERROR.bits();

    /// The typed view of `status` (unknown bits kept).
    pub const fn status_flags(&self) -> Jr3RawStatus {
        Jr3RawStatus::from_bits_retain(self.status)
    }
}

/// `master/{master}/state`: FreFlex joint state and grip pose.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::MasterState@v2")]
pub struct MasterState {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Joint angles, rad (after the cable coupling).
    pub q: [f64; FREFLEX_JOINTS],
    /// Joint rates, rad/s.
    pub qd: [f64; FREFLEX_JOINTS],
    /// Grip pose in World.
    pub grip_pose: Pose,
    /// Reference (anchor) grip pose in World that rate/pose input is measured from.
    pub reference_pose: Pose,
    /// Deadman switch held.
    pub deadman: bool,
    /// Index switch (re-anchors the reference pose in pose mode).
    pub index: bool,
    /// Reflect switch (operator enables force reflection).
    pub reflect: bool,
    /// master-rt's status word of this step (`reflex_control::rt_status`:
    /// torque stale, motor limited, bad I/O, no slave pose, clutched, rate
    /// saturated) plus [`MasterState::STATUS_SYSTEM_ENGAGED`].
    pub status: u32,
}

impl MasterState {
    /// The step saw the system ENGAGED. Recorded because the supervisor is
    /// not in lockstep, so which `system/state` a step saw is otherwise
    /// lost (`reflex replay` feeds it back).
    pub const STATUS_SYSTEM_ENGAGED: u32 = 1 << 31;
}

/// `master/{master}/torque`: commanded FreFlex torques and each term, joint space, N·m.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::MasterTorque@v1")]
pub struct MasterTorque {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Total commanded joint torque (after limits).
    pub tau: [f64; FREFLEX_JOINTS],
    /// Task term J_HCᵀ F_W (force reflection).
    pub task: [f64; FREFLEX_JOINTS],
    /// Gravity compensation.
    pub gravity: [f64; FREFLEX_JOINTS],
    /// Return-to-centre spring (rate mode).
    pub return_to_centre: [f64; FREFLEX_JOINTS],
    /// Virtual walls for axis decoupling.
    pub walls: [f64; FREFLEX_JOINTS],
    /// Damping.
    pub damping: [f64; FREFLEX_JOINTS],
    /// Reflection ramp factor 0..1 (ramps in on engage, out on deadman release/fault).
    pub reflection_scale: f64,
    /// Bit set of [`MasterTorqueStatus`].
    pub status: u32,
}

impl MasterTorque {
    /// [`MasterTorqueStatus::LIMITED`] as a raw word.
    pub const STATUS_LIMITED: u32 = MasterTorqueStatus::LIMITED.bits();
    /// [`MasterTorqueStatus::STALE_INPUT`] as a raw word.
    pub const STATUS_STALE_INPUT: u32 = MasterTorqueStatus::STALE_INPUT.bits();
    /// [`MasterTorqueStatus::FAULT_HOLD`] as a raw word.
    pub const STATUS_FAULT_HOLD: u32 = MasterTorqueStatus::FAULT_HOLD.bits();

    /// The typed view of `status` (unknown bits kept).
    pub const fn status_flags(&self) -> MasterTorqueStatus {
        MasterTorqueStatus::from_bits_retain(self.status)
    }
}

/// Teleop command mode.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TeleopMode {
    /// `TeleopCommand::twist` is the commanded MRF rate in CRF.
    Rate = 0,
    /// `TeleopCommand::pose` is the target MRF pose in CRF.
    Pose = 1,
}

/// `teleop/{slave}/command`: operator command to the slave.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::TeleopCommand@v1")]
pub struct TeleopCommand {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// `TeleopMode as u32` (0 rate, 1 pose); anything else is invalid input.
    pub mode: u32,
    /// Commanded Cartesian rate of MRF in CRF (rate mode). Zero when invalid.
    pub twist: Twist,
    /// Target MRF pose in CRF (pose mode).
    pub pose: Pose,
    /// Operator deadman switch held.
    pub deadman: bool,
    /// False when the command must not move the slave (deadman released, stale, fault).
    pub valid: bool,
}

impl TeleopCommand {
    /// The decoded mode, or `None` for an unknown value.
    pub fn mode(&self) -> Option<TeleopMode> {
        match self.mode {
            0 => Some(TeleopMode::Rate),
            1 => Some(TeleopMode::Pose),
            _ => None,
        }
    }
}

/// `slave/{slave}/wrench`: the measured wrench in S, MRF and CRF.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::Wrench@v1")]
pub struct Wrench {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// In the sensor frame S, about its origin.
    pub s: Wrench6,
    /// In MRF axes, about the MRF origin.
    pub mrf: Wrench6,
    /// In CRF axes, about the MRF origin (what the slave exerts on the environment).
    pub crf: Wrench6,
    /// Bit set of [`WrenchStatus`].
    pub status: u32,
}

impl Wrench {
    /// [`WrenchStatus::SATURATED`] as a raw word.
    pub const STATUS_SATURATED: u32 = WrenchStatus::SATURATED.bits();
    /// [`WrenchStatus::STALE`] as a raw word.
    pub const STATUS_STALE: u32 = WrenchStatus::STALE.bits();
    /// [`WrenchStatus::TARED`] as a raw word.
    pub const STATUS_TARED: u32 = WrenchStatus::TARED.bits();
    /// [`WrenchStatus::TARING`] as a raw word.
    pub const STATUS_TARING: u32 = WrenchStatus::TARING.bits();
    /// [`WrenchStatus::SENSOR_ERROR`] as a raw word.
    pub const STATUS_SENSOR_ERROR: u32 = WrenchStatus::SENSOR_ERROR.bits();
    /// [`WrenchStatus::TARE_COMMANDED`] as a raw word.
    pub const STATUS_TARE_COMMANDED: u32 = WrenchStatus::TARE_COMMANDED.bits();

    /// The typed view of `status` (unknown bits kept).
    pub const fn status_flags(&self) -> WrenchStatus {
        WrenchStatus::from_bits_retain(self.status)
    }
}

/// `slave/{slave}/jr3_command`: a request to the JR3 reader (`reflex tare`).
/// Sporadic; the channel keeps no history, so a late-joining reader never
/// re-runs an old command.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("reflex_msgs::Jr3Command@v1")]
pub struct Jr3Command {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// `Jr3Command::TARE`; any other value is refused by the reader.
    pub command: u32,
}

impl Jr3Command {
    /// Start a tare at the tick the reader receives this (arm unloaded).
    pub const TARE: u32 = 1;
}

/// Which resolved-rate solver produced the joint rates.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverPath {
    /// LU with partial pivoting.
    Lu = 0,
    /// Damped least squares / SVD near a singularity.
    Damped = 1,
}

/// `slave/{slave}/state`: Merlin state and each control path's contribution.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::SlaveState@v2")]
pub struct SlaveState {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// Measured joint angles, rad.
    pub q: [f64; MERLIN_JOINTS],
    /// Measured joint rates, rad/s.
    pub qd: [f64; MERLIN_JOINTS],
    /// Commanded joint angles sent to the servo CPU, rad.
    pub q_cmd: [f64; MERLIN_JOINTS],
    /// Commanded joint rates, rad/s.
    pub qd_cmd: [f64; MERLIN_JOINTS],
    /// MRF pose in CRF.
    pub mrf_pose: Pose,
    /// Operator-rate path Ẋ_HC (CRF).
    pub xdot_rate: Twist,
    /// Pose-error path.
    pub xdot_pose: Twist,
    /// Wrench path Ẋ_F = K_F (F_C − F_M).
    pub xdot_force: Twist,
    /// Sum after gains and switches (before speed scaling).
    pub xdot_total: Twist,
    /// Condition number of the Jacobian.
    pub condition_number: f64,
    /// Damping λ of the resolved-rate solve (0 on the LU path).
    pub damping: f64,
    /// Speed scale 0..1 applied near singularities.
    pub speed_scale: f64,
    /// `SolverPath as u32`.
    pub solver: u32,
    /// Bit set of [`SlaveStatus`]: the controller's word plus `LINK_DOWN`.
    pub status: u32,
    /// Serial link error counters since start.
    pub crc_errors: u32,
    /// Packets rejected for anything other than CRC (stuffing, size, length, type, fields).
    pub framing_errors: u32,
    /// Accepted frames with a seq anomaly (gap, repeat, out of order).
    pub sequence_errors: u32,
    /// Bytes merlin-link has written to the serial port since it opened it
    /// (lockstep: the sim reads exactly these before its next step).
    pub host_tx_bytes: u64,
}

impl SlaveState {
    /// [`SlaveStatus::HOLDING`] as a raw word.
    pub const STATUS_HOLDING: u32 = SlaveStatus::HOLDING.bits();
    /// [`SlaveStatus::JOINT_LIMIT`] as a raw word.
    pub const STATUS_JOINT_LIMIT: u32 = SlaveStatus::JOINT_LIMIT.bits();
    /// [`SlaveStatus::STALE_INPUT`] as a raw word.
    pub const STATUS_STALE_INPUT: u32 = SlaveStatus::STALE_INPUT.bits();
    /// [`SlaveStatus::FAULT`] as a raw word.
    pub const STATUS_FAULT: u32 = SlaveStatus::FAULT.bits();
    /// [`SlaveStatus::LINK_DOWN`] as a raw word.
    pub const STATUS_LINK_DOWN: u32 = SlaveStatus::LINK_DOWN.bits();
    /// [`SlaveStatus::RATE_LIMITED`] as a raw word.
    pub const STATUS_RATE_LIMITED: u32 = SlaveStatus::RATE_LIMITED.bits();

    /// The typed view of `status` (unknown bits kept).
    pub const fn status_flags(&self) -> SlaveStatus {
        SlaveStatus::from_bits_retain(self.status)
    }
}

/// System state machine value (docs/architecture.md §6).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SystemMode {
    /// No motion commanded: the slave holds.
    Disabled = 0,
    /// Deadman pressed with a near-zero command: the slave follows the operator.
    Engaged = 1,
    /// A watchdog or safety rule tripped; latched until a reset with the deadman released.
    Fault = 2,
}

/// `system/state`: published by the supervisor at 100 Hz and on change.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::SystemState@v1")]
pub struct SystemState {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// `SystemMode as u32`.
    pub state: u32,
    /// Deadman as seen by the supervisor.
    pub deadman: bool,
    /// +1 on every state change (so a subscriber sees transitions it missed).
    pub transition: u64,
    /// Reason of the latched fault (empty unless in fault).
    pub fault_reason: ReasonText,
}

impl SystemState {
    /// Decoded state; an unknown value reads as `Fault` (never trust bad input).
    pub fn mode(&self) -> SystemMode {
        match self.state {
            0 => SystemMode::Disabled,
            1 => SystemMode::Engaged,
            _ => SystemMode::Fault,
        }
    }
}

/// `system/health/{service}`: heartbeat of one service, 100 Hz.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::Health@v1")]
pub struct Health {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// OS process id of the service.
    pub pid: u32,
    /// Bit set of [`HealthStatus`].
    pub status: u32,
    /// Steps done.
    pub cycles: u64,
    /// Steps that started or finished after their deadline (realtime mode).
    pub deadline_misses: u64,
    /// Longest step, ns.
    pub max_cycle_ns: u64,
    /// Mean step, ns.
    pub mean_cycle_ns: u64,
    /// Samples lost on inputs (seq gaps seen).
    pub lost_samples: u64,
    /// Service name.
    pub service: NameText,
    /// Last fault the service reported (empty if none); with
    /// [`Health::STATUS_WARNING`] and no [`Health::STATUS_FAULT`], its warning.
    pub last_fault: ReasonText,
}

impl Health {
    /// [`HealthStatus::FAULT`] as a raw word.
    pub const STATUS_FAULT: u32 = HealthStatus::FAULT.bits();
    /// [`HealthStatus::STOPPING`] as a raw word.
    pub const STATUS_STOPPING: u32 = HealthStatus::STOPPING.bits();
    /// [`HealthStatus::SYSTEM_FAULT`] as a raw word.
    pub const STATUS_SYSTEM_FAULT: u32 = HealthStatus::SYSTEM_FAULT.bits();
    /// [`HealthStatus::FINISHED`] as a raw word.
    pub const STATUS_FINISHED: u32 = HealthStatus::FINISHED.bits();
    /// [`HealthStatus::FAULT_ACTIVE`] as a raw word.
    pub const STATUS_FAULT_ACTIVE: u32 = HealthStatus::FAULT_ACTIVE.bits();
    /// [`HealthStatus::WARNING`] as a raw word.
    pub const STATUS_WARNING: u32 = HealthStatus::WARNING.bits();

    /// The typed view of `status` (unknown bits kept).
    pub const fn status_flags(&self) -> HealthStatus {
        HealthStatus::from_bits_retain(self.status)
    }
}

/// `sim/truth`: ground truth from the simulator (sim only).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("reflex_msgs::SimTruth@v2")]
pub struct SimTruth {
    /// Seq, tick and stamps of this sample.
    pub header: Header,
    /// True contact wrench on the tool, CRF axes, about the MRF origin.
    pub contact_wrench_crf: Wrench6,
    /// Wrench the master grip applies to the operator's hand, World axes.
    pub hand_wrench: Wrench6,
    /// True Merlin joint angles, rad.
    pub merlin_q: [f64; MERLIN_JOINTS],
    /// True Merlin joint rates, rad/s.
    pub merlin_qd: [f64; MERLIN_JOINTS],
    /// True FreFlex joint angles, rad.
    pub freflex_q: [f64; FREFLEX_JOINTS],
    /// True FreFlex joint rates, rad/s.
    pub freflex_qd: [f64; FREFLEX_JOINTS],
    /// True MRF pose in CRF.
    pub mrf_pose: Pose,
    /// Tool touches a surface.
    pub in_contact: bool,
    /// Bytes the simulated servo CPU has written to the Merlin serial port
    /// since the sim started (lockstep: the host reads exactly these before
    /// stepping this tick, so the serial link keeps the lockstep clock).
    pub servo_tx_bytes: u64,
}
