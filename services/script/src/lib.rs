//! reflex-script: a scripted operator. Publishes `teleop/<slave>/command`
//! from the scenario's `[command]` table so the slave site runs without the
//! master site (issue #4, item 5).
//!
//! The `[command]` table ([`CommandScript`]) is parsed with the rest of the
//! scenario by `reflex_scenario::Scenario`.
//!
//! - [`player`]: the pure playback, [`ScriptPlayer::command_at`];
//! - [`service`]: the harness shell and the entry point [`run`].

pub mod player;
pub mod service;

pub use player::{ScriptCommand, ScriptPlayer};
pub use reflex_scenario::command::{CommandScript, Segment, SegmentCommand};
pub use service::{LockstepTrigger, ScriptService, run};
