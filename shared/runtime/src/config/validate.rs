//! The checks of `config/system.toml` that need context (one value against
//! another, names against the configured services), the defaults of omitted
//! keys, and the services' start order.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::SemanticString;
use reflex_config::{ConfigError, Document, Hz, Seconds};
use reflex_msgs::Instances;

use super::raw::{self, RawService, RawSystemFile};
use super::{
    BUILTIN_SERVICES, HEARTBEAT_RATE_HZ, LoggerSettings, RestartMode, RestartPolicy,
    SafetySettings, ServiceConfig, ServiceKind, SupervisorSettings, SystemConfig, WatchdogBounds,
    iceoryx2_prefix,
};

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn seconds_or(value: Option<Seconds>, default: Duration) -> Duration {
    value.map_or(default, Seconds::duration)
}

fn hz_or(value: Option<Hz>, default: f64) -> f64 {
    value.map_or(default, Hz::get)
}

/// The validated system of `doc`, whose parsed layout is `raw`.
pub(super) fn system(doc: &Document, raw: RawSystemFile) -> Result<SystemConfig, ConfigError> {
    let path = doc.file();
    let base = path.parent().unwrap_or(Path::new(""));
    let sys = raw.system;
    let rate_hz = sys.rate_hz.get();
    let defaults = Instances::default();
    let instances = Instances {
        master: raw.instances.master.map_or(defaults.master, String::from),
        slave: raw.instances.slave.map_or(defaults.slave, String::from),
    };

    let sup = raw.supervisor;
    let supervisor = SupervisorSettings {
        startup_timeout: seconds_or(sup.startup_timeout_s, raw::STARTUP_TIMEOUT),
        stop_grace: seconds_or(sup.stop_grace_s, raw::STOP_GRACE),
        state_rate_hz: hz_or(sup.state_rate_hz, raw::STATE_RATE_HZ),
        node_scan_hz: hz_or(sup.node_scan_hz, raw::NODE_SCAN_HZ),
    };
    // Realtime services judge their supervisor hung when its state is silent
    // for SUPERVISOR_SILENCE_NS: it must publish far more often than that.
    let min_state_rate_hz = 10.0 * 1e9 / crate::harness::SUPERVISOR_SILENCE_NS as f64;
    if supervisor.state_rate_hz < min_state_rate_hz {
        return Err(doc.error(
            "supervisor.state_rate_hz",
            format!(
                "expected at least {min_state_rate_hz} Hz (services judge the supervisor hung after {} ms of silence), got {}",
                crate::harness::SUPERVISOR_SILENCE_NS / 1_000_000,
                supervisor.state_rate_hz
            ),
        ));
    }
    let safety = SafetySettings {
        engage_max_linear_rate: raw
            .safety
            .engage_max_linear_rate
            .map_or(raw::ENGAGE_MAX_LINEAR_RATE, |v| v.get()),
        engage_max_angular_rate: raw
            .safety
            .engage_max_angular_rate
            .map_or(raw::ENGAGE_MAX_ANGULAR_RATE, |v| v.get()),
    };

    let mut services = Vec::with_capacity(raw.services.len());
    let mut index_of: HashMap<String, usize> = HashMap::new();
    for (i, rs) in raw.services.into_iter().enumerate() {
        if let Some(first) = index_of.insert(rs.name.to_string(), i) {
            return Err(doc.error(
                &format!("services[{i}].name"),
                format!(
                    "expected a unique service name, \"{}\" is already used by services[{first}]",
                    rs.name
                ),
            ));
        }
        services.push(service(doc, base, rate_hz, i, rs)?);
    }
    let start_order = dependency_order(doc, &services, &index_of)?;

    // Each user's iceoryx2 files go below a root of their own (crate::access).
    let user_root = |iox: &Document, cfg: &mut iceoryx2::config::Config| {
        crate::access::apply_user_root(cfg).map_err(|reason| {
            iox.error(
                "global.root-path",
                format!("expected a directory path: {reason}"),
            )
        })
    };
    let (iceoryx2_path, mut iceoryx2) = match sys.iceoryx2_config {
        Some(p) => {
            let p = resolve(base, &p);
            let iox = Document::read(&p)?;
            let mut cfg: iceoryx2::config::Config = iox.parse()?;
            user_root(&iox, &mut cfg)?;
            (Some(p), cfg)
        }
        None => {
            let mut cfg = iceoryx2::config::Config::default();
            user_root(doc, &mut cfg)?;
            (None, cfg)
        }
    };
    let prefix = String::from(sys.prefix);
    let iox_prefix = iceoryx2_prefix(&prefix);
    iceoryx2.global.prefix =
        iceoryx2::prelude::FileName::new(iox_prefix.as_bytes()).map_err(|e| {
            doc.error(
                "system.prefix",
                format!("expected a prefix usable as a file name, got \"{prefix}\" ({e:?})"),
            )
        })?;

    Ok(SystemConfig {
        path: path.to_path_buf(),
        prefix,
        clock: sys.clock,
        rate_hz,
        run_dir: sys.run_dir.unwrap_or_else(|| PathBuf::from("runs")),
        scenario: sys.scenario.map(|p| resolve(base, &p)),
        sched_fifo: sys.sched_fifo.unwrap_or(true),
        instances,
        supervisor,
        safety,
        logger: LoggerSettings {
            on_write_error: raw.logger.on_write_error.unwrap_or_default(),
            part_span: seconds_or(raw.logger.part_s, super::DEFAULT_PART_SPAN),
        },
        services,
        start_order,
        iceoryx2_path,
        iceoryx2,
    })
}

/// `services[i]` of a system ticking at `system_hz`; names of dependencies
/// are checked later, against all services.
fn service(
    doc: &Document,
    base: &Path,
    system_hz: f64,
    i: usize,
    rs: RawService,
) -> Result<ServiceConfig, ConfigError> {
    let key = |field: &str| format!("services[{i}].{field}");
    let name = String::from(rs.name);
    let kind = match (rs.builtin, rs.exe) {
        (Some(_), Some(_)) => {
            return Err(doc.error(
                &format!("services[{i}]"),
                "expected either `builtin` or `exe`, not both",
            ));
        }
        (None, Some(exe)) => ServiceKind::External(resolve(base, &exe)),
        (builtin, None) => {
            let (builtin, field) = match builtin {
                Some(b) => (b, "builtin"),
                None => (name.clone(), "name"),
            };
            if !BUILTIN_SERVICES.contains(&builtin.as_str()) {
                return Err(doc.error(
                    &key(field),
                    format!(
                        "expected a built-in service ({}) or `exe = \"PATH\"` for an external binary, got \"{builtin}\"",
                        BUILTIN_SERVICES.join(", ")
                    ),
                ));
            }
            ServiceKind::Builtin(builtin)
        }
    };
    let (rate, divider) = match (rs.rate_hz, rs.divider) {
        (Some(_), Some(_)) => {
            return Err(doc.error(
                &format!("services[{i}]"),
                "expected either `rate_hz` or `divider`, not both",
            ));
        }
        (Some(r), None) => {
            let r = r.get();
            if r > system_hz {
                return Err(doc.error(
                    &key("rate_hz"),
                    format!("expected at most the system rate {system_hz} Hz, got {r}"),
                ));
            }
            let ratio = system_hz / r;
            // A rate that does not divide the system rate steps every tick.
            let divider = if (ratio - ratio.round()).abs() < 1e-9 {
                ratio.round() as u32
            } else {
                1
            };
            (r, divider)
        }
        (None, Some(0)) => {
            return Err(doc.error(&key("divider"), "expected a positive integer, got 0"));
        }
        (None, Some(d)) => (system_hz / f64::from(d), d),
        (None, None) => (system_hz, 1),
    };
    let period = 1.0 / rate;
    let restart = RestartPolicy {
        mode: rs.restart.policy.unwrap_or(RestartMode::Never),
        max_restarts: rs.restart.max_restarts.unwrap_or(raw::MAX_RESTARTS),
        backoff: seconds_or(rs.restart.backoff_s, raw::BACKOFF),
        backoff_max: seconds_or(rs.restart.backoff_max_s, raw::BACKOFF_MAX),
    };
    let hb = rs
        .watchdog
        .heartbeat_timeout_s
        .map_or(raw::HEARTBEAT_TIMEOUT_S, Seconds::get);
    let hb_floor = period.max(1.0 / HEARTBEAT_RATE_HZ);
    if hb <= hb_floor {
        return Err(doc.error(
            &key("watchdog.heartbeat_timeout_s"),
            format!("expected more than the heartbeat/step period {hb_floor} s, got {hb}"),
        ));
    }
    let trigger_timeout = match rs.watchdog.trigger_timeout_s {
        None => None,
        Some(t) if t.get() <= period => {
            return Err(doc.error(
                &key("watchdog.trigger_timeout_s"),
                format!(
                    "expected more than the step period {period} s, got {}",
                    t.get()
                ),
            ));
        }
        Some(t) => Some(t.duration()),
    };
    Ok(ServiceConfig {
        name,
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
    })
}

/// Topological order (dependencies first, otherwise config order); errors on
/// unknown dependencies and cycles.
fn dependency_order(
    doc: &Document,
    services: &[ServiceConfig],
    index_of: &HashMap<String, usize>,
) -> Result<Vec<usize>, ConfigError> {
    for (i, s) in services.iter().enumerate() {
        for (j, dep) in s.depends_on.iter().enumerate() {
            let key = format!("services[{i}].depends_on[{j}]");
            if !index_of.contains_key(dep) {
                return Err(doc.error(
                    &key,
                    format!("expected the name of a configured service, got \"{dep}\""),
                ));
            }
            if dep == &s.name {
                return Err(doc.error(
                    &key,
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
            return Err(doc.error(
                &format!("services[{}].depends_on", cycle[0]),
                format!("expected no dependency cycle, found {}", names.join(" -> ")),
            ));
        }
    }
    Ok(order)
}
