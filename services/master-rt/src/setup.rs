//! Start-up of both master services (reflex-master-rt and
//! reflex-force-reflection): their arguments and files, `control.toml` with
//! the scenario's `[control.master]` overrides, and the master's arm file
//! (`arms/<master>.toml`, as jr3-reader finds the slave's). Pure apart from
//! reading the files; every error names the file and the key.

use std::path::{Path, PathBuf};

use anyhow::Context;
use reflex_control::MasterConfig;
use reflex_kinematics::ArmSpec;
use reflex_runtime::config::{arm_file_name, file_beside};
use reflex_scenario::Scenario;

/// The service's own arguments (after the supervisor's):
/// `[--control FILE] [--arm FILE]`.
#[derive(Debug, Clone, PartialEq, Eq, Default, clap::Parser)]
#[command(
    name = "reflex-master",
    no_binary_name = true,
    disable_help_flag = true
)]
pub struct MasterArgs {
    /// Default: `control.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub control: Option<PathBuf>,
    /// Default: `arms/<master>.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
}

impl MasterArgs {
    /// Parses the service's own arguments (`Invocation::rest`).
    pub fn parse(rest: &[String]) -> anyhow::Result<Self> {
        <Self as clap::Parser>::try_parse_from(rest).map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// The files, defaults resolved beside `system_config`.
    pub fn files(&self, system_config: &Path, master: &str) -> MasterFiles {
        MasterFiles {
            control: file_beside(system_config, self.control.as_ref(), "control.toml"),
            arm: file_beside(system_config, self.arm.as_ref(), arm_file_name(master)),
        }
    }
}

/// The files a master service reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MasterFiles {
    /// The control config (`control.toml`), before the scenario's overrides.
    pub control: PathBuf,
    /// The master's arm file (kinematics, frames, coupling, link masses).
    pub arm: PathBuf,
}

/// What a master service needs from its files.
#[derive(Debug, Clone)]
pub struct MasterSetup {
    /// `[master]` of `control.toml` with the scenario's `[control.master]`.
    pub config: MasterConfig,
    /// The master's arm file.
    pub arm: ArmSpec,
}

/// Loads and checks both files; `scenario` supplies `[control.master]`
/// overrides.
pub fn load(files: &MasterFiles, scenario: Option<&Path>) -> anyhow::Result<MasterSetup> {
    let mut config = MasterConfig::load(&files.control)?;
    if let Some(path) = scenario {
        config = Scenario::load(path)?.master_config(&config)?;
    }
    let origin = files.arm.display().to_string();
    let text = std::fs::read_to_string(&files.arm)
        .with_context(|| format!("{origin}: cannot read the arm file"))?;
    let arm = ArmSpec::from_toml_str(&text, &origin)?;
    Ok(MasterSetup { config, arm })
}

impl MasterSetup {
    /// The master-rt core at `rate_hz` (checks the arm file has what it needs).
    pub fn master_rt(&self, rate_hz: f64) -> anyhow::Result<reflex_control::MasterRt> {
        Ok(reflex_control::MasterRt::new(
            self.config,
            &self.arm,
            1.0 / rate_hz,
        )?)
    }

    /// The force-reflection core at `rate_hz`.
    pub fn force_reflection(
        &self,
        rate_hz: f64,
    ) -> anyhow::Result<reflex_control::ForceReflection> {
        Ok(reflex_control::ForceReflection::new(
            self.config,
            &self.arm,
            1.0 / rate_hz,
        )?)
    }
}
