//! The engage rule as the core applies it, and what it says when it refuses.

use super::*;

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

fn teleop(deadman: bool, linear_rate: f64, angular_rate: f64) -> Event {
    Event::Teleop(TeleopInput {
        deadman,
        linear_rate,
        angular_rate,
    })
}

#[test]
fn a_held_deadman_with_a_moving_command_is_refused_once_per_press() {
    let limits = settings().engage;
    let mut w = engage::EngageWatch::default();
    let moving = TeleopInput {
        deadman: true,
        linear_rate: 0.008,
        angular_rate: 0.0,
    };
    let refusal = EngageRefusal {
        linear_rate: 0.008,
        angular_rate: 0.0,
        limits,
    };
    assert_eq!(
        w.observe(moving, SystemMode::Disabled, limits),
        Some(refusal)
    );
    for _ in 0..100 {
        assert_eq!(
            w.observe(moving, SystemMode::Disabled, limits),
            None,
            "said once per press, not per cycle"
        );
    }
    let released = TeleopInput::RELEASED;
    assert_eq!(w.observe(released, SystemMode::Disabled, limits), None);
    assert_eq!(
        w.observe(moving, SystemMode::Disabled, limits),
        Some(refusal),
        "a new press that is refused says so again"
    );
    // Held in fault, or already engaged: not the engage rule's refusal.
    let mut w = engage::EngageWatch::default();
    assert_eq!(w.observe(moving, SystemMode::Fault, limits), None);
    assert_eq!(w.observe(moving, SystemMode::Engaged, limits), None);
}

#[test]
fn the_report_says_the_system_never_engaged_and_why() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    assert_eq!(b.core.report().never_engaged, Some(NotEngaged::NoTeleop));
    b.step(vec![teleop(false, 0.0, 0.0)]);
    assert_eq!(
        b.core.report().never_engaged,
        Some(NotEngaged::DeadmanNeverHeld)
    );
    // 8 mm/s with the deadman held: above the 5 mm/s threshold, never engages.
    for _ in 0..10 {
        b.now += MS;
        b.beat_all(0);
        let actions = b.step(vec![teleop(true, 0.008, 0.002)]);
        assert!(!actions.contains(&Action::PublishState), "{actions:?}");
    }
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    let why = b.core.report().never_engaged.expect("never engaged");
    assert_eq!(
        why,
        NotEngaged::CommandNotAtRest(EngageRefusal {
            linear_rate: 0.008,
            angular_rate: 0.002,
            limits: settings().engage,
        })
    );
    let text = why.to_string();
    assert!(
        text.contains("linear rate 0.0080 m/s")
            && text.contains("engage_max_linear_rate 0.0050 m/s")
            && text.contains("angular rate 0.0020 rad/s")
            && text.contains("engage_max_angular_rate 0.0100 rad/s"),
        "{text}"
    );
    // Once the command comes to rest it engages, and the report has nothing to say.
    b.step(vec![teleop(true, 0.001, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    assert_eq!(b.core.report().never_engaged, None);
    assert_eq!(b.core.report().outcome, RunOutcome::Clean);
}

#[test]
fn a_deadman_held_only_in_fault_is_reported_as_such() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    let pid = b.pid(0);
    b.step(vec![Event::NodeDead { service: 0, pid }]);
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    b.step(vec![teleop(true, 0.0, 0.0)]);
    assert_eq!(
        b.core.report().never_engaged,
        Some(NotEngaged::HeldOnlyInFault)
    );
}

fn master_bench() -> Bench {
    let settings = CoreSettings {
        deadman_source: DeadmanSource::Master,
        ..settings()
    };
    let mut b = Bench::with_settings(
        vec![spec("master-rt", &[], RestartMode::Never, None)],
        vec![0],
        settings,
    );
    b.bring_up();
    b
}

#[test]
fn with_the_master_as_source_the_deadman_is_the_masters_switch() {
    let mut b = master_bench();
    // The teleop command's own flag does not engage.
    b.step(vec![teleop(true, 0.0, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    assert!(!b.core.system().deadman());
    // The master's press does, with the command at rest.
    let a = b.step(vec![Event::MasterDeadman(true)]);
    assert!(a.contains(&Action::PublishState), "{a:?}");
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    assert!(b.core.system().deadman());
    // A command whose flag says released does not disengage…
    b.step(vec![teleop(false, 0.2, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    // …the master's release does.
    b.step(vec![Event::MasterDeadman(false)]);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    assert_eq!(b.core.report().never_engaged, None);
}

#[test]
fn with_the_master_as_source_engage_still_needs_the_command_at_rest() {
    let mut b = master_bench();
    // A press before any command has no rates to be judged by.
    b.step(vec![Event::MasterDeadman(true)]);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    assert_eq!(b.core.report().never_engaged, Some(NotEngaged::NoTeleop));
    // 8 mm/s commanded while the master's deadman is held: refused.
    b.step(vec![teleop(false, 0.008, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    assert!(
        matches!(
            b.core.report().never_engaged,
            Some(NotEngaged::CommandNotAtRest(r)) if r.linear_rate == 0.008
        ),
        "{:?}",
        b.core.report().never_engaged
    );
    // The command comes to rest: engaged (the master's switch still held).
    b.step(vec![teleop(false, 0.001, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
}

#[test]
fn with_the_teleop_command_as_source_the_masters_switch_is_ignored() {
    let mut b = Bench::new(vec![spec("src", &[], RestartMode::Never, None)], vec![0]);
    b.bring_up();
    b.step(vec![teleop(false, 0.0, 0.0)]);
    b.step(vec![Event::MasterDeadman(true)]);
    assert_eq!(b.core.system().mode(), SystemMode::Disabled);
    b.step(vec![teleop(true, 0.0, 0.0)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    b.step(vec![Event::MasterDeadman(false)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
}

#[test]
fn a_fault_latches_whatever_the_master_switch_does() {
    let mut b = master_bench();
    b.step(vec![teleop(false, 0.0, 0.0), Event::MasterDeadman(true)]);
    assert_eq!(b.core.system().mode(), SystemMode::Engaged);
    let pid = b.pid(0);
    b.step(vec![Event::NodeDead { service: 0, pid }]);
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    b.step(vec![
        Event::MasterDeadman(false),
        Event::MasterDeadman(true),
    ]);
    assert_eq!(b.core.system().mode(), SystemMode::Fault);
    // A reset needs the master's deadman released.
    let r = reply(&b.step(vec![req(1, Command::Reset)]), 1);
    assert!(
        matches!(r, Reply::Err(ref m) if m.contains("deadman")),
        "{r:?}"
    );
}
