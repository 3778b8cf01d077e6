//! Serial faults injected through the rig while the arm moves: garbage and
//! dropped bytes on the line are counted and the link rides through them
//! with the motion continuing; the host's bytes stopping makes the servo
//! hold (command timeout) and the link fault within HOST_STATE_TIMEOUT_MS.

use crate::rig::site::*;

use reflex_merlin_link::{LinkFault, LinkPhase};
use reflex_merlin_proto::{FaultCode, HOST_STATE_TIMEOUT_MS};
use reflex_msgs::SlaveState;

/// Moving at 20 mm/s along −x (towards the base: the elbow bends further,
/// away from the stretched-arm singularity) from t = 1 s to 4.5 s (θ3
/// reaches its limit − margin at ≈ 4.9 s).
fn moving_scenario() -> Scenario {
    let mut scenario = Scenario::shipped("free-motion");
    scenario.set_segments(
        r#"
[[segment]]
duration_s = 1.0
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 3.5
mode = "rate"
twist = [-0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
"#,
    );
    scenario
}

const V_CMD: f64 = -0.02;

fn link_errors(st: &SlaveState) -> u64 {
    u64::from(st.crc_errors) + u64::from(st.framing_errors) + u64::from(st.sequence_errors)
}

/// Max velocity error (m/s) over (a, b], the velocity measured over 20 ms
/// (see closed_loop_motion.rs: targets are whole encoder counts per link
/// period, so the per-tick velocity ripples by ≈ 1.8 mm/s).
fn velocity_error(samples: &[Sample], a: f64, b: f64) -> f64 {
    let window: Vec<&Sample> = samples.iter().filter(|s| s.t() > a && s.t() <= b).collect();
    tracking_error(&window, &[V_CMD, 0.0, 0.0, 0.0, 0.0, 0.0], 20).0
}

fn assert_never_faulted(samples: &[Sample]) {
    for s in samples {
        assert!(s.fault.is_none(), "tick {}: link fault {:?}", s.k, s.fault);
        if let Some(phase) = s.phase
            && s.t() > 0.5
        {
            assert_eq!(phase, LinkPhase::Streaming, "tick {}", s.k);
        }
    }
}

#[test]
fn garbage_bytes_from_the_servo_are_counted_and_the_motion_continues() {
    let mut rig = Rig::new(&moving_scenario());
    let mut samples = rig.run_until(1.5);
    // Five bursts, 0.4 s apart, with frame delimiters (0x00) and bytes that
    // look like frame starts among them.
    let burst: Vec<u8> = (0..24u32)
        .map(|i| {
            if i % 7 == 3 {
                0x00
            } else {
                (i * 37 + 11) as u8
            }
        })
        .collect();
    for n in 0..5 {
        rig.world.servo_cpu_mut().inject_tx_garbage(&burst);
        samples.extend(rig.run_until(1.9 + 0.4 * f64::from(n)));
    }
    samples.extend(rig.run_until(4.5));
    assert_all_finite(&samples);
    assert_never_faulted(&samples);
    let before = states(&samples)
        .filter(|(s, _)| s.t() < 1.5)
        .map(|(_, st)| link_errors(st))
        .last()
        .unwrap_or(0);
    let last = *states(&samples).last().expect("states").1;
    let injected = rig.world.servo_cpu().stats().tx_garbage_bytes;
    let err_during = velocity_error(&samples, 1.5, 3.5);
    let err_after = velocity_error(&samples, 3.5, 4.5);
    eprintln!(
        "{injected} garbage bytes injected; errors before {before}, after: crc {} framing {} \
         sequence {}; max |Δv| while injecting {:.3} mm/s, after {:.3} mm/s",
        last.crc_errors,
        last.framing_errors,
        last.sequence_errors,
        err_during * 1e3,
        err_after * 1e3
    );
    assert_eq!(injected, 5 * burst.len() as u64);
    assert_eq!(before, 0, "errors before any injection");
    assert!(link_errors(&last) >= 1, "garbage was not counted");
    assert!(err_after <= 0.02 * V_CMD.abs(), "motion did not recover");
}

#[test]
fn dropped_bytes_both_ways_are_counted_and_the_motion_continues() {
    let mut rig = Rig::new(&moving_scenario());
    let mut samples = rig.run_until(2.0);
    for n in 0..4 {
        // Bytes lost servo → host, then host → servo.
        rig.world.servo_cpu_mut().drop_tx_bytes(5);
        samples.extend(rig.run_until(2.2 + 0.4 * f64::from(n)));
        rig.world.servo_cpu_mut().drop_rx_bytes(5);
        samples.extend(rig.run_until(1.9 + 0.4 * f64::from(n)));
    }
    samples.extend(rig.run_until(4.5));
    assert_all_finite(&samples);
    assert_never_faulted(&samples);
    let last = *states(&samples).last().expect("states").1;
    let stats = *rig.world.servo_cpu().stats();
    let servo_errors = rig.world.servo_cpu().decoder().stats().errors();
    let err_after = velocity_error(&samples, 3.5, 4.5);
    eprintln!(
        "dropped {} servo→host and {} host→servo bytes; host counted crc {} framing {} \
         sequence {}; servo decoder errors {servo_errors}; targets accepted {} of {}; \
         max |Δv| after {:.3} mm/s",
        stats.tx_bytes_dropped,
        stats.rx_bytes_dropped,
        last.crc_errors,
        last.framing_errors,
        last.sequence_errors,
        stats.targets_accepted,
        stats.targets_received,
        err_after * 1e3
    );
    assert_eq!(stats.tx_bytes_dropped, 20);
    assert_eq!(stats.rx_bytes_dropped, 20);
    assert!(link_errors(&last) >= 1, "host did not count the lost bytes");
    assert!(servo_errors >= 1, "servo did not count the lost bytes");
    assert!(err_after <= 0.02 * V_CMD.abs(), "motion did not recover");
}

#[test]
fn host_bytes_stopping_makes_the_servo_hold_and_the_link_fault_in_time() {
    let mut rig = Rig::new(&moving_scenario());
    let mut samples = rig.run_until(2.0);
    let cut = rig.tick();
    rig.wire.cut_to_servo = true;
    samples.extend(rig.run_until(3.0));
    assert_all_finite(&samples);
    let fault = samples
        .iter()
        .find(|s| s.fault.is_some())
        .expect("the link faulted");
    let fault_ms = (fault.k - cut) as f64;
    let cut_t = cut as f64 * 1e-3;
    let timeout_latched = rig
        .world
        .servo_cpu()
        .fault_latched(FaultCode::COMMAND_TIMEOUT);
    let still = samples
        .iter()
        .filter(|s| s.t() > cut_t)
        .rev()
        .find(|s| s.velocity().norm() >= 1e-3)
        .map_or(cut_t, Sample::t);
    let hold_from = samples
        .iter()
        .find(|s| s.t() >= still)
        .expect("after the stop")
        .position();
    let drift = samples
        .iter()
        .filter(|s| s.t() >= still)
        .map(|s| (s.position() - hold_from).norm())
        .fold(0.0, f64::max);
    let travel = (hold_from
        - samples
            .iter()
            .find(|s| s.k == cut)
            .expect("cut sample")
            .position())
    .norm();
    eprintln!(
        "host bytes cut at {cut_t:.3} s: link fault after {fault_ms} ms ({}); servo \
         COMMAND_TIMEOUT latched: {timeout_latched}, mode {:?}; speed < 1 mm/s from +{:.1} ms, \
         travel {:.3} mm, drift afterwards {:.4} mm",
        fault.fault.map(|f| f.to_string()).unwrap_or_default(),
        rig.world.servo_cpu().mode(),
        (still - cut_t) * 1e3,
        travel * 1e3,
        drift * 1e3
    );
    assert!(
        fault_ms <= f64::from(HOST_STATE_TIMEOUT_MS) + LINK_EVERY as f64,
        "link fault only after {fault_ms} ms"
    );
    // Named by the servo's own Fault frame (code 6), before the host's
    // state timeout would have fired.
    assert!(
        matches!(
            fault.fault,
            Some(LinkFault::Servo {
                code: FaultCode::COMMAND_TIMEOUT,
                ..
            })
        ),
        "{:?}",
        fault.fault
    );
    assert!(timeout_latched, "servo did not latch COMMAND_TIMEOUT");
    // The servo holds from its 20 ms command timeout on; the arm is still
    // within a few tens of ms more (the PID's own settling).
    assert!(
        still - cut_t <= 0.07,
        "still moving {:.0} ms after the cut",
        (still - cut_t) * 1e3
    );
    assert!(
        drift < 0.5e-3,
        "servo did not hold: drift {} mm",
        drift * 1e3
    );
    // The link stays faulted and says so in its state.
    let last = *states(&samples).last().expect("states").1;
    assert!(rig.link.host().fault().is_some());
    assert!(last.status & SlaveState::STATUS_HOLDING != 0);
}

#[test]
fn servo_side_port_closed_makes_the_servo_hold_and_the_link_fault_by_its_state_timeout() {
    let mut rig = Rig::new(&moving_scenario());
    let mut samples = rig.run_until(2.0);
    let cut = rig.tick();
    // The sim closes its end: bytes are lost both ways from now on (the
    // rig keeps passing the host's bytes; the servo discards them).
    rig.world.servo_cpu_mut().request_port_close();
    samples.extend(rig.run_until(3.0));
    assert_all_finite(&samples);
    let fault = samples
        .iter()
        .find(|s| s.fault.is_some())
        .expect("the link faulted");
    let fault_ms = (fault.k - cut) as f64;
    let cpu = rig.world.servo_cpu();
    let cut_t = cut as f64 * 1e-3;
    let still = samples
        .iter()
        .filter(|s| s.t() > cut_t)
        .rev()
        .find(|s| s.velocity().norm() >= 1e-3)
        .map_or(cut_t, Sample::t);
    eprintln!(
        "servo port closed at {cut_t:.3} s: link fault after {fault_ms} ms ({}); servo \
         COMMAND_TIMEOUT latched: {}, mode {:?}; speed < 1 mm/s from +{:.1} ms",
        fault.fault.map(|f| f.to_string()).unwrap_or_default(),
        cpu.fault_latched(FaultCode::COMMAND_TIMEOUT),
        cpu.mode(),
        (still - cut_t) * 1e3
    );
    // Nothing reaches the host, not even the servo's Fault frame: the
    // host's own bound fires.
    assert!(
        matches!(fault.fault, Some(LinkFault::StateTimeout { .. })),
        "{:?}",
        fault.fault
    );
    assert!(
        fault_ms <= f64::from(HOST_STATE_TIMEOUT_MS) + LINK_EVERY as f64,
        "link fault only after {fault_ms} ms"
    );
    assert!(cpu.fault_latched(FaultCode::COMMAND_TIMEOUT));
    assert!(still - cut_t <= 0.07, "still moving");
    assert!(rig.link.host().fault().is_some());
}
