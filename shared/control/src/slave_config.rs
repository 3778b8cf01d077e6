//! Configuration of the slave Cartesian controller ([`crate::SlaveController`]):
//! the `[slave]` table of `config/control.toml`, and a scenario's
//! `[control.slave]` overrides (same keys, every key optional).
//!
//! Parsing is pure: callers read the file and pass its text with its path
//! (`origin`), which starts every error message, followed by the dotted key
//! (`slave.k_force[3]`, `control.slave.solver.cond_threshold`).
//! Angles in the file are in degrees (the key says so); the config holds SI.

use nalgebra::Vector6;
use serde::Deserialize;

use crate::config::{ConfigField, ResolvedRateConfig};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// A bad control config. Display: `<file>: <key>: <what was expected>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: {key}: {message}")]
pub struct SlaveConfigError {
    /// The file path given to the parser.
    pub origin: String,
    /// Dotted path of the offending key, e.g. `slave.k_force[3]`.
    pub key: String,
    pub message: String,
}

/// Resolved-rate solver settings (`[slave.solver]`); the joint rate limits
/// come from [`SlaveConfig::joint_rate_limits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverSettings {
    /// Characteristic length L, m (`length_scale_m`).
    pub length_scale: f64,
    pub cond_threshold: f64,
    pub max_damping: f64,
    pub singular_speed_floor: f64,
}

/// The slave controller's tuning, SI units, CRF axes for every 6-vector
/// (rows x y z, then rotations about x y z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveConfig {
    /// K_R, diagonal of the operator-rate gain (dimensionless).
    pub k_rate: Vector6<f64>,
    /// K_F, diagonal of the wrench gain: (m/s)/N and (rad/s)/(N·m).
    pub k_force: Vector6<f64>,
    /// K_P, diagonal of the pose gain: 1/s.
    pub k_pose: Vector6<f64>,
    /// Software switches of the three paths.
    pub rate_path: bool,
    pub pose_path: bool,
    pub force_path: bool,
    /// F_C, the commanded wrench the slave is to exert on the environment
    /// (CRF axes, about the MRF origin), N and N·m.
    pub wrench_cmd: Vector6<f64>,
    /// Commanded angles stay this far inside each joint limit, rad.
    pub joint_margin: f64,
    /// Per-joint rate limits, rad/s.
    pub joint_rate_limits: [f64; 6],
    /// Per-joint acceleration limits, rad/s².
    pub joint_accel_limits: [f64; 6],
    /// A command older than this (s) is stale: hold.
    pub command_stale_s: f64,
    /// A wrench older than this (s) is stale: hold (when the wrench path is on).
    pub wrench_stale_s: f64,
    /// Engage only while the operator paths (K_R Ẋ_HC + Ẋ_P) ask for at most
    /// this linear rate (m/s) and angular rate (rad/s) — DESIGN §6.
    pub engage_max_linear_rate: f64,
    pub engage_max_angular_rate: f64,
    pub solver: SolverSettings,
}

impl SlaveConfig {
    /// Parses `config/control.toml`: its `[slave]` table. Other top-level
    /// tables belong to other parsers and are not looked at; inside
    /// `[slave]` every key is required and unknown keys are errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<SlaveConfig, SlaveConfigError> {
        let file: RawControlFile = deserialize(text, origin)?;
        let raw = file
            .slave
            .ok_or_else(|| err(origin, "slave", "missing table [slave]"))?;
        let config = SlaveConfig::build(&raw, origin, "slave")?;
        config.validate_keyed(origin, "slave")?;
        Ok(config)
    }

    /// This config with `overrides` applied on top, re-validated; errors name
    /// the overrides' file and key.
    pub fn with_overrides(
        &self,
        overrides: &SlaveOverrides,
    ) -> Result<SlaveConfig, SlaveConfigError> {
        let mut out = *self;
        overrides.raw.apply(&mut out);
        out.validate_keyed(&overrides.origin, SlaveOverrides::PREFIX)?;
        Ok(out)
    }

    /// Checks every value; the error's key is relative to `[slave]`.
    pub fn validate(&self, origin: &str) -> Result<(), SlaveConfigError> {
        self.validate_keyed(origin, "slave")
    }

    /// The solver's configuration (its joint rate limits are ours).
    pub fn resolved_rate_config(&self) -> ResolvedRateConfig<6> {
        ResolvedRateConfig {
            length_scale: self.solver.length_scale,
            cond_threshold: self.solver.cond_threshold,
            max_damping: self.solver.max_damping,
            singular_speed_floor: self.solver.singular_speed_floor,
            joint_rate_limits: self.joint_rate_limits,
        }
    }

    fn build(raw: &RawSlave, origin: &str, prefix: &str) -> Result<SlaveConfig, SlaveConfigError> {
        fn need<T: Copy>(
            v: Option<T>,
            origin: &str,
            prefix: &str,
            key: &str,
        ) -> Result<T, SlaveConfigError> {
            v.ok_or_else(|| err(origin, format!("{prefix}.{key}"), "missing key"))
        }
        let solver = raw
            .solver
            .as_ref()
            .ok_or_else(|| err(origin, format!("{prefix}.solver"), "missing table"))?;
        let sp = format!("{prefix}.solver");
        Ok(SlaveConfig {
            k_rate: Vector6::from(need(raw.k_rate, origin, prefix, "k_rate")?),
            k_force: Vector6::from(need(raw.k_force, origin, prefix, "k_force")?),
            k_pose: Vector6::from(need(raw.k_pose, origin, prefix, "k_pose")?),
            rate_path: need(raw.rate_path, origin, prefix, "rate_path")?,
            pose_path: need(raw.pose_path, origin, prefix, "pose_path")?,
            force_path: need(raw.force_path, origin, prefix, "force_path")?,
            wrench_cmd: Vector6::from(need(raw.wrench_cmd, origin, prefix, "wrench_cmd")?),
            joint_margin: need(raw.joint_margin_deg, origin, prefix, "joint_margin_deg")? * DEG,
            joint_rate_limits: need(
                raw.joint_rate_limits_deg_s,
                origin,
                prefix,
                "joint_rate_limits_deg_s",
            )?
            .map(|v| v * DEG),
            joint_accel_limits: need(
                raw.joint_accel_limits_deg_s2,
                origin,
                prefix,
                "joint_accel_limits_deg_s2",
            )?
            .map(|v| v * DEG),
            command_stale_s: need(raw.command_stale_s, origin, prefix, "command_stale_s")?,
            wrench_stale_s: need(raw.wrench_stale_s, origin, prefix, "wrench_stale_s")?,
            engage_max_linear_rate: need(
                raw.engage_max_linear_rate,
                origin,
                prefix,
                "engage_max_linear_rate",
            )?,
            engage_max_angular_rate: need(
                raw.engage_max_angular_rate,
                origin,
                prefix,
                "engage_max_angular_rate",
            )?,
            solver: SolverSettings {
                length_scale: need(solver.length_scale_m, origin, &sp, "length_scale_m")?,
                cond_threshold: need(solver.cond_threshold, origin, &sp, "cond_threshold")?,
                max_damping: need(solver.max_damping, origin, &sp, "max_damping")?,
                singular_speed_floor: need(
                    solver.singular_speed_floor,
                    origin,
                    &sp,
                    "singular_speed_floor",
                )?,
            },
        })
    }

    fn validate_keyed(&self, origin: &str, prefix: &str) -> Result<(), SlaveConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        let gains = [
            ("k_rate", &self.k_rate),
            ("k_force", &self.k_force),
            ("k_pose", &self.k_pose),
        ];
        for (name, gain) in gains {
            for (i, &g) in gain.iter().enumerate() {
                if !(g.is_finite() && g >= 0.0) {
                    return Err(err(
                        origin,
                        key(&format!("{name}[{i}]")),
                        format!("expected a finite gain >= 0, got {g}"),
                    ));
                }
            }
        }
        for (i, &f) in self.wrench_cmd.iter().enumerate() {
            if !f.is_finite() {
                return Err(err(
                    origin,
                    key(&format!("wrench_cmd[{i}]")),
                    format!("expected a finite wrench component, got {f}"),
                ));
            }
        }
        if !(self.joint_margin.is_finite() && self.joint_margin >= 0.0) {
            return Err(err(
                origin,
                key("joint_margin_deg"),
                format!(
                    "expected a finite margin >= 0 deg, got {}",
                    self.joint_margin / DEG
                ),
            ));
        }
        for (i, &a) in self.joint_accel_limits.iter().enumerate() {
            if !(a.is_finite() && a > 0.0) {
                return Err(err(
                    origin,
                    key(&format!("joint_accel_limits_deg_s2[{i}]")),
                    format!("expected a finite limit > 0 deg/s², got {}", a / DEG),
                ));
            }
        }
        let positive = [
            (
                "command_stale_s",
                self.command_stale_s,
                "a finite age > 0 s",
            ),
            ("wrench_stale_s", self.wrench_stale_s, "a finite age > 0 s"),
            (
                "engage_max_linear_rate",
                self.engage_max_linear_rate,
                "a finite rate > 0 m/s",
            ),
            (
                "engage_max_angular_rate",
                self.engage_max_angular_rate,
                "a finite rate > 0 rad/s",
            ),
        ];
        for (name, v, expected) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(
                    origin,
                    key(name),
                    format!("expected {expected}, got {v}"),
                ));
            }
        }
        self.resolved_rate_config().validate().map_err(|e| {
            let (name, value) = match e.field {
                ConfigField::LengthScale => ("solver.length_scale_m".to_owned(), e.value),
                ConfigField::CondThreshold => ("solver.cond_threshold".to_owned(), e.value),
                ConfigField::MaxDamping => ("solver.max_damping".to_owned(), e.value),
                ConfigField::SingularSpeedFloor => {
                    ("solver.singular_speed_floor".to_owned(), e.value)
                }
                ConfigField::JointRateLimit(i) => {
                    (format!("joint_rate_limits_deg_s[{i}]"), e.value / DEG)
                }
            };
            err(
                origin,
                key(&name),
                format!("expected {}, got {value}", e.expected),
            )
        })
    }
}

/// A scenario's `[control.slave]` table: any subset of the `[slave]` keys,
/// applied with [`SlaveConfig::with_overrides`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SlaveOverrides {
    origin: String,
    raw: RawSlave,
}

impl SlaveOverrides {
    const PREFIX: &'static str = "control.slave";

    /// Reads `[control.slave]` from a scenario file's text; other tables are
    /// not looked at. No such table: no overrides.
    pub fn from_scenario_str(text: &str, origin: &str) -> Result<SlaveOverrides, SlaveConfigError> {
        let scenario: RawScenario = deserialize(text, origin)?;
        Ok(SlaveOverrides {
            origin: origin.to_owned(),
            raw: scenario.control.and_then(|c| c.slave).unwrap_or_default(),
        })
    }

    /// The same from the scenario's `[control.slave]` table already parsed
    /// (e.g. `scenario["control"]["slave"]`).
    pub fn from_table(
        table: &toml::Table,
        origin: &str,
    ) -> Result<SlaveOverrides, SlaveConfigError> {
        let raw: RawSlave = serde_path_to_error::deserialize(toml::Value::Table(table.clone()))
            .map_err(|e| {
                let path = e.path().to_string();
                let key = if path == "." {
                    Self::PREFIX.to_owned()
                } else {
                    format!("{}.{path}", Self::PREFIX)
                };
                err(origin, key, e.inner().message().to_owned())
            })?;
        Ok(SlaveOverrides {
            origin: origin.to_owned(),
            raw,
        })
    }

    /// True when no key is overridden.
    pub fn is_empty(&self) -> bool {
        self.raw == RawSlave::default()
    }
}

// ---------------------------------------------------------------------------
// Raw file structure (serde).

#[derive(Deserialize)]
struct RawControlFile {
    slave: Option<RawSlave>,
}

#[derive(Deserialize)]
struct RawScenario {
    control: Option<RawScenarioControl>,
}

#[derive(Deserialize)]
struct RawScenarioControl {
    slave: Option<RawSlave>,
}

#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
struct RawSlave {
    k_rate: Option<[f64; 6]>,
    k_force: Option<[f64; 6]>,
    k_pose: Option<[f64; 6]>,
    rate_path: Option<bool>,
    pose_path: Option<bool>,
    force_path: Option<bool>,
    wrench_cmd: Option<[f64; 6]>,
    joint_margin_deg: Option<f64>,
    joint_rate_limits_deg_s: Option<[f64; 6]>,
    joint_accel_limits_deg_s2: Option<[f64; 6]>,
    command_stale_s: Option<f64>,
    wrench_stale_s: Option<f64>,
    engage_max_linear_rate: Option<f64>,
    engage_max_angular_rate: Option<f64>,
    solver: Option<RawSolver>,
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    length_scale_m: Option<f64>,
    cond_threshold: Option<f64>,
    max_damping: Option<f64>,
    singular_speed_floor: Option<f64>,
}

impl RawSlave {
    /// Sets every key present (validation follows, naming the keys).
    fn apply(&self, c: &mut SlaveConfig) {
        if let Some(v) = self.k_rate {
            c.k_rate = Vector6::from(v);
        }
        if let Some(v) = self.k_force {
            c.k_force = Vector6::from(v);
        }
        if let Some(v) = self.k_pose {
            c.k_pose = Vector6::from(v);
        }
        if let Some(v) = self.rate_path {
            c.rate_path = v;
        }
        if let Some(v) = self.pose_path {
            c.pose_path = v;
        }
        if let Some(v) = self.force_path {
            c.force_path = v;
        }
        if let Some(v) = self.wrench_cmd {
            c.wrench_cmd = Vector6::from(v);
        }
        if let Some(v) = self.joint_margin_deg {
            c.joint_margin = v * DEG;
        }
        if let Some(v) = self.joint_rate_limits_deg_s {
            c.joint_rate_limits = v.map(|x| x * DEG);
        }
        if let Some(v) = self.joint_accel_limits_deg_s2 {
            c.joint_accel_limits = v.map(|x| x * DEG);
        }
        if let Some(v) = self.command_stale_s {
            c.command_stale_s = v;
        }
        if let Some(v) = self.wrench_stale_s {
            c.wrench_stale_s = v;
        }
        if let Some(v) = self.engage_max_linear_rate {
            c.engage_max_linear_rate = v;
        }
        if let Some(v) = self.engage_max_angular_rate {
            c.engage_max_angular_rate = v;
        }
        if let Some(s) = self.solver {
            if let Some(v) = s.length_scale_m {
                c.solver.length_scale = v;
            }
            if let Some(v) = s.cond_threshold {
                c.solver.cond_threshold = v;
            }
            if let Some(v) = s.max_damping {
                c.solver.max_damping = v;
            }
            if let Some(v) = s.singular_speed_floor {
                c.solver.singular_speed_floor = v;
            }
        }
    }
}

fn err(origin: &str, key: impl Into<String>, message: impl Into<String>) -> SlaveConfigError {
    SlaveConfigError {
        origin: origin.to_owned(),
        key: key.into(),
        message: message.into(),
    }
}

fn deserialize<T: for<'de> Deserialize<'de>>(
    text: &str,
    origin: &str,
) -> Result<T, SlaveConfigError> {
    let de = toml::Deserializer::parse(text).map_err(|e| {
        err(
            origin,
            "(syntax)",
            reflex_kinematics::arm::toml_message(text, &e),
        )
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let key = if path == "." {
            "(top level)".to_owned()
        } else {
            path
        };
        err(
            origin,
            key,
            reflex_kinematics::arm::toml_message(text, e.inner()),
        )
    })
}
