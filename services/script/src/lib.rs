//! reflex-script: a scripted operator. Publishes `teleop/<slave>/command`
//! from the scenario's `[command]` table so the slave site runs without the
//! master site (issue #4, item 5).
//!
//! - [`script`]: the `[command]` table parser ([`CommandScript`]);
//! - [`player`]: the pure playback, [`ScriptPlayer::command_at`];
//! - [`service`]: the harness shell and the entry point [`run`].

pub mod player;
pub mod script;
pub mod service;

pub use player::{ScriptCommand, ScriptPlayer};
pub use script::{CommandScript, ScriptError, Segment, SegmentCommand};
pub use service::{LockstepTrigger, ScriptService, run};
