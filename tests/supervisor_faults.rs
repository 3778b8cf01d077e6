//! The supervisor itself failing during steady contact (teleop-deadman as
//! the fault matrix runs it), with the built executable:
//! - hung (`SIGSTOP`; realtime, since a hang is about wall time): every
//!   control service judges its `system/state` silent within
//!   [`SUPERVISOR_SILENCE_NS`] and steps as in a fault while the supervisor
//!   is still stopped: the slave holds, reflection ramps out to gravity
//!   compensation within the torque rate limit. `SIGCONT`: the supervisor
//!   latches "supervisor stalled" and the services follow its fault; a reset
//!   and a fresh deadman press engage again.
//! - killed (`kill -9`; lockstep, so the orphans' ramp is simulated and
//!   recorded tick by tick, and asserted on its physics): every service
//!   notices the death by its parent-death signal and steps as in a fault:
//!   the slave holds, force reflection ramps the task term out within the
//!   torque rate limit while gravity compensation goes on, the sim keeps the
//!   world stepping through the grace; then every process leaves, within
//!   [`ORPHAN_BOUND`] (wall time, printed), the logger last, its file
//!   finished and without a gap.

use std::time::{Duration, Instant};

use reflex_logger::decoded::{MasterState, MasterTorque, SimTruth, SlaveState};
use reflex_logger::events::SystemEvent;
use reflex_msgs::{MasterTorqueStatus, SlaveStatus};
use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::harness::{ORPHAN_BOUND, ORPHAN_GRACE_NS, SUPERVISOR_SILENCE_NS};

use crate::support::faults::{
    first_counted_attempt, first_fault_then_engaged_again, mrf_motion_mm,
    realtime_contact_or_own_fault, reset_and_run_to_the_end, signal, sim_tick, spawn_recorded,
};
use crate::support::recorded::{read_topics, samples};
use crate::support::teleop::{DT, REFLECT_RAMP_S, assert_torque_rate_limited};
use crate::support::{self, TempSystem};

/// How long the supervisor stays stopped.
const STOPPED_FOR: Duration = Duration::from_millis(1500);
/// From SIGSTOP until the slave's state shows the fault: the silence bound
/// plus a slave step and a loaded machine's late wake-ups.
const SILENCE_DETECTION_BOUND_NS: u64 = SUPERVISOR_SILENCE_NS + 250_000_000;
/// Realtime runs on a shared machine may fault on their own before the
/// supervisor is stopped (then the attempt does not count; see the note).
const ATTEMPTS: usize = 3;

/// What one hang measured (ns of CLOCK_MONOTONIC, as the stamps).
struct Hang {
    detection_ns: u64,
    hold_mm: f64,
    /// The largest master torque step as a share of the rate limit.
    step_ratio: f64,
}

/// One realtime run with the supervisor stopped in contact; `Err` when the
/// run faulted on its own before the stop (the attempt does not count).
fn hang_the_supervisor(attempt: usize) -> Result<Hang, String> {
    let sys = support::shipped_system(&format!("sup-stop{attempt}"), |s| s);
    // Alone on the machine: a realtime run beside another system would
    // only measure the load.
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_recorded(&sys, &["--realtime"]);
    realtime_contact_or_own_fault(&sys, &mut up)?;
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
    let reset_ns = reset_and_run_to_the_end(&sys, &mut up, "the stall");

    let topics = read_topics(&record);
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
    let step_ratio = assert_torque_rate_limited(&torques, "supervisor hang").ratio;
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
    let hold_mm = mrf_motion_mm(&truth, detected_ns, reset_ns);
    assert!(hold_mm < 1.0, "the slave moved {hold_mm:.3} mm while held");
    // The stall is in /system/events, and the system engaged again after it.
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    let fault = first_fault_then_engaged_again("supervisor hang", &events);
    assert!(
        fault.reason.starts_with("supervisor stalled for "),
        "{:?}",
        fault.reason
    );
    Ok(Hang {
        detection_ns: detected_ns - stopped_ns,
        hold_mm,
        step_ratio,
    })
}

#[test]
fn a_hung_supervisor_is_judged_silent_by_its_services_which_hold_until_reset() {
    let hang = first_counted_attempt(ATTEMPTS, hang_the_supervisor);
    assert!(
        hang.detection_ns <= SILENCE_DETECTION_BOUND_NS,
        "the slave held {} ms after SIGSTOP (bound {} ms)",
        hang.detection_ns / 1_000_000,
        SILENCE_DETECTION_BOUND_NS / 1_000_000
    );
    println!(
        "SIGSTOP supervisor: the slave held {:.1} ms after it (bound {} ms), moved {:.3} mm until the reset; largest torque step {:.4}× the rate limit",
        hang.detection_ns as f64 * 1e-6,
        SILENCE_DETECTION_BOUND_NS / 1_000_000,
        hang.hold_mm,
        hang.step_ratio
    );
}

fn running(pid: u64) -> bool {
    // A zombie has stopped; it only waits for its new parent to reap it.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| !rest.starts_with('Z')))
        .unwrap_or(false)
}

fn norm7(v: &[f64; 7]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn diff7(a: &[f64; 7], b: &[f64; 7]) -> f64 {
    let mut d = [0.0; 7];
    for (j, x) in d.iter_mut().enumerate() {
        *x = a[j] - b[j];
    }
    norm7(&d)
}

/// Each service's notice of the death, µs after it (wall time), from the
/// `supervisor gone` line of its JSON log (`runs/<run>/<service>.log`).
fn notices(sys: &TempSystem) -> Vec<(String, u64)> {
    let mut found = Vec::new();
    let runs = std::fs::read_dir(sys.dir.join("runs")).expect("the run directory");
    for run in runs.flatten().filter(|e| e.path().is_dir()) {
        for log in std::fs::read_dir(run.path()).expect("run logs").flatten() {
            let text = std::fs::read_to_string(log.path()).unwrap_or_default();
            for line in text.lines().filter(|l| l.contains("supervisor gone")) {
                let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
                    continue;
                };
                let fields = &v["fields"];
                if let (Some(service), Some(us)) = (
                    fields["service"].as_str(),
                    fields["after_death_us"].as_u64(),
                ) {
                    found.push((service.to_string(), us));
                }
            }
        }
    }
    found.sort();
    found
}

/// `kill -9` of the supervisor in steady contact (teleop-deadman, lockstep):
/// every service notices, goes safe by its own rule and leaves within
/// [`ORPHAN_BOUND`]; the recording shows the ramp to gravity-only, the slave
/// holding, and ends finished and gap-free.
#[test]
fn a_killed_supervisor_leaves_orphans_that_ramp_to_gravity_hold_and_exit_within_the_bound() {
    let sys = support::shipped_system("sup-kill", |s| s);
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_recorded(&sys, &[]);
    let st = sys.wait_status("5 s of contact", |st| {
        sim_tick(st) >= 5000 && st["system"]["state"] == "engaged"
    });
    let pids: Vec<(String, u64)> = support::services(&st)
        .iter()
        .filter_map(|s| Some((s["name"].as_str()?.to_string(), s["pid"].as_u64()?)))
        .collect();
    assert!(pids.len() >= 6, "every service has a pid: {st:#}");
    let killed = Instant::now();
    signal("the supervisor", u64::from(up.id()), libc::SIGKILL);
    let status = up.wait().expect("reap the supervisor");
    assert_eq!(status.code(), None, "killed by a signal");

    // Each service's exit (wall time), polled every 5 ms.
    let mut left = pids.clone();
    let mut gone = Vec::new();
    while !left.is_empty() && killed.elapsed() < ORPHAN_BOUND + Duration::from_secs(3) {
        left.retain(|(name, pid)| {
            let alive = running(*pid);
            if !alive {
                gone.push((name.clone(), killed.elapsed()));
            }
            alive
        });
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        left.is_empty(),
        "still running after {:?}: {left:?}",
        killed.elapsed()
    );
    let last_gone = gone.iter().map(|g| g.1).max().expect("services");
    let exits: Vec<String> = gone
        .iter()
        .map(|(n, t)| format!("{n} {:.0} ms", t.as_secs_f64() * 1e3))
        .collect();
    assert!(
        last_gone <= ORPHAN_BOUND,
        "the last service left {last_gone:?} after the supervisor's death (bound {ORPHAN_BOUND:?}): {exits:?}"
    );
    let logger_gone = gone.iter().find(|g| g.0 == "logger").expect("the logger").1;
    assert_eq!(
        logger_gone, last_gone,
        "the recorder leaves last: {exits:?}"
    );

    // Every service noticed the death itself.
    let noticed = notices(&sys);
    for (name, _) in &pids {
        assert!(
            noticed.iter().any(|(n, _)| n == name),
            "{name} logged its notice of the death: {noticed:?}"
        );
    }

    // The file is finished, and gap-free on the loop's channels to its end.
    let bytes = std::fs::read(&record).expect("recording");
    assert!(
        matches!(mcap::read::Summary::read(&bytes), Ok(Some(_))),
        "the recording was finished (summary written)"
    );
    let topics = read_topics(&record);
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    let torques: Vec<MasterTorque> = samples(&topics, "/master/freflex/torque");
    let states: Vec<MasterState> = samples(&topics, "/master/freflex/state");
    let slave: Vec<SlaveState> = samples(&topics, "/slave/merlin/state");
    let seqs_contiguous = |seqs: Vec<u64>| seqs.windows(2).all(|w| w[1] == w[0] + 1);
    assert!(
        seqs_contiguous(truth.iter().map(|s| s.header.seq).collect()),
        "sim/truth without a gap"
    );
    assert!(
        seqs_contiguous(torques.iter().map(|s| s.header.seq).collect()),
        "torque without a gap"
    );
    assert!(
        seqs_contiguous(slave.iter().map(|s| s.header.seq).collect()),
        "slave state without a gap"
    );

    // The orphans' own judgement, in simulated time: the first steps that saw
    // the system in fault (the run has no other fault).
    let fault_hold = MasterTorqueStatus::FAULT_HOLD.bits();
    let from = torques
        .iter()
        .position(|m| m.status & fault_hold != 0)
        .expect("force reflection stepped as in a fault");
    let ramp_t = torques[from].header.t();
    let held_t = slave
        .iter()
        .find(|s| s.status & SlaveStatus::SYSTEM_FAULT.bits() != 0)
        .expect("the slave saw the system in fault")
        .header
        .t();
    let master_t = states
        .iter()
        .rev()
        .take_while(|s| s.status & reflex_msgs::MasterState::STATUS_SYSTEM_ENGAGED == 0)
        .last()
        .expect("master-rt saw the system not engaged")
        .header
        .t();
    let detected_t = ramp_t.min(held_t).min(master_t);
    assert!(
        detected_t >= 5.0,
        "no fault before the kill: {detected_t} s"
    );
    let before = &torques[from - 1];
    assert!(
        before.reflection_scale == 1.0 && norm7(&before.task) > 0.05,
        "reflecting the contact at the kill: scale {}, |τ_task| {:.3} N·m",
        before.reflection_scale,
        norm7(&before.task)
    );

    // Reflection ramps out (never a step beyond the rate limit), gravity
    // compensation stays to the last torque command.
    assert_torque_rate_limited(&torques, "supervisor kill");
    let after = &torques[from..];
    assert!(
        after
            .windows(2)
            .all(|w| w[1].reflection_scale <= w[0].reflection_scale),
        "the reflection scale only falls"
    );
    let out = after
        .iter()
        .find(|m| m.reflection_scale == 0.0)
        .expect("reflection ramped out");
    let ramp_s = out.header.t() - ramp_t;
    assert!(
        ramp_s <= REFLECT_RAMP_S + 2.0 * DT,
        "ramped out in {ramp_s:.3} s (reflect_ramp_s {REFLECT_RAMP_S})"
    );
    for m in after {
        assert!(
            norm7(&m.gravity) > 1.0 && norm7(&m.tau) > 0.5 * norm7(&m.gravity),
            "gravity compensation kept at t = {:.3} s: |τ| {:.3}, |τ_g| {:.3} N·m",
            m.header.t(),
            norm7(&m.tau),
            norm7(&m.gravity)
        );
    }
    let last = after.last().expect("torques after the notice");
    let recorded_after_s = last.header.t() - ramp_t;
    // How much of the grace the world stepped before the wall-time stop
    // depends on the machine (lockstep at < 0.33× real time is cut short):
    // printed, and asserted only to cover the ramp.
    assert!(
        norm7(&last.task) == 0.0 && recorded_after_s >= ramp_s,
        "gravity-only at the end, recorded {recorded_after_s:.3} s past the notice: |τ_task| {}",
        norm7(&last.task)
    );
    let off_gravity = diff7(&last.tau, &last.gravity);
    assert!(
        off_gravity < 0.05 * norm7(&last.gravity),
        "the last torque is gravity compensation: |τ − τ_g| {off_gravity:.4} N·m"
    );

    // The world stepped through the grace; the slave held.
    let truth_end = truth.last().expect("truth").header.t();
    assert!(
        truth_end - detected_t >= ramp_s,
        "the sim stepped through the ramp: {:.3} s after the notice (grace {} s)",
        truth_end - detected_t,
        ORPHAN_GRACE_NS as f64 * 1e-9
    );
    // From the first sample at the notice (within half a tick) on.
    let hold_mm = mrf_motion_mm(&truth, ((detected_t - DT / 2.0) * 1e9) as u64, u64::MAX);
    assert!(
        hold_mm < 1.0,
        "the slave moved {hold_mm:.3} mm after the notice"
    );

    // Each service's fault is in /system/events, with its reason.
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    for service in ["sim", "merlin-link", "master-rt", "force-reflection"] {
        assert!(
            events.iter().any(|e| e.kind == "service_fault"
                && e.source == service
                && e.reason.starts_with("supervisor gone")),
            "{service}: its notice recorded: {events:#?}"
        );
    }

    let notices: Vec<String> = noticed
        .iter()
        .map(|(n, us)| format!("{n} {us} µs"))
        .collect();
    println!("kill -9 supervisor: noticed after {}", notices.join(", "));
    println!(
        "  simulated: fault seen at {:.3} s (slave {:.3}, master-rt {:.3}, force-reflection {:.3}); \
         reflection {:.3} N·m ramped out in {:.3} s; gravity-only kept {:.3} s to the last torque \
         (|τ − τ_g| {off_gravity:.4} N·m of |τ_g| {:.3}); world stepped {:.3} s; slave moved {hold_mm:.3} mm",
        detected_t,
        held_t,
        master_t,
        ramp_t,
        norm7(&before.task),
        ramp_s,
        recorded_after_s - ramp_s,
        norm7(&last.gravity),
        truth_end - detected_t
    );
    println!(
        "  wall: every service gone {:.0} ms after the kill (bound {} ms): {}",
        last_gone.as_secs_f64() * 1e3,
        ORPHAN_BOUND.as_millis(),
        exits.join(", ")
    );
}
