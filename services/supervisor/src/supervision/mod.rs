//! The supervisor's decisions, with no I/O: events in (children spawned and
//! reaped, heartbeats, dead nodes, teleop input, operator requests), actions out
//! (spawn, SIGTERM, SIGKILL, publish the state, reply, exit). The process and
//! iceoryx2 side lives in `run.rs`; everything here is unit-tested.
//!
//! This module ties the phases of a run together (start-up in dependency
//! order, running, shutdown in reverse order). `events` holds what goes in
//! and out, `commands` answers the operator, `slots` keeps each service's run
//! state and restart policy, `watchdog` checks running services, and `engage`
//! says why the system does not engage.

mod commands;
mod engage;
mod events;
mod slots;
mod watchdog;

use std::time::{Duration, Instant};

use reflex_runtime::config::{ServiceKind, SystemConfig};

use crate::state::{
    DeadmanSource, EngageLimits, OperatorInputs, SystemStateMachine, TeleopInput, mode_name,
};
use crate::status::{ServiceStatus, StatusReport, SystemStatus};

pub use commands::Command;
pub use engage::{EngageRefusal, NotEngaged};
pub use events::{Action, Event, ExitKind, HealthReport, Reply, RunOutcome, ShutdownCause};
pub use slots::ServiceSpec;

use engage::EngageWatch;
use slots::{RunState, Slot};

/// Timing settings of the core.
#[derive(Debug, Clone)]
pub struct CoreSettings {
    /// Every service must send its first heartbeat within this time.
    pub startup_timeout: Duration,
    /// SIGTERM, then SIGKILL after this long.
    pub stop_grace: Duration,
    /// Thresholds of the engage rule.
    pub engage: EngageLimits,
    /// Where the deadman comes from (the scenario's command source).
    pub deadman_source: DeadmanSource,
}

/// How the run ended, with what its end tells the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// The exit code of `reflex up`.
    pub outcome: RunOutcome,
    /// Why the start-up failed (with [`RunOutcome::Unhealthy`]): the service
    /// and its own error, or the services that were late.
    pub startup_failure: Option<String>,
    /// Set when the system never engaged during the run, with why.
    pub never_engaged: Option<NotEngaged>,
    /// The reason of every fault latched during the run, in order.
    pub faults: Vec<String>,
    /// Every service's status at the end (cycles, deadline misses, restarts).
    pub services: Vec<ServiceStatus>,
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
    /// Why the start-up failed, once it did.
    startup_failure: Option<String>,
    system: SystemStateMachine,
    engage: EngageWatch,
    operator: OperatorInputs,
}

impl SupervisorCore {
    /// A core for `specs`, started in `start_order` (indices into `specs`).
    pub fn new(
        specs: Vec<ServiceSpec>,
        start_order: Vec<usize>,
        settings: CoreSettings,
        now: Instant,
    ) -> Self {
        let slots = specs.into_iter().map(|spec| Slot::new(spec, now)).collect();
        let system = SystemStateMachine::new(settings.engage);
        let operator = OperatorInputs::new(settings.deadman_source);
        Self {
            slots,
            start_order,
            phase: Phase::Starting {
                deadline: now + settings.startup_timeout,
            },
            settings,
            startup_failure: None,
            system,
            engage: EngageWatch::default(),
            operator,
        }
    }

    /// Build from a validated config; `enabled` selects the services of this
    /// run, `deadman_source` says whose deadman the engage rule follows.
    pub fn from_config(
        cfg: &SystemConfig,
        enabled: &[bool],
        deadman_source: DeadmanSource,
        now: Instant,
    ) -> Self {
        let mut new_index = vec![None; cfg.services.len()];
        let mut specs = Vec::new();
        for (i, s) in cfg.services.iter().enumerate() {
            if enabled.get(i).copied().unwrap_or(true) {
                new_index[i] = Some(specs.len());
                specs.push(s);
            }
        }
        // `effective_watchdogs` (run.rs) turns every trigger watchdog off in
        // lockstep only: a realtime system keeps at least one.
        let lockstep = cfg
            .services
            .iter()
            .all(|s| s.watchdog.trigger_timeout.is_none());
        let specs = specs
            .into_iter()
            .map(|s| ServiceSpec {
                clock: lockstep && matches!(&s.kind, ServiceKind::Builtin(b) if b == "sim"),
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
            deadman_source,
        };
        Self::new(specs, order, settings, now)
    }

    /// The system state machine (mode, latched fault, deadman).
    pub fn system(&self) -> &SystemStateMachine {
        &self.system
    }

    /// Number of services of this run.
    pub fn service_count(&self) -> usize {
        self.slots.len()
    }

    /// Name of service `i`.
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

    /// True once every service is down and `Action::Exit` was given.
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The `reflex status` document.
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
                    warning: s.warning.clone(),
                })
                .collect(),
        }
    }

    /// How the run went so far; final once [`Self::is_done`].
    pub fn report(&self) -> RunReport {
        RunReport {
            outcome: self.outcome(),
            startup_failure: self.startup_failure.clone(),
            never_engaged: self.engage.not_engaged(),
            faults: self.system.faults().to_vec(),
            services: self.status().services,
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

    fn outcome(&self) -> RunOutcome {
        if self.startup_failure.is_some() {
            RunOutcome::Unhealthy
        } else if self.system.ever_faulted() {
            RunOutcome::Faulted
        } else {
            RunOutcome::Clean
        }
    }

    fn trip(&mut self, service: Option<usize>, reason: String, out: &mut Vec<Action>) {
        tracing::warn!(%reason, "watchdog trip");
        if let Some(i) = service {
            let slot = &mut self.slots[i];
            if !slot.instance_faulted {
                slot.last_fault = Some(reason.clone());
                slot.instance_faulted = true;
            }
        }
        if self.system.trip(&reason) {
            out.push(Action::PublishState);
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
                let reason = format!("service {name} failed to start: {error}");
                self.trip(Some(service), reason.clone(), out);
                if !self.slots[service].ever_healthy {
                    // A missing binary does not appear by waiting for the timeout.
                    self.fail_startup(reason);
                }
            }
            Event::Exited { pid, exit, error } => self.on_exit(now, pid, exit, error, out),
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
                let t = self.operator.teleop(t);
                self.on_operator(t, out);
            }
            Event::MasterDeadman(pressed) => {
                if let Some(t) = self.operator.master_deadman(pressed) {
                    self.on_operator(t, out);
                }
            }
            Event::Request { id, command } => {
                let reply = self.on_command(now, command, out);
                out.push(Action::Reply { id, reply });
            }
            Event::Stalled { gap, bound } => {
                let reason = format!(
                    "supervisor stalled for {} ms (bound {} ms): no watchdog ran meanwhile",
                    gap.as_millis(),
                    bound.as_millis()
                );
                self.trip(None, reason, out);
            }
            Event::Shutdown(cause) => {
                tracing::info!(?cause, "shutting down");
                self.begin_shutdown();
            }
        }
    }

    /// The engage rule on the operator input (deadman from its source).
    fn on_operator(&mut self, t: TeleopInput, out: &mut Vec<Action>) {
        if self.system.on_teleop(t) {
            out.push(Action::PublishState);
        }
        let refusal = self
            .engage
            .observe(t, self.system.mode(), self.settings.engage);
        if let Some(r) = refusal {
            tracing::warn!("not engaging: {r}");
        }
    }

    fn begin_shutdown(&mut self) {
        if matches!(self.phase, Phase::Starting { .. } | Phase::Running) {
            self.phase = Phase::ShuttingDown;
        }
    }

    /// End the start-up now (only while starting): stop what runs, exit Unhealthy.
    fn fail_startup(&mut self, reason: String) {
        if self.is_starting() {
            tracing::error!(%reason, "start-up failed");
            self.startup_failure = Some(reason);
            self.phase = Phase::ShuttingDown;
        }
    }

    fn evaluate(&mut self, now: Instant, out: &mut Vec<Action>) {
        if let Phase::Starting { deadline } = self.phase {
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
                let reason = format!(
                    "services did not become healthy within {:?} (supervisor.startup_timeout_s): {}",
                    self.settings.startup_timeout,
                    late.join(", ")
                );
                self.fail_startup(reason);
            }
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
        out.push(Action::Exit(self.outcome()));
    }
}

#[cfg(test)]
mod tests;
