//! Status bits of a processed sample (`Jr3Output::status`, which the reader
//! publishes as the `status` word of `reflex_msgs::Wrench`): the bits of
//! [`WrenchStatus`], here as raw words. The raw sample's bits are those of
//! [`Jr3RawStatus`].

pub use reflex_status::{Jr3RawStatus, WrenchStatus};

/// [`WrenchStatus::SATURATED`]: some raw channel is at the count limit, or
/// the board said so.
pub const SATURATED: u32 = WrenchStatus::SATURATED.bits();
/// [`WrenchStatus::STALE`]: the sample is older than `status.stale_after_s`.
pub const STALE: u32 = WrenchStatus::STALE.bits();
/// [`WrenchStatus::TARED`]: a tare has completed, the bias is removed.
pub const TARED: u32 = WrenchStatus::TARED.bits();
/// [`WrenchStatus::TARING`]: a tare is being collected (the sensor must stay
/// unloaded).
pub const TARING: u32 = WrenchStatus::TARING.bits();
/// [`WrenchStatus::SENSOR_ERROR`]: the board reports a sensor error (bad
/// gauge, cable).
pub const SENSOR_ERROR: u32 = WrenchStatus::SENSOR_ERROR.bits();

/// [`WrenchStatus::FAULTS`]: bits whose presence means the wrench must not be
/// trusted for control.
pub const FAULT_MASK: u32 = WrenchStatus::FAULTS.bits();

/// [`Jr3RawStatus::SATURATED`], set by the sim or driver on the raw sample.
pub const RAW_SATURATED: u32 = Jr3RawStatus::SATURATED.bits();
/// [`Jr3RawStatus::SENSOR_ERROR`], set by the driver on the raw sample.
pub const RAW_SENSOR_ERROR: u32 = Jr3RawStatus::SENSOR_ERROR.bits();

/// Whether `status` holds any fault bit.
pub fn is_fault(status: u32) -> bool {
    WrenchStatus::from_bits_retain(status).is_fault()
}
