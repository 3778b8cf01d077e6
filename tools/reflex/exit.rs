//! Exit codes shared by the subcommands (documented in `reflex up --help` and
//! each control command's help).

use std::process::ExitCode;

use reflex_runtime::config::ConfigError;

/// The supervisor refused the request (e.g. reset while the deadman is pressed).
pub const REFUSED: u8 = 1;
/// Usage or configuration error.
pub const USAGE: u8 = 2;
/// `up`: another supervisor runs on this prefix; control commands: none runs.
pub const ANOTHER_SUPERVISOR: u8 = 3;
pub const NO_SUPERVISOR: u8 = 3;
/// iceoryx2 or the OS refused something; or the supervisor did not answer.
pub const INTERNAL: u8 = 5;
/// The system on this prefix belongs to another user (permission denied).
pub const NOT_OWNER: u8 = 6;

pub fn config_error(e: &ConfigError) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(USAGE)
}
