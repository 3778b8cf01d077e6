//! The supervisor's channels: every service's heartbeat and the teleop command
//! in, `system/state` out.

use std::time::Instant;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as RawPublisher;
use iceoryx2::prelude::{BackpressureStrategy, ServiceName};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use reflex_msgs::{ChannelKind, Header, Health, SystemState, TeleopCommand};
use reflex_runtime::config::{ClockMode, SystemConfig};
use reflex_runtime::node::{Clock, Ipc, SystemContext, SystemNode};
use reflex_runtime::{Subscriber, channel::channel_name};

use crate::supervision::HealthReport;
use crate::run::report_of;
use crate::state::{SystemStateMachine, TeleopInput};

/// The run's `SystemContext` (prefix, clock, instances, iceoryx2 settings).
pub fn context(cfg: &SystemConfig, clock: ClockMode) -> SystemContext {
    let mut ctx = SystemContext::new(
        cfg.prefix.clone(),
        match clock {
            ClockMode::Lockstep => Clock::Lockstep,
            ClockMode::Realtime => Clock::Realtime,
        },
    );
    ctx.instances = reflex_msgs::Instances {
        master: cfg.instances.master.clone(),
        slave: cfg.instances.slave.clone(),
    };
    ctx.tick_rate_hz = cfg.rate_hz;
    ctx.iceoryx2 = Some(cfg.iceoryx2().clone());
    ctx
}

/// `system/state` publisher. Unlike a service's publisher it never waits for a
/// slow subscriber, whatever the clock: a stuck service must not stall the
/// watchdog that is about to flag it.
struct StatePublisher {
    publisher: RawPublisher<Ipc, SystemState, ()>,
    notifier: Notifier<Ipc>,
    seq: u64,
    started: Instant,
    _pubsub: publish_subscribe::PortFactory<Ipc, SystemState, ()>,
    _event: event::PortFactory<Ipc>,
}

impl StatePublisher {
    fn open(node: &SystemNode) -> Result<Self, String> {
        let channel = channel_name::<SystemState>(node, None).map_err(|e| e.to_string())?;
        let name = ServiceName::new(&channel).map_err(|e| format!("{channel}: {e:?}"))?;
        let qos = ChannelKind::SystemState.spec().qos;
        // Same service settings as every other opener of this channel (runtime::channel).
        let safe_overflow = qos.safe_overflow && node.clock() == Clock::Realtime;
        let pubsub = node
            .iceoryx()
            .service_builder(&name)
            .publish_subscribe::<SystemState>()
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.subscriber_buffer)
            .enable_safe_overflow(safe_overflow)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| format!("{channel}: cannot open or create: {e:?}"))?;
        let ev = node
            .iceoryx()
            .service_builder(&name)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create()
            .map_err(|e| format!("{channel}: cannot open or create the event: {e:?}"))?;
        let publisher = pubsub
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| format!("{channel}: cannot create the publisher: {e:?}"))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| format!("{channel}: cannot create the notifier: {e:?}"))?;
        Ok(Self {
            publisher,
            notifier,
            seq: 0,
            started: Instant::now(),
            _pubsub: pubsub,
            _event: ev,
        })
    }

    fn publish(&mut self, sm: &SystemStateMachine) {
        let stamp_ns = monotonic_ns();
        let mut state = SystemState {
            header: Header {
                seq: self.seq,
                // The supervisor has no control tick; its own publish count stands in.
                tick: self.started.elapsed().as_millis() as u64,
                stamp_ns,
                source_stamp_ns: stamp_ns,
            },
            state: sm.mode() as u32,
            deadman: sm.deadman(),
            transition: sm.transition(),
            ..SystemState::default()
        };
        if let Some(f) = sm.fault() {
            state.fault_reason.set(f);
        }
        let sent = self
            .publisher
            .loan_uninit()
            .map(|s| s.write_payload(state).send());
        match sent {
            Ok(Ok(_)) => {
                self.seq += 1;
                if let Err(e) = self.notifier.notify() {
                    tracing::debug!(error = ?e, "system/state notify failed");
                }
            }
            other => {
                tracing::warn!(result = ?other.map(|r| r.map(|_| ())), "system/state publish failed")
            }
        }
    }
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into `ts`, a valid timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// All channels of the supervisor.
pub struct Channels {
    health: Vec<Subscriber<Health>>,
    teleop: Subscriber<TeleopCommand>,
    state: StatePublisher,
    last_teleop_seq: Option<u64>,
}

impl Channels {
    pub fn open(node: &SystemNode, services: &[String]) -> Result<Self, String> {
        let mut health = Vec::with_capacity(services.len());
        for s in services {
            let channel = channel_name::<Health>(node, Some(s)).map_err(|e| e.to_string())?;
            health.push(Subscriber::<Health>::on(node, &channel).map_err(|e| e.to_string())?);
        }
        let teleop = Subscriber::<TeleopCommand>::new(node).map_err(|e| e.to_string())?;
        let state = StatePublisher::open(node)?;
        Ok(Self {
            health,
            teleop,
            state,
            last_teleop_seq: None,
        })
    }

    /// Every heartbeat that arrived since the last call, per service index.
    pub fn heartbeats(&mut self) -> Vec<(usize, HealthReport)> {
        let mut out = Vec::new();
        for (k, sub) in self.health.iter_mut().enumerate() {
            let drained = sub.drain(|h| out.push((k, report_of(h))));
            if let Err(e) = drained {
                tracing::warn!(error = %e, "health receive failed");
            }
        }
        out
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
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        Some(TeleopInput {
            deadman: t.deadman,
            linear_rate: norm(t.twist.linear),
            angular_rate: norm(t.twist.angular),
        })
    }

    pub fn publish_state(&mut self, sm: &SystemStateMachine) {
        self.state.publish(sm);
    }
}
