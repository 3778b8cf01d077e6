//! reflex-supervisor: the safety authority (docs/architecture.md §1, §6). It spawns every
//! service in dependency order, watches them (child exit via `waitpid`, dead
//! iceoryx2 nodes, late heartbeats, late trigger inputs), restarts them by
//! policy, owns the system state (disabled / engaged / fault, latched) on
//! `system/state`, and answers the `reflex` CLI over request-response.
//!
//! The decisions are a pure state machine ([`supervision::SupervisorCore::step`]);
//! [`run()`] is the process around it.

pub mod control;
pub mod ipc;
pub mod process;
pub mod run;
pub mod state;
pub mod status;
pub mod supervision;

pub use crate::supervision::{Command, NotEngaged, RunOutcome, RunReport};
pub use run::{RunError, RunObserver, RunOptions, run, run_observed};
pub use state::DeadmanSource;
pub use status::StatusReport;
