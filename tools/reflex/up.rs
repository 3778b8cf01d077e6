//! `reflex up`: load the config, become the supervisor (or start one detached),
//! run until the duration ends, Ctrl-C or `reflex down`.

use std::io::{IsTerminal, Read};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use reflex_runtime::config::{
    ClockMode, RestartMode, RestartPolicy, ServiceConfig, ServiceKind, SystemConfig, WatchdogBounds,
};
use reflex_scenario::CommandSource;
use reflex_supervisor::process::StderrSink;
use reflex_supervisor::{DeadmanSource, RunError, RunOptions, RunOutcome};

use crate::exit;
use crate::progress::{Progress, UpObserver};
use crate::summary::{RecordingPart, RunSummary, ServiceMisses};

/// The built-ins of the master site: started only when the scenario's
/// operator drives the exoskeleton (`[command] source = "master"`).
pub const MASTER_BUILTINS: [&str; 2] = ["master-rt", "force-reflection"];
/// The built-in that plays a scenario's `[command]` script: started only when
/// the script is the command source.
pub const SCRIPT_BUILTIN: &str = "script";

pub const EXIT_CODES: &str = "\
Exit codes:
  0  the run ended without a fault
  1  a fault was latched during the run (even if reset later)
  2  usage or configuration error (the message names the file and key)
  3  another supervisor is already running on this system prefix
  4  services did not all become healthy: one ended before its first
     heartbeat (its error is printed, nothing is restarted), or not all sent
     one within supervisor.startup_timeout_s
  5  internal error (iceoryx2 or the operating system refused something)
  6  the system prefix belongs to another user (permission denied), or this
     user's iceoryx2 root directory is not private";

/// Start the system: the supervisor and every configured service.
#[derive(Debug, clap::Args)]
#[command(after_help = EXIT_CODES)]
pub struct UpArgs {
    /// System configuration.
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
    /// Scenario file (its `duration_s` and `clock` apply unless given here); passed to
    /// every service. Default: the config's `[system] scenario`.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Lockstep clock: the simulator is the clock (overrides config and scenario).
    #[arg(long, conflicts_with = "realtime")]
    pub lockstep: bool,
    /// Realtime clock: devices set the beat (overrides config and scenario).
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many seconds of wall time. Default: in realtime the
    /// scenario's duration_s; in lockstep none, because there the sim (the
    /// clock) ends the run after duration_s of simulated time. Without either,
    /// run until Ctrl-C or `reflex down`.
    #[arg(long, value_name = "SECS")]
    pub duration: Option<f64>,
    /// Record to this MCAP file (default: run_dir/UTC_TIMESTAMP.mcap).
    #[arg(long, value_name = "FILE", conflicts_with = "no_record")]
    pub record: Option<PathBuf>,
    /// Run without the logger service.
    #[arg(long)]
    pub no_record: bool,
    /// Return once every service is healthy, leaving the supervisor running.
    #[arg(long)]
    pub detach: bool,
}

/// Environment variable carrying the readiness pipe of a detached supervisor.
const READY_FD_ENV: &str = "REFLEX_READY_FD";
/// Environment variable carrying the run id from a detaching parent.
const RUN_ID_ENV: &str = "REFLEX_RUN_ID";

pub fn run(args: UpArgs) -> ExitCode {
    let cfg = match SystemConfig::load(&args.config) {
        Ok(c) => c,
        Err(e) => return exit::config_error(&e),
    };
    // Another user's system: refused before a run directory or log is made.
    if let Err(e) = reflex_runtime::access::check_owner(&cfg.prefix) {
        eprintln!("error: {e}");
        return ExitCode::from(exit::NOT_OWNER);
    }
    let mut args = args;
    if args.scenario.is_none() {
        args.scenario = cfg.scenario.clone();
    }
    // Every file the run will read, before anything is created: a mistake
    // is an error here (exit 2), not a service crash-looping after start.
    let checked = match crate::preflight::check(&cfg, args.scenario.as_deref(), !args.no_record) {
        Ok(c) => c,
        Err(msg) => {
            eprintln!("error: {msg}");
            return ExitCode::from(exit::USAGE);
        }
    };
    crate::preflight::print_warnings(&checked.warnings);
    let scenario = checked.scenario.as_ref();
    let clock = if args.lockstep {
        ClockMode::Lockstep
    } else if args.realtime {
        ClockMode::Realtime
    } else {
        scenario
            .and_then(|s| s.clock)
            .map_or(cfg.clock, |c| match c {
                reflex_config::ClockMode::Lockstep => ClockMode::Lockstep,
                reflex_config::ClockMode::Realtime => ClockMode::Realtime,
            })
    };
    // In lockstep the scenario's duration is simulated time, kept by the sim.
    let scenario_wall_duration = match clock {
        ClockMode::Realtime => scenario.and_then(|s| s.duration_s),
        ClockMode::Lockstep => None,
    };
    let duration = match args.duration.or(scenario_wall_duration) {
        Some(d) if !(d.is_finite() && d > 0.0) => {
            eprintln!("error: --duration: expected a positive number of seconds, got {d}");
            return ExitCode::from(exit::USAGE);
        }
        d => d.map(Duration::from_secs_f64),
    };
    // A detached supervisor gets its run id from the parent, so both name the same log.
    let run_id = std::env::var(RUN_ID_ENV).unwrap_or_else(|_| utc_timestamp());
    if args.detach {
        return detach(&args, &cfg, &run_id);
    }

    let source = scenario.map_or(CommandSource::Script, |s| s.command_source());
    let (cfg, enabled, record) = match select_services(cfg, &args, &run_id, source) {
        Ok(x) => x,
        Err(msg) => {
            eprintln!("error: {msg}");
            return ExitCode::from(exit::USAGE);
        }
    };
    let self_exe = match std::env::current_exe() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: cannot find the reflex executable: {e}");
            return ExitCode::from(exit::INTERNAL);
        }
    };
    let ready_pipe = take_ready_pipe();
    // On a terminal: one live line, and only warnings and errors above it
    // (every service's full log is in its file under the run directory).
    let progress = std::io::stderr().is_terminal().then(Progress::start);
    let (human_log, stderr) = match &progress {
        Some(p) => (
            reflex_runtime::logging::StderrLog::WarningsTo(p.log_writer()),
            StderrSink::Filtered(p.line_writer()),
        ),
        None => (
            reflex_runtime::logging::StderrLog::All,
            StderrSink::Passthrough,
        ),
    };
    crate::service::init_process_with("supervisor", Some(&cfg.run_dir.join(&run_id)), human_log);
    let mut observer = UpObserver::new(
        progress.clone(),
        1.0 / cfg.rate_hz,
        source == CommandSource::Master,
    );
    let opts = RunOptions {
        config: cfg,
        enabled,
        clock,
        scenario: args.scenario.clone(),
        duration,
        record,
        run_id,
        self_exe,
        on_ready: ready_pipe.map(|fd| {
            Box::new(move || {
                let mut f = std::fs::File::from(fd);
                // The parent only waits for this byte; if it is gone, nothing to tell.
                let _ = std::io::Write::write_all(&mut f, &[0u8]);
            }) as Box<dyn FnOnce()>
        }),
        deadman_source: match source {
            CommandSource::Master => DeadmanSource::Master,
            CommandSource::Script => DeadmanSource::Teleop,
        },
        stderr,
    };
    let record = opts.record.clone();
    let result = reflex_supervisor::run_observed(opts, &mut observer);
    if let Some(p) = &progress {
        p.finish();
    }
    match result {
        Ok(report) => {
            if let Some(reason) = &report.startup_failure {
                eprintln!("error: start-up failed: {reason}");
            } else {
                if let Some(why) = &report.never_engaged {
                    // A run can end cleanly without ever moving; say so rather than stay silent.
                    eprintln!("note: the system never engaged: {why}");
                }
                let summary = RunSummary {
                    forces: observer.forces.forces(),
                    has_master: source == CommandSource::Master,
                    faults: report.faults.clone(),
                    warnings: report
                        .services
                        .iter()
                        .filter_map(|s| {
                            let w = s.warning.as_ref()?;
                            Some(format!("service {}: {w}", s.name))
                        })
                        .collect(),
                    misses: report
                        .services
                        .iter()
                        .map(|s| ServiceMisses {
                            name: s.name.clone(),
                            misses: s.misses,
                        })
                        .collect(),
                    recording_parts: record.as_deref().map(recording_parts).unwrap_or_default(),
                    recording: record,
                    // A live run keeps only the last stretch of forces and counts no gaps.
                    ..RunSummary::default()
                };
                print!("{}", summary.render());
            }
            match report.outcome {
                RunOutcome::Clean => ExitCode::SUCCESS,
                outcome => ExitCode::from(outcome as u8),
            }
        }
        Err(e @ RunError::AnotherSupervisor { .. }) => {
            eprintln!("error: {e}");
            ExitCode::from(exit::ANOTHER_SUPERVISOR)
        }
        Err(e @ RunError::Access(_)) => {
            eprintln!("error: {e}");
            ExitCode::from(exit::NOT_OWNER)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(exit::INTERNAL)
        }
    }
}

/// The files of the run's recording when they are more than one finished
/// file: a run longer than `[logger] part_s` continues in a new part, so
/// does a logger restarted mid-run, and one that was killed leaves its file
/// cut off after its last chunk.
fn recording_parts(path: &Path) -> Vec<RecordingPart> {
    let files: Vec<_> = reflex_runtime::recording_files::parts(path)
        .iter()
        .filter_map(|p| match reflex_logger::parts::inspect(p) {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::warn!(error = %e, "cannot read a part of the recording");
                None
            }
        })
        .collect();
    if files.len() <= 1 && files.iter().all(|f| f.complete) {
        return Vec::new();
    }
    let origin = files
        .iter()
        .filter_map(|f| f.log_time_ns.map(|(first, _)| first))
        .min()
        .unwrap_or(0);
    let s = |ns: u64| ns.saturating_sub(origin) as f64 * 1e-9;
    files
        .into_iter()
        .map(|f| RecordingPart {
            span_s: f.log_time_ns.map(|(a, b)| (s(a), s(b))),
            path: f.path,
            complete: f.complete,
            messages: f.messages,
        })
        .collect()
}

/// Whether service `s` takes part in a run whose commands come from `source`:
/// the master site's built-ins only with the master, the script only with the
/// script; every other service always.
pub fn serves_source(s: &ServiceConfig, source: CommandSource) -> bool {
    let ServiceKind::Builtin(builtin) = &s.kind else {
        return true;
    };
    match source {
        CommandSource::Script => !MASTER_BUILTINS.contains(&builtin.as_str()),
        CommandSource::Master => builtin != SCRIPT_BUILTIN,
    }
}

/// The services of this run: the configured ones that serve the command
/// `source` ([`serves_source`]), plus a logger unless `--no-record`. Returns
/// the config (with a default logger added when it had none), which services
/// run, and the recording path.
fn select_services(
    mut cfg: SystemConfig,
    args: &UpArgs,
    run_id: &str,
    source: CommandSource,
) -> Result<(SystemConfig, Vec<bool>, Option<PathBuf>), String> {
    let is_logger = |s: &ServiceConfig| s.kind == ServiceKind::Builtin("logger".into());
    if source == CommandSource::Master {
        let has = |b: &str| {
            cfg.services
                .iter()
                .any(|s| s.kind == ServiceKind::Builtin(b.into()))
        };
        if let Some(missing) = MASTER_BUILTINS.iter().find(|b| !has(b)) {
            return Err(format!(
                "{}: the scenario's [command] source = \"master\" needs the built-in service \"{missing}\", which this config does not run",
                cfg.path.display()
            ));
        }
    }
    if args.no_record {
        let enabled = cfg
            .services
            .iter()
            .map(|s| !is_logger(s) && serves_source(s, source))
            .collect();
        return Ok((cfg, enabled, None));
    }
    let record = args
        .record
        .clone()
        .unwrap_or_else(|| cfg.run_dir.join(format!("{run_id}.mcap")));
    if !cfg.services.iter().any(is_logger) {
        if cfg.service("logger").is_some() {
            return Err(format!(
                "{}: a service is named \"logger\" but is not the built-in logger; rename it or pass --no-record",
                cfg.path.display()
            ));
        }
        // The recorder is part of every recorded run, configured or not.
        cfg.services.push(ServiceConfig {
            name: "logger".into(),
            kind: ServiceKind::Builtin("logger".into()),
            args: Vec::new(),
            core: None,
            rate_hz: cfg.rate_hz,
            divider: 1,
            restart: RestartPolicy {
                mode: RestartMode::Never,
                max_restarts: 0,
                backoff: Duration::from_millis(500),
                backoff_max: Duration::from_secs(5),
            },
            watchdog: WatchdogBounds {
                heartbeat_timeout: Duration::from_secs(1),
                trigger_timeout: None,
            },
            depends_on: Vec::new(),
        });
        // First to start, last to stop: it sees every sample of the run.
        let idx = cfg.services.len() - 1;
        cfg.start_order.insert(0, idx);
    }
    let enabled = cfg
        .services
        .iter()
        .map(|s| serves_source(s, source))
        .collect();
    Ok((cfg, enabled, Some(record)))
}

/// `--detach`: start this command again without `--detach` in its own session and
/// wait until it reports every service healthy (or exits).
fn detach(args: &UpArgs, cfg: &SystemConfig, run_id: &str) -> ExitCode {
    let log_path = cfg.run_dir.join(run_id).join("supervisor.stderr");
    let log = match log_path
        .parent()
        .map(reflex_runtime::access::create_run_dir)
        .unwrap_or(Ok(()))
        .and_then(|()| reflex_runtime::access::create_run_file(&log_path))
    {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: cannot create {}: {e}", log_path.display());
            return ExitCode::from(exit::INTERNAL);
        }
    };
    let (read_end, write_end) = match reflex_supervisor::process::pipe() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: pipe: {e}");
            return ExitCode::from(exit::INTERNAL);
        }
    };
    let exe = match std::env::current_exe() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: cannot find the reflex executable: {e}");
            return ExitCode::from(exit::INTERNAL);
        }
    };
    let child_args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--detach")
        .collect();
    let write_raw = std::os::fd::AsRawFd::as_raw_fd(&write_end);
    let mut cmd = std::process::Command::new(exe);
    cmd.args(&child_args)
        .env(READY_FD_ENV, write_raw.to_string())
        .env(RUN_ID_ENV, run_id)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        // Not our stderr: a caller reading it to the end must not wait for the supervisor.
        .stderr(log);
    reflex_supervisor::process::detach_keeping(&mut cmd, write_raw);
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: cannot start the supervisor: {e}");
            return ExitCode::from(exit::INTERNAL);
        }
    };
    drop(write_end);
    let mut byte = [0u8; 1];
    let mut reader = std::fs::File::from(read_end);
    match reader.read(&mut byte) {
        Ok(1) => {
            println!(
                "supervisor running (pid {}), log {}; stop it with `reflex down --config {}`",
                child.id(),
                log_path.display(),
                args.config.display()
            );
            ExitCode::SUCCESS
        }
        _ => {
            // The supervisor ended before everything was healthy: report its code.
            match child.wait() {
                Ok(status) => ExitCode::from(status.code().unwrap_or(exit::INTERNAL as i32) as u8),
                Err(e) => {
                    eprintln!("error: waiting for the supervisor: {e}");
                    ExitCode::from(exit::INTERNAL)
                }
            }
        }
    }
}

fn take_ready_pipe() -> Option<OwnedFd> {
    let fd: std::os::fd::RawFd = std::env::var(READY_FD_ENV).ok()?.parse().ok()?;
    // SAFETY: called before the supervisor starts any thread, so no other thread
    // reads the environment concurrently.
    unsafe {
        std::env::remove_var(READY_FD_ENV);
        std::env::remove_var(RUN_ID_ENV);
    }
    reflex_supervisor::process::adopt_fd(fd)
}

/// `20261214T093015Z` for the current UTC time.
pub fn utc_timestamp() -> String {
    reflex_runtime::logging::utc_timestamp(std::time::SystemTime::now())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use reflex_runtime::logging::civil_from_days;

    /// Both sites, like config/system.toml.
    const BOTH_SITES: &str = "[system]\nprefix = \"t\"\nclock = \"lockstep\"\nrate_hz = 1000.0\n\n\
        [[services]]\nname = \"logger\"\n\
        [[services]]\nname = \"sim\"\n\
        [[services]]\nname = \"script\"\ndepends_on = [\"sim\"]\n\
        [[services]]\nname = \"master-rt\"\ndepends_on = [\"sim\"]\n\
        [[services]]\nname = \"force-reflection\"\ndepends_on = [\"master-rt\"]\n\
        [[services]]\nname = \"merlin-link\"\nrate_hz = 250.0\n\
        depends_on = [\"sim\", \"script\", \"master-rt\"]\n\
        [[services]]\nname = \"tool\"\nexe = \"/bin/true\"\n";

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        up: UpArgs,
    }

    fn selected(source: CommandSource, extra: &[&str]) -> Vec<String> {
        let cfg = SystemConfig::from_toml_str(std::path::Path::new("s.toml"), BOTH_SITES)
            .expect("config");
        let args = Cli::parse_from(std::iter::once("up").chain(extra.iter().copied())).up;
        let (cfg, enabled, _) = select_services(cfg, &args, "run", source).expect("selected");
        cfg.services
            .iter()
            .zip(enabled)
            .filter(|(_, e)| *e)
            .map(|(s, _)| s.name.clone())
            .collect()
    }

    #[test]
    fn the_command_source_picks_the_services() {
        assert_eq!(
            selected(CommandSource::Script, &[]),
            ["logger", "sim", "script", "merlin-link", "tool"],
            "a script run starts no master service"
        );
        assert_eq!(
            selected(CommandSource::Master, &[]),
            [
                "logger",
                "sim",
                "master-rt",
                "force-reflection",
                "merlin-link",
                "tool"
            ],
            "a master run starts no script"
        );
        assert_eq!(
            selected(CommandSource::Master, &["--no-record"]),
            [
                "sim",
                "master-rt",
                "force-reflection",
                "merlin-link",
                "tool"
            ]
        );
    }

    #[test]
    fn a_master_run_needs_the_master_services() {
        let text = BOTH_SITES.replace(
            "name = \"force-reflection\"",
            "name = \"fr\"\nexe = \"/bin/true\"",
        );
        let cfg =
            SystemConfig::from_toml_str(std::path::Path::new("s.toml"), &text).expect("config");
        let args = Cli::parse_from(["up"]).up;
        let e = select_services(cfg, &args, "run", CommandSource::Master).expect_err("refused");
        assert!(
            e.contains("s.toml")
                && e.contains("source = \"master\"")
                && e.contains("\"force-reflection\""),
            "{e}"
        );
    }

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        // 2026-12-14
        assert_eq!(civil_from_days(20_801), (2026, 12, 14));
    }
}
