//! Why the host link latched a fault. Every variant is `Copy` (no strings),
//! so latching and reporting one allocates nothing; `Display` names the
//! values involved.

use std::fmt;

use reflex_control::SlaveFault;
use reflex_merlin_proto::{
    ConversionError, FaultCode, HOST_STATE_TIMEOUT_MS, HandshakeError, ServoStatus,
};

/// A latched link fault (docs/merlin-link.md §6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LinkFault {
    /// The servo's heartbeat disagrees with this end (protocol version or
    /// encoder scale); the link never enables.
    Handshake(HandshakeError),
    /// No valid `JointState` for longer than [`HOST_STATE_TIMEOUT_MS`].
    StateTimeout {
        /// Time since the last valid `JointState`, ms.
        elapsed_ms: u64,
    },
    /// A servo frame's seq moved backwards: the servo restarted and lost
    /// its state.
    ServoRestart {
        /// The seq that arrived.
        seq: u8,
    },
    /// The servo sent a `Fault` frame.
    Servo {
        /// What went wrong.
        code: FaultCode,
        /// Joint index 0..=5, or `None` when the fault is not joint-specific.
        joint: Option<u8>,
        /// Code-specific detail (see each `FaultCode`).
        value: i32,
    },
    /// A `JointState` carries FAULT_LATCHED (the `Fault` frame was lost, or
    /// the fault did not clear on RESET_FAULTS).
    ServoLatched {
        /// The servo status word of that `JointState`.
        status: ServoStatus,
        /// The code of the last `Fault` frame seen, if any.
        last_code: Option<FaultCode>,
    },
    /// The serial port failed (read or write error, hang-up).
    Port(std::io::ErrorKind),
    /// The commanded angles cannot be sent as encoder counts.
    Target(ConversionError),
    /// The slave controller latched a fault.
    Controller(SlaveFault),
}

impl LinkFault {
    /// A handshake refusal: never cleared by a reset.
    pub fn is_handshake(&self) -> bool {
        matches!(self, Self::Handshake(_))
    }
}

impl fmt::Display for LinkFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Handshake(e) => write!(f, "Merlin link handshake refused: {e}"),
            Self::StateTimeout { elapsed_ms } => write!(
                f,
                "Merlin link: no valid JointState for {elapsed_ms} ms (limit {HOST_STATE_TIMEOUT_MS} ms)"
            ),
            Self::ServoRestart { seq } => write!(
                f,
                "Merlin link: servo frame seq {seq} is out of order: the servo CPU restarted"
            ),
            Self::Servo { code, joint, value } => {
                write!(f, "Merlin servo fault {} ({code})", code.0)?;
                if let Some(j) = joint {
                    write!(f, " on joint {}", u32::from(*j) + 1)?;
                }
                write!(f, ", value {value}")
            }
            Self::ServoLatched { status, last_code } => {
                write!(
                    f,
                    "Merlin servo reports a latched fault (status 0x{:06x}",
                    status.bits()
                )?;
                match last_code {
                    Some(code) => write!(f, ", last fault {} ({code}))", code.0),
                    None => write!(f, ", its Fault frame was not received)"),
                }
            }
            Self::Port(kind) => write!(f, "Merlin serial port failed: {kind}"),
            Self::Target(e) => write!(f, "Merlin link: commanded angle not sendable: {e}"),
            Self::Controller(e) => write!(f, "slave controller fault: {e}"),
        }
    }
}

impl std::error::Error for LinkFault {}
