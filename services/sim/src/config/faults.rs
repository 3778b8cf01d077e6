//! The scenario's serial fault script, `[[world.faults]]`:
//!
//! ```toml
//! [[world.faults]]
//! at_s = 3.0          # simulated time of injection, s (≥ 0)
//! kind = "garbage"    # "garbage" | "drop_tx" | "drop_rx" | "close_port" | "estop" | "estop_release"
//! bytes = 64          # garbage, drop_tx, drop_rx only
//! ```
//!
//! - `garbage`: `bytes` seeded random bytes (zeros among them, so the
//!   host's decoder sees false delimiters) queued onto the servo's output;
//! - `drop_tx` / `drop_rx`: the next `bytes` servo → host / host → servo
//!   bytes are lost on the line;
//! - `close_port`: the sim closes the pseudo-terminal (the host must fault);
//! - `estop` / `estop_release`: the emergency-stop input is pressed / released.

use serde::Deserialize;

use crate::line::LINE_QUEUE_BYTES;

use super::{WorldError, world_err};

/// Largest `bytes` of a `drop_tx` / `drop_rx` fault (a minute at 921 600 baud).
pub const MAX_DROP_BYTES: u64 = 10_000_000;

/// What a scripted fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// Seeded random bytes onto the servo's output.
    Garbage { bytes: usize },
    /// The next `bytes` servo → host bytes are lost.
    DropTx { bytes: usize },
    /// The next `bytes` host → servo bytes are lost.
    DropRx { bytes: usize },
    /// The sim closes the port.
    ClosePort,
    /// Emergency stop pressed.
    Estop,
    /// Emergency stop released.
    EstopRelease,
}

impl FaultKind {
    /// The name used in the scenario file.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Garbage { .. } => "garbage",
            Self::DropTx { .. } => "drop_tx",
            Self::DropRx { .. } => "drop_rx",
            Self::ClosePort => "close_port",
            Self::Estop => "estop",
            Self::EstopRelease => "estop_release",
        }
    }
}

/// One entry of `[[world.faults]]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultConfig {
    /// Simulated time of injection, s; applied at tick `round(at_s / period)`.
    pub at_s: f64,
    pub kind: FaultKind,
}

impl FaultConfig {
    /// The tick at which this fault is applied for a servo period of `period_ns`.
    pub fn tick(&self, period_ns: u64) -> u64 {
        // at_s is validated finite and ≥ 0; the cast saturates on absurd values.
        (self.at_s * 1e9 / period_ns.max(1) as f64).round() as u64
    }
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "snake_case")]
pub(super) enum RawFaultKind {
    Garbage,
    DropTx,
    DropRx,
    ClosePort,
    Estop,
    EstopRelease,
}

impl RawFaultKind {
    fn name(self) -> &'static str {
        match self {
            Self::Garbage => "garbage",
            Self::DropTx => "drop_tx",
            Self::DropRx => "drop_rx",
            Self::ClosePort => "close_port",
            Self::Estop => "estop",
            Self::EstopRelease => "estop_release",
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFault {
    at_s: f64,
    kind: RawFaultKind,
    bytes: Option<u64>,
}

/// Validates `world.faults[i]`.
pub(super) fn fault(origin: &str, i: usize, r: &RawFault) -> Result<FaultConfig, WorldError> {
    let key = |f: &str| format!("world.faults[{i}].{f}");
    if !(r.at_s.is_finite() && r.at_s >= 0.0) {
        return Err(world_err(
            origin,
            key("at_s"),
            format!("expected a finite simulated time ≥ 0 (s), got {}", r.at_s),
        ));
    }
    let count = |max: u64| -> Result<usize, WorldError> {
        match r.bytes {
            None => Err(world_err(
                origin,
                key("bytes"),
                format!("required for a `{}` fault", r.kind.name()),
            )),
            Some(n) if (1..=max).contains(&n) => Ok(n as usize),
            Some(n) => Err(world_err(
                origin,
                key("bytes"),
                format!("expected 1..={max} bytes, got {n}"),
            )),
        }
    };
    let none = |kind: &str| -> Result<(), WorldError> {
        match r.bytes {
            None => Ok(()),
            Some(_) => Err(world_err(
                origin,
                key("bytes"),
                format!("not a key of a `{kind}` fault"),
            )),
        }
    };
    let kind = match r.kind {
        // The servo's output queue holds LINE_QUEUE_BYTES; more would overflow it.
        RawFaultKind::Garbage => FaultKind::Garbage {
            bytes: count(LINE_QUEUE_BYTES as u64)?,
        },
        RawFaultKind::DropTx => FaultKind::DropTx {
            bytes: count(MAX_DROP_BYTES)?,
        },
        RawFaultKind::DropRx => FaultKind::DropRx {
            bytes: count(MAX_DROP_BYTES)?,
        },
        RawFaultKind::ClosePort => {
            none("close_port")?;
            FaultKind::ClosePort
        }
        RawFaultKind::Estop => {
            none("estop")?;
            FaultKind::Estop
        }
        RawFaultKind::EstopRelease => {
            none("estop_release")?;
            FaultKind::EstopRelease
        }
    };
    Ok(FaultConfig { at_s: r.at_s, kind })
}
