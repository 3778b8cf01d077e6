//! The status bit sets of reflex, each defined once and shared by every crate
//! that sets or reads it: the sample types (`reflex-msgs`), the slave
//! controller (`reflex-control`) and the JR3 model (`reflex-jr3`).
//!
//! A sample keeps its status word as a plain `u32` (the `#[repr(C)]` layout
//! is what crosses shared memory and lands in recordings); these types are
//! the typed view of that word: `from_bits_retain(sample.status)` to read,
//! `.bits()` to write. `from_bits_retain` keeps bits this build does not
//! know, so a newer peer's bits survive a round trip.
//!
//! Bit values are part of the recorded format: never renumber one, only add.
//!
//! The arms' joint counts live here too, as the one crate below both the
//! sample types and the iceoryx2-free crates (Merlin protocol, controllers,
//! scenario), which size their arrays by the same constants.

#![no_std]

use bitflags::bitflags;

/// Joints of the Merlin 6500 (the slave).
pub const MERLIN_JOINTS: usize = 6;
/// Joints (and motors) of the FreFlex (the master).
pub const FREFLEX_JOINTS: usize = 7;

bitflags! {
    /// Status word of a processed wrench: `reflex_msgs::Wrench::status` and
    /// the JR3 pipeline's output.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct WrenchStatus: u32 {
        /// Some raw channel is at the count limit, or the board said so.
        const SATURATED = 1 << 0;
        /// The sample is older than the reader's stale bound.
        const STALE = 1 << 1;
        /// A tare has completed since start-up: a bias is removed.
        const TARED = 1 << 2;
        /// A tare is being collected (the arm must stay unloaded). It clears
        /// on the sample that completes the tare, so "TARING seen, then a
        /// sample with TARING clear and TARED set" is the signal of a fresh
        /// tare.
        const TARING = 1 << 3;
        /// The board reported an error (bad gauge, cable), or the reader
        /// refused the sample.
        const SENSOR_ERROR = 1 << 4;
        /// The reader obeyed a tare command (`reflex tare`) before this
        /// sample. Recorded because the command arrives at a wall-clock
        /// moment: it is how `reflex replay` tares at the same sample.
        const TARE_COMMANDED = 1 << 5;
    }
}

impl WrenchStatus {
    /// Bits whose presence means the wrench must not be trusted for control.
    pub const FAULTS: Self = Self::SATURATED.union(Self::STALE).union(Self::SENSOR_ERROR);

    /// Whether any of [`Self::FAULTS`] is set.
    pub const fn is_fault(self) -> bool {
        self.intersects(Self::FAULTS)
    }
}

bitflags! {
    /// Status word of a raw JR3 sample (`reflex_msgs::Jr3Raw::status`), set
    /// by the sim or the board driver.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct Jr3RawStatus: u32 {
        /// At least one channel is at full scale.
        const SATURATED = 1 << 0;
        /// The board reports an error (bad sensor, cable).
        const SENSOR_ERROR = 1 << 1;
    }
}

bitflags! {
    /// Status word of the commanded master torque
    /// (`reflex_msgs::MasterTorque::status`).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct MasterTorqueStatus: u32 {
        /// At least one motor torque was clipped to its limit.
        const LIMITED = 1 << 0;
        /// Input was stale; only gravity compensation is applied.
        const STALE_INPUT = 1 << 1;
        /// System in fault: gravity only.
        const FAULT_HOLD = 1 << 2;
        /// The step saw the system ENGAGED. Recorded because the supervisor
        /// is not in lockstep: which `system/state` a step saw is otherwise
        /// lost, and `reflex replay` needs it.
        const SYSTEM_ENGAGED = 1 << 3;
    }
}

bitflags! {
    /// Status word of the slave: the controller's step output, copied into
    /// `reflex_msgs::SlaveState::status` by merlin-link, which adds
    /// [`LINK_DOWN`](Self::LINK_DOWN), [`SYSTEM_FAULT`](Self::SYSTEM_FAULT)
    /// and [`LINK_FAULT`](Self::LINK_FAULT) (bits the controller never sets).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct SlaveStatus: u32 {
        /// Not moving on command: decelerating to, or at, a hold (deadman
        /// released, invalid command, stale input or fault).
        const HOLDING = 1 << 0;
        /// A joint's rate was cut by its position limit (limit − margin).
        const JOINT_LIMIT = 1 << 1;
        /// The command, or the wrench with the wrench path on, was stale.
        const STALE_INPUT = 1 << 2;
        /// A system fault is reported, or the controller has latched one.
        const FAULT = 1 << 3;
        /// The serial link to the servo CPU is down.
        const LINK_DOWN = 1 << 4;
        /// Joint rates were scaled down to their rate limits.
        const RATE_LIMITED = 1 << 5;
        /// The damped (singular) solver path was used.
        const SINGULAR_DAMPED = 1 << 6;
        /// The command was flagged invalid (or its pose quaternion was not unit).
        const INVALID_COMMAND = 1 << 7;
        /// The deadman is released.
        const DEADMAN_RELEASED = 1 << 8;
        /// Inputs are good but engage is refused (rate not near zero, or no
        /// fresh deadman press since a fault).
        const AWAITING_ENGAGE = 1 << 9;
        /// The change of joint rate was cut to the acceleration limits.
        const ACCEL_LIMITED = 1 << 10;
        /// The cycle saw the system in FAULT (the controller's system-fault
        /// input from `system/state`; recorded because the supervisor is not
        /// in lockstep, so `reflex replay` can feed the same input).
        const SYSTEM_FAULT = 1 << 11;
        /// The link had a latched fault when the controller stepped (it
        /// holds the controller like a system fault).
        const LINK_FAULT = 1 << 12;
        /// Joint 0's commanded angle is at its limit − margin.
        const AT_LIMIT_0 = 1 << 16;
        /// Joint 1's commanded angle is at its limit − margin.
        const AT_LIMIT_1 = 1 << 17;
        /// Joint 2's commanded angle is at its limit − margin.
        const AT_LIMIT_2 = 1 << 18;
        /// Joint 3's commanded angle is at its limit − margin.
        const AT_LIMIT_3 = 1 << 19;
        /// Joint 4's commanded angle is at its limit − margin.
        const AT_LIMIT_4 = 1 << 20;
        /// Joint 5's commanded angle is at its limit − margin.
        const AT_LIMIT_5 = 1 << 21;
    }
}

impl SlaveStatus {
    /// Bit of [`AT_LIMIT_0`](Self::AT_LIMIT_0); joint i's at-limit bit is
    /// this + i.
    pub const AT_LIMIT_SHIFT: u32 = 16;
    /// Every per-joint at-limit bit.
    pub const AT_LIMIT: Self =
        Self::from_bits_retain(((1 << MERLIN_JOINTS) - 1) << Self::AT_LIMIT_SHIFT);

    /// The at-limit bit of joint `joint` (0-based); empty for `joint` ≥
    /// [`MERLIN_JOINTS`], which the Merlin does not have.
    pub const fn at_limit(joint: usize) -> Self {
        if joint < MERLIN_JOINTS {
            Self::from_bits_retain(1 << (Self::AT_LIMIT_SHIFT + joint as u32))
        } else {
            Self::empty()
        }
    }
}

bitflags! {
    /// Status word of a service heartbeat (`reflex_msgs::Health::status`).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub struct HealthStatus: u32 {
        /// The service reports a fault of its own.
        const FAULT = 1 << 0;
        /// The service is shutting down.
        const STOPPING = 1 << 1;
        /// The service sees the system in fault.
        const SYSTEM_FAULT = 1 << 2;
        /// With [`STOPPING`](Self::STOPPING): the service completed its run
        /// (a lockstep clock reached the scenario's end), so its exit ends the
        /// run cleanly.
        const FINISHED = 1 << 3;
        /// With [`FAULT`](Self::FAULT): the service still reports its fault
        /// (within the last `FAULT_ACTIVE_HOLD`, see the harness). A fault it
        /// no longer reports has gone, so `reflex reset` may clear the system.
        const FAULT_ACTIVE = 1 << 4;
        /// The service reports a warning: a loss it goes on without (the
        /// logger's recording on a full disk). Not a fault: the system keeps
        /// its state. Without [`FAULT`](Self::FAULT), `last_fault` holds the
        /// warning's text.
        const WARNING = 1 << 5;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Recordings store these words: the values may never move.
    #[test]
    fn bit_values_are_the_recorded_ones() {
        assert_eq!(WrenchStatus::SATURATED.bits(), 0x01);
        assert_eq!(WrenchStatus::STALE.bits(), 0x02);
        assert_eq!(WrenchStatus::TARED.bits(), 0x04);
        assert_eq!(WrenchStatus::TARING.bits(), 0x08);
        assert_eq!(WrenchStatus::SENSOR_ERROR.bits(), 0x10);
        assert_eq!(WrenchStatus::TARE_COMMANDED.bits(), 0x20);
        assert_eq!(WrenchStatus::FAULTS.bits(), 0x13);

        assert_eq!(Jr3RawStatus::SATURATED.bits(), 0x01);
        assert_eq!(Jr3RawStatus::SENSOR_ERROR.bits(), 0x02);

        assert_eq!(MasterTorqueStatus::LIMITED.bits(), 0x01);
        assert_eq!(MasterTorqueStatus::STALE_INPUT.bits(), 0x02);
        assert_eq!(MasterTorqueStatus::FAULT_HOLD.bits(), 0x04);
        assert_eq!(MasterTorqueStatus::SYSTEM_ENGAGED.bits(), 0x08);

        assert_eq!(SlaveStatus::HOLDING.bits(), 1 << 0);
        assert_eq!(SlaveStatus::JOINT_LIMIT.bits(), 1 << 1);
        assert_eq!(SlaveStatus::STALE_INPUT.bits(), 1 << 2);
        assert_eq!(SlaveStatus::FAULT.bits(), 1 << 3);
        assert_eq!(SlaveStatus::LINK_DOWN.bits(), 1 << 4);
        assert_eq!(SlaveStatus::RATE_LIMITED.bits(), 1 << 5);
        assert_eq!(SlaveStatus::SINGULAR_DAMPED.bits(), 1 << 6);
        assert_eq!(SlaveStatus::INVALID_COMMAND.bits(), 1 << 7);
        assert_eq!(SlaveStatus::DEADMAN_RELEASED.bits(), 1 << 8);
        assert_eq!(SlaveStatus::AWAITING_ENGAGE.bits(), 1 << 9);
        assert_eq!(SlaveStatus::ACCEL_LIMITED.bits(), 1 << 10);
        assert_eq!(SlaveStatus::SYSTEM_FAULT.bits(), 1 << 11);
        assert_eq!(SlaveStatus::LINK_FAULT.bits(), 1 << 12);
        assert_eq!(SlaveStatus::AT_LIMIT.bits(), 0x003f_0000);
        assert_eq!(SlaveStatus::all().bits(), 0x003f_1fff);

        assert_eq!(HealthStatus::FAULT.bits(), 0x01);
        assert_eq!(HealthStatus::STOPPING.bits(), 0x02);
        assert_eq!(HealthStatus::SYSTEM_FAULT.bits(), 0x04);
        assert_eq!(HealthStatus::FINISHED.bits(), 0x08);
        assert_eq!(HealthStatus::FAULT_ACTIVE.bits(), 0x10);
        assert_eq!(HealthStatus::WARNING.bits(), 0x20);
    }

    #[test]
    fn per_joint_at_limit_bits() {
        assert_eq!(SlaveStatus::at_limit(0), SlaveStatus::AT_LIMIT_0);
        assert_eq!(SlaveStatus::at_limit(5), SlaveStatus::AT_LIMIT_5);
        assert_eq!(SlaveStatus::at_limit(6), SlaveStatus::empty());
        assert_eq!(SlaveStatus::at_limit(usize::MAX), SlaveStatus::empty());
        let every = (0..6).fold(SlaveStatus::empty(), |a, j| a | SlaveStatus::at_limit(j));
        assert_eq!(every, SlaveStatus::AT_LIMIT);
    }

    #[test]
    fn unknown_bits_survive_the_typed_view() {
        let word = 0x8000_0004;
        let status = WrenchStatus::from_bits_retain(word);
        assert!(status.contains(WrenchStatus::TARED) && !status.is_fault());
        assert_eq!(status.bits(), word);
        assert!(WrenchStatus::from_bits_retain(0x10).is_fault());
    }
}
