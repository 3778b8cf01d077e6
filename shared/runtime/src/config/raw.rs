//! The layout of `config/system.toml` as serde reads it. Values that are wrong
//! on their own (a negative period, a bad name) are refused here by the
//! newtypes of `reflex_config`, so their errors carry the parser's key path and
//! line; omitted keys stay `None` and get their defaults in `validate`.

use std::path::PathBuf;
use std::time::Duration;

use reflex_config::{ClockMode, Hz, Name, Positive, Seconds};
use serde::Deserialize;

use super::{RecordingLoss, RestartMode};

/// `[supervisor] startup_timeout_s` when omitted.
pub(super) const STARTUP_TIMEOUT: Duration = Duration::from_secs(10);
/// `[supervisor] stop_grace_s` when omitted.
pub(super) const STOP_GRACE: Duration = Duration::from_secs(2);
/// `[supervisor] state_rate_hz` when omitted.
pub(super) const STATE_RATE_HZ: f64 = 100.0;
/// `[supervisor] node_scan_hz` when omitted.
pub(super) const NODE_SCAN_HZ: f64 = 10.0;
/// `[safety] engage_max_linear_rate` (m/s) when omitted.
pub(super) const ENGAGE_MAX_LINEAR_RATE: f64 = 0.005;
/// `[safety] engage_max_angular_rate` (rad/s) when omitted.
pub(super) const ENGAGE_MAX_ANGULAR_RATE: f64 = 0.01;
/// `restart.max_restarts` when omitted.
pub(super) const MAX_RESTARTS: u32 = 3;
/// `restart.backoff_s` when omitted.
pub(super) const BACKOFF: Duration = Duration::from_millis(500);
/// `restart.backoff_max_s` when omitted.
pub(super) const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// `watchdog.heartbeat_timeout_s` (s) when omitted.
pub(super) const HEARTBEAT_TIMEOUT_S: f64 = 0.5;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSystemFile {
    pub system: RawSystem,
    #[serde(default)]
    pub instances: RawInstances,
    #[serde(default)]
    pub supervisor: RawSupervisor,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub logger: RawLogger,
    #[serde(default)]
    pub services: Vec<RawService>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSystem {
    pub prefix: Name,
    pub clock: ClockMode,
    pub rate_hz: Hz,
    /// Relative to the system.toml's directory.
    pub iceoryx2_config: Option<PathBuf>,
    pub run_dir: Option<PathBuf>,
    /// Relative to the system.toml's directory.
    pub scenario: Option<PathBuf>,
    /// Realtime services ask for SCHED_FIFO and mlockall (default true).
    pub sched_fifo: Option<bool>,
}

/// Omitted names are the registry's defaults (`reflex_msgs::Instances`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawInstances {
    pub master: Option<Name>,
    pub slave: Option<Name>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSupervisor {
    pub startup_timeout_s: Option<Seconds>,
    pub stop_grace_s: Option<Seconds>,
    pub state_rate_hz: Option<Hz>,
    pub node_scan_hz: Option<Hz>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSafety {
    pub engage_max_linear_rate: Option<Positive>,
    pub engage_max_angular_rate: Option<Positive>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLogger {
    pub on_write_error: Option<RecordingLoss>,
    pub part_s: Option<Seconds>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawService {
    pub name: Name,
    pub builtin: Option<String>,
    pub exe: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    pub core: Option<usize>,
    pub rate_hz: Option<Hz>,
    pub divider: Option<u32>,
    #[serde(default)]
    pub restart: RawRestart,
    #[serde(default)]
    pub watchdog: RawWatchdog,
    #[serde(default)]
    pub depends_on: Vec<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRestart {
    pub policy: Option<RestartMode>,
    pub max_restarts: Option<u32>,
    pub backoff_s: Option<Seconds>,
    pub backoff_max_s: Option<Seconds>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWatchdog {
    pub heartbeat_timeout_s: Option<Seconds>,
    pub trigger_timeout_s: Option<Seconds>,
}
