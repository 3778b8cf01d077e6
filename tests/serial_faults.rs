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
//!   at once). The sim never reopens a port it closed (services/sim
//!   `service.rs`: the pty and its link are gone; `SlaveWorld::port_reopened`
//!   has no caller), so `close_port` comes last and the link stays down.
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
//! After `close_port` the slave holds to the end of the run, and since
//! merlin-link reports its link fault for as long as the link is not alive,
//! the reset of that cycle is refused and the press never engages (no
//! reflection comes back on a dead slave).

use std::time::{Duration, Instant};

use crate::support::recorded::{Topics, norm3, read_topics, samples};
use crate::support::teleop::{DT, assert_torque_rate_limited, scenario_text, sub, write_scenario};
use crate::support::{self, TempSystem};
use reflex_logger::decoded::{MasterTorque, SimTruth, SlaveState};
use reflex_logger::events::SystemEvent;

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

/// One fault of the run.
struct Case {
    kind: &'static str,
    /// The `[[world.faults]]` keys after `kind`.
    keys: &'static str,
    at_s: f64,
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
    /// The link faults with a reason holding this text; `recovers`: after
    /// the reset and a fresh press the system engages and the slave follows.
    LinkFault {
        reason: &'static str,
        recovers: bool,
    },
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
            bound: 12,
            outcome: Outcome::Counted { seq: false },
        },
        // The next 5 servo bytes: the frame in flight is truncated (and
        // merged with the next one when the drop spans a delimiter pair).
        Case {
            kind: "drop_tx",
            keys: "bytes = 5",
            at_s: absorbed(1),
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
            bound: 62,
            outcome: Outcome::LinkFault {
                reason: "no valid JointState",
                recovers: true,
            },
        },
        // The servo's command timeout (> 20 ms after its last JointTargets,
        // at most a link cycle and its line time before the injection),
        // then the Fault frame's 1.6 ms and the host's next link cycle.
        Case {
            kind: "drop_rx",
            keys: "bytes = 264",
            at_s: cycle(1),
            bound: 34,
            outcome: Outcome::LinkFault {
                reason: "command timeout",
                recovers: true,
            },
        },
        // The host's next link cycle reads a hung-up port.
        Case {
            kind: "close_port",
            keys: "",
            at_s: cycle(2),
            bound: 5,
            outcome: Outcome::LinkFault {
                reason: "serial port failed",
                recovers: false,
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
    FIRST_LINK_FAULT_S + link_faults(cases).count() as f64 * CYCLE_S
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
    for _ in link_faults(cases) {
        ops += &segment(1.0, 0.0, false); // released: the hand goes back up
        ops += &segment(PRESS_AFTER_S - RELEASE_AFTER_S - 1.0, 0.0, false);
        ops += &segment(0.4, 0.0, true); // pressed at rest: engage
        ops += &segment(1.0, -0.04, true); // push onto the wall again
        ops += &segment(
            CYCLE_S - (PRESS_AFTER_S - RELEASE_AFTER_S) - 1.4,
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
    }
    format!("{head}{ops}{tail}{faults}")
}

fn sim_tick(st: &serde_json::Value) -> u64 {
    support::service(st, "sim")["cycles"].as_u64().unwrap_or(0)
}

fn t_of(e: &SystemEvent) -> f64 {
    e.stamp.sec as f64 + e.stamp.nanosec as f64 * 1e-9
}

fn tick_of(t_s: f64) -> u64 {
    (t_s / DT).round() as u64
}

/// What the test saw of a reset it asked for in a link fault's release.
struct ResetSeen {
    ok: bool,
    /// Sim tick when it answered.
    tick: u64,
    text: String,
}

/// Runs the scenario, resetting in each link fault's release.
fn run(sys: &TempSystem, cases: &[Case]) -> (Topics, Vec<ResetSeen>) {
    let path = write_scenario(sys, "serial-faults", &scenario(cases));
    let record = sys.dir.join("serial-faults.mcap");
    let _turn = support::lockstep_system_turn();
    let started = Instant::now();
    let mut up = support::recorded::spawn_up(sys, Some(&path), Some(&record), &[]);
    let log_text = || support::recorded::up_log(sys);
    let mut resets = Vec::new();
    for c in link_faults(cases) {
        let release = tick_of(c.at_s + RELEASE_AFTER_S);
        let press = tick_of(c.at_s + PRESS_AFTER_S);
        let st = sys.wait_status(&format!("{}: the release", c.kind), |st| {
            sim_tick(st) >= release + 200
        });
        assert_eq!(
            st["system"]["state"], "fault",
            "{}: the link fault latched a system fault: {st:#}",
            c.kind
        );
        // A reset is refused while the fault condition persists (merlin-link
        // reports a link fault while nothing answers on the port, and for
        // 250 ms of wall time after its last report).
        let mut first_refusal = None;
        let (out, tick) = loop {
            let out = sys.reflex(&["reset"]);
            let tick = sys.status().map_or(0, |st| sim_tick(&st));
            if out.status.success() || tick + 100 >= press {
                break (out, tick);
            }
            first_refusal.get_or_insert_with(|| String::from_utf8_lossy(&out.stderr).into_owned());
            std::thread::sleep(Duration::from_millis(100));
        };
        let last = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        resets.push(ResetSeen {
            ok: out.status.success() && tick < press,
            tick,
            // What refused it first (later ones may be past the release).
            text: first_refusal.unwrap_or(last),
        });
    }
    let code = support::recorded::wait_up(&mut up);
    assert_eq!(code, Some(1), "faults were latched: {}", log_text());
    eprintln!(
        "serial faults: {} s of simulated time in {:.1} s of wall time",
        end_s(cases),
        started.elapsed().as_secs_f64()
    );
    (read_topics(&record), resets)
}

/// Mean true contact force along z over ticks `from..to`, N.
fn mean_fz(truth: &[SimTruth], from: u64, to: u64) -> f64 {
    let w: Vec<f64> = truth
        .iter()
        .filter(|s| (from..to).contains(&s.header.tick))
        .map(|s| s.contact_wrench_crf.force[2])
        .collect();
    assert!(!w.is_empty(), "no truth in ticks {from}..{to}");
    w.iter().sum::<f64>() / w.len() as f64
}

/// The system's fault events stamped in `[t0, t1)` (simulated time).
fn faults_between(events: &[SystemEvent], t0: f64, t1: f64) -> Vec<&SystemEvent> {
    events
        .iter()
        .filter(|e| e.kind == "fault" && (t0..t1).contains(&t_of(e)))
        .collect()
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
    let merlin = {
        let path = reflex_test_kit::repo::path("config/arms/merlin.toml");
        let text = std::fs::read_to_string(&path).expect("arm file");
        reflex_kinematics::ArmSpec::from_toml_str(&text, &path.display().to_string()).expect("arm")
    };
    for s in &truth {
        for (j, (q, l)) in s.merlin_q.iter().zip(merlin.chain.limits()).enumerate() {
            assert!(
                (l.min - 1e-9..=l.max + 1e-9).contains(q),
                "Merlin joint {} at {:.2}° (limits {:.1}..{:.1}°) at t = {:.3} s",
                j + 1,
                q.to_degrees(),
                l.min.to_degrees(),
                l.max.to_degrees(),
                s.header.t()
            );
        }
    }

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
            Outcome::LinkFault { reason, recovers } => {
                let release = tick_of(c.at_s + RELEASE_AFTER_S);
                let press = tick_of(c.at_s + PRESS_AFTER_S);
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
                // hand lets go), or to the end of the run for a dead link.
                let hold_to = if recovers {
                    release
                } else {
                    tick_of(end_s(&cases))
                };
                let moved = moved_mm(detected, hold_to.min(truth.last().unwrap().header.tick));
                assert!(
                    moved < 1.0,
                    "{k}: the slave moved {moved:.3} mm after detection"
                );
                let reset = resets.next().expect("a reset per link fault");
                let p0 = press as f64 * DT - 1e-6;
                let next = c.at_s + CYCLE_S - 0.2;
                let engaged_again = events.iter().any(|e| {
                    e.kind == "state" && e.state == "engaged" && (p0..next).contains(&t_of(e))
                });
                let recovery = if recovers {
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
                    format!("reset, engaged at the press, contact again at {fz:.2} N")
                } else {
                    // The port stays closed: the link stays down to the end.
                    assert!(
                        states
                            .iter()
                            .filter(|s| s.header.tick >= detected)
                            .all(|s| s.status & LINK_DOWN != 0),
                        "{k}: the link came back"
                    );
                    // The fault is a lasting condition while the link is
                    // down: the reset is refused naming it, nothing engages
                    // and no reflection comes back.
                    let reflected = torques
                        .iter()
                        .filter(|t| t.header.tick >= press)
                        .map(|t| t.reflection_scale)
                        .fold(0.0, f64::max);
                    assert!(
                        !reset.ok && reset.text.contains("Merlin"),
                        "{k}: a reset with the link down is refused naming it: {}",
                        reset.text
                    );
                    assert!(!engaged_again, "{k}: engaged with the link down");
                    assert!(
                        reflected == 0.0,
                        "{k}: reflection {reflected} on a dead slave"
                    );
                    let end = truth.last().expect("truth").header.tick;
                    format!(
                        "no recovery (the sim does not reopen the port): link down to the end; \
                         reset {} at sim tick {}, system {} after the press, reflection scale \
                         up to {reflected:.3} after it, contact {:.2} N at the end",
                        if reset.ok { "accepted" } else { "refused" },
                        reset.tick,
                        if engaged_again {
                            "ENGAGED"
                        } else {
                            "not engaged"
                        },
                        mean_fz(end - 300, end),
                    )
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

/// An absorbed fault: no link fault, no system fault, the contact force at
/// its level (mean over the 300 ms after within 5 % of the 300 ms before).
fn absorbed(
    k: &str,
    c: &Case,
    states: &[SlaveState],
    truth: &[SimTruth],
    events: &[SystemEvent],
) -> (String, String) {
    let at = tick_of(c.at_s);
    let window = at..at + tick_of(ABSORBED_EVERY_S);
    assert!(
        states
            .iter()
            .filter(|s| window.contains(&s.header.tick))
            .all(|s| s.status & (LINK_DOWN | LINK_FAULT) == 0),
        "{k}: the link faulted"
    );
    let faults = faults_between(events, c.at_s - 1e-6, c.at_s + ABSORBED_EVERY_S);
    assert!(faults.is_empty(), "{k}: a system fault: {faults:#?}");
    let before = mean_fz(truth, at - 300, at);
    let after = mean_fz(truth, at, at + 300);
    assert!(
        (after - before).abs() <= 0.05 * before,
        "{k}: contact force {before:.3} N before, {after:.3} N after"
    );
    (
        "no fault, link up".into(),
        format!("contact Fz {before:.3} N before, {after:.3} N after"),
    )
}
