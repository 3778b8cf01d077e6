//! The supervisor's channels: every service's heartbeat, the teleop command,
//! the master's state (when its deadman is the rule's) and, for a run
//! observer, `sim/truth` in; `system/state` out.

use reflex_msgs::{Health, MasterState, SimTruth, SystemState, TeleopCommand};
use reflex_runtime::ClockMode;
use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::node::SystemNode;
use reflex_runtime::{Publisher, Stamp, Subscriber, channel::channel_name};

use crate::run::report_of;
use crate::state::{DeadmanSource, SystemStateMachine, TeleopInput};
use crate::supervision::HealthReport;

/// `system/state` publisher. Unlike a service's publisher it never waits for a
/// slow subscriber, whatever the clock: a stuck service must not stall the
/// watchdog that is about to flag it.
struct StatePublisher {
    publisher: Publisher<SystemState>,
    clock: ClockMode,
    tick_period_ns: u64,
}

impl StatePublisher {
    fn open(node: &SystemNode) -> Result<Self, String> {
        Ok(Self {
            publisher: Publisher::never_blocking(node).map_err(|e| e.to_string())?,
            clock: node.clock(),
            tick_period_ns: node.context().tick_period_ns(),
        })
    }

    /// Publishes `sm` as belonging to `tick`, the newest tick the supervisor
    /// has seen: stamped like a service's sample of that tick in lockstep
    /// (tick × period, the recording's time base), CLOCK_MONOTONIC in realtime.
    fn publish(&mut self, sm: &SystemStateMachine, tick: u64) {
        let stamp_ns = match self.clock {
            ClockMode::Lockstep => tick.saturating_mul(self.tick_period_ns),
            ClockMode::Realtime => monotonic_ns(),
        };
        let stamp = Stamp {
            tick,
            stamp_ns,
            source_stamp_ns: stamp_ns,
        };
        let published = self.publisher.publish(stamp, |state| {
            state.state = sm.mode() as u32;
            state.deadman = sm.deadman();
            state.transition = sm.transition();
            if let Some(f) = sm.fault() {
                state.fault_reason.set(f);
            }
        });
        if let Err(e) = published {
            tracing::warn!(error = %e, "system/state publish failed");
        }
    }
}

/// All channels of the supervisor.
pub struct Channels {
    health: Vec<Subscriber<Health>>,
    teleop: Subscriber<TeleopCommand>,
    /// `master/<master>/state`, only with the master as the deadman source.
    master: Option<Subscriber<MasterState>>,
    /// `sim/truth`, only for a run observer.
    truth: Option<Subscriber<SimTruth>>,
    state: StatePublisher,
    last_teleop_seq: Option<u64>,
    last_master_seq: Option<u64>,
    /// The newest control tick of any sample received: the tick
    /// `system/state` is published as belonging to.
    newest_tick: u64,
}

impl Channels {
    /// Open the heartbeat channel of every one of `services`, the teleop
    /// command and `system/state`; the master's state when `deadman` is
    /// [`DeadmanSource::Master`]; `sim/truth` when `truth` is set.
    pub fn open(
        node: &SystemNode,
        services: &[String],
        deadman: DeadmanSource,
        truth: bool,
    ) -> Result<Self, String> {
        let mut health = Vec::with_capacity(services.len());
        for s in services {
            let channel = channel_name::<Health>(node, Some(s)).map_err(|e| e.to_string())?;
            health.push(Subscriber::<Health>::on(node, &channel).map_err(|e| e.to_string())?);
        }
        let teleop = Subscriber::<TeleopCommand>::new(node).map_err(|e| e.to_string())?;
        let master = match deadman {
            DeadmanSource::Master => {
                Some(Subscriber::<MasterState>::new(node).map_err(|e| e.to_string())?)
            }
            DeadmanSource::Teleop => None,
        };
        let truth = if truth {
            Some(Subscriber::<SimTruth>::new(node).map_err(|e| e.to_string())?)
        } else {
            None
        };
        let state = StatePublisher::open(node)?;
        Ok(Self {
            health,
            teleop,
            master,
            truth,
            state,
            last_teleop_seq: None,
            last_master_seq: None,
            newest_tick: 0,
        })
    }

    /// The newest master state's deadman switch, if a new state arrived
    /// (always `None` unless the master is the deadman source).
    pub fn master_deadman(&mut self) -> Option<bool> {
        let sub = self.master.as_mut()?;
        let m = match sub.latest() {
            Ok(Some(m)) => *m,
            Ok(None) => return None,
            Err(e) => {
                tracing::warn!(error = %e, "master state receive failed");
                return None;
            }
        };
        if self.last_master_seq == Some(m.header.seq) {
            return None;
        }
        self.last_master_seq = Some(m.header.seq);
        self.newest_tick = self.newest_tick.max(m.header.tick);
        Some(m.deadman)
    }

    /// Hand every `sim/truth` sample that arrived since the last call to `f`,
    /// in order (nothing without a truth subscription).
    pub fn truth(&mut self, mut f: impl FnMut(&SimTruth)) {
        let newest = &mut self.newest_tick;
        if let Some(sub) = self.truth.as_mut()
            && let Err(e) = sub.drain(|t| {
                *newest = (*newest).max(t.header.tick);
                f(t)
            })
        {
            tracing::warn!(error = %e, "sim truth receive failed");
        }
    }

    /// Every heartbeat that arrived since the last call, per service index.
    pub fn heartbeats(&mut self) -> Vec<(usize, HealthReport)> {
        let mut out = Vec::new();
        for (k, sub) in self.health.iter_mut().enumerate() {
            let newest = &mut self.newest_tick;
            let drained = sub.drain(|h| {
                *newest = (*newest).max(h.header.tick);
                out.push((k, report_of(h)))
            });
            if let Err(e) = drained {
                tracing::warn!(error = %e, "health receive failed");
            }
        }
        out
    }

    /// Lockstep, between loop rounds: empties the data channels whose
    /// publishers wait for this reader, keeping what the next round needs
    /// (every `sim/truth` sample goes to `observer` now, in order; the
    /// teleop command and the master state keep their newest value, which
    /// [`Self::teleop`] and [`Self::master_deadman`] then report).
    pub fn drain_lockstep(&mut self, observer: &mut dyn crate::run::RunObserver) {
        self.truth(|t| observer.truth(t));
        if let Err(e) = self.teleop.latest() {
            tracing::warn!(error = %e, "teleop receive failed");
        }
        if let Some(sub) = self.master.as_mut()
            && let Err(e) = sub.latest()
        {
            tracing::warn!(error = %e, "master state receive failed");
        }
    }

    /// The newest teleop command, if a new one arrived.
    pub fn teleop(&mut self) -> Option<TeleopInput> {
        let t = match self.teleop.latest() {
            Ok(Some(t)) => *t,
            Ok(None) => return None,
            Err(e) => {
                tracing::warn!(error = %e, "teleop receive failed");
                return None;
            }
        };
        if self.last_teleop_seq == Some(t.header.seq) {
            return None;
        }
        self.last_teleop_seq = Some(t.header.seq);
        self.newest_tick = self.newest_tick.max(t.header.tick);
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        Some(TeleopInput {
            deadman: t.deadman,
            linear_rate: norm(t.twist.linear),
            angular_rate: norm(t.twist.angular),
        })
    }

    /// Publish the system state now, as belonging to the newest tick seen.
    pub fn publish_state(&mut self, sm: &SystemStateMachine) {
        self.state.publish(sm, self.newest_tick);
    }
}
