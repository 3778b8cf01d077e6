//! Byte-time arithmetic: what a frame costs on an 8N1 line, and whether a link
//! rate fits the baud rate.

use crate::frame::{FRAME_OVERHEAD_BYTES, FrameType};
use std::time::Duration;

/// 8N1: one start bit, eight data bits, one stop bit.
pub const BITS_PER_BYTE_8N1: u32 = 10;

/// Highest share of a direction's byte capacity `check_link_rate` allows. The
/// rest absorbs an occasional extra frame (a `Fault`) and timing jitter, so
/// that the transmit queue drains instead of growing.
pub const MAX_LINK_LOAD: f64 = 0.9;

/// Frames each direction carries every link cycle: the host sends one
/// `JointTargets`, the servo answers with one `JointState`. Heartbeats are
/// sent only while no such stream runs, so they do not count.
pub const CYCLE_HOST_TO_SERVO: [FrameType; 1] = [FrameType::JointTargets];
/// See [`CYCLE_HOST_TO_SERVO`].
pub const CYCLE_SERVO_TO_HOST: [FrameType; 1] = [FrameType::JointState];

/// Bytes a frame of type `frame_type` occupies on the wire, delimiters included.
pub const fn frame_wire_bytes(frame_type: FrameType) -> usize {
    frame_type.payload_len() + FRAME_OVERHEAD_BYTES
}

/// Time `bytes` take at `baud` with 8N1, rounded up to the nanosecond;
/// `Duration::MAX` at baud 0.
pub fn wire_time(bytes: usize, baud: u32) -> Duration {
    if baud == 0 {
        return Duration::MAX;
    }
    let bits = bytes as u128 * u128::from(BITS_PER_BYTE_8N1);
    let nanos = (bits * 1_000_000_000).div_ceil(u128::from(baud));
    let secs = nanos / 1_000_000_000;
    match u64::try_from(secs) {
        // The remainder is < 1e9, so it fits u32.
        Ok(secs) => Duration::new(secs, (nanos % 1_000_000_000) as u32),
        Err(_) => Duration::MAX,
    }
}

/// Time one frame of `frame_type` takes at `baud` (8N1).
pub fn frame_time(frame_type: FrameType, baud: u32) -> Duration {
    wire_time(frame_wire_bytes(frame_type), baud)
}

/// The highest cycle rate (Hz) at which one direction of a `baud` 8N1 line can
/// carry `frames_per_cycle_each_way` every cycle at 100 % load: 0 at baud 0,
/// infinite for an empty list.
pub fn max_frame_rate(baud: u32, frames_per_cycle_each_way: &[FrameType]) -> f64 {
    let bytes: usize = frames_per_cycle_each_way
        .iter()
        .map(|&t| frame_wire_bytes(t))
        .sum();
    if bytes == 0 {
        return f64::INFINITY;
    }
    f64::from(baud) / f64::from(BITS_PER_BYTE_8N1) / bytes as f64
}

/// What a link rate costs at a baud rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkBudget {
    /// Line rate, bits/s.
    pub baud: u32,
    /// Link cycle rate asked for, Hz.
    pub rate_hz: f64,
    /// Host → servo bytes per cycle.
    pub host_to_servo_bytes: usize,
    /// Servo → host bytes per cycle.
    pub servo_to_host_bytes: usize,
    /// Share of capacity used by the busier direction (0..1 fits).
    pub load: f64,
    /// Highest rate at this baud within [`MAX_LINK_LOAD`], Hz.
    pub max_rate_hz: f64,
}

/// A link rate the baud rate cannot carry, or nonsense settings.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LinkRateError {
    /// Baud rate 0.
    #[error("baud rate 0 cannot carry any frame")]
    ZeroBaud,
    /// Rate not finite or not positive.
    #[error("link rate {rate_hz} Hz is not a positive finite number")]
    BadRate {
        /// The rate given.
        rate_hz: f64,
    },
    /// Too fast for the baud.
    #[error(
        "link rate {:.1} Hz needs {:.1} % of a {} baud 8N1 line ({} bytes per cycle servo→host, {} host→servo, 10 bits per byte); the limit is {:.0} %, so at most {:.1} Hz at this baud",
        budget.rate_hz, budget.load * 100.0, budget.baud, budget.servo_to_host_bytes,
        budget.host_to_servo_bytes, MAX_LINK_LOAD * 100.0, budget.max_rate_hz
    )]
    TooFast {
        /// The arithmetic.
        budget: LinkBudget,
    },
}

/// Checks that `rate_hz` cycles per second (one `JointTargets` out, one
/// `JointState` back per cycle) fit a `baud` 8N1 line within
/// [`MAX_LINK_LOAD`] in both directions.
pub fn check_link_rate(baud: u32, rate_hz: f64) -> Result<LinkBudget, LinkRateError> {
    if baud == 0 {
        return Err(LinkRateError::ZeroBaud);
    }
    if !rate_hz.is_finite() || rate_hz <= 0.0 {
        return Err(LinkRateError::BadRate { rate_hz });
    }
    let host_to_servo_bytes: usize = CYCLE_HOST_TO_SERVO
        .iter()
        .map(|&t| frame_wire_bytes(t))
        .sum();
    let servo_to_host_bytes: usize = CYCLE_SERVO_TO_HOST
        .iter()
        .map(|&t| frame_wire_bytes(t))
        .sum();
    let full_rate =
        max_frame_rate(baud, &CYCLE_HOST_TO_SERVO).min(max_frame_rate(baud, &CYCLE_SERVO_TO_HOST));
    let budget = LinkBudget {
        baud,
        rate_hz,
        host_to_servo_bytes,
        servo_to_host_bytes,
        load: rate_hz / full_rate,
        max_rate_hz: full_rate * MAX_LINK_LOAD,
    };
    if budget.load > MAX_LINK_LOAD {
        Err(LinkRateError::TooFast { budget })
    } else {
        Ok(budget)
    }
}
