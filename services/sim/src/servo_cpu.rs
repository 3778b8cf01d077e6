//! The Merlin servo CPU: the servo end of the link protocol of
//! `docs/merlin-link.md`, the target interpolation, the hold logic and the
//! six PID loops. No I/O: the host's bytes come in as a slice and the bytes
//! for the host leave through [`ServoCpu::transmit`], both paced by a
//! [`SerialLine`] at the configured baud so that every frame costs its byte
//! time in either direction.
//!
//! One [`ServoCpu::tick`] is one servo period at time `now = tick · period`:
//! 1. the host bytes whose last bit has arrived by `now` are decoded;
//! 2. the encoders are latched (`true angles → EncoderScale` counts);
//! 3. each `JointTargets` is checked and applied and answered at once with a
//!    `JointState` carrying the positions latched in 2 (so the reply leaves
//!    within the same servo tick, as the spec's round-trip budget assumes);
//! 4. the command timeout is checked, the setpoint advanced, the PID run;
//! 5. idle `ServoHeartbeat` + `JointState` every `IDLE_PERIOD_MS` while no
//!    `JointState` went out (including one pair at boot: the handshake).
//!
//! Modes: `Disabled` (ENABLE clear) and `Hold` (HOLD set) hold the position
//! measured when entered; `Tracking` follows the targets, interpolating each
//! one linearly over the host period announced in its heartbeat;
//! `Faulted` holds the setpoint it had when the fault latched. Faults:
//! target out of range (4), target step (5), command timeout (6), encoder
//! (7), emergency stop (8, injected), protocol version (9), scale mismatch (10); each sends one `Fault`
//! frame when it latches and stays latched until a `JointTargets` with
//! RESET_FAULTS arrives once its cause is gone.

use reflex_kinematics::JointLimit;
use reflex_merlin_proto::{
    Decoder, Direction, Event, Fault, FaultCode, FrameWriter, HandshakeError, Heartbeat,
    IDLE_PERIOD_MS, JointState, JointTargets, MAX_FRAME_WIRE_BYTES, Message,
    SERVO_COMMAND_TIMEOUT_MS, SeqCheck, ServoStatus,
};

use crate::joints::JointServos;
use crate::line::SerialLine;
use reflex_scenario::world::{JointsConfig, ServoConfig};
use reflex_status::MERLIN_JOINTS;

/// Operating mode of the servo CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServoMode {
    /// Drives off (ENABLE clear): holding the position measured on entry.
    Disabled,
    /// HOLD requested: holding the position measured on entry.
    Hold,
    /// Following the host's targets.
    Tracking,
    /// A fault latched: holding the setpoint it had then.
    Faulted,
}

/// Counters of the servo CPU's link activity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ServoCpuStats {
    /// `JointTargets` decoded (accepted or not).
    pub targets_received: u64,
    /// `JointTargets` applied (their seq becomes `ack_seq`).
    pub targets_accepted: u64,
    /// `JointTargets` refused by the target checks.
    pub targets_rejected: u64,
    /// Repeated frames discarded (same seq twice).
    pub repeats_discarded: u64,
    /// `HostHeartbeat`s decoded.
    pub host_heartbeats: u64,
    /// `JointState` frames queued.
    pub states_sent: u64,
    /// `ServoHeartbeat` frames queued.
    pub heartbeats_sent: u64,
    /// `Fault` frames queued.
    pub faults_sent: u64,
    /// Host bytes dropped by fault injection.
    pub rx_bytes_dropped: u64,
    /// Servo bytes dropped by fault injection.
    pub tx_bytes_dropped: u64,
    /// Garbage bytes injected into the servo's output.
    pub tx_garbage_bytes: u64,
}

/// Everything the servo CPU needs besides the link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoCpuConfig {
    /// The servo loop: period, PID gains, target checks, encoder scale.
    pub servo: ServoConfig,
    /// The simulated joints' dynamics (inertia, friction, torque limits).
    pub joints: JointsConfig,
    /// Joint ranges (targets outside are refused), rad.
    pub limits: [JointLimit; MERLIN_JOINTS],
    /// Line rate, both directions, 8N1.
    pub baud: u32,
}

/// Bit of `latched` for a fault code (codes 1..=15).
const fn fault_bit(code: FaultCode) -> u16 {
    1 << (code.0 & 0x0F)
}

/// The servo CPU.
#[derive(Clone, Debug)]
pub struct ServoCpu {
    cfg: ServoCpuConfig,
    period_ns: u64,
    decoder: Decoder,
    writer: FrameWriter,
    rx: SerialLine,
    tx: SerialLine,
    servos: JointServos,
    tick: u64,
    mode: ServoMode,
    enabled: bool,
    counts: [i32; MERLIN_JOINTS],
    q_meas: [f64; MERLIN_JOINTS],
    setpoint: [f64; MERLIN_JOINTS],
    setpoint_rate: [f64; MERLIN_JOINTS],
    interp_target: [f64; MERLIN_JOINTS],
    interp_left: u32,
    /// Last accepted target (reference of the step check while tracking).
    last_target: Option<[i32; MERLIN_JOINTS]>,
    ack_seq: Option<u8>,
    last_command_ns: u64,
    latched: u16,
    joint_faults: u8,
    host_period_us: Option<u32>,
    host_handshake: Option<Result<(), HandshakeError>>,
    last_state_ns: Option<u64>,
    stats: ServoCpuStats,
    drop_rx: usize,
    drop_tx: usize,
    close_requested: bool,
    estop: bool,
}

impl ServoCpu {
    /// A servo CPU at boot, the arm at true angles `q0` (rad).
    pub fn new(cfg: ServoCpuConfig, q0: &[f64; MERLIN_JOINTS]) -> Self {
        let mut cpu = Self {
            period_ns: u64::from(cfg.servo.period_us) * 1000,
            decoder: Decoder::new(Direction::HostToServo),
            writer: FrameWriter::new(Direction::ServoToHost),
            rx: SerialLine::new(cfg.baud),
            tx: SerialLine::new(cfg.baud),
            servos: JointServos::new(&cfg.servo, &cfg.joints),
            tick: 0,
            mode: ServoMode::Disabled,
            enabled: false,
            counts: [0; MERLIN_JOINTS],
            q_meas: [0.0; MERLIN_JOINTS],
            setpoint: [0.0; MERLIN_JOINTS],
            setpoint_rate: [0.0; MERLIN_JOINTS],
            interp_target: [0.0; MERLIN_JOINTS],
            interp_left: 0,
            last_target: None,
            ack_seq: None,
            last_command_ns: 0,
            latched: 0,
            joint_faults: 0,
            host_period_us: None,
            host_handshake: None,
            last_state_ns: None,
            stats: ServoCpuStats::default(),
            drop_rx: 0,
            drop_tx: 0,
            close_requested: false,
            estop: false,
            cfg,
        };
        cpu.latch_encoders(q0);
        cpu.setpoint = cpu.q_meas;
        cpu
    }

    /// The configuration.
    pub fn config(&self) -> &ServoCpuConfig {
        &self.cfg
    }

    /// Servo ticks run so far.
    pub fn tick_count(&self) -> u64 {
        self.tick
    }

    /// Servo time of the next tick, ns.
    pub fn now_ns(&self) -> u64 {
        self.tick * self.period_ns
    }

    /// Servo period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Current mode.
    pub fn mode(&self) -> ServoMode {
        self.mode
    }

    /// The status word a `JointState` would carry now.
    pub fn status(&self) -> ServoStatus {
        let mut s = ServoStatus::default()
            .with(ServoStatus::ENABLED, self.enabled)
            .with(ServoStatus::HOLDING, self.mode != ServoMode::Tracking)
            .with(ServoStatus::TRACKING, self.mode == ServoMode::Tracking)
            .with(ServoStatus::FAULT_LATCHED, self.latched != 0)
            .with(
                ServoStatus::COMMAND_TIMEOUT,
                self.latched & fault_bit(FaultCode::COMMAND_TIMEOUT) != 0,
            )
            .with(
                ServoStatus::ESTOP,
                self.latched & fault_bit(FaultCode::ESTOP) != 0,
            )
            .with(ServoStatus::HAS_COMMAND, self.ack_seq.is_some());
        let tol = self.cfg.servo.at_limit_tolerance_rad;
        for j in 0..MERLIN_JOINTS {
            let lim = self.cfg.limits[j];
            let q = self.q_meas[j];
            s = s
                .with_at_limit(j, q >= lim.max - tol || q <= lim.min + tol)
                .with_joint_fault(j, self.joint_faults & (1 << j) != 0);
        }
        s
    }

    /// Whether fault `code` is latched.
    pub fn fault_latched(&self, code: FaultCode) -> bool {
        self.latched & fault_bit(code) != 0
    }

    /// Encoder counts latched at the last tick.
    pub fn counts(&self) -> &[i32; MERLIN_JOINTS] {
        &self.counts
    }

    /// The PID reference (interpolated target or hold position), rad.
    pub fn setpoint(&self) -> &[f64; MERLIN_JOINTS] {
        &self.setpoint
    }

    /// Motor torques of the last tick, N·m.
    pub fn torque(&self) -> &[f64; MERLIN_JOINTS] {
        self.servos.torque()
    }

    /// The PID loops.
    pub fn servos(&self) -> &JointServos {
        &self.servos
    }

    /// `seq` of the last accepted `JointTargets`.
    pub fn ack_seq(&self) -> Option<u8> {
        self.ack_seq
    }

    /// Link counters.
    pub fn stats(&self) -> &ServoCpuStats {
        &self.stats
    }

    /// The decoder of host frames (its error and sequence counters).
    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    /// The host's heartbeat verdict, once one arrived.
    pub fn host_handshake(&self) -> Option<Result<(), HandshakeError>> {
        self.host_handshake
    }

    /// The line's baud rate (8N1, both directions): with
    /// `reflex_merlin_proto::frame_time(type, baud)` a shell can pace writes.
    pub fn baud(&self) -> u32 {
        self.cfg.baud
    }

    /// The servo→host line (backlog, byte time, overflow).
    pub fn tx_line(&self) -> &SerialLine {
        &self.tx
    }

    /// The host→servo line.
    pub fn rx_line(&self) -> &SerialLine {
        &self.rx
    }

    // --- fault injection (tests and the scenario's fault scripts) ---------

    /// Queues `bytes` of garbage onto the servo's output, paced like frames.
    pub fn inject_tx_garbage(&mut self, bytes: &[u8]) {
        let now = self.now_ns();
        let n = self.tx.push(bytes, now);
        self.stats.tx_garbage_bytes += n as u64;
    }

    /// The next `n` bytes the servo sends are lost on the line.
    pub fn drop_tx_bytes(&mut self, n: usize) {
        self.drop_tx = self.drop_tx.saturating_add(n);
    }

    /// The next `n` bytes from the host are lost on the line.
    pub fn drop_rx_bytes(&mut self, n: usize) {
        self.drop_rx = self.drop_rx.saturating_add(n);
    }

    /// Presses (true) or releases the emergency stop input. Pressed, it
    /// latches fault 8 and the arm holds; the fault can be reset only once
    /// it is released.
    pub fn set_estop(&mut self, pressed: bool) {
        self.estop = pressed;
        if pressed {
            self.latch(FaultCode::ESTOP, None, 0);
        }
    }

    /// Asks the shell to close the port (it reads [`Self::port_close_requested`]).
    /// Queued bytes are discarded both ways, as a closed line loses them.
    pub fn request_port_close(&mut self) {
        self.close_requested = true;
        self.tx.clear();
        self.rx.clear();
    }

    /// The shell should close (and keep closed) the port.
    pub fn port_close_requested(&self) -> bool {
        self.close_requested
    }

    /// The shell reopened the port: the servo resumes sending, and its
    /// decoder hunts for the next delimiter.
    pub fn port_reopened(&mut self) {
        self.close_requested = false;
        self.decoder.reset();
    }

    // --- the servo loop ----------------------------------------------------

    /// One servo period: takes the bytes the host wrote since the last tick
    /// and the arm's true angles (rad), returns the motor torques to apply
    /// until the next tick (N·m, within the torque limits).
    pub fn tick(
        &mut self,
        host_bytes: &[u8],
        q_true: &[f64; MERLIN_JOINTS],
    ) -> [f64; MERLIN_JOINTS] {
        let now = self.now_ns();
        if !self.close_requested {
            let skip = self.drop_rx.min(host_bytes.len());
            self.drop_rx -= skip;
            self.stats.rx_bytes_dropped += skip as u64;
            self.rx.push(&host_bytes[skip..], now);
        }
        self.latch_encoders(q_true);

        let mut chunk = [0u8; 64];
        loop {
            let n = self.rx.pop_due(now, &mut chunk);
            if n == 0 {
                break;
            }
            for &byte in &chunk[..n] {
                if let Some(event) = self.decoder.push(byte) {
                    self.handle(event, now);
                }
            }
        }

        if self.mode == ServoMode::Tracking
            && self.enabled
            && now.saturating_sub(self.last_command_ns)
                > u64::from(SERVO_COMMAND_TIMEOUT_MS) * 1_000_000
        {
            let ms = (now - self.last_command_ns) / 1_000_000;
            self.latch(
                FaultCode::COMMAND_TIMEOUT,
                None,
                i32::try_from(ms).unwrap_or(i32::MAX),
            );
        }

        self.advance_setpoint();
        let torque = self
            .servos
            .update(&self.q_meas, &self.setpoint, &self.setpoint_rate);

        let idle = u64::from(IDLE_PERIOD_MS) * 1_000_000;
        if self
            .last_state_ns
            .is_none_or(|t| now.saturating_sub(t) >= idle)
        {
            self.send_heartbeat(now);
            self.send_state(now);
        }
        self.tick += 1;
        torque
    }

    /// Moves the servo's bytes whose last bit has left by `until_ns` into
    /// `out` (call after [`Self::tick`] with the end of the period); returns
    /// how many. Bytes that do not fit in `out` leave on the next call.
    pub fn transmit(&mut self, until_ns: u64, out: &mut [u8]) -> usize {
        if self.close_requested {
            // A closed port loses what the servo sends meanwhile; draining
            // keeps stale frames from flooding out after a reopen.
            while self.tx.pop_due(until_ns, out) > 0 {}
            return 0;
        }
        let mut n = self.tx.pop_due(until_ns, out);
        if self.drop_tx > 0 {
            let drop = self.drop_tx.min(n);
            out.copy_within(drop..n, 0);
            n -= drop;
            self.drop_tx -= drop;
            self.stats.tx_bytes_dropped += drop as u64;
        }
        n
    }

    fn latch_encoders(&mut self, q_true: &[f64; MERLIN_JOINTS]) {
        match self.cfg.servo.scale.to_counts(q_true) {
            Ok(c) => {
                self.counts = c;
                self.joint_faults = 0;
            }
            Err(e) => {
                // Keep the last good reading; the fault stops the arm.
                self.joint_faults |= 1 << e.joint;
                let value = self.counts[e.joint];
                self.latch(FaultCode::ENCODER, Some(e.joint as u8), value);
            }
        }
        self.q_meas = self.cfg.servo.scale.to_rad(&self.counts);
    }

    fn advance_setpoint(&mut self) {
        if self.mode != ServoMode::Tracking || self.interp_left == 0 {
            self.setpoint_rate = [0.0; MERLIN_JOINTS];
            return;
        }
        self.interp_left -= 1;
        if self.interp_left == 0 {
            self.setpoint = self.interp_target;
            self.setpoint_rate = [0.0; MERLIN_JOINTS];
        } else {
            let dt = self.cfg.servo.period_s();
            for j in 0..MERLIN_JOINTS {
                self.setpoint[j] += self.setpoint_rate[j] * dt;
            }
        }
    }

    fn hold_measured(&mut self, mode: ServoMode) {
        if self.mode != mode {
            self.setpoint = self.q_meas;
            self.mode = mode;
        }
        self.stop_interpolation();
    }

    fn stop_interpolation(&mut self) {
        self.interp_left = 0;
        self.setpoint_rate = [0.0; MERLIN_JOINTS];
        self.last_target = None;
    }

    fn latch(&mut self, code: FaultCode, joint: Option<u8>, value: i32) {
        let bit = fault_bit(code);
        if self.latched & bit != 0 {
            return;
        }
        self.latched |= bit;
        self.mode = ServoMode::Faulted;
        self.stop_interpolation();
        let fault = Fault {
            code,
            joint,
            servo_tick: self.tick as u32,
            value,
        };
        self.send(&Message::Fault(fault), self.now_ns());
        self.stats.faults_sent += 1;
    }

    fn reset_faults(&mut self) {
        let mut keep = 0u16;
        if matches!(
            self.host_handshake,
            Some(Err(HandshakeError::ProtocolVersion { .. }))
        ) {
            keep |= fault_bit(FaultCode::PROTOCOL_VERSION);
        }
        if matches!(
            self.host_handshake,
            Some(Err(HandshakeError::ScaleMismatch { .. }))
        ) {
            keep |= fault_bit(FaultCode::SCALE_MISMATCH);
        }
        if self.joint_faults != 0 {
            keep |= fault_bit(FaultCode::ENCODER);
        }
        if self.estop {
            keep |= fault_bit(FaultCode::ESTOP);
        }
        self.latched &= keep;
        if self.latched == 0 && self.mode == ServoMode::Faulted {
            // Resume from a hold at the setpoint the fault froze.
            self.mode = ServoMode::Hold;
        }
    }

    fn handle(&mut self, event: Event, now: u64) {
        // Damaged packets are only counted (by the decoder); the command
        // timeout covers a stream that stays bad.
        let Ok(received) = event else {
            return;
        };
        if received.seq_check == SeqCheck::Repeat {
            self.stats.repeats_discarded += 1;
            return;
        }
        match received.frame.message {
            Message::JointTargets(t) => self.on_targets(received.frame.seq, &t, now),
            Message::HostHeartbeat(hb) => self.on_heartbeat(&hb),
            // The decoder accepts host→servo frames only.
            Message::JointState(_) | Message::ServoHeartbeat(_) | Message::Fault(_) => {}
        }
    }

    fn on_heartbeat(&mut self, hb: &Heartbeat) {
        self.stats.host_heartbeats += 1;
        let verdict = hb.check(&self.cfg.servo.scale);
        self.host_handshake = Some(verdict);
        match verdict {
            Ok(()) => {
                if (1..=1_000_000).contains(&hb.period_us) {
                    self.host_period_us = Some(hb.period_us);
                }
            }
            Err(HandshakeError::ProtocolVersion { peer }) => {
                self.latch(FaultCode::PROTOCOL_VERSION, None, i32::from(peer));
            }
            Err(HandshakeError::ScaleMismatch { peer, .. }) => {
                self.latch(FaultCode::SCALE_MISMATCH, None, i32::from(peer));
            }
        }
    }

    fn on_targets(&mut self, seq: u8, t: &JointTargets, now: u64) {
        self.stats.targets_received += 1;
        self.last_command_ns = now;
        if t.flags.reset_faults() {
            self.reset_faults();
        }
        if self.latched != 0 {
            // Faulted: targets ignored until the faults are reset.
        } else if !t.flags.enable() {
            self.enabled = false;
            self.hold_measured(ServoMode::Disabled);
            self.accept(seq);
        } else if t.flags.hold() {
            self.enabled = true;
            self.hold_measured(ServoMode::Hold);
            self.accept(seq);
        } else if self.check_targets(&t.targets) {
            self.enabled = true;
            self.start_tracking(&t.targets);
            self.accept(seq);
        } else {
            self.stats.targets_rejected += 1;
        }
        self.send_state(now);
    }

    fn accept(&mut self, seq: u8) {
        self.ack_seq = Some(seq);
        self.stats.targets_accepted += 1;
    }

    /// Range and step checks; latches the fault and returns false on failure.
    fn check_targets(&mut self, targets: &[i32; MERLIN_JOINTS]) -> bool {
        let scale = self.cfg.servo.scale;
        let rad = scale.to_rad(targets);
        for j in 0..MERLIN_JOINTS {
            if !self.cfg.limits[j].contains(rad[j]) {
                self.latch(FaultCode::TARGET_OUT_OF_RANGE, Some(j as u8), targets[j]);
                return false;
            }
        }
        let reference = match (self.mode, self.last_target) {
            (ServoMode::Tracking, Some(last)) => last,
            // Not tracking yet: the step is measured from the hold position.
            _ => match scale.to_counts(&self.setpoint) {
                Ok(c) => c,
                Err(_) => self.counts,
            },
        };
        let max_step = scale
            .counts_per_rad()
            .map(|c| c * self.cfg.servo.max_target_step_rad);
        for j in 0..MERLIN_JOINTS {
            let step = i64::from(targets[j]) - i64::from(reference[j]);
            if step.unsigned_abs() as f64 > max_step[j] {
                let value =
                    i32::try_from(step).unwrap_or(if step > 0 { i32::MAX } else { i32::MIN });
                self.latch(FaultCode::TARGET_STEP, Some(j as u8), value);
                return false;
            }
        }
        true
    }

    fn start_tracking(&mut self, targets: &[i32; MERLIN_JOINTS]) {
        let target = self.cfg.servo.scale.to_rad(targets);
        // A new target before the last one was reached continues from where
        // the interpolation is, so the setpoint never jumps.
        self.mode = ServoMode::Tracking;
        let ticks = match self.host_period_us {
            Some(us) => (f64::from(us) / f64::from(self.cfg.servo.period_us))
                .round()
                .max(1.0) as u32,
            None => 1,
        };
        let span = f64::from(ticks) * self.cfg.servo.period_s();
        self.setpoint_rate = std::array::from_fn(|j| (target[j] - self.setpoint[j]) / span);
        self.interp_target = target;
        self.interp_left = ticks;
        self.last_target = Some(*targets);
    }

    fn send(&mut self, message: &Message, now: u64) {
        let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
        // The writer is ServoToHost and the buffer holds the largest frame, so
        // encoding a servo message cannot fail; a failure would only lose it.
        if let Ok(n) = self.writer.encode(message, &mut buf) {
            self.tx.push(&buf[..n], now);
        }
    }

    fn send_state(&mut self, now: u64) {
        let state = JointState {
            servo_tick: self.tick as u32,
            status: self.status(),
            ack_seq: self.ack_seq.unwrap_or(0),
            positions: self.counts,
        };
        self.send(&Message::JointState(state), now);
        self.stats.states_sent += 1;
        self.last_state_ns = Some(now);
    }

    fn send_heartbeat(&mut self, now: u64) {
        let hb = Heartbeat::new(
            &self.cfg.servo.scale,
            self.cfg.servo.period_us,
            (now / 1_000_000) as u32,
        );
        self.send(&Message::ServoHeartbeat(hb), now);
        self.stats.heartbeats_sent += 1;
    }
}
