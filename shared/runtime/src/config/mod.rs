//! System configuration: `config/system.toml` (the system, its instances and
//! its services) and `config/iceoryx2.toml` (iceoryx2's own settings, with the
//! system prefix applied on top).
//!
//! Every error names the file, the key path (`services[1].rate_hz`), the
//! expected form and the line, e.g.
//! `config/system.toml: services[1].rate_hz: expected a positive rate in Hz, from 1e-9 to 1e9, got -5 (line 22)`.
//!
//! `raw` is the file's layout (serde, with the validated newtypes of
//! `reflex_config`), `validate` the checks that need context and the
//! services' start order; this module holds the validated types.

mod invocation;
mod raw;
#[cfg(test)]
mod tests;
mod validate;

pub use invocation::Invocation;
/// How time advances in a reflex system.
pub use reflex_config::ClockMode;
/// The error of every configuration file: file, key path, line, message.
pub use reflex_config::ConfigError;

use std::path::{Path, PathBuf};
use std::time::Duration;

use reflex_config::Document;
use reflex_msgs::Instances;
use serde::Deserialize;

/// Names of the services built into the `reflex` executable (`reflex service NAME`).
/// A service entry without `exe` must name one of these; later issues add theirs here
/// and in the dispatcher (tools/reflex/service.rs) together.
pub const BUILTIN_SERVICES: &[&str] = &[
    "logger",
    "sim",
    "jr3-reader",
    "script",
    "merlin-link",
    "master-rt",
    "force-reflection",
];

/// Heartbeats go out at this rate (docs/architecture.md §3, `system/health/<service>`); a heartbeat
/// bound must leave room for at least one period.
pub const HEARTBEAT_RATE_HZ: f64 = 100.0;

/// What the supervisor does with a service whose process ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartMode {
    /// The service stays down; its end is a fault of the run.
    Never,
    /// Restart after a non-zero exit or a signal, within the policy's budget.
    OnFailure,
}

/// What a recording the logger can no longer write (a full disk, any I/O
/// error) is to the run (`[logger] on_write_error`). Either way the logger
/// stops recording, keeps the file readable up to its last complete chunk,
/// and stays up and heartbeating, so it is not restarted into the same disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordingLoss {
    /// The logger reports a warning: the system goes on controlling; the
    /// warning shows in `reflex status`, the supervisor's log and the summary.
    #[default]
    Warning,
    /// The logger reports a fault: the supervisor latches it, the slave
    /// holds and the master ramps to gravity.
    Fault,
}

/// Logger settings (`[logger]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoggerSettings {
    /// What a lost recording is to the run.
    pub on_write_error: RecordingLoss,
    /// Recorded time one file of the recording spans before the logger
    /// continues in the next part (`part_s`): the MCAP writer's in-memory
    /// chunk index grows with a file's length, and parts keep it bounded.
    pub part_span: Duration,
}

/// [`LoggerSettings::part_span`] when `part_s` is not given: five minutes.
pub const DEFAULT_PART_SPAN: Duration = Duration::from_secs(300);

/// Restart policy of one service. A restart never clears a latched fault.
#[derive(Debug, Clone, PartialEq)]
pub struct RestartPolicy {
    /// When to restart.
    pub mode: RestartMode,
    /// Restarts allowed over the whole run.
    pub max_restarts: u32,
    /// Delay before the first restart; doubles with every further restart.
    pub backoff: Duration,
    /// Upper bound of the doubling delay.
    pub backoff_max: Duration,
}

impl RestartPolicy {
    /// Delay before restart number `restarts_done + 1`.
    pub fn delay(&self, restarts_done: u32) -> Duration {
        let factor = 2u32.saturating_pow(restarts_done.min(16));
        self.backoff.saturating_mul(factor).min(self.backoff_max)
    }
}

/// Watchdog bounds of one service (docs/architecture.md §6).
#[derive(Debug, Clone, PartialEq)]
pub struct WatchdogBounds {
    /// Longest allowed gap between two heartbeats on `system/health/<service>`.
    pub heartbeat_timeout: Duration,
    /// Longest allowed gap between two steps (the service's trigger input arriving);
    /// `None` for services without a periodic trigger (e.g. the logger).
    pub trigger_timeout: Option<Duration>,
}

/// How a service is started.
#[derive(Debug, Clone, PartialEq)]
pub enum ServiceKind {
    /// `reflex service NAME` of the same executable.
    Builtin(String),
    /// An external binary (absolute, or resolved against the config file's directory).
    External(PathBuf),
}

/// One entry of `[[services]]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    /// Unique name: node `reflex-<name>`, channel `system/health/<name>`.
    pub name: String,
    /// Built-in or external binary.
    pub kind: ServiceKind,
    /// Extra arguments appended to the command line.
    pub args: Vec<String>,
    /// CPU core to pin to, if any.
    pub core: Option<usize>,
    /// Step rate of this service (system rate / divider unless given).
    pub rate_hz: f64,
    /// Steps every `divider`-th system tick (1 when `rate_hz` was given and does not
    /// divide the system rate evenly).
    pub divider: u32,
    /// What the supervisor does when the process ends.
    pub restart: RestartPolicy,
    /// Heartbeat and step bounds the supervisor watches.
    pub watchdog: WatchdogBounds,
    /// Services that must be healthy before this one starts.
    pub depends_on: Vec<String>,
}

impl ServiceConfig {
    /// One step of this service.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }
}

/// Supervisor settings (`[supervisor]`).
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorSettings {
    /// How long services may take to send their first heartbeat.
    pub startup_timeout: Duration,
    /// SIGTERM → SIGKILL grace period when stopping a service.
    pub stop_grace: Duration,
    /// `system/state` publish rate (it is also published on every change).
    pub state_rate_hz: f64,
    /// How often the supervisor scans iceoryx2 nodes for dead ones.
    pub node_scan_hz: f64,
}

/// Engage rule thresholds (`[safety]`): the teleop command must be this close to
/// zero when the deadman is pressed for the system to engage.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetySettings {
    /// m/s
    pub engage_max_linear_rate: f64,
    /// rad/s
    pub engage_max_angular_rate: f64,
}

/// The parsed, validated `config/system.toml` together with its iceoryx2 config.
#[derive(Debug, Clone)]
pub struct SystemConfig {
    /// The system.toml this came from.
    pub path: PathBuf,
    /// System prefix: separates the iceoryx2 resources of independent systems.
    pub prefix: String,
    /// The clock the config asks for (a run may override it).
    pub clock: ClockMode,
    /// Base tick rate.
    pub rate_hz: f64,
    /// Where runs go: `<run_dir>/<run>/<service>.log`, default recordings
    /// `<run_dir>/<UTC timestamp>.mcap` (relative to the working directory).
    pub run_dir: PathBuf,
    /// The scenario `reflex up` runs when given none (resolved against the
    /// system.toml's directory), if the config names one.
    pub scenario: Option<PathBuf>,
    /// `[system] sched_fifo` (default true): in realtime every service asks
    /// for SCHED_FIFO and mlockall; false leaves the default scheduler (to
    /// measure the difference, or on a machine shared with other work).
    pub sched_fifo: bool,
    /// Device instance names used in channel names (`slave/{slave}/wrench`).
    pub instances: Instances,
    /// `[supervisor]`.
    pub supervisor: SupervisorSettings,
    /// `[safety]`.
    pub safety: SafetySettings,
    /// `[logger]`.
    pub logger: LoggerSettings,
    /// In config order.
    pub services: Vec<ServiceConfig>,
    /// Indices into `services` in dependency order (dependencies first).
    pub start_order: Vec<usize>,
    /// The iceoryx2 file this was loaded from (None: iceoryx2 defaults).
    pub iceoryx2_path: Option<PathBuf>,
    iceoryx2: iceoryx2::config::Config,
}

impl SystemConfig {
    /// Load and validate `path` (and the iceoryx2 config it names).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        Self::from_document(&Document::read(path)?)
    }

    /// Parse and validate `text` as if read from `path` (relative paths inside
    /// resolve against `path`'s directory).
    pub fn from_toml_str(path: &Path, text: &str) -> Result<Self, ConfigError> {
        Self::from_document(&Document::new(path, text))
    }

    /// Parse and validate the system config `doc` (relative paths inside
    /// resolve against its file's directory).
    pub fn from_document(doc: &Document) -> Result<Self, ConfigError> {
        validate::system(doc, doc.parse()?)
    }

    /// The iceoryx2 config every node of this system must use: the file's settings
    /// with the global prefix set to `iox2_<prefix>_`.
    pub fn iceoryx2(&self) -> &iceoryx2::config::Config {
        &self.iceoryx2
    }

    /// The iceoryx2 global prefix of this system (the start of its /dev/shm files).
    pub fn iceoryx2_prefix(&self) -> String {
        iceoryx2_prefix(&self.prefix)
    }

    /// The service called `name`.
    pub fn service(&self, name: &str) -> Option<&ServiceConfig> {
        self.services.iter().find(|s| s.name == name)
    }

    /// Period of one system tick.
    pub fn tick_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }
}

/// iceoryx2 global prefix for a system prefix. `_` is not allowed in system
/// prefixes, so the prefix of one system is never the start of another's.
pub fn iceoryx2_prefix(system_prefix: &str) -> String {
    format!("iox2_{system_prefix}_")
}

/// Where a service finds a file it reads: `explicit` (its own `--FLAG FILE`)
/// when given, else `default`, relative to the directory of the system config
/// `system_config` (so a copied config directory brings its files along).
pub fn file_beside(
    system_config: &Path,
    explicit: Option<&PathBuf>,
    default: impl AsRef<Path>,
) -> PathBuf {
    match explicit {
        Some(path) => path.clone(),
        None => system_config
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(default),
    }
}

/// The arm file of instance `name` beside the system config: `arms/<name>.toml`.
pub fn arm_file_name(name: &str) -> PathBuf {
    Path::new("arms").join(format!("{name}.toml"))
}
