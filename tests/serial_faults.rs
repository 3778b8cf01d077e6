//! Serial-link faults on the full teleoperation loop (the existing
//! `[[world.faults]]` kinds during steady contact in teleop-wall), one
//! lockstep run of teleop-wall edited so that the contact lasts:
//!
//! - three small faults the link absorbs, 0.5 s apart in one stretch of
//!   steady contact: `garbage` (16 bytes onto the servo's output),
//!   `drop_tx` (5 servo → host bytes: a truncated `JointState`, the
//!   "truncated frame" of the issue) and `drop_rx` (5 host → servo bytes: a
//!   truncated `JointTargets`). Each costs a frame at most; errors are
//!   counted, nothing faults (docs/merlin-link.md §8), the contact goes on;
//! - three faults that fault the link, each in a contact cycle of its own
//!   (fault, release, `reflex reset`, fresh press, push again, as in
//!   tests/jr3_faults.rs): `drop_tx` of 640 bytes (≈ 60 ms of streamed
//!   servo output: the host's 50 ms `JointState` timeout; once the servo
//!   faults on the host's silence it sends only heartbeats, so a longer drop
//!   would keep the port silent for seconds and, rightly, the reset refused
//!   while nothing answers), `drop_rx` of 264
//!   bytes (8 `JointTargets`, 32 ms: the servo's 20 ms command timeout,
//!   reported by its `Fault` frame) and `close_port` (the host's read fails
//!   at once), answered by a `reopen_port` 2.95 s later: the sim opens a new
//!   pty at the same link, merlin-link (which tries its device every 100 ms)
//!   opens it and hears the servo again. That cycle's press comes later,
//!   so that a reset can be asked for on either side of the reopen.
//!
//! For each case, from the recording: detection (the host's counters in
//! `/slave/merlin/state`, or its LINK_FAULT bit and the fault in
//! `/system/events` with a reason naming the Merlin link) within a bound,
//! measured and printed; for an absorbed fault the contact force stays at
//! its level, for a link fault the slave MRF moves < 1 mm after detection;
//! recovery after the reset where the link can recover. For the whole run:
//! no Merlin joint outside its limits, no master torque step beyond its rate
//! limit, `/sim/truth` without a gap.
//!
//! While the port is closed the slave holds and, since merlin-link reports
//! its link fault for as long as nothing answers on the port, a reset is
//! refused naming the link; after the reopen the servo answers, the reset
//! is accepted, the fresh press engages and the contact force comes back.

use crate::support;
use crate::support::faults::{assert_merlin_within_its_limits, sim_tick};
use crate::support::recorded::{norm3, samples};
use crate::support::teleop::{DT, assert_torque_rate_limited, scenario_text, sub};
use reflex_logger::decoded::{MasterTorque, SimTruth, SlaveState};
use reflex_logger::events::SystemEvent;

mod checks;
mod session;

use checks::{absorbed, faults_between, mean_fz, reopened};
use session::run;

/// `SlaveStatus::LINK_DOWN | LINK_FAULT` (the recorded word).
const LINK_DOWN: u32 = 1 << 4;
const LINK_FAULT: u32 = 1 << 12;
/// Wire bytes of a `JointState` (docs/merlin-link.md §4).
const JOINT_STATE_BYTES: u64 = 41;
/// Windows compared for the servo's output, ticks (50 link cycles).
const TX_WINDOW: u64 = 200;

/// The absorbed faults: steady contact from the push on; one every 0.5 s.
const FIRST_FAULT_S: f64 = 6.0;
const ABSORBED_EVERY_S: f64 = 0.5;
/// The first link fault, and one contact cycle per link fault after it.
const FIRST_LINK_FAULT_S: f64 = 8.0;
const CYCLE_S: f64 = 6.5;
/// After a link fault: the deadman is released, the hand returns to the
/// start offset, presses again at rest and pushes down again.
const RELEASE_AFTER_S: f64 = 0.6;
const PRESS_AFTER_S: f64 = 3.5;

/// The port closed: the sim reopens it this long after (between two of
/// merlin-link's attempts, 100 ms apart from its failure: which attempt
/// opens it does not depend on the two processes' race within a link cycle).
const REOPEN_AFTER_S: f64 = 2.95;
/// That cycle's press: late enough for a reset to be refused before the
/// reopen and accepted after it (wall time runs 2–5× slower than the world).
const REOPEN_PRESS_AFTER_S: f64 = 6.5;
/// From the reopen until the servo streams to the host again, ticks: the
/// next attempt (≤ 100 ms), the servo's idle heartbeat (≤ 100 ms), the
/// handshake's frames.
const REOPEN_BOUND: u64 = 250;

/// One fault of the run.
struct Case {
    kind: &'static str,
    /// The `[[world.faults]]` keys after `kind`.
    keys: &'static str,
    at_s: f64,
    /// A `reopen_port` this long after (a `close_port` only).
    reopen_after_s: Option<f64>,
    /// The fresh press after a link fault, s after the injection.
    press_after_s: f64,
    /// Most ticks from the injection to the detection.
    bound: u64,
    outcome: Outcome,
}

#[derive(Clone, Copy, PartialEq)]
enum Outcome {
    /// Frames lost and counted by the host's decoder (crc/framing; with
    /// `seq`, a gap in the servo's sequence too); no fault.
    Counted { seq: bool },
    /// One `JointTargets` lost: the servo's decoder counts it (not
    /// recorded) and sends no reply, so the host sees one `JointState`
    /// fewer (41 bytes fewer in `sim/truth.servo_tx_bytes`), no counter
    /// and no fault.
    ReplyMissing,
    /// The link faults with a reason holding this text; after the reset
    /// and a fresh press the system engages and the slave follows.
    LinkFault { reason: &'static str },
}

impl Case {
    /// The contact cycle of a link fault: a later press lengthens it.
    fn cycle_s(&self) -> f64 {
        CYCLE_S + self.press_after_s - PRESS_AFTER_S
    }
}

fn cases() -> Vec<Case> {
    let absorbed = |i: usize| FIRST_FAULT_S + i as f64 * ABSORBED_EVERY_S;
    let cycle = |i: usize| FIRST_LINK_FAULT_S + i as f64 * CYCLE_S;
    vec![
        // 16 bytes queued behind whole frames: 1.4 ms of line time plus
        // the frame in flight, read on the host's next link cycle.
        Case {
            kind: "garbage",
            keys: "bytes = 16",
            at_s: absorbed(0),
            reopen_after_s: None,
            press_after_s: PRESS_AFTER_S,
            bound: 12,
            outcome: Outcome::Counted { seq: false },
        },
        // The next 5 servo bytes: the frame in flight is truncated (and
        // merged with the next one when the drop spans a delimiter pair).
        Case {
            kind: "drop_tx",
            keys: "bytes = 5",
            at_s: absorbed(1),
            reopen_after_s: None,
            press_after_s: PRESS_AFTER_S,
            bound: 12,
            outcome: Outcome::Counted { seq: true },
        },
        // The next host frame loses its first 5 bytes: the reply it would
        // have had is missing from the servo's line within about two link
        // cycles (the frame's line time, a servo tick, the reply's).
        Case {
            kind: "drop_rx",
            keys: "bytes = 5",
            at_s: absorbed(2),
            reopen_after_s: None,
            press_after_s: PRESS_AFTER_S,
            bound: 12,
            outcome: Outcome::ReplyMissing,
        },
        // The last good JointState is at most one link cycle and its line
        // time old at the injection; the timeout (> 50 ms) is checked once
        // per link cycle (4 ms).
        Case {
            kind: "drop_tx",
            keys: "bytes = 640",
            at_s: cycle(0),
            reopen_after_s: None,
            press_after_s: PRESS_AFTER_S,
            bound: 62,
            outcome: Outcome::LinkFault {
                reason: "no valid JointState",
            },
        },
        // The servo's command timeout (> 20 ms after its last JointTargets,
        // at most a link cycle and its line time before the injection),
        // then the Fault frame's 1.6 ms and the host's next link cycle.
        Case {
            kind: "drop_rx",
            keys: "bytes = 264",
            at_s: cycle(1),
            reopen_after_s: None,
            press_after_s: PRESS_AFTER_S,
            bound: 34,
            outcome: Outcome::LinkFault {
                reason: "command timeout",
            },
        },
        // The host's next link cycle reads a hung-up port; the sim opens
        // a new one later, the host takes it back.
        Case {
            kind: "close_port",
            keys: "",
            at_s: cycle(2),
            reopen_after_s: Some(REOPEN_AFTER_S),
            press_after_s: REOPEN_PRESS_AFTER_S,
            bound: 5,
            outcome: Outcome::LinkFault {
                reason: "serial port failed",
            },
        },
    ]
}

fn link_faults(cases: &[Case]) -> impl Iterator<Item = &Case> {
    cases
        .iter()
        .filter(|c| matches!(c.outcome, Outcome::LinkFault { .. }))
}

fn end_s(cases: &[Case]) -> f64 {
    link_faults(cases)
        .last()
        .map_or(FIRST_LINK_FAULT_S, |c| c.at_s + c.cycle_s())
}

/// teleop-wall held in contact through the absorbed faults, then one
/// contact cycle per link fault, and the faults.
fn scenario(cases: &[Case]) -> String {
    let shipped = scenario_text("teleop-wall");
    let head = &shipped[..shipped.find("[[operator.segment]]").expect("segments")];
    let tail = &shipped[shipped.find("[control.slave]").expect("[control.slave]")..];
    let end = end_s(cases);
    let head = head.replacen("duration_s = 12.0", &format!("duration_s = {end:?}"), 1);
    assert!(head.contains(&format!("duration_s = {end:?}")));
    let segment = |d: f64, z: f64, deadman: bool| {
        format!(
            "[[operator.segment]]\nduration_s = {d:?}\nhand_offset_m = [0.0, 0.0, {z:?}]\ngrasp = true\n\
             deadman = {deadman}\nindex = false\nreflect = true\n\n"
        )
    };
    // As shipped up to steady contact: grasp, press at rest, push 4 cm.
    let mut ops = segment(0.5, 0.0, false) + &segment(1.0, 0.0, true) + &segment(2.0, -0.04, true);
    ops += &segment(FIRST_LINK_FAULT_S + RELEASE_AFTER_S - 3.5, -0.04, true);
    for c in link_faults(cases) {
        ops += &segment(1.0, 0.0, false); // released: the hand goes back up
        ops += &segment(c.press_after_s - RELEASE_AFTER_S - 1.0, 0.0, false);
        ops += &segment(0.4, 0.0, true); // pressed at rest: engage
        ops += &segment(1.0, -0.04, true); // push onto the wall again
        ops += &segment(
            c.cycle_s() - (c.press_after_s - RELEASE_AFTER_S) - 1.4,
            -0.04,
            true,
        );
    }
    let mut faults = String::new();
    for c in cases {
        faults += &format!(
            "\n[[world.faults]]\nat_s = {:?}\nkind = \"{}\"\n{}\n",
            c.at_s, c.kind, c.keys
        );
        if let Some(r) = c.reopen_after_s {
            faults += &format!(
                "\n[[world.faults]]\nat_s = {:?}\nkind = \"reopen_port\"\n",
                c.at_s + r
            );
        }
    }
    format!("{head}{ops}{tail}{faults}")
}

fn t_of(e: &SystemEvent) -> f64 {
    e.stamp.sec as f64 + e.stamp.nanosec as f64 * 1e-9
}

fn tick_of(t_s: f64) -> u64 {
    (t_s / DT).round() as u64
}

fn errors(s: &SlaveState) -> u32 {
    s.crc_errors + s.framing_errors
}

#[test]
fn serial_link_faults_in_contact_are_counted_or_fault_the_link_the_slave_holds_and_reset_recovers()
{
    let sys = support::shipped_system("serf", |s| s);
    let cases = cases();
    let (topics, resets) = run(&sys, &cases);

    let states: Vec<SlaveState> = samples(&topics, "/slave/merlin/state");
    let torques: Vec<MasterTorque> = samples(&topics, "/master/freflex/torque");
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");

    // The whole run: the recording holds every sim/truth sample, no master
    // torque step beyond its rate limit, no Merlin joint beyond its limits.
    assert!(
        truth
            .windows(2)
            .all(|w| w[1].header.seq == w[0].header.seq + 1
                && w[1].header.tick == w[0].header.tick + 1),
        "sim/truth has a gap"
    );
    assert!(
        truth
            .last()
            .is_some_and(|s| s.header.tick + 2 >= tick_of(end_s(&cases))),
        "sim/truth ends early at tick {:?}",
        truth.last().map(|s| s.header.tick)
    );
    assert_torque_rate_limited(&torques, "serial faults");
    assert_merlin_within_its_limits("serial faults", &truth);

    let truth_at = |tick: u64| {
        truth
            .iter()
            .find(|s| s.header.tick == tick)
            .unwrap_or_else(|| panic!("no truth of tick {tick}"))
    };
    let state_before = |tick: u64| {
        states
            .iter()
            .rev()
            .find(|s| s.header.tick < tick)
            .unwrap_or_else(|| panic!("no slave state before tick {tick}"))
    };
    let mean_fz = |from: u64, to: u64| mean_fz(&truth, from, to);
    let moved_mm = |from: u64, to: u64| {
        let held = truth_at(from).mrf_pose.position;
        truth
            .iter()
            .filter(|s| (from..to).contains(&s.header.tick))
            .map(|s| norm3(sub(s.mrf_pose.position, held)) * 1e3)
            .fold(0.0, f64::max)
    };
    let faults_between = |t0: f64, t1: f64| faults_between(&events, t0, t1);

    let mut lines = Vec::new();
    let mut resets = resets.into_iter();
    for c in &cases {
        let k = format!("{} {}", c.kind, c.keys);
        let at = tick_of(c.at_s);
        // Steady contact and a clean link before the fault.
        let before_fz = mean_fz(at - 300, at);
        assert!(
            before_fz > 5.0,
            "{k}: not in contact before the fault: {before_fz:.2} N"
        );
        assert!(
            states
                .iter()
                .filter(|s| (at - 300..at).contains(&s.header.tick))
                .all(|s| s.status & (LINK_DOWN | LINK_FAULT) == 0),
            "{k}: the link was not up before the fault"
        );
        let base = state_before(at);
        match c.outcome {
            Outcome::Counted { seq } => {
                let detected = states
                    .iter()
                    .find(|s| s.header.tick >= at && errors(s) > errors(base))
                    .unwrap_or_else(|| panic!("{k}: never counted"));
                let latency = detected.header.tick - at;
                assert!(
                    latency <= c.bound,
                    "{k}: counted {latency} ms after (bound {})",
                    c.bound
                );
                let window = at..at + 400;
                let after = states
                    .iter()
                    .rev()
                    .find(|s| window.contains(&s.header.tick))
                    .expect("states after");
                let gaps = after.sequence_errors - base.sequence_errors;
                if seq {
                    assert!(gaps >= 1, "{k}: no sequence gap counted");
                } else {
                    assert_eq!(gaps, 0, "{k}: a frame was lost");
                }
                let (outcome, fz) = absorbed(&k, c, &states, &truth, &events);
                lines.push(format!(
                    "{k:<18} counted {latency:>2} ms after injection (bound {} ms): +{} crc, \
                     +{} framing, +{gaps} sequence errors; {outcome}; {fz}",
                    c.bound,
                    after.crc_errors - base.crc_errors,
                    after.framing_errors - base.framing_errors,
                ));
            }
            Outcome::ReplyMissing => {
                // The host's counters do not move: nothing damaged reached it.
                let after = state_before(at + 400);
                assert_eq!(
                    (
                        after.crc_errors,
                        after.framing_errors,
                        after.sequence_errors
                    ),
                    (base.crc_errors, base.framing_errors, base.sequence_errors),
                    "{k}: the host counted errors"
                );
                // One JointState fewer on the servo's line: the bytes it sent
                // since the injection against the same span 200 ticks (50
                // link cycles of the same pattern) earlier.
                let tx = |tick: u64| truth_at(tick).servo_tx_bytes as i64;
                let deficit = |t: u64| (tx(t - TX_WINDOW) - tx(at - TX_WINDOW)) - (tx(t) - tx(at));
                let missing = deficit(at + TX_WINDOW);
                assert!(
                    (missing - JOINT_STATE_BYTES as i64).abs() <= 12,
                    "{k}: the servo sent {missing} bytes fewer in the {TX_WINDOW} ticks after"
                );
                let detected = (at..at + TX_WINDOW)
                    .find(|&t| deficit(t) * 4 >= JOINT_STATE_BYTES as i64 * 3)
                    .expect("the deficit appears");
                let latency = detected - at;
                assert!(
                    latency <= c.bound,
                    "{k}: the reply missing {latency} ms after (bound {})",
                    c.bound
                );
                let (outcome, fz) = absorbed(&k, c, &states, &truth, &events);
                lines.push(format!(
                    "{k:<18} the servo's line {latency:>2} ms after injection (bound {} ms) ≥ ¾ of a \
                     JointState behind, {missing} bytes fewer over {TX_WINDOW} ms (a JointState is \
                     {JOINT_STATE_BYTES}); host counters unchanged; {outcome}; {fz}",
                    c.bound
                ));
            }
            Outcome::LinkFault { reason } => {
                let release = tick_of(c.at_s + RELEASE_AFTER_S);
                let press = tick_of(c.at_s + c.press_after_s);
                let detected = states
                    .iter()
                    .find(|s| s.header.tick >= at && s.status & LINK_FAULT != 0)
                    .unwrap_or_else(|| panic!("{k}: the link never faulted"))
                    .header
                    .tick;
                let latency = detected - at;
                assert!(
                    latency <= c.bound,
                    "{k}: link fault {latency} ms after (bound {})",
                    c.bound
                );
                let t0 = c.at_s - 1e-6;
                let t1 = c.at_s + RELEASE_AFTER_S;
                let fault = *faults_between(t0, t1)
                    .first()
                    .unwrap_or_else(|| panic!("{k}: no fault event: {events:#?}"));
                assert!(
                    fault.reason.contains("Merlin") && fault.reason.contains(reason),
                    "{k}: fault reason {:?}",
                    fault.reason
                );
                let fault_ms = (t_of(fault) - c.at_s) * 1e3;
                // The slave holds from the detection on: until the release
                // (the operator's own motion after it is held too, but the
                // hand lets go), or to the press while a port is closed.
                let hold_to = if c.reopen_after_s.is_some() {
                    // Faulted, then disabled after the reset: held to the press.
                    press
                } else {
                    release
                };
                let moved = moved_mm(detected, hold_to.min(truth.last().unwrap().header.tick));
                assert!(
                    moved < 1.0,
                    "{k}: the slave moved {moved:.3} mm after detection"
                );
                let reset = resets.next().expect("a reset per link fault");
                let p0 = press as f64 * DT - 1e-6;
                let next = c.at_s + c.cycle_s() - 0.2;
                let engaged_again = events.iter().any(|e| {
                    e.kind == "state" && e.state == "engaged" && (p0..next).contains(&t_of(e))
                });
                let recovery = {
                    assert!(
                        reset.ok,
                        "{k}: reset in the release (sim tick {}, press at {press}): {}",
                        reset.tick, reset.text
                    );
                    assert!(engaged_again, "{k}: not engaged again after the press");
                    // The link is up and clear after the reset, and the slave
                    // pushes onto the wall again.
                    let late = tick_of(next) - 300..tick_of(next);
                    assert!(
                        states
                            .iter()
                            .filter(|s| late.contains(&s.header.tick))
                            .all(|s| s.status & (LINK_DOWN | LINK_FAULT) == 0),
                        "{k}: the link is not clear after the reset"
                    );
                    let fz = mean_fz(late.start, late.end);
                    assert!(fz > 5.0, "{k}: not back in contact: {fz:.2} N");
                    match c.reopen_after_s {
                        Some(r) => format!(
                            "{}; reset, engaged at the press, contact again at {fz:.2} N",
                            reopened(&k, c, r, &states, &reset, press)
                        ),
                        None => format!("reset, engaged at the press, contact again at {fz:.2} N"),
                    }
                };
                lines.push(format!(
                    "{k:<18} link fault {latency:>2} ms after injection (bound {} ms), system fault \
                     {fault_ms:.1} ms (sim) after: {:?}; slave moved {moved:.3} mm after detection \
                     (before: contact {before_fz:.2} N); {recovery}",
                    c.bound, fault.reason
                ));
            }
        }
    }
    for l in &lines {
        eprintln!("{l}");
    }
}
