//! `reflex service sim`: the sim's own arguments, the files it loads
//! (scenario, arm, JR3 calibration, link config; the master's arm file when
//! the scenario's command source is the master) and the start-up of
//! [`SimService`] under the harness.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use reflex_jr3::Jr3Config;
use reflex_kinematics::ArmSpec;
use reflex_merlin_proto::{LinkConfig, PortDevice};
use reflex_runtime::ClockMode;
use reflex_runtime::config::{Invocation, arm_file_name, file_beside};
use reflex_runtime::devices::sim_device_path;
use reflex_runtime::harness::{HarnessOptions, Runner};
use reflex_scenario::world::WorldConfig;
use reflex_scenario::{CommandSource, Scenario};

use crate::freflex::FreflexWorld;
use crate::pty::SimPty;
use crate::service::{LINK_SERVICE, MASTER_SERVICE, MasterSetup, SimService, SimSetup};
use crate::world::SlaveWorld;

/// The sim's own arguments (after the supervisor's):
/// `[--link FILE] [--arm FILE] [--jr3 FILE] [--master-arm FILE]`.
#[derive(Debug, Clone, PartialEq, Default, clap::Parser)]
#[command(name = "reflex-sim", no_binary_name = true, disable_help_flag = true)]
pub struct SimArgs {
    /// Default: `merlin-link.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub link: Option<PathBuf>,
    /// Default: `arms/<slave>.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
    /// Default: `jr3.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub jr3: Option<PathBuf>,
    /// Default: `arms/<master>.toml` beside the system config (read only
    /// when the scenario's command source is the master).
    #[arg(long, value_name = "FILE")]
    pub master_arm: Option<PathBuf>,
}

impl SimArgs {
    /// Parses the service's own arguments (`Invocation::rest`).
    pub fn parse(rest: &[String]) -> anyhow::Result<Self> {
        <Self as clap::Parser>::try_parse_from(rest).map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// The files, defaults resolved beside `system_config` for the
    /// instances `slave` and `master`.
    pub fn files(&self, system_config: &Path, slave: &str, master: &str) -> SimFiles {
        SimFiles {
            link: file_beside(system_config, self.link.as_ref(), "merlin-link.toml"),
            arm: file_beside(system_config, self.arm.as_ref(), arm_file_name(slave)),
            jr3: file_beside(system_config, self.jr3.as_ref(), "jr3.toml"),
            master_arm: file_beside(
                system_config,
                self.master_arm.as_ref(),
                arm_file_name(master),
            ),
        }
    }
}

/// The files the sim reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimFiles {
    /// The link config (`merlin-link.toml`: the servo CPU's side of it).
    pub link: PathBuf,
    /// The slave's arm file.
    pub arm: PathBuf,
    /// The JR3 config (the simulated sensor's calibration and mounting).
    pub jr3: PathBuf,
    /// The master's arm file (read when the command source is the master).
    pub master_arm: PathBuf,
}

fn read(path: &Path, what: &str) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read {what}", path.display()))
}

/// Builds the world from the scenario's `[world]` (the default world without
/// a scenario), the arm file, the JR3 calibration and the link config's baud;
/// returns it with the link config and the name the world's errors start with.
pub fn build_world(
    scenario: Option<&Scenario>,
    arm_path: &Path,
    jr3_path: &Path,
    link_path: &Path,
) -> anyhow::Result<(SlaveWorld, LinkConfig, String)> {
    let link = LinkConfig::from_toml_str(
        &read(link_path, "the link config")?,
        &link_path.display().to_string(),
    )?;
    let arm_origin = arm_path.display().to_string();
    let arm = ArmSpec::from_toml_str(&read(arm_path, "the arm file")?, &arm_origin)?;
    let jr3_origin = jr3_path.display().to_string();
    let jr3 = Jr3Config::from_toml_str(&read(jr3_path, "the JR3 config")?, &jr3_origin)?;
    let default_world = WorldConfig::default();
    let (cfg, origin) = match scenario {
        Some(s) => (&s.world, s.file().display().to_string()),
        None => (&default_world, "(default world: no scenario)".to_owned()),
    };
    let world = SlaveWorld::new(cfg, &arm, jr3.calibration, link.baud, &origin)?;
    if cfg.merlin.servo.scale != link.scale {
        tracing::warn!(
            world = %origin,
            link = %link_path.display(),
            "world.merlin.servo.counts_per_rev differs from encoder.counts_per_rev of the link \
             config: the handshake will refuse the scale"
        );
    }
    Ok((world, link, origin))
}

/// The simulated master site of `scenario` when its command source is the
/// master (`None` otherwise: the slave site alone, as before): the FreFlex of
/// the arm file at `arm_path`, started from `[world.freflex]` (checked
/// against the file's limits), held by `[operator]`, stepped every `tick_ns`.
pub fn build_master(
    scenario: Option<&Scenario>,
    arm_path: &Path,
    tick_ns: u64,
) -> anyhow::Result<Option<FreflexWorld>> {
    let Some(s) = scenario.filter(|s| s.command_source() == CommandSource::Master) else {
        return Ok(None);
    };
    let origin = arm_path.display().to_string();
    let arm = ArmSpec::from_toml_str(&read(arm_path, "the master's arm file")?, &origin)?;
    s.check_master_arm(&arm)?;
    let world = FreflexWorld::new(&arm, &s.world.freflex, Some(s.operator()?), tick_ns)?;
    Ok(Some(world))
}

/// Ticks of a lockstep run of `duration_s` simulated seconds at `rate_hz`
/// (ticks 0 … n − 1; the last one ends at `duration_s`).
pub fn lockstep_steps(duration_s: f64, rate_hz: f64) -> u64 {
    (duration_s * rate_hz).round().max(1.0) as u64
}

/// `reflex service sim`. Logging is the caller's (the `reflex` dispatcher
/// sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let args = SimArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let mut options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    if (options.rate_hz - config.rate_hz).abs() > 1e-9 * config.rate_hz {
        return Err(anyhow!(
            "{}: service `{}`: rate_hz = {} but the sim must run at the system rate_hz = {} \
             (it is the clock)",
            config.path.display(),
            inv.name,
            options.rate_hz,
            config.rate_hz
        ));
    }
    let scenario = inv.scenario.as_deref().map(Scenario::load).transpose()?;
    // In lockstep the sim is the clock: the scenario's duration_s is
    // simulated time, and the run ends when the sim has stepped it (its last
    // heartbeat then says FINISHED and the supervisor ends the run).
    if clock == ClockMode::Lockstep
        && let Some(d) = scenario.as_ref().and_then(|s| s.duration_s)
    {
        options.max_steps = Some(lockstep_steps(d, config.rate_hz));
    }
    let files = args.files(
        &config.path,
        &config.instances.slave,
        &config.instances.master,
    );
    let (world, link, origin) =
        build_world(scenario.as_ref(), &files.arm, &files.jr3, &files.link)?;
    let (faults, seed) = scenario
        .as_ref()
        .map_or((Vec::new(), 0), |s| (s.world.faults.clone(), s.world.seed));
    if let PortDevice::Path(p) = &link.device {
        tracing::warn!(
            link = %files.link.display(),
            device = %p,
            "the link config names a real port; the sim serves its pty all the same"
        );
    }
    let ticks_per_step = config
        .service(LINK_SERVICE)
        .map(|s| reflex_runtime::clock::ticks_per_step(config.rate_hz, s.rate_hz));
    let tick_ns = (1e9 / config.rate_hz).round() as u64;
    let master =
        build_master(scenario.as_ref(), &files.master_arm, tick_ns)?.map(|world| MasterSetup {
            world,
            ticks_per_step: config
                .service(MASTER_SERVICE)
                .map(|s| reflex_runtime::clock::ticks_per_step(config.rate_hz, s.rate_hz)),
        });
    let mut runner = Runner::new(options)?;
    let device = sim_device_path(&config.prefix, &config.instances.slave);
    let pty = SimPty::open(&device, link.baud)?;
    let setup = SimSetup {
        world,
        faults,
        seed,
        pty,
        ticks_per_step,
        origin,
        master,
    };
    let mut service = SimService::new(runner.node(), setup)?;
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_duration_is_whole_ticks() {
        assert_eq!(lockstep_steps(10.0, 1000.0), 10_000);
        assert_eq!(lockstep_steps(0.0004, 1000.0), 1);
        assert_eq!(lockstep_steps(0.0126, 1000.0), 13);
    }

    #[test]
    fn args_parse_and_refuse_unknown() {
        let a = SimArgs::parse(&["--link".into(), "l.toml".into(), "--jr3=j.toml".into()]).unwrap();
        assert_eq!(a.link, Some(PathBuf::from("l.toml")));
        assert_eq!(a.jr3, Some(PathBuf::from("j.toml")));
        assert!(SimArgs::parse(&["--bogus".into()]).is_err());
        assert!(SimArgs::parse(&["--arm".into()]).is_err());
    }
}
