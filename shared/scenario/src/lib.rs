//! reflex-scenario: the scenario file, one typed schema for every table.
//!
//! Every service of a run reads its part of the same [`Scenario`], parsed
//! once by serde with `deny_unknown_fields` at every level (a misspelt table
//! or key is an error, wherever it is) and every value checked by its type
//! ([`reflex_config::units`]), so the error of any mistake is one
//! [`ConfigError`] reading `file: key: message (line N)`. Checks that need
//! several values follow while building (a pose segment without its pose, a
//! fault after the end of the run, a plane without a placement); the check
//! against the arm's joint limits needs the arm file ([`Scenario::check_arm`]);
//! [`Scenario::warnings`] lists what is valid but will not do what it seems
//! to ask (a script that can never engage).
//!
//! ```toml
//! duration_s = 10.0      # optional: lockstep: simulated s; realtime: wall s
//! clock = "lockstep"     # optional: "lockstep" | "realtime" (overrides system.toml)
//! [world]                # the simulated slave site: see `world`
//! [command]              # who commands the slave: see `command`
//! [operator]             # the simulated operator at the master: see `operator`
//! [control.slave]        # overrides of config/control.toml's [slave], same keys
//! [control.master]       # overrides of config/control.toml's [master], same keys
//! ```
//!
//! With `[command] source = "master"` the operator of `[operator]` (required
//! then) drives the simulated FreFlex of `[world.freflex]`; with the script
//! (the default) both are unused.

pub mod command;
pub mod operator;
pub mod world;

mod checks;

use std::path::Path;

use reflex_config::{ClockMode, ConfigError, Document, Seconds};
use reflex_control::{MasterConfig, MasterOverrides, SlaveConfig, SlaveOverrides};
use serde::Deserialize;
use serde::de::IgnoredAny;

pub use checks::{EngageThresholds, Warning};
pub use command::{CommandScript, CommandSource, Segment, SegmentCommand};
pub use operator::{OperatorConfig, OperatorSegment};
pub use world::{
    DEFAULT_FREFLEX_INITIAL_Q_DEG, DEFAULT_INITIAL_Q_DEG, FaultConfig, FaultKind,
    FreflexWorldConfig, JointsConfig, Jr3SimConfig, MerlinConfig, PayloadConfig, PlanePlacement,
    ServoConfig, SurfaceConfig, SurfaceShape, WorldConfig,
};

/// The top-level keys alone: checked first, so that a misspelt table is
/// reported as such, not as a table that misses keys (`[commands]` above a
/// `[[command.segment]]` would otherwise read as `command` without `source`,
/// serde visiting the tables in key order).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // parsed for its key check; the values are read below
struct TopLevelKeys {
    duration_s: Option<IgnoredAny>,
    clock: Option<IgnoredAny>,
    world: Option<IgnoredAny>,
    command: Option<IgnoredAny>,
    operator: Option<IgnoredAny>,
    control: Option<IgnoredAny>,
}

/// The file layout.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    duration_s: Option<Seconds>,
    clock: Option<ClockMode>,
    #[serde(default)]
    world: world::RawWorld,
    command: Option<command::RawCommand>,
    operator: Option<operator::RawOperator>,
    #[serde(default)]
    control: RawControl,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawControl {
    #[serde(default)]
    slave: SlaveOverrides,
    #[serde(default)]
    master: MasterOverrides,
}

/// The scenario's `[control]` table: overrides of the controllers' configs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ControlOverrides {
    /// `[control.slave]`: overrides of `config/control.toml`'s `[slave]`.
    pub slave: SlaveOverrides,
    /// `[control.master]`: overrides of `config/control.toml`'s `[master]`.
    pub master: MasterOverrides,
}

/// A parsed and checked scenario file.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Length of the run, s: simulated time in lockstep (the sim ends the
    /// run), wall time in realtime.
    pub duration_s: Option<f64>,
    /// The clock this scenario asks for (the command line overrides it).
    pub clock: Option<ClockMode>,
    /// `[world]`: the simulated slave site (defaults without the table).
    pub world: WorldConfig,
    /// `[command]`: the script, if the scenario has one (never with
    /// `source = "master"`).
    pub command: Option<CommandScript>,
    /// `[operator]`: the simulated operator at the master, if any (always
    /// with `source = "master"`).
    pub operator: Option<OperatorConfig>,
    /// `[control]`: controller overrides.
    pub control: ControlOverrides,
    source: CommandSource,
    document: Document,
}

impl Scenario {
    /// Reads and parses the scenario file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        Self::from_document(Document::read(path)?)
    }

    /// Parses `text` as if read from `file`.
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<Self, ConfigError> {
        Self::from_document(Document::new(file.as_ref(), text))
    }

    /// Parses the scenario `doc` and runs every check that needs only the
    /// file itself.
    pub fn from_document(doc: Document) -> Result<Self, ConfigError> {
        doc.parse::<TopLevelKeys>()?;
        let raw: RawScenario = doc.parse()?;
        let duration_s = raw.duration_s.map(Seconds::get);
        let world = raw.world.build(&doc)?;
        if let Some(d) = duration_s {
            checks::faults_within(&doc, &world, d)?;
        }
        let source = raw
            .command
            .as_ref()
            .map_or(CommandSource::Script, |c| c.source);
        let command = match &raw.command {
            Some(c) => c.build(&doc)?,
            None => None,
        };
        let operator = raw.operator.as_ref().map(|o| o.build(&doc)).transpose()?;
        if source == CommandSource::Master && operator.is_none() {
            return Err(doc.error(
                "command.source",
                "source = \"master\" needs an [operator] table with at least one \
                 [[operator.segment]] (the simulated hand on the exoskeleton)",
            ));
        }
        Ok(Self {
            duration_s,
            clock: raw.clock,
            world,
            command,
            operator,
            source,
            control: ControlOverrides {
                slave: raw.control.slave,
                master: raw.control.master,
            },
            document: doc,
        })
    }

    /// The file this scenario was read from.
    pub fn file(&self) -> &Path {
        self.document.file()
    }

    /// The document, to locate later errors about its keys.
    pub fn document(&self) -> &Document {
        &self.document
    }

    /// Who commands the slave (`[command] source`; the script without a
    /// `[command]` table).
    pub fn command_source(&self) -> CommandSource {
        self.source
    }

    /// The `[command]` script; an error naming the file and key when there
    /// is none (for the services that need it).
    pub fn script(&self) -> Result<&CommandScript, ConfigError> {
        if self.source == CommandSource::Master {
            return Err(self.document.error(
                "command.source",
                "source = \"master\": the operator drives the exoskeleton, there is no script",
            ));
        }
        self.command
            .as_ref()
            .ok_or_else(|| self.document.error("command", "missing table [command]"))
    }

    /// The `[operator]` table; an error naming the file when there is none
    /// (for the services that need it).
    pub fn operator(&self) -> Result<&OperatorConfig, ConfigError> {
        self.operator
            .as_ref()
            .ok_or_else(|| self.document.error("operator", "missing table [operator]"))
    }

    /// `base` (`config/control.toml`'s `[slave]`) with this scenario's
    /// `[control.slave]` applied; errors name this file, the key and line.
    pub fn slave_config(&self, base: &SlaveConfig) -> Result<SlaveConfig, ConfigError> {
        base.with_overrides(&self.control.slave, &self.document)
    }

    /// `base` (`config/control.toml`'s `[master]`) with this scenario's
    /// `[control.master]` applied; errors name this file, the key and line.
    pub fn master_config(&self, base: &MasterConfig) -> Result<MasterConfig, ConfigError> {
        base.with_overrides(&self.control.master, &self.document)
    }
}

impl WorldConfig {
    /// The `[world]` of the scenario `text` (as if read from `file`); the
    /// whole scenario is parsed and checked, as every service does.
    pub fn from_scenario_str(text: &str, file: impl AsRef<Path>) -> Result<Self, ConfigError> {
        Scenario::from_toml_str(text, file).map(|s| s.world)
    }
}

impl CommandScript {
    /// The `[command]` of the scenario `text` (as if read from `file`); the
    /// whole scenario is parsed and checked, as every service does.
    pub fn from_scenario_str(text: &str, file: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let scenario = Scenario::from_toml_str(text, file)?;
        scenario.script().cloned()
    }
}

#[cfg(test)]
mod tests;
