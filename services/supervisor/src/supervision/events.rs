//! What goes into the core (events) and what comes out of it (actions).

use std::time::Duration;

use crate::state::TeleopInput;
use crate::status::StatusReport;

use super::commands::Command;

/// How a child process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    /// It exited with this status.
    Code(i32),
    /// A signal of this number ended it.
    Signal(i32),
}

impl ExitKind {
    /// Exit status 0.
    pub fn is_success(self) -> bool {
        self == Self::Code(0)
    }
}

impl std::fmt::Display for ExitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Code(c) => write!(f, "exit status {c}"),
            Self::Signal(s) => {
                let name = match s {
                    libc::SIGKILL => " (SIGKILL)",
                    libc::SIGTERM => " (SIGTERM)",
                    libc::SIGSEGV => " (SIGSEGV)",
                    libc::SIGABRT => " (SIGABRT)",
                    libc::SIGINT => " (SIGINT)",
                    _ => "",
                };
                write!(f, "killed by signal {s}{name}")
            }
        }
    }
}

/// The content of one heartbeat that the core uses.
#[derive(Debug, Clone, PartialEq)]
pub struct HealthReport {
    /// 0 when the service did not fill it in.
    pub pid: u32,
    /// Steps the service completed.
    pub cycles: u64,
    /// Deadline misses the service counted.
    pub misses: u64,
    /// Set when the service reports a fault of its own (`Health::STATUS_FAULT`).
    pub fault: Option<String>,
    /// Set when the service reports a warning (`Health::STATUS_WARNING`): a
    /// loss it goes on without, shown and logged, never latched.
    pub warning: Option<String>,
    /// The service completed its run (`Health::STATUS_FINISHED`, e.g. the
    /// lockstep clock reached the scenario's end): its exit ends the run.
    pub finished: bool,
}

/// Why the run ends (other than `reflex down`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShutdownCause {
    /// `--duration` (or the scenario's wall-time duration) elapsed.
    DurationElapsed,
    /// SIGINT or SIGTERM.
    Signal,
}

/// Something that happened, as the process side tells the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A `Spawn` action succeeded.
    Spawned {
        /// Index of the service.
        service: usize,
        /// Its new process.
        pid: u32,
    },
    /// A `Spawn` action failed (binary missing, fork failed).
    SpawnFailed {
        /// Index of the service.
        service: usize,
        /// What the operating system said.
        error: String,
    },
    /// A child was reaped.
    Exited {
        /// The process that ended.
        pid: u32,
        /// How it ended.
        exit: ExitKind,
        /// The last error it wrote to stderr, if any: the service's own word
        /// on why it stopped (e.g. the configuration key it rejected).
        error: Option<String>,
    },
    /// A heartbeat arrived on `system/health/<service>`.
    Heartbeat {
        /// Index of the service.
        service: usize,
        /// What it reported.
        report: HealthReport,
    },
    /// `Node::list` found this service's node dead.
    NodeDead {
        /// Index of the service.
        service: usize,
        /// The process the dead node belonged to.
        pid: u32,
    },
    /// A new teleop command arrived.
    Teleop(TeleopInput),
    /// A new master state arrived with this deadman switch (pressed = true);
    /// it counts only when the master is the deadman source.
    MasterDeadman(bool),
    /// An operator request over `system/control`.
    Request {
        /// Names the reply.
        id: u64,
        /// What the operator asked for.
        command: Command,
    },
    /// The supervisor's own loop did not run for `gap` (more than `bound`):
    /// it was stopped or starved, and no watchdog ran meanwhile.
    Stalled {
        /// Since the previous loop round.
        gap: Duration,
        /// The bound it exceeded.
        bound: Duration,
    },
    /// The run is to end.
    Shutdown(ShutdownCause),
}

/// How the run ended; the exit code of `reflex up`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunOutcome {
    /// No fault latched during the run.
    Clean = 0,
    /// A fault was latched at some point of the run.
    Faulted = 1,
    /// The start-up failed: a service ended before its first heartbeat, or
    /// services did not all become healthy within the startup timeout.
    Unhealthy = 4,
}

/// The answer to an operator request.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// Done; a message for the operator.
    Ok(String),
    /// Refused; why.
    Err(String),
    /// The `reflex status` document.
    Status(StatusReport),
}

/// What the process side is to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start service `.0`; the result comes back as `Spawned` or `SpawnFailed`.
    Spawn(usize),
    /// SIGTERM.
    Terminate {
        /// Index of the service.
        service: usize,
        /// Its process.
        pid: u32,
    },
    /// SIGKILL.
    Kill {
        /// Index of the service.
        service: usize,
        /// Its process.
        pid: u32,
    },
    /// The system state changed: publish it now.
    PublishState,
    /// Answer request `id`.
    Reply {
        /// The request's id.
        id: u64,
        /// The answer.
        reply: Reply,
    },
    /// All services are down: exit with this outcome
    /// ([`super::SupervisorCore::report`] tells the rest).
    Exit(RunOutcome),
}
