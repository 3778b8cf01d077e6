//! Per-service run state: spawn, stop, exits against the restart policy,
//! backoff and stop-grace timers, heartbeats.

use std::time::Instant;

use reflex_runtime::config::{RestartMode, RestartPolicy, WatchdogBounds};

use super::events::{Action, ExitKind, HealthReport};
use super::watchdog::Condition;
use super::{Phase, SupervisorCore};

/// What the core needs to know of one configured service.
#[derive(Debug, Clone)]
pub struct ServiceSpec {
    /// The service's name (`system/health/<name>`, node `reflex-<name>`).
    pub name: String,
    /// What happens when it crashes.
    pub restart: RestartPolicy,
    /// Its heartbeat and trigger bounds.
    pub watchdog: WatchdogBounds,
    /// Indices of the services that must be running before this one starts.
    pub depends_on: Vec<usize>,
    /// The lockstep clock (the sim): when it stalls, every other service
    /// waits for its ticks, so a late heartbeat of it names the clock.
    pub clock: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum RunState {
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
    /// Crashed and not restarted (policy `never`, restarts used up, or it
    /// never became healthy at start-up).
    Failed,
}

impl RunState {
    pub(super) fn name(self) -> &'static str {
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

    pub(super) fn pid(self) -> Option<u32> {
        match self {
            Self::Starting { pid, .. } | Self::Running { pid } | Self::Stopping { pid, .. } => {
                Some(pid)
            }
            _ => None,
        }
    }

    pub(super) fn alive(self) -> bool {
        matches!(
            self,
            Self::Spawning | Self::Starting { .. } | Self::Running { .. } | Self::Stopping { .. }
        )
    }
}

#[derive(Debug)]
pub(super) struct Slot {
    pub(super) spec: ServiceSpec,
    pub(super) state: RunState,
    /// Every start after the first (policy and operator).
    pub(super) restarts: u32,
    /// Restarts done by the restart policy (bounded by `max_restarts`).
    pub(super) auto_restarts: u32,
    /// Some instance of it sent a heartbeat during this run.
    pub(super) ever_healthy: bool,
    pub(super) last_heartbeat: Option<Instant>,
    pub(super) cycles: u64,
    pub(super) misses: u64,
    pub(super) last_cycle_advance: Instant,
    pub(super) last_fault: Option<String>,
    /// The running instance already has its fault in `last_fault`: one death
    /// is often seen twice (the node scan and waitpid), and the first
    /// detection is the one the system latched.
    pub(super) instance_faulted: bool,
    /// What the latest heartbeat reported as the service's own fault.
    pub(super) reported_fault: Option<String>,
    /// The last warning the service reported this run (kept once seen, for
    /// `reflex status` and the run's summary).
    pub(super) warning: Option<String>,
    /// Conditions active at the last evaluation (a new one trips).
    pub(super) conditions: Vec<Condition>,
    /// Its last heartbeat said it completed its run.
    pub(super) finished: bool,
}

impl Slot {
    pub(super) fn new(spec: ServiceSpec, now: Instant) -> Self {
        Self {
            spec,
            state: RunState::Waiting,
            restarts: 0,
            auto_restarts: 0,
            ever_healthy: false,
            last_heartbeat: None,
            cycles: 0,
            misses: 0,
            last_cycle_advance: now,
            last_fault: None,
            instance_faulted: false,
            reported_fault: None,
            warning: None,
            conditions: Vec::new(),
            finished: false,
        }
    }

    /// State after an unexpected exit, per the restart policy.
    fn state_after_crash(&self, exit: ExitKind, now: Instant, phase: Phase) -> RunState {
        let policy = &self.spec.restart;
        if phase == Phase::ShuttingDown || phase == Phase::Done {
            RunState::Stopped
        } else if exit.is_success() {
            RunState::Exited
        } else if policy.mode == RestartMode::OnFailure && self.auto_restarts < policy.max_restarts
        {
            RunState::Backoff {
                until: now + policy.delay(self.auto_restarts),
            }
        } else {
            RunState::Failed
        }
    }
}

/// The fault reason of a crash; `error` is what the service last said on stderr.
fn exit_reason(name: &str, exit: ExitKind, error: Option<&str>) -> String {
    match error {
        Some(e) => format!("service {name} exited: {exit}: {e}"),
        None => format!("service {name} exited: {exit}"),
    }
}

/// The fault reason of an exit before the service's first heartbeat at start-up.
fn startup_exit_reason(name: &str, exit: ExitKind, error: Option<&str>) -> String {
    let head = format!("service {name} failed to start ({exit} before its first heartbeat)");
    match error {
        Some(e) => format!("{head}: {e}"),
        None => head,
    }
}

impl SupervisorCore {
    pub(super) fn spawn(&mut self, i: usize, out: &mut Vec<Action>) {
        let slot = &mut self.slots[i];
        slot.state = RunState::Spawning;
        slot.last_heartbeat = None;
        slot.reported_fault = None;
        slot.instance_faulted = false;
        slot.finished = false;
        slot.conditions.clear();
        out.push(Action::Spawn(i));
    }

    pub(super) fn terminate(
        &mut self,
        i: usize,
        now: Instant,
        then_start: bool,
        out: &mut Vec<Action>,
    ) {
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

    pub(super) fn on_exit(
        &mut self,
        now: Instant,
        pid: u32,
        exit: ExitKind,
        error: Option<String>,
        out: &mut Vec<Action>,
    ) {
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
            RunState::Starting { .. } if self.is_starting() && !self.slots[i].ever_healthy => {
                // Ended before it ever sent a heartbeat: a configuration or
                // installation error, which a restart would only repeat.
                let reason = startup_exit_reason(&name, exit, error.as_deref());
                self.slots[i].state = RunState::Failed;
                self.trip(Some(i), reason.clone(), out);
                self.fail_startup(reason);
            }
            RunState::Starting { .. } | RunState::Running { .. } => {
                self.trip(Some(i), exit_reason(&name, exit, error.as_deref()), out);
                self.slots[i].state = self.slots[i].state_after_crash(exit, now, self.phase);
            }
            _ => {}
        }
    }

    pub(super) fn on_heartbeat(&mut self, now: Instant, i: usize, report: HealthReport) {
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
            slot.ever_healthy = true;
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
        if let Some(w) = report.warning
            && slot.warning.as_ref() != Some(&w)
        {
            // The supervisor's log (and the terminal) get each new warning once.
            tracing::warn!(service = %slot.spec.name, warning = %w, "service warning");
            slot.warning = Some(w);
        }
        slot.finished = report.finished;
    }

    /// SIGKILL after the stop grace period; restarts whose backoff has elapsed.
    pub(super) fn run_timers(&mut self, now: Instant, out: &mut Vec<Action>) {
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
}
