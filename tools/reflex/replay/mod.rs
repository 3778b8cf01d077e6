//! `reflex replay RUN.mcap --service NAME [--scenario FILE] [--config FILE] [--json]`:
//! re-runs one service's step against its inputs from a recording and
//! compares every output sample with the recorded one of the same tick,
//! field by field, bit for bit. This is how a change to a controller is
//! checked against a recorded session: an unchanged build replays
//! bit-identically; a changed gain shows the first tick and field it changes.
//!
//! The step core is built exactly as the service builds it
//! (`load_core`/`load_reader` of each service crate), from the system config
//! and scenario named in the recording's `reflex` metadata (or the ones
//! given), with the service's own `args` from that config. Inputs are fed in
//! lockstep order with the live shell's policy for each (see
//! [`services`]): the sample of the step's own tick where the shell waits
//! for it, else the newest of a tick the live step could have seen. Only a
//! lockstep recording is guaranteed bit-identical; a realtime one read its
//! inputs at wall-clock moments, so it is compared anyway and reported as
//! such (exit 2).
//!
//! Exit status: 0 bit-identical, 1 outputs differ, 2 bad input (unknown
//! service, a recording without the service's channels, unreadable files, a
//! realtime recording).

mod compare;
mod services;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use reflex_logger::records::{Dec, Rec, Recordable, decode_sample};
use reflex_runtime::ClockMode;
use reflex_runtime::config::{Invocation, SystemConfig};
use serde::{Deserialize, Serialize};

use crate::report::decode::{Recording, check_schema};
use compare::Comparison;

/// The services whose step is deterministic given their recorded inputs.
pub const SERVICES: &[&str] = &["merlin-link", "jr3-reader", "master-rt", "force-reflection"];

/// `reflex replay` arguments.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (an MCAP file written by `reflex up`).
    pub file: PathBuf,
    /// The service to re-run: merlin-link, jr3-reader, master-rt or force-reflection.
    #[arg(long, value_name = "NAME")]
    pub service: String,
    /// The scenario to build the service from (default: the recorded one),
    /// e.g. a copy with a changed gain.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// The system config (default: the recorded one).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the replay and prints its result; the exit status says which.
pub fn run(args: ReplayArgs) -> ExitCode {
    match replay(&args) {
        Ok(outcome) => {
            outcome.print(args.json);
            outcome.exit_code()
        }
        Err(error) => {
            let text = format!("{error:#}").replace('\n', " ");
            eprintln!("reflex: error: {text}");
            ExitCode::from(2)
        }
    }
}

/// A recording opened for replay: its samples by topic, and where the
/// service's files come from.
pub struct Source {
    rec: Recording,
    file: PathBuf,
    /// The run's clock (the recording's `clock` metadata).
    pub clock: ClockMode,
    /// The slave instance (`merlin`).
    pub slave: String,
    /// The master instance (`freflex`).
    pub master: String,
    /// What the service is built from.
    pub invocation: Invocation,
}

impl Source {
    /// Every sample of `channel` (no leading `/`), sorted by tick (stable),
    /// decoded into the `reflex_msgs` type; empty when not recorded.
    pub fn samples<T>(&self, channel: &str) -> Result<Vec<T>>
    where
        T: Recordable + reflex_msgs::Sample,
        for<'a> Rec<'a, T>: Serialize,
        for<'de> Dec<T>: Deserialize<'de>,
    {
        let topic = format!("/{channel}");
        let Some(t) = self.rec.topics.get(&topic) else {
            return Ok(Vec::new());
        };
        check_schema::<T>(&topic, t)?;
        let mut out = t
            .messages
            .iter()
            .map(|m| {
                decode_sample::<T>(&m.data)
                    .with_context(|| format!("topic {topic}: a {} sample", t.schema))
            })
            .collect::<Result<Vec<T>>>()?;
        out.sort_by_key(|s| s.header().tick);
        Ok(out)
    }

    /// [`Source::samples`], refusing a recording without any (bad input).
    pub fn required<T>(&self, channel: &str) -> Result<Vec<T>>
    where
        T: Recordable + reflex_msgs::Sample,
        for<'a> Rec<'a, T>: Serialize,
        for<'de> Dec<T>: Deserialize<'de>,
    {
        let v = self.samples::<T>(channel)?;
        if v.is_empty() {
            return Err(crate::usage_error!(
                "{}: no samples on /{channel}, which `{}` needs (was it running in this recording?)",
                self.path().display(),
                self.invocation.name
            ));
        }
        Ok(v)
    }

    fn path(&self) -> &Path {
        &self.file
    }
}

/// A path from the recording's metadata: as written if it exists, else
/// relative to the recording's directory (a run copied with its configs).
fn recorded_path(meta: &str, recording: &Path) -> PathBuf {
    let p = PathBuf::from(meta);
    if p.exists() || p.is_absolute() {
        return p;
    }
    recording
        .parent()
        .map(|d| d.join(&p))
        .filter(|q| q.exists())
        .unwrap_or(p)
}

fn open(args: &ReplayArgs) -> Result<Source> {
    if !SERVICES.contains(&args.service.as_str()) {
        return Err(crate::usage_error!(
            "--service {}: not a replayable service (expected one of {})",
            args.service,
            SERVICES.join(", ")
        ));
    }
    let rec = Recording::read(&args.file).map_err(|e| crate::usage_error!("{e:#}"))?;
    let meta = |key: &str| rec.metadata.get(key).cloned();
    let file = args.file.display();
    let config_path = match (&args.config, meta("config")) {
        (Some(c), _) => c.clone(),
        (None, Some(c)) => recorded_path(&c, &args.file),
        (None, None) => {
            return Err(crate::usage_error!(
                "{file}: no `config` in the recording's reflex metadata; pass --config FILE"
            ));
        }
    };
    let scenario = match (&args.scenario, meta("scenario")) {
        (Some(s), _) => Some(s.clone()),
        (None, Some(s)) => Some(recorded_path(&s, &args.file)),
        (None, None) => None,
    };
    let clock = match meta("clock").as_deref() {
        Some("lockstep") => ClockMode::Lockstep,
        Some("realtime") => ClockMode::Realtime,
        other => {
            return Err(crate::usage_error!(
                "{file}: reflex metadata clock = {other:?}: expected \"lockstep\" or \"realtime\""
            ));
        }
    };
    let config = SystemConfig::load(&config_path).map_err(|e| crate::usage_error!("{e}"))?;
    let entry = config.service(&args.service).ok_or_else(|| {
        crate::usage_error!(
            "{}: no service named `{}` in [[services]]",
            config_path.display(),
            args.service
        )
    })?;
    let mut invocation = Invocation::new(&args.service, &config_path);
    invocation.clock = Some(clock);
    invocation.scenario = scenario;
    invocation.rest = entry.args.clone();
    let slave = meta("slave").unwrap_or_else(|| config.instances.slave.clone());
    let master = meta("master").unwrap_or_else(|| config.instances.master.clone());
    Ok(Source {
        rec,
        file: args.file.clone(),
        clock,
        slave,
        master,
        invocation,
    })
}

fn replay(args: &ReplayArgs) -> Result<Outcome> {
    let source = open(args)?;
    let mut cmp = Comparison::default();
    // A core that cannot be built from these files is bad input, named by file and key.
    let built = match args.service.as_str() {
        "merlin-link" => services::merlin_link(&source, &mut cmp),
        "jr3-reader" => services::jr3_reader(&source, &mut cmp),
        "master-rt" => services::master_rt(&source, &mut cmp),
        "force-reflection" => services::force_reflection(&source, &mut cmp),
        other => Err(anyhow!("--service {other}: not replayable")),
    };
    built.map_err(|e| crate::usage_error!("{e:#}"))?;
    Ok(Outcome {
        service: args.service.clone(),
        file: args.file.clone(),
        clock: source.clock,
        scenario: source.invocation.scenario.clone(),
        cmp,
    })
}

/// What a replay found.
struct Outcome {
    service: String,
    file: PathBuf,
    clock: ClockMode,
    scenario: Option<PathBuf>,
    cmp: Comparison,
}

const REALTIME_NOTE: &str = "this recording ran in realtime: bit-identity only holds for lockstep \
     recordings (realtime steps read their inputs at wall-clock moments the recording does not \
     order), so differences are expected";

impl Outcome {
    fn identical(&self) -> bool {
        self.cmp.first().is_none()
    }

    fn exit_code(&self) -> ExitCode {
        match (self.clock, self.identical()) {
            (ClockMode::Realtime, _) => ExitCode::from(2),
            (ClockMode::Lockstep, true) => ExitCode::SUCCESS,
            (ClockMode::Lockstep, false) => ExitCode::from(1),
        }
    }

    fn print(&self, json: bool) {
        if json {
            let first = self.cmp.first().map(|d| {
                serde_json::json!({
                    "tick": d.tick,
                    "channel": d.channel,
                    "field": d.field,
                    "recorded": d.recorded,
                    "replayed": d.replayed,
                })
            });
            let j = serde_json::json!({
                "file": self.file.display().to_string(),
                "service": self.service,
                "clock": self.clock.as_str(),
                "scenario": self.scenario.as_ref().map(|s| s.display().to_string()),
                "bit_identical": self.identical(),
                "ticks": self.cmp.ticks(),
                "samples": self.cmp.samples(),
                "channels": self.cmp.channels(),
                "differing_ticks": self.cmp.differing_ticks(),
                "first_difference": first,
                "note": (self.clock == ClockMode::Realtime).then_some(REALTIME_NOTE),
            });
            println!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
            return;
        }
        if self.clock == ClockMode::Realtime {
            eprintln!("reflex replay: note: {REALTIME_NOTE}");
        }
        let channels = self.cmp.channels().join(", ");
        match self.cmp.first() {
            None => println!(
                "bit-identical: {} ticks, {} samples compared on {channels}",
                self.cmp.ticks(),
                self.cmp.samples()
            ),
            Some(d) => {
                println!(
                    "first difference at tick {}: {}.{}: recorded {}, replayed {}",
                    d.tick, d.channel, d.field, d.recorded, d.replayed
                );
                println!(
                    "{} of {} ticks differ ({} samples compared on {channels})",
                    self.cmp.differing_ticks(),
                    self.cmp.ticks(),
                    self.cmp.samples()
                );
            }
        }
    }
}

/// Recorded samples of one channel by tick, for lockstep input lookups.
pub struct ByTick<T> {
    samples: Vec<T>,
}

impl<T: reflex_msgs::Sample> ByTick<T> {
    /// From samples sorted by tick ([`Source::samples`]).
    pub fn new(samples: Vec<T>) -> Self {
        Self { samples }
    }

    /// The newest sample of a tick ≤ `tick` (what a latest-value read that
    /// never looks past `tick` sees); `None` for `None`.
    pub fn up_to(&self, tick: Option<u64>) -> Option<&T> {
        let tick = tick?;
        let n = self.samples.partition_point(|s| s.header().tick <= tick);
        n.checked_sub(1).map(|i| &self.samples[i])
    }

    /// The sample of exactly `tick` (the last one if several).
    pub fn at(&self, tick: u64) -> Option<&T> {
        self.up_to(Some(tick)).filter(|s| s.header().tick == tick)
    }

    /// Every sample, in tick order.
    pub fn all(&self) -> &[T] {
        &self.samples
    }
}
