//! Why the system does not engage: the engage rule refuses a held deadman
//! while the command is not near zero, which would otherwise go unsaid.

use reflex_msgs::SystemMode;

use crate::state::{EngageLimits, TeleopInput};

/// A held deadman that did not engage because the command was not at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngageRefusal {
    /// |commanded linear rate|, m/s.
    pub linear_rate: f64,
    /// |commanded angular rate|, rad/s.
    pub angular_rate: f64,
    /// The thresholds it exceeded (`safety.engage_max_*_rate`).
    pub limits: EngageLimits,
}

impl EngageRefusal {
    /// The commanded rates against their thresholds.
    fn write_rates(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "linear rate {:.4} m/s (safety.engage_max_linear_rate {:.4} m/s), \
             angular rate {:.4} rad/s (safety.engage_max_angular_rate {:.4} rad/s)",
            self.linear_rate,
            self.limits.max_linear_rate,
            self.angular_rate,
            self.limits.max_angular_rate
        )
    }
}

impl std::fmt::Display for EngageRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the deadman is held but the command is not near zero: ")?;
        self.write_rates(f)?;
        write!(f, "; the system engages only from a command at rest")
    }
}

/// Why the system never engaged during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NotEngaged {
    /// No teleop command arrived (no master or script in this run).
    NoTeleop,
    /// Commands arrived, but none held the deadman.
    DeadmanNeverHeld,
    /// The deadman was held only while a fault was latched.
    HeldOnlyInFault,
    /// The deadman was held with a command above the engage thresholds (the latest such).
    CommandNotAtRest(EngageRefusal),
}

impl std::fmt::Display for NotEngaged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoTeleop => write!(f, "no teleop command arrived"),
            Self::DeadmanNeverHeld => write!(f, "the deadman was never held"),
            Self::HeldOnlyInFault => {
                write!(f, "the deadman was held only while a fault was latched")
            }
            Self::CommandNotAtRest(r) => {
                write!(
                    f,
                    "the deadman was held but the command was never near zero (last: "
                )?;
                r.write_rates(f)?;
                write!(f, ")")
            }
        }
    }
}

/// What the teleop input did to the engage rule over the run.
#[derive(Debug, Default)]
pub(super) struct EngageWatch {
    teleop_seen: bool,
    deadman_seen: bool,
    engaged: bool,
    /// The current press was refused and said so; a release re-arms.
    press_refused: bool,
    last_refusal: Option<EngageRefusal>,
}

impl EngageWatch {
    /// Look at `t` after the state machine took it and is now in `mode`.
    /// Returns a refusal to report: the first one of each deadman press, so the
    /// log says it once rather than every cycle.
    pub(super) fn observe(
        &mut self,
        t: TeleopInput,
        mode: SystemMode,
        limits: EngageLimits,
    ) -> Option<EngageRefusal> {
        self.teleop_seen = true;
        if mode == SystemMode::Engaged {
            self.engaged = true;
        }
        if !t.deadman {
            self.press_refused = false;
            return None;
        }
        self.deadman_seen = true;
        if mode != SystemMode::Disabled || limits.admits(&t) {
            return None;
        }
        let refusal = EngageRefusal {
            linear_rate: t.linear_rate,
            angular_rate: t.angular_rate,
            limits,
        };
        self.last_refusal = Some(refusal);
        if self.press_refused {
            return None;
        }
        self.press_refused = true;
        Some(refusal)
    }

    /// Why the system never engaged; `None` once it did.
    pub(super) fn not_engaged(&self) -> Option<NotEngaged> {
        if self.engaged {
            None
        } else if let Some(r) = self.last_refusal {
            Some(NotEngaged::CommandNotAtRest(r))
        } else if self.deadman_seen {
            Some(NotEngaged::HeldOnlyInFault)
        } else if self.teleop_seen {
            Some(NotEngaged::DeadmanNeverHeld)
        } else {
            Some(NotEngaged::NoTeleop)
        }
    }
}
