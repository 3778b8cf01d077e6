//! `reflex tare`: asks the running system's JR3 reader for a tare (on
//! `slave/<slave>/jr3_command`) and waits until `slave/<slave>/wrench`
//! shows it completed.
//!
//! The signal of a fresh tare is the wrench's `STATUS_TARING` bit: set on
//! every sample while a tare collects, clear again on the sample that
//! completes it (`STATUS_TARED` stays set once any tare has completed, so it
//! alone cannot tell a fresh tare from the start-up one). A tare already in
//! progress (the start-up one) is let finish before the command is sent, so
//! the completion seen afterwards is of the commanded tare.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use reflex_msgs::{Jr3Command, Wrench};
use reflex_runtime::config::{ServiceKind, SystemConfig};
use reflex_runtime::{
    ChannelError, ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode,
};
use reflex_supervisor::control::{ClientError, request, supervisor_alive};
use reflex_supervisor::{Command, StatusReport};

use crate::exit;

pub const TARE_EXIT_CODES: &str = "\
The arm must be unloaded (no contact, payload at rest) for the tare's
`tare.samples` samples (config/jr3.toml; 0.2 s by default): the new bias is
the mean load over them. The JR3 reader warns in its log when the sensor
reads a load at the command, and tares anyway.

Exit codes:
  0  the tare completed (after this command)
  2  usage or configuration error
  3  no supervisor is running on this system prefix
  5  no completed tare within 2 s (no jr3-reader sample, or the tare did not
     start or finish), or iceoryx2 failed
  6  the system on this prefix belongs to another user (permission denied)";

/// How long `reflex tare` waits, from the moment its ports are open.
const TIMEOUT: Duration = Duration::from_secs(2);
/// Node name of this command (`reflex-cli-tare`).
const NODE: &str = "cli-tare";
/// How long the supervisor may take to answer the status request.
const STATUS_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, clap::Args)]
#[command(after_help = TARE_EXIT_CODES)]
pub struct TareArgs {
    /// System configuration (names the system prefix and the slave instance).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
}

/// Why the tare was not confirmed: iceoryx2 failed, or the reader did not
/// do what was asked in time (both exit 5).
struct Failure(String);

impl From<ChannelError> for Failure {
    fn from(e: ChannelError) -> Self {
        Failure(e.to_string())
    }
}

pub fn run(args: TareArgs) -> ExitCode {
    let cfg = match SystemConfig::load(&args.config) {
        Ok(c) => c,
        Err(e) => return exit::config_error(&e),
    };
    match supervisor_alive(&cfg) {
        Ok(Some(_)) => {}
        Ok(None) => {
            eprintln!(
                "error: no supervisor is running on system prefix `{}`",
                cfg.prefix
            );
            return ExitCode::from(exit::NO_SUPERVISOR);
        }
        Err(e @ ClientError::Access(_)) => {
            eprintln!("error: {e}");
            return ExitCode::from(exit::NOT_OWNER);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(exit::INTERNAL);
        }
    }
    if let Err(Failure(e)) = reader_running(&cfg) {
        eprintln!("error: {e}");
        return ExitCode::from(exit::INTERNAL);
    }
    match tare(&cfg) {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(Failure(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(exit::INTERNAL)
        }
    }
}

/// Succeeds when the supervisor reports the JR3 reader running. Only then are
/// its channels opened: they exist already, so this command never creates
/// one (a channel created in the wrong clock mode would keep the reader
/// from opening it).
fn reader_running(cfg: &SystemConfig) -> Result<(), Failure> {
    let reader = cfg
        .services
        .iter()
        .find(|s| s.kind == ServiceKind::Builtin("jr3-reader".into()))
        .ok_or_else(|| {
            Failure(format!(
                "{}: no service runs the built-in `jr3-reader`: nothing to tare",
                cfg.path.display()
            ))
        })?;
    let text = match request(cfg, &Command::Status, STATUS_TIMEOUT) {
        Ok((true, text)) => text,
        Ok((false, text)) => return Err(Failure(format!("status refused: {text}"))),
        Err(e) => return Err(Failure(e.to_string())),
    };
    let report: StatusReport = serde_json::from_str(&text).map_err(|e| {
        Failure(format!(
            "the supervisor sent a status this CLI cannot read ({e})"
        ))
    })?;
    let state = report
        .services
        .iter()
        .find(|s| s.name == reader.name)
        .map_or("unknown", |s| s.state.as_str());
    if state == "running" {
        Ok(())
    } else {
        Err(Failure(format!(
            "service `{}` (the JR3 reader) is {state}, not running",
            reader.name
        )))
    }
}

/// The node and the wrench subscriber, in the clock mode the system runs in.
/// A run may override the config's clock (a lockstep scenario), and the two
/// modes open channels with different overflow settings: the wrench channel,
/// created by the running reader, tells which one is in use.
fn join(cfg: &SystemConfig) -> Result<(SystemNode, Subscriber<Wrench>), Failure> {
    let other = match cfg.clock {
        ClockMode::Lockstep => ClockMode::Realtime,
        ClockMode::Realtime => ClockMode::Lockstep,
    };
    let mut last = None;
    for clock in [cfg.clock, other] {
        let ctx = SystemContext::from_config(cfg, clock);
        let node = SystemNode::new(&ctx, NODE).map_err(|e| Failure(e.to_string()))?;
        match Subscriber::<Wrench>::new(&node) {
            Ok(sub) => return Ok((node, sub)),
            Err(e @ ChannelError::IncompatibleOverflow { .. }) => {
                last = Some(e);
            }
            Err(e) => return Err(e.into()),
        }
    }
    Err(last.map_or_else(
        || Failure("cannot open the wrench channel".into()),
        Failure::from,
    ))
}

/// The next wrench sample in order, or `None` at `deadline`.
fn next(sub: &mut Subscriber<Wrench>, deadline: Instant) -> Result<Option<Wrench>, Failure> {
    loop {
        if let Some(w) = sub.try_recv()? {
            return Ok(Some(w));
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(None);
        }
        sub.wait((deadline - now).min(Duration::from_millis(10)))?;
    }
}

fn taring(w: &Wrench) -> bool {
    w.status & Wrench::STATUS_TARING != 0
}

fn magnitudes(w: &Wrench) -> (f64, f64) {
    let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (norm(w.s.force), norm(w.s.torque))
}

fn tare(cfg: &SystemConfig) -> Result<String, Failure> {
    let (node, mut wrench) = join(cfg)?;
    let mut command = Publisher::<Jr3Command>::new(&node)?;
    let channel = wrench.channel().to_owned();
    let deadline = Instant::now() + TIMEOUT;
    let secs = TIMEOUT.as_secs_f64();

    // A sample proves the reader runs; let a tare in progress finish first.
    let mut before = next(&mut wrench, deadline)?.ok_or_else(|| {
        Failure(format!(
            "no `{channel}` sample within {secs} s: is the jr3-reader running?"
        ))
    })?;
    while let Some(w) = wrench.try_recv()? {
        before = w;
    }
    while taring(&before) {
        let tick = before.header.tick;
        before = next(&mut wrench, deadline)?.ok_or_else(|| {
            Failure(format!(
                "a tare already in progress before this command did not finish within \
                 {secs} s (`{channel}` last at tick {tick})"
            ))
        })?;
    }

    command.publish(Stamp::default(), |c| c.command = Jr3Command::TARE)?;
    let started = loop {
        match next(&mut wrench, deadline)? {
            Some(w) if taring(&w) => break w,
            Some(_) => {}
            None => {
                return Err(Failure(format!(
                    "the jr3-reader did not start a tare within {secs} s of the command \
                     (`{channel}` shows no STATUS_TARING)"
                )));
            }
        }
    };
    let done = loop {
        match next(&mut wrench, deadline)? {
            Some(w) if !taring(&w) && w.status & Wrench::STATUS_TARED != 0 => break w,
            Some(_) => {}
            None => {
                return Err(Failure(format!(
                    "the tare started at tick {} did not complete within {secs} s \
                     (was the sample refused or the sensor in error?)",
                    started.header.tick
                )));
            }
        }
    };
    let (f0, m0) = magnitudes(&before);
    let (f1, m1) = magnitudes(&done);
    Ok(format!(
        "tared: ticks {}..={}; wrench in S before |F| = {f0:.3} N, |M| = {m0:.4} N·m, \
         after |F| = {f1:.3} N, |M| = {m1:.4} N·m",
        started.header.tick, done.header.tick
    ))
}
