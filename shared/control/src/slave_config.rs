//! Configuration of the slave Cartesian controller ([`crate::SlaveController`]):
//! the `[slave]` table of `config/control.toml`, and a scenario's
//! `[control.slave]` overrides (same keys, every key optional).
//!
//! Both are read through [`reflex_config::Document`]: serde does the structure
//! (unknown keys refused) and the value types check each number, so an error
//! names the file, the key path (`slave.k_force[3]`,
//! `control.slave.solver.cond_threshold`) and the line. Angles in the file are
//! in degrees (the key says so); the config holds SI.

use std::path::Path;

use nalgebra::Vector6;
use reflex_config::units::values;
use reflex_config::{ConfigError, Document, Finite, NonNegative, Positive, Seconds};
use serde::Deserialize;

use crate::config::{ConfigField, ResolvedRateConfig};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Resolved-rate solver settings (`[slave.solver]`); the joint rate limits
/// come from [`SlaveConfig::joint_rate_limits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverSettings {
    /// Characteristic length L, m (`length_scale_m`).
    pub length_scale: f64,
    /// Condition number above which damping starts.
    pub cond_threshold: f64,
    /// Damping λ reached at an exact singularity.
    pub max_damping: f64,
    /// Speed fraction reached at an exact singularity, in (0, 1].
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
    /// Software switch of the rate path.
    pub rate_path: bool,
    /// Software switch of the pose path.
    pub pose_path: bool,
    /// Software switch of the force path.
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
    /// The resolved-rate solver's settings.
    pub solver: SolverSettings,
}

/// A value that is wrong only in the context of the whole config, with its
/// key relative to the `[slave]` table.
struct Invalid {
    key: String,
    message: String,
}

impl SlaveConfig {
    /// Reads and parses `config/control.toml` at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<SlaveConfig, ConfigError> {
        Self::from_document(&Document::read(path)?)
    }

    /// Parses `text` as if read from `file` (see [`SlaveConfig::from_document`]).
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<SlaveConfig, ConfigError> {
        Self::from_document(&Document::new(file.as_ref(), text))
    }

    /// Parses `config/control.toml`: its `[slave]` table. Other top-level
    /// tables belong to the master site's controller and are not looked at;
    /// inside `[slave]` every key is required and unknown keys are errors.
    pub fn from_document(doc: &Document) -> Result<SlaveConfig, ConfigError> {
        let file: RawControlFile = doc.parse()?;
        let raw = file
            .slave
            .ok_or_else(|| doc.error("slave", "missing table [slave]"))?;
        let config = raw.build(doc, "slave")?;
        config
            .check()
            .map_err(|e| doc.error(&format!("slave.{}", e.key), e.message))?;
        Ok(config)
    }

    /// This config with `overrides` (the `[control.slave]` table of the
    /// scenario `doc`) applied on top, re-validated; errors name the
    /// scenario's file, key and line.
    pub fn with_overrides(
        &self,
        overrides: &SlaveOverrides,
        doc: &Document,
    ) -> Result<SlaveConfig, ConfigError> {
        let mut out = *self;
        overrides.apply(&mut out);
        out.check()
            .map_err(|e| doc.error(&format!("{}.{}", SlaveOverrides::PREFIX, e.key), e.message))?;
        Ok(out)
    }

    /// Checks every value (a config built in code); the error names `origin`
    /// and the key relative to `[slave]`.
    pub fn validate(&self, origin: impl AsRef<Path>) -> Result<(), ConfigError> {
        self.check()
            .map_err(|e| ConfigError::new(origin, format!("slave.{}", e.key), e.message))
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

    /// The checks of every value. Parsed files already passed the per-value
    /// ones through their types; a config built or changed in code may not
    /// have, and the solver's ranges are checked only here.
    fn check(&self) -> Result<(), Invalid> {
        let bad = |key: String, message: String| Err(Invalid { key, message });
        let gains = [
            ("k_rate", &self.k_rate),
            ("k_force", &self.k_force),
            ("k_pose", &self.k_pose),
        ];
        for (name, gain) in gains {
            for (i, &g) in gain.iter().enumerate() {
                if Gain::try_from(g).is_err() {
                    return bad(format!("{name}[{i}]"), Gain::expected(g));
                }
            }
        }
        for (i, &f) in self.wrench_cmd.iter().enumerate() {
            if !f.is_finite() {
                return bad(
                    format!("wrench_cmd[{i}]"),
                    format!("expected a finite wrench component, got {f}"),
                );
            }
        }
        if !(self.joint_margin.is_finite() && self.joint_margin >= 0.0) {
            return bad(
                "joint_margin_deg".into(),
                format!(
                    "expected a finite margin >= 0 deg, got {}",
                    self.joint_margin / DEG
                ),
            );
        }
        for (i, &a) in self.joint_accel_limits.iter().enumerate() {
            if !(a.is_finite() && a > 0.0) {
                return bad(
                    format!("joint_accel_limits_deg_s2[{i}]"),
                    format!("expected a finite limit > 0 deg/s², got {}", a / DEG),
                );
            }
        }
        let positive = [
            (
                "command_stale_s",
                self.command_stale_s,
                "a finite age > 0 s",
            ),
            ("wrench_stale_s", self.wrench_stale_s, "a finite age > 0 s"),
        ];
        for (name, v, expected) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name.into(), format!("expected {expected}, got {v}"));
            }
        }
        self.resolved_rate_config().validate().map_err(|e| {
            let (key, value) = match e.field {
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
            Invalid {
                key,
                message: format!("expected {}, got {value}", e.expected),
            }
        })
    }
}

/// A gain of K_R, K_F or K_P: finite and ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Gain(f64);

impl<'de> Deserialize<'de> for Gain {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        reflex_config::units::checked_number(d, Gain::try_from)
    }
}

impl Gain {
    fn expected(g: f64) -> String {
        format!("expected a finite gain >= 0, got {g}")
    }
}

impl TryFrom<f64> for Gain {
    type Error = String;
    fn try_from(g: f64) -> Result<Self, String> {
        if g.is_finite() && g >= 0.0 {
            Ok(Self(g))
        } else {
            Err(Self::expected(g))
        }
    }
}

impl From<Gain> for f64 {
    fn from(g: Gain) -> f64 {
        g.0
    }
}

/// A scenario's `[control.slave]` table: any subset of the `[slave]` keys of
/// `config/control.toml`, applied with [`SlaveConfig::with_overrides`]. The
/// scenario's parser deserializes it in place; every value is checked by its
/// type while parsing.
#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct SlaveOverrides {
    k_rate: Option<[Gain; 6]>,
    k_force: Option<[Gain; 6]>,
    k_pose: Option<[Gain; 6]>,
    rate_path: Option<bool>,
    pose_path: Option<bool>,
    force_path: Option<bool>,
    wrench_cmd: Option<[Finite; 6]>,
    joint_margin_deg: Option<NonNegative>,
    joint_rate_limits_deg_s: Option<[Positive; 6]>,
    joint_accel_limits_deg_s2: Option<[Positive; 6]>,
    command_stale_s: Option<Seconds>,
    wrench_stale_s: Option<Seconds>,
    solver: Option<RawSolver>,
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    length_scale_m: Option<Positive>,
    cond_threshold: Option<Finite>,
    max_damping: Option<Positive>,
    singular_speed_floor: Option<Finite>,
}

#[derive(Deserialize)]
struct RawControlFile {
    slave: Option<SlaveOverrides>,
}

impl SlaveOverrides {
    /// Where the table sits in a scenario file.
    pub const PREFIX: &'static str = "control.slave";

    /// True when no key is overridden.
    pub fn is_empty(&self) -> bool {
        *self == SlaveOverrides::default()
    }

    /// The complete config from a `[slave]` table (at `prefix` of `doc`),
    /// where every key is required.
    fn build(&self, doc: &Document, prefix: &str) -> Result<SlaveConfig, ConfigError> {
        fn need<T: Copy>(v: Option<T>, doc: &Document, key: &str) -> Result<T, ConfigError> {
            v.ok_or_else(|| doc.error(key, "missing key"))
        }
        let k = |f: &str| format!("{prefix}.{f}");
        let solver = need(self.solver, doc, &k("solver")).map_err(|e| ConfigError {
            message: "missing table".into(),
            ..e
        })?;
        let sk = |f: &str| format!("{prefix}.solver.{f}");
        Ok(SlaveConfig {
            k_rate: Vector6::from(values(need(self.k_rate, doc, &k("k_rate"))?)),
            k_force: Vector6::from(values(need(self.k_force, doc, &k("k_force"))?)),
            k_pose: Vector6::from(values(need(self.k_pose, doc, &k("k_pose"))?)),
            rate_path: need(self.rate_path, doc, &k("rate_path"))?,
            pose_path: need(self.pose_path, doc, &k("pose_path"))?,
            force_path: need(self.force_path, doc, &k("force_path"))?,
            wrench_cmd: Vector6::from(values(need(self.wrench_cmd, doc, &k("wrench_cmd"))?)),
            joint_margin: need(self.joint_margin_deg, doc, &k("joint_margin_deg"))?.get() * DEG,
            joint_rate_limits: values(need(
                self.joint_rate_limits_deg_s,
                doc,
                &k("joint_rate_limits_deg_s"),
            )?)
            .map(|v| v * DEG),
            joint_accel_limits: values(need(
                self.joint_accel_limits_deg_s2,
                doc,
                &k("joint_accel_limits_deg_s2"),
            )?)
            .map(|v| v * DEG),
            command_stale_s: need(self.command_stale_s, doc, &k("command_stale_s"))?.get(),
            wrench_stale_s: need(self.wrench_stale_s, doc, &k("wrench_stale_s"))?.get(),
            solver: SolverSettings {
                length_scale: need(solver.length_scale_m, doc, &sk("length_scale_m"))?.get(),
                cond_threshold: need(solver.cond_threshold, doc, &sk("cond_threshold"))?.get(),
                max_damping: need(solver.max_damping, doc, &sk("max_damping"))?.get(),
                singular_speed_floor: need(
                    solver.singular_speed_floor,
                    doc,
                    &sk("singular_speed_floor"),
                )?
                .get(),
            },
        })
    }

    /// Sets every key present (the caller validates the result).
    fn apply(&self, c: &mut SlaveConfig) {
        let vec = |v: [f64; 6]| Vector6::from(v);
        if let Some(v) = self.k_rate {
            c.k_rate = vec(values(v));
        }
        if let Some(v) = self.k_force {
            c.k_force = vec(values(v));
        }
        if let Some(v) = self.k_pose {
            c.k_pose = vec(values(v));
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
            c.wrench_cmd = vec(values(v));
        }
        if let Some(v) = self.joint_margin_deg {
            c.joint_margin = v.get() * DEG;
        }
        if let Some(v) = self.joint_rate_limits_deg_s {
            c.joint_rate_limits = values(v).map(|x| x * DEG);
        }
        if let Some(v) = self.joint_accel_limits_deg_s2 {
            c.joint_accel_limits = values(v).map(|x| x * DEG);
        }
        if let Some(v) = self.command_stale_s {
            c.command_stale_s = v.get();
        }
        if let Some(v) = self.wrench_stale_s {
            c.wrench_stale_s = v.get();
        }
        if let Some(s) = self.solver {
            if let Some(v) = s.length_scale_m {
                c.solver.length_scale = v.get();
            }
            if let Some(v) = s.cond_threshold {
                c.solver.cond_threshold = v.get();
            }
            if let Some(v) = s.max_damping {
                c.solver.max_damping = v.get();
            }
            if let Some(v) = s.singular_speed_floor {
                c.solver.singular_speed_floor = v.get();
            }
        }
    }
}
