//! reflex-logger: the flight recorder of docs/architecture.md §8.
//!
//! Every registry channel is written to one MCAP file per run with a
//! `reflex_msgs/msg/<Type>` schema (topic `/a/b/c` for channel `a/b/c`),
//! beside standard ROS 2 views that any Foxglove or ROS 2 user reads without
//! our schemas (joint states, poses, wrenches, twist, `/tf`, `/tf_static`)
//! and `/system/events`. Bodies are CDR (little-endian, with the
//! encapsulation header `00 01 00 00`), schemas `ros2msg`, chunks zstd and
//! ended at 4 MiB of messages, or once they span 1 s of recorded time and
//! their oldest message waited 500 ms (at the latest after 10 s). A failed write (a full disk) stops the recording, not the logger
//! (`[logger] on_write_error`). Every message's `log_time`, `publish_time`
//! and view header stamp are on one clock ([`inputs::TimeBase`]): physics
//! time in lockstep, UTC in realtime.
//!
//! Entry points for `reflex service logger`: [`run_invocation`] with the
//! supervisor's [`Invocation`] (honours `--clock`), or [`run`] with
//! [`LoggerArgs`] (a `clap::Args`). Both record until SIGINT/SIGTERM.

pub mod cdr;
pub mod decoded;
mod disk;
pub mod events;
pub mod inputs;
pub mod msgdef;
pub mod parts;
pub mod recorder;
pub mod records;
pub mod ros2;
pub mod service;
pub mod tf;
pub mod typehash;
pub mod views;

pub use service::{Logger, LoggerError, RecordingPlan, RecordingSummary};

use reflex_kinematics::arm::ArmSpec;
use reflex_runtime::config::{ClockMode, Invocation, SystemConfig};
use reflex_runtime::node::SystemContext;
use std::path::{Path, PathBuf};

/// Command line of `reflex service logger`.
#[derive(Debug, Clone, clap::Args)]
pub struct LoggerArgs {
    /// The system configuration (prefix, clock, instances, services).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Scenario of the run; only noted in the recording's metadata (as an
    /// absolute path, like the config).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Output file; default `<run_dir>/<UTC timestamp>.mcap`.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Directory of the arm files (`<slave>.toml`, `<master>.toml`) used for
    /// `/tf`; default `arms/` beside the config file. A missing file leaves
    /// that arm's frames out of `/tf` (with a warning).
    #[arg(long, value_name = "DIR")]
    pub arms: Option<PathBuf>,
    /// This logger's service name (node `reflex-<name>`, heartbeat
    /// `system/health/<name>`).
    #[arg(long, default_value = "logger")]
    pub name: String,
}

/// The arm files' directory of `--arms DIR` (or `--arms=DIR`) in a logger
/// service's own arguments, `None` when not given; anything else is an error.
pub fn arms_arg(rest: &[String]) -> Result<Option<PathBuf>, LoggerError> {
    let mut arms = None;
    let mut rest = rest.iter();
    while let Some(a) = rest.next() {
        match (a.as_str(), a.strip_prefix("--arms=")) {
            (_, Some(dir)) => arms = Some(dir.into()),
            ("--arms", None) => {
                let dir = rest.next().ok_or_else(|| {
                    LoggerError::Setup("logger: --arms: expected a directory".into())
                })?;
                arms = Some(dir.into());
            }
            (other, None) => {
                return Err(LoggerError::Setup(format!(
                    "logger: unknown argument `{other}` (expected --arms DIR)"
                )));
            }
        }
    }
    Ok(arms)
}

/// Where the logger reads the arm files: `arms` if given, else `arms/`
/// beside the system config.
pub fn arms_dir(system_config: &Path, arms: Option<&PathBuf>) -> PathBuf {
    reflex_runtime::config::file_beside(system_config, arms, "arms")
}

/// The arm file of `instance` in the arm files' directory `dir`.
pub fn arm_path(dir: &Path, instance: &str) -> PathBuf {
    dir.join(format!("{instance}.toml"))
}

/// Loads [`arm_path`] if it exists.
pub fn load_arm(dir: &Path, instance: &str) -> Result<Option<ArmSpec>, LoggerError> {
    let path = arm_path(dir, instance);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            tracing::warn!(path = %path.display(), "no arm file: its frames are left out of /tf");
            return Ok(None);
        }
        Err(e) => {
            return Err(LoggerError::Setup(format!(
                "{}: cannot read arm file: {e}",
                path.display()
            )));
        }
    };
    ArmSpec::from_toml_str(&text, &path.display().to_string())
        .map(Some)
        .map_err(|e| LoggerError::Setup(e.to_string()))
}

/// The plan `reflex service logger` records with. `clock` overrides the
/// config's clock (`reflex up --lockstep`); every process of a run must
/// agree on it, or the channels refuse to open.
pub fn plan_from_args(
    args: &LoggerArgs,
    clock: Option<ClockMode>,
) -> Result<RecordingPlan, LoggerError> {
    let cfg = SystemConfig::load(&args.config).map_err(|e| LoggerError::Setup(e.to_string()))?;
    let clock = clock.unwrap_or(cfg.clock);
    let context = SystemContext::from_config(&cfg, clock);
    let path = match &args.record {
        Some(p) => p.clone(),
        None => recorder::default_path(&cfg.run_dir, unix_ns()),
    };
    let mut plan = RecordingPlan::new(context, &args.name, path);
    plan.on_write_error = cfg.logger.on_write_error;
    plan.part_span = Some(cfg.logger.part_span);
    plan.services = cfg.services.iter().map(|s| s.name.clone()).collect();
    // The supervisor heartbeats too, but is not one of the configured services.
    if !plan.services.iter().any(|s| s == "supervisor") {
        plan.services.push("supervisor".to_string());
    }
    let arms_dir = arms_dir(&args.config, args.arms.as_ref());
    plan.slave_arm = load_arm(&arms_dir, &cfg.instances.slave)?;
    plan.master_arm = load_arm(&arms_dir, &cfg.instances.master)?;
    let meta = &mut plan.metadata;
    // Absolute, so `reflex report` and `reflex replay` find the files from
    // any working directory.
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    meta.insert(
        "config".into(),
        absolute(&args.config).display().to_string(),
    );
    if let Some(s) = &args.scenario {
        meta.insert("scenario".into(), absolute(s).display().to_string());
    }
    meta.insert("prefix".into(), cfg.prefix.clone());
    meta.insert("clock".into(), clock.as_str().into());
    meta.insert("rate_hz".into(), cfg.rate_hz.to_string());
    meta.insert("master".into(), cfg.instances.master.clone());
    meta.insert("slave".into(), cfg.instances.slave.clone());
    Ok(plan)
}

fn unix_ns() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos())
}

/// `reflex service logger`: records until SIGINT/SIGTERM, then writes the
/// summary and index and returns. A SIGKILL leaves the file readable up to
/// its last complete chunk (about the last second of recorded time lost). Tracing must already be
/// initialised by the caller.
pub fn run(args: LoggerArgs) -> Result<RecordingSummary, LoggerError> {
    record(plan_from_args(&args, None)?)
}

/// [`run`] from the supervisor's service arguments (`--name`, `--config`,
/// `--clock`, `--scenario`, `--record`; `--arms DIR` among the service's own
/// arguments), honouring a clock override.
pub fn run_invocation(inv: &Invocation) -> Result<RecordingSummary, LoggerError> {
    let args = LoggerArgs {
        config: inv.config.clone(),
        scenario: inv.scenario.clone(),
        record: inv.record.clone(),
        arms: arms_arg(&inv.rest)?,
        name: inv.name.clone(),
    };
    record(plan_from_args(&args, inv.clock)?)
}

fn record(plan: RecordingPlan) -> Result<RecordingSummary, LoggerError> {
    reflex_runtime::stop::install_signal_handlers()
        .map_err(|e| LoggerError::Setup(format!("cannot install SIGINT/SIGTERM handlers: {e}")))?;
    let mut logger = Logger::new(plan)?;
    // The harness stops on SIGINT/SIGTERM and finishes the file whatever
    // ended the run, so what was recorded stays readable.
    logger.run_until(|| false)?;
    logger.finish()
}
