//! The fault matrix over the full loop: `kill -9` of each restartable
//! service in turn during steady contact (teleop-deadman, lockstep), and a
//! hung one (`SIGSTOP`, then `SIGCONT`), with the built executable. For
//! each the test measures and asserts:
//! - detection: the system latches a fault naming the service, seen by
//!   `reflex status` within [`DETECTION_BOUND`] of the kill (wall time);
//! - the slave holds: MRF motion from the kill until the reset < 1 mm;
//! - no master joint torque step beyond its rate limit, no motor torque
//!   beyond the motor limits, no Merlin joint beyond its limits;
//! - `/system/events` records the fault with its reason, and the recording
//!   holds every `sim/truth` sample without a gap (within each part, when
//!   the logger is the one killed), and a killed service's output channel
//!   its samples and then the restarted instance's, each without a gap;
//! - once the supervisor restarted the service, `reflex reset` (deadman
//!   released) is accepted and the fresh deadman press engages again.
//!
//! Lockstep places the kill on a tick of steady contact; the world then waits
//! for the dead service's tick, so what the slave does while the system is
//! faulted is measured from the restart to the reset, in simulated time.

use std::time::{Duration, Instant};

use crate::support;
use crate::support::faults::{
    PRESS_AGAIN_S, RELEASE_S, assert_within_the_arms_limits, mrf_motion_mm,
    reset_after_the_release, signal, sim_tick, spawn_recorded,
};
use crate::support::recorded::{Topics, merge_parts, read_parts, reader_buffer, samples, seqs};
use crate::support::teleop::{DT, assert_torque_rate_limited};
use reflex_logger::decoded::{MotorCommand, SimTruth, SlaveState, TeleopCommand};
use reflex_logger::events::SystemEvent;
use reflex_test_kit::seq::lockstep_seq_breaks;

/// From the kill until `reflex status` shows the fault (wall time; a death is
/// seen by waitpid at once, the bound leaves room for a loaded machine).
const DETECTION_BOUND: Duration = Duration::from_millis(1500);
/// What one kill measured.
struct Outcome {
    detection: Duration,
    hold_mm: f64,
    /// The latched fault's reason, as `reflex status` showed it.
    reason: String,
    /// Other services with a fault of their own at the detection (a
    /// cascade: service, its fault).
    others: Vec<(String, String)>,
}

/// How the service is made to fail.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Failure {
    /// `kill -9`; the supervisor restarts it.
    Kill,
    /// `SIGSTOP` (hung, not dead), then `SIGCONT` once detected.
    Hang,
}

fn fail_and_recover(service: &str, failure: Failure) -> Outcome {
    // A short prefix tag: `force-reflection` → `for-ref`.
    let short: Vec<&str> = service.split('-').map(|w| &w[..w.len().min(3)]).collect();
    let failure_tag = match failure {
        Failure::Kill => "k",
        Failure::Hang => "h",
    };
    let sys = support::shipped_system(&format!("fm{failure_tag}-{}", short.join("-")), |s| s);
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_recorded(&sys, &[]);
    let log_text = || support::recorded::up_log(&sys);

    // Steady contact: 5 s into the run, pushing since 1.5 s.
    let st = sys.wait_status("5 s of simulated time", |st| sim_tick(st) >= 5000);
    let pid = support::service(&st, service)["pid"]
        .as_u64()
        .unwrap_or_else(|| panic!("{service} pid: {st:#}"));
    let failed_at = Instant::now();
    signal(
        service,
        pid,
        match failure {
            Failure::Kill => libc::SIGKILL,
            Failure::Hang => libc::SIGSTOP,
        },
    );
    let st = sys.wait_status("the fault", |st| st["system"]["state"] == "fault");
    let detection = failed_at.elapsed();
    let reason = st["system"]["fault"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        reason.contains(service),
        "{service}: the fault names it: {reason:?}"
    );
    let others: Vec<(String, String)> = support::services(&st)
        .iter()
        .filter(|s| s["name"] != service)
        .filter_map(|s| {
            let f = s["last_fault"].as_str()?;
            Some((
                s["name"].as_str().unwrap_or_default().to_string(),
                f.to_string(),
            ))
        })
        .collect();

    if failure == Failure::Hang {
        // Alive but silent: the heartbeat watchdog, not the death check.
        assert!(reason.contains("heartbeat late"), "{service}: {reason:?}");
        signal(service, pid, libc::SIGCONT);
        // Briefly: once resumed, a lockstep world runs several times faster
        // than wall time, and the reset has to come inside the release.
        std::thread::sleep(Duration::from_millis(200));
        let st = sys.status().expect("status");
        assert_eq!(
            st["system"]["state"], "fault",
            "{service}: SIGCONT does not clear the fault: {st:#}"
        );
    }

    // A killed service is restarted; the world runs on into the release.
    sys.wait_status("the service back and the deadman release", |st| {
        let s = support::service(st, service);
        let same = s["pid"].as_u64() == Some(pid);
        s["state"] == "running"
            && same == (failure == Failure::Hang)
            && sim_tick(st) >= ((RELEASE_S + 0.3) * 1e3) as u64
    });
    reset_after_the_release(&sys, service);
    let code = support::recorded::wait_up(&mut up);
    assert_eq!(
        code,
        Some(1),
        "{service}: a fault was latched: {}",
        log_text()
    );

    let parts = read_parts(&record);
    // Within each part, every sim/truth sample without a gap.
    for (i, part) in parts.iter().enumerate() {
        let truth: Vec<SimTruth> = samples(part, "/sim/truth");
        assert!(
            truth
                .windows(2)
                .all(|w| w[1].header.seq == w[0].header.seq + 1),
            "{service}: sim/truth without a gap in part {i}"
        );
    }
    let topics = merge_parts(parts);
    if failure == Failure::Kill
        && let Some(topic) = output_topic(service)
    {
        assert_restarted_without_a_gap(service, topic, &topics);
    }
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    let fault = events
        .iter()
        .find(|e| e.kind == "fault")
        .unwrap_or_else(|| panic!("{service}: no fault event"));
    assert!(fault.reason.contains(service), "{:?}", fault.reason);
    let fault_s = fault.stamp.sec as f64 + fault.stamp.nanosec as f64 * 1e-9;
    let engaged_again = events.iter().any(|e| {
        e.kind == "state"
            && e.state == "engaged"
            && e.stamp.sec as f64 + e.stamp.nanosec as f64 * 1e-9 >= PRESS_AGAIN_S - 1e-6
    });
    assert!(
        engaged_again,
        "{service}: engaged again after the reset and the press at {PRESS_AGAIN_S} s: {events:#?}"
    );

    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    // The slave holds while the system is faulted: from the kill's tick
    // until the release ends (the reset comes within it).
    let hold_mm = mrf_motion_mm(
        &truth,
        ((fault_s - DT / 2.0) * 1e9) as u64,
        (PRESS_AGAIN_S * 1e9) as u64,
    );
    assert!(
        hold_mm < 1.0,
        "{service}: the slave moved {hold_mm:.3} mm while faulted"
    );
    assert_within_the_arms_limits(service, &topics);
    assert_torque_rate_limited(&samples(&topics, "/master/freflex/torque"), service);
    Outcome {
        detection,
        hold_mm,
        reason,
        others,
    }
}

/// The main output channel of a restartable service (the logger, the reader
/// itself, has none).
fn output_topic(service: &str) -> Option<&'static str> {
    match service {
        "jr3-reader" => Some("/slave/merlin/wrench"),
        "merlin-link" => Some("/slave/merlin/state"),
        "master-rt" => Some("/master/freflex/state"),
        "force-reflection" => Some("/master/freflex/torque"),
        _ => None,
    }
}

/// The killed instance's samples and then the restarted one's, from its
/// seq 0, each without a gap but for a late attach: the logger may receive
/// from the new publisher only after it ran a buffer ahead, and then it
/// misses a run right after the first `buffer` samples (docs/runtime.md).
fn assert_restarted_without_a_gap(service: &str, topic: &str, topics: &Topics) {
    let seq = seqs(topics, topic);
    let restarts = (1..seq.len()).filter(|&i| seq[i] == 0).count();
    assert_eq!(
        restarts, 1,
        "{service}: one restarted instance on {topic}, seq back to 0 {restarts} times"
    );
    let (breaks, late) = lockstep_seq_breaks(&seq, reader_buffer(topic));
    assert!(breaks.is_empty(), "{service}: {topic}: {breaks:?}");
    if late > 0 {
        println!(
            "{service}: the logger attached late to the restarted {topic} and missed {late} samples"
        );
    }
}

/// A hung service (SIGSTOP) trips its heartbeat watchdog: in lockstep the
/// bound is the heartbeat timeout (1 s) plus the 2 s block limit; SIGCONT
/// leaves the fault latched; a reset and a fresh press engage again.
#[test]
fn sigstop_trips_the_heartbeat_watchdog_and_sigcont_does_not_clear_the_fault() {
    let bound = Duration::from_millis(3000 + 1500);
    let mut lines = Vec::new();
    for service in ["force-reflection", "merlin-link"] {
        let o = fail_and_recover(service, Failure::Hang);
        assert!(
            o.detection <= bound,
            "{service}: detected {:?} after SIGSTOP (bound {bound:?})",
            o.detection
        );
        lines.push(format!(
            "SIGSTOP {service:<16} detected in {:>6.1} ms (status poll), slave moved {:.3} mm while faulted",
            o.detection.as_secs_f64() * 1e3,
            o.hold_mm
        ));
    }
    println!("{}", lines.join("\n"));
}

#[test]
fn kill_9_of_each_restartable_service_in_contact_is_detected_holds_and_recovers() {
    let mut lines = Vec::new();
    for service in [
        "jr3-reader",
        "merlin-link",
        "master-rt",
        "force-reflection",
        "logger",
    ] {
        let o = fail_and_recover(service, Failure::Kill);
        assert!(
            o.detection <= DETECTION_BOUND,
            "{service}: detected {:?} after the kill (bound {DETECTION_BOUND:?})",
            o.detection
        );
        lines.push(format!(
            "kill -9 {service:<16} detected in {:>6.1} ms (status poll), slave moved {:.3} mm while faulted",
            o.detection.as_secs_f64() * 1e3,
            o.hold_mm
        ));
    }
    println!("{}", lines.join("\n"));
}

/// The sim (the world, and in lockstep the clock) stopped in steady contact
/// (SIGSTOP): its heartbeat goes late by the lockstep bound, and the latched
/// fault names the sim as the stalled clock, not the services left waiting
/// for its ticks (they keep beating). SIGCONT leaves it latched; the sim was
/// not killed, so a reset and a fresh press engage again. The slave holds.
#[test]
fn sigstop_of_the_sim_stalls_the_lockstep_clock_and_the_fault_names_the_clock() {
    // 1 s heartbeat timeout + the 2 s lockstep block limit, + slack.
    let bound = Duration::from_millis(3000 + 1500);
    let o = fail_and_recover("sim", Failure::Hang);
    assert!(
        o.reason.starts_with("service sim: heartbeat late") && o.reason.contains("clock stalled"),
        "the fault names the stalled clock: {:?}",
        o.reason
    );
    assert!(
        o.others.is_empty(),
        "no service waiting on the clock is blamed: {:?}",
        o.others
    );
    assert!(
        o.detection <= bound,
        "sim: detected {:?} after SIGSTOP (bound {bound:?})",
        o.detection
    );
    println!(
        "SIGSTOP sim (the lockstep clock) detected in {:.1} ms (status poll, bound {} ms), \
         slave moved {:.3} mm while faulted; reason: {}",
        o.detection.as_secs_f64() * 1e3,
        bound.as_millis(),
        o.hold_mm,
        o.reason
    );
}

/// Steps of every service the clock drives (not the sim, nor the logger,
/// which polls its channels on its own), from `reflex status`.
fn other_cycles(st: &serde_json::Value) -> Vec<(String, u64)> {
    support::services(st)
        .iter()
        .filter(|s| s["name"] != "sim" && s["name"] != "logger")
        .map(|s| {
            (
                s["name"].as_str().unwrap_or_default().to_string(),
                s["cycles"].as_u64().unwrap_or(0),
            )
        })
        .collect()
}

/// `kill -9` of the sim in steady contact. Its restart policy is `never` (a
/// new world would start over from the scenario's first pose), so:
/// - the death is seen at once and the fault names the sim;
/// - it stays failed, never restarted; without the clock no other service
///   steps again, so no joint target, teleop command or motor torque is
///   computed past the world's last tick (what was recorded stops there);
/// - `reflex reset` is refused, saying the run cannot go on without it;
/// - `reflex down` ends the run, exit 1 (a fault was latched), and the
///   recording holds every `sim/truth` sample without a gap up to the kill
///   and the fault in `/system/events`.
#[test]
fn kill_9_of_the_sim_in_contact_faults_naming_it_refuses_reset_and_down_ends_the_run() {
    let sys = support::shipped_system("fmk-sim", |s| s);
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_recorded(&sys, &[]);
    let log_text = || support::recorded::up_log(&sys);

    let st = sys.wait_status("5 s of simulated time", |st| sim_tick(st) >= 5000);
    let pid = support::service(&st, "sim")["pid"]
        .as_u64()
        .unwrap_or_else(|| panic!("sim pid: {st:#}"));
    let killed_at = Instant::now();
    signal("sim", pid, libc::SIGKILL);
    let st = sys.wait_status("the fault", |st| st["system"]["state"] == "fault");
    let detection = killed_at.elapsed();
    let reason = st["system"]["fault"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        reason.starts_with("service sim exited") && reason.contains("signal"),
        "the fault names the killed sim: {reason:?}"
    );
    assert!(
        detection <= DETECTION_BOUND,
        "sim: detected {detection:?} after the kill (bound {DETECTION_BOUND:?})"
    );

    // Never restarted, and nothing steps without the clock. Settle first: a
    // step in flight at the kill may still finish, and force-reflection and
    // master-rt each take one more step after waiting 2 s (wall) for an input
    // of a tick their other input already has (LOCKSTEP_WRENCH_WAIT,
    // LOCKSTEP_TORQUE_WAIT: a dead peer's term ramps out).
    std::thread::sleep(Duration::from_millis(3000));
    let settled = sys.status().expect("status");
    std::thread::sleep(Duration::from_millis(1500));
    let later = sys.status().expect("status");
    let sim = support::service(&later, "sim");
    assert_eq!(
        sim["state"], "failed",
        "the sim is not restarted: {later:#}"
    );
    assert_eq!(sim["restarts"], 0, "{later:#}");
    assert!(sim["pid"].is_null(), "{later:#}");
    assert_eq!(
        other_cycles(&settled),
        other_cycles(&later),
        "no service the clock drives steps without it"
    );
    assert!(
        support::services(&later)
            .iter()
            .filter(|s| s["name"] != "sim")
            .all(|s| s["state"] == "running"),
        "the other services wait, alive: {later:#}"
    );
    assert_eq!(later["system"]["state"], "fault");

    let reset = sys.reflex(&["reset"]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&reset.stdout),
        String::from_utf8_lossy(&reset.stderr)
    );
    assert!(!reset.status.success(), "reset refused: {said}");
    assert!(
        said.contains("service sim failed")
            && said.contains("restart policy is \"never\"")
            && said.contains("reflex down"),
        "the refusal says why and what to do: {said}"
    );

    let down_at = Instant::now();
    let down = sys.reflex(&["down"]);
    assert!(
        down.status.success(),
        "reflex down: {}",
        String::from_utf8_lossy(&down.stderr)
    );
    let code = support::recorded::wait_up(&mut up);
    let down_took = down_at.elapsed();
    assert_eq!(code, Some(1), "a fault was latched: {}", log_text());

    let parts = read_parts(&record);
    assert_eq!(
        parts.len(),
        1,
        "one recording part (the logger was not killed)"
    );
    let topics = &parts[0];
    let truth: Vec<SimTruth> = samples(topics, "/sim/truth");
    assert!(
        truth
            .windows(2)
            .all(|w| w[1].header.seq == w[0].header.seq + 1),
        "sim/truth without a gap"
    );
    let first = truth.first().expect("sim/truth recorded");
    let last = truth.last().expect("sim/truth recorded");
    assert_eq!(first.header.tick, 0, "from the first tick");
    assert!(
        last.header.tick >= 5000,
        "up to the kill: {}",
        last.header.tick
    );
    // What the world's last tick let the services compute, and nothing after.
    let last_t = last.header.t();
    let slave: Vec<SlaveState> = samples(topics, "/slave/merlin/state");
    let teleop: Vec<TeleopCommand> = samples(topics, "/teleop/merlin/command");
    let motor: Vec<MotorCommand> = samples(topics, "/hw/freflex/motor");
    for (what, t) in [
        (
            "slave state (joint targets)",
            slave.last().map(|s| s.header.t()),
        ),
        ("teleop command", teleop.last().map(|s| s.header.t())),
        ("motor command", motor.last().map(|s| s.header.t())),
    ] {
        let t = t.unwrap_or_else(|| panic!("{what} recorded"));
        // The kill may land between the sim's publications of one tick (its
        // FreFlex joint state goes out before its truth), so a service may
        // have computed the tick after the last recorded truth, never more.
        assert!(
            t <= last_t + DT + 1e-9,
            "{what} at {t:.3} s, after the world's last tick at {last_t:.3} s"
        );
    }
    let events: Vec<SystemEvent> = samples(topics, "/system/events");
    let fault = events
        .iter()
        .find(|e| e.kind == "fault")
        .unwrap_or_else(|| panic!("no fault event: {events:#?}"));
    assert!(
        fault.reason.starts_with("service sim exited"),
        "{:?}",
        fault.reason
    );
    assert_torque_rate_limited(&samples(topics, "/master/freflex/torque"), "sim");
    println!(
        "kill -9 sim (restart policy never) detected in {:.1} ms (status poll); \
         world's last tick {} ({} sim/truth samples, no gap); no step after it; \
         reset refused: {}; reflex down ended the run in {:.0} ms, exit 1",
        detection.as_secs_f64() * 1e3,
        last.header.tick,
        truth.len(),
        said.trim(),
        down_took.as_secs_f64() * 1e3
    );
}
