//! The command line every service process gets from the supervisor:
//! `--name NAME --config FILE --clock MODE [--run-dir DIR] [--scenario FILE]
//! [--record FILE]`, the same for `reflex service NAME …` and external binaries.

use std::path::PathBuf;

use super::{ClockMode, ConfigError, SystemConfig};

/// Parsed service arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct Invocation {
    /// The service's name in the config (node `reflex-<name>`, `system/health/<name>`).
    pub name: String,
    /// The system config file (`--config`).
    pub config: PathBuf,
    /// Clock of this run (overrides the config's, e.g. `reflex up --lockstep`).
    pub clock: Option<ClockMode>,
    /// Directory of this run's logs (`runs/<run>`).
    pub run_dir: Option<PathBuf>,
    /// The scenario file of this run, if any.
    pub scenario: Option<PathBuf>,
    /// Logger: where to record.
    pub record: Option<PathBuf>,
    /// Arguments not listed above, in order (the service's own `args`).
    pub rest: Vec<String>,
}

impl Invocation {
    /// Arguments with only `--name` and `--config`; the rest unset.
    pub fn new(name: impl Into<String>, config: impl Into<PathBuf>) -> Self {
        Self {
            name: name.into(),
            config: config.into(),
            clock: None,
            run_dir: None,
            scenario: None,
            record: None,
            rest: Vec::new(),
        }
    }

    /// Parse `args` (without the program name). `--flag value` and `--flag=value`
    /// both work; other arguments are kept in `rest`.
    pub fn parse<I: IntoIterator<Item = String>>(args: I) -> Result<Self, String> {
        let mut name = None;
        let mut config = None;
        let mut inv = Self::new("", "");
        let mut it = args.into_iter();
        while let Some(arg) = it.next() {
            let (flag, inline) = match arg.split_once('=') {
                Some((f, v)) if f.starts_with("--") => (f.to_string(), Some(v.to_string())),
                _ => (arg.clone(), None),
            };
            let known = matches!(
                flag.as_str(),
                "--name" | "--config" | "--clock" | "--run-dir" | "--scenario" | "--record"
            );
            if !known {
                inv.rest.push(arg);
                continue;
            }
            let value = match inline {
                Some(v) => v,
                None => it
                    .next()
                    .ok_or_else(|| format!("{flag}: expected a value after it"))?,
            };
            match flag.as_str() {
                "--name" => name = Some(value),
                "--config" => config = Some(PathBuf::from(value)),
                "--clock" => inv.clock = Some(value.parse().map_err(|e| format!("--clock: {e}"))?),
                "--run-dir" => inv.run_dir = Some(value.into()),
                "--scenario" => inv.scenario = Some(value.into()),
                _ => inv.record = Some(value.into()),
            }
        }
        inv.name = name.ok_or("--name: expected the service name (given by the supervisor)")?;
        inv.config = config.unwrap_or_else(|| PathBuf::from("config/system.toml"));
        Ok(inv)
    }

    /// The process's own command line (`std::env::args()` without the program).
    pub fn from_env() -> Result<Self, String> {
        Self::parse(std::env::args().skip(1))
    }

    /// The arguments this invocation stands for (the inverse of [`Self::parse`],
    /// without `rest`).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec![
            "--name".to_string(),
            self.name.clone(),
            "--config".to_string(),
            self.config.display().to_string(),
        ];
        if let Some(c) = self.clock {
            a.extend(["--clock".to_string(), c.as_str().to_string()]);
        }
        for (flag, value) in [
            ("--run-dir", &self.run_dir),
            ("--scenario", &self.scenario),
            ("--record", &self.record),
        ] {
            if let Some(v) = value {
                a.extend([flag.to_string(), v.display().to_string()]);
            }
        }
        a
    }

    /// Load the config and resolve the clock (argument over config).
    pub fn load(&self) -> Result<(SystemConfig, ClockMode), ConfigError> {
        let cfg = SystemConfig::load(&self.config)?;
        let clock = self.clock.unwrap_or(cfg.clock);
        Ok((cfg, clock))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn round_trip() {
        let mut inv = Invocation::new("src", "/tmp/system.toml");
        inv.clock = Some(ClockMode::Lockstep);
        inv.run_dir = Some("runs/x".into());
        inv.record = Some("r.mcap".into());
        assert_eq!(Invocation::parse(inv.to_args()).unwrap(), inv);
    }

    #[test]
    fn keeps_other_arguments_and_accepts_equals() {
        let inv =
            Invocation::parse(s(&["--rate", "5", "--name=xf", "--clock=realtime", "-v"])).unwrap();
        assert_eq!(inv.name, "xf");
        assert_eq!(inv.clock, Some(ClockMode::Realtime));
        assert_eq!(inv.config, PathBuf::from("config/system.toml"));
        assert_eq!(inv.rest, s(&["--rate", "5", "-v"]));
    }

    #[test]
    fn errors_name_the_flag() {
        assert_eq!(
            Invocation::parse(s(&["--config", "c.toml"])).unwrap_err(),
            "--name: expected the service name (given by the supervisor)"
        );
        assert!(
            Invocation::parse(s(&["--name", "a", "--clock", "fast"]))
                .unwrap_err()
                .starts_with("--clock: expected")
        );
        assert_eq!(
            Invocation::parse(s(&["--name"])).unwrap_err(),
            "--name: expected a value after it"
        );
    }
}
