//! Start-up: the service's arguments, its files (`merlin-link.toml`,
//! `control.toml` with the scenario's `[control.slave]` overrides, the arm
//! file) and the link-rate check. Pure apart from reading the files; every
//! error names the file and the key.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use nalgebra::Vector6;
use reflex_control::{SlaveConfig, SlaveController};
use reflex_kinematics::ArmSpec;
use reflex_merlin_proto::{LinkBudget, LinkConfig, check_link_rate};
use reflex_runtime::config::{arm_file_name, file_beside};
use reflex_scenario::Scenario;

/// The service's own arguments (after the supervisor's):
/// `[--link FILE] [--control FILE] [--arm FILE]`.
#[derive(Debug, Clone, PartialEq, Eq, Default, clap::Parser)]
#[command(
    name = "reflex-merlin-link",
    no_binary_name = true,
    disable_help_flag = true
)]
pub struct LinkArgs {
    /// Default: `merlin-link.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub link: Option<PathBuf>,
    /// Default: `control.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub control: Option<PathBuf>,
    /// Default: `arms/<slave>.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
}

impl LinkArgs {
    /// Parses the service's own arguments (`Invocation::rest`).
    pub fn parse(rest: &[String]) -> anyhow::Result<Self> {
        <Self as clap::Parser>::try_parse_from(rest).map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// The files, defaults resolved beside `system_config`.
    pub fn files(&self, system_config: &Path, slave: &str) -> LinkFiles {
        LinkFiles {
            link: file_beside(system_config, self.link.as_ref(), "merlin-link.toml"),
            control: file_beside(system_config, self.control.as_ref(), "control.toml"),
            arm: file_beside(system_config, self.arm.as_ref(), arm_file_name(slave)),
        }
    }
}

/// The files the service reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkFiles {
    /// The link config (`merlin-link.toml`: port, baud, encoder scale).
    pub link: PathBuf,
    /// The slave control config (`control.toml`), before the scenario's overrides.
    pub control: PathBuf,
    /// The arm file (kinematics and frames of the slave).
    pub arm: PathBuf,
}

/// Everything the service needs from its files.
#[derive(Debug)]
pub struct LinkSetup {
    /// The parsed `merlin-link.toml`.
    pub link: LinkConfig,
    /// What the link rate costs at the configured baud (checked to fit).
    pub budget: LinkBudget,
    /// The slave controller, built from `control.toml` and the arm file at the link period.
    pub controller: SlaveController,
    /// Link period, ns.
    pub period_ns: u64,
}

/// Refuses a link rate the baud rate cannot carry; the message is the
/// library's arithmetic, prefixed with where both numbers come from.
pub fn check_rate(baud: u32, rate_hz: f64, link_origin: &str) -> anyhow::Result<LinkBudget> {
    check_link_rate(baud, rate_hz).map_err(|e| {
        anyhow!("merlin-link rate_hz = {rate_hz} with {link_origin}: port.baud = {baud}: {e}")
    })
}

fn read(path: &Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the {what}", path.display()))
}

/// Loads and checks every file; `scenario` supplies `[control.slave]`
/// overrides; `rate_hz` is the service's rate in the system config.
pub fn load(files: &LinkFiles, scenario: Option<&Path>, rate_hz: f64) -> anyhow::Result<LinkSetup> {
    let link_origin = files.link.display().to_string();
    let link = LinkConfig::from_toml_str(&read(&files.link, "Merlin link config")?, &link_origin)?;
    let budget = check_rate(link.baud, rate_hz, &link_origin)?;

    let mut config = SlaveConfig::load(&files.control)?;
    if let Some(path) = scenario {
        config = Scenario::load(path)?.slave_config(&config)?;
    }

    let arm_origin = files.arm.display().to_string();
    let arm = ArmSpec::from_toml_str(&read(&files.arm, "arm file")?, &arm_origin)?;
    let period_s = 1.0 / rate_hz;
    // The commanded angles are re-anchored to the measured ones before the
    // first target goes out; zeros only fill the state until then.
    let controller = SlaveController::new(config, &arm, period_s, Vector6::zeros())?;
    Ok(LinkSetup {
        link,
        budget,
        controller,
        period_ns: (period_s * 1e9).round() as u64,
    })
}
