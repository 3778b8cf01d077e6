//! Start-up, crashes against the restart policy, shutdown and the outcome.

use super::*;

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

/// Two independent services; `a` has sent its first heartbeat, `b` never will.
fn a_healthy_b_late() -> Bench {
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
    b
}

#[test]
fn startup_timeout_stops_everything_and_exits_unhealthy() {
    let mut b = a_healthy_b_late();
    let pa = b.pid(0);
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
        error: None,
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
        error: None,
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
        error: None,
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
            error: None,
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
        error: None,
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
        error: None,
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
            error: None,
        }]);
        assert!(a.contains(&Action::Terminate {
            service: 0,
            pid: pa
        }));
        let a = b.step(vec![Event::Exited {
            pid: pa,
            exit: ExitKind::Code(0),
            error: None,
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
        error: None,
    }]);
    let a = b.step(vec![Event::Shutdown(ShutdownCause::Signal)]);
    assert!(spawns(&a).is_empty());
    assert_eq!(a.last(), Some(&Action::Exit(RunOutcome::Faulted)));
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
        error: None,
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
        error: None,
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
        error: None,
    }]);
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    assert!(
        b.core.system().fault().is_some_and(|f| f.contains("sim")),
        "{:?}",
        b.core.system().fault()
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
fn an_exit_before_the_first_heartbeat_ends_the_startup_at_once_without_restarts() {
    let mut b = Bench::new(
        vec![
            spec("a", &[], RestartMode::OnFailure, None),
            spec("b", &[0], RestartMode::Never, None),
        ],
        vec![0, 1],
    );
    assert_eq!(spawns(&b.step(vec![])), vec![0]);
    let pa = b.pid(0);
    let actions = b.step(vec![Event::Exited {
        pid: pa,
        exit: ExitKind::Code(2),
        error: Some("c.toml: rate_hz: expected a positive number".into()),
    }]);
    let reason = "service a failed to start (exit status 2 before its first heartbeat): \
                  c.toml: rate_hz: expected a positive number";
    // Nothing else runs: the run ends in this very step, long before the startup timeout.
    assert_eq!(
        actions.last(),
        Some(&Action::Exit(RunOutcome::Unhealthy)),
        "{actions:?}"
    );
    assert!(spawns(&actions).is_empty(), "no restart: {actions:?}");
    assert!(b.core.is_done());
    assert_eq!(service_state(&b.core, 0), "failed");
    assert_eq!(service_state(&b.core, 1), "stopped", "b never started");
    assert_eq!(b.core.status().services[0].restarts, 0);
    assert_eq!(b.core.system().fault(), Some(reason));
    let report = b.core.report();
    assert_eq!(report.outcome, RunOutcome::Unhealthy);
    assert_eq!(report.startup_failure.as_deref(), Some(reason));
    assert!(spawns(&b.advance(Duration::from_secs(10))).is_empty());
}

#[test]
fn an_exit_before_the_first_heartbeat_stops_the_services_already_up() {
    let mut b = Bench::new(
        vec![
            spec("a", &[], RestartMode::OnFailure, None),
            spec("b", &[0], RestartMode::OnFailure, None),
        ],
        vec![0, 1],
    );
    b.step(vec![]);
    let pa = b.pid(0);
    assert_eq!(spawns(&b.step(vec![hb(0, pa, 0)])), vec![1]);
    let pb = b.pid(1);
    let actions = b.step(vec![Event::Exited {
        pid: pb,
        exit: ExitKind::Signal(libc::SIGSEGV),
        error: None,
    }]);
    assert!(
        actions.contains(&Action::Terminate {
            service: 0,
            pid: pa
        }),
        "{actions:?}"
    );
    assert!(spawns(&actions).is_empty(), "no restart: {actions:?}");
    let actions = b.step(vec![Event::Exited {
        pid: pa,
        exit: ExitKind::Signal(libc::SIGTERM),
        error: None,
    }]);
    assert_eq!(actions.last(), Some(&Action::Exit(RunOutcome::Unhealthy)));
    assert_eq!(
        b.core.report().startup_failure.as_deref(),
        Some(
            "service b failed to start (killed by signal 11 (SIGSEGV) before its first heartbeat)"
        )
    );
}

#[test]
fn a_crash_after_the_first_heartbeat_keeps_the_restart_policy_during_startup() {
    let mut b = Bench::new(
        vec![
            spec("a", &[], RestartMode::OnFailure, None),
            spec("b", &[0], RestartMode::Never, None),
        ],
        vec![0, 1],
    );
    b.step(vec![]);
    let pa = b.pid(0);
    b.step(vec![hb(0, pa, 0)]);
    // a was healthy once; its crash while b still starts follows the policy.
    b.step(vec![Event::Exited {
        pid: pa,
        exit: ExitKind::Code(3),
        error: Some("device gone".into()),
    }]);
    assert_eq!(service_state(&b.core, 0), "backoff");
    assert_eq!(
        b.core.system().fault(),
        Some("service a exited: exit status 3: device gone")
    );
    assert!(b.core.is_starting());
    assert_eq!(spawns(&b.advance(100 * MS)), vec![0]);
    // Its restarted instance ending before a heartbeat is another crash, not a start-up failure.
    let pa = b.pid(0);
    b.step(vec![Event::Exited {
        pid: pa,
        exit: ExitKind::Code(3),
        error: None,
    }]);
    assert_eq!(service_state(&b.core, 0), "backoff");
    assert!(b.core.is_starting());
    assert_eq!(b.core.report().startup_failure, None);
}

#[test]
fn the_startup_timeout_report_names_the_late_services() {
    let mut b = a_healthy_b_late();
    b.advance(Duration::from_secs(6));
    assert_eq!(
        b.core.report().startup_failure.as_deref(),
        Some("services did not become healthy within 5s (supervisor.startup_timeout_s): b")
    );
    assert_eq!(b.core.report().outcome, RunOutcome::Unhealthy);
}
