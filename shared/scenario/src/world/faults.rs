//! The scenario's fault script, `[[world.faults]]`:
//!
//! ```toml
//! [[world.faults]]
//! at_s = 3.0          # simulated time of injection, s (≥ 0)
//! kind = "garbage"    # "garbage" | "drop_tx" | "drop_rx" | "close_port" | "reopen_port"
//!                     # | "estop" | "estop_release"
//!                     # | "jr3_nan" | "jr3_saturate" | "jr3_stuck" | "jr3_silent"
//! bytes = 64          # garbage, drop_tx, drop_rx only
//! samples = 50        # jr3_nan, jr3_saturate, jr3_stuck only
//! duration_s = 0.5    # jr3_silent only; without it the sensor stays silent for good
//! ```
//!
//! Serial link and e-stop:
//!
//! - `garbage`: `bytes` seeded random bytes (zeros among them, so the
//!   host's decoder sees false delimiters) queued onto the servo's output;
//! - `drop_tx` / `drop_rx`: the next `bytes` servo → host / host → servo
//!   bytes are lost on the line;
//! - `close_port`: the sim closes the pseudo-terminal (the host must fault);
//! - `reopen_port`: the sim opens a new pseudo-terminal at the same link
//!   path (the host reopens it and the link can be reset); it needs an
//!   earlier `close_port` that no other `reopen_port` answered;
//! - `estop` / `estop_release`: the emergency-stop input is pressed / released.
//!
//! The JR3 (the sim's `hw/jr3/raw`, one sample per tick):
//!
//! - `jr3_nan`: for `samples` samples every channel carries the IEEE-754
//!   bit pattern of a NaN or ±∞ (f32) instead of a count. JR3 counts are
//!   16-bit integers and an accepted calibration cannot decode an in-range
//!   count to a non-finite load, so this is the one way a "NaN reading"
//!   reaches the reader: a driver handing float words through the integer
//!   count interface. Every such word lies far beyond the ±count_limit rail;
//! - `jr3_saturate`: for `samples` samples every channel is pinned at
//!   ±count_limit (the sign of its reading), with the board's SATURATED bit,
//!   as an overloaded or open strain-gauge bridge drives its amplifier to the rail;
//! - `jr3_stuck`: for `samples` samples the counts (and status) of the
//!   first of them repeat exactly, freshly stamped: a frozen converter
//!   behind a board that still answers (a live JR3 always has count noise);
//! - `jr3_silent`: the sensor delivers no new measurement for `duration_s`
//!   (for good without it): the board keeps answering every tick with its
//!   last sample, stamped when that was taken, so the sample ages.

use reflex_config::{ConfigError, Document, Seconds};
use serde::Deserialize;

/// Largest `bytes` of a `drop_tx` / `drop_rx` fault (a minute at 921 600 baud).
pub const MAX_DROP_BYTES: u64 = 10_000_000;

/// Largest `bytes` of a `garbage` fault: the sim's servo output queue holds
/// this many bytes (the sim checks at compile time that its queue does).
pub const MAX_GARBAGE_BYTES: usize = 2048;

/// Largest `samples` of a JR3 fault (an hour at 1 kHz; a longer one is a
/// `jr3_silent` for good or a scenario mistake).
const MAX_JR3_FAULT_SAMPLES: u64 = 3_600_000;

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
    /// The sim opens the port again after a [`FaultKind::ClosePort`].
    ReopenPort,
    /// Emergency stop pressed.
    Estop,
    /// Emergency stop released.
    EstopRelease,
    /// The JR3's channels carry NaN / ±∞ bit patterns instead of counts.
    Jr3Nan {
        /// For how many samples, 1..=3 600 000 (an hour at 1 kHz).
        samples: u64,
    },
    /// The JR3's channels are pinned at the count limit.
    Jr3Saturate {
        /// For how many samples, 1..=3 600 000 (an hour at 1 kHz).
        samples: u64,
    },
    /// The JR3 repeats one sample's counts exactly.
    Jr3Stuck {
        /// For how many samples, 1..=3 600 000 (an hour at 1 kHz).
        samples: u64,
    },
    /// The JR3 delivers no new measurement.
    Jr3Silent {
        /// For how long, ns; `None`: for good. (Integer ns keep `Eq`.)
        duration_ns: Option<u64>,
    },
}

impl FaultKind {
    /// The name used in the scenario file.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Garbage { .. } => "garbage",
            Self::DropTx { .. } => "drop_tx",
            Self::DropRx { .. } => "drop_rx",
            Self::ClosePort => "close_port",
            Self::ReopenPort => "reopen_port",
            Self::Estop => "estop",
            Self::EstopRelease => "estop_release",
            Self::Jr3Nan { .. } => "jr3_nan",
            Self::Jr3Saturate { .. } => "jr3_saturate",
            Self::Jr3Stuck { .. } => "jr3_stuck",
            Self::Jr3Silent { .. } => "jr3_silent",
        }
    }

    /// Whether the fault acts on the JR3 (applied to `hw/jr3/raw`), not on
    /// the servo CPU.
    pub fn is_jr3(&self) -> bool {
        matches!(
            self,
            Self::Jr3Nan { .. }
                | Self::Jr3Saturate { .. }
                | Self::Jr3Stuck { .. }
                | Self::Jr3Silent { .. }
        )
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
    ReopenPort,
    Estop,
    EstopRelease,
    Jr3Nan,
    Jr3Saturate,
    Jr3Stuck,
    Jr3Silent,
}

impl RawFaultKind {
    fn name(self) -> &'static str {
        match self {
            Self::Garbage => "garbage",
            Self::DropTx => "drop_tx",
            Self::DropRx => "drop_rx",
            Self::ClosePort => "close_port",
            Self::ReopenPort => "reopen_port",
            Self::Estop => "estop",
            Self::EstopRelease => "estop_release",
            Self::Jr3Nan => "jr3_nan",
            Self::Jr3Saturate => "jr3_saturate",
            Self::Jr3Stuck => "jr3_stuck",
            Self::Jr3Silent => "jr3_silent",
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
    samples: Option<u64>,
    duration_s: Option<Seconds>,
}

/// Validates `world.faults[i]`.
pub(super) fn fault(doc: &Document, i: usize, r: &RawFault) -> Result<FaultConfig, ConfigError> {
    let key = |f: &str| format!("world.faults[{i}].{f}");
    let name = r.kind.name();
    // `field` is given but the kind has no such key.
    let refuse = |field: &str, given: bool| -> Result<(), ConfigError> {
        if given {
            Err(doc.error(&key(field), format!("not a key of a `{name}` fault")))
        } else {
            Ok(())
        }
    };
    // A required count in 1..=max under `field`.
    let count = |field: &str, v: Option<u64>, max: u64| -> Result<u64, ConfigError> {
        match v {
            None => Err(doc.error(&key(field), format!("required for a `{name}` fault"))),
            Some(n) if (1..=max).contains(&n) => Ok(n),
            Some(n) => Err(doc.error(&key(field), format!("expected 1..={max} {field}, got {n}"))),
        }
    };
    let (bytes, samples, duration) = (
        r.bytes.is_some(),
        r.samples.is_some(),
        r.duration_s.is_some(),
    );
    // Each kind takes at most one of the three keys; the others are refused.
    let serial = |max: u64| -> Result<usize, ConfigError> {
        refuse("samples", samples)?;
        refuse("duration_s", duration)?;
        // max ≤ MAX_DROP_BYTES, so the count fits a usize.
        Ok(count("bytes", r.bytes, max)? as usize)
    };
    let jr3_samples = || -> Result<u64, ConfigError> {
        refuse("bytes", bytes)?;
        refuse("duration_s", duration)?;
        count("samples", r.samples, MAX_JR3_FAULT_SAMPLES)
    };
    let bare = || -> Result<(), ConfigError> {
        refuse("bytes", bytes)?;
        refuse("samples", samples)?;
        refuse("duration_s", duration)
    };
    let kind = match r.kind {
        RawFaultKind::Garbage => FaultKind::Garbage {
            bytes: serial(MAX_GARBAGE_BYTES as u64)?,
        },
        RawFaultKind::DropTx => FaultKind::DropTx {
            bytes: serial(MAX_DROP_BYTES)?,
        },
        RawFaultKind::DropRx => FaultKind::DropRx {
            bytes: serial(MAX_DROP_BYTES)?,
        },
        RawFaultKind::ClosePort => {
            bare()?;
            FaultKind::ClosePort
        }
        RawFaultKind::ReopenPort => {
            bare()?;
            FaultKind::ReopenPort
        }
        RawFaultKind::Estop => {
            bare()?;
            FaultKind::Estop
        }
        RawFaultKind::EstopRelease => {
            bare()?;
            FaultKind::EstopRelease
        }
        RawFaultKind::Jr3Nan => FaultKind::Jr3Nan {
            samples: jr3_samples()?,
        },
        RawFaultKind::Jr3Saturate => FaultKind::Jr3Saturate {
            samples: jr3_samples()?,
        },
        RawFaultKind::Jr3Stuck => FaultKind::Jr3Stuck {
            samples: jr3_samples()?,
        },
        RawFaultKind::Jr3Silent => {
            refuse("bytes", bytes)?;
            refuse("samples", samples)?;
            FaultKind::Jr3Silent {
                // Seconds caps at 1e9 s, so the ns fit a u64.
                duration_ns: r.duration_s.map(|d| (d.get() * 1e9).round() as u64),
            }
        }
    };
    Ok(FaultConfig {
        at_s: r.at_s.0,
        kind,
    })
}

/// Checks that every `reopen_port` answers an earlier `close_port` (in
/// simulated time; a reopen on the close's own tick would undo it before
/// the port ever closed) and that the port is not closed twice over.
pub(super) fn check_port_sequence(
    doc: &Document,
    faults: &[FaultConfig],
    period_ns: u64,
) -> Result<(), ConfigError> {
    let mut order: Vec<usize> = (0..faults.len()).collect();
    // Stable: file order within a tick, as the sim applies them.
    order.sort_by_key(|&i| faults[i].tick(period_ns));
    let mut closed: Option<usize> = None;
    for i in order {
        let f = &faults[i];
        let key = format!("world.faults[{i}].kind");
        match (f.kind, closed) {
            (FaultKind::ClosePort, Some(c)) => {
                return Err(doc.error(
                    &key,
                    format!(
                        "the port is already closed by world.faults[{c}] (at_s = {}): \
                         expected a `reopen_port` between two `close_port`s",
                        faults[c].at_s
                    ),
                ));
            }
            (FaultKind::ClosePort, None) => closed = Some(i),
            (FaultKind::ReopenPort, None) => {
                return Err(doc.error(
                    &key,
                    format!(
                        "`reopen_port` at_s = {} has no earlier `close_port` to reopen: \
                         expected a `close_port` fault at a smaller at_s",
                        f.at_s
                    ),
                ));
            }
            (FaultKind::ReopenPort, Some(c)) if faults[c].tick(period_ns) == f.tick(period_ns) => {
                return Err(doc.error(
                    &key,
                    format!(
                        "`reopen_port` at_s = {} falls on the tick of its `close_port` \
                         (world.faults[{c}]): expected a later at_s",
                        f.at_s
                    ),
                ));
            }
            (FaultKind::ReopenPort, Some(_)) => closed = None,
            _ => {}
        }
    }
    Ok(())
}
