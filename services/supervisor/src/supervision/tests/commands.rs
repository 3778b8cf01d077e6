//! Operator requests.

use super::*;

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
        error: None,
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
        error: None,
    }]);
    assert_eq!(spawns(&a), vec![0]);
    assert_eq!(b.core.status().services[0].restarts, 1);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
}
