//! The system state machine of docs/architecture.md §6: Disabled → Engaged on a deadman press
//! with a near-zero command; Engaged → Disabled on release; any watchdog trip →
//! Fault, latched with its reason until a `reset` while the deadman is released.

use reflex_msgs::SystemMode;

/// What the supervisor knows of the operator's command (from `teleop/<slave>/command`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopInput {
    /// The operator's deadman switch is pressed.
    pub deadman: bool,
    /// |commanded linear rate|, m/s.
    pub linear_rate: f64,
    /// |commanded angular rate|, rad/s.
    pub angular_rate: f64,
}

impl TeleopInput {
    /// Deadman released, no command: what holds when no master is running.
    pub const RELEASED: Self = Self {
        deadman: false,
        linear_rate: 0.0,
        angular_rate: 0.0,
    };
}

/// Where the operator's deadman comes from (the scenario's `[command] source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeadmanSource {
    /// The teleop command's own flag (`teleop/<slave>/command`): the script,
    /// or any source that is not the master.
    #[default]
    Teleop,
    /// The master's debounced switch (`master/<master>/state`): the
    /// exoskeleton is the command source.
    Master,
}

/// The operator input the engage rule sees: the deadman from its
/// [`DeadmanSource`], the commanded rates always from the teleop command
/// (engage needs them near zero whoever holds the deadman).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorInputs {
    source: DeadmanSource,
    master_deadman: bool,
    /// The latest teleop command's rates; none before the first command.
    rates: Option<(f64, f64)>,
}

impl OperatorInputs {
    /// Nothing received yet: deadman released.
    pub fn new(source: DeadmanSource) -> Self {
        Self {
            source,
            master_deadman: false,
            rates: None,
        }
    }

    /// Where the deadman comes from.
    pub fn source(&self) -> DeadmanSource {
        self.source
    }

    /// A new teleop command: the input to apply (its deadman replaced by the
    /// master's when the master is the source).
    pub fn teleop(&mut self, t: TeleopInput) -> TeleopInput {
        self.rates = Some((t.linear_rate, t.angular_rate));
        match self.source {
            DeadmanSource::Teleop => t,
            DeadmanSource::Master => TeleopInput {
                deadman: self.master_deadman,
                ..t
            },
        }
    }

    /// A new master state with its deadman switch: the input to apply, if
    /// any. None when the teleop command holds the deadman (the master's
    /// switch is not the rule's then), or before the first teleop command
    /// (nothing to judge the rates by; that command applies it).
    pub fn master_deadman(&mut self, pressed: bool) -> Option<TeleopInput> {
        if self.source != DeadmanSource::Master {
            return None;
        }
        self.master_deadman = pressed;
        let (linear_rate, angular_rate) = self.rates?;
        Some(TeleopInput {
            deadman: pressed,
            linear_rate,
            angular_rate,
        })
    }
}

/// Thresholds of the engage rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngageLimits {
    /// `safety.engage_max_linear_rate`, m/s.
    pub max_linear_rate: f64,
    /// `safety.engage_max_angular_rate`, rad/s.
    pub max_angular_rate: f64,
}

impl EngageLimits {
    /// The command is near enough to zero to engage on (no jump on engage).
    pub fn admits(&self, t: &TeleopInput) -> bool {
        t.linear_rate <= self.max_linear_rate && t.angular_rate <= self.max_angular_rate
    }
}

/// Why a reset was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResetRefused {
    /// The deadman is pressed: a reset needs it released.
    #[error("release the deadman before resetting the fault")]
    DeadmanPressed,
    /// A fault condition is still active (it names it).
    #[error("the fault condition persists: {0}")]
    StillFaulty(String),
}

/// The system state, with its latched fault reason and transition counter.
#[derive(Debug, Clone)]
pub struct SystemStateMachine {
    mode: SystemMode,
    fault: Option<String>,
    deadman: bool,
    transition: u64,
    limits: EngageLimits,
    /// A fault was latched at some point of this run (for the exit code).
    ever_faulted: bool,
    /// Every reason latched this run, in order (one per latch, not per trip).
    faults: Vec<String>,
}

impl SystemStateMachine {
    /// Starts Disabled, no fault, deadman released.
    pub fn new(limits: EngageLimits) -> Self {
        Self {
            mode: SystemMode::Disabled,
            fault: None,
            deadman: false,
            transition: 0,
            limits,
            ever_faulted: false,
            faults: Vec::new(),
        }
    }

    /// The current system mode (disabled, engaged or fault).
    pub fn mode(&self) -> SystemMode {
        self.mode
    }

    /// The latched fault's reason (only in `Fault`).
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// The deadman state of the latest teleop command (true = pressed).
    pub fn deadman(&self) -> bool {
        self.deadman
    }

    /// +1 on every change of mode or reason.
    pub fn transition(&self) -> u64 {
        self.transition
    }

    /// A fault was latched at some point of this run (decides the exit code).
    pub fn ever_faulted(&self) -> bool {
        self.ever_faulted
    }

    /// The reason of every fault latched this run, in order (a trip while
    /// already in fault adds none).
    pub fn faults(&self) -> &[String] {
        &self.faults
    }

    fn set(&mut self, mode: SystemMode) -> bool {
        if self.mode == mode {
            return false;
        }
        self.mode = mode;
        self.transition += 1;
        true
    }

    /// Feed the latest teleop command; returns true when the state changed.
    pub fn on_teleop(&mut self, t: TeleopInput) -> bool {
        if !(t.linear_rate.is_finite() && t.angular_rate.is_finite()) {
            // Non-finite numbers are a fault, never propagated (docs/architecture.md §6).
            self.deadman = t.deadman;
            return self.trip("teleop command is not finite");
        }
        self.deadman = t.deadman;
        match self.mode {
            SystemMode::Fault => false,
            SystemMode::Disabled => {
                t.deadman && self.limits.admits(&t) && self.set(SystemMode::Engaged)
            }
            SystemMode::Engaged => !t.deadman && self.set(SystemMode::Disabled),
        }
    }

    /// A watchdog (or other safety rule) tripped: latch Fault with `reason`. The first
    /// reason stays until reset; returns true when this trip changed the state.
    pub fn trip(&mut self, reason: &str) -> bool {
        self.ever_faulted = true;
        if self.mode == SystemMode::Fault {
            return false;
        }
        self.fault = Some(reason.to_string());
        self.faults.push(reason.to_string());
        self.set(SystemMode::Fault)
    }

    /// Operator reset. Clears a latched fault only while the deadman is released and
    /// no fault condition is active (`active_condition` names one, if any). Resetting
    /// a system that is not in fault is a no-op.
    pub fn reset(&mut self, active_condition: Option<&str>) -> Result<bool, ResetRefused> {
        if self.mode != SystemMode::Fault {
            return Ok(false);
        }
        if self.deadman {
            return Err(ResetRefused::DeadmanPressed);
        }
        if let Some(c) = active_condition {
            return Err(ResetRefused::StillFaulty(c.to_string()));
        }
        self.fault = None;
        // Back to Disabled: motion needs a fresh deadman press (docs/architecture.md §6).
        Ok(self.set(SystemMode::Disabled))
    }
}

/// "disabled" | "engaged" | "fault", as `reflex status --json` prints it.
pub fn mode_name(mode: SystemMode) -> &'static str {
    match mode {
        SystemMode::Disabled => "disabled",
        SystemMode::Engaged => "engaged",
        SystemMode::Fault => "fault",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: EngageLimits = EngageLimits {
        max_linear_rate: 0.005,
        max_angular_rate: 0.01,
    };

    fn teleop(deadman: bool, lin: f64, ang: f64) -> TeleopInput {
        TeleopInput {
            deadman,
            linear_rate: lin,
            angular_rate: ang,
        }
    }

    #[test]
    fn starts_disabled() {
        let sm = SystemStateMachine::new(LIMITS);
        assert_eq!(sm.mode(), SystemMode::Disabled);
        assert_eq!(sm.fault(), None);
        assert_eq!(sm.transition(), 0);
    }

    #[test]
    fn engages_only_with_deadman_and_near_zero_command() {
        let mut sm = SystemStateMachine::new(LIMITS);
        assert!(!sm.on_teleop(teleop(false, 0.0, 0.0)));
        assert!(
            !sm.on_teleop(teleop(true, 0.1, 0.0)),
            "large linear rate must not engage"
        );
        assert!(
            !sm.on_teleop(teleop(true, 0.0, 0.5)),
            "large angular rate must not engage"
        );
        assert_eq!(sm.mode(), SystemMode::Disabled);
        assert!(sm.on_teleop(teleop(true, 0.001, 0.001)));
        assert_eq!(sm.mode(), SystemMode::Engaged);
        // Once engaged, the command may grow.
        assert!(!sm.on_teleop(teleop(true, 0.2, 0.3)));
        assert_eq!(sm.mode(), SystemMode::Engaged);
        assert!(sm.on_teleop(teleop(false, 0.2, 0.3)));
        assert_eq!(sm.mode(), SystemMode::Disabled);
        assert_eq!(sm.transition(), 2);
    }

    #[test]
    fn trip_latches_the_first_reason() {
        let mut sm = SystemStateMachine::new(LIMITS);
        sm.on_teleop(teleop(true, 0.0, 0.0));
        assert!(sm.trip("service a exited"));
        assert!(!sm.trip("service b heartbeat late"));
        assert_eq!(sm.mode(), SystemMode::Fault);
        assert_eq!(sm.fault(), Some("service a exited"));
        assert_eq!(sm.faults(), ["service a exited"]);
        // Teleop cannot leave fault, neither release nor press.
        assert!(!sm.on_teleop(teleop(false, 0.0, 0.0)));
        assert!(!sm.on_teleop(teleop(true, 0.0, 0.0)));
        assert_eq!(sm.mode(), SystemMode::Fault);
    }

    #[test]
    fn reset_requires_deadman_released_and_no_active_condition() {
        let mut sm = SystemStateMachine::new(LIMITS);
        sm.trip("service a exited");
        sm.on_teleop(teleop(true, 0.0, 0.0));
        assert_eq!(sm.reset(None), Err(ResetRefused::DeadmanPressed));
        sm.on_teleop(teleop(false, 0.0, 0.0));
        assert_eq!(
            sm.reset(Some("service a is not running")),
            Err(ResetRefused::StillFaulty("service a is not running".into()))
        );
        assert_eq!(sm.mode(), SystemMode::Fault);
        assert_eq!(sm.reset(None), Ok(true));
        assert_eq!(sm.mode(), SystemMode::Disabled);
        assert_eq!(sm.fault(), None);
        assert!(sm.ever_faulted());
        // A fresh press is needed to engage again.
        assert!(sm.on_teleop(teleop(true, 0.0, 0.0)));
        assert_eq!(sm.mode(), SystemMode::Engaged);
        // A second latch after the reset adds to the run's list.
        assert!(sm.trip("service b heartbeat late"));
        assert_eq!(
            sm.faults(),
            ["service a exited", "service b heartbeat late"]
        );
    }

    #[test]
    fn reset_without_fault_is_a_no_op() {
        let mut sm = SystemStateMachine::new(LIMITS);
        assert_eq!(sm.reset(None), Ok(false));
        assert!(!sm.ever_faulted());
    }

    #[test]
    fn the_teleop_source_ignores_the_master_switch() {
        let mut inputs = OperatorInputs::new(DeadmanSource::Teleop);
        assert_eq!(
            inputs.teleop(teleop(true, 0.001, 0.0)),
            teleop(true, 0.001, 0.0)
        );
        assert_eq!(inputs.master_deadman(false), None);
        assert_eq!(
            inputs.teleop(teleop(false, 0.0, 0.0)),
            teleop(false, 0.0, 0.0)
        );
        assert_eq!(inputs.master_deadman(true), None);
    }

    #[test]
    fn the_master_source_takes_the_deadman_from_the_master_and_the_rates_from_the_command() {
        let mut inputs = OperatorInputs::new(DeadmanSource::Master);
        // No command yet: a press has no rates to be judged by.
        assert_eq!(inputs.master_deadman(true), None);
        // The command's own flag does not count; the master's press does.
        assert_eq!(
            inputs.teleop(teleop(false, 0.002, 0.003)),
            teleop(true, 0.002, 0.003)
        );
        assert_eq!(
            inputs.master_deadman(false),
            Some(teleop(false, 0.002, 0.003))
        );
        assert_eq!(
            inputs.teleop(teleop(true, 0.0, 0.0)),
            teleop(false, 0.0, 0.0)
        );
        assert_eq!(inputs.master_deadman(true), Some(teleop(true, 0.0, 0.0)));
    }

    #[test]
    fn non_finite_command_is_a_fault() {
        let mut sm = SystemStateMachine::new(LIMITS);
        assert!(sm.on_teleop(teleop(true, f64::NAN, 0.0)));
        assert_eq!(sm.mode(), SystemMode::Fault);
        assert_eq!(sm.fault(), Some("teleop command is not finite"));
    }
}
