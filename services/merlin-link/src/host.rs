//! The host end of the Merlin link protocol (docs/merlin-link.md §5–§6) as a
//! pure state machine: bytes in, bytes out, the time passed in. No I/O, no
//! clock, no allocation per cycle.
//!
//! Phases: [`LinkPhase::Connecting`] (a `HostHeartbeat` at once and every
//! `IDLE_PERIOD_MS`, until a `ServoHeartbeat` passes `Heartbeat::check`) →
//! [`LinkPhase::Anchoring`] (wait for a `JointState`, then the caller sets
//! its commanded angles to the measured ones) → [`LinkPhase::Streaming`]
//! (one `JointTargets` per cycle, each answered by a `JointState`).
//!
//! Faults latch and make every `JointTargets` carry HOLD. A state timeout,
//! a servo restart or a port failure also drops the link back to
//! Connecting (a fresh handshake). A latched fault clears only once the
//! system has been in FAULT and left it (`reflex reset`) while the link is
//! alive: the link then re-anchors and sends RESET_FAULTS once.

use reflex_merlin_proto::{
    DEFAULT_SERVO_PERIOD_US, DecodeError, Decoder, DecoderStats, Direction, EncoderScale, Event,
    Fault, FrameWriter, HOST_STATE_TIMEOUT_MS, Heartbeat, IDLE_PERIOD_MS, JointState, JointTargets,
    MAX_FRAME_WIRE_BYTES, Message, SeqCheck, ServoStatus, TargetFlags,
};
use reflex_status::MERLIN_JOINTS;

pub use crate::fault::LinkFault;

/// Bytes one cycle can write at most (a heartbeat or a `JointTargets`;
/// room for two frames).
pub const TX_CAPACITY: usize = 2 * MAX_FRAME_WIRE_BYTES;

const MS: u64 = 1_000_000;
const STATE_TIMEOUT_NS: u64 = HOST_STATE_TIMEOUT_MS as u64 * MS;
const IDLE_NS: u64 = IDLE_PERIOD_MS as u64 * MS;
/// No servo frame for this long means nothing answers on the port: two
/// heartbeat periods of an idle servo.
pub const SERVO_SILENT_NS: u64 = 2 * IDLE_NS;
/// Damaged frames are logged at most once per this interval (the counters
/// keep the exact numbers).
const LOG_INTERVAL_NS: u64 = 1_000 * MS;

/// Where the handshake stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkPhase {
    /// Sending heartbeats, waiting for a matching `ServoHeartbeat`.
    Connecting,
    /// Handshake done, waiting for a `JointState` to anchor to.
    Anchoring,
    /// One `JointTargets` out and one `JointState` back per cycle.
    Streaming,
}

/// The latest valid `JointState`, converted.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Measurement {
    /// Measured joint angles, rad.
    pub q: [f64; MERLIN_JOINTS],
    /// Joint rates differenced over the servo's tick count, rad/s (0 until
    /// two states arrived).
    pub qd: [f64; MERLIN_JOINTS],
    /// The raw encoder counts.
    pub counts: [i32; MERLIN_JOINTS],
    /// Servo tick the encoders were latched at.
    pub servo_tick: u32,
    /// The servo's status bits (enabled, holding, tracking, fault latched, at limit).
    pub status: ServoStatus,
}

/// What [`HostLink::update`] asks of the caller.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct HostEvents {
    /// Set the commanded angles to these measured ones (rad): the link
    /// anchored, or a hold ended.
    pub anchor: Option<[f64; MERLIN_JOINTS]>,
    /// A latched fault was cleared (the operator reset the system).
    pub cleared: bool,
}

/// Log rate limiter in host time.
#[derive(Clone, Copy, Debug, Default)]
struct RateLimit {
    next_ns: u64,
    suppressed: u64,
}

impl RateLimit {
    /// `Some(suppressed since the last line)` when a line may be logged now.
    fn allow(&mut self, now_ns: u64) -> Option<u64> {
        if now_ns >= self.next_ns {
            self.next_ns = now_ns.saturating_add(LOG_INTERVAL_NS);
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

/// The host's protocol state machine.
#[derive(Clone, Debug)]
pub struct HostLink {
    scale: EncoderScale,
    link_period_ns: u64,
    decoder: Decoder,
    writer: FrameWriter,
    phase: LinkPhase,
    fault: Option<LinkFault>,
    /// Latched since the last [`Self::take_fresh_fault`].
    fresh_fault: Option<LinkFault>,
    /// The system was seen in FAULT since `fault` latched.
    system_fault_seen: bool,
    /// HOLD was set in the last `JointTargets` decision.
    holding: bool,
    start_ns: Option<u64>,
    last_heartbeat_ns: Option<u64>,
    /// When the last valid servo frame (any message) arrived.
    last_frame_ns: Option<u64>,
    servo_heartbeat: Option<Heartbeat>,
    servo_period_ns: u64,
    measured: Option<Measurement>,
    /// The previous state is a valid base for differencing.
    differencing: bool,
    last_state_ns: u64,
    last_servo_fault: Option<Fault>,
    reset_pending: bool,
    /// After RESET_FAULTS, FAULT_LATCHED in replies to older frames is
    /// ignored until a clean state arrives or this time passes.
    reset_grace_until: Option<u64>,
    last_targets: Option<[i32; MERLIN_JOINTS]>,
    states_received: u64,
    decode_log: RateLimit,
}

impl HostLink {
    /// A link at start-up, Connecting. `scale` is this end's encoder scaling
    /// (checked against the servo's fingerprint); `link_period_ns` the
    /// cycle, announced in the heartbeat.
    pub fn new(scale: EncoderScale, link_period_ns: u64) -> Self {
        Self {
            scale,
            link_period_ns,
            decoder: Decoder::new(Direction::ServoToHost),
            writer: FrameWriter::new(Direction::HostToServo),
            phase: LinkPhase::Connecting,
            fault: None,
            fresh_fault: None,
            system_fault_seen: false,
            holding: false,
            start_ns: None,
            last_heartbeat_ns: None,
            last_frame_ns: None,
            servo_heartbeat: None,
            servo_period_ns: u64::from(DEFAULT_SERVO_PERIOD_US) * 1000,
            measured: None,
            differencing: false,
            last_state_ns: 0,
            last_servo_fault: None,
            reset_pending: false,
            reset_grace_until: None,
            last_targets: None,
            states_received: 0,
            decode_log: RateLimit::default(),
        }
    }

    /// Where the handshake stands.
    pub fn phase(&self) -> LinkPhase {
        self.phase
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<LinkFault> {
        self.fault
    }

    /// The latest valid `JointState`.
    pub fn measured(&self) -> Option<&Measurement> {
        self.measured.as_ref()
    }

    /// Decoder counters (CRC, framing, sequence errors).
    pub fn decoder_stats(&self) -> &DecoderStats {
        self.decoder.stats()
    }

    /// Valid `JointState`s received since start.
    pub fn states_received(&self) -> u64 {
        self.states_received
    }

    /// The servo period from its heartbeat (default until one arrived), ns.
    pub fn servo_period_ns(&self) -> u64 {
        self.servo_period_ns
    }

    /// Streaming and a valid `JointState` arrived within the state timeout.
    pub fn alive(&self, now_ns: u64) -> bool {
        self.phase == LinkPhase::Streaming
            && now_ns.saturating_sub(self.last_state_ns) <= STATE_TIMEOUT_NS
    }

    /// No valid servo frame for [`SERVO_SILENT_NS`]: nothing answers on
    /// the port (closed, unplugged), unlike a servo that reports a fault or
    /// waits for a reset, which keeps sending its heartbeats.
    pub fn servo_silent(&self, now_ns: u64) -> bool {
        self.last_frame_ns
            .is_none_or(|t| now_ns.saturating_sub(t) > SERVO_SILENT_NS)
    }

    /// The last `JointTargets` carried (or the next will carry) HOLD.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// Latches `fault` unless one is latched already (the first is the
    /// cause). Targets carry HOLD from now on.
    pub fn latch(&mut self, fault: LinkFault) {
        if self.fault.is_some() {
            return;
        }
        tracing::error!(fault = %fault, "Merlin link fault latched");
        self.fault = Some(fault);
        self.fresh_fault = Some(fault);
        self.system_fault_seen = false;
        self.reset_pending = false;
        self.reset_grace_until = None;
    }

    /// The fault latched since the last call, if any.
    pub fn take_fresh_fault(&mut self) -> Option<LinkFault> {
        self.fresh_fault.take()
    }

    /// The port failed (read/write error, hang-up): latch and start over.
    pub fn port_failed(&mut self, kind: std::io::ErrorKind) {
        self.latch(LinkFault::Port(kind));
        self.restart_handshake();
    }

    /// The port was (re)opened: the decoder hunts for the next delimiter.
    pub fn port_reopened(&mut self) {
        self.decoder.reset();
        self.restart_handshake();
    }

    fn restart_handshake(&mut self) {
        self.phase = LinkPhase::Connecting;
        self.last_heartbeat_ns = None;
        self.differencing = false;
    }

    /// One cycle's receive half at host time `now_ns`: decodes `rx` (the
    /// bytes received since the last call), checks the state timeout, and
    /// clears a latched fault when the system left FAULT with the link alive.
    pub fn update(&mut self, now_ns: u64, rx: &[u8], system_fault: bool) -> HostEvents {
        let mut events = HostEvents::default();
        self.start_ns.get_or_insert(now_ns);
        for &byte in rx {
            if let Some(event) = self.decoder.push(byte) {
                self.handle(event, now_ns, &mut events);
            }
        }

        if self.phase == LinkPhase::Streaming {
            let elapsed = now_ns.saturating_sub(self.last_state_ns);
            if elapsed > STATE_TIMEOUT_NS {
                self.latch(LinkFault::StateTimeout {
                    elapsed_ms: elapsed / MS,
                });
                self.restart_handshake();
            }
        }
        if self.reset_grace_until.is_some_and(|t| now_ns > t) {
            self.reset_grace_until = None;
        }

        if self.fault.is_some() {
            if system_fault {
                self.system_fault_seen = true;
            } else if self.system_fault_seen && self.alive(now_ns) {
                tracing::info!(
                    fault = ?self.fault,
                    "Merlin link fault cleared by reset: re-anchoring, sending RESET_FAULTS"
                );
                self.fault = None;
                self.system_fault_seen = false;
                self.reset_pending = true;
                events.cleared = true;
            }
        }

        let hold = system_fault || self.fault.is_some();
        if self.phase == LinkPhase::Streaming && self.holding && !hold {
            // The servo held the position it measured on HOLD: start from
            // where the arm is, not from the commanded angles.
            if let Some(m) = &self.measured {
                events.anchor = Some(m.q);
            }
        }
        self.holding = hold;
        events
    }

    /// One cycle's transmit half: encodes this cycle's frame into `out`
    /// (at least [`TX_CAPACITY`] bytes) and returns its length. Streaming,
    /// `q_cmd` (rad) becomes the targets.
    pub fn transmit(&mut self, now_ns: u64, q_cmd: &[f64; MERLIN_JOINTS], out: &mut [u8]) -> usize {
        let message = match self.phase {
            LinkPhase::Connecting | LinkPhase::Anchoring => {
                if self
                    .last_heartbeat_ns
                    .is_some_and(|t| now_ns.saturating_sub(t) < IDLE_NS)
                {
                    return 0;
                }
                self.last_heartbeat_ns = Some(now_ns);
                let uptime_ms = now_ns.saturating_sub(self.start_ns.unwrap_or(now_ns)) / MS;
                let period_us = u32::try_from(self.link_period_ns / 1000).unwrap_or(u32::MAX);
                Message::HostHeartbeat(Heartbeat::new(&self.scale, period_us, uptime_ms as u32))
            }
            LinkPhase::Streaming => {
                let targets = match self.scale.to_counts(q_cmd) {
                    Ok(c) => c,
                    Err(e) => {
                        self.latch(LinkFault::Target(e));
                        self.holding = true;
                        self.last_targets
                            .or(self.measured.map(|m| m.counts))
                            .unwrap_or([0; MERLIN_JOINTS])
                    }
                };
                let mut flags = TargetFlags::empty()
                    .with(TargetFlags::ENABLE, true)
                    .with(TargetFlags::HOLD, self.holding);
                if self.reset_pending && !self.holding {
                    flags = flags.with(TargetFlags::RESET_FAULTS, true);
                    self.reset_pending = false;
                    self.reset_grace_until = Some(now_ns.saturating_add(STATE_TIMEOUT_NS));
                }
                self.last_targets = Some(targets);
                Message::JointTargets(JointTargets { flags, targets })
            }
        };
        // The writer sends host→servo frames and `out` is checked by the
        // caller's buffer size; a failure would only lose this cycle's frame.
        match self.writer.encode(&message, out) {
            Ok(n) => n,
            Err(e) => {
                tracing::error!(error = %e, "Merlin link: frame not encoded");
                0
            }
        }
    }

    fn handle(&mut self, event: Event, now_ns: u64, events: &mut HostEvents) {
        let received = match event {
            Ok(r) => r,
            Err(e) => {
                self.log_decode_error(now_ns, &e);
                return;
            }
        };
        self.last_frame_ns = Some(now_ns);
        match received.seq_check {
            SeqCheck::Repeat => return,
            SeqCheck::OutOfOrder => {
                self.latch(LinkFault::ServoRestart {
                    seq: received.frame.seq,
                });
                self.restart_handshake();
            }
            SeqCheck::First | SeqCheck::InOrder | SeqCheck::Gap { .. } => {}
        }
        match received.frame.message {
            Message::ServoHeartbeat(hb) => self.on_heartbeat(hb),
            Message::JointState(s) => self.on_state(&s, now_ns, events),
            Message::Fault(f) => {
                self.last_servo_fault = Some(f);
                self.latch(LinkFault::Servo {
                    code: f.code,
                    joint: f.joint,
                    value: f.value,
                });
            }
            // The decoder accepts servo→host frames only.
            Message::JointTargets(_) | Message::HostHeartbeat(_) => {}
        }
    }

    fn on_heartbeat(&mut self, hb: Heartbeat) {
        if let Some(prev) = self.servo_heartbeat
            && hb.uptime_ms < prev.uptime_ms
            && self.phase != LinkPhase::Connecting
        {
            self.latch(LinkFault::ServoRestart { seq: 0 });
            self.restart_handshake();
        }
        self.servo_heartbeat = Some(hb);
        match hb.check(&self.scale) {
            Ok(()) => {
                if (1..=1_000_000).contains(&hb.period_us) {
                    self.servo_period_ns = u64::from(hb.period_us) * 1000;
                }
                if self.phase == LinkPhase::Connecting {
                    self.phase = LinkPhase::Anchoring;
                }
            }
            Err(e) => {
                self.latch(LinkFault::Handshake(e));
                self.restart_handshake();
            }
        }
    }

    fn on_state(&mut self, s: &JointState, now_ns: u64, events: &mut HostEvents) {
        let q = self.scale.to_rad(&s.positions);
        let mut qd = [0.0; MERLIN_JOINTS];
        if let (true, Some(prev)) = (self.differencing, &self.measured) {
            let ticks = s.servo_tick.wrapping_sub(prev.servo_tick);
            if ticks == 0 || ticks > u32::MAX / 2 {
                qd = prev.qd;
            } else {
                let dt = f64::from(ticks) * self.servo_period_ns as f64 * 1e-9;
                for j in 0..MERLIN_JOINTS {
                    qd[j] = (q[j] - prev.q[j]) / dt;
                }
            }
        }
        self.measured = Some(Measurement {
            q,
            qd,
            counts: s.positions,
            servo_tick: s.servo_tick,
            status: s.status,
        });
        self.differencing = true;
        self.last_state_ns = now_ns;
        self.states_received += 1;

        if self.phase == LinkPhase::Anchoring {
            self.phase = LinkPhase::Streaming;
            events.anchor = Some(q);
        }
        if self.phase != LinkPhase::Streaming {
            return;
        }
        if !s.status.fault_latched() {
            self.reset_grace_until = None;
        } else if self.reset_grace_until.is_none() {
            self.latch(LinkFault::ServoLatched {
                status: s.status,
                last_code: self.last_servo_fault.map(|f| f.code),
            });
        }
    }

    fn log_decode_error(&mut self, now_ns: u64, e: &DecodeError) {
        if let Some(suppressed) = self.decode_log.allow(now_ns) {
            let stats = self.decoder.stats();
            tracing::warn!(
                error = %e,
                suppressed,
                crc_errors = stats.crc_errors,
                framing_errors = stats.framing_errors,
                "Merlin link: damaged frame from the servo"
            );
        }
    }
}
