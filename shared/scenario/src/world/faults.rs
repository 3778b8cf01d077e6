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

use reflex_config::{ConfigError, Document};
use serde::Deserialize;

/// Largest `bytes` of a `drop_tx` / `drop_rx` fault (a minute at 921 600 baud).
pub const MAX_DROP_BYTES: u64 = 10_000_000;

/// Largest `bytes` of a `garbage` fault: the sim's servo output queue holds
/// this many bytes (the sim checks at compile time that its queue does).
pub const MAX_GARBAGE_BYTES: usize = 2048;

/// What a scripted fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultKind {
    /// Seeded random bytes onto the servo's output.
    Garbage {
        /// How many, 1..=[`MAX_GARBAGE_BYTES`].
        bytes: usize,
    },
    /// The next `bytes` servo → host bytes are lost.
    DropTx {
        /// How many, 1..=[`MAX_DROP_BYTES`].
        bytes: usize,
    },
    /// The next `bytes` host → servo bytes are lost.
    DropRx {
        /// How many, 1..=[`MAX_DROP_BYTES`].
        bytes: usize,
    },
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
    /// What happens then.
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
enum RawFaultKind {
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

/// A simulated time ≥ 0, s (0 is the first tick, unlike a duration).
#[derive(Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(try_from = "f64")]
struct SimTime(f64);

impl TryFrom<f64> for SimTime {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, String> {
        if v.is_finite() && v >= 0.0 {
            Ok(Self(v))
        } else {
            Err(format!("expected a finite simulated time ≥ 0 (s), got {v}"))
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFault {
    at_s: SimTime,
    kind: RawFaultKind,
    bytes: Option<u64>,
}

/// Validates `world.faults[i]`.
pub(super) fn fault(doc: &Document, i: usize, r: &RawFault) -> Result<FaultConfig, ConfigError> {
    let key = |f: &str| format!("world.faults[{i}].{f}");
    let count = |max: u64| -> Result<usize, ConfigError> {
        match r.bytes {
            None => Err(doc.error(
                &key("bytes"),
                format!("required for a `{}` fault", r.kind.name()),
            )),
            // max ≤ MAX_DROP_BYTES, so the count fits a usize.
            Some(n) if (1..=max).contains(&n) => Ok(n as usize),
            Some(n) => Err(doc.error(&key("bytes"), format!("expected 1..={max} bytes, got {n}"))),
        }
    };
    let none = || -> Result<(), ConfigError> {
        match r.bytes {
            None => Ok(()),
            Some(_) => Err(doc.error(
                &key("bytes"),
                format!("not a key of a `{}` fault", r.kind.name()),
            )),
        }
    };
    let kind = match r.kind {
        RawFaultKind::Garbage => FaultKind::Garbage {
            bytes: count(MAX_GARBAGE_BYTES as u64)?,
        },
        RawFaultKind::DropTx => FaultKind::DropTx {
            bytes: count(MAX_DROP_BYTES)?,
        },
        RawFaultKind::DropRx => FaultKind::DropRx {
            bytes: count(MAX_DROP_BYTES)?,
        },
        RawFaultKind::ClosePort => {
            none()?;
            FaultKind::ClosePort
        }
        RawFaultKind::Estop => {
            none()?;
            FaultKind::Estop
        }
        RawFaultKind::EstopRelease => {
            none()?;
            FaultKind::EstopRelease
        }
    };
    Ok(FaultConfig {
        at_s: r.at_s.0,
        kind,
    })
}
