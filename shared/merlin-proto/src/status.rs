//! Bit fields: the host's command flags and the servo's status word.
//! Reserved bits must be zero; a frame with one set is refused, so that a
//! newer peer's meaning is never silently ignored.

use reflex_status::MERLIN_JOINTS;

/// Command flags of `JointTargets`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct TargetFlags(u8);

impl TargetFlags {
    /// Drives enabled. Clear: the servo holds its current position (brakes on
    /// a real arm) and ignores the targets.
    pub const ENABLE: u8 = 1 << 0;
    /// Hold the position measured when HOLD was first seen; targets ignored.
    pub const HOLD: u8 = 1 << 1;
    /// Request to clear latched faults (acted on once per frame carrying it;
    /// the servo clears only faults whose cause is gone).
    pub const RESET_FAULTS: u8 = 1 << 2;
    /// Every defined bit.
    pub const ALL: u8 = Self::ENABLE | Self::HOLD | Self::RESET_FAULTS;

    /// No flag set: servo disabled, holding.
    pub const fn empty() -> Self {
        Self(0)
    }

    /// Flags from wire bits, or `None` when a reserved bit is set.
    pub const fn from_bits(bits: u8) -> Option<Self> {
        if bits & !Self::ALL == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    /// Wire bits.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// These flags with `flag` set or cleared (`flag` is one of the consts;
    /// undefined bits are masked off).
    #[must_use]
    pub const fn with(self, flag: u8, on: bool) -> Self {
        let flag = flag & Self::ALL;
        Self(if on { self.0 | flag } else { self.0 & !flag })
    }

    /// ENABLE is set.
    pub const fn enable(self) -> bool {
        self.0 & Self::ENABLE != 0
    }

    /// HOLD is set.
    pub const fn hold(self) -> bool {
        self.0 & Self::HOLD != 0
    }

    /// RESET_FAULTS is set.
    pub const fn reset_faults(self) -> bool {
        self.0 & Self::RESET_FAULTS != 0
    }
}

/// Status word of `JointState`.
///
/// | bits   | meaning |
/// |--------|---------|
/// | 0      | ENABLED: drives on |
/// | 1      | HOLDING: holding position (host HOLD, disable, timeout or fault) |
/// | 2      | TRACKING: following the host's targets |
/// | 3      | FAULT_LATCHED: a fault latched; cleared by RESET_FAULTS |
/// | 4      | COMMAND_TIMEOUT: commands stopped for longer than the timeout |
/// | 5      | ESTOP: emergency stop active |
/// | 6      | HAS_COMMAND: a `JointTargets` was accepted since boot (`ack_seq` valid) |
/// | 8..14  | AT_LIMIT of joint 0..5 |
/// | 16..22 | JOINT_FAULT of joint 0..5 |
/// | others | reserved, zero |
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct ServoStatus(u32);

impl ServoStatus {
    /// Drives on.
    pub const ENABLED: u32 = 1 << 0;
    /// Holding position.
    pub const HOLDING: u32 = 1 << 1;
    /// Following the host's targets.
    pub const TRACKING: u32 = 1 << 2;
    /// A fault is latched.
    pub const FAULT_LATCHED: u32 = 1 << 3;
    /// Commands stopped for longer than the command timeout.
    pub const COMMAND_TIMEOUT: u32 = 1 << 4;
    /// Emergency stop active.
    pub const ESTOP: u32 = 1 << 5;
    /// `ack_seq` is valid.
    pub const HAS_COMMAND: u32 = 1 << 6;
    /// First bit of the six per-joint at-limit bits.
    pub const AT_LIMIT_SHIFT: u32 = 8;
    /// First bit of the six per-joint fault bits.
    pub const JOINT_FAULT_SHIFT: u32 = 16;
    const JOINT_MASK: u32 = (1 << MERLIN_JOINTS) - 1;
    /// Every defined bit.
    pub const ALL: u32 = 0x7F
        | (Self::JOINT_MASK << Self::AT_LIMIT_SHIFT)
        | (Self::JOINT_MASK << Self::JOINT_FAULT_SHIFT);

    /// Status from wire bits, or `None` when a reserved bit is set.
    pub const fn from_bits(bits: u32) -> Option<Self> {
        if bits & !Self::ALL == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    /// Wire bits.
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// This status with `flag` (one of the single-bit consts) set or cleared.
    #[must_use]
    pub const fn with(self, flag: u32, on: bool) -> Self {
        let flag = flag & Self::ALL;
        Self(if on { self.0 | flag } else { self.0 & !flag })
    }

    /// This status with joint `joint`'s at-limit bit set or cleared
    /// (`joint` ≥ 6 is ignored).
    #[must_use]
    pub const fn with_at_limit(self, joint: usize, on: bool) -> Self {
        if joint >= MERLIN_JOINTS {
            return self;
        }
        self.with(1 << (Self::AT_LIMIT_SHIFT + joint as u32), on)
    }

    /// This status with joint `joint`'s fault bit set or cleared
    /// (`joint` ≥ 6 is ignored).
    #[must_use]
    pub const fn with_joint_fault(self, joint: usize, on: bool) -> Self {
        if joint >= MERLIN_JOINTS {
            return self;
        }
        self.with(1 << (Self::JOINT_FAULT_SHIFT + joint as u32), on)
    }

    const fn has(self, flag: u32) -> bool {
        self.0 & flag != 0
    }

    /// Drives on.
    pub const fn enabled(self) -> bool {
        self.has(Self::ENABLED)
    }
    /// Holding position.
    pub const fn holding(self) -> bool {
        self.has(Self::HOLDING)
    }
    /// Following the host's targets.
    pub const fn tracking(self) -> bool {
        self.has(Self::TRACKING)
    }
    /// A fault is latched.
    pub const fn fault_latched(self) -> bool {
        self.has(Self::FAULT_LATCHED)
    }
    /// Commands stopped for longer than the timeout.
    pub const fn command_timeout(self) -> bool {
        self.has(Self::COMMAND_TIMEOUT)
    }
    /// Emergency stop active.
    pub const fn estop(self) -> bool {
        self.has(Self::ESTOP)
    }
    /// `ack_seq` is valid.
    pub const fn has_command(self) -> bool {
        self.has(Self::HAS_COMMAND)
    }
    /// Joint `joint` is at a limit (false for `joint` ≥ 6).
    pub const fn at_limit(self, joint: usize) -> bool {
        joint < MERLIN_JOINTS && self.has(1 << (Self::AT_LIMIT_SHIFT + joint as u32))
    }
    /// Joint `joint` has a servo fault (false for `joint` ≥ 6).
    pub const fn joint_fault(self, joint: usize) -> bool {
        joint < MERLIN_JOINTS && self.has(1 << (Self::JOINT_FAULT_SHIFT + joint as u32))
    }
    /// Bit i set when joint i is at a limit.
    pub const fn at_limit_mask(self) -> u8 {
        ((self.0 >> Self::AT_LIMIT_SHIFT) & Self::JOINT_MASK) as u8
    }
    /// Bit i set when joint i has a servo fault.
    pub const fn joint_fault_mask(self) -> u8 {
        ((self.0 >> Self::JOINT_FAULT_SHIFT) & Self::JOINT_MASK) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reserved_bits_are_refused() {
        assert!(TargetFlags::from_bits(TargetFlags::ALL).is_some());
        assert!(TargetFlags::from_bits(1 << 3).is_none());
        assert!(ServoStatus::from_bits(ServoStatus::ALL).is_some());
        assert!(ServoStatus::from_bits(1 << 7).is_none());
        assert!(ServoStatus::from_bits(1 << 14).is_none());
        assert!(ServoStatus::from_bits(1 << 31).is_none());
    }

    #[test]
    fn per_joint_bits() {
        let s = ServoStatus::default()
            .with_at_limit(2, true)
            .with_joint_fault(5, true)
            .with_at_limit(6, true);
        assert!(s.at_limit(2) && !s.at_limit(1) && !s.at_limit(6));
        assert!(s.joint_fault(5) && !s.joint_fault(0));
        assert_eq!(s.at_limit_mask(), 0b100);
        assert_eq!(s.joint_fault_mask(), 0b10_0000);
        assert_eq!(s.bits(), (1 << 10) | (1 << 21));
        let flags = TargetFlags::empty()
            .with(TargetFlags::ENABLE, true)
            .with(0x80, true);
        assert_eq!(flags.bits(), 1);
        assert!(flags.enable() && !flags.hold() && !flags.reset_faults());
    }
}
