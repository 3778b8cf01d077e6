//! The heartbeat on `system/health/<service>`: the one implementation every
//! service (the logger included) sends through.

use reflex_msgs::{Health, ReasonText};

use crate::channel::{ChannelError, Publisher, Stamp};
use crate::config::HEARTBEAT_RATE_HZ;
use crate::node::SystemNode;

use super::CycleStats;

/// What one heartbeat reports.
pub(super) struct Report<'a> {
    pub service: &'a str,
    pub stats: CycleStats,
    pub lost_samples: u64,
    /// The service's latest fault, if it ever reported one.
    pub fault: Option<ReasonText>,
    /// It reported that fault within the last [`super::FAULT_ACTIVE_HOLD_NS`].
    pub fault_active: bool,
    /// The warning the service still reports (within the hold), if any.
    pub warning: Option<ReasonText>,
    /// The system is latched in fault (`system/state`).
    pub system_fault: bool,
    /// `Some(finished)` for the last heartbeat of the run.
    pub stopping: Option<bool>,
}

/// Publisher and schedule of one service's heartbeat.
pub(super) struct Heartbeat {
    health: Publisher<Health>,
    period_ns: u64,
    next_ns: u64,
}

impl Heartbeat {
    pub fn new(node: &SystemNode) -> Result<Self, ChannelError> {
        Ok(Self {
            health: Publisher::<Health>::new(node)?,
            period_ns: (1e9 / HEARTBEAT_RATE_HZ) as u64,
            next_ns: 0,
        })
    }

    /// True when a periodic heartbeat is due at `now_ns` (CLOCK_MONOTONIC):
    /// heartbeats follow wall time in both clock modes, so a waiting service
    /// still shows it is alive.
    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_ns
    }

    /// Sends one heartbeat stamped `stamp`; the next is due a period after `now_ns`.
    pub fn send(&mut self, now_ns: u64, stamp: Stamp, report: &Report) -> Result<(), ChannelError> {
        self.next_ns = now_ns + self.period_ns;
        let mut status = 0;
        if report.fault.is_some() {
            status |= Health::STATUS_FAULT;
            if report.fault_active {
                status |= Health::STATUS_FAULT_ACTIVE;
            }
        }
        if let Some(finished) = report.stopping {
            status |= Health::STATUS_STOPPING;
            if finished {
                status |= Health::STATUS_FINISHED;
            }
        }
        if report.warning.is_some() {
            status |= Health::STATUS_WARNING;
        }
        if report.system_fault {
            status |= Health::STATUS_SYSTEM_FAULT;
        }
        let stats = report.stats;
        self.health.publish(stamp, |h| {
            h.pid = std::process::id();
            h.status = status;
            h.cycles = stats.cycles;
            h.deadline_misses = stats.deadline_misses;
            h.max_cycle_ns = stats.max_cycle_ns;
            h.mean_cycle_ns = stats.mean_cycle_ns();
            h.lost_samples = report.lost_samples;
            h.service.set(report.service);
            // A fault's text wins: it is what the supervisor latches.
            h.last_fault = report.fault.or(report.warning).unwrap_or_default();
        })?;
        Ok(())
    }
}
