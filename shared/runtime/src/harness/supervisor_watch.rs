//! A service's own check of its supervisor. Hung, in realtime: a
//! `system/state` silent for longer than [`SUPERVISOR_SILENCE_NS`] means
//! the supervisor is stopped or starved, and with it every watchdog. The
//! step then sees the system in fault, so each control service goes safe by
//! its own rule (the slave holds, reflection ramps out to gravity
//! compensation), and keeps seeing it until the supervisor reports a state
//! other than engaged: after a stall the supervisor latches a fault of its
//! own, so motion needs `reflex reset` and a fresh deadman press, never a
//! resumed "engaged".
//!
//! Dead, in both clock modes (`orphan`: its parent-death signal or a
//! changed parent pid): the same stand-in fault from the notice on, for
//! good, whatever state the supervisor last published; the orphan then
//! leaves within `ORPHAN_BOUND`.
//!
//! Lockstep has no silence rule: a hung supervisor stops the world (its
//! readers hold every publisher back), so nothing moves while it is silent,
//! and a judgement by wall time would make lockstep runs depend on the
//! machine. A death is no judgement of time, so it counts in lockstep too.

use reflex_msgs::{ReasonText, SystemMode, SystemState};

/// How long `system/state` may be silent before a realtime service judges
/// its supervisor hung: ten state periods of the default 100 Hz, and
/// twice the supervisor's own stall bound, so that a stall the services
/// notice is always one the supervisor latches too.
pub const SUPERVISOR_SILENCE_NS: u64 = 500_000_000;

/// What the fault a hung supervisor stands for says.
const SILENT_REASON: &str = "supervisor silent for more than 500 ms: stepping as in a fault";
/// What the fault a dead supervisor stands for says.
const GONE_REASON: &str = "supervisor gone: stepping as in a fault until this service exits";

/// The state of the watch over one service's `system/state` input.
#[derive(Debug, Default)]
pub(crate) struct SupervisorWatch {
    /// Seq of the newest state seen.
    last_seq: Option<u64>,
    /// CLOCK_MONOTONIC when it was first seen.
    heard_ns: u64,
    /// While the supervisor is judged hung: the fault state steps see.
    stand_in: Option<SystemState>,
    /// The supervisor is dead: the stand-in is for good.
    gone: bool,
}

impl SupervisorWatch {
    /// The supervisor has died: from now on every step sees a fault.
    pub(crate) fn supervisor_gone(&mut self) {
        self.gone = true;
        self.stand_in = None;
    }

    /// The system state a step at `now_ns` (CLOCK_MONOTONIC) sees, given the
    /// newest `latest` received: `latest` itself, or a fault while the
    /// supervisor is judged hung (`realtime` only). `None` before the first
    /// state, as before the watch.
    pub(crate) fn judge(
        &mut self,
        service: &str,
        latest: Option<&SystemState>,
        now_ns: u64,
        realtime: bool,
    ) -> Option<SystemState> {
        if self.gone {
            // Also before any state came: a dead supervisor engages nothing.
            let stand_in = *self.stand_in.get_or_insert_with(|| SystemState {
                state: SystemMode::Fault as u32,
                fault_reason: ReasonText::from_str_truncating(GONE_REASON),
                ..latest.copied().unwrap_or_default()
            });
            return Some(stand_in);
        }
        let latest = *latest?;
        let fresh = self.last_seq != Some(latest.header.seq);
        if fresh {
            self.last_seq = Some(latest.header.seq);
            self.heard_ns = now_ns;
        }
        if let Some(stand_in) = self.stand_in {
            if !(fresh && latest.mode() != SystemMode::Engaged) {
                return Some(stand_in);
            }
            tracing::info!(
                service,
                state = ?latest.mode(),
                "supervisor heard again: following its state"
            );
            self.stand_in = None;
        }
        let silent_ns = now_ns.saturating_sub(self.heard_ns);
        if realtime && silent_ns > SUPERVISOR_SILENCE_NS {
            tracing::error!(
                service,
                silent_ms = silent_ns / 1_000_000,
                "supervisor silent: stepping as in a fault until it reports a state other than engaged"
            );
            let stand_in = SystemState {
                state: SystemMode::Fault as u32,
                fault_reason: ReasonText::from_str_truncating(SILENT_REASON),
                ..latest
            };
            self.stand_in = Some(stand_in);
            return Some(stand_in);
        }
        Some(latest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn state(seq: u64, mode: SystemMode) -> SystemState {
        let mut s = SystemState {
            state: mode as u32,
            ..SystemState::default()
        };
        s.header.seq = seq;
        s
    }

    #[test]
    fn a_silent_supervisor_reads_as_a_fault_until_it_reports_a_state_other_than_engaged() {
        let mut w = SupervisorWatch::default();
        assert_eq!(w.judge("t", None, 0, true), None);
        let engaged = state(1, SystemMode::Engaged);
        let seen = w.judge("t", Some(&engaged), 0, true).unwrap();
        assert_eq!(seen.mode(), SystemMode::Engaged);
        // Silent up to the bound: still engaged.
        let seen = w.judge("t", Some(&engaged), 500 * MS, true).unwrap();
        assert_eq!(seen.mode(), SystemMode::Engaged);
        // Past it: a fault that says why.
        let seen = w.judge("t", Some(&engaged), 501 * MS, true).unwrap();
        assert_eq!(seen.mode(), SystemMode::Fault);
        assert!(seen.fault_reason.as_str().contains("supervisor silent"));
        // Back, but still saying engaged (it has not noticed): stays a fault.
        let back = state(2, SystemMode::Engaged);
        let seen = w.judge("t", Some(&back), 600 * MS, true).unwrap();
        assert_eq!(seen.mode(), SystemMode::Fault);
        // Its own fault, then disabled after a reset: followed again.
        let fault = state(3, SystemMode::Fault);
        assert_eq!(w.judge("t", Some(&fault), 610 * MS, true).unwrap(), fault);
        let disabled = state(4, SystemMode::Disabled);
        assert_eq!(
            w.judge("t", Some(&disabled), 620 * MS, true).unwrap(),
            disabled
        );
        let engaged = state(5, SystemMode::Engaged);
        assert_eq!(
            w.judge("t", Some(&engaged), 630 * MS, true).unwrap(),
            engaged
        );
    }

    #[test]
    fn fresh_states_keep_it_followed_and_lockstep_never_judges_by_wall_time() {
        let mut w = SupervisorWatch::default();
        for seq in 1..100 {
            // One state every 400 ms: never silent for longer than the bound.
            let s = state(seq, SystemMode::Engaged);
            assert_eq!(w.judge("t", Some(&s), seq * 400 * MS, true).unwrap(), s);
        }
        let mut w = SupervisorWatch::default();
        let s = state(1, SystemMode::Engaged);
        assert_eq!(w.judge("t", Some(&s), 0, false).unwrap(), s);
        assert_eq!(w.judge("t", Some(&s), 60_000 * MS, false).unwrap(), s);
    }

    #[test]
    fn a_dead_supervisor_reads_as_a_fault_for_good_in_both_clock_modes() {
        for realtime in [false, true] {
            let mut w = SupervisorWatch::default();
            let engaged = state(1, SystemMode::Engaged);
            assert_eq!(w.judge("t", Some(&engaged), 0, realtime).unwrap(), engaged);
            w.supervisor_gone();
            let seen = w.judge("t", Some(&engaged), MS, realtime).unwrap();
            assert_eq!(seen.mode(), SystemMode::Fault);
            assert!(seen.fault_reason.as_str().contains("supervisor gone"));
            // A later state (a leftover sample) changes nothing.
            let disabled = state(2, SystemMode::Disabled);
            let seen = w.judge("t", Some(&disabled), 2 * MS, realtime).unwrap();
            assert_eq!(seen.mode(), SystemMode::Fault);
            // Dead before it ever published: a fault all the same.
            let mut w = SupervisorWatch::default();
            w.supervisor_gone();
            let seen = w.judge("t", None, 0, realtime).unwrap();
            assert_eq!(seen.mode(), SystemMode::Fault);
        }
    }
}
