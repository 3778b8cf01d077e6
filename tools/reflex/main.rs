//! `reflex`: the operator's CLI and the one executable of the system.
//!
//! A small dispatcher: each subcommand lives in its own module and returns
//! `anyhow::Result`; errors end here as one line on stderr.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod builtin;
mod ctl;
mod exit;
mod kin;
mod plotting;
mod preflight;
mod progress;
mod replay;
mod report;
mod service;
mod summary;
mod tare;
mod up;

#[derive(Parser, Debug)]
#[command(
    name = "reflex",
    version,
    about = "Force-reflecting teleoperation runtime"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Arm kinematics: forward pose and Jacobian, Merlin inverse pose.
    Kin(kin::KinArgs),
    /// Start the system: the supervisor and every configured service.
    Up(up::UpArgs),
    /// System state and every service's pid, state, cycles, misses, restarts, last fault.
    Status(ctl::StatusArgs),
    /// Stop one service (not a fault; it is not watched while stopped).
    Stop(ctl::ServiceArgs),
    /// Start a stopped service.
    Start(ctl::ServiceArgs),
    /// Stop and start one service.
    Restart(ctl::ServiceArgs),
    /// Stop every service in reverse start order, then the supervisor.
    Down(ctl::ConfigArgs),
    /// Clear a latched fault (only while the deadman is released).
    Reset(ctl::ConfigArgs),
    /// Tare the JR3 now (arm unloaded) and wait until the reader completed it.
    Tare(tare::TareArgs),
    /// Plots and summary of a recording: PNGs, report.html, the run summary.
    Report(report::ReportArgs),
    /// Measurements of the runtime on this machine (latency, lockstep throughput).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// Re-run one service against its recorded inputs; compare its outputs bit for bit.
    Replay(replay::ReplayArgs),
    /// Run one built-in service (the supervisor starts services this way).
    Service(service::ServiceCmd),
}

/// A bad invocation or bad input data (exit code 2, like clap's usage errors).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Shorthand for returning a [`UsageError`].
#[macro_export]
macro_rules! usage_error {
    ($($arg:tt)*) => {
        anyhow::Error::new($crate::UsageError(format!($($arg)*)))
    };
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Kin(args) => kin::run(args),
        Command::Report(args) => report::run(args),
        Command::Bench(cmd) => bench::run(cmd),
        // These report through their own documented exit codes.
        Command::Up(args) => return up::run(args),
        Command::Replay(args) => return replay::run(args),
        Command::Status(args) => return ctl::status(args),
        Command::Stop(args) => return ctl::stop(args),
        Command::Start(args) => return ctl::start(args),
        Command::Restart(args) => return ctl::restart(args),
        Command::Down(args) => return ctl::down(args),
        Command::Reset(args) => return ctl::reset(args),
        Command::Tare(args) => return tare::run(args),
        Command::Service(args) => return service::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // `{:#}` joins the context chain with ": ", keeping it one line.
            let text = format!("{error:#}").replace('\n', " ");
            eprintln!("reflex: error: {text}");
            if error.chain().any(|cause| cause.is::<UsageError>()) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
