//! The part of a scenario file the runtime reads itself. The full scenario
//! format (arms, contact surfaces, operator script) belongs to the simulator;
//! its other tables are deliberately not rejected here.

use std::path::Path;

use serde::Deserialize;

use reflex_config::Document;

use super::{ClockMode, ConfigError};

/// `duration_s` and `clock` of a scenario file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScenarioHeader {
    pub duration_s: Option<f64>,
    pub clock: Option<ClockMode>,
}

// No deny_unknown_fields: the rest of the file is the simulator's business.
#[derive(Deserialize)]
struct RawHeader {
    duration_s: Option<f64>,
    clock: Option<ClockMode>,
}

impl ScenarioHeader {
    /// Reads the header of the scenario file `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::read(path, &e))?;
        Self::from_toml_str(path, &text)
    }

    /// The header of `text`, as if read from `path`.
    pub fn from_toml_str(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let raw: RawHeader = Document::new(path, text).parse()?;
        if let Some(d) = raw.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(ConfigError::new(
                path,
                "duration_s",
                format!("expected a positive number of seconds, got {d}"),
            ));
        }
        Ok(Self {
            duration_s: raw.duration_s,
            clock: raw.clock,
        })
    }
}
