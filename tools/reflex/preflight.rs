//! `reflex up`'s check of every file the run will read, before anything is
//! created: the scenario (every table, against the slave's arm file) and the
//! files each built-in service loads at start-up, found the way the service
//! finds them (its file flags in `args`, else the default beside
//! system.toml). A mistake in any of them is reported here, with its file,
//! key and line, instead of by a service that crash-loops after start.

use std::path::Path;

use reflex_kinematics::ArmSpec;
use reflex_runtime::config::{ServiceConfig, ServiceKind, SystemConfig};
use reflex_scenario::{EngageThresholds, Scenario, Warning};

/// The parsed scenario (if the run has one) and what it will not do as written.
pub struct Checked {
    pub scenario: Option<Scenario>,
    pub warnings: Vec<Warning>,
}

/// Checks the scenario at `scenario` and the files of every built-in service
/// of `cfg` (the logger's only when `record`); the error is the line to print.
pub fn check(cfg: &SystemConfig, scenario: Option<&Path>, record: bool) -> Result<Checked, String> {
    let scenario = scenario
        .map(Scenario::load)
        .transpose()
        .map_err(|e| e.to_string())?;
    let engage = EngageThresholds {
        max_linear_rate: cfg.safety.engage_max_linear_rate,
        max_angular_rate: cfg.safety.engage_max_angular_rate,
    };
    let warnings = scenario
        .as_ref()
        .map(|s| s.warnings(engage))
        .unwrap_or_default();
    let source = scenario.as_ref().map_or(
        reflex_scenario::CommandSource::Script,
        Scenario::command_source,
    );
    let mut logger_seen = false;
    for (i, service) in cfg.services.iter().enumerate() {
        let ServiceKind::Builtin(builtin) = &service.kind else {
            continue;
        };
        // A service this run does not start reads nothing (e.g. `script`
        // when the master is the command source).
        if !crate::up::serves_source(service, source) {
            continue;
        }
        if builtin == "logger" {
            logger_seen = true;
            if !record {
                continue;
            }
        }
        let args_error =
            |e: anyhow::Error| format!("{}: services[{i}].args: {e:#}", cfg.path.display());
        check_service(cfg, service, builtin, scenario.as_ref(), args_error)?;
    }
    // `reflex up` records with a default logger when the config has none.
    if record && !logger_seen {
        check_logger_arms(cfg, &[], |e| format!("{e:#}"))?;
    }
    Ok(Checked { scenario, warnings })
}

/// The scenario's warnings on stderr; logging is not set up yet (the
/// supervisor's log starts with the run), so through a scoped subscriber.
pub fn print_warnings(warnings: &[Warning]) {
    if warnings.is_empty() {
        return;
    }
    let stderr = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
        .finish();
    tracing::subscriber::with_default(stderr, || {
        for w in warnings {
            tracing::warn!("{w}");
        }
    });
}

fn load_arm(path: &Path) -> Result<ArmSpec, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read the arm file: {e}", path.display()))?;
    ArmSpec::from_toml_str(&text, &path.display().to_string()).map_err(|e| e.to_string())
}

/// The scenario's start pose against the slave's arm file.
fn check_arm(scenario: Option<&Scenario>, arm_path: &Path) -> Result<(), String> {
    let arm = load_arm(arm_path)?;
    if let Some(s) = scenario {
        s.check_arm(&arm).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The error of a service's own loader: its chain names the file and key.
fn loader(e: anyhow::Error) -> String {
    format!("{e:#}")
}

/// What `service` loads at start-up, loaded and checked as it does (the
/// builders used here are the services' own and create nothing); a bad
/// argument in its `args` is reported through `args_error`.
fn check_service(
    cfg: &SystemConfig,
    service: &ServiceConfig,
    builtin: &str,
    scenario: Option<&Scenario>,
    args_error: impl Fn(anyhow::Error) -> String,
) -> Result<(), String> {
    match builtin {
        "sim" => {
            let args = reflex_sim::SimArgs::parse(&service.args).map_err(args_error)?;
            let files = args.files(&cfg.path, &cfg.instances.slave, &cfg.instances.master);
            check_arm(scenario, &files.arm)?;
            reflex_sim::build_world(scenario, &files.arm, &files.jr3, &files.link)
                .map_err(loader)?;
        }
        "jr3-reader" => {
            let args = reflex_jr3_reader::ReaderArgs::parse(&service.args).map_err(args_error)?;
            let (jr3, arm) = args.files(&cfg.path, &cfg.instances.slave);
            check_arm(scenario, &arm)?;
            let initial_q = scenario.map_or_else(
                || reflex_scenario::WorldConfig::default().merlin.initial_q_rad,
                |s| s.world.merlin.initial_q_rad,
            );
            reflex_jr3_reader::build_reader(
                &jr3,
                &arm,
                service.rate_hz,
                initial_q,
                args.tare_ticks,
            )
            .map_err(loader)?;
        }
        "script" => {
            reflex_script::service::parse_trigger(&service.args).map_err(args_error)?;
            let s = scenario.ok_or_else(|| {
                format!(
                    "service `{}` needs a scenario with a [command] table (--scenario FILE)",
                    service.name
                )
            })?;
            s.script().map_err(|e| e.to_string())?;
        }
        "merlin-link" => {
            let args =
                reflex_merlin_link::setup::LinkArgs::parse(&service.args).map_err(args_error)?;
            let files = args.files(&cfg.path, &cfg.instances.slave);
            check_arm(scenario, &files.arm)?;
            reflex_merlin_link::setup::load(&files, scenario.map(Scenario::file), service.rate_hz)
                .map_err(loader)?;
        }
        "master-rt" | "force-reflection" => {
            let args = reflex_master_rt::MasterArgs::parse(&service.args).map_err(args_error)?;
            let files = args.files(&cfg.path, &cfg.instances.master);
            let setup =
                reflex_master_rt::load(&files, scenario.map(Scenario::file)).map_err(loader)?;
            // Builds the core as the service will (the arm file must carry the
            // coupling, link masses and motor limits it needs).
            if builtin == "master-rt" {
                setup.master_rt(service.rate_hz).map_err(loader)?;
            } else {
                setup.force_reflection(service.rate_hz).map_err(loader)?;
            }
        }
        "logger" => check_logger_arms(cfg, &service.args, args_error)?,
        // BUILTIN_SERVICES names no other; a new one adds its files here.
        _ => {}
    }
    Ok(())
}

/// The logger's `--arms DIR` (default `arms/` beside system.toml): the arm
/// files of both instances, where they exist (a missing one only leaves its
/// frames out of `/tf`).
fn check_logger_arms(
    cfg: &SystemConfig,
    args: &[String],
    args_error: impl Fn(anyhow::Error) -> String,
) -> Result<(), String> {
    let arms = reflex_logger::arms_arg(args).map_err(|e| args_error(e.into()))?;
    let dir = reflex_logger::arms_dir(&cfg.path, arms.as_ref());
    for instance in [&cfg.instances.slave, &cfg.instances.master] {
        // A missing one is the logger's warning at start, not an error.
        if reflex_logger::arm_path(&dir, instance).exists() {
            reflex_logger::load_arm(&dir, instance).map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}
