//! What one step is handed: its time, tick and stamp, the clock mode, the
//! system state, and the slots for a fault or a warning it reports.

use reflex_msgs::{ReasonText, SystemMode, SystemState};

use crate::channel::Stamp;
use crate::config::ClockMode;

/// Per-step information handed to [`Service::step`](super::Service::step): the step's time, tick
/// and stamp, the clock mode, the system state, and a fault slot.
#[derive(Debug)]
pub struct StepContext {
    pub(super) stamp: Stamp,
    pub(super) clock: ClockMode,
    pub(super) system: Option<SystemState>,
    pub(super) own_stall_ns: u64,
    pub(super) fault: Option<ReasonText>,
    pub(super) warning: Option<ReasonText>,
}

impl StepContext {
    /// Header values for every sample published in this step.
    pub fn stamp(&self) -> Stamp {
        self.stamp
    }
    /// The step's tick (base-rate ticks since start, or the trigger's tick).
    pub fn tick(&self) -> u64 {
        self.stamp.tick
    }
    /// The step's "now", ns: CLOCK_MONOTONIC in realtime (taken when the
    /// step was woken), `tick × tick period` in lockstep. Services take their
    /// time from here, so lockstep runs never read the wall clock.
    pub fn now_ns(&self) -> u64 {
        self.stamp.stamp_ns
    }
    /// The clock mode of the run.
    pub fn clock(&self) -> ClockMode {
        self.clock
    }
    /// Realtime: how long this service was not running before this step,
    /// beyond its normal wait (its previous turn ended longer ago than it
    /// ever waits): time in which it could not have seen an input arrive,
    /// so a host judging a device silent leaves it out (the machine
    /// stalled, not the device). 0 in lockstep.
    pub fn own_stall_ns(&self) -> u64 {
        self.own_stall_ns
    }
    /// Latest `system/state`, if the supervisor has published one; in
    /// realtime, a fault while the supervisor is judged hung (see
    /// [`SUPERVISOR_SILENCE_NS`](super::SUPERVISOR_SILENCE_NS)).
    pub fn system(&self) -> Option<&SystemState> {
        self.system.as_ref()
    }
    /// True when the system is latched in fault (control services hold).
    pub fn system_fault(&self) -> bool {
        self.system.is_some_and(|s| s.mode() == SystemMode::Fault)
    }
    /// Records a fault of this service (reported as `last_fault` in the
    /// heartbeat, flagged `Health::STATUS_FAULT`, and `STATUS_FAULT_ACTIVE`
    /// until [`FAULT_ACTIVE_HOLD_NS`] after the last report: report a
    /// lasting fault every step). No allocation.
    pub fn report_fault(&mut self, reason: &str) {
        self.fault = Some(ReasonText::from_str_truncating(reason));
    }
    /// Records a warning of this service: a loss it goes on without (the
    /// logger's recording on a full disk), which the supervisor shows and
    /// logs but does not latch as a fault. Flagged `Health::STATUS_WARNING`
    /// until [`FAULT_ACTIVE_HOLD_NS`] after the last report, its text in
    /// `last_fault` unless the service also faulted. No allocation.
    pub fn report_warning(&mut self, reason: &str) {
        self.warning = Some(ReasonText::from_str_truncating(reason));
    }
}

/// How long after its last report a service's fault counts as still
/// present (`Health::STATUS_FAULT_ACTIVE`): 25 heartbeats, so the supervisor
/// sees every report; a service with a lasting fault reports it every step.
/// Once it stops reporting, the cause is gone and `reflex reset` may clear
/// the system (the fault itself stays latched there until then).
pub const FAULT_ACTIVE_HOLD_NS: u64 = 250_000_000;
