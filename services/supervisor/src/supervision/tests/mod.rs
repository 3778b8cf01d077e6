use std::time::{Duration, Instant};

use reflex_msgs::SystemMode;
use reflex_runtime::config::{RestartMode, RestartPolicy, WatchdogBounds};

use super::*;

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
        let now = Instant::now();
        Self {
            core: SupervisorCore::new(specs, order, settings(), now),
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

#[test]
fn starts_in_dependency_order_and_waits_for_heartbeats() {
    // b depends on a; c on b. Start order a, b, c.
    let mut b = Bench::new(
        vec![
            spec("c", &[1], RestartMode::Never, None),
            spec("b", &[2], RestartMode::Never, None),
            spec("a", &[], RestartMode::Never, None),
        ],
        vec![2, 1, 0],
    );
    let a = b.step(vec![]);
    assert_eq!(
        spawns(&a),
        vec![2],
        "only the service without dependencies starts"
    );
    assert_eq!(service_state(&b.core, 2), "starting");
    assert!(
        spawns(&b.advance(MS)).is_empty(),
        "b waits for a's first heartbeat"
    );
    let pa = b.pid(2);
    assert_eq!(spawns(&b.step(vec![hb(2, pa, 0)])), vec![1]);
    let pb = b.pid(1);
    assert_eq!(spawns(&b.step(vec![hb(1, pb, 0)])), vec![0]);
    assert!(b.core.is_starting());
    let pc = b.pid(0);
    b.step(vec![hb(0, pc, 0)]);
    assert!(b.core.is_running());
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn startup_timeout_stops_everything_and_exits_unhealthy() {
    let mut b = Bench::new(
        vec![
            spec("a", &[], RestartMode::Never, None),
            spec("b", &[], RestartMode::Never, None),
        ],
        vec![0, 1],
    );
    b.step(vec![]);
    let pa = b.pid(0);
    b.step(vec![hb(0, pa, 0)]);
    let actions = b.advance(Duration::from_secs(6));
    // Reverse order: b first.
    let pbb = b.core.status().services[1].pid.unwrap();
    assert!(
        actions.contains(&Action::Terminate {
            service: 1,
            pid: pbb
        }),
        "{actions:?}"
    );
    assert!(
        !actions
            .iter()
            .any(|a| matches!(a, Action::Terminate { service: 0, .. }))
    );
    let actions = b.step(vec![Event::Exited {
        pid: pbb,
        exit: ExitKind::Signal(libc::SIGTERM),
    }]);
    assert!(
        actions.contains(&Action::Terminate {
            service: 0,
            pid: pa
        }),
        "{actions:?}"
    );
    let actions = b.step(vec![Event::Exited {
        pid: pa,
        exit: ExitKind::Code(0),
    }]);
    assert_eq!(actions.last(), Some(&Action::Exit(RunOutcome::Unhealthy)));
    assert!(b.core.is_done());
    // Exits during shutdown are expected: no fault.
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn crash_latches_fault_restarts_with_backoff_and_reset_needs_health() {
    let mut b = Bench::new(
        vec![
            spec("src", &[], RestartMode::OnFailure, None),
            spec("xf", &[0], RestartMode::Never, None),
        ],
        vec![0, 1],
    );
    b.bring_up();
    let pid = b.pid(0);
    let actions = b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Signal(libc::SIGKILL),
    }]);
    assert!(actions.contains(&Action::PublishState));
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    let reason = b.core.system().fault().unwrap().to_string();
    assert_eq!(reason, "service src exited: killed by signal 9 (SIGKILL)");
    let st = b.core.status();
    assert_eq!(st.services[0].state, "backoff");
    assert_eq!(st.services[0].pid, None);
    assert_eq!(st.services[0].last_fault.as_deref(), Some(reason.as_str()));
    // Not before the backoff delay (100 ms for the first restart).
    assert!(spawns(&b.advance(50 * MS)).is_empty());
    let r = reply(&b.step(vec![req(1, Command::Reset)]), 1);
    assert!(matches!(r, Reply::Err(ref m) if m.contains("src")), "{r:?}");
    assert_eq!(spawns(&b.advance(60 * MS)), vec![0]);
    assert_eq!(b.core.status().services[0].restarts, 1);
    let new_pid = b.pid(0);
    assert_ne!(new_pid, pid);
    // Still starting: reset refused. A restart never clears the fault by itself.
    let r = reply(&b.step(vec![req(2, Command::Reset)]), 2);
    assert!(matches!(r, Reply::Err(_)), "{r:?}");
    b.step(vec![hb(0, new_pid, 0)]);
    assert_eq!(service_state(&b.core, 0), "running");
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    assert_eq!(b.core.system().fault(), Some(reason.as_str()));
    let actions = b.step(vec![req(3, Command::Reset)]);
    assert_eq!(
        reply(&actions, 3),
        Reply::Ok("fault cleared; system disabled".into())
    );
    assert!(actions.contains(&Action::PublishState));
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn restarts_stop_after_max_restarts() {
    let mut b = Bench::new(
        vec![spec("src", &[], RestartMode::OnFailure, None)],
        vec![0],
    );
    b.bring_up();
    for n in 0..2u32 {
        let pid = b.pid(0);
        b.step(vec![Event::Exited {
            pid,
            exit: ExitKind::Code(3),
        }]);
        assert_eq!(service_state(&b.core, 0), "backoff");
        // Backoff doubles: 100 ms, then 200 ms.
        b.advance(100 * MS * 2u32.pow(n));
        let pid = b.pid(0);
        b.step(vec![hb(0, pid, 0)]);
    }
    let pid = b.pid(0);
    b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Code(3),
    }]);
    assert_eq!(service_state(&b.core, 0), "failed");
    assert_eq!(b.core.status().services[0].restarts, 2);
    assert!(spawns(&b.advance(Duration::from_secs(10))).is_empty());
}

#[test]
fn policy_never_leaves_the_service_failed() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Code(1),
    }]);
    assert_eq!(service_state(&b.core, 0), "failed");
    assert_eq!(
        b.core.system().fault(),
        Some("service src exited: exit status 1")
    );
    assert!(spawns(&b.advance(Duration::from_secs(10))).is_empty());
    // The operator can start it again, then reset.
    let a = b.step(vec![req(1, Command::Start("src".into()))]);
    assert_eq!(spawns(&a), vec![0]);
    let pid = b.pid(0);
    b.step(vec![hb(0, pid, 0)]);
    assert!(matches!(
        reply(&b.step(vec![req(2, Command::Reset)]), 2),
        Reply::Ok(_)
    ));
}

#[test]
fn heartbeat_late_trips_once_and_clears_when_beats_resume() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    b.advance(400 * MS);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    let a = b.advance(200 * MS);
    assert!(a.contains(&Action::PublishState));
    assert_eq!(
        b.core.system().fault(),
        Some("service src: heartbeat late (none for more than 500ms)")
    );
    let r = reply(&b.step(vec![req(1, Command::Reset)]), 1);
    assert!(
        matches!(r, Reply::Err(ref m) if m.contains("heartbeat late")),
        "{r:?}"
    );
    b.beat_all(1);
    assert!(matches!(
        reply(&b.step(vec![req(2, Command::Reset)]), 2),
        Reply::Ok(_)
    ));
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn trigger_late_trips_when_steps_stop() {
    let mut b = Bench::new(
        vec![
            spec("src", &[], RestartMode::Never, None),
            spec("xf", &[0], RestartMode::Never, Some(50)),
        ],
        vec![0, 1],
    );
    b.bring_up();
    for c in 1..=10 {
        b.now += 10 * MS;
        b.beat_all(c);
    }
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    // Heartbeats continue but cycles stop advancing: trigger input late.
    for _ in 0..10 {
        b.now += 10 * MS;
        b.beat_all(10);
    }
    let fault = b.core.system().fault().unwrap_or_default().to_string();
    assert!(
        fault.starts_with("service xf: trigger input late"),
        "{fault}"
    );
}

#[test]
fn reported_fault_trips() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::Heartbeat {
        service: 0,
        report: HealthReport {
            pid,
            cycles: 5,
            misses: 2,
            fault: Some("input not finite".into()),
            finished: false,
        },
    }]);
    assert_eq!(
        b.core.system().fault(),
        Some("service src reports a fault: input not finite")
    );
    assert_eq!(b.core.status().services[0].misses, 2);
}

#[test]
fn node_dead_trips_only_for_the_current_process() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::NodeDead {
        service: 0,
        pid: pid + 1000,
    }]);
    assert_eq!(
        b.core.system().mode(),
        SystemMode::Disabled,
        "an old instance's node"
    );
    b.step(vec![Event::NodeDead { service: 0, pid }]);
    assert_eq!(
        b.core.system().fault(),
        Some(format!("service src: node dead (pid {pid})").as_str())
    );
}

#[test]
fn heartbeats_of_an_old_instance_are_ignored() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.step(vec![]);
    let pid = b.pid(0);
    b.step(vec![hb(0, pid + 7, 0)]);
    assert_eq!(service_state(&b.core, 0), "starting");
    b.step(vec![hb(0, pid, 0)]);
    assert_eq!(service_state(&b.core, 0), "running");
}

#[test]
fn operator_stop_and_start_are_not_faults() {
    let mut b = Bench::new(
        vec![
            spec("src", &[], RestartMode::OnFailure, None),
            spec("xf", &[0], RestartMode::Never, None),
        ],
        vec![0, 1],
    );
    b.bring_up();
    let pid = b.pid(1);
    let a = b.step(vec![req(1, Command::Stop("xf".into()))]);
    assert_eq!(reply(&a, 1), Reply::Ok("stopping xf".into()));
    assert!(a.contains(&Action::Terminate { service: 1, pid }));
    assert_eq!(service_state(&b.core, 1), "stopping");
    b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Signal(libc::SIGTERM),
    }]);
    assert_eq!(service_state(&b.core, 1), "stopped");
    assert_eq!(b.core.status().services[1].pid, None);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    let a = b.step(vec![req(2, Command::Stop("xf".into()))]);
    assert_eq!(reply(&a, 2), Reply::Ok("xf is already stopped".into()));
    let a = b.step(vec![req(3, Command::Start("xf".into()))]);
    assert_eq!(spawns(&a), vec![1]);
    let pid = b.pid(1);
    b.step(vec![hb(1, pid, 0)]);
    assert_eq!(service_state(&b.core, 1), "running");
    assert_eq!(b.core.status().services[1].restarts, 1);
    let a = b.step(vec![req(4, Command::Start("xf".into()))]);
    assert!(matches!(reply(&a, 4), Reply::Err(ref m) if m.contains("already running")));
    let a = b.step(vec![req(5, Command::Stop("nope".into()))]);
    assert!(matches!(reply(&a, 5), Reply::Err(ref m) if m.contains("no service named")));
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn stop_escalates_to_sigkill_after_the_grace_period() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![req(1, Command::Stop("src".into()))]);
    assert!(
        !b.advance(1900 * MS)
            .contains(&Action::Kill { service: 0, pid })
    );
    assert!(
        b.advance(200 * MS)
            .contains(&Action::Kill { service: 0, pid })
    );
    assert!(
        !b.advance(3000 * MS)
            .contains(&Action::Kill { service: 0, pid }),
        "once"
    );
}

#[test]
fn restart_command_stops_then_starts() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    let a = b.step(vec![req(1, Command::Restart("src".into()))]);
    assert!(a.contains(&Action::Terminate { service: 0, pid }));
    let a = b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Code(0),
    }]);
    assert_eq!(spawns(&a), vec![0]);
    assert_eq!(b.core.status().services[0].restarts, 1);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

#[test]
fn down_stops_in_reverse_order_and_reports_the_outcome() {
    for faulted in [false, true] {
        let mut b = Bench::new(
            vec![
                spec("a", &[], RestartMode::Never, None),
                spec("b", &[0], RestartMode::Never, None),
            ],
            vec![0, 1],
        );
        b.bring_up();
        if faulted {
            b.advance(Duration::from_secs(1));
            b.beat_all(1);
            assert_eq!(b.core.system().mode(), SystemMode::Fault);
            // Clearing the fault does not make the run clean.
            assert!(matches!(
                reply(&b.step(vec![req(9, Command::Reset)]), 9),
                Reply::Ok(_)
            ));
        }
        let (pa, pb) = (b.pid(0), b.pid(1));
        let a = b.step(vec![req(1, Command::Down)]);
        assert_eq!(reply(&a, 1), Reply::Ok("shutting down".into()));
        assert!(a.contains(&Action::Terminate {
            service: 1,
            pid: pb
        }));
        assert!(!a.contains(&Action::Terminate {
            service: 0,
            pid: pa
        }));
        let a = b.step(vec![req(2, Command::Start("b".into()))]);
        assert!(matches!(reply(&a, 2), Reply::Err(_)));
        let a = b.step(vec![Event::Exited {
            pid: pb,
            exit: ExitKind::Code(0),
        }]);
        assert!(a.contains(&Action::Terminate {
            service: 0,
            pid: pa
        }));
        let a = b.step(vec![Event::Exited {
            pid: pa,
            exit: ExitKind::Code(0),
        }]);
        let want = if faulted {
            RunOutcome::Faulted
        } else {
            RunOutcome::Clean
        };
        assert_eq!(a.last(), Some(&Action::Exit(want)));
    }
}

#[test]
fn shutdown_cancels_a_pending_restart() {
    let mut b = Bench::new(
        vec![spec("src", &[], RestartMode::OnFailure, None)],
        vec![0],
    );
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Code(2),
    }]);
    let a = b.step(vec![Event::Shutdown(ShutdownCause::Signal)]);
    assert!(spawns(&a).is_empty());
    assert_eq!(a.last(), Some(&Action::Exit(RunOutcome::Faulted)));
}

#[test]
fn engage_and_release_follow_the_teleop_input() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let press = TeleopInput {
        deadman: true,
        linear_rate: 0.0,
        angular_rate: 0.0,
    };
    let a = b.step(vec![Event::Teleop(press)]);
    assert!(a.contains(&Action::PublishState));
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    assert_eq!(b.core.status().system.state, "engaged");
    b.advance(Duration::from_secs(1));
    assert_eq!(b.core.status().system.state, "fault");
    let r = reply(&b.step(vec![req(1, Command::Reset)]), 1);
    assert!(
        matches!(r, Reply::Err(ref m) if m.contains("deadman")),
        "{r:?}"
    );
}

#[test]
fn spawn_failure_is_a_fault_naming_the_service() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    let a = b.core.step(b.now, vec![]);
    assert_eq!(spawns(&a), vec![0]);
    b.core.step(
        b.now,
        vec![Event::SpawnFailed {
            service: 0,
            error: "No such file or directory".into(),
        }],
    );
    assert_eq!(
        b.core.system().fault(),
        Some("service src failed to start: No such file or directory")
    );
    assert_eq!(service_state(&b.core, 0), "failed");
}

#[test]
fn a_finished_clock_ends_the_run_cleanly_but_a_plain_exit_trips() {
    let specs = || {
        vec![
            spec("logger", &[], RestartMode::Never, None),
            spec("sim", &[0], RestartMode::Never, None),
        ]
    };
    // The sim's last heartbeat says it finished, then it exits 0.
    let mut b = Bench::new(specs(), vec![0, 1]);
    b.bring_up();
    let (pl, ps) = (b.pid(0), b.pid(1));
    let mut last = hb(1, ps, 9000);
    if let Event::Heartbeat { report, .. } = &mut last {
        report.finished = true;
    }
    b.step(vec![last]);
    let actions = b.step(vec![Event::Exited {
        pid: ps,
        exit: ExitKind::Code(0),
    }]);
    assert!(
        actions.contains(&Action::Terminate {
            service: 0,
            pid: pl
        }),
        "the rest is stopped: {actions:?}"
    );
    let actions = b.step(vec![Event::Exited {
        pid: pl,
        exit: ExitKind::Signal(libc::SIGTERM),
    }]);
    assert_eq!(actions.last(), Some(&Action::Exit(RunOutcome::Clean)));
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);

    // Without the flag, exiting 0 mid-run is a fault naming the service.
    let mut b = Bench::new(specs(), vec![0, 1]);
    b.bring_up();
    let ps = b.pid(1);
    b.step(vec![Event::Exited {
        pid: ps,
        exit: ExitKind::Code(0),
    }]);
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    assert!(
        b.core.system().fault().is_some_and(|f| f.contains("sim")),
        "{:?}",
        b.core.system().fault()
    );
}
