//! The process shell: [`SlaveWorld`] under the harness as a periodic source
//! (in lockstep, the system's clock), serving the servo end of the Merlin
//! link on a pseudo-terminal and publishing `hw/jr3/raw` and `sim/truth`.
//!
//! - **lockstep** (link contract, docs/architecture.md §4): step k ≥ 1
//!   waits until the newest `slave/<slave>/state` has tick ≥ m (the last link
//!   tick ≤ k − 1), reads from the pty until it has read, in total, that
//!   state's `host_tx_bytes` (0.5 s guard), steps, writes every servo byte,
//!   then publishes tick k with `servo_tx_bytes` = the running total.
//!   Without a `merlin-link` service nothing is waited for.
//! - **realtime**: the harness wakes at the system rate; each wake steps the
//!   world until its tick passes the harness's (at most
//!   [`MAX_CATCH_UP_NS`] of world time; further behind, the world pauses:
//!   ticks are skipped and counted, and a pause beyond [`STALL_FAULT_NS`]
//!   is reported as the machine stalling), reading whatever host bytes are
//!   there and never waiting.
//!
//! - **the master site** (only when the scenario's command source is the
//!   master: [`SimSetup::master`]): every tick also steps the FreFlex and its
//!   operator ([`FreflexWorld`]) with the latest `hw/<master>/motor` and
//!   publishes `hw/<master>/io` before `sim/truth` (which then carries the
//!   hand wrench and the FreFlex joints). In lockstep with a `master-rt`
//!   service, step k ≥ 1 also waits until the newest motor command has tick
//!   ≥ the last master-rt tick ≤ k − 1, like the link; without one nothing
//!   is waited for and the amplifiers' watchdog keeps the motors off.
//!
//! Start-up from files (`reflex service sim`) is [`crate::launch`].

use std::fmt::Write as _;
use std::time::Duration;

use reflex_msgs::{FreflexIo, Jr3Raw, MotorCommand, Pose, SimTruth, SlaveState, Wrench6};
use reflex_runtime::harness::{Service, ServiceError, StepContext, Trigger};
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemNode};

use crate::freflex::FreflexWorld;
use crate::inject::FaultPlan;
use crate::pty::SimPty;
use crate::world::{SlaveWorld, WorldOutputs};
use reflex_scenario::world::FaultConfig;

mod serial;

/// The link service whose state paces the sim in lockstep.
pub const LINK_SERVICE: &str = "merlin-link";
/// The master real-time service whose motor commands pace the sim in lockstep.
pub const MASTER_SERVICE: &str = "master-rt";
pub use crate::catch_up::{MAX_CATCH_UP_NS, STALL_FAULT_NS, catch_up_skip};
/// Lockstep: longest wait for the host's bytes (only a restarted peer needs it).
pub const BYTE_GUARD: Duration = Duration::from_millis(500);
/// Lockstep: one blocking read waits at most this long before re-checking.
const READ_SLICE: Duration = Duration::from_millis(2);
/// Host bytes taken per step at most (a 250 Hz link cycle is ~40 bytes).
pub const RX_BUFFER_BYTES: usize = 4096;
/// Repeated warnings of one kind are logged at most this often.
const WARN_INTERVAL_NS: u64 = 5_000_000_000;

/// Logs at most once per [`WARN_INTERVAL_NS`] of the step's time (simulated
/// time in lockstep, so a run's log does not depend on the machine's speed).
#[derive(Debug, Default)]
struct Throttle {
    next_ns: u64,
}

impl Throttle {
    fn ready(&mut self, now: u64) -> bool {
        if now < self.next_ns {
            return false;
        }
        self.next_ns = now + WARN_INTERVAL_NS;
        true
    }
}

/// Everything the shell runs, built by [`run`](crate::launch::run) from files or by a test.
#[derive(Debug)]
pub struct SimSetup {
    /// The simulated arm and its environment.
    pub world: SlaveWorld,
    /// `[[world.faults]]`.
    pub faults: Vec<FaultConfig>,
    /// Seed of the garbage stream (the world's `seed`).
    pub seed: u64,
    /// The pseudo-terminal the servo end of the link is served on.
    pub pty: SimPty,
    /// Lockstep: base ticks per step of the link service that paces the sim
    /// (`round(system rate / merlin-link rate)`); `None`: nothing to wait for.
    pub ticks_per_step: Option<u64>,
    /// The scenario file (for errors), or a description of the default world.
    pub origin: String,
    /// The master site, when the scenario's command source is the master.
    pub master: Option<MasterSetup>,
}

/// The simulated master site of a [`SimSetup`].
#[derive(Debug)]
pub struct MasterSetup {
    /// The FreFlex and its operator (stepped at the system tick).
    pub world: FreflexWorld,
    /// Lockstep: base ticks per step of the `master-rt` service whose motor
    /// commands pace the sim (`round(system rate / master-rt rate)`);
    /// `None`: nothing to wait for.
    pub ticks_per_step: Option<u64>,
}

/// The master site's ports and state.
struct MasterSim {
    world: FreflexWorld,
    io: Publisher<FreflexIo>,
    motor: Subscriber<MotorCommand>,
    /// Lockstep with master-rt: its ticks per step.
    wait: Option<u64>,
    /// Newest motor command consumed: (seq, tick).
    newest: Option<(u64, u64)>,
    /// A command consumed but not yet handed to the amplifiers.
    pending: Option<MotorCommand>,
    /// The initial state has been published (tick 0 is not stepped).
    started: bool,
    restarts: u64,
}

impl MasterSim {
    /// Consumes every available motor command; the newest wins. A `seq` that
    /// does not grow means master-rt restarted (logged).
    fn consume(&mut self) -> Result<(), ServiceError> {
        let (newest, pending, restarts) = (&mut self.newest, &mut self.pending, &mut self.restarts);
        self.motor.drain(|m| {
            let (seq, tick) = (m.header.seq, m.header.tick);
            if let Some((last, _)) = *newest
                && seq <= last
            {
                *restarts += 1;
                tracing::warn!(seq, tick, "master-rt restarted: motor commands start over");
            }
            *newest = Some((seq, tick));
            *pending = Some(*m);
        })?;
        Ok(())
    }

    /// Lockstep: the motor command of the last master-rt tick ≤ `tick` − 1
    /// has been consumed.
    fn ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        let Some(n) = self.wait else {
            return Ok(true);
        };
        if tick == 0 {
            return Ok(true);
        }
        let m = (tick - 1) / n * n;
        self.consume()?;
        Ok(self.newest.is_some_and(|(_, t)| t >= m))
    }

    /// One master tick: the newest command to the amplifiers, a step (none
    /// before the initial state is out), `hw/<master>/io` published.
    fn tick(&mut self, stamp: Stamp) -> Result<(), ServiceError> {
        self.consume()?;
        if let Some(m) = self.pending.take() {
            self.world.command(&m.torque, m.enable);
        }
        if self.started {
            self.world.step();
        }
        self.started = true;
        let out = self.world.outputs();
        self.io.publish(stamp, |io| {
            io.motor_angle = out.motor_angle;
            io.deadman = out.switches.deadman;
            io.index = out.switches.index;
            io.reflect = out.switches.reflect;
        })?;
        Ok(())
    }
}

/// Byte accounting of the host side (lockstep).
#[derive(Debug, Default, Clone, Copy)]
struct Peer {
    /// Newest state consumed: (seq, tick, host_tx_bytes).
    newest: Option<(u64, u64, u64)>,
    /// Host bytes read since the current peer opened the port.
    read: u64,
    restarts: u64,
}

/// The sim service.
pub struct SimService {
    world: SlaveWorld,
    out: WorldOutputs,
    faults: FaultPlan,
    pty: SimPty,
    jr3: Publisher<Jr3Raw>,
    truth: Publisher<SimTruth>,
    /// Lockstep with a link service: its state and its ticks per step.
    link: Option<(Subscriber<SlaveState>, u64)>,
    /// The master site, if simulated.
    master: Option<MasterSim>,
    clock: ClockMode,
    rx: [u8; RX_BUFFER_BYTES],
    peer: Peer,
    /// Bytes written to the pty since start (`SimTruth::servo_tx_bytes`).
    servo_tx: u64,
    /// Servo bytes the pty would not take (nobody draining it, or closed).
    tx_lost: u64,
    /// Next tick to publish.
    next_tick: u64,
    /// Realtime: ticks not simulated because the sim fell too far behind.
    skipped_ticks: u64,
    origin: String,
    warn_guard: Throttle,
    warn_tx: Throttle,
    warn_io: Throttle,
    warn_skip: Throttle,
    /// Realtime: world steps one wake may run ([`MAX_CATCH_UP_NS`] in ticks).
    max_catch_up_steps: u64,
    /// The system tick, ns.
    tick_ns: u64,
}

impl SimService {
    /// Ports on `node`. Refuses a world whose servo period differs from the
    /// system tick (the sim steps the world once per tick).
    pub fn new(node: &SystemNode, setup: SimSetup) -> Result<Self, ServiceError> {
        let world_ns = setup.world.tick_period_ns();
        let tick_ns = node.context().tick_period_ns();
        if world_ns != tick_ns {
            return Err(ServiceError::Failed(format!(
                "{}: world.merlin.servo.period_us: the servo period is {} µs but the system \
                 ticks every {} µs (rate_hz = {}); the sim steps the world once per tick, so \
                 they must be equal",
                setup.origin,
                world_ns as f64 / 1e3,
                tick_ns as f64 / 1e3,
                node.context().tick_rate_hz
            )));
        }
        let link = match (node.clock(), setup.ticks_per_step) {
            (ClockMode::Lockstep, Some(n)) => Some((Subscriber::new(node)?, n.max(1))),
            _ => None,
        };
        let master = match setup.master {
            None => None,
            Some(m) => {
                let master_ns = m.world.tick_ns();
                if master_ns != tick_ns {
                    return Err(ServiceError::Failed(format!(
                        "{}: the FreFlex is stepped every {} µs but the system ticks every {} µs",
                        setup.origin,
                        master_ns as f64 / 1e3,
                        tick_ns as f64 / 1e3
                    )));
                }
                Some(MasterSim {
                    world: m.world,
                    io: Publisher::new(node)?,
                    motor: Subscriber::new(node)?,
                    wait: match node.clock() {
                        ClockMode::Lockstep => m.ticks_per_step.map(|n| n.max(1)),
                        ClockMode::Realtime => None,
                    },
                    newest: None,
                    pending: None,
                    started: false,
                    restarts: 0,
                })
            }
        };
        Ok(Self {
            faults: FaultPlan::new(&setup.faults, world_ns, setup.seed),
            world: setup.world,
            out: WorldOutputs::default(),
            pty: setup.pty,
            jr3: Publisher::new(node)?,
            truth: Publisher::new(node)?,
            link,
            master,
            clock: node.clock(),
            rx: [0; RX_BUFFER_BYTES],
            peer: Peer::default(),
            servo_tx: 0,
            tx_lost: 0,
            next_tick: 0,
            skipped_ticks: 0,
            origin: setup.origin,
            warn_guard: Throttle::default(),
            warn_tx: Throttle::default(),
            warn_io: Throttle::default(),
            warn_skip: Throttle::default(),
            max_catch_up_steps: (MAX_CATCH_UP_NS / tick_ns.max(1)).max(1),
            tick_ns,
        })
    }

    /// The world (for tests and diagnostics).
    pub fn world(&self) -> &SlaveWorld {
        &self.world
    }

    /// The simulated FreFlex and operator, if any (for tests and diagnostics).
    pub fn master(&self) -> Option<&FreflexWorld> {
        self.master.as_ref().map(|m| &m.world)
    }

    /// Bytes written to the pty so far.
    pub fn servo_tx_bytes(&self) -> u64 {
        self.servo_tx
    }

    /// Host bytes read from the current peer so far.
    pub fn host_rx_bytes(&self) -> u64 {
        self.peer.read
    }

    /// Servo bytes the pty did not take.
    pub fn tx_lost_bytes(&self) -> u64 {
        self.tx_lost
    }

    /// The pty is still open (a `close_port` fault closes it).
    pub fn port_open(&self) -> bool {
        self.pty.is_open()
    }

    /// One world tick: faults due, host bytes in, step, servo bytes out,
    /// close the port if asked, publish with `stamp`.
    fn tick(&mut self, stamp: Stamp) -> Result<(), ServiceError> {
        let now_ns = stamp.stamp_ns;
        self.faults.apply_due(&mut self.world, |tick, kind| {
            if kind.is_jr3() {
                tracing::warn!(tick, fault = kind.name(), ?kind, "JR3 fault injected");
            } else {
                tracing::warn!(tick, fault = kind.name(), ?kind, "serial fault injected");
            }
        });
        if self.faults.take_reopen() {
            self.reopen_port(stamp.tick, now_ns);
        }
        let n = match (self.clock, &self.link) {
            (ClockMode::Lockstep, Some(_)) => self.read_counted(now_ns),
            _ => self.read_now(now_ns),
        };
        self.world.step(&self.rx[..n], &mut self.out);
        self.write_servo_bytes(stamp.tick, now_ns);

        if let Some(m) = &mut self.master {
            m.tick(stamp)?;
        }
        let master = self.master.as_ref().map(|m| m.world.outputs());
        let out = &self.out;
        // A JR3 fault acts on what the board delivers; a silent sensor's
        // sample keeps the stamp of its last measurement, so it ages.
        let jr3_fault = self.faults.jr3_fault();
        let count_limit = self.world.jr3().calibration().count_limit();
        let (jr3, taken_ns) = self
            .faults
            .deliver_jr3(&out.jr3, stamp.stamp_ns, count_limit);
        if jr3_fault.is_some() && self.faults.jr3_fault().is_none() {
            tracing::warn!(tick = stamp.tick, fault = ?jr3_fault, "JR3 fault over");
        }
        let jr3_stamp = if taken_ns == stamp.stamp_ns {
            stamp
        } else {
            Stamp {
                stamp_ns: taken_ns,
                source_stamp_ns: taken_ns,
                ..stamp
            }
        };
        self.jr3.publish(jr3_stamp, |r| {
            r.counts = jr3.counts;
            r.status = jr3.status;
        })?;
        let t = &out.truth;
        let servo_tx = self.servo_tx;
        self.truth.publish(stamp, |s| {
            s.contact_wrench_crf = Wrench6::from_array(t.contact_wrench_crf);
            s.merlin_q = t.q;
            s.merlin_qd = t.qd;
            s.mrf_pose = Pose {
                position: t.mrf_position_crf,
                orientation: t.mrf_orientation_crf,
            };
            s.in_contact = t.in_contact;
            s.servo_tx_bytes = servo_tx;
            if let Some(m) = master {
                s.hand_wrench = Wrench6::from_array(m.hand_wrench);
                s.freflex_q = m.q;
                s.freflex_qd = m.qd;
            }
        })?;
        self.next_tick = stamp.tick + 1;
        Ok(())
    }
}

impl Service for SimService {
    fn init(&mut self, _node: &SystemNode) -> Result<(), ServiceError> {
        tracing::info!(
            pty = %self.pty.slave_path().display(),
            link = %self.pty.link_path().display(),
            baud = self.pty.baud(),
            surfaces = self.world.contact().surfaces().len(),
            faults = self.faults.pending(),
            link_ticks_per_step = self.link.as_ref().map(|(_, n)| *n),
            master = self.master.is_some(),
            master_ticks_per_step = self.master.as_ref().and_then(|m| m.wait),
            world = %self.origin,
            "sim serving the Merlin servo link"
        );
        Ok(())
    }

    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Periodic
    }

    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        if let Some(m) = &mut self.master
            && !m.ready(tick)?
        {
            return Ok(false);
        }
        let Some((_, n)) = &self.link else {
            return Ok(true);
        };
        if tick == 0 {
            return Ok(true);
        }
        let m = (tick - 1) / n * n;
        self.consume_states()?;
        Ok(self.peer.newest.is_some_and(|(_, t, _)| t >= m))
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.jr3.update_connections();
        self.truth.update_connections();
        if let Some(m) = &mut self.master {
            m.io.update_connections();
            m.consume()?;
        }
        self.consume_states()
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        match self.clock {
            // inputs_ready has just taken in the link's states of this tick.
            ClockMode::Lockstep => self.tick(cx.stamp()),
            ClockMode::Realtime => {
                let target = cx.tick();
                if target < self.next_tick {
                    return Ok(());
                }
                let skip = catch_up_skip(self.next_tick, target, self.max_catch_up_steps);
                if skip > 0 {
                    self.skipped_ticks += skip;
                    self.next_tick += skip;
                    let paused_ns = skip * self.tick_ns;
                    if paused_ns > STALL_FAULT_NS {
                        // A fixed-size text: no allocation in the step.
                        let mut reason = reflex_msgs::ReasonText::new();
                        let _ = write!(
                            reason,
                            "the machine stalled: the sim woke {} ms late and the world paused (bound {} ms)",
                            paused_ns / 1_000_000,
                            STALL_FAULT_NS / 1_000_000
                        );
                        cx.report_fault(reason.as_str());
                    }
                    if self.warn_skip.ready(cx.now_ns()) {
                        tracing::warn!(
                            paused_ms = paused_ns / 1_000_000,
                            skipped_total = self.skipped_ticks,
                            "the sim woke late: the world paused (ticks skipped, not replayed)"
                        );
                    }
                }
                let now = cx.stamp();
                while self.next_tick <= target {
                    self.tick(Stamp {
                        tick: self.next_tick,
                        ..now
                    })?;
                }
                Ok(())
            }
        }
    }

    /// Link states and motor commands lost, plus world ticks skipped in realtime.
    fn lost_samples(&self) -> u64 {
        self.link.as_ref().map_or(0, |(s, _)| s.lost_samples())
            + self.master.as_ref().map_or(0, |m| m.motor.lost_samples())
            + self.skipped_ticks
    }

    fn shutdown(&mut self) -> Result<(), ServiceError> {
        self.pty.close();
        tracing::info!(
            ticks = self.world.tick_count(),
            servo_tx_bytes = self.servo_tx,
            host_rx_bytes = self.peer.read,
            tx_lost_bytes = self.tx_lost,
            peer_restarts = self.peer.restarts,
            master_ticks = self.master.as_ref().map(|m| m.world.outputs().tick),
            amplifier_watchdog_trips = self.master.as_ref().map(|m| m.world.amplifiers().trips()),
            master_rt_restarts = self.master.as_ref().map(|m| m.restarts),
            "sim stopped; pty link removed"
        );
        Ok(())
    }
}
