//! `LinkCore`/`HostLink` against the simulated servo CPU, in process and in
//! lockstep: handshake, streaming, scale mismatch, state timeout, servo
//! faults, damaged bytes, and reset.

use crate::rig::link::*;

use reflex_merlin_link::{LinkFault, LinkPhase};
use reflex_merlin_proto::{EncoderScale, FaultCode, HOST_STATE_TIMEOUT_MS};
use reflex_msgs::SlaveState;
use reflex_sim::ServoMode;

const STILL: [f64; 6] = [0.0; 6];

fn streaming(rig: &Rig) -> bool {
    rig.core.host().phase() == LinkPhase::Streaming
}

#[test]
fn handshake_then_streaming_moves_the_arm_on_command() {
    let mut rig = Rig::standard();
    let idle = inputs(STILL, false, false);
    // First cycle: a HostHeartbeat at once.
    rig.tick(&idle);
    assert_eq!(
        rig.link_out.tx_bytes().len(),
        19,
        "HostHeartbeat on the wire"
    );
    assert_ne!(rig.link_out.state.status & SlaveState::STATUS_LINK_DOWN, 0);

    let at = rig
        .run_until(200, &idle, streaming)
        .expect("streams within 200 ms");
    assert!(at <= 20, "handshake took {at} ms");
    let host = rig.core.host();
    assert_eq!(
        host.servo_period_ns(),
        1_000_000,
        "from the servo heartbeat"
    );
    // Anchored: commanded = measured.
    let m = *host.measured().expect("a JointState");
    let q_cmd = *rig.core.controller().q_cmd();
    for j in 0..6 {
        assert!((q_cmd[j] - m.q[j]).abs() < 1e-12, "joint {j} anchored");
    }

    // Streaming: one JointTargets (33 bytes) per cycle, each answered.
    rig.run(100, &idle);
    assert_eq!(rig.link_out.tx_bytes().len(), 33);
    assert_eq!(rig.link_out.state.status & SlaveState::STATUS_LINK_DOWN, 0);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Tracking);
    let received = rig.core.host().states_received();
    rig.run(400, &idle);
    let per_cycle = rig.core.host().states_received() - received;
    assert_eq!(per_cycle, 100, "one JointState per 4 ms cycle");
    assert!(rig.faults.is_empty(), "no fault: {:?}", rig.faults);
    let servo = rig.world.servo_cpu();
    assert_eq!(servo.stats().targets_rejected, 0);
    assert_eq!(servo.decoder().stats().errors(), 0);

    // Deadman pressed, 2 cm/s down in CRF z: the arm follows.
    // Engage needs a press with a near-zero command first.
    rig.run(20, &inputs(STILL, true, false));
    let z0 = rig.mrf_position().z;
    let press = inputs([0.0, 0.0, -0.02, 0.0, 0.0, 0.0], true, false);
    rig.run(1000, &press);
    let dz = rig.mrf_position().z - z0;
    assert!((-0.021..-0.015).contains(&dz), "moved {dz} m in 1 s");
    let v = rig.sim_out.truth.mrf_velocity_crf;
    assert!((v[2] + 0.02).abs() < 0.002, "velocity {v:?}");
    // Measured qd (differenced over servo ticks) agrees with the truth.
    let st = &rig.link_out.state;
    for j in 0..6 {
        let truth = rig.sim_out.truth.qd[j];
        assert!(
            (st.qd[j] - truth).abs() < 0.01,
            "qd[{j}] {} vs {truth}",
            st.qd[j]
        );
    }
    assert!(rig.faults.is_empty(), "no fault: {:?}", rig.faults);
    assert_eq!(st.crc_errors + st.framing_errors + st.sequence_errors, 0);
}

#[test]
fn scale_mismatch_is_refused_naming_both_fingerprints() {
    let servo_counts = [800_000, 800_000, 800_000, 400_000, 400_000, 400_001];
    let servo_scale = EncoderScale::new(servo_counts).expect("valid");
    let world = world("counts_per_rev = [800000, 800000, 800000, 400000, 400000, 400001]");
    let mut rig = Rig::new(world, EncoderScale::DEFAULT);
    let press = inputs(STILL, true, false);
    rig.run(1000, &press);
    assert_ne!(
        rig.core.host().phase(),
        LinkPhase::Streaming,
        "never enables"
    );
    let (_, fault) = rig.faults.first().copied().expect("a fault");
    assert!(matches!(fault, LinkFault::Handshake(_)), "{fault:?}");
    let msg = fault.to_string();
    let peer = format!("0x{:04x}", servo_scale.fingerprint());
    let local = format!("0x{:04x}", EncoderScale::DEFAULT.fingerprint());
    assert!(msg.contains(&peer) && msg.contains(&local), "{msg}");
    assert_eq!(rig.faults.len(), 1, "latched once: {:?}", rig.faults);
    assert_ne!(rig.link_out.state.status & SlaveState::STATUS_LINK_DOWN, 0);
    assert_ne!(rig.link_out.state.status & SlaveState::STATUS_FAULT, 0);
    // The servo refuses the host too, and no target ever went out.
    assert!(
        rig.world
            .servo_cpu()
            .fault_latched(FaultCode::SCALE_MISMATCH)
    );
    assert_eq!(rig.world.servo_cpu().stats().targets_received, 0);
    // A reset does not clear a mismatch: still refused.
    rig.run(100, &inputs(STILL, false, true));
    rig.run(500, &press);
    assert_ne!(rig.core.host().phase(), LinkPhase::Streaming);
    assert_eq!(rig.world.servo_cpu().stats().targets_received, 0);
}

#[test]
fn state_timeout_latches_a_link_fault_within_its_bound() {
    let mut rig = Rig::standard();
    let idle = inputs(STILL, false, false);
    rig.run_until(200, &idle, streaming).expect("streams");
    rig.run(200, &idle);
    // The servo's bytes stop reaching the host.
    let cut_at = rig.k;
    rig.wire.cut_to_host = true;
    let at = rig
        .run_until(200, &idle, |r| r.core.host().fault().is_some())
        .expect("faults");
    let (_, fault) = rig.faults[0];
    assert!(matches!(fault, LinkFault::StateTimeout { .. }), "{fault:?}");
    let bound = u64::from(HOST_STATE_TIMEOUT_MS) + 2 * LINK_EVERY + 4;
    assert!(
        at - cut_at <= bound,
        "fault {} ms after the cut",
        at - cut_at
    );
    assert!(at - cut_at > u64::from(HOST_STATE_TIMEOUT_MS));
    assert!(fault.to_string().contains("no valid JointState"), "{fault}");
    let st = &rig.link_out.state;
    assert_ne!(st.status & SlaveState::STATUS_LINK_DOWN, 0);
    assert_ne!(st.status & SlaveState::STATUS_FAULT, 0);
    // Back to the handshake: heartbeats, no more targets.
    assert_eq!(rig.core.host().phase(), LinkPhase::Connecting);
    // The servo already held (its own 20 ms timeout) before the host gave up.
    assert_eq!(rig.faults.len(), 1);
}

#[test]
fn damaged_bytes_are_counted_and_the_link_recovers() {
    let mut rig = Rig::standard();
    let idle = inputs(STILL, false, false);
    rig.run_until(200, &idle, streaming).expect("streams");
    rig.run(100, &idle);
    // Garbage (no zero: one damaged stretch each) and lost bytes.
    for _ in 0..5 {
        rig.world
            .servo_cpu_mut()
            .inject_tx_garbage(&[0x55, 0xAA, 0x13, 0x37, 0x42]);
        rig.run(40, &idle);
    }
    for _ in 0..5 {
        rig.world.servo_cpu_mut().drop_tx_bytes(7);
        rig.run(40, &idle);
    }
    rig.run(200, &idle);
    let st = rig.link_out.state;
    let damaged = u64::from(st.crc_errors + st.framing_errors);
    assert!(damaged >= 10, "counted {damaged} damaged packets: {st:?}");
    assert!(st.sequence_errors >= 5, "lost states show as gaps: {st:?}");
    assert!(rig.faults.is_empty(), "no fault: {:?}", rig.faults);
    assert!(streaming(&rig));
    assert_eq!(st.status & SlaveState::STATUS_LINK_DOWN, 0);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Tracking);
    // Still answering every cycle.
    let before = rig.core.host().states_received();
    rig.run(40, &idle);
    assert_eq!(rig.core.host().states_received() - before, 10);
}

#[test]
fn servo_fault_holds_until_reset_then_reanchors_and_resumes() {
    let mut rig = Rig::standard();
    let idle = inputs(STILL, false, false);
    rig.run_until(200, &idle, streaming).expect("streams");
    rig.run(100, &idle);
    // The servo's command timeout: host bytes stop reaching it.
    rig.wire.cut_to_servo = true;
    rig.run_until(100, &idle, |r| r.core.host().fault().is_some())
        .expect("faults");
    rig.wire.cut_to_servo = false;
    let (_, fault) = rig.faults[0];
    assert!(
        matches!(
            fault,
            LinkFault::Servo {
                code: FaultCode::COMMAND_TIMEOUT,
                ..
            }
        ),
        "{fault:?}"
    );
    assert!(fault.to_string().contains("command timeout"), "{fault}");
    // The fault holds while the system has not been through FAULT.
    rig.run(300, &idle);
    assert!(rig.core.host().fault().is_some());
    assert!(rig.core.host().holding());
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Faulted);
    // Supervisor latches FAULT (the service reported it), operator resets.
    rig.run(100, &inputs(STILL, false, true));
    assert!(
        rig.core.host().fault().is_some(),
        "not cleared during FAULT"
    );
    let reset_at = rig.k;
    rig.tick(&idle);
    rig.run_until(8, &idle, |r| r.core.host().fault().is_none())
        .expect("cleared on leaving FAULT");
    let m = *rig.core.host().measured().expect("measured");
    let q_cmd = *rig.core.controller().q_cmd();
    for j in 0..6 {
        assert!((q_cmd[j] - m.q[j]).abs() < 1e-12, "joint {j} re-anchored");
    }
    rig.run(200, &idle);
    assert!(rig.core.host().fault().is_none());
    assert_eq!(rig.faults.len(), 1, "no new fault: {:?}", rig.faults);
    let servo = rig.world.servo_cpu();
    assert_eq!(servo.mode(), ServoMode::Tracking, "servo resumed");
    assert!(!servo.status().fault_latched());
    assert!(rig.k - reset_at < 400);

    // Motion needs a fresh press, then follows the command again.
    rig.run(20, &inputs(STILL, true, false));
    let z0 = rig.mrf_position().z;
    rig.run(500, &inputs([0.0, 0.0, 0.02, 0.0, 0.0, 0.0], true, false));
    let dz = rig.mrf_position().z - z0;
    assert!(dz > 0.005, "moved {dz} m after reset");
    assert_eq!(rig.faults.len(), 1, "no new fault: {:?}", rig.faults);
}

#[test]
fn emergency_stop_fault_survives_a_reset_while_pressed() {
    let mut rig = Rig::standard();
    let idle = inputs(STILL, false, false);
    rig.run_until(200, &idle, streaming).expect("streams");
    rig.run(100, &idle);
    rig.world.servo_cpu_mut().set_estop(true);
    rig.run_until(20, &idle, |r| r.core.host().fault().is_some())
        .expect("faults");
    let (_, fault) = rig.faults[0];
    assert!(
        matches!(
            fault,
            LinkFault::Servo {
                code: FaultCode::ESTOP,
                ..
            }
        ),
        "{fault:?}"
    );
    // Reset while the stop is still pressed: the servo keeps the fault and
    // the host latches it again from the status word.
    rig.run(40, &inputs(STILL, false, true));
    rig.run(200, &idle);
    assert_eq!(rig.faults.len(), 2, "{:?}", rig.faults);
    assert!(
        matches!(rig.faults[1].1, LinkFault::ServoLatched { .. }),
        "{:?}",
        rig.faults[1]
    );
    assert!(rig.faults[1].1.to_string().contains("emergency stop"));
    // Released and reset: resumes.
    rig.world.servo_cpu_mut().set_estop(false);
    rig.run(40, &inputs(STILL, false, true));
    rig.run(200, &idle);
    assert!(rig.core.host().fault().is_none(), "{:?}", rig.faults);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Tracking);
}
