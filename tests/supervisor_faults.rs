//! The supervisor itself failing during steady contact (teleop-deadman as
//! the fault matrix runs it), with the built executable:
//! - hung (`SIGSTOP`; realtime, since a hang is about wall time): every
//!   control service judges its `system/state` silent within
//!   [`SUPERVISOR_SILENCE_NS`] and steps as in a fault while the supervisor
//!   is still stopped: the slave holds, reflection ramps out to gravity
//!   compensation within the torque rate limit. `SIGCONT`: the supervisor
//!   latches "supervisor stalled" and the services follow its fault; a reset
//!   and a fresh deadman press engage again.
//! - killed (`kill -9`; lockstep): every service stops by its parent-death
//!   signal within [`ORPHAN_BOUND`], none is left running, and the recording
//!   is complete up to the kill.

use std::process::Child;
use std::time::{Duration, Instant};

use reflex_logger::decoded::{MasterTorque, SimTruth, SlaveState};
use reflex_logger::events::SystemEvent;
use reflex_msgs::SlaveStatus;
use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::harness::SUPERVISOR_SILENCE_NS;

use crate::fault_matrix::{
    PRESS_AGAIN_S, RELEASE_S, assert_master_torque_rate_limited, read_parts,
    reset_after_the_release, scenario, signal, sim_tick,
};
use crate::support::recorded::{Topics, norm3, samples};
use crate::support::teleop::sub;
use crate::support::{self, TempSystem};

/// How long the supervisor stays stopped.
const STOPPED_FOR: Duration = Duration::from_millis(1500);
/// From SIGSTOP until the slave's state shows the fault: the silence bound
/// plus a slave step and a loaded machine's late wake-ups.
const SILENCE_DETECTION_BOUND_NS: u64 = SUPERVISOR_SILENCE_NS + 250_000_000;
/// From the supervisor's death until no service of it runs.
const ORPHAN_BOUND: Duration = Duration::from_millis(2000);
/// Realtime runs on a shared machine may fault on their own before the
/// supervisor is stopped (then the attempt does not count; see the note).
const ATTEMPTS: usize = 3;

fn spawn_up(sys: &TempSystem, extra: &[&str]) -> (Child, std::path::PathBuf) {
    let record = sys.dir.join("run.mcap");
    let scenario = scenario(sys);
    let child = support::recorded::spawn_up(sys, Some(&scenario), Some(&record), extra);
    (child, record)
}

fn merged(record: &std::path::Path) -> Topics {
    let mut topics = Topics::new();
    for part in read_parts(record) {
        for (topic, mut messages) in part {
            topics.entry(topic).or_default().append(&mut messages);
        }
    }
    topics
}

/// What one hang measured (ns of CLOCK_MONOTONIC, as the stamps).
struct Hang {
    detection_ns: u64,
    hold_mm: f64,
}

/// One realtime run with the supervisor stopped in contact; `Err` when the
/// run faulted on its own before the stop (the attempt does not count).
fn hang_the_supervisor(attempt: usize) -> Result<Hang, String> {
    let sys = support::shipped_system(&format!("sup-stop{attempt}"), |s| s);
    // Alone on the machine: a realtime run beside another system would
    // only measure the load.
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_up(&sys, &["--realtime"]);
    let st = sys.wait_status("5 s of contact, or a fault", |st| {
        st["system"]["state"] == "fault"
            || (sim_tick(st) >= 5000 && st["system"]["state"] == "engaged")
    });
    if st["system"]["state"] == "fault" {
        let reason = st["system"]["fault"].to_string();
        signal("reflex up", u64::from(up.id()), libc::SIGTERM);
        support::recorded::wait_up(&mut up);
        return Err(reason);
    }
    let pid = u64::from(up.id());
    let stopped_ns = monotonic_ns();
    signal("the supervisor", pid, libc::SIGSTOP);
    std::thread::sleep(STOPPED_FOR);
    let continued_ns = monotonic_ns();
    signal("the supervisor", pid, libc::SIGCONT);

    let st = sys.wait_status("the stall fault", |st| st["system"]["state"] == "fault");
    let reason = st["system"]["fault"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("supervisor stalled for "),
        "the latched fault is the stall: {reason:?}"
    );
    sys.wait_status("the deadman release", |st| {
        sim_tick(st) >= ((RELEASE_S + 0.3) * 1e3) as u64
    });
    reset_after_the_release(&sys, "the stall");
    let reset_ns = monotonic_ns();
    assert_eq!(
        support::recorded::wait_up(&mut up),
        Some(1),
        "a fault was latched"
    );

    let topics = merged(&record);
    // The services' own judgement, while the supervisor was still stopped.
    let slave: Vec<SlaveState> = samples(&topics, "/slave/merlin/state");
    let held = slave
        .iter()
        .find(|s| {
            s.header.stamp_ns >= stopped_ns && s.status & SlaveStatus::SYSTEM_FAULT.bits() != 0
        })
        .expect("the slave saw the system in fault");
    let detected_ns = held.header.stamp_ns;
    assert!(
        detected_ns < continued_ns,
        "the slave held before SIGCONT ({} ms after SIGSTOP, stopped for {STOPPED_FOR:?})",
        (detected_ns - stopped_ns) / 1_000_000
    );
    // Reflection ramps out to gravity compensation, within the rate limit,
    // never to zero torque, while the supervisor is stopped.
    let torques: Vec<MasterTorque> = samples(&topics, "/master/freflex/torque");
    assert_master_torque_rate_limited("supervisor hang", &torques);
    let stopped: Vec<&MasterTorque> = torques
        .iter()
        .filter(|m| (stopped_ns..continued_ns).contains(&m.header.stamp_ns))
        .collect();
    let last = stopped.last().expect("torques while stopped");
    assert!(
        last.reflection_scale == 0.0,
        "reflection ramped out by SIGCONT: scale {}",
        last.reflection_scale
    );
    let norm7 = |v: &[f64; 7]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    for m in &stopped {
        assert!(
            norm7(&m.gravity) > 1.0 && norm7(&m.tau) > 0.5 * norm7(&m.gravity),
            "gravity compensation kept: |τ| {:.3}, |τ_g| {:.3} N·m",
            norm7(&m.tau),
            norm7(&m.gravity)
        );
    }
    // The slave holds from the detection until the reset.
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    let at_detection = truth
        .iter()
        .find(|s| s.header.stamp_ns >= detected_ns)
        .expect("truth at the detection")
        .mrf_pose
        .position;
    let hold_mm = truth
        .iter()
        .filter(|s| (detected_ns..reset_ns).contains(&s.header.stamp_ns))
        .map(|s| norm3(sub(s.mrf_pose.position, at_detection)) * 1e3)
        .fold(0.0, f64::max);
    assert!(hold_mm < 1.0, "the slave moved {hold_mm:.3} mm while held");
    // The stall is in /system/events, and the system engaged again after it.
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    let fault = events
        .iter()
        .position(|e| e.kind == "fault")
        .expect("a fault event");
    assert!(
        events[fault].reason.starts_with("supervisor stalled for "),
        "{:?}",
        events[fault].reason
    );
    assert!(
        events[fault..]
            .iter()
            .any(|e| e.kind == "state" && e.state == "engaged"),
        "engaged again after the reset and the press at {PRESS_AGAIN_S} s: {events:#?}"
    );
    Ok(Hang {
        detection_ns: detected_ns - stopped_ns,
        hold_mm,
    })
}

#[test]
fn a_hung_supervisor_is_judged_silent_by_its_services_which_hold_until_reset() {
    let mut skipped = Vec::new();
    let hang = (0..ATTEMPTS)
        .find_map(|attempt| match hang_the_supervisor(attempt) {
            Ok(h) => Some(h),
            Err(reason) => {
                skipped.push(reason);
                None
            }
        })
        .unwrap_or_else(|| panic!("every realtime attempt faulted before the stop: {skipped:#?}"));
    for reason in &skipped {
        println!("attempt not counted: the realtime run faulted first: {reason}");
    }
    assert!(
        hang.detection_ns <= SILENCE_DETECTION_BOUND_NS,
        "the slave held {} ms after SIGSTOP (bound {} ms)",
        hang.detection_ns / 1_000_000,
        SILENCE_DETECTION_BOUND_NS / 1_000_000
    );
    println!(
        "SIGSTOP supervisor: the slave held {:.1} ms after it (bound {} ms), moved {:.3} mm until the reset",
        hang.detection_ns as f64 * 1e-6,
        SILENCE_DETECTION_BOUND_NS / 1_000_000,
        hang.hold_mm
    );
}

fn running(pid: u64) -> bool {
    // A zombie has stopped; it only waits for its new parent to reap it.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| !rest.starts_with('Z')))
        .unwrap_or(false)
}

#[test]
fn a_killed_supervisor_leaves_no_service_running_and_a_complete_recording() {
    let sys = support::shipped_system("sup-kill", |s| s);
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_up(&sys, &[]);
    let st = sys.wait_status("5 s of contact", |st| sim_tick(st) >= 5000);
    let pids: Vec<(String, u64)> = support::services(&st)
        .iter()
        .filter_map(|s| Some((s["name"].as_str()?.to_string(), s["pid"].as_u64()?)))
        .collect();
    assert!(pids.len() >= 6, "every service has a pid: {st:#}");
    let killed = Instant::now();
    signal("the supervisor", u64::from(up.id()), libc::SIGKILL);
    assert_eq!(
        support::recorded::wait_up(&mut up),
        None,
        "killed by a signal"
    );
    let mut left: Vec<&(String, u64)> = pids.iter().collect();
    while !left.is_empty() && killed.elapsed() < ORPHAN_BOUND + Duration::from_secs(3) {
        left.retain(|(_, pid)| running(*pid));
        std::thread::sleep(Duration::from_millis(20));
    }
    let gone_after = killed.elapsed();
    assert!(
        left.is_empty(),
        "still running after {gone_after:?}: {left:?}"
    );
    assert!(
        gone_after <= ORPHAN_BOUND,
        "the services stopped {gone_after:?} after the supervisor's death (bound {ORPHAN_BOUND:?})"
    );
    println!(
        "kill -9 supervisor: every service stopped within {:.0} ms",
        gone_after.as_secs_f64() * 1e3
    );

    // The logger stopped by its signal too: the file is finished, and it
    // holds every sim/truth sample up to the kill without a gap.
    let bytes = std::fs::read(&record).expect("recording");
    assert!(
        matches!(mcap::read::Summary::read(&bytes), Ok(Some(_))),
        "the recording was finished (summary written)"
    );
    let topics = merged(&record);
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    assert!(
        truth
            .windows(2)
            .all(|w| w[1].header.seq == w[0].header.seq + 1),
        "sim/truth without a gap"
    );
    let last_s = truth.last().map_or(0.0, |s| s.header.t());
    assert!(last_s >= 5.0, "recorded up to the kill: {last_s} s");
}
