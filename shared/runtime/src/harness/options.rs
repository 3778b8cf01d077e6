//! How the harness runs one service: its name, system, rate, pinning and
//! scheduling, and step limit.

use super::{SCHED_FIFO_PRIORITY, ServiceError};
use crate::config::{ClockMode, SystemConfig};
use crate::node::SystemContext;

/// How the harness runs one service.
#[derive(Debug, Clone)]
pub struct HarnessOptions {
    /// Service name: node `reflex-<service>`, heartbeat `system/health/<service>`.
    pub service: String,
    /// The system the service joins.
    pub context: SystemContext,
    /// Step rate of a periodic source; expected trigger rate of a triggered
    /// service (its deadline is one period).
    pub rate_hz: f64,
    /// CPU core to pin the service's thread to.
    pub core: Option<usize>,
    /// SCHED_FIFO priority (and mlockall) to attempt; `None`: leave scheduling alone.
    pub sched_fifo_priority: Option<i32>,
    /// Stop after this many steps (lockstep runs of fixed length).
    pub max_steps: Option<u64>,
    /// Install SIGINT/SIGTERM handlers (off in tests running several harnesses).
    pub handle_signals: bool,
}

impl HarnessOptions {
    /// Options for `service` at `rate_hz`: no pinning, no SCHED_FIFO, no step
    /// limit, signal handlers installed.
    pub fn new(service: impl Into<String>, context: SystemContext, rate_hz: f64) -> Self {
        Self {
            service: service.into(),
            context,
            rate_hz,
            core: None,
            sched_fifo_priority: None,
            max_steps: None,
            handle_signals: true,
        }
    }

    /// Options for service `name` of a loaded config: its rate, core, and
    /// SCHED_FIFO ([`SCHED_FIFO_PRIORITY`]) in realtime mode only, unless the
    /// config's `[system] sched_fifo` is false; lockstep waits poll, and a
    /// FIFO poller could starve the other processes on a small machine.
    pub fn from_config(
        config: &SystemConfig,
        clock: ClockMode,
        name: &str,
    ) -> Result<Self, ServiceError> {
        let service = config.service(name).ok_or_else(|| {
            ServiceError::Failed(format!(
                "{}: no service named `{name}` in [[services]]",
                config.path.display()
            ))
        })?;
        let context = SystemContext::from_config(config, clock);
        let mut options = Self::new(name, context, service.rate_hz);
        options.core = service.core;
        options.sched_fifo_priority = match clock {
            ClockMode::Realtime if config.sched_fifo => Some(SCHED_FIFO_PRIORITY),
            ClockMode::Realtime | ClockMode::Lockstep => None,
        };
        Ok(options)
    }
}
