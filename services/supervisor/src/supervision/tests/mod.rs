//! Unit tests of the core: a bench that plays the process side, and one
//! module of tests per responsibility.

use std::time::{Duration, Instant};

use reflex_msgs::SystemMode;
use reflex_runtime::config::{RestartMode, RestartPolicy, WatchdogBounds};

use super::*;
use crate::state::{DeadmanSource, TeleopInput};

const MS: Duration = Duration::from_millis(1);

fn spec(name: &str, deps: &[usize], mode: RestartMode, trigger: Option<u64>) -> ServiceSpec {
    ServiceSpec {
        name: name.into(),
        restart: RestartPolicy {
            mode,
            max_restarts: 2,
            backoff: 100 * MS,
            backoff_max: 1000 * MS,
        },
        watchdog: WatchdogBounds {
            heartbeat_timeout: 500 * MS,
            trigger_timeout: trigger.map(Duration::from_millis),
        },
        depends_on: deps.to_vec(),
        clock: false,
    }
}

fn settings() -> CoreSettings {
    CoreSettings {
        startup_timeout: Duration::from_secs(5),
        stop_grace: Duration::from_secs(2),
        engage: EngageLimits {
            max_linear_rate: 0.005,
            max_angular_rate: 0.01,
        },
        deadman_source: DeadmanSource::Teleop,
    }
}

fn hb(service: usize, pid: u32, cycles: u64) -> Event {
    Event::Heartbeat {
        service,
        report: HealthReport {
            pid,
            cycles,
            misses: 0,
            fault: None,
            warning: None,
            finished: false,
        },
    }
}

fn req(id: u64, command: Command) -> Event {
    Event::Request { id, command }
}

fn reply(actions: &[Action], id: u64) -> Reply {
    actions
        .iter()
        .find_map(|a| match a {
            Action::Reply { id: i, reply } if *i == id => Some(reply.clone()),
            _ => None,
        })
        .expect("a reply")
}

fn spawns(actions: &[Action]) -> Vec<usize> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Spawn(i) => Some(*i),
            _ => None,
        })
        .collect()
}

fn service_state(core: &SupervisorCore, i: usize) -> String {
    core.status().services[i].state.clone()
}

/// Test bench: a core plus a clock; spawned children get pids 100 + 10·service + n.
struct Bench {
    core: SupervisorCore,
    now: Instant,
    next_pid: u32,
}

impl Bench {
    fn new(specs: Vec<ServiceSpec>, order: Vec<usize>) -> Self {
        Self::with_settings(specs, order, settings())
    }

    fn with_settings(specs: Vec<ServiceSpec>, order: Vec<usize>, settings: CoreSettings) -> Self {
        let now = Instant::now();
        Self {
            core: SupervisorCore::new(specs, order, settings, now),
            now,
            next_pid: 100,
        }
    }

    fn step(&mut self, events: Vec<Event>) -> Vec<Action> {
        let actions = self.core.step(self.now, events);
        // Spawns succeed at once, as the I/O loop feeds them back.
        let spawned: Vec<Event> = spawns(&actions)
            .into_iter()
            .map(|service| {
                self.next_pid += 1;
                Event::Spawned {
                    service,
                    pid: self.next_pid,
                }
            })
            .collect();
        if !spawned.is_empty() {
            let more = self.core.step(self.now, spawned);
            return actions.into_iter().chain(more).collect();
        }
        actions
    }

    fn advance(&mut self, d: Duration) -> Vec<Action> {
        self.now += d;
        self.step(vec![])
    }

    fn pid(&self, i: usize) -> u32 {
        self.core.pid_of(i).expect("service has a process")
    }

    /// Start everything: all heartbeats arrive.
    fn bring_up(&mut self) {
        for _ in 0..self.core.service_count() {
            self.step(vec![]);
            let beats: Vec<Event> = (0..self.core.service_count())
                .filter_map(|i| self.core.pid_of(i).map(|p| hb(i, p, 0)))
                .collect();
            self.step(beats);
        }
        assert!(self.core.is_running(), "{:?}", self.core.status());
    }

    /// Every running service beats with `cycles`.
    fn beat_all(&mut self, cycles: u64) -> Vec<Action> {
        let beats: Vec<Event> = (0..self.core.service_count())
            .filter_map(|i| self.core.pid_of(i).map(|p| hb(i, p, cycles)))
            .collect();
        self.step(beats)
    }
}

mod commands;
mod engage;
mod lifecycle;
mod watchdog;
