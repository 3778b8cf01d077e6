//! The supervisor process: feeds the pure core with what happens (children
//! reaped, heartbeats, dead nodes, teleop input, CLI requests, signals) and
//! carries out its actions.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use reflex_runtime::config::{ClockMode, Invocation, ServiceKind, SystemConfig};
use reflex_runtime::node::{SystemContext, SystemNode};

use crate::control::{
    ClientError, ControlResponse, ControlServiceError, SUPERVISOR_NODE, control_service,
    supervisor_alive,
};
use crate::ipc::Channels;
use crate::process::{Children, LaunchSpec, StderrSink};
use crate::state::{DeadmanSource, SystemStateMachine};
use crate::supervision::{
    Action, Event, HealthReport, Reply, RunReport, ShutdownCause, SupervisorCore,
};

/// Loop period: heartbeats, requests and reaping are looked at this often.
const LOOP_PERIOD: Duration = Duration::from_millis(5);
/// A realtime loop round later than this after the previous one means the
/// supervisor itself stalled (stopped, starved): no watchdog ran meanwhile,
/// so it latches a fault. Half the services' own bound on its silence
/// ([`reflex_runtime::harness::SUPERVISOR_SILENCE_NS`]), so that whenever
/// they stepped as in a fault, the system is latched in one too.
const STALL_BOUND: Duration =
    Duration::from_nanos(reflex_runtime::harness::SUPERVISOR_SILENCE_NS / 2);

/// Lockstep: the data channels the supervisor reads (teleop, master state,
/// `sim/truth`) are drained this many times per loop round. Their
/// publishers wait for a full reader, so a reader that empties a 16-sample
/// buffer once per 5 ms round caps the whole system at 3.2 kHz (3.2× real
/// time); draining every 0.5 ms lifts that cap to ~30×, for a few cheap
/// receives per slice.
const LOCKSTEP_DRAINS_PER_ROUND: u32 = 10;

/// Everything one run needs.
pub struct RunOptions {
    /// The validated system configuration.
    pub config: SystemConfig,
    /// Which of `config.services` take part (e.g. the logger not with `--no-record`).
    pub enabled: Vec<bool>,
    /// Effective clock mode (CLI > scenario > config).
    pub clock: ClockMode,
    /// Scenario handed to every service with `--scenario`.
    pub scenario: Option<PathBuf>,
    /// Wall time after which the run ends by itself.
    pub duration: Option<Duration>,
    /// MCAP path handed to the logger.
    pub record: Option<PathBuf>,
    /// Names `<run_dir>/<run_id>/`.
    pub run_id: String,
    /// The `reflex` executable (built-in services run as `reflex service NAME`).
    pub self_exe: PathBuf,
    /// Called once when every service is healthy.
    pub on_ready: Option<Box<dyn FnOnce()>>,
    /// Whose deadman the engage rule follows (the scenario's command source).
    pub deadman_source: DeadmanSource,
    /// Where the services' stderr lines go.
    pub stderr: StderrSink,
}

/// Watches a run from inside the supervisor's loop, read-only: the samples a
/// progress line and an end-of-run summary need. Called between the loop's
/// other work, so each call must be quick (no blocking, no I/O waits).
pub trait RunObserver {
    /// Whether to subscribe to `sim/truth` for [`RunObserver::truth`].
    fn wants_truth(&self) -> bool {
        true
    }

    /// One `sim/truth` sample; every one, in order.
    fn truth(&mut self, _truth: &reflex_msgs::SimTruth) {}

    /// Once per loop round (every few ms), after the round's events, with
    /// the system state.
    fn round(&mut self, _system: &SystemStateMachine) {}
}

/// An observer that watches nothing.
struct Unobserved;

impl RunObserver for Unobserved {
    fn wants_truth(&self) -> bool {
        false
    }
}

/// Why a run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A supervisor is alive on this prefix already (exit code 3).
    #[error(
        "another supervisor{} is already running on system prefix \"{prefix}\"; stop it with `reflex down` or use another prefix",
        pid.map(|p| format!(" (pid {p})")).unwrap_or_default()
    )]
    AnotherSupervisor {
        /// The system prefix.
        prefix: String,
        /// The other supervisor's pid, when known.
        pid: Option<u32>,
    },
    /// The system prefix is another user's (or this user's iceoryx2 root
    /// is unsafe): nothing was started, and nothing of it is touched.
    #[error(transparent)]
    Access(#[from] reflex_runtime::access::AccessError),
    /// iceoryx2 could not list the prefix's nodes (to look for another supervisor).
    #[error(transparent)]
    Scan(ClientError),
    /// The supervisor's node could not be created.
    #[error(transparent)]
    Node(reflex_runtime::node::NodeError),
    /// The control service could not be opened.
    #[error(transparent)]
    Control(#[from] ControlServiceError),
    /// iceoryx2 or the operating system refused something at set-up.
    #[error("{0}")]
    Setup(String),
}

/// The command line of service `i` of the run: `reflex service BUILTIN <invocation>
/// [-- args]` or `EXE args <invocation>`.
pub fn launch_spec(opts: &RunOptions, i: usize) -> LaunchSpec {
    let cfg = &opts.config;
    let s = &cfg.services[i];
    let mut inv = Invocation::new(s.name.clone(), cfg.path.clone());
    inv.clock = Some(opts.clock);
    inv.run_dir = Some(cfg.run_dir.join(&opts.run_id));
    inv.scenario = opts.scenario.clone();
    let (program, args) = match &s.kind {
        ServiceKind::Builtin(builtin) => {
            if builtin == "logger" {
                inv.record = opts.record.clone();
            }
            let mut a = vec!["service".to_string(), builtin.clone()];
            a.extend(inv.to_args());
            a.extend(s.args.iter().cloned());
            (opts.self_exe.clone(), a)
        }
        ServiceKind::External(exe) => {
            let mut a = s.args.clone();
            a.extend(inv.to_args());
            (exe.clone(), a)
        }
    };
    LaunchSpec {
        program,
        args,
        env: Vec::new(),
    }
}

/// Run the system until the duration ends, a signal, or `reflex down`. A run that
/// ends leaves nothing of its prefix in shared memory. The report says how it
/// ended: the outcome (exit code), why a start-up failed, and why the system
/// never engaged if it did not.
pub fn run(opts: RunOptions) -> Result<RunReport, RunError> {
    run_observed(opts, &mut Unobserved)
}

/// [`run()`], with `observer` shown what the run does as it goes.
pub fn run_observed(
    opts: RunOptions,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    let ctx = SystemContext::from_config(&opts.config, opts.clock);
    let result = run_system(opts, &ctx, observer);
    if !matches!(
        result,
        Err(RunError::AnotherSupervisor { .. } | RunError::Access(_))
    ) {
        // Every node of the run is gone now (a CLI still connected keeps them).
        match reflex_runtime::node::remove_system_files(&ctx) {
            Ok(n) => tracing::debug!(files = n, "removed the system's iceoryx2 files"),
            Err(e) => tracing::info!(error = %e, "left the system's iceoryx2 files"),
        }
    }
    result
}

/// Watchdog bounds as they apply in `clock`. In lockstep, time is the
/// simulation's: a step waits for every input of its tick and a publisher
/// for its slowest reader (up to `LOCKSTEP_BLOCK_LIMIT`), so one starved
/// process stalls every service's steps for a while without anyone being at
/// fault. There the trigger watchdog is off, and a heartbeat may be late by
/// that block limit on top of its bound; dead, exited and hung processes are
/// still caught.
pub fn effective_watchdogs(mut cfg: SystemConfig, clock: ClockMode) -> SystemConfig {
    if clock == ClockMode::Lockstep {
        for s in &mut cfg.services {
            s.watchdog.trigger_timeout = None;
            s.watchdog.heartbeat_timeout += reflex_runtime::channel::LOCKSTEP_BLOCK_LIMIT;
        }
    }
    cfg
}

fn run_system(
    mut opts: RunOptions,
    ctx: &SystemContext,
    observer: &mut dyn RunObserver,
) -> Result<RunReport, RunError> {
    let cfg = effective_watchdogs(opts.config.clone(), opts.clock);
    let alive = supervisor_alive(&cfg).map_err(|e| match e {
        ClientError::Access(e) => RunError::Access(e),
        e => RunError::Scan(e),
    })?;
    if let Some(pid) = alive {
        return Err(RunError::AnotherSupervisor {
            prefix: cfg.prefix.clone(),
            pid: Some(pid),
        });
    }
    reflex_runtime::stop::install_signal_handlers()
        .map_err(|e| RunError::Setup(format!("cannot install signal handlers: {e}")))?;
    // Creating the node also removes the stale resources of dead nodes of this prefix.
    let node = SystemNode::new(ctx, SUPERVISOR_NODE.trim_start_matches("reflex-")).map_err(
        |e| match e {
            reflex_runtime::node::NodeError::Access(e) => RunError::Access(e),
            e => RunError::Node(e),
        },
    )?;
    let control = control_service(node.iceoryx())?;
    let server = control.server_builder().create().map_err(|e| {
        // max_servers is 1: a second server means a second supervisor (started at the same time).
        tracing::debug!(error = ?e, "server creation failed");
        RunError::AnotherSupervisor {
            prefix: cfg.prefix.clone(),
            pid: None,
        }
    })?;

    // Only now that this supervisor holds the system: a second `reflex up`
    // must not delete the running one's recording. A logger restarted
    // during the run continues in the next part and keeps the earlier ones.
    if let Some(record) = &opts.record {
        match reflex_runtime::recording_files::remove_parts(record) {
            Ok(0) => {}
            Ok(n) => {
                tracing::info!(path = %record.display(), files = n, "replacing an earlier recording")
            }
            Err(e) => {
                return Err(RunError::Setup(format!(
                    "{}: cannot replace the earlier recording: {e}",
                    record.display()
                )));
            }
        }
    }

    // Index in the core ↔ index in the config.
    let members: Vec<usize> = (0..cfg.services.len())
        .filter(|&i| opts.enabled.get(i).copied().unwrap_or(true))
        .collect();
    let names: Vec<String> = members
        .iter()
        .map(|&i| cfg.services[i].name.clone())
        .collect();
    let mut channels = Channels::open(&node, &names, opts.deadman_source, observer.wants_truth())
        .map_err(RunError::Setup)?;
    let started = Instant::now();
    let mut core = SupervisorCore::from_config(&cfg, &opts.enabled, opts.deadman_source, started);
    let node_to_service: HashMap<String, usize> = names
        .iter()
        .enumerate()
        .map(|(k, n)| (format!("reflex-{n}"), k))
        .collect();

    let mut children = Children::with_sink(opts.stderr.clone());
    let mut pending = HashMap::new();
    let mut next_request: u64 = 0;
    let mut events: Vec<Event> = Vec::new();
    let state_period = Duration::from_secs_f64(1.0 / cfg.supervisor.state_rate_hz);
    let scan_period = Duration::from_secs_f64(1.0 / cfg.supervisor.node_scan_hz);
    let mut next_state = started;
    let mut next_scan = started;
    let mut shutdown_sent = false;
    tracing::info!(
        prefix = %cfg.prefix,
        clock = %opts.clock,
        services = %names.join(", "),
        deadman = ?opts.deadman_source,
        "supervisor up"
    );

    let mut last_round = started;
    let outcome = loop {
        let now = Instant::now();
        let gap = now.duration_since(last_round);
        last_round = now;
        if opts.clock == ClockMode::Realtime && gap > STALL_BOUND && core.is_running() {
            // First, so that the stall is the fault the system latches.
            events.push(Event::Stalled {
                gap,
                bound: STALL_BOUND,
            });
        }
        // Reap first, read heartbeats second, and hand the core the
        // heartbeats first: a child's last heartbeat (e.g. "finished the
        // run") was published before it exited, so it is read in this same
        // round and seen before the exit.
        let exits = children.reap();
        for (k, report) in channels.heartbeats() {
            events.push(Event::Heartbeat { service: k, report });
        }
        let reaped = !exits.is_empty();
        for (pid, exit, error) in exits {
            events.push(Event::Exited { pid, exit, error });
        }
        if reaped || now >= next_scan {
            next_scan = now + scan_period;
            scan_nodes(&cfg, &node_to_service, &mut events);
        }
        // The master's switch before the command of the same tick: a press
        // is judged by the command at rest that preceded it.
        if let Some(pressed) = channels.master_deadman() {
            events.push(Event::MasterDeadman(pressed));
        }
        if let Some(t) = channels.teleop() {
            events.push(Event::Teleop(t));
        }
        channels.truth(|t| observer.truth(t));
        loop {
            match server.receive() {
                Ok(Some(active)) => {
                    let command = active.payload().command();
                    match command {
                        Some(command) => {
                            next_request += 1;
                            events.push(Event::Request {
                                id: next_request,
                                command,
                            });
                            pending.insert(next_request, active);
                        }
                        None => respond(&active, false, "unknown command code"),
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "control request receive failed");
                    break;
                }
            }
        }
        if !shutdown_sent
            && let Some(d) = opts.duration
            && now.duration_since(started) >= d
            && core.is_running()
        {
            shutdown_sent = true;
            events.push(Event::Shutdown(ShutdownCause::DurationElapsed));
        }

        let mut actions = core.step(now, events.drain(..));
        let mut exit = None;
        // Spawns are fed back at once so that pids are known before the next request.
        while !actions.is_empty() {
            let mut feedback = Vec::new();
            for a in actions.drain(..) {
                match a {
                    Action::Spawn(k) => {
                        let spec = launch_spec(&opts, members[k]);
                        match children.spawn(&spec) {
                            Ok(pid) => {
                                tracing::info!(service = %names[k], pid, "spawned");
                                feedback.push(Event::Spawned { service: k, pid });
                            }
                            Err(e) => feedback.push(Event::SpawnFailed {
                                service: k,
                                error: format!("{}: {e}", spec.program.display()),
                            }),
                        }
                    }
                    Action::Terminate { pid, .. } => children.signal(pid, libc::SIGTERM),
                    Action::Kill { pid, .. } => children.signal(pid, libc::SIGKILL),
                    Action::PublishState => {
                        let sm = core.system();
                        tracing::info!(state = ?sm.mode(), fault = ?sm.fault(), "system state");
                        channels.publish_state(sm);
                        next_state = now + state_period;
                    }
                    Action::Reply { id, reply } => {
                        if let Some(active) = pending.remove(&id) {
                            match reply {
                                Reply::Ok(m) => respond(&active, true, &m),
                                Reply::Err(m) => respond(&active, false, &m),
                                Reply::Status(s) => match serde_json::to_string(&s) {
                                    Ok(json) => respond(&active, true, &json),
                                    Err(e) => respond(&active, false, &e.to_string()),
                                },
                            }
                        }
                    }
                    Action::Exit(outcome) => exit = Some(outcome),
                }
            }
            if feedback.is_empty() {
                break;
            }
            actions = core.step(now, feedback);
        }
        observer.round(core.system());
        if let Some(o) = exit {
            break o;
        }
        if core.is_running()
            && let Some(ready) = opts.on_ready.take()
        {
            ready();
        }
        if now >= next_state {
            channels.publish_state(core.system());
            next_state = now + state_period;
        }
        match opts.clock {
            ClockMode::Realtime => std::thread::sleep(LOOP_PERIOD),
            ClockMode::Lockstep => {
                for _ in 0..LOCKSTEP_DRAINS_PER_ROUND {
                    std::thread::sleep(LOOP_PERIOD / LOCKSTEP_DRAINS_PER_ROUND);
                    channels.drain_lockstep(observer);
                }
            }
        }
        if reflex_runtime::stop::requested() && !shutdown_sent {
            // SIGINT / SIGTERM: stop the services in order.
            shutdown_sent = true;
            events.push(Event::Shutdown(ShutdownCause::Signal));
        }
    };
    channels.publish_state(core.system());
    // Children of an earlier instance cannot outlive the run.
    children.kill_all();
    let report = core.report();
    debug_assert_eq!(report.outcome, outcome);
    tracing::info!(
        ?outcome,
        engaged = report.never_engaged.is_none(),
        "supervisor done"
    );
    Ok(report)
}

type ActiveRequest = iceoryx2::active_request::ActiveRequest<
    reflex_runtime::node::Ipc,
    crate::control::ControlRequest,
    (),
    ControlResponse,
    (),
>;

fn respond(active: &ActiveRequest, ok: bool, text: &str) {
    let sent = active.loan_uninit().map(|r| {
        let mut r = r.write_payload(ControlResponse::default());
        let p = r.payload_mut();
        p.ok = ok;
        if !p.text.set(text) {
            tracing::warn!("response truncated to {} bytes", p.text.len());
        }
        r.send()
    });
    if !matches!(sent, Ok(Ok(()))) {
        tracing::warn!("could not send a control response (the client left?)");
    }
}

/// Find dead nodes of this prefix: report our services' and clean up every one.
fn scan_nodes(
    cfg: &SystemConfig,
    node_to_service: &HashMap<String, usize>,
    events: &mut Vec<Event>,
) {
    let mut dead = Vec::new();
    let listed = Node::<reflex_runtime::node::Ipc>::list(cfg.iceoryx2(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!(error = ?e, "node list failed");
        return;
    }
    for view in dead {
        if let Some(d) = view.details() {
            let name = d.name().as_str().to_string();
            let pid = d.process_id().value() as u32;
            if let Some(&k) = node_to_service.get(&name) {
                events.push(Event::NodeDead { service: k, pid });
            }
            tracing::info!(node = %name, pid, "removing stale resources of a dead node");
        }
        if let Err(e) = view.try_remove_stale_resources() {
            tracing::warn!(error = ?e, "stale resource cleanup failed");
        }
    }
}

/// Heartbeat content the core uses.
pub(crate) fn report_of(h: &reflex_msgs::Health) -> HealthReport {
    // Only a fault the service still reports is a condition: one it no
    // longer reports has gone, and a reset may clear what it latched.
    let fault = (h.status & reflex_msgs::Health::STATUS_FAULT_ACTIVE != 0).then(|| {
        let t = h.last_fault.as_str();
        if t.is_empty() {
            "unspecified".to_string()
        } else {
            t.to_string()
        }
    });
    // Beside a fault, `last_fault` holds the fault's text, not the warning's.
    let warning = (h.status & reflex_msgs::Health::STATUS_WARNING != 0
        && h.status & reflex_msgs::Health::STATUS_FAULT == 0)
        .then(|| h.last_fault.as_str().to_string());
    HealthReport {
        pid: h.pid,
        cycles: h.cycles,
        misses: h.deadline_misses,
        fault,
        warning,
        finished: h.status & reflex_msgs::Health::STATUS_FINISHED != 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_turns_the_trigger_watchdog_off_and_widens_heartbeats() {
        let text = "[system]\nprefix = \"w\"\nclock = \"realtime\"\nrate_hz = 1000.0\n\n\
                    [[services]]\nname = \"script\"\n\
                    watchdog = { heartbeat_timeout_s = 1.0, trigger_timeout_s = 0.5 }\n";
        let cfg = SystemConfig::from_toml_str(std::path::Path::new("s.toml"), text).unwrap();
        let rt = effective_watchdogs(cfg.clone(), ClockMode::Realtime);
        assert_eq!(rt.services[0].watchdog, cfg.services[0].watchdog);
        let ls = effective_watchdogs(cfg, ClockMode::Lockstep);
        assert_eq!(ls.services[0].watchdog.trigger_timeout, None);
        assert_eq!(
            ls.services[0].watchdog.heartbeat_timeout,
            Duration::from_secs(1) + reflex_runtime::channel::LOCKSTEP_BLOCK_LIMIT
        );
    }
}
