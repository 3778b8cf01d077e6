//! System configuration: `config/system.toml` (the system, its instances and
//! its services) and `config/iceoryx2.toml` (iceoryx2's own settings, with the
//! system prefix applied on top).
//!
//! Every error names the file, the key path (`services[1].rate_hz`) and the
//! expected form, e.g.
//! `config/system.toml: services[1].rate_hz: expected a positive number, got -5`.

mod invocation;
mod render;
#[cfg(test)]
mod tests;

pub use invocation::Invocation;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::SemanticString;
use serde::Deserialize;

/// Names of the services built into the `reflex` executable (`reflex service NAME`).
/// A service entry without `exe` must name one of these; later issues add theirs here
/// and in the dispatcher (tools/reflex/service.rs) together.
pub const BUILTIN_SERVICES: &[&str] = &["logger", "sim", "jr3-reader", "script", "merlin-link"];

/// Heartbeats go out at this rate (DESIGN §3, `system/health/<service>`); a heartbeat
/// bound must leave room for at least one period.
pub const HEARTBEAT_RATE_HZ: f64 = 100.0;

/// What went wrong while loading configuration. `Display` gives the whole story:
/// file, key and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: cannot read: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {}{message}", file.display(), key_prefix(key))]
    Invalid {
        file: PathBuf,
        /// Dotted key path, e.g. `services[1].rate_hz`; empty for whole-file errors.
        key: String,
        message: String,
    },
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("{key}: ")
    }
}

impl ConfigError {
    pub(crate) fn invalid(file: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            file: file.to_path_buf(),
            key: key.into(),
            message: message.into(),
        }
    }

    /// The file the error is about.
    pub fn file(&self) -> &Path {
        match self {
            Self::Read { file, .. } | Self::Invalid { file, .. } => file,
        }
    }

    /// The key path the error is about (empty when it concerns the whole file).
    pub fn key(&self) -> &str {
        match self {
            Self::Read { .. } => "",
            Self::Invalid { key, .. } => key,
        }
    }
}

/// How time advances (DESIGN §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The simulator is the clock; every service steps tick k only with all inputs of tick k.
    Lockstep,
    /// Devices (or the sim on an absolute timer) set the beat; services are event-driven.
    Realtime,
}

impl ClockMode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lockstep" => Ok(Self::Lockstep),
            "realtime" => Ok(Self::Realtime),
            other => Err(format!(
                "expected \"lockstep\" or \"realtime\", got \"{other}\""
            )),
        }
    }
}

impl std::fmt::Display for ClockMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Device instance names used in channel names (`slave/{slave}/wrench`).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Instances {
    pub master: String,
    pub slave: String,
}

impl Default for Instances {
    fn default() -> Self {
        Self {
            master: "freflex".into(),
            slave: "merlin".into(),
        }
    }
}

/// What the supervisor does with a service whose process ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartMode {
    Never,
    OnFailure,
}

/// Restart policy of one service. A restart never clears a latched fault.
#[derive(Debug, Clone, PartialEq)]
pub struct RestartPolicy {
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

/// Watchdog bounds of one service (DESIGN §6).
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
    pub restart: RestartPolicy,
    pub watchdog: WatchdogBounds,
    /// Services that must be healthy before this one starts.
    pub depends_on: Vec<String>,
}

impl ServiceConfig {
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
    pub clock: ClockMode,
    /// Base tick rate.
    pub rate_hz: f64,
    /// Where runs go: `<run_dir>/<run>/<service>.log`, default recordings
    /// `<run_dir>/<UTC timestamp>.mcap` (relative to the working directory).
    pub run_dir: PathBuf,
    /// The scenario `reflex up` runs when given none (resolved against the
    /// system.toml's directory), if the config names one.
    pub scenario: Option<PathBuf>,
    pub instances: Instances,
    pub supervisor: SupervisorSettings,
    pub safety: SafetySettings,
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
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(path, &text)
    }

    /// Parse and validate `text` as if read from `path` (relative paths inside
    /// resolve against `path`'s directory).
    pub fn from_toml_str(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let raw: RawSystemFile = render::from_toml(path, text)?;
        validate(path, raw)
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

// ---- raw file layout (serde) ----------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSystemFile {
    system: RawSystem,
    #[serde(default)]
    instances: Instances,
    #[serde(default)]
    supervisor: RawSupervisor,
    #[serde(default)]
    safety: RawSafety,
    #[serde(default)]
    services: Vec<RawService>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSystem {
    prefix: String,
    clock: ClockMode,
    rate_hz: f64,
    /// Relative to the system.toml's directory.
    iceoryx2_config: Option<PathBuf>,
    run_dir: Option<PathBuf>,
    /// Relative to the system.toml's directory.
    scenario: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawSupervisor {
    startup_timeout_s: f64,
    stop_grace_s: f64,
    state_rate_hz: f64,
    node_scan_hz: f64,
}

impl Default for RawSupervisor {
    fn default() -> Self {
        Self {
            startup_timeout_s: 10.0,
            stop_grace_s: 2.0,
            state_rate_hz: 100.0,
            node_scan_hz: 10.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawSafety {
    engage_max_linear_rate: f64,
    engage_max_angular_rate: f64,
}

impl Default for RawSafety {
    fn default() -> Self {
        Self {
            engage_max_linear_rate: 0.005,
            engage_max_angular_rate: 0.01,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawService {
    name: String,
    builtin: Option<String>,
    exe: Option<PathBuf>,
    #[serde(default)]
    args: Vec<String>,
    core: Option<usize>,
    rate_hz: Option<f64>,
    divider: Option<u32>,
    #[serde(default)]
    restart: RawRestart,
    #[serde(default)]
    watchdog: RawWatchdog,
    #[serde(default)]
    depends_on: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawRestart {
    policy: RestartMode,
    max_restarts: u32,
    backoff_s: f64,
    backoff_max_s: f64,
}

impl Default for RawRestart {
    fn default() -> Self {
        Self {
            policy: RestartMode::Never,
            max_restarts: 3,
            backoff_s: 0.5,
            backoff_max_s: 5.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawWatchdog {
    heartbeat_timeout_s: f64,
    trigger_timeout_s: Option<f64>,
}

impl Default for RawWatchdog {
    fn default() -> Self {
        Self {
            heartbeat_timeout_s: 0.5,
            trigger_timeout_s: None,
        }
    }
}

// ---- validation -------------------------------------------------------------

fn positive(file: &Path, key: &str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::invalid(
            file,
            key,
            format!("expected a positive number, got {value}"),
        ))
    }
}

fn seconds(file: &Path, key: &str, value: f64) -> Result<Duration, ConfigError> {
    positive(file, key, value).map(Duration::from_secs_f64)
}

fn check_name(file: &Path, key: &str, value: &str, what: &str) -> Result<(), ConfigError> {
    let ok = !value.is_empty()
        && value.len() <= 32
        && value
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        && !value.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            key,
            format!(
                "expected {what}: 1-32 characters of a-z, 0-9 and '-', not starting with '-', got \"{value}\""
            ),
        ))
    }
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn validate(path: &Path, raw: RawSystemFile) -> Result<SystemConfig, ConfigError> {
    let base = path.parent().unwrap_or(Path::new(""));
    let sys = raw.system;
    check_name(path, "system.prefix", &sys.prefix, "a system prefix")?;
    let rate_hz = positive(path, "system.rate_hz", sys.rate_hz)?;
    check_name(
        path,
        "instances.master",
        &raw.instances.master,
        "an instance name",
    )?;
    check_name(
        path,
        "instances.slave",
        &raw.instances.slave,
        "an instance name",
    )?;

    let sup = raw.supervisor;
    let supervisor = SupervisorSettings {
        startup_timeout: seconds(path, "supervisor.startup_timeout_s", sup.startup_timeout_s)?,
        stop_grace: seconds(path, "supervisor.stop_grace_s", sup.stop_grace_s)?,
        state_rate_hz: positive(path, "supervisor.state_rate_hz", sup.state_rate_hz)?,
        node_scan_hz: positive(path, "supervisor.node_scan_hz", sup.node_scan_hz)?,
    };
    let safety = SafetySettings {
        engage_max_linear_rate: positive(
            path,
            "safety.engage_max_linear_rate",
            raw.safety.engage_max_linear_rate,
        )?,
        engage_max_angular_rate: positive(
            path,
            "safety.engage_max_angular_rate",
            raw.safety.engage_max_angular_rate,
        )?,
    };

    let mut services = Vec::with_capacity(raw.services.len());
    let mut index_of: HashMap<String, usize> = HashMap::new();
    for (i, rs) in raw.services.into_iter().enumerate() {
        let key = |field: &str| format!("services[{i}].{field}");
        check_name(path, &key("name"), &rs.name, "a service name")?;
        if let Some(first) = index_of.insert(rs.name.clone(), i) {
            return Err(ConfigError::invalid(
                path,
                key("name"),
                format!(
                    "expected a unique service name, \"{}\" is already used by services[{first}]",
                    rs.name
                ),
            ));
        }
        let kind = match (rs.builtin, rs.exe) {
            (Some(_), Some(_)) => {
                return Err(ConfigError::invalid(
                    path,
                    format!("services[{i}]"),
                    "expected either `builtin` or `exe`, not both",
                ));
            }
            (None, Some(exe)) => ServiceKind::External(resolve(base, &exe)),
            (builtin, None) => {
                let (name, field) = match builtin {
                    Some(b) => (b, "builtin"),
                    None => (rs.name.clone(), "name"),
                };
                if !BUILTIN_SERVICES.contains(&name.as_str()) {
                    return Err(ConfigError::invalid(
                        path,
                        key(field),
                        format!(
                            "expected a built-in service ({}) or `exe = \"PATH\"` for an external binary, got \"{name}\"",
                            BUILTIN_SERVICES.join(", ")
                        ),
                    ));
                }
                ServiceKind::Builtin(name)
            }
        };
        let (rate, divider) = match (rs.rate_hz, rs.divider) {
            (Some(_), Some(_)) => {
                return Err(ConfigError::invalid(
                    path,
                    format!("services[{i}]"),
                    "expected either `rate_hz` or `divider`, not both",
                ));
            }
            (Some(r), None) => {
                let r = positive(path, &key("rate_hz"), r)?;
                if r > rate_hz {
                    return Err(ConfigError::invalid(
                        path,
                        key("rate_hz"),
                        format!("expected at most the system rate {rate_hz} Hz, got {r}"),
                    ));
                }
                let ratio = rate_hz / r;
                let divider = if (ratio - ratio.round()).abs() < 1e-9 {
                    ratio.round() as u32
                } else {
                    1
                };
                (r, divider)
            }
            (None, Some(d)) => {
                if d == 0 {
                    return Err(ConfigError::invalid(
                        path,
                        key("divider"),
                        "expected a positive integer, got 0",
                    ));
                }
                (rate_hz / f64::from(d), d)
            }
            (None, None) => (rate_hz, 1),
        };
        let period = 1.0 / rate;
        let restart = RestartPolicy {
            mode: rs.restart.policy,
            max_restarts: rs.restart.max_restarts,
            backoff: seconds(path, &key("restart.backoff_s"), rs.restart.backoff_s)?,
            backoff_max: seconds(
                path,
                &key("restart.backoff_max_s"),
                rs.restart.backoff_max_s,
            )?,
        };
        let hb_key = key("watchdog.heartbeat_timeout_s");
        let hb = positive(path, &hb_key, rs.watchdog.heartbeat_timeout_s)?;
        let hb_floor = period.max(1.0 / HEARTBEAT_RATE_HZ);
        if hb <= hb_floor {
            return Err(ConfigError::invalid(
                path,
                hb_key,
                format!("expected more than the heartbeat/step period {hb_floor} s, got {hb}"),
            ));
        }
        let trigger_timeout = match rs.watchdog.trigger_timeout_s {
            None => None,
            Some(t) => {
                let t_key = key("watchdog.trigger_timeout_s");
                let t = positive(path, &t_key, t)?;
                if t <= period {
                    return Err(ConfigError::invalid(
                        path,
                        t_key,
                        format!("expected more than the step period {period} s, got {t}"),
                    ));
                }
                Some(Duration::from_secs_f64(t))
            }
        };
        services.push(ServiceConfig {
            name: rs.name,
            kind,
            args: rs.args,
            core: rs.core,
            rate_hz: rate,
            divider,
            restart,
            watchdog: WatchdogBounds {
                heartbeat_timeout: Duration::from_secs_f64(hb),
                trigger_timeout,
            },
            depends_on: rs.depends_on,
        });
    }
    let start_order = dependency_order(path, &services, &index_of)?;

    let (iceoryx2_path, mut iceoryx2) = match sys.iceoryx2_config {
        Some(p) => {
            let p = resolve(base, &p);
            let text = std::fs::read_to_string(&p).map_err(|source| ConfigError::Read {
                file: p.clone(),
                source,
            })?;
            let cfg: iceoryx2::config::Config = render::from_toml(&p, &text)?;
            (Some(p), cfg)
        }
        None => (None, iceoryx2::config::Config::default()),
    };
    let iox_prefix = iceoryx2_prefix(&sys.prefix);
    iceoryx2.global.prefix =
        iceoryx2::prelude::FileName::new(iox_prefix.as_bytes()).map_err(|e| {
            ConfigError::invalid(
                path,
                "system.prefix",
                format!(
                    "expected a prefix usable as a file name, got \"{}\" ({e:?})",
                    sys.prefix
                ),
            )
        })?;

    Ok(SystemConfig {
        path: path.to_path_buf(),
        prefix: sys.prefix,
        clock: sys.clock,
        rate_hz,
        run_dir: sys.run_dir.unwrap_or_else(|| PathBuf::from("runs")),
        scenario: sys.scenario.map(|p| resolve(base, &p)),
        instances: raw.instances,
        supervisor,
        safety,
        services,
        start_order,
        iceoryx2_path,
        iceoryx2,
    })
}

/// Topological order (dependencies first, otherwise config order); errors on
/// unknown dependencies and cycles.
fn dependency_order(
    path: &Path,
    services: &[ServiceConfig],
    index_of: &HashMap<String, usize>,
) -> Result<Vec<usize>, ConfigError> {
    for (i, s) in services.iter().enumerate() {
        for (j, dep) in s.depends_on.iter().enumerate() {
            if !index_of.contains_key(dep) {
                return Err(ConfigError::invalid(
                    path,
                    format!("services[{i}].depends_on[{j}]"),
                    format!("expected the name of a configured service, got \"{dep}\""),
                ));
            }
            if dep == &s.name {
                return Err(ConfigError::invalid(
                    path,
                    format!("services[{i}].depends_on[{j}]"),
                    format!("a service cannot depend on itself (\"{dep}\")"),
                ));
            }
        }
    }
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Active,
        Done,
    }
    fn visit(
        i: usize,
        services: &[ServiceConfig],
        index_of: &HashMap<String, usize>,
        marks: &mut [Mark],
        stack: &mut Vec<usize>,
        order: &mut Vec<usize>,
    ) -> Result<(), Vec<usize>> {
        match marks[i] {
            Mark::Done => return Ok(()),
            Mark::Active => {
                let start = stack.iter().position(|&s| s == i).unwrap_or(0);
                let mut cycle = stack[start..].to_vec();
                cycle.push(i);
                return Err(cycle);
            }
            Mark::New => {}
        }
        marks[i] = Mark::Active;
        stack.push(i);
        for dep in &services[i].depends_on {
            // Every dependency was checked to exist above.
            if let Some(&d) = index_of.get(dep) {
                visit(d, services, index_of, marks, stack, order)?;
            }
        }
        stack.pop();
        marks[i] = Mark::Done;
        order.push(i);
        Ok(())
    }
    let mut marks = vec![Mark::New; services.len()];
    let mut order = Vec::with_capacity(services.len());
    for i in 0..services.len() {
        let mut stack = Vec::new();
        if let Err(cycle) = visit(i, services, index_of, &mut marks, &mut stack, &mut order) {
            let names: Vec<&str> = cycle.iter().map(|&c| services[c].name.as_str()).collect();
            return Err(ConfigError::invalid(
                path,
                format!("services[{}].depends_on", cycle[0]),
                format!("expected no dependency cycle, found {}", names.join(" -> ")),
            ));
        }
    }
    Ok(order)
}
