//! The service harness (see `docs/runtime.md`): runs a [`Service`]'s `step`
//! in either clock mode, publishes its heartbeat, watches `system/state`, and
//! stops cleanly on SIGINT/SIGTERM.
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
//! - **Any of several inputs** ([`Trigger::Any`], both modes): steps whenever
//!   one of them holds a sample (stamped with the first such sample's tick and
//!   source stamp; lockstep also waits for `inputs_ready` of that tick), skips
//!   nothing and has no deadline. Between polls realtime sleeps on the input
//!   that delivered last for at most [`ANY_WAIT_SLICE`]; lockstep only yields.
//!   After a stop, it steps while samples already delivered remain.
//! - [`StepContext::now_ns`] is the step's time in both modes: CLOCK_MONOTONIC
//!   in realtime, `tick × period` in lockstep (the step's `stamp_ns`).
//! - Heartbeat on `system/health/<service>` at
//!   [`HEARTBEAT_RATE_HZ`](crate::config::HEARTBEAT_RATE_HZ) of wall time in
//!   both modes, also while waiting, plus a last one flagged
//!   `Health::STATUS_STOPPING` on a clean stop.
//! - `system/state` is drained while waiting and read before every step;
//!   [`StepContext::system`] gives its latest value; a fault stand-in while
//!   the supervisor is hung (realtime) or dead (both modes).
//! - A dead supervisor (its parent-death signal, or a changed parent pid)
//!   makes the service an orphan: it steps as in a fault, then leaves in
//!   order, within [`ORPHAN_BOUND`] of the death (see `orphan`).
//! - A stop request (SIGINT/SIGTERM, [`crate::stop::request`], the predicate
//!   of [`Runner::run_until`], or `max_steps` reached) ends the loop within
//!   one wait slice (≤ 10 ms; a lockstep triggered service first steps the
//!   trigger samples already delivered whose inputs are ready); then
//!   [`Service::shutdown`] runs. Reaching `max_steps` flags the last
//!   heartbeat `Health::STATUS_FINISHED`: the supervisor then ends the run.
//!   An `Err` from `step` ends the run with that error; an `Err` from `step`
//!   or `shutdown` is the last heartbeat's `last_fault`.
//! - After warm-up, a cycle (wait, receive, step, publish, heartbeat) does no
//!   heap allocation (tested with a counting allocator).

mod any;
mod context;
mod counted;
mod heartbeat;
mod lockstep;
mod options;
mod orphan;
mod realtime;
mod stats;
mod supervisor_watch;
mod trigger;

use std::time::Duration;

use reflex_msgs::{ReasonText, SystemMode, SystemState};

pub use any::ANY_WAIT_SLICE;
pub use context::{FAULT_ACTIVE_HOLD_NS, StepContext};
pub use counted::AllocCounted;
pub use options::HarnessOptions;
pub use orphan::{
    ORPHAN_BOUND, ORPHAN_EXIT_NS, ORPHAN_GRACE_NS, ORPHAN_QUIET_NS, ORPHAN_STOP_NS,
    SUPERVISOR_DEATH_SIGNAL, SUPERVISOR_PID_ENV,
};
use orphan::{OrphanWatch, Pace};
pub use stats::CycleStats;
pub use supervisor_watch::SUPERVISOR_SILENCE_NS;
use supervisor_watch::SupervisorWatch;
pub use trigger::{Trigger, TriggerInput, TriggerSet};

use crate::channel::{ChannelError, Stamp, Subscriber};
use crate::clock::monotonic_ns;
use crate::config::ClockMode;
use crate::node::{NodeError, SystemNode};
use crate::{pinning, stop};

use heartbeat::{Heartbeat, Report};

/// The SCHED_FIFO priority realtime services ask for.
pub const SCHED_FIFO_PRIORITY: i32 = 80;

/// Longest single wait before the loop re-checks stop and heartbeat.
const WAIT_SLICE: Duration = Duration::from_millis(10);

/// A failure that ends a service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A channel could not be opened or used.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// The service's node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A failure described by its message.
    #[error("{0}")]
    Failed(String),
    /// A failure of the service's own error type, kept as the source.
    #[error(transparent)]
    Other(Box<dyn std::error::Error + Send + Sync + 'static>),
}

/// A service whose [`Service::trigger`] changed kind between calls (the
/// harness picks its loop by the first answer).
fn trigger_changed() -> ServiceError {
    ServiceError::Failed("Service::trigger changed kind during the run".into())
}

/// A service: a pure `step` plus the declarations the harness needs.
pub trait Service {
    /// Called once after pinning/scheduling, before the first step.
    fn init(&mut self, _node: &SystemNode) -> Result<(), ServiceError> {
        Ok(())
    }
    /// What paces this service; the same kind on every call.
    fn trigger(&mut self) -> Trigger<'_>;
    /// Lockstep: true when every input needed to step `tick` has arrived (use
    /// [`Subscriber::has_tick`]). Realtime ignores it.
    fn inputs_ready(&mut self, _tick: u64) -> Result<bool, ServiceError> {
        Ok(true)
    }
    /// One cycle. Read inputs, compute, publish with `cx.stamp()`.
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError>;
    /// Called repeatedly while the harness waits (lockstep sources refresh
    /// their publishers' connections here, see
    /// [`Publisher::update_connections`](crate::channel::Publisher::update_connections)).
    fn idle(&mut self) -> Result<(), ServiceError> {
        Ok(())
    }
    /// Input samples lost so far (reported in the heartbeat).
    fn lost_samples(&self) -> u64 {
        0
    }
    /// Called once after the loop ends (also after a signal or a failed step).
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        Ok(())
    }
}

/// Owns the node, the heartbeat publisher and the `system/state` subscriber
/// of one service process.
pub struct Runner {
    options: HarnessOptions,
    node: SystemNode,
    heartbeat: Heartbeat,
    system: Subscriber<SystemState>,
    /// Judges the supervisor hung when `system/state` falls silent.
    supervisor_watch: SupervisorWatch,
    /// Notices the supervisor's death and decides when this orphan leaves.
    orphan: OrphanWatch,
    /// What paces the service (set when the run starts).
    pace: Pace,
    /// The system state the last step (or wait) saw, after the watch.
    seen_system: Option<SystemState>,
    stats: CycleStats,
    last_fault: ReasonText,
    faulted: bool,
    /// CLOCK_MONOTONIC of the last fault report (step or failure).
    last_fault_ns: u64,
    /// The latest warning reported and when (CLOCK_MONOTONIC), if any.
    warning: Option<(ReasonText, u64)>,
    period_ns: u64,
    tick_period_ns: u64,
    last_stamp: Stamp,
    /// CLOCK_MONOTONIC at the end of the previous loop turn (step or wait
    /// chores); 0 before the first.
    last_turn_end_ns: u64,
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
        // A supervisor's child gets its death signal whoever handles the
        // stop signals (the logger installs its own): without a handler it
        // would end the process at once.
        let orphan = OrphanWatch::from_env();
        if options.handle_signals || orphan.watching() {
            orphan::install_handler().map_err(|e| {
                ServiceError::Failed(format!("cannot install the supervisor-death handler: {e}"))
            })?;
        }
        let node = SystemNode::new(&options.context, &options.service)?;
        let heartbeat = Heartbeat::new(&node)?;
        let system = Subscriber::<SystemState>::new(&node)?;
        let period_ns = (1e9 / options.rate_hz).round() as u64;
        let tick_period_ns = options.context.tick_period_ns();
        Ok(Self {
            node,
            heartbeat,
            system,
            supervisor_watch: SupervisorWatch::default(),
            orphan,
            pace: Pace::default(),
            seen_system: None,
            stats: CycleStats::default(),
            last_fault: ReasonText::new(),
            faulted: false,
            last_fault_ns: 0,
            warning: None,
            period_ns,
            tick_period_ns,
            last_stamp: Stamp::default(),
            last_turn_end_ns: 0,
            options,
        })
    }

    /// The service's node (build its channels on it).
    pub fn node(&self) -> &SystemNode {
        &self.node
    }

    /// The options this runner was made with.
    pub fn options(&self) -> &HarnessOptions {
        &self.options
    }

    /// Cycle statistics so far.
    pub fn stats(&self) -> CycleStats {
        self.stats
    }

    /// Runs `service` until a stop request, `max_steps`, or a step error.
    pub fn run<S: Service>(&mut self, service: &mut S) -> Result<CycleStats, ServiceError> {
        self.run_until(service, &|| false)
    }

    /// [`Runner::run`] that also stops once `stop()` is true (checked where a
    /// stop request is; for tests that end a run on their own condition).
    pub fn run_until<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<CycleStats, ServiceError> {
        let applied = pinning::apply(self.options.core, self.options.sched_fifo_priority);
        tracing::info!(
            service = %self.options.service,
            clock = %self.node.clock(),
            rate_hz = self.options.rate_hz,
            pinned = applied.pinned,
            sched_fifo = applied.sched_fifo,
            "service starting"
        );
        if self.node.clock() == ClockMode::Lockstep {
            lockstep::fine_timer_slack();
        }
        service.init(&self.node)?;
        self.pace = match service.trigger() {
            Trigger::Periodic => Pace::Periodic,
            Trigger::Input(_) => Pace::Triggered,
            Trigger::Any(_) => Pace::Any,
        };
        let any = self.pace == Pace::Any;
        let result = match (any, self.node.clock()) {
            (true, _) => self.run_any(service, stop),
            (false, ClockMode::Realtime) => self.run_realtime(service, stop),
            (false, ClockMode::Lockstep) => self.run_lockstep(service, stop),
        };
        if let Err(e) = &result {
            self.note_failure(e);
        }
        let shutdown = service.shutdown();
        if let Err(e) = &shutdown {
            self.note_failure(e);
        }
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

    fn note_failure(&mut self, e: &ServiceError) {
        self.last_fault.set(&e.to_string());
        self.faulted = true;
        self.last_fault_ns = monotonic_ns();
        tracing::error!(service = %self.options.service, error = %e, "service failed");
    }

    fn reached_max_steps(&self) -> bool {
        self.options
            .max_steps
            .is_some_and(|m| self.stats.cycles >= m)
    }

    fn stop_requested(stop: &dyn Fn() -> bool) -> bool {
        stop::requested() || stop()
    }

    fn done(&self, stop: &dyn Fn() -> bool) -> bool {
        Self::stop_requested(stop)
            || self.reached_max_steps()
            || (self.orphan.orphaned() && self.orphan.leave_due(self.pace, monotonic_ns()))
    }

    /// Sends a heartbeat if one is due (or, with `stopping = Some(finished)`,
    /// the last one of the run).
    fn heartbeat(&mut self, lost_samples: u64, stopping: Option<bool>) -> Result<(), ChannelError> {
        let now = monotonic_ns();
        if stopping.is_none() && !self.heartbeat.due(now) {
            return Ok(());
        }
        let stamp = match self.node.clock() {
            ClockMode::Realtime => Stamp {
                tick: self.last_stamp.tick,
                stamp_ns: now,
                source_stamp_ns: now,
            },
            ClockMode::Lockstep => self.last_stamp,
        };
        let report = Report {
            service: &self.options.service,
            stats: self.stats,
            lost_samples,
            fault: self.faulted.then_some(self.last_fault),
            fault_active: self.faulted
                && now.saturating_sub(self.last_fault_ns) <= FAULT_ACTIVE_HOLD_NS,
            warning: self
                .warning
                .filter(|(_, at)| now.saturating_sub(*at) <= FAULT_ACTIVE_HOLD_NS)
                .map(|(w, _)| w),
            system_fault: self
                .seen_system
                .is_some_and(|s| s.mode() == SystemMode::Fault),
            stopping,
        };
        self.heartbeat.send(now, stamp, &report)
    }

    /// Waiting chores: keep `system/state` drained, heartbeat, let the service refresh.
    fn housekeeping<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        self.observe_system()?;
        self.heartbeat(service.lost_samples(), None)?;
        let idle = service.idle();
        self.last_turn_end_ns = monotonic_ns();
        idle
    }

    /// Realtime: how much longer ago than its longest normal wait (a
    /// period, or a trigger wait slice) this service's previous turn ended.
    fn own_stall_ns(&self, woke_ns: u64) -> u64 {
        if self.node.clock() != ClockMode::Realtime || self.last_turn_end_ns == 0 {
            return 0;
        }
        let longest_wait = self.period_ns.max(WAIT_SLICE.as_nanos() as u64);
        woke_ns
            .saturating_sub(self.last_turn_end_ns)
            .saturating_sub(longest_wait)
    }

    /// Steps `service` once with `stamp`; returns CLOCK_MONOTONIC at the step's end.
    fn do_step<S: Service>(&mut self, service: &mut S, stamp: Stamp) -> Result<u64, ServiceError> {
        let system = self.observe_system()?;
        let mut cx = StepContext {
            stamp,
            clock: self.node.clock(),
            system,
            own_stall_ns: self.own_stall_ns(monotonic_ns()),
            fault: None,
            warning: None,
        };
        let start = monotonic_ns();
        service.step(&mut cx)?;
        let end = monotonic_ns();
        self.stats.record(end - start);
        self.last_stamp = stamp;
        self.orphan.stepped(stamp.stamp_ns, end);
        if let Some(reason) = cx.fault {
            if reason != self.last_fault || !self.faulted {
                tracing::warn!(service = %self.options.service, reason = %reason, "service fault");
            }
            self.last_fault = reason;
            self.faulted = true;
            self.last_fault_ns = end;
        }
        if let Some(reason) = cx.warning {
            if self.warning.is_none_or(|(w, _)| w != reason) {
                tracing::warn!(service = %self.options.service, reason = %reason, "service warning");
            }
            self.warning = Some((reason, end));
        }
        Ok(end)
    }

    /// Drains `system/state` and judges it through the supervisor watch
    /// (and the orphan watch: a dead supervisor's state is a fault).
    fn observe_system(&mut self) -> Result<Option<SystemState>, ServiceError> {
        let now = monotonic_ns();
        self.watch_orphan(now);
        let latest = self.system.latest()?.copied();
        let realtime = self.node.clock() == ClockMode::Realtime;
        self.seen_system =
            self.supervisor_watch
                .judge(&self.options.service, latest.as_ref(), now, realtime);
        Ok(self.seen_system)
    }

    /// Base ticks per step of a periodic source (base rate / service rate, ≥ 1).
    fn ticks_per_step(&self) -> u64 {
        crate::clock::ticks_per_step(self.options.context.tick_rate_hz, self.options.rate_hz)
    }

    /// The stamp of a lockstep step of `tick`.
    fn lockstep_stamp(&self, tick: u64, source_stamp_ns: Option<u64>) -> Stamp {
        let stamp_ns = tick.saturating_mul(self.tick_period_ns);
        Stamp {
            tick,
            stamp_ns,
            source_stamp_ns: source_stamp_ns.unwrap_or(stamp_ns),
        }
    }
}
