//! What the fault tests share (the fault matrix, the supervisor's and the
//! realtime faults): teleop-deadman stretched for a reset while the world
//! runs, signals to a service, the reset after the release, the recording's
//! parts merged, and the checks every fault case asserts (the arms' limits,
//! the master torque's rate limit, the slave's motion in a stamp window).

use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};

use reflex_logger::decoded::{MotorCommand, SimTruth};
use reflex_logger::events::SystemEvent;
use reflex_runtime::clock::monotonic_ns;

use super::recorded::{Topics, norm3, samples};
use super::teleop::{scenario_text, sub, write_scenario};
use super::{self as support, TempSystem};

/// An arm file of the shipped configuration.
fn arm(name: &str) -> reflex_kinematics::ArmSpec {
    let path = reflex_test_kit::repo::path(&format!("config/arms/{name}.toml"));
    let text = std::fs::read_to_string(&path).expect("arm file");
    reflex_kinematics::ArmSpec::from_toml_str(&text, &path.display().to_string()).expect("arm")
}
/// The operator lets go of the deadman at 7 s and presses it again at 11 s.
pub const RELEASE_S: f64 = 7.0;
pub const PRESS_AGAIN_S: f64 = 11.0;

/// teleop-deadman with a 4 s release (room to reset while the world runs).
fn scenario(sys: &TempSystem) -> std::path::PathBuf {
    let text = scenario_text("teleop-deadman");
    let text = text.replacen("duration_s = 11.0", "duration_s = 14.0", 1);
    let text = text.replacen("duration_s = 1.5", "duration_s = 4.0", 1);
    assert!(text.contains("duration_s = 14.0") && text.contains("duration_s = 4.0"));
    write_scenario(sys, "matrix", &text)
}

/// `reflex up` of [`scenario`] recorded to `run.mcap` in the system's
/// directory (`extra`: more arguments, such as `--realtime`).
pub fn spawn_recorded(sys: &TempSystem, extra: &[&str]) -> (Child, PathBuf) {
    let record = sys.dir.join("run.mcap");
    let scenario = scenario(sys);
    let child = support::recorded::spawn_up(sys, Some(&scenario), Some(&record), extra);
    (child, record)
}

/// A realtime run 5 s into steady contact (engaged), its status then; or,
/// when the run faulted on its own before (a shared machine), the fault's
/// reason, with the run ended (the attempt does not count).
pub fn realtime_contact_or_own_fault(
    sys: &TempSystem,
    up: &mut Child,
) -> Result<serde_json::Value, String> {
    let st = sys.wait_status("5 s of contact, or a fault", |st| {
        st["system"]["state"] == "fault"
            || (sim_tick(st) >= 5000 && st["system"]["state"] == "engaged")
    });
    if st["system"]["state"] == "fault" {
        let reason = st["system"]["fault"].to_string();
        signal("reflex up", u64::from(up.id()), libc::SIGTERM);
        support::recorded::wait_up(up);
        return Err(reason);
    }
    Ok(st)
}

/// Once the world is past the release: the reset (see
/// [`reset_after_the_release`]), then the run to its end, which exits 1 (a
/// fault was latched). Returns the CLOCK_MONOTONIC time of the reset.
pub fn reset_and_run_to_the_end(sys: &TempSystem, up: &mut Child, what: &str) -> u64 {
    sys.wait_status("the deadman release", |st| {
        sim_tick(st) >= ((RELEASE_S + 0.3) * 1e3) as u64
    });
    reset_after_the_release(sys, what);
    let reset_ns = monotonic_ns();
    assert_eq!(
        support::recorded::wait_up(up),
        Some(1),
        "{what}: a fault was latched"
    );
    reset_ns
}

/// The first fault event of `/system/events`; the system engaged again
/// after it (the reset and the press at [`PRESS_AGAIN_S`]).
pub fn first_fault_then_engaged_again<'a>(
    what: &str,
    events: &'a [SystemEvent],
) -> &'a SystemEvent {
    let fault = events
        .iter()
        .position(|e| e.kind == "fault")
        .unwrap_or_else(|| panic!("{what}: no fault event"));
    assert!(
        events[fault..]
            .iter()
            .any(|e| e.kind == "state" && e.state == "engaged"),
        "{what}: engaged again after the reset and the press at {PRESS_AGAIN_S} s: {events:#?}"
    );
    &events[fault]
}

pub fn sim_tick(st: &serde_json::Value) -> u64 {
    support::service(st, "sim")["cycles"].as_u64().unwrap_or(0)
}

pub fn signal(service: &str, pid: u64, sig: libc::c_int) {
    // SAFETY: kill(2) of a process of this test's system.
    let sent = unsafe { libc::kill(pid as libc::pid_t, sig) };
    assert_eq!(sent, 0, "signal {sig} to {service} (pid {pid})");
}

/// No Merlin joint beyond its limits in `/sim/truth`, no FreFlex motor
/// torque beyond the motor limits in `/hw/freflex/motor`.
pub fn assert_within_the_arms_limits(service: &str, topics: &Topics) {
    let truth: Vec<SimTruth> = samples(topics, "/sim/truth");
    assert_merlin_within_its_limits(service, &truth);
    assert_motor_torque_within_limits(service, &samples(topics, "/hw/freflex/motor"));
}

/// No Merlin joint beyond its limits in the `sim/truth` samples.
pub fn assert_merlin_within_its_limits(what: &str, truth: &[SimTruth]) {
    assert!(!truth.is_empty(), "{what}: sim/truth recorded");
    let merlin = arm("merlin");
    for s in truth {
        for (j, (q, l)) in s.merlin_q.iter().zip(merlin.chain.limits()).enumerate() {
            assert!(
                (l.min - 1e-9..=l.max + 1e-9).contains(q),
                "{what}: Merlin joint {} at {:.2}° (limits {:.1}..{:.1}°) at t = {:.3} s",
                j + 1,
                q.to_degrees(),
                l.min.to_degrees(),
                l.max.to_degrees(),
                s.header.t()
            );
        }
    }
}

/// `reflex reset` once the deadman is released (the world is past the
/// release). The supervisor is not in lockstep: on a loaded machine its view
/// of the master's switch may lag the world by a few of its rounds, so a
/// refusal for a held deadman is tried again for a while, any other fails.
pub fn reset_after_the_release(sys: &TempSystem, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let reset = sys.reflex(&["reset"]);
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&reset.stdout),
            String::from_utf8_lossy(&reset.stderr)
        );
        if reset.status.success() {
            return;
        }
        assert!(
            said.contains("release the deadman") && Instant::now() < deadline,
            "{what}: reset with the deadman released: {said}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The largest MRF displacement, mm, of the `sim/truth` samples stamped in
/// `from_ns..until_ns` from the first one stamped at or after `from_ns`.
pub fn mrf_motion_mm(truth: &[SimTruth], from_ns: u64, until_ns: u64) -> f64 {
    let at_start = truth
        .iter()
        .find(|s| s.header.stamp_ns >= from_ns)
        .expect("truth at the start of the window")
        .mrf_pose
        .position;
    let window: Vec<&SimTruth> = truth
        .iter()
        .filter(|s| (from_ns..until_ns).contains(&s.header.stamp_ns))
        .collect();
    assert!(!window.is_empty(), "no sim/truth sample in the window");
    window
        .iter()
        .map(|s| norm3(sub(s.mrf_pose.position, at_start)) * 1e3)
        .fold(0.0, f64::max)
}

/// Realtime runs on a shared machine may fault on their own before the
/// injected fault (then the attempt does not count): the first of
/// `attempts` runs that got to its fault, the others' reasons printed.
pub fn first_counted_attempt<T>(
    attempts: usize,
    mut run: impl FnMut(usize) -> Result<T, String>,
) -> T {
    let mut skipped = Vec::new();
    let counted = (0..attempts)
        .find_map(|attempt| match run(attempt) {
            Ok(t) => Some(t),
            Err(reason) => {
                skipped.push(reason);
                None
            }
        })
        .unwrap_or_else(|| panic!("every realtime attempt faulted before the stop: {skipped:#?}"));
    for reason in &skipped {
        println!("attempt not counted: the realtime run faulted first: {reason}");
    }
    counted
}

/// The motor torques master-rt wrote stay within the motor limits.
fn assert_motor_torque_within_limits(service: &str, motor: &[MotorCommand]) {
    assert!(!motor.is_empty(), "{service}: motor commands recorded");
    let freflex = arm("freflex");
    let limits = &freflex
        .dynamics
        .as_ref()
        .expect("freflex [dynamics]")
        .motor_torque_limit_nm;
    for m in motor {
        for (j, (t, limit)) in m.torque.iter().zip(limits).enumerate() {
            assert!(
                t.abs() <= limit + 1e-9,
                "{service}: joint {} motor torque {t:.3} N·m past its limit {limit}",
                j + 1
            );
        }
    }
}
