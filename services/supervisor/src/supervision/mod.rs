//! The supervisor's decisions, with no I/O: events in (children spawned and
//! reaped, heartbeats, dead nodes, teleop input, operator requests), actions out
//! (spawn, SIGTERM, SIGKILL, publish the state, reply, exit). The process and
//! iceoryx2 side lives in `run.rs`; everything here is unit-tested.

use std::time::{Duration, Instant};

use reflex_runtime::config::{
    HEARTBEAT_RATE_HZ, RestartMode, RestartPolicy, SystemConfig, WatchdogBounds,
};

use crate::state::{EngageLimits, SystemStateMachine, TeleopInput, mode_name};
use crate::status::{ServiceStatus, StatusReport, SystemStatus};

/// What the core needs to know of one configured service.
#[derive(Debug, Clone)]
pub struct ServiceSpec {
    pub name: String,
    pub restart: RestartPolicy,
    pub watchdog: WatchdogBounds,
    /// Indices of the services that must be running before this one starts.
    pub depends_on: Vec<usize>,
}

/// Timing settings of the core.
#[derive(Debug, Clone)]
pub struct CoreSettings {
    pub startup_timeout: Duration,
    pub stop_grace: Duration,
    pub engage: EngageLimits,
}

/// How a child process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    Code(i32),
    Signal(i32),
}

impl ExitKind {
    pub fn is_success(self) -> bool {
        self == Self::Code(0)
    }
}

impl std::fmt::Display for ExitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Code(c) => write!(f, "exit status {c}"),
            Self::Signal(s) => {
                let name = match s {
                    libc::SIGKILL => " (SIGKILL)",
                    libc::SIGTERM => " (SIGTERM)",
                    libc::SIGSEGV => " (SIGSEGV)",
                    libc::SIGABRT => " (SIGABRT)",
                    libc::SIGINT => " (SIGINT)",
                    _ => "",
                };
                write!(f, "killed by signal {s}{name}")
            }
        }
    }
}

/// The content of one heartbeat that the core uses.
#[derive(Debug, Clone, PartialEq)]
pub struct HealthReport {
    /// 0 when the service did not fill it in.
    pub pid: u32,
    pub cycles: u64,
    pub misses: u64,
    /// Set when the service reports a fault of its own (`Health::STATUS_FAULT`).
    pub fault: Option<String>,
    /// The service completed its run (`Health::STATUS_FINISHED`, e.g. the
    /// lockstep clock reached the scenario's end): its exit ends the run.
    pub finished: bool,
}

/// Operator requests (`reflex status|stop|start|restart|down|reset`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    Status,
    Stop(String),
    Start(String),
    Restart(String),
    Down,
    Reset,
}

/// Why the run ends (other than `reflex down`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShutdownCause {
    DurationElapsed,
    Signal,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A `Spawn` action succeeded.
    Spawned {
        service: usize,
        pid: u32,
    },
    /// A `Spawn` action failed (binary missing, fork failed).
    SpawnFailed {
        service: usize,
        error: String,
    },
    /// A child was reaped.
    Exited {
        pid: u32,
        exit: ExitKind,
    },
    Heartbeat {
        service: usize,
        report: HealthReport,
    },
    /// `Node::list` found this service's node dead.
    NodeDead {
        service: usize,
        pid: u32,
    },
    Teleop(TeleopInput),
    Request {
        id: u64,
        command: Command,
    },
    Shutdown(ShutdownCause),
}

/// How the run ended; the exit code of `reflex up`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOutcome {
    /// No fault latched during the run.
    Clean = 0,
    /// A fault was latched at some point of the run.
    Faulted = 1,
    /// Services did not all become healthy within the startup timeout.
    Unhealthy = 4,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    Ok(String),
    Err(String),
    Status(StatusReport),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Spawn(usize),
    /// SIGTERM.
    Terminate {
        service: usize,
        pid: u32,
    },
    /// SIGKILL.
    Kill {
        service: usize,
        pid: u32,
    },
    /// The system state changed: publish it now.
    PublishState,
    Reply {
        id: u64,
        reply: Reply,
    },
    /// All services are down: exit with this outcome.
    Exit(RunOutcome),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RunState {
    /// Not started yet (waiting for dependencies).
    Waiting,
    /// A spawn was requested.
    Spawning,
    /// Spawned, no heartbeat yet.
    Starting {
        pid: u32,
        since: Instant,
    },
    Running {
        pid: u32,
    },
    /// SIGTERM sent; SIGKILL after the grace period.
    Stopping {
        pid: u32,
        since: Instant,
        killed: bool,
        then_start: bool,
    },
    /// Crashed; restarted at `until`.
    Backoff {
        until: Instant,
    },
    /// Stopped by the operator or the shutdown.
    Stopped,
    /// Ended by itself with status 0 (not restarted).
    Exited,
    /// Crashed and not restarted (policy `never` or restarts used up).
    Failed,
}

impl RunState {
    fn name(self) -> &'static str {
        match self {
            Self::Waiting => "waiting",
            Self::Spawning | Self::Starting { .. } => "starting",
            Self::Running { .. } => "running",
            Self::Stopping { .. } => "stopping",
            Self::Backoff { .. } => "backoff",
            Self::Stopped => "stopped",
            Self::Exited => "exited",
            Self::Failed => "failed",
        }
    }

    fn pid(self) -> Option<u32> {
        match self {
            Self::Starting { pid, .. } | Self::Running { pid } | Self::Stopping { pid, .. } => {
                Some(pid)
            }
            _ => None,
        }
    }

    fn alive(self) -> bool {
        matches!(
            self,
            Self::Spawning | Self::Starting { .. } | Self::Running { .. } | Self::Stopping { .. }
        )
    }
}

/// Watchdog conditions that are levels (evaluated every step); a rising edge trips.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Condition {
    HeartbeatLate,
    TriggerLate,
    ReportsFault(String),
    StartupLate,
}

#[derive(Debug)]
struct Slot {
    spec: ServiceSpec,
    state: RunState,
    /// Every start after the first (policy and operator).
    restarts: u32,
    /// Restarts done by the restart policy (bounded by `max_restarts`).
    auto_restarts: u32,
    last_heartbeat: Option<Instant>,
    cycles: u64,
    misses: u64,
    last_cycle_advance: Instant,
    last_fault: Option<String>,
    /// What the latest heartbeat reported as the service's own fault.
    reported_fault: Option<String>,
    /// Conditions active at the last evaluation (a new one trips).
    conditions: Vec<Condition>,
    /// Its last heartbeat said it completed its run.
    finished: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Starting { deadline: Instant },
    Running,
    ShuttingDown,
    Done,
}

/// The supervisor's decision logic.
#[derive(Debug)]
pub struct SupervisorCore {
    slots: Vec<Slot>,
    start_order: Vec<usize>,
    settings: CoreSettings,
    phase: Phase,
    startup_failed: bool,
    system: SystemStateMachine,
}

/// How late heartbeats are observed: a step count is seen only through heartbeats,
/// so a trigger bound gets this much slack on top.
fn observation_slack() -> Duration {
    Duration::from_secs_f64(2.0 / HEARTBEAT_RATE_HZ)
}

impl SupervisorCore {
    pub fn new(
        specs: Vec<ServiceSpec>,
        start_order: Vec<usize>,
        settings: CoreSettings,
        now: Instant,
    ) -> Self {
        let slots = specs
            .into_iter()
            .map(|spec| Slot {
                spec,
                state: RunState::Waiting,
                restarts: 0,
                auto_restarts: 0,
                last_heartbeat: None,
                cycles: 0,
                misses: 0,
                last_cycle_advance: now,
                last_fault: None,
                reported_fault: None,
                finished: false,
                conditions: Vec::new(),
            })
            .collect();
        let system = SystemStateMachine::new(settings.engage);
        Self {
            slots,
            start_order,
            phase: Phase::Starting {
                deadline: now + settings.startup_timeout,
            },
            settings,
            startup_failed: false,
            system,
        }
    }

    /// Build from a validated config; `enabled` selects the services of this run.
    pub fn from_config(cfg: &SystemConfig, enabled: &[bool], now: Instant) -> Self {
        let mut new_index = vec![None; cfg.services.len()];
        let mut specs = Vec::new();
        for (i, s) in cfg.services.iter().enumerate() {
            if enabled.get(i).copied().unwrap_or(true) {
                new_index[i] = Some(specs.len());
                specs.push(s);
            }
        }
        let specs = specs
            .into_iter()
            .map(|s| ServiceSpec {
                name: s.name.clone(),
                restart: s.restart.clone(),
                watchdog: s.watchdog.clone(),
                depends_on: s
                    .depends_on
                    .iter()
                    .filter_map(|d| cfg.services.iter().position(|x| &x.name == d))
                    .filter_map(|d| new_index[d])
                    .collect(),
            })
            .collect();
        let order = cfg
            .start_order
            .iter()
            .filter_map(|&i| new_index[i])
            .collect();
        let settings = CoreSettings {
            startup_timeout: cfg.supervisor.startup_timeout,
            stop_grace: cfg.supervisor.stop_grace,
            engage: EngageLimits {
                max_linear_rate: cfg.safety.engage_max_linear_rate,
                max_angular_rate: cfg.safety.engage_max_angular_rate,
            },
        };
        Self::new(specs, order, settings, now)
    }

    pub fn system(&self) -> &SystemStateMachine {
        &self.system
    }

    pub fn service_count(&self) -> usize {
        self.slots.len()
    }

    pub fn service_name(&self, i: usize) -> &str {
        &self.slots[i].spec.name
    }

    /// The pid of service `i`'s current process, if it has one.
    pub fn pid_of(&self, i: usize) -> Option<u32> {
        self.slots[i].state.pid()
    }

    /// True once every service sent its first heartbeat (the run is up).
    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// True while the supervisor is starting services.
    pub fn is_starting(&self) -> bool {
        matches!(self.phase, Phase::Starting { .. })
    }

    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    pub fn status(&self) -> StatusReport {
        StatusReport {
            system: SystemStatus {
                state: mode_name(self.system.mode()).to_string(),
                fault: self.system.fault().map(str::to_string),
            },
            services: self
                .slots
                .iter()
                .map(|s| ServiceStatus {
                    name: s.spec.name.clone(),
                    pid: s.state.pid(),
                    state: s.state.name().to_string(),
                    cycles: s.cycles,
                    misses: s.misses,
                    restarts: s.restarts,
                    last_fault: s.last_fault.clone(),
                })
                .collect(),
        }
    }

    /// Process `events` that happened up to `now`, then run the timers.
    pub fn step(&mut self, now: Instant, events: impl IntoIterator<Item = Event>) -> Vec<Action> {
        let mut out = Vec::new();
        for e in events {
            self.handle(now, e, &mut out);
        }
        self.evaluate(now, &mut out);
        out
    }

    fn trip(&mut self, service: Option<usize>, reason: String, out: &mut Vec<Action>) {
        tracing::warn!(%reason, "watchdog trip");
        if let Some(i) = service {
            self.slots[i].last_fault = Some(reason.clone());
        }
        if self.system.trip(&reason) {
            out.push(Action::PublishState);
        }
    }

    fn index_of(&self, name: &str) -> Result<usize, String> {
        self.slots
            .iter()
            .position(|s| s.spec.name == name)
            .ok_or_else(|| {
                let known: Vec<&str> = self.slots.iter().map(|s| s.spec.name.as_str()).collect();
                format!("no service named \"{name}\" (known: {})", known.join(", "))
            })
    }

    fn spawn(&mut self, i: usize, out: &mut Vec<Action>) {
        let slot = &mut self.slots[i];
        slot.state = RunState::Spawning;
        slot.last_heartbeat = None;
        slot.reported_fault = None;
        slot.finished = false;
        slot.conditions.clear();
        out.push(Action::Spawn(i));
    }

    fn terminate(&mut self, i: usize, now: Instant, then_start: bool, out: &mut Vec<Action>) {
        if let Some(pid) = self.slots[i].state.pid() {
            self.slots[i].state = RunState::Stopping {
                pid,
                since: now,
                killed: false,
                then_start,
            };
            out.push(Action::Terminate { service: i, pid });
        }
    }

    fn handle(&mut self, now: Instant, event: Event, out: &mut Vec<Action>) {
        match event {
            Event::Spawned { service, pid } => {
                if self.slots[service].state == RunState::Spawning {
                    self.slots[service].state = RunState::Starting { pid, since: now };
                }
            }
            Event::SpawnFailed { service, error } => {
                let name = self.slots[service].spec.name.clone();
                self.slots[service].state = RunState::Failed;
                self.trip(
                    Some(service),
                    format!("service {name} failed to start: {error}"),
                    out,
                );
            }
            Event::Exited { pid, exit } => self.on_exit(now, pid, exit, out),
            Event::Heartbeat { service, report } => self.on_heartbeat(now, service, report),
            Event::NodeDead { service, pid } => {
                let slot = &self.slots[service];
                let current = matches!(
                    slot.state,
                    RunState::Starting { pid: p, .. } | RunState::Running { pid: p } if p == pid
                );
                if current {
                    let reason = format!("service {}: node dead (pid {pid})", slot.spec.name);
                    self.trip(Some(service), reason, out);
                }
            }
            Event::Teleop(t) => {
                if self.system.on_teleop(t) {
                    out.push(Action::PublishState);
                }
            }
            Event::Request { id, command } => {
                let reply = self.on_command(now, command, out);
                out.push(Action::Reply { id, reply });
            }
            Event::Shutdown(cause) => {
                tracing::info!(?cause, "shutting down");
                self.begin_shutdown();
            }
        }
    }

    fn begin_shutdown(&mut self) {
        if matches!(self.phase, Phase::Starting { .. } | Phase::Running) {
            self.phase = Phase::ShuttingDown;
        }
    }

    fn on_exit(&mut self, now: Instant, pid: u32, exit: ExitKind, out: &mut Vec<Action>) {
        let Some(i) = self.slots.iter().position(|s| s.state.pid() == Some(pid)) else {
            return;
        };
        let name = self.slots[i].spec.name.clone();
        match self.slots[i].state {
            RunState::Stopping { then_start, .. } => {
                tracing::info!(service = %name, %exit, "stopped");
                if then_start && self.phase != Phase::ShuttingDown {
                    self.slots[i].restarts += 1;
                    self.spawn(i, out);
                } else {
                    self.slots[i].state = RunState::Stopped;
                }
            }
            RunState::Running { .. } if exit.is_success() && self.slots[i].finished => {
                // The run's clock reached its end: stop the rest, no fault.
                tracing::info!(service = %name, "finished the run; shutting down");
                self.slots[i].state = RunState::Exited;
                self.begin_shutdown();
            }
            RunState::Starting { .. } | RunState::Running { .. } => {
                self.trip(Some(i), format!("service {name} exited: {exit}"), out);
                self.slots[i].state = state_after_crash(&self.slots[i], exit, now, self.phase);
            }
            _ => {}
        }
    }

    fn on_heartbeat(&mut self, now: Instant, i: usize, report: HealthReport) {
        let running_phase = self.phase == Phase::Running;
        let slot = &mut self.slots[i];
        let current_pid = match slot.state {
            RunState::Starting { pid, .. } | RunState::Running { pid } => pid,
            _ => return,
        };
        if report.pid != 0 && report.pid != current_pid {
            // A sample of an earlier instance still in the buffer.
            return;
        }
        if matches!(slot.state, RunState::Starting { .. }) {
            tracing::info!(service = %slot.spec.name, pid = current_pid, "healthy");
            slot.state = RunState::Running { pid: current_pid };
            slot.last_cycle_advance = now;
        }
        if report.cycles != slot.cycles {
            slot.cycles = report.cycles;
            slot.last_cycle_advance = now;
        }
        if !running_phase {
            // Steps only start once the whole system is up.
            slot.last_cycle_advance = now;
        }
        slot.misses = report.misses;
        slot.last_heartbeat = Some(now);
        slot.reported_fault = report.fault;
        slot.finished = report.finished;
    }

    fn on_command(&mut self, now: Instant, command: Command, out: &mut Vec<Action>) -> Reply {
        let shutting_down = matches!(self.phase, Phase::ShuttingDown | Phase::Done);
        match command {
            Command::Status => Reply::Status(self.status()),
            Command::Down => {
                self.begin_shutdown();
                Reply::Ok("shutting down".into())
            }
            Command::Reset => {
                let active = self.active_condition();
                match self.system.reset(active.as_deref()) {
                    Ok(true) => {
                        out.push(Action::PublishState);
                        Reply::Ok("fault cleared; system disabled".into())
                    }
                    Ok(false) => Reply::Ok("no fault latched".into()),
                    Err(e) => Reply::Err(e.to_string()),
                }
            }
            Command::Stop(name) | Command::Start(name) | Command::Restart(name)
                if shutting_down =>
            {
                Reply::Err(format!("cannot change {name}: the system is shutting down"))
            }
            Command::Stop(name) => {
                let i = match self.index_of(&name) {
                    Ok(i) => i,
                    Err(e) => return Reply::Err(e),
                };
                match self.slots[i].state {
                    RunState::Starting { .. } | RunState::Running { .. } => {
                        self.terminate(i, now, false, out);
                        Reply::Ok(format!("stopping {name}"))
                    }
                    RunState::Stopping { .. } => Reply::Ok(format!("{name} is stopping")),
                    RunState::Backoff { .. } | RunState::Failed | RunState::Exited => {
                        self.slots[i].state = RunState::Stopped;
                        Reply::Ok(format!("{name} stopped"))
                    }
                    RunState::Stopped => Reply::Ok(format!("{name} is already stopped")),
                    RunState::Waiting | RunState::Spawning => {
                        Reply::Err(format!("{name} is being started; try again"))
                    }
                }
            }
            Command::Start(name) => {
                let i = match self.index_of(&name) {
                    Ok(i) => i,
                    Err(e) => return Reply::Err(e),
                };
                match self.slots[i].state {
                    RunState::Stopped
                    | RunState::Failed
                    | RunState::Exited
                    | RunState::Backoff { .. } => {
                        self.slots[i].restarts += 1;
                        self.spawn(i, out);
                        Reply::Ok(format!("starting {name}"))
                    }
                    s => Reply::Err(match s.pid() {
                        Some(pid) => format!("{name} is already {} (pid {pid})", s.name()),
                        None => format!("{name} is already {}", s.name()),
                    }),
                }
            }
            Command::Restart(name) => {
                let i = match self.index_of(&name) {
                    Ok(i) => i,
                    Err(e) => return Reply::Err(e),
                };
                match self.slots[i].state {
                    RunState::Starting { .. } | RunState::Running { .. } => {
                        self.terminate(i, now, true, out);
                        Reply::Ok(format!("restarting {name}"))
                    }
                    RunState::Stopping {
                        pid, since, killed, ..
                    } => {
                        self.slots[i].state = RunState::Stopping {
                            pid,
                            since,
                            killed,
                            then_start: true,
                        };
                        Reply::Ok(format!("restarting {name}"))
                    }
                    RunState::Stopped
                    | RunState::Failed
                    | RunState::Exited
                    | RunState::Backoff { .. } => {
                        self.slots[i].restarts += 1;
                        self.spawn(i, out);
                        Reply::Ok(format!("starting {name}"))
                    }
                    RunState::Waiting | RunState::Spawning => {
                        Reply::Err(format!("{name} is being started; try again"))
                    }
                }
            }
        }
    }

    /// A fault condition that is still present (reset is refused while one is).
    fn active_condition(&self) -> Option<String> {
        for s in &self.slots {
            let name = &s.spec.name;
            match s.state {
                RunState::Backoff { .. } => {
                    return Some(format!("service {name} is waiting to be restarted"));
                }
                RunState::Failed | RunState::Exited => {
                    return Some(format!(
                        "service {name} is not running (start it, or stop it to run without it)"
                    ));
                }
                RunState::Spawning | RunState::Starting { .. } => {
                    return Some(format!("service {name} has not sent a heartbeat yet"));
                }
                _ => {}
            }
            if let Some(c) = s.conditions.first() {
                return Some(describe(name, c, &s.spec.watchdog));
            }
        }
        None
    }

    fn evaluate(&mut self, now: Instant, out: &mut Vec<Action>) {
        match self.phase {
            Phase::Starting { deadline } => {
                self.start_ready(out);
                if self
                    .slots
                    .iter()
                    .all(|s| matches!(s.state, RunState::Running { .. }))
                {
                    tracing::info!("all services healthy");
                    self.phase = Phase::Running;
                    for s in &mut self.slots {
                        s.last_cycle_advance = now;
                    }
                } else if now >= deadline {
                    let late: Vec<&str> = self
                        .slots
                        .iter()
                        .filter(|s| !matches!(s.state, RunState::Running { .. }))
                        .map(|s| s.spec.name.as_str())
                        .collect();
                    tracing::error!(
                        services = %late.join(", "),
                        "services did not become healthy within {:?}",
                        self.settings.startup_timeout
                    );
                    self.startup_failed = true;
                    self.phase = Phase::ShuttingDown;
                }
            }
            Phase::Running | Phase::ShuttingDown | Phase::Done => {}
        }
        self.run_timers(now, out);
        if self.phase != Phase::ShuttingDown {
            self.check_watchdogs(now, out);
        }
        if self.phase == Phase::ShuttingDown {
            self.shut_down_next(now, out);
        }
    }

    /// Spawn every waiting service whose dependencies are running.
    fn start_ready(&mut self, out: &mut Vec<Action>) {
        for k in 0..self.start_order.len() {
            let i = self.start_order[k];
            if self.slots[i].state != RunState::Waiting {
                continue;
            }
            let ready = self.slots[i]
                .spec
                .depends_on
                .iter()
                .all(|&d| matches!(self.slots[d].state, RunState::Running { .. }));
            if ready {
                self.spawn(i, out);
            }
        }
    }

    fn run_timers(&mut self, now: Instant, out: &mut Vec<Action>) {
        for i in 0..self.slots.len() {
            match self.slots[i].state {
                RunState::Stopping {
                    pid,
                    since,
                    killed: false,
                    then_start,
                } if now.duration_since(since) >= self.settings.stop_grace => {
                    let name = &self.slots[i].spec.name;
                    tracing::warn!(service = %name, pid, "did not stop within the grace period; SIGKILL");
                    self.slots[i].state = RunState::Stopping {
                        pid,
                        since,
                        killed: true,
                        then_start,
                    };
                    out.push(Action::Kill { service: i, pid });
                }
                RunState::Backoff { until } if now >= until => {
                    if self.phase == Phase::ShuttingDown {
                        self.slots[i].state = RunState::Stopped;
                    } else {
                        tracing::info!(service = %self.slots[i].spec.name, "restarting per policy");
                        self.slots[i].auto_restarts += 1;
                        self.slots[i].restarts += 1;
                        self.spawn(i, out);
                    }
                }
                _ => {}
            }
        }
    }

    fn check_watchdogs(&mut self, now: Instant, out: &mut Vec<Action>) {
        let running_phase = self.phase == Phase::Running;
        for i in 0..self.slots.len() {
            let slot = &self.slots[i];
            let bounds = &slot.spec.watchdog;
            let mut conditions = Vec::new();
            let mut kill = None;
            match slot.state {
                RunState::Running { .. } => {
                    if let Some(f) = &slot.reported_fault {
                        conditions.push(Condition::ReportsFault(f.clone()));
                    }
                    let last = slot.last_heartbeat.unwrap_or(now);
                    if now.duration_since(last) > bounds.heartbeat_timeout {
                        conditions.push(Condition::HeartbeatLate);
                    }
                    if let Some(t) = bounds.trigger_timeout
                        && running_phase
                        && now.duration_since(slot.last_cycle_advance) > t + observation_slack()
                    {
                        conditions.push(Condition::TriggerLate);
                    }
                }
                RunState::Starting { pid, since }
                    if running_phase
                        && now.duration_since(since) > self.settings.startup_timeout =>
                {
                    // A restarted instance that never became healthy counts as a crash.
                    conditions.push(Condition::StartupLate);
                    kill = Some(pid);
                }
                _ => {}
            }
            let new: Vec<Condition> = conditions
                .iter()
                .filter(|c| !slot.conditions.contains(c))
                .cloned()
                .collect();
            let name = slot.spec.name.clone();
            let bounds = bounds.clone();
            self.slots[i].conditions = conditions;
            for c in new {
                self.trip(Some(i), describe(&name, &c, &bounds), out);
            }
            if let Some(pid) = kill {
                // Stays Starting until reaped; the exit then follows the restart policy.
                out.push(Action::Kill { service: i, pid });
                self.slots[i].state = RunState::Starting { pid, since: now };
            }
        }
    }

    /// Stop services one at a time in reverse start order; exit when all are down.
    fn shut_down_next(&mut self, now: Instant, out: &mut Vec<Action>) {
        for s in &mut self.slots {
            if matches!(s.state, RunState::Waiting | RunState::Backoff { .. }) {
                s.state = RunState::Stopped;
            }
        }
        for k in (0..self.start_order.len()).rev() {
            let i = self.start_order[k];
            match self.slots[i].state {
                RunState::Starting { .. } | RunState::Running { .. } => {
                    self.terminate(i, now, false, out);
                    return;
                }
                RunState::Stopping { .. } | RunState::Spawning => return,
                _ => {}
            }
        }
        // `terminate` only acts on states with a pid, so nothing is alive now.
        debug_assert!(!self.slots.iter().any(|s| s.state.alive()));
        self.phase = Phase::Done;
        let outcome = if self.startup_failed {
            RunOutcome::Unhealthy
        } else if self.system.ever_faulted() {
            RunOutcome::Faulted
        } else {
            RunOutcome::Clean
        };
        out.push(Action::Exit(outcome));
    }
}

/// State after an unexpected exit, per the restart policy.
fn state_after_crash(slot: &Slot, exit: ExitKind, now: Instant, phase: Phase) -> RunState {
    let policy = &slot.spec.restart;
    if phase == Phase::ShuttingDown || phase == Phase::Done {
        RunState::Stopped
    } else if exit.is_success() {
        RunState::Exited
    } else if policy.mode == RestartMode::OnFailure && slot.auto_restarts < policy.max_restarts {
        RunState::Backoff {
            until: now + policy.delay(slot.auto_restarts),
        }
    } else {
        RunState::Failed
    }
}

fn describe(name: &str, c: &Condition, bounds: &WatchdogBounds) -> String {
    match c {
        Condition::HeartbeatLate => format!(
            "service {name}: heartbeat late (none for more than {:?})",
            bounds.heartbeat_timeout
        ),
        Condition::TriggerLate => format!(
            "service {name}: trigger input late (no step for more than {:?})",
            bounds.trigger_timeout.unwrap_or_default()
        ),
        Condition::ReportsFault(f) => format!("service {name} reports a fault: {f}"),
        Condition::StartupLate => {
            format!("service {name}: no heartbeat within the startup timeout after a restart")
        }
    }
}

#[cfg(test)]
mod tests;
