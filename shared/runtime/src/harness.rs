//! The service harness (DESIGN §4): runs a [`Service`]'s `step` in either
//! clock mode, publishes its heartbeat, watches `system/state`, and stops
//! cleanly on SIGINT/SIGTERM.
//!
//! Guarantees:
//! - **Realtime, periodic source**: steps on an absolute `clock_nanosleep`
//!   timer at `rate_hz`; a wake-up or a step end later than one period past
//!   its deadline counts a deadline miss (missed periods are skipped, not
//!   caught up). `tick` counts base-rate periods since start (0, n, 2n, …, as in
//!   lockstep), `stamp_ns` is CLOCK_MONOTONIC at wake-up.
//! - **Realtime, triggered**: sleeps on the trigger's event; when woken, skips
//!   to the newest trigger sample (older ones count as misses) and steps once;
//!   a step that ends more than one period after the trigger's `stamp_ns`
//!   counts a miss. Other inputs are read as latest values by the service.
//! - **Lockstep, source**: it is the clock. Steps tick 0, n, 2n, … (n = base
//!   rate / service rate) as fast as possible, each only once
//!   [`Service::inputs_ready`] holds for that tick (the service checks its
//!   feedback inputs of the previous tick there). `stamp_ns = tick × period`.
//! - **Lockstep, triggered**: steps tick k exactly once per trigger sample of
//!   tick k, only once `inputs_ready(k)` holds; `stamp_ns = k × period`,
//!   `source_stamp_ns` copied from the trigger. Channels never drop (see
//!   [`crate::channel`]).
//! - Heartbeat on `system/health/<service>` at [`HEARTBEAT_HZ`] of wall time in
//!   both modes, also while waiting, plus a last one flagged
//!   `Health::STATUS_STOPPING` on a clean stop.
//! - `system/state` is drained while waiting and read before every step;
//!   [`StepContext::system`] gives its latest value.
//! - A stop request (SIGINT/SIGTERM, [`crate::stop::request`], or `max_ticks`
//!   reached) ends the loop within one wait slice (≤ 10 ms; a lockstep
//!   triggered service first steps the trigger samples already delivered
//!   whose inputs are ready); then
//!   [`Service::shutdown`] runs. Reaching `max_steps` flags the last
//!   heartbeat `Health::STATUS_FINISHED`: the supervisor then ends the run. An `Err` from `step` ends the run with that error.
//! - After warm-up, a cycle (wait, receive, step, publish, heartbeat) does no
//!   heap allocation (tested with a counting allocator).

use std::time::Duration;

use reflex_msgs::{Header, Health, ReasonText, Sample, SystemMode, SystemState};

use crate::channel::{ChannelError, Publisher, Stamp, Subscriber};
use crate::clock::{monotonic_ns, sleep_until_ns};
use crate::config::SystemConfig;
use crate::node::{Clock, NodeError, SystemContext, SystemNode};
use crate::{pinning, stop};

/// Heartbeat rate on `system/health/<service>`.
pub const HEARTBEAT_HZ: f64 = 100.0;
/// Longest single wait before the loop re-checks stop and heartbeat.
const WAIT_SLICE: Duration = Duration::from_millis(10);

/// A failure that ends a service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Channel(#[from] ChannelError),
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error("{0}")]
    Failed(String),
}

/// What paces a service.
pub enum Trigger<'a> {
    /// A periodic source: realtime on an absolute timer; in lockstep, the clock.
    Periodic,
    /// Steps when this input delivers a sample.
    Input(&'a mut dyn TriggerInput),
}

/// The part of a [`Subscriber`] the harness needs to wait on a trigger.
pub trait TriggerInput {
    /// Header of the next unconsumed sample, if any.
    fn next_header(&mut self) -> Result<Option<Header>, ChannelError>;
    /// Sleeps until notified or `timeout` passes.
    fn wait_for(&mut self, timeout: Duration) -> Result<bool, ChannelError>;
    /// Consumes all but the newest available sample; returns how many were dropped.
    fn skip_to_newest(&mut self) -> Result<u64, ChannelError>;
    /// Consumes available samples with `tick <= tick`.
    fn consume_through(&mut self, tick: u64) -> Result<(), ChannelError>;
}

impl<T: Sample> TriggerInput for Subscriber<T> {
    fn next_header(&mut self) -> Result<Option<Header>, ChannelError> {
        Ok(self.peek()?.map(|s| *s.header()))
    }
    fn wait_for(&mut self, timeout: Duration) -> Result<bool, ChannelError> {
        self.wait(timeout)
    }
    fn skip_to_newest(&mut self) -> Result<u64, ChannelError> {
        Subscriber::skip_to_newest(self)
    }
    fn consume_through(&mut self, tick: u64) -> Result<(), ChannelError> {
        while let Some(s) = self.peek()? {
            if s.header().tick > tick {
                break;
            }
            self.try_recv()?;
        }
        Ok(())
    }
}

/// A service: a pure `step` plus the declarations the harness needs.
pub trait Service {
    /// Called once after pinning/scheduling, before the first step.
    fn init(&mut self, _node: &SystemNode) -> Result<(), ServiceError> {
        Ok(())
    }
    /// What paces this service.
    fn trigger(&mut self) -> Trigger<'_>;
    /// Lockstep: true when every input needed to step `tick` has arrived (use
    /// [`Subscriber::has_tick`]). Realtime ignores it.
    fn inputs_ready(&mut self, _tick: u64) -> Result<bool, ServiceError> {
        Ok(true)
    }
    /// One cycle. Read inputs, compute, publish with `cx.stamp()`.
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError>;
    /// Called repeatedly while the harness waits (lockstep sources refresh
    /// their publishers' connections here, see [`Publisher::update_connections`]).
    fn idle(&mut self) -> Result<(), ServiceError> {
        Ok(())
    }
    /// Input samples lost so far (reported in the heartbeat).
    fn lost_samples(&self) -> u64 {
        0
    }
    /// Called once after the loop ends (also after a signal).
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        Ok(())
    }
}

/// Per-step information handed to [`Service::step`].
#[derive(Debug)]
pub struct StepContext {
    stamp: Stamp,
    clock: Clock,
    system: Option<SystemState>,
    fault: Option<ReasonText>,
}

impl StepContext {
    /// Header values for every sample published in this step.
    pub fn stamp(&self) -> Stamp {
        self.stamp
    }
    pub fn tick(&self) -> u64 {
        self.stamp.tick
    }
    pub fn clock(&self) -> Clock {
        self.clock
    }
    /// Latest `system/state`, if the supervisor has published one.
    pub fn system(&self) -> Option<&SystemState> {
        self.system.as_ref()
    }
    /// True when the system is latched in fault (control services hold).
    pub fn system_fault(&self) -> bool {
        self.system.is_some_and(|s| s.mode() == SystemMode::Fault)
    }
    /// Records a fault of this service (reported as `last_fault` in the
    /// heartbeat, flagged `Health::STATUS_FAULT`). No allocation.
    pub fn report_fault(&mut self, reason: &str) {
        self.fault = Some(ReasonText::from_str_truncating(reason));
    }
}

/// How the harness runs one service.
#[derive(Debug, Clone)]
pub struct HarnessOptions {
    /// Service name: node `reflex-<service>`, heartbeat `system/health/<service>`.
    pub service: String,
    pub context: SystemContext,
    /// Step rate of a periodic source; expected trigger rate of a triggered
    /// service (its deadline is one period).
    pub rate_hz: f64,
    pub core: Option<usize>,
    /// SCHED_FIFO priority (and mlockall) to attempt; `None`: leave scheduling alone.
    pub sched_fifo_priority: Option<i32>,
    /// Stop after this many steps (lockstep runs of fixed length).
    pub max_steps: Option<u64>,
    /// Install SIGINT/SIGTERM handlers (off in tests running several harnesses).
    pub handle_signals: bool,
}

impl HarnessOptions {
    pub fn new(service: impl Into<String>, context: SystemContext, rate_hz: f64) -> Self {
        Self {
            service: service.into(),
            context,
            rate_hz,
            core: None,
            sched_fifo_priority: None,
            max_steps: None,
            handle_signals: true,
        }
    }
}

impl HarnessOptions {
    /// Options for service `name` of a loaded config: its rate, core, and
    /// SCHED_FIFO (priority 80) in realtime mode only; lockstep waits poll,
    /// and a FIFO poller could starve the other processes on a small machine.
    pub fn from_config(
        config: &SystemConfig,
        clock: Clock,
        name: &str,
    ) -> Result<Self, ServiceError> {
        let service = config.service(name).ok_or_else(|| {
            ServiceError::Failed(format!(
                "{}: no service named `{name}` in [[services]]",
                config.path.display()
            ))
        })?;
        let context = SystemContext::from_config(config, clock);
        let mut options = Self::new(name, context, service.rate_hz);
        options.core = service.core;
        options.sched_fifo_priority = match clock {
            Clock::Realtime => Some(80),
            Clock::Lockstep => None,
        };
        Ok(options)
    }
}

/// Cycle statistics, as reported in the heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleStats {
    pub cycles: u64,
    pub deadline_misses: u64,
    pub max_cycle_ns: u64,
    pub total_cycle_ns: u128,
}

impl CycleStats {
    pub fn mean_cycle_ns(&self) -> u64 {
        if self.cycles == 0 {
            0
        } else {
            (self.total_cycle_ns / self.cycles as u128) as u64
        }
    }
    fn record(&mut self, ns: u64) {
        self.cycles += 1;
        self.max_cycle_ns = self.max_cycle_ns.max(ns);
        self.total_cycle_ns += ns as u128;
    }
}

/// Owns the node, the heartbeat publisher and the `system/state` subscriber
/// of one service process.
pub struct Runner {
    options: HarnessOptions,
    node: SystemNode,
    health: Publisher<Health>,
    system: Subscriber<SystemState>,
    stats: CycleStats,
    last_fault: ReasonText,
    faulted: bool,
    next_heartbeat_ns: u64,
    heartbeat_period_ns: u64,
    period_ns: u64,
    tick_period_ns: u64,
    last_stamp: Stamp,
}

impl std::fmt::Debug for Runner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runner")
            .field("service", &self.options.service)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Runner {
    /// Creates the node `reflex-<service>` and the harness's own channels.
    /// Build the service from [`Runner::node`] afterwards, then [`Runner::run`] it.
    pub fn new(options: HarnessOptions) -> Result<Self, ServiceError> {
        if !(options.rate_hz.is_finite() && options.rate_hz > 0.0) {
            return Err(ServiceError::Failed(format!(
                "service `{}`: rate_hz must be a positive number, got {}",
                options.service, options.rate_hz
            )));
        }
        if options.handle_signals {
            stop::install_signal_handlers().map_err(|e| {
                ServiceError::Failed(format!("cannot install SIGINT/SIGTERM handlers: {e}"))
            })?;
        }
        let node = SystemNode::new(&options.context, &options.service)?;
        let health = Publisher::<Health>::new(&node)?;
        let system = Subscriber::<SystemState>::new(&node)?;
        let period_ns = (1e9 / options.rate_hz).round() as u64;
        let tick_period_ns = options.context.tick_period_ns();
        Ok(Self {
            node,
            health,
            system,
            stats: CycleStats::default(),
            last_fault: ReasonText::new(),
            faulted: false,
            next_heartbeat_ns: 0,
            heartbeat_period_ns: (1e9 / HEARTBEAT_HZ) as u64,
            period_ns,
            tick_period_ns,
            last_stamp: Stamp::default(),
            options,
        })
    }

    pub fn node(&self) -> &SystemNode {
        &self.node
    }

    pub fn options(&self) -> &HarnessOptions {
        &self.options
    }

    pub fn stats(&self) -> CycleStats {
        self.stats
    }

    /// Runs `service` until a stop request, `max_steps`, or a step error.
    pub fn run<S: Service>(&mut self, service: &mut S) -> Result<CycleStats, ServiceError> {
        let applied = pinning::apply(self.options.core, self.options.sched_fifo_priority);
        tracing::info!(
            service = %self.options.service,
            clock = ?self.node.clock(),
            rate_hz = self.options.rate_hz,
            pinned = applied.pinned,
            sched_fifo = applied.sched_fifo,
            "service starting"
        );
        service.init(&self.node)?;
        let result = match self.node.clock() {
            Clock::Realtime => self.run_realtime(service),
            Clock::Lockstep => self.run_lockstep(service),
        };
        if let Err(e) = &result {
            self.last_fault.set(&e.to_string());
            self.faulted = true;
            tracing::error!(service = %self.options.service, error = %e, "service failed");
        }
        let shutdown = service.shutdown();
        // The last heartbeat says "stopping" so the supervisor can tell a clean
        // stop from a hang, and "finished" when the run reached its end (a
        // lockstep clock's last tick), which ends the whole run cleanly;
        // failing to send it changes nothing at this point.
        let finished = result.is_ok() && shutdown.is_ok() && self.reached_max_steps();
        let _ = self.heartbeat(service.lost_samples(), Some(finished));
        tracing::info!(
            service = %self.options.service,
            cycles = self.stats.cycles,
            misses = self.stats.deadline_misses,
            max_cycle_ns = self.stats.max_cycle_ns,
            mean_cycle_ns = self.stats.mean_cycle_ns(),
            "service stopped"
        );
        result?;
        shutdown?;
        Ok(self.stats)
    }

    fn reached_max_steps(&self) -> bool {
        self.options
            .max_steps
            .is_some_and(|m| self.stats.cycles >= m)
    }

    fn done(&self) -> bool {
        stop::requested() || self.reached_max_steps()
    }

    /// `stopping`: `Some(finished)` for the last heartbeat of the run.
    fn heartbeat(&mut self, lost: u64, stopping: Option<bool>) -> Result<(), ChannelError> {
        let now = monotonic_ns();
        if stopping.is_none() && now < self.next_heartbeat_ns {
            return Ok(());
        }
        self.next_heartbeat_ns = now + self.heartbeat_period_ns;
        let stamp = match self.node.clock() {
            Clock::Realtime => Stamp {
                tick: self.last_stamp.tick,
                stamp_ns: now,
                source_stamp_ns: now,
            },
            Clock::Lockstep => self.last_stamp,
        };
        let stats = self.stats;
        let fault = self.last_fault;
        let mut status = 0;
        if self.faulted {
            status |= Health::STATUS_FAULT;
        }
        if let Some(finished) = stopping {
            status |= Health::STATUS_STOPPING;
            if finished {
                status |= Health::STATUS_FINISHED;
            }
        }
        if self
            .system
            .last()
            .is_some_and(|s| s.mode() == SystemMode::Fault)
        {
            status |= Health::STATUS_SYSTEM_FAULT;
        }
        let service = &self.options.service;
        self.health.publish(stamp, |h| {
            h.pid = std::process::id();
            h.status = status;
            h.cycles = stats.cycles;
            h.deadline_misses = stats.deadline_misses;
            h.max_cycle_ns = stats.max_cycle_ns;
            h.mean_cycle_ns = stats.mean_cycle_ns();
            h.lost_samples = lost;
            h.service.set(service);
            h.last_fault = fault;
        })?;
        Ok(())
    }

    /// Waiting chores: keep `system/state` drained, heartbeat, let the service refresh.
    fn housekeeping<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        self.system.latest()?;
        self.heartbeat(service.lost_samples(), None)?;
        service.idle()
    }

    fn do_step<S: Service>(&mut self, service: &mut S, stamp: Stamp) -> Result<u64, ServiceError> {
        let system = self.system.latest()?.copied();
        let mut cx = StepContext {
            stamp,
            clock: self.node.clock(),
            system,
            fault: None,
        };
        let start = monotonic_ns();
        service.step(&mut cx)?;
        let end = monotonic_ns();
        self.stats.record(end - start);
        self.last_stamp = stamp;
        if let Some(reason) = cx.fault {
            if reason != self.last_fault || !self.faulted {
                tracing::warn!(service = %self.options.service, reason = %reason, "service fault");
            }
            self.last_fault = reason;
            self.faulted = true;
        }
        Ok(end)
    }

    fn run_realtime<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        let periodic = matches!(service.trigger(), Trigger::Periodic);
        let period = self.period_ns;
        if periodic {
            let start = monotonic_ns();
            let mut deadline = start + period;
            // Ticks count base-rate periods in both modes (a 250 Hz source on a
            // 1 kHz system steps ticks 0, 4, 8, …); missed periods are skipped.
            let step_ticks = self.ticks_per_step();
            let mut index: u64 = 0;
            while !self.done() {
                if !sleep_until_ns(deadline) {
                    continue; // interrupted: re-check stop, sleep again
                }
                let woke = monotonic_ns();
                let late = woke.saturating_sub(deadline);
                if late >= period {
                    let skipped = late / period;
                    self.stats.deadline_misses += skipped;
                    deadline += skipped * period;
                    index += skipped;
                }
                let stamp = Stamp {
                    tick: index * step_ticks,
                    stamp_ns: woke,
                    source_stamp_ns: woke,
                };
                index += 1;
                let end = self.do_step(service, stamp)?;
                if end > deadline + period {
                    self.stats.deadline_misses += 1;
                }
                deadline += period;
                self.housekeeping(service)?;
            }
            return Ok(());
        }
        while !self.done() {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    unreachable!("trigger kind does not change")
                };
                match trigger.next_header()? {
                    Some(_) => {
                        let skipped = trigger.skip_to_newest()?;
                        self.stats.deadline_misses += skipped;
                        trigger.next_header()?
                    }
                    None => {
                        trigger.wait_for(WAIT_SLICE)?;
                        None
                    }
                }
            };
            if let Some(h) = header {
                let stamp = Stamp {
                    tick: h.tick,
                    stamp_ns: monotonic_ns(),
                    source_stamp_ns: h.source_stamp_ns,
                };
                let end = self.do_step(service, stamp)?;
                if end > h.stamp_ns + period {
                    self.stats.deadline_misses += 1;
                }
                if let Trigger::Input(trigger) = service.trigger() {
                    trigger.consume_through(h.tick)?;
                }
            }
            self.housekeeping(service)?;
        }
        Ok(())
    }

    /// Waits (polling with backoff, chores in between) until `inputs_ready(tick)`.
    fn wait_ready<S: Service>(&mut self, service: &mut S, tick: u64) -> Result<bool, ServiceError> {
        let mut polls: u32 = 0;
        loop {
            if service.inputs_ready(tick)? {
                return Ok(true);
            }
            if stop::requested() {
                return Ok(false);
            }
            polls = polls.saturating_add(1);
            if polls < 32 {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(if polls < 1000 { 20 } else { 200 }));
            }
            self.housekeeping(service)?;
        }
    }

    /// Base ticks per step of a periodic source (base rate / service rate, ≥ 1).
    fn ticks_per_step(&self) -> u64 {
        crate::clock::ticks_per_step(self.options.context.tick_rate_hz, self.options.rate_hz)
    }

    fn lockstep_stamp(&self, tick: u64, source_stamp_ns: Option<u64>) -> Stamp {
        let stamp_ns = tick.saturating_mul(self.tick_period_ns);
        Stamp {
            tick,
            stamp_ns,
            source_stamp_ns: source_stamp_ns.unwrap_or(stamp_ns),
        }
    }

    fn run_lockstep<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        let periodic = matches!(service.trigger(), Trigger::Periodic);
        if periodic {
            let ticks_per_step = self.ticks_per_step();
            let mut tick = 0u64;
            while !self.done() {
                if !self.wait_ready(service, tick)? {
                    break;
                }
                let stamp = self.lockstep_stamp(tick, None);
                self.do_step(service, stamp)?;
                self.housekeeping(service)?;
                tick += ticks_per_step;
            }
            return Ok(());
        }
        while !self.done() {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    unreachable!("trigger kind does not change")
                };
                match trigger.next_header()? {
                    Some(h) => Some(h),
                    None => {
                        trigger.wait_for(WAIT_SLICE)?;
                        None
                    }
                }
            };
            if let Some(h) = header {
                if !self.wait_ready(service, h.tick)? {
                    break;
                }
                self.step_trigger(service, &h)?;
            }
            self.housekeeping(service)?;
        }
        self.drain_lockstep(service)
    }

    /// Lockstep: steps the trigger sample `h` (its inputs are ready) and
    /// consumes the trigger through its tick.
    fn step_trigger<S: Service>(
        &mut self,
        service: &mut S,
        h: &Header,
    ) -> Result<(), ServiceError> {
        let stamp = self.lockstep_stamp(h.tick, Some(h.source_stamp_ns));
        self.do_step(service, stamp)?;
        if let Trigger::Input(trigger) = service.trigger() {
            trigger.consume_through(h.tick)?;
        }
        Ok(())
    }

    /// After a stop in lockstep: step every trigger sample already delivered
    /// whose inputs are ready, without waiting for more, so the last ticks
    /// of a finished run reach the recording.
    fn drain_lockstep<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        while !self.reached_max_steps() {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    unreachable!("trigger kind does not change")
                };
                trigger.next_header()?
            };
            let Some(h) = header else { break };
            if !service.inputs_ready(h.tick)? {
                break;
            }
            self.step_trigger(service, &h)?;
        }
        Ok(())
    }
}
