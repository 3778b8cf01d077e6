//! Watchdog trips of running services.

use super::*;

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
            warning: None,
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
fn a_reported_warning_is_shown_but_never_latched() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    let warning = "recording /x.mcap: No space left on device (os error 28)";
    for cycles in [5, 6] {
        b.step(vec![Event::Heartbeat {
            service: 0,
            report: HealthReport {
                pid,
                cycles,
                misses: 0,
                fault: None,
                warning: Some(warning.into()),
                finished: false,
            },
        }]);
    }
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    let status = b.core.status();
    assert_eq!(status.services[0].warning.as_deref(), Some(warning));
    assert_eq!(status.services[0].last_fault, None);
    assert!(status.to_text().contains(&format!("warning: {warning}")));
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
fn one_death_seen_twice_keeps_the_first_reason_the_system_latched() {
    let mut b = Bench::new(
        vec![spec("src", &[], RestartMode::OnFailure, None)],
        vec![0],
    );
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::NodeDead { service: 0, pid }]);
    b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Signal(libc::SIGKILL),
        error: None,
    }]);
    let latched = b.core.system().fault().unwrap().to_string();
    assert_eq!(latched, format!("service src: node dead (pid {pid})"));
    assert_eq!(
        b.core.status().services[0].last_fault.as_deref(),
        Some(latched.as_str())
    );
}

#[test]
fn a_stall_of_the_supervisor_itself_latches_a_fault_that_a_reset_clears() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    // The loop comes back after 1.2 s: heartbeats of the services arrive in
    // the same round, so only the stall itself says that no watchdog ran.
    b.now += 1200 * MS;
    let stall = Event::Stalled {
        gap: 1200 * MS,
        bound: 250 * MS,
    };
    let pid = b.pid(0);
    let a = b.step(vec![stall, hb(0, pid, 1)]);
    assert!(a.contains(&Action::PublishState));
    assert_eq!(
        b.core.system().fault(),
        Some("supervisor stalled for 1200 ms (bound 250 ms): no watchdog ran meanwhile")
    );
    assert!(matches!(
        reply(&b.step(vec![req(1, Command::Reset)]), 1),
        Reply::Ok(_)
    ));
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}

/// The lockstep clock (the sim) stops: its late heartbeat names the clock
/// as the cause, while the services waiting on it, still beating, are not
/// blamed; the fault stays latched until a reset after its beats resume.
#[test]
fn a_stalled_lockstep_clock_is_named_as_the_cause_not_the_services_waiting_on_it() {
    let mut clock = spec("sim", &[], RestartMode::Never, None);
    clock.clock = true;
    let mut b = Bench::new(
        vec![clock, spec("link", &[0], RestartMode::OnFailure, None)],
        vec![0, 1],
    );
    b.bring_up();
    let link = b.pid(1);
    for _ in 0..6 {
        b.now += 100 * MS;
        b.step(vec![hb(1, link, 0)]);
    }
    let fault = b.core.system().fault().unwrap_or_default().to_string();
    assert!(
        fault.starts_with("service sim: heartbeat late")
            && fault.contains("lockstep clock stalled"),
        "{fault}"
    );
    assert_eq!(
        b.core.system().faults().len(),
        1,
        "{:?}",
        b.core.system().faults()
    );
    b.beat_all(1);
    assert_eq!(
        b.core.system().mode(),
        SystemMode::Fault,
        "beats resuming do not clear it"
    );
    assert!(matches!(
        reply(&b.step(vec![req(1, Command::Reset)]), 1),
        Reply::Ok(_)
    ));
}

/// A service whose restart policy is "never" died: a reset is refused,
/// saying that the run cannot go on without it and how to end it, before
/// (and whatever) the deadman says.
#[test]
fn reset_after_the_death_of_a_never_restarted_service_is_refused_naming_the_policy() {
    let mut b = Bench::new(
        vec![
            spec("sim", &[], RestartMode::Never, None),
            spec("link", &[0], RestartMode::OnFailure, None),
        ],
        vec![0, 1],
    );
    b.bring_up();
    // Engaged, the deadman held: the operator in the lost world never lets go.
    b.step(vec![Event::Teleop(TeleopInput {
        deadman: true,
        linear_rate: 0.0,
        angular_rate: 0.0,
    })]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    let pid = b.pid(0);
    let a = b.step(vec![Event::Exited {
        pid,
        exit: ExitKind::Signal(libc::SIGKILL),
        error: None,
    }]);
    assert!(spawns(&a).is_empty(), "not restarted: {a:?}");
    assert_eq!(service_state(&b.core, 0), "failed");
    let fault = b.core.system().fault().unwrap_or_default().to_string();
    assert!(fault.starts_with("service sim exited"), "{fault}");
    b.advance(5000 * MS);
    assert!(spawns(&b.advance(5000 * MS)).is_empty(), "never restarted");
    let r = reply(&b.step(vec![req(1, Command::Reset)]), 1);
    assert!(
        matches!(&r, Reply::Err(m) if m.contains("service sim failed")
            && m.contains("restart policy is \"never\"")
            && m.contains("reflex down")),
        "{r:?}"
    );
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
}
