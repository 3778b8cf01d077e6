//! The Merlin servo link: a framed binary protocol over RS-232 between the
//! host (`reflex-merlin-link`) and the Merlin servo CPU (simulated by
//! `reflex-sim`). The real "High Speed Host Interface" format is not public;
//! this one is specified in `docs/merlin-link.md`.
//!
//! Pure encode/decode over byte slices: no I/O, no heap in the per-frame path.
//!
//! - [`encode`] / [`FrameWriter`] write a frame into a caller buffer;
//! - [`Decoder`] takes byte chunks of any size, yields frames, resynchronises
//!   after garbage and counts CRC, framing and sequence errors;
//! - [`LinkConfig`] parses `config/merlin-link.toml` (port, baud, encoder scale);
//! - [`EncoderScale`] converts radians ↔ encoder counts;
//! - [`frame_wire_bytes`], [`frame_time`], [`max_frame_rate`] and
//!   [`check_link_rate`] do the byte-time arithmetic.

mod crc;
mod decode;
mod frame;
mod link_config;
mod scale;
mod status;
mod timing;

pub use crc::{CRC16_CHECK, CRC16_INIT, CRC16_POLY, crc16, crc16_update};
pub use decode::{DecodeError, Decoder, DecoderStats, Event, Feed, Received, SeqCheck};
pub use frame::{
    CRC_LEN, Direction, EncodeError, FRAME_OVERHEAD_BYTES, Fault, FaultCode, Frame, FrameType,
    FrameWriter, HEADER_LEN, Heartbeat, JointState, JointTargets, MAX_BODY_LEN,
    MAX_FRAME_WIRE_BYTES, MAX_PAYLOAD_LEN, MAX_RAW_PAYLOAD_LEN, Message, encode, encode_raw,
};
pub use link_config::{DEFAULT_BAUD, LinkConfig, PortDevice};
pub use scale::{
    ConversionError, DEFAULT_COUNTS_PER_REV, EncoderScale, MAX_COUNTS_PER_REV, ScaleError,
};
pub use status::{ServoStatus, TargetFlags};
pub use timing::{
    BITS_PER_BYTE_8N1, CYCLE_HOST_TO_SERVO, CYCLE_SERVO_TO_HOST, LinkBudget, LinkRateError,
    MAX_LINK_LOAD, check_link_rate, frame_time, frame_wire_bytes, max_frame_rate, wire_time,
};

/// Protocol version carried in every heartbeat.
pub const PROTOCOL_VERSION: u8 = 1;

/// Default servo loop period (the unit of `JointState::servo_tick`); the
/// servo announces its actual period in its heartbeat.
pub const DEFAULT_SERVO_PERIOD_US: u32 = 1_000;

/// The servo holds position and latches `COMMAND_TIMEOUT` when no valid
/// `JointTargets` arrived for longer than this while enabled and tracking
/// (5 cycles at 250 Hz).
pub const SERVO_COMMAND_TIMEOUT_MS: u32 = 20;

/// The host latches a link fault when no valid `JointState` arrived for
/// longer than this (12 cycles at 250 Hz; longer than the servo's timeout, so
/// the arm already holds when the host gives up).
pub const HOST_STATE_TIMEOUT_MS: u32 = 50;

/// Either side sends a heartbeat when it has sent nothing else for this long;
/// the servo sends a `JointState` at this period when no commands arrive.
pub const IDLE_PERIOD_MS: u32 = 100;

/// A peer whose heartbeat disagrees with this end.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HandshakeError {
    /// Different protocol versions.
    #[error("peer speaks Merlin link protocol version {peer}, this end version {PROTOCOL_VERSION}")]
    ProtocolVersion {
        /// The peer's version.
        peer: u8,
    },
    /// Different encoder scaling.
    #[error(
        "peer's encoder scale fingerprint is 0x{peer:04x}, this end's 0x{local:04x}: counts per revolution differ"
    )]
    ScaleMismatch {
        /// The peer's fingerprint.
        peer: u16,
        /// This end's fingerprint.
        local: u16,
    },
}

impl Heartbeat {
    /// This end's heartbeat for `scale`, `period_us` and `uptime_ms`.
    pub fn new(scale: &EncoderScale, period_us: u32, uptime_ms: u32) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            period_us,
            uptime_ms,
            scale_fingerprint: scale.fingerprint(),
        }
    }

    /// Checks that a peer's heartbeat agrees with this end's version and scale.
    pub fn check(&self, local: &EncoderScale) -> Result<(), HandshakeError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(HandshakeError::ProtocolVersion {
                peer: self.protocol_version,
            });
        }
        let local = local.fingerprint();
        if self.scale_fingerprint != local {
            return Err(HandshakeError::ScaleMismatch {
                peer: self.scale_fingerprint,
                local,
            });
        }
        Ok(())
    }
}
