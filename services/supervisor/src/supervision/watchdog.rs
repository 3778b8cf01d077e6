//! Watchdog checks of running services: late heartbeats, late trigger inputs,
//! faults a service reports itself, restarted instances that never become
//! healthy; and which fault condition still holds when a reset is asked for.

use std::time::{Duration, Instant};

use reflex_runtime::config::{HEARTBEAT_RATE_HZ, RestartMode};

use super::events::Action;
use super::slots::{RunState, ServiceSpec};
use super::{Phase, SupervisorCore};

/// Watchdog conditions that are levels (evaluated every step); a rising edge trips.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum Condition {
    HeartbeatLate,
    TriggerLate,
    ReportsFault(String),
    StartupLate,
}

/// How late heartbeats are observed: a step count is seen only through heartbeats,
/// so a trigger bound gets this much slack on top.
fn observation_slack() -> Duration {
    Duration::from_secs_f64(2.0 / HEARTBEAT_RATE_HZ)
}

fn describe(name: &str, c: &Condition, spec: &ServiceSpec) -> String {
    let bounds = &spec.watchdog;
    match c {
        Condition::HeartbeatLate if spec.clock => format!(
            "service {name}: heartbeat late (none for more than {:?}): the lockstep clock \
             stalled (every other service waits for its ticks and is not at fault)",
            bounds.heartbeat_timeout
        ),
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

fn lost_for_good(name: &str) -> String {
    format!(
        "service {name} failed and its restart policy is \"never\": this run cannot continue \
         without it; end it with `reflex down`"
    )
}

impl SupervisorCore {
    /// Evaluate every service's conditions; each new one trips.
    pub(super) fn check_watchdogs(&mut self, now: Instant, out: &mut Vec<Action>) {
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
            self.slots[i].conditions = conditions;
            for c in new {
                let reason = describe(&self.slots[i].spec.name, &c, &self.slots[i].spec);
                self.trip(Some(i), reason, out);
            }
            if let Some(pid) = kill {
                // Stays Starting until reaped; the exit then follows the restart policy.
                out.push(Action::Kill { service: i, pid });
                self.slots[i].state = RunState::Starting { pid, since: now };
            }
        }
    }

    /// A service that failed and is never restarted: its config says a new
    /// instance would not continue this run (the sim: a new world starts
    /// over from the scenario's first pose, and in lockstep it is the
    /// clock). No deadman release helps then (the operator's switch may be
    /// in the world that is gone), so a reset is refused for this first.
    pub(super) fn lost_for_good(&self) -> Option<String> {
        self.slots
            .iter()
            .find(|s| s.state == RunState::Failed && s.spec.restart.mode == RestartMode::Never)
            .map(|s| lost_for_good(&s.spec.name))
    }

    /// A fault condition that is still present (reset is refused while one is).
    pub(super) fn active_condition(&self) -> Option<String> {
        for s in &self.slots {
            let name = &s.spec.name;
            match s.state {
                RunState::Backoff { .. } => {
                    return Some(format!("service {name} is waiting to be restarted"));
                }
                RunState::Failed if s.spec.restart.mode == RestartMode::Never => {
                    return Some(lost_for_good(name));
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
                return Some(describe(name, c, &s.spec));
            }
        }
        None
    }
}
