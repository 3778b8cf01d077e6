//! Entry points of the built-in services (`reflex service NAME`), keyed by the
//! names in `reflex_runtime::config::BUILTIN_SERVICES`.

use std::process::ExitCode;

use reflex_runtime::config::Invocation;

use crate::exit;

pub fn dispatch(builtin: &str, inv: &Invocation) -> ExitCode {
    match builtin {
        "logger" => logger(inv),
        other => {
            // BUILTIN_SERVICES and this match are kept in step; a name in one but not
            // the other is a build mistake, reported rather than panicking.
            eprintln!("error: built-in service \"{other}\" has no entry point in this executable");
            ExitCode::from(exit::INTERNAL)
        }
    }
}

fn logger(inv: &Invocation) -> ExitCode {
    let args = reflex_logger::LoggerArgs {
        config: inv.config.clone(),
        scenario: inv.scenario.clone(),
        record: inv.record.clone(),
        arms: None,
        name: inv.name.clone(),
    };
    match reflex_logger::run(args) {
        Ok(summary) => {
            tracing::info!(?summary, "recording finished");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!(error = %e, "logger failed");
            ExitCode::FAILURE
        }
    }
}
