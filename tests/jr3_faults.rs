//! JR3 sensor faults on the full teleoperation loop (`[[world.faults]]`
//! kinds of the simulated sensor), one lockstep run of teleop-wall edited
//! into four contact cycles, one fault in steady contact in each:
//! `jr3_stuck`, `jr3_saturate`, `jr3_nan`, `jr3_silent`. The reader is given
//! `status.stuck_after_samples = 20` (the shipped jr3.toml leaves the check
//! off). For each fault, from the recording:
//! - the reader flags the wrench (SENSOR_ERROR or STALE) within the kind's
//!   bound, in samples after the injection;
//! - the master's task term ramps out from its last value at the reflection
//!   ramp (no step; the total torque never beyond its rate limit), down to
//!   zero, while the total torque stays of the gravity term's order;
//! - the slave MRF moves < 1 mm from the detection until the release;
//! - `/system/events` holds the fault with a reason naming the JR3;
//! - recovery: the reader clears the flag on the first good sample, the
//!   system fault stays latched (the task term stays out), `reflex reset`
//!   with the deadman released clears it, and the fresh press ramps the
//!   reflection back in from zero.
//!
//! merlin-link's controller treats a flagged wrench as none and holds at
//! once, without waiting for the supervisor's system fault (which comes in
//! wall time); the test prints the slave's motion with the system fault's
//! delay in simulated time.

use std::time::{Duration, Instant};

use serde::Deserialize;

use crate::support::faults::sim_tick;
use crate::support::recorded::{Topics, norm3, read_topics, samples};
use crate::support::teleop::{
    DT, REFLECT_RAMP_S, assert_torque_rate_limited, scenario_text, sub, task_norm, write_scenario,
};
use crate::support::{self, TempSystem};
use reflex_logger::decoded::{Header, MasterTorque, SimTruth, Wrench};
use reflex_logger::events::SystemEvent;

/// `status.stuck_after_samples` given to the reader: 20 samples = the
/// 20 ms of `stale_after_s` at 1 kHz, so a frozen sensor is flagged as soon
/// as a silent one; with the sensor's noise (σ ≈ 1.6–3.3 counts a channel)
/// twenty identical six-channel samples never happen by chance.
const STUCK_AFTER: u64 = 20;
/// config/jr3.toml `status.stale_after_s`, in ticks.
const STALE_AFTER_TICKS: u64 = 20;
/// `WrenchStatus::SATURATED | STALE | SENSOR_ERROR` (the recorded word).
const SATURATED: u32 = 0x01;
const STALE: u32 = 0x02;
const SENSOR_ERROR: u32 = 0x10;

/// One fault of the run: injected at `at_s` for `ticks` samples.
struct Case {
    kind: &'static str,
    /// The `[[world.faults]]` keys after `kind`.
    keys: String,
    at_s: f64,
    ticks: u64,
    /// Most samples from the injection to the first flagged wrench.
    bound: u64,
    /// A word the reader's reason holds for this kind.
    reason: &'static str,
}

/// Each contact cycle: steady contact until the fault, release, reset and
/// a fresh press, a new push onto the wall.
const CYCLE_S: f64 = 6.5;
const FIRST_FAULT_S: f64 = 6.0;
/// After the fault: the deadman is released, the hand returns to the start
/// offset, presses again at rest and pushes down again.
const RELEASE_AFTER_S: f64 = 0.6;
const PRESS_AFTER_S: f64 = 3.5;

fn cases() -> Vec<Case> {
    // Each lasts longer than the reflection ramp after its detection, so the
    // task term reaches zero by the reader's flag alone.
    let at = |i: usize| FIRST_FAULT_S + i as f64 * CYCLE_S;
    vec![
        Case {
            kind: "jr3_stuck",
            keys: "samples = 340".into(),
            at_s: at(0),
            ticks: 340,
            bound: STUCK_AFTER - 1,
            reason: "frozen",
        },
        Case {
            kind: "jr3_saturate",
            keys: "samples = 320".into(),
            at_s: at(1),
            ticks: 320,
            bound: 0,
            reason: "saturated",
        },
        Case {
            kind: "jr3_nan",
            keys: "samples = 320".into(),
            at_s: at(2),
            ticks: 320,
            bound: 0,
            reason: "beyond the count limit",
        },
        Case {
            kind: "jr3_silent",
            keys: "duration_s = 0.34".into(),
            at_s: at(3),
            ticks: 340,
            // The last measurement is one tick before the injection; the
            // sample is stale once older than stale_after_s.
            bound: STALE_AFTER_TICKS,
            reason: "stale",
        },
    ]
}

/// teleop-wall with one contact cycle per case and the faults.
fn scenario(cases: &[Case]) -> String {
    let shipped = scenario_text("teleop-wall");
    let head = &shipped[..shipped.find("[[operator.segment]]").expect("segments")];
    let tail = &shipped[shipped.find("[control.slave]").expect("[control.slave]")..];
    let end = FIRST_FAULT_S + cases.len() as f64 * CYCLE_S;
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
    ops += &segment(FIRST_FAULT_S + RELEASE_AFTER_S - 3.5, -0.04, true);
    for _ in cases {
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

/// `hw/jr3/raw` as recorded (the sample type's fields in order).
#[derive(Deserialize)]
struct Jr3Raw {
    header: Header,
    counts: [i32; 6],
    #[allow(dead_code)]
    status: u32,
}

fn t_of(e: &SystemEvent) -> f64 {
    e.stamp.sec as f64 + e.stamp.nanosec as f64 * 1e-9
}

fn tick_of(t_s: f64) -> u64 {
    (t_s / DT).round() as u64
}

/// Runs the scenario, resetting the latched fault in each release.
fn run(sys: &TempSystem, cases: &[Case]) -> Topics {
    let path = write_scenario(sys, "jr3-faults", &scenario(cases));
    let record = sys.dir.join("jr3-faults.mcap");
    let _turn = support::lockstep_system_turn();
    let started = Instant::now();
    let mut up = support::recorded::spawn_up(sys, Some(&path), Some(&record), &[]);
    let log_text = || support::recorded::up_log(sys);
    for c in cases {
        let release = tick_of(c.at_s + RELEASE_AFTER_S);
        let press = tick_of(c.at_s + PRESS_AFTER_S);
        // The fault has ended and the deadman is released.
        let st = sys.wait_status(&format!("{}: the release", c.kind), |st| {
            sim_tick(st) >= release + 200
        });
        assert_eq!(
            st["system"]["state"], "fault",
            "{}: the JR3 fault latched a system fault: {st:#}",
            c.kind
        );
        // The reader stopped reporting; its FAULT_ACTIVE lapses 250 ms (wall)
        // later, until then a reset is refused.
        let reset = loop {
            let out = sys.reflex(&["reset"]);
            let tick = sys.status().map_or(0, |st| sim_tick(&st));
            if out.status.success() || tick + 100 >= press {
                break (out, tick);
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        assert!(
            reset.0.status.success() && reset.1 < press,
            "{}: reset in the release (sim tick {}, press at {press}): {}{}",
            c.kind,
            reset.1,
            String::from_utf8_lossy(&reset.0.stdout),
            String::from_utf8_lossy(&reset.0.stderr)
        );
    }
    let code = support::recorded::wait_up(&mut up);
    assert_eq!(code, Some(1), "faults were latched: {}", log_text());
    eprintln!(
        "jr3 faults: {} s of simulated time in {:.1} s of wall time",
        FIRST_FAULT_S + cases.len() as f64 * CYCLE_S,
        started.elapsed().as_secs_f64()
    );
    read_topics(&record)
}

#[test]
fn jr3_faults_in_contact_are_flagged_reflection_ramps_out_the_slave_holds_and_reset_recovers() {
    let sys = support::shipped_system("jr3f", |s| s);
    let jr3 = sys.dir.join("jr3.toml");
    let text = std::fs::read_to_string(&jr3).expect("jr3.toml");
    let text = text.replacen(
        "stale_after_s = 0.02",
        &format!("stale_after_s = 0.02\nstuck_after_samples = {STUCK_AFTER}"),
        1,
    );
    assert!(text.contains("stuck_after_samples"));
    std::fs::write(&jr3, text).expect("write jr3.toml");
    let cases = cases();
    let topics = run(&sys, &cases);

    let wrenches: Vec<Wrench> = samples(&topics, "/slave/merlin/wrench");
    let raw: Vec<Jr3Raw> = samples(&topics, "/hw/jr3/raw");
    let torques: Vec<MasterTorque> = samples(&topics, "/master/freflex/torque");
    let truth: Vec<SimTruth> = samples(&topics, "/sim/truth");
    let events: Vec<SystemEvent> = samples(&topics, "/system/events");
    assert_torque_rate_limited(&torques, "jr3 faults");
    let wrench_at = |tick: u64| {
        wrenches
            .iter()
            .find(|w| w.header.tick == tick)
            .unwrap_or_else(|| panic!("no wrench of tick {tick}"))
    };
    let torque_at = |tick: u64| {
        torques
            .iter()
            .find(|t| t.header.tick == tick)
            .unwrap_or_else(|| panic!("no torque of tick {tick}"))
    };
    let mrf_at = |tick: u64| {
        truth
            .iter()
            .find(|s| s.header.tick == tick)
            .unwrap_or_else(|| panic!("no truth of tick {tick}"))
            .mrf_pose
            .position
    };
    let bad = |w: &Wrench| w.status & (SENSOR_ERROR | STALE) != 0;

    let mut lines = Vec::new();
    for c in &cases {
        let k = c.kind;
        let at = tick_of(c.at_s);
        let end = at + c.ticks;
        let release = tick_of(c.at_s + RELEASE_AFTER_S);
        let press = tick_of(c.at_s + PRESS_AFTER_S);

        // Steady contact, reflecting, good wrenches before the fault.
        let contact: Vec<f64> = truth
            .iter()
            .filter(|s| (at - 200..at).contains(&s.header.tick))
            .map(|s| s.contact_wrench_crf.force[2])
            .collect();
        let mean_fz = contact.iter().sum::<f64>() / contact.len() as f64;
        assert!(
            mean_fz > 5.0,
            "{k}: not in contact before the fault: {mean_fz:.2} N"
        );
        let before = torque_at(at - 1);
        assert!(
            before.reflection_scale > 0.999 && task_norm(before) > 0.05,
            "{k}: not reflecting before the fault (scale {}, task {:.3})",
            before.reflection_scale,
            task_norm(before)
        );
        assert!(
            wrenches
                .iter()
                .filter(|w| (at - 200..at).contains(&w.header.tick))
                .all(|w| !bad(w)),
            "{k}: flagged wrenches before the fault"
        );
        // The sim injected it at its tick (the raw samples show it).
        let r = |tick: u64| {
            raw.iter()
                .find(|r| r.header.tick == tick)
                .unwrap_or_else(|| panic!("no raw of tick {tick}"))
        };
        match k {
            "jr3_nan" => assert!(r(at).counts.iter().all(|c| c.unsigned_abs() > 32767)),
            "jr3_saturate" => assert!(r(at).counts.iter().all(|c| c.unsigned_abs() == 16384)),
            "jr3_stuck" => assert_eq!(r(at).counts, r(at + 1).counts),
            _ => assert_eq!(r(at).header.stamp_ns, r(at - 1).header.stamp_ns),
        }
        assert_ne!(r(at - 1).counts, r(at - 2).counts, "{k}: noise before");

        // Detection: the first flagged wrench, within the bound.
        let detected = wrenches
            .iter()
            .find(|w| w.header.tick >= at && bad(w))
            .unwrap_or_else(|| panic!("{k}: never flagged"))
            .header
            .tick;
        let latency = detected - at;
        assert!(
            latency <= c.bound,
            "{k}: flagged {latency} samples after (bound {})",
            c.bound
        );
        if k == "jr3_saturate" {
            assert_ne!(wrench_at(detected).status & SATURATED, 0);
        }
        // Flagged throughout the fault, and clear from its first good sample.
        for tick in detected..end {
            assert!(bad(wrench_at(tick)), "{k}: unflagged wrench at tick {tick}");
        }
        assert!(!bad(wrench_at(end)), "{k}: still flagged after the fault");

        // Reflection ramps out from its last value at the ramp, to zero.
        let ramp = DT / REFLECT_RAMP_S;
        let fault_span: Vec<&MasterTorque> = torques
            .iter()
            .filter(|t| (detected..press).contains(&t.header.tick))
            .collect();
        for w in fault_span.windows(2) {
            let drop = w[0].reflection_scale - w[1].reflection_scale;
            assert!(
                (-1e-12..=ramp + 1e-9).contains(&drop),
                "{k}: reflection scale moved {drop} in a tick at {:.3} s",
                w[1].header.t()
            );
        }
        let out_by = detected + tick_of(REFLECT_RAMP_S) + 2;
        let zero_at = fault_span
            .iter()
            .find(|t| t.reflection_scale == 0.0 && task_norm(t) < 1e-9)
            .unwrap_or_else(|| panic!("{k}: the task term never reached zero"))
            .header
            .tick;
        assert!(
            zero_at <= out_by,
            "{k}: task out at tick {zero_at}, due by {out_by}"
        );
        // It stays out until the fresh press (latched), the reader's
        // recovery notwithstanding; gravity carries the arm throughout.
        let mut min_ratio = f64::INFINITY;
        for t in &fault_span {
            if t.header.tick >= zero_at {
                assert!(
                    task_norm(t) < 1e-9,
                    "{k}: task back at {:.3} s",
                    t.header.t()
                );
            }
            let g = t.gravity.iter().map(|v| v * v).sum::<f64>().sqrt();
            let tau = t.tau.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(g > 0.1, "{k}: gravity term {g:.3} N·m");
            min_ratio = min_ratio.min(tau / g);
        }
        assert!(
            min_ratio > 0.5,
            "{k}: total torque fell to {min_ratio:.3} of gravity"
        );

        // The slave holds from the detection until the release.
        let held = mrf_at(detected);
        let moved_mm = truth
            .iter()
            .filter(|s| (detected..release).contains(&s.header.tick))
            .map(|s| norm3(sub(s.mrf_pose.position, held)) * 1e3)
            .fold(0.0, f64::max);
        assert!(
            moved_mm < 1.0,
            "{k}: the slave moved {moved_mm:.3} mm after detection"
        );

        // The fault is recorded with a reason naming the JR3.
        let t0 = c.at_s - 1e-6;
        let t1 = c.at_s + RELEASE_AFTER_S;
        let fault_event = events
            .iter()
            .find(|e| e.kind == "fault" && (t0..t1).contains(&t_of(e)))
            .unwrap_or_else(|| panic!("{k}: no fault event: {events:#?}"));
        assert!(
            fault_event.reason.contains("JR3") && fault_event.reason.contains(c.reason),
            "{k}: fault reason {:?}",
            fault_event.reason
        );
        let fault_ms = (t_of(fault_event) - c.at_s) * 1e3;

        // Recovery: reset to disabled in the release, engaged at the press,
        // reflection back in from zero at the ramp.
        let p0 = press as f64 * DT - 1e-6;
        assert!(
            events.iter().any(|e| e.kind == "state"
                && e.previous_state == "fault"
                && e.state == "disabled"
                && (t1..p0).contains(&t_of(e))),
            "{k}: no reset in the release: {events:#?}"
        );
        let next = c.at_s + CYCLE_S - 0.2;
        assert!(
            events.iter().any(|e| e.kind == "state"
                && e.state == "engaged"
                && (p0..next).contains(&t_of(e))),
            "{k}: not engaged again after the press"
        );
        let again: Vec<&MasterTorque> = torques
            .iter()
            .filter(|t| t.header.tick >= press && t.header.t() < next)
            .collect();
        let first = again
            .iter()
            .position(|t| t.reflection_scale > 0.0)
            .unwrap_or_else(|| panic!("{k}: reflection never came back"));
        assert!(
            again[first].reflection_scale <= ramp + 1e-9,
            "{k}: reflection stepped in"
        );
        for w in again[first..].windows(2) {
            assert!(
                w[1].reflection_scale - w[0].reflection_scale <= ramp + 1e-9,
                "{k}: reflection rose faster than its ramp at {:.3} s",
                w[1].header.t()
            );
        }
        assert!(
            again.last().is_some_and(|t| t.reflection_scale > 0.999),
            "{k}: the reflection did not ramp back in"
        );

        lines.push(format!(
            "{k:<13} flagged {latency:>2} samples ({:>4.1} ms) after injection (bound {}), \
             task term out {:>3} ms after the flag, total torque ≥ {min_ratio:.2} × gravity, \
             slave moved {moved_mm:.3} mm, system fault {fault_ms:.1} ms (sim) after injection: {:?}",
            latency as f64 * DT * 1e3,
            c.bound,
            zero_at - detected,
            fault_event.reason
        ));
    }
    for l in &lines {
        eprintln!("{l}");
    }
}
