//! The clock mode, shared by the system config, scenarios and the runtime.

use serde::Deserialize;

/// How time advances in a reflex system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The simulator is the clock; every service steps tick k only with all
    /// inputs of tick k, so runs are bit-identical.
    Lockstep,
    /// Devices (or the sim on an absolute timer) set the beat; services are
    /// event-driven.
    Realtime,
}

impl ClockMode {
    /// The spelling used in config files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lockstep" => Ok(Self::Lockstep),
            "realtime" => Ok(Self::Realtime),
            other => Err(format!(
                "expected \"lockstep\" or \"realtime\", got \"{other}\""
            )),
        }
    }
}

impl std::fmt::Display for ClockMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
