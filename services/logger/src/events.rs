//! `/system/events`: every system state change and every fault, with its
//! reason, derived from `system/state` transitions and the services' health.

use crate::ros2::Time;
use reflex_msgs::{Health, SystemMode, SystemState};
use serde::{Deserialize, Serialize};

/// MCAP schema name of the `/system/events` topic.
pub const SCHEMA_NAME: &str = "reflex_msgs/msg/SystemEvent";

/// One event. `kind` is `state` (a state change that is not a fault),
/// `fault` (the system latched FAULT), `service_fault` (a service reported a
/// fault of its own in its heartbeat) or `service_warning` (a service reported
/// a warning: a loss it goes on without, which the system does not latch).
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "SystemEvent")]
pub struct SystemEvent {
    /// Time of the sample the event was seen in, on the recording's time base.
    pub stamp: Time,
    /// Control tick of the sample the event was seen in.
    pub tick: u64,
    /// `state`, `fault`, `service_fault` or `service_warning` (see the struct doc).
    pub kind: String,
    /// `supervisor` for system state changes, else the service name.
    pub source: String,
    /// System state before and after (`disabled`, `engaged`, `fault`;
    /// `unknown` before the first `system/state` sample).
    pub previous_state: String,
    /// System state after the event (unchanged for `service_fault`).
    pub state: String,
    /// The supervisor's transition counter after the change (0 for service faults).
    pub transition: u64,
    /// Transitions the logger did not see (the counter jumped by more than 1).
    pub missed_transitions: u64,
    /// The supervisor's fault reason for `fault`, the service's fault text for
    /// `service_fault`, empty for `state`.
    pub reason: String,
}

/// ros2msg schema text of [`SystemEvent`] (package `reflex_msgs`).
pub fn schema_text() -> Result<String, crate::msgdef::MsgDefError> {
    crate::msgdef::definition_text(crate::records::PACKAGE, &SystemEvent::default())
}

/// Name of a system mode as recorded in events: `disabled`, `engaged` or `fault`.
pub fn mode_name(m: SystemMode) -> &'static str {
    match m {
        SystemMode::Disabled => "disabled",
        SystemMode::Engaged => "engaged",
        SystemMode::Fault => "fault",
    }
}

#[derive(Debug, Clone, Copy)]
struct SeenState {
    mode: SystemMode,
    transition: u64,
}

/// Turns the stream of `system/state` and health samples into events.
#[derive(Default)]
pub struct EventTracker {
    state: Option<SeenState>,
    /// Last fault text reported per service (index = health channel).
    service_faults: Vec<String>,
}

impl EventTracker {
    /// A tracker for `services` health channels (indices `0..services`; health
    /// from a higher index is ignored).
    pub fn new(services: usize) -> EventTracker {
        EventTracker {
            state: None,
            service_faults: vec![String::new(); services],
        }
    }

    /// An event when `s` changes the system state (the first sample counts
    /// as a change from `unknown`), stamped `time_ns` (the recording's time base).
    pub fn system_state(&mut self, s: &SystemState, time_ns: u64) -> Option<SystemEvent> {
        let mode = s.mode();
        let previous = self.state;
        let changed = match previous {
            None => true,
            Some(p) => p.transition != s.transition || p.mode != mode,
        };
        self.state = Some(SeenState {
            mode,
            transition: s.transition,
        });
        if !changed {
            return None;
        }
        let missed = match previous {
            Some(p) if s.transition > p.transition => s.transition - p.transition - 1,
            _ => 0,
        };
        let reason = if mode == SystemMode::Fault {
            s.fault_reason.as_str().to_string()
        } else {
            String::new()
        };
        Some(SystemEvent {
            stamp: Time::from_ns(time_ns),
            tick: s.header.tick,
            kind: if mode == SystemMode::Fault {
                "fault"
            } else {
                "state"
            }
            .to_string(),
            source: "supervisor".to_string(),
            previous_state: previous
                .map_or("unknown", |p| mode_name(p.mode))
                .to_string(),
            state: mode_name(mode).to_string(),
            transition: s.transition,
            missed_transitions: missed,
            reason,
        })
    }

    /// An event when service `index` (named `service`) reports a new fault
    /// or warning text, stamped `time_ns` (the recording's time base).
    pub fn health(
        &mut self,
        index: usize,
        service: &str,
        h: &Health,
        time_ns: u64,
    ) -> Option<SystemEvent> {
        let text = h.last_fault.as_str();
        let slot = self.service_faults.get_mut(index)?;
        if text.is_empty() || slot == text {
            return None;
        }
        slot.clear();
        slot.push_str(text);
        let state = self.state.map_or("unknown", |s| mode_name(s.mode));
        let warning =
            h.status & Health::STATUS_WARNING != 0 && h.status & Health::STATUS_FAULT == 0;
        Some(SystemEvent {
            stamp: Time::from_ns(time_ns),
            tick: h.header.tick,
            kind: if warning {
                "service_warning"
            } else {
                "service_fault"
            }
            .to_string(),
            source: service.to_string(),
            previous_state: state.to_string(),
            state: state.to_string(),
            transition: 0,
            missed_transitions: 0,
            reason: text.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(mode: SystemMode, transition: u64, reason: &str) -> SystemState {
        let mut s = SystemState {
            state: mode as u32,
            transition,
            ..Default::default()
        };
        s.fault_reason.set(reason);
        s
    }

    #[test]
    fn every_transition_once_with_reason() {
        let mut t = EventTracker::new(1);
        let e = t
            .system_state(&state(SystemMode::Disabled, 0, ""), 0)
            .unwrap();
        assert_eq!(
            (e.previous_state.as_str(), e.state.as_str()),
            ("unknown", "disabled")
        );
        assert!(
            t.system_state(&state(SystemMode::Disabled, 0, ""), 0)
                .is_none()
        );
        let e = t
            .system_state(&state(SystemMode::Engaged, 1, ""), 0)
            .unwrap();
        assert_eq!((e.kind.as_str(), e.state.as_str()), ("state", "engaged"));
        let e = t
            .system_state(
                &state(SystemMode::Fault, 4, "watchdog: jr3 heartbeat late"),
                0,
            )
            .unwrap();
        assert_eq!(e.kind, "fault");
        assert_eq!(e.previous_state, "engaged");
        assert_eq!(e.reason, "watchdog: jr3 heartbeat late");
        assert_eq!(e.missed_transitions, 2);
        assert!(
            t.system_state(&state(SystemMode::Fault, 4, "x"), 0)
                .is_none()
        );
    }

    #[test]
    fn service_fault_reported_once_per_new_text() {
        let mut t = EventTracker::new(2);
        let mut h = Health::default();
        assert!(t.health(1, "sim", &h, 0).is_none());
        h.last_fault.set("pty closed");
        let e = t.health(1, "sim", &h, 0).unwrap();
        assert_eq!(
            (e.kind.as_str(), e.source.as_str()),
            ("service_fault", "sim")
        );
        assert_eq!(e.reason, "pty closed");
        assert!(t.health(1, "sim", &h, 0).is_none());
        assert!(t.health(0, "other", &h, 0).is_some());
        assert!(t.health(5, "bad index", &h, 0).is_none());
        let mut w = Health {
            status: Health::STATUS_WARNING,
            ..Default::default()
        };
        w.last_fault
            .set("recording r.mcap: No space left on device");
        let e = t.health(0, "logger", &w, 0).unwrap();
        assert_eq!(e.kind, "service_warning");
    }

    #[test]
    fn schema_text_is_flat() {
        let text = schema_text().unwrap();
        assert!(text.starts_with("builtin_interfaces/Time stamp\nuint64 tick\nstring kind\n"));
        assert!(text.contains("MSG: builtin_interfaces/Time\n"));
    }
}
