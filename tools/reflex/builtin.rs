//! Entry points of the built-in services (`reflex service NAME`), keyed by the
//! names in `reflex_runtime::config::BUILTIN_SERVICES`.

use std::process::ExitCode;

use reflex_runtime::config::Invocation;

use crate::exit;

pub fn dispatch(builtin: &str, inv: &Invocation) -> ExitCode {
    match builtin {
        "logger" => logger(inv),
        "sim" => service_result(reflex_sim::run(inv)),
        "jr3-reader" => service_result(reflex_jr3_reader::run(inv)),
        "script" => service_result(reflex_script::run(inv)),
        "merlin-link" => service_result(reflex_merlin_link::run(inv)),
        "master-rt" => service_result(reflex_master_rt::run(inv)),
        "force-reflection" => service_result(reflex_force_reflection::run(inv)),
        other => {
            // BUILTIN_SERVICES and this match are kept in step; a name in one but not
            // the other is a build mistake, reported rather than panicking.
            eprintln!("error: built-in service \"{other}\" has no entry point in this executable");
            ExitCode::from(exit::INTERNAL)
        }
    }
}

fn logger(inv: &Invocation) -> ExitCode {
    // run_invocation honours the supervisor's --clock override, so the
    // logger's channels match the mode every other service was started in.
    match reflex_logger::run_invocation(inv) {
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

fn service_result(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = %format!("{e:#}"), "service failed");
            ExitCode::FAILURE
        }
    }
}
