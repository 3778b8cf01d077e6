//! Status bits of a processed sample (`Jr3Output::status`, and the `status`
//! word of `reflex_msgs::Wrench`). Bits 0–2 have the values and names of
//! `reflex_msgs::Wrench::STATUS_*`; bits 3–4 are this crate's additions.

/// Some raw channel is at the count limit, or the board said so.
pub const SATURATED: u32 = 1 << 0;
/// The sample is older than `status.stale_after_s`.
pub const STALE: u32 = 1 << 1;
/// A tare has completed: the bias is removed.
pub const TARED: u32 = 1 << 2;
/// A tare is being collected (the sensor must stay unloaded).
pub const TARING: u32 = 1 << 3;
/// The board reports a sensor error (bad gauge, cable).
pub const SENSOR_ERROR: u32 = 1 << 4;

/// Bits whose presence means the wrench must not be trusted for control.
pub const FAULT_MASK: u32 = SATURATED | STALE | SENSOR_ERROR;

/// `Jr3Raw::status` bits the sim or driver sets on the raw sample (values of
/// `reflex_msgs::Jr3Raw::STATUS_*`).
pub const RAW_SATURATED: u32 = 1 << 0;
pub const RAW_SENSOR_ERROR: u32 = 1 << 1;

/// Whether `status` holds any fault bit.
pub fn is_fault(status: u32) -> bool {
    status & FAULT_MASK != 0
}
