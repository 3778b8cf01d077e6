//! The servo CPU as the host sees it over the (simulated) line: handshake,
//! targets answered by states, garbage, timeouts, faults, byte times.

#![allow(clippy::needless_range_loop)]

use crate::common;

use common::Host;
use reflex_merlin_proto::{EncoderScale, FaultCode, IDLE_PERIOD_MS, TargetFlags};
use reflex_sim::{ServoMode, SlaveWorld, WorldOutputs};

const FREE: &str = "[world.merlin]\ninitial_q_deg = [10.0, -45.0, 30.0, 5.0, 45.0, -5.0]\n";
const ENABLE: u8 = TargetFlags::ENABLE;
const RESET: u8 = TargetFlags::RESET_FAULTS;

struct Rig {
    world: SlaveWorld,
    host: Host,
    out: WorldOutputs,
    tick: u64,
}

impl Rig {
    fn new() -> Self {
        Self {
            world: common::world(FREE),
            host: Host::new(),
            out: WorldOutputs::default(),
            tick: 0,
        }
    }

    fn step(&mut self, bytes: &[u8]) {
        self.world.step(bytes, &mut self.out);
        self.host.receive(self.out.tx_bytes());
        self.tick += 1;
    }

    fn idle(&mut self, ticks: usize) {
        for _ in 0..ticks {
            self.step(&[]);
        }
    }

    fn initial_counts(&self) -> [i32; 6] {
        let q = [10.0f64, -45.0, 30.0, 5.0, 45.0, -5.0].map(f64::to_radians);
        EncoderScale::DEFAULT.to_counts(&q).unwrap()
    }

    /// Handshake, then `cycles` link cycles of 4 ticks sending `target(i)`;
    /// returns the seqs sent.
    fn stream(&mut self, cycles: usize, flags: u8, target: impl Fn(usize) -> [i32; 6]) -> Vec<u8> {
        let mut seqs = Vec::new();
        for i in 0..cycles {
            seqs.push(self.host.writer.next_seq());
            let bytes = self.host.targets(flags, target(i));
            self.step(&bytes);
            self.idle(3);
        }
        seqs
    }

    fn handshake(&mut self) {
        let hb = self.host.heartbeat(4000);
        self.step(&hb);
        self.idle(9);
    }
}

#[test]
fn boot_sends_a_heartbeat_and_idle_states_every_100_ms() {
    let mut rig = Rig::new();
    rig.idle(1);
    // Nothing has crossed the line within the first millisecond.
    assert!(rig.host.heartbeats.is_empty());
    rig.idle(9);
    assert_eq!(rig.host.heartbeats.len(), 1);
    let hb = rig.host.heartbeats[0];
    assert!(hb.check(&EncoderScale::DEFAULT).is_ok());
    assert_eq!(hb.period_us, 1000);
    assert_eq!(rig.host.states.len(), 1);
    let s = rig.host.states[0];
    assert!(s.status.holding() && !s.status.enabled() && !s.status.has_command());
    assert_eq!(s.positions, rig.initial_counts());
    rig.idle(1000 - 10);
    // 1 s idle: pairs at t = 0, 100, …, 900 ms.
    assert_eq!(rig.host.heartbeats.len(), (1000 / IDLE_PERIOD_MS) as usize);
    assert_eq!(rig.host.states.len(), 10);
    assert_eq!(rig.host.heartbeats[3].uptime_ms, 300);
    assert_eq!(rig.host.errors, 0);
}

#[test]
fn targets_move_the_joints_and_every_one_is_answered_with_its_ack_seq() {
    let mut rig = Rig::new();
    rig.handshake();
    let before = rig.host.states.len();
    let c0 = rig.initial_counts();
    // Ramp each joint by 0.1 rad over 1 s at 250 Hz, then hold the target.
    let ramp = |i: usize| -> [i32; 6] {
        let frac = (i as f64 / 250.0).min(1.0);
        let per_rad = EncoderScale::DEFAULT.counts_per_rad();
        std::array::from_fn(|j| c0[j] + (0.1 * frac * per_rad[j]).round() as i32)
    };
    let seqs = rig.stream(500, ENABLE, ramp);
    rig.idle(8);
    let states = &rig.host.states[before..];
    // One JointState per JointTargets (no idle frames while streaming).
    assert_eq!(states.len(), seqs.len());
    assert_eq!(rig.world.servo_cpu().stats().targets_accepted, 500);
    for (s, seq) in states.iter().zip(&seqs) {
        assert!(s.status.has_command() && s.status.tracking() && s.status.enabled());
        assert_eq!(s.ack_seq, *seq);
    }
    let last = states.last().unwrap();
    let goal = ramp(499);
    for j in 0..6 {
        assert!(
            (last.positions[j] - goal[j]).abs() <= 8,
            "joint {}: {} vs {}",
            j + 1,
            last.positions[j],
            goal[j]
        );
    }
    // servo_tick advances by 4 per cycle (the host's 250 Hz in 1 ms ticks).
    let ticks: Vec<u32> = states
        .windows(2)
        .map(|w| w[1].servo_tick - w[0].servo_tick)
        .collect();
    assert!(ticks.iter().all(|&d| d == 4), "{ticks:?}");
    assert_eq!(rig.host.errors, 0);
}

#[test]
fn the_round_trip_costs_the_byte_times_of_both_frames() {
    let mut rig = Rig::new();
    rig.handshake();
    let before = rig.host.states.len();
    let c0 = rig.initial_counts();
    let bytes = rig.host.targets(ENABLE, c0);
    rig.step(&bytes);
    let mut arrived = None;
    for k in 1..20 {
        rig.step(&[]);
        if rig.host.states.len() > before && arrived.is_none() {
            arrived = Some(k + 1);
        }
    }
    // 33 bytes out (2.865 ms, decoded at the 3rd tick boundary), 41 bytes
    // back (3.559 ms): the state is complete during the 7th millisecond.
    assert_eq!(arrived, Some(7));
}

#[test]
fn garbage_between_frames_does_not_break_the_stream() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    let mut sent = 0;
    let garbage: [&[u8]; 4] = [
        &[0x12, 0x34, 0x56],
        &[0x00, 0xFF, 0x01, 0x00],
        &[0x00, 0x00, 0x00],
        &[0x07; 8],
    ];
    for i in 0..200 {
        let mut bytes = garbage[i % 4].to_vec();
        bytes.extend(rig.host.targets(ENABLE, c0));
        rig.step(&bytes);
        rig.idle(3);
        sent += 1;
    }
    rig.idle(10);
    let cpu = rig.world.servo_cpu();
    assert_eq!(cpu.stats().targets_accepted, sent);
    assert!(
        cpu.decoder().stats().errors() > 0,
        "the garbage was seen and counted"
    );
    assert_eq!(cpu.mode(), ServoMode::Tracking);
    assert!(!cpu.status().fault_latched());
}

#[test]
fn commands_stopping_hold_the_last_target_and_need_a_reset() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    let mut last = c0;
    let seqs = rig.stream(100, ENABLE, |i| {
        let mut t = c0;
        t[0] += 40 * i as i32; // 0.3 mrad per cycle on joint 1
        t
    });
    last[0] += 40 * 99;
    assert!(!seqs.is_empty());
    // Commands stop: after > 20 ms the servo holds and says why.
    rig.idle(20);
    assert!(!rig.world.servo_cpu().status().command_timeout());
    rig.idle(10);
    let status = rig.world.servo_cpu().status();
    assert!(
        status.command_timeout()
            && status.fault_latched()
            && status.holding()
            && !status.tracking()
    );
    rig.idle(20);
    let fault = rig
        .host
        .faults
        .iter()
        .find(|f| f.code == FaultCode::COMMAND_TIMEOUT)
        .expect("fault frame");
    assert!(fault.value > 20 && fault.value <= 22, "{fault:?}");
    // Idle states resume and report the hold.
    rig.idle(1500);
    let s = *rig.host.states.last().unwrap();
    assert!(s.status.command_timeout());
    // The arm stays at the last target.
    for j in 0..6 {
        // The integral that carried the friction while moving unwinds within
        // a few counts (0.04 mrad on joint 1).
        assert!(
            (s.positions[j] - last[j]).abs() <= 5,
            "joint {}: {} vs {}",
            j + 1,
            s.positions[j],
            last[j]
        );
    }
    // Resumed targets without RESET_FAULTS do not move it.
    let mut far = last;
    far[0] += 2000;
    let n = rig.world.servo_cpu().stats().targets_accepted;
    rig.stream(20, ENABLE, |_| far);
    assert_eq!(rig.world.servo_cpu().stats().targets_accepted, n);
    assert!(rig.world.servo_cpu().status().fault_latched());
    // With RESET_FAULTS (host re-anchored at the measured position) it tracks again.
    let measured = rig.host.states.last().unwrap().positions;
    rig.stream(1, ENABLE | RESET, |_| measured);
    assert!(!rig.world.servo_cpu().status().fault_latched());
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Tracking);
}

#[test]
fn out_of_range_and_oversized_steps_are_refused_with_a_fault() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    rig.stream(5, ENABLE, |_| c0);
    // Joint 5 beyond +90°.
    let mut bad = c0;
    bad[4] = EncoderScale::DEFAULT
        .to_counts(&[0.0, 0.0, 0.0, 0.0, 91f64.to_radians(), 0.0])
        .unwrap()[4];
    rig.stream(3, ENABLE, |_| bad);
    let f = rig
        .host
        .faults
        .iter()
        .find(|f| f.code == FaultCode::TARGET_OUT_OF_RANGE)
        .expect("fault 4");
    assert_eq!(f.joint, Some(4));
    assert_eq!(f.value, bad[4]);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Faulted);
    // Reset, then a step of 5° (> 3° per frame) on joint 2.
    rig.stream(3, ENABLE | RESET, |_| c0);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Tracking);
    let mut jump = c0;
    jump[1] += (5f64.to_radians() * EncoderScale::DEFAULT.counts_per_rad()[1]) as i32;
    rig.stream(2, ENABLE, |_| jump);
    let f = rig
        .host
        .faults
        .iter()
        .find(|f| f.code == FaultCode::TARGET_STEP)
        .expect("fault 5");
    assert_eq!(f.joint, Some(1));
    assert_eq!(f.value, jump[1] - c0[1]);
    assert!(rig.world.servo_cpu().status().holding());
    // Each fault frame was sent once.
    assert_eq!(rig.host.faults.len(), 2);
}

#[test]
fn hold_and_disable_keep_the_measured_position() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    rig.stream(10, ENABLE, |_| c0);
    let mut away = c0;
    away[2] += 1000;
    rig.stream(10, ENABLE | TargetFlags::HOLD, |_| away);
    assert_eq!(rig.world.servo_cpu().mode(), ServoMode::Hold);
    rig.stream(50, 0, |_| away);
    let s = rig.host.states.last().unwrap();
    assert!(s.status.holding() && !s.status.enabled() && !s.status.fault_latched());
    assert!(
        (s.positions[2] - c0[2]).abs() <= 3,
        "targets ignored while held / disabled"
    );
}

#[test]
fn a_host_with_another_encoder_scale_is_refused() {
    let mut rig = Rig::new();
    rig.host.scale =
        EncoderScale::new([800_000, 800_000, 800_000, 400_000, 400_000, 400_001]).unwrap();
    let hb = rig.host.heartbeat(4000);
    rig.step(&hb);
    rig.idle(30);
    let f = rig
        .host
        .faults
        .iter()
        .find(|f| f.code == FaultCode::SCALE_MISMATCH)
        .expect("fault 10");
    assert_eq!(f.value, i32::from(rig.host.scale.fingerprint()));
    // RESET_FAULTS cannot clear it while the mismatch stands.
    let c0 = rig.initial_counts();
    rig.stream(3, ENABLE | RESET, |_| c0);
    assert!(rig.world.servo_cpu().status().fault_latched());
}

#[test]
fn injected_line_faults_are_seen_by_the_host_and_the_port_close_is_flagged() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    rig.stream(10, ENABLE, |_| c0);
    assert_eq!(rig.host.errors, 0);
    rig.world
        .servo_cpu_mut()
        .inject_tx_garbage(&[0x00, 0x42, 0x43, 0x44]);
    rig.world.servo_cpu_mut().drop_tx_bytes(5);
    let n = rig.host.states.len();
    rig.stream(20, ENABLE, |_| c0);
    assert!(
        rig.host.errors >= 1,
        "garbage and the damaged frame are decode errors"
    );
    // The stream recovers: later states arrive intact.
    assert!(rig.host.states.len() >= n + 18);
    assert_eq!(rig.world.servo_cpu().stats().tx_bytes_dropped, 5);
    // Dropped host bytes: the damaged JointTargets is lost, not misread.
    rig.world.servo_cpu_mut().drop_rx_bytes(3);
    let accepted = rig.world.servo_cpu().stats().targets_accepted;
    rig.stream(5, ENABLE, |_| c0);
    assert_eq!(rig.world.servo_cpu().stats().targets_accepted, accepted + 4);
    // Close: flagged to the shell, nothing more is transmitted.
    rig.world.servo_cpu_mut().request_port_close();
    rig.step(&[]);
    assert!(rig.out.close_port);
    let states = rig.host.states.len();
    rig.idle(200);
    assert_eq!(rig.host.states.len(), states);
    // The servo, left without commands, holds on its own.
    assert!(rig.world.servo_cpu().status().command_timeout());
    // Reopened: fresh idle frames only (what was sent while closed is lost).
    rig.world.port_reopened();
    rig.idle(300);
    let fresh = rig.host.states.len() - states;
    assert!((2..=4).contains(&fresh), "{fresh} states after reopening");
    assert!(rig.host.states.last().unwrap().status.command_timeout());
}

#[test]
fn an_emergency_stop_holds_until_released_and_reset() {
    let mut rig = Rig::new();
    rig.handshake();
    let c0 = rig.initial_counts();
    rig.stream(10, ENABLE, |_| c0);
    rig.world.servo_cpu_mut().set_estop(true);
    rig.stream(10, ENABLE | RESET, |_| c0);
    let s = rig.host.states.last().unwrap().status;
    assert!(s.estop() && s.fault_latched() && s.holding());
    assert_eq!(
        rig.host
            .faults
            .iter()
            .filter(|f| f.code == FaultCode::ESTOP)
            .count(),
        1
    );
    rig.world.servo_cpu_mut().set_estop(false);
    rig.stream(3, ENABLE | RESET, |_| c0);
    let s = rig.host.states.last().unwrap().status;
    assert!(!s.estop() && !s.fault_latched() && s.tracking());
}
