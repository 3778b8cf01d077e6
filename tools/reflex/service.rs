//! `reflex service NAME`: run one built-in service in this process (the
//! supervisor starts each service this way; docs/architecture.md §1).

use std::path::Path;
use std::process::ExitCode;

use reflex_runtime::config::{BUILTIN_SERVICES, Invocation};

use crate::exit;

/// Run one built-in service (the supervisor starts services this way).
#[derive(Debug, clap::Args)]
pub struct ServiceCmd {
    /// Built-in service to run.
    pub builtin: String,
    /// `--name NAME --config FILE [--clock MODE] [--run-dir DIR] [--scenario FILE]
    /// [--record FILE]` and the service's own arguments.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub args: Vec<String>,
}

/// Name the process `reflex-NAME` and set up tracing: stderr, plus JSON lines in
/// `<run_dir>/<service>.log` when a run directory is given.
pub fn init_process(service: &str, run_dir: Option<&Path>) {
    init_process_with(service, run_dir, reflex_runtime::logging::StderrLog::All);
}

/// [`init_process`] with the human-readable log lines chosen by `human`.
pub fn init_process_with(
    service: &str,
    run_dir: Option<&Path>,
    human: reflex_runtime::logging::StderrLog,
) {
    reflex_supervisor::process::set_process_name(&format!("reflex-{service}"));
    if let Err(e) = reflex_runtime::logging::init_with(service, run_dir, human) {
        eprintln!("warning: logging: {e}");
    }
}

pub fn run(cmd: ServiceCmd) -> ExitCode {
    if !BUILTIN_SERVICES.contains(&cmd.builtin.as_str()) {
        eprintln!(
            "error: no built-in service \"{}\" (built-in: {})",
            cmd.builtin,
            BUILTIN_SERVICES.join(", ")
        );
        return ExitCode::from(exit::USAGE);
    }
    let mut args = cmd.args.clone();
    if !args
        .iter()
        .any(|a| a == "--name" || a.starts_with("--name="))
    {
        args.extend(["--name".to_string(), cmd.builtin.clone()]);
    }
    let inv = match Invocation::parse(args) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(exit::USAGE);
        }
    };
    init_process(&inv.name, inv.run_dir.as_deref());
    crate::builtin::dispatch(&cmd.builtin, &inv)
}
