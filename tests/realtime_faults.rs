//! A realtime device service that stops its beat: `SIGSTOP` of jr3-reader
//! (the JR3 sensor's reader) during steady contact of teleop-deadman in
//! realtime, since a hang is about wall time. The test measures and asserts:
//! - detection: the supervisor's heartbeat or trigger watchdog blames
//!   jr3-reader within [`TRIP_BOUND`] of the stop (wall time), and the
//!   system is in fault;
//! - `SIGCONT` does not clear the fault;
//! - the slave holds (its wrench goes stale): MRF motion from the stop until
//!   the reset < 1 mm; no master joint torque step beyond the rate limit
//!   over the stamps' interval (exact, as in lockstep), no Merlin joint or
//!   FreFlex motor torque beyond its limits;
//! - `/system/events` records the fault, and after `reflex reset` (deadman
//!   released) and the fresh press the system engages again.

use std::time::{Duration, Instant};

use reflex_logger::decoded::{MasterTorque, SimTruth};
use reflex_logger::events::SystemEvent;
use reflex_runtime::clock::monotonic_ns;

use crate::support::faults::{
    assert_within_the_arms_limits, first_counted_attempt, first_fault_then_engaged_again,
    mrf_motion_mm, realtime_contact_or_own_fault, reset_and_run_to_the_end, signal, spawn_recorded,
};
use crate::support::recorded::{read_topics, samples};
use crate::support::teleop::assert_torque_rate_limited;
use crate::support::{self, TempSystem};

/// From SIGSTOP until the watchdog blames the service: its trigger bound
/// (0.5 s in config/system.toml; the heartbeat bound is 1 s) plus a loaded
/// machine's late wake-ups and the status poll.
const TRIP_BOUND: Duration = Duration::from_millis(1500);
/// Realtime runs on a shared machine may fault on their own before the stop
/// (then the attempt does not count).
const ATTEMPTS: usize = 3;

/// What one hang measured.
struct Trip {
    detection: Duration,
    reason: String,
    hold_mm: f64,
    step_ratio: f64,
}

fn jr3_reader_fault(st: &serde_json::Value) -> Option<String> {
    support::service(st, "jr3-reader")["last_fault"]
        .as_str()
        .filter(|f| f.contains("late"))
        .map(str::to_owned)
}

/// One realtime run with jr3-reader stopped in contact; `Err` when the run
/// faulted on its own before the stop.
fn hang_the_jr3_reader(attempt: usize) -> Result<Trip, String> {
    let sys: TempSystem = support::shipped_system(&format!("rt-hang{attempt}"), |s| s);
    // Alone on the machine: a realtime run beside another system would only
    // measure the load.
    let _turn = support::lockstep_system_turn();
    let (mut up, record) = spawn_recorded(&sys, &["--realtime"]);
    let st = realtime_contact_or_own_fault(&sys, &mut up)?;
    let pid = support::service(&st, "jr3-reader")["pid"]
        .as_u64()
        .unwrap_or_else(|| panic!("jr3-reader pid: {st:#}"));
    let stopped_ns = monotonic_ns();
    let stopped_at = Instant::now();
    signal("jr3-reader", pid, libc::SIGSTOP);
    let st = sys.wait_status("jr3-reader's watchdog", |st| jr3_reader_fault(st).is_some());
    let detection = stopped_at.elapsed();
    let reason = jr3_reader_fault(&st).unwrap_or_default();
    assert_eq!(st["system"]["state"], "fault", "{st:#}");

    // Alive again, the service does not clear the latched fault.
    signal("jr3-reader", pid, libc::SIGCONT);
    std::thread::sleep(Duration::from_millis(300));
    let st = sys.status().expect("status");
    assert_eq!(
        st["system"]["state"], "fault",
        "SIGCONT left the fault: {st:#}"
    );

    let reset_ns = reset_and_run_to_the_end(&sys, &mut up, "the jr3-reader hang");

    let topics = read_topics(&record);
    let torques: Vec<MasterTorque> = samples(&topics, "/master/freflex/torque");
    let step_ratio = assert_torque_rate_limited(&torques, "jr3-reader hang").ratio;
    assert_within_the_arms_limits("jr3-reader hang", &topics);
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    let hold_mm = mrf_motion_mm(&truth, stopped_ns, reset_ns);
    assert!(hold_mm < 1.0, "the slave moved {hold_mm:.3} mm while held");
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    first_fault_then_engaged_again("jr3-reader hang", &events);
    Ok(Trip {
        detection,
        reason,
        hold_mm,
        step_ratio,
    })
}

#[test]
fn a_hung_device_service_in_realtime_trips_its_watchdog_the_slave_holds_and_sigcont_does_not_clear_it()
 {
    let trip = first_counted_attempt(ATTEMPTS, hang_the_jr3_reader);
    assert!(
        trip.detection <= TRIP_BOUND,
        "jr3-reader blamed {:?} after SIGSTOP (bound {TRIP_BOUND:?}): {}",
        trip.detection,
        trip.reason
    );
    println!(
        "SIGSTOP jr3-reader (realtime): blamed in {:.1} ms (status poll; bound {} ms): {}; slave moved {:.3} mm until the reset; largest torque step {:.4}× the rate limit",
        trip.detection.as_secs_f64() * 1e3,
        TRIP_BOUND.as_millis(),
        trip.reason,
        trip.hold_mm,
        trip.step_ratio
    );
}
