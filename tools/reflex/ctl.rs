//! `reflex status|stop|start|restart|down|reset`: requests to the supervisor.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use reflex_runtime::config::SystemConfig;
use reflex_supervisor::control::{ClientError, request};
use reflex_supervisor::{Command, StatusReport};

use crate::exit;

pub const CTL_EXIT_CODES: &str = "\
Exit codes:
  0  done
  1  the supervisor refused the request (the message says why)
  2  usage or configuration error
  3  no supervisor is running on this system prefix
  5  the supervisor did not answer, or iceoryx2 failed
  6  the system on this prefix belongs to another user (permission denied)";

/// How long a control command waits for the supervisor's answer.
const TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, clap::Args)]
#[command(after_help = CTL_EXIT_CODES)]
pub struct ConfigArgs {
    /// System configuration (names the system prefix).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
}

#[derive(Debug, clap::Args)]
#[command(after_help = CTL_EXIT_CODES)]
pub struct StatusArgs {
    /// System configuration (names the system prefix).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
    /// Print the JSON document: {"system": {"state", "fault"}, "services": [...]}.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
#[command(after_help = CTL_EXIT_CODES)]
pub struct ServiceArgs {
    /// Service name as in the config.
    pub service: String,
    /// System configuration (names the system prefix).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
}

fn send(config: &PathBuf, command: Command) -> Result<String, ExitCode> {
    let cfg = SystemConfig::load(config).map_err(|e| exit::config_error(&e))?;
    match request(&cfg, &command, TIMEOUT) {
        Ok((true, text)) => Ok(text),
        Ok((false, text)) => {
            eprintln!("refused: {text}");
            Err(ExitCode::from(exit::REFUSED))
        }
        Err(e @ ClientError::NoSupervisor(_)) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(exit::NO_SUPERVISOR))
        }
        Err(e @ ClientError::Access(_)) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(exit::NOT_OWNER))
        }
        Err(e) => {
            eprintln!("error: {e}");
            Err(ExitCode::from(exit::INTERNAL))
        }
    }
}

fn simple(config: &PathBuf, command: Command) -> ExitCode {
    match send(config, command) {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(code) => code,
    }
}

pub fn status(args: StatusArgs) -> ExitCode {
    let text = match send(&args.config, Command::Status) {
        Ok(t) => t,
        Err(code) => return code,
    };
    if args.json {
        println!("{text}");
        return ExitCode::SUCCESS;
    }
    match serde_json::from_str::<StatusReport>(&text) {
        Ok(report) => {
            print!("{}", report.to_text());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: the supervisor sent a status this CLI cannot read ({e}): {text}");
            ExitCode::from(exit::INTERNAL)
        }
    }
}

pub fn stop(args: ServiceArgs) -> ExitCode {
    simple(&args.config, Command::Stop(args.service))
}

pub fn start(args: ServiceArgs) -> ExitCode {
    simple(&args.config, Command::Start(args.service))
}

pub fn restart(args: ServiceArgs) -> ExitCode {
    simple(&args.config, Command::Restart(args.service))
}

pub fn down(args: ConfigArgs) -> ExitCode {
    simple(&args.config, Command::Down)
}

pub fn reset(args: ConfigArgs) -> ExitCode {
    simple(&args.config, Command::Reset)
}
