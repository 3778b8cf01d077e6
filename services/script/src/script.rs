//! The scenario's `[command]` table (the scripted operator).
//!
//! ```toml
//! [command]
//! source = "script"
//! [[command.segment]]
//! duration_s = 10.0
//! mode = "rate"                            # or "pose"
//! twist = [0.0, 0.0, -0.01, 0.0, 0.0, 0.0] # rate: m/s and rad/s of MRF, CRF axes
//! # pose: pose = { position_m = [x, y, z], euler_zyx_deg = [γ, β, α] }  (MRF in CRF)
//! deadman = true                           # optional, default true
//! ```
//!
//! Only `command` is read; the other tables of a scenario file belong to
//! other services. Inside `command` unknown keys are errors. Every error is
//! `<file>: <dotted key>: <what was expected>`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use reflex_kinematics::rotation_from_euler_zyx;

/// A malformed `[command]` table. Display: `<file>: <key>: <expected>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: {key}: {message}")]
pub struct ScriptError {
    pub origin: String,
    pub key: String,
    pub message: String,
}

fn err(origin: &str, key: impl Into<String>, message: impl Into<String>) -> ScriptError {
    ScriptError {
        origin: origin.to_owned(),
        key: key.into(),
        message: message.into(),
    }
}

/// What one segment commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SegmentCommand {
    /// Cartesian rate of the MRF, CRF axes: `[vx, vy, vz, ωx, ωy, ωz]`, m/s, rad/s.
    Rate([f64; 6]),
    /// Target MRF pose in CRF.
    Pose(Isometry3<f64>),
}

/// One `[[command.segment]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub duration_s: f64,
    pub command: SegmentCommand,
    pub deadman: bool,
}

/// The validated `[command]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandScript {
    /// Played back to back from t = 0.
    pub segments: Vec<Segment>,
}

impl CommandScript {
    /// Total length of the script, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.duration_s).sum()
    }

    /// Reads the `[command]` table of the scenario file at `path`.
    pub fn load(path: &std::path::Path) -> Result<Self, ScriptError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| err(&origin, "(file)", format!("cannot read: {e}")))?;
        Self::from_scenario_str(&text, &origin)
    }

    /// Parses the `[command]` table of a scenario file's text; `origin`
    /// (its path) starts every error.
    pub fn from_scenario_str(text: &str, origin: &str) -> Result<Self, ScriptError> {
        let doc: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err(origin, "(syntax)", e.message().to_owned()))?;
        let command = doc
            .get("command")
            .ok_or_else(|| err(origin, "command", "missing table [command]"))?;
        let command = command
            .as_table()
            .ok_or_else(|| err(origin, "command", "expected a table"))?;
        let p = Parser { origin };
        p.only_keys(command, "command", &["source", "segment"])?;
        match command.get("source") {
            Some(toml::Value::String(s)) if s == "script" => {}
            Some(other) => {
                return Err(err(
                    origin,
                    "command.source",
                    format!("expected \"script\", got {other}"),
                ));
            }
            None => {
                return Err(err(
                    origin,
                    "command.source",
                    "missing key (expected \"script\")",
                ));
            }
        }
        let segments = match command.get("segment") {
            Some(toml::Value::Array(a)) => a,
            Some(_) => {
                return Err(err(
                    origin,
                    "command.segment",
                    "expected an array of tables ([[command.segment]])",
                ));
            }
            None => {
                return Err(err(
                    origin,
                    "command.segment",
                    "missing: at least one [[command.segment]] is needed",
                ));
            }
        };
        if segments.is_empty() {
            return Err(err(
                origin,
                "command.segment",
                "expected at least one segment",
            ));
        }
        let segments = segments
            .iter()
            .enumerate()
            .map(|(i, v)| p.segment(&format!("command.segment[{i}]"), v))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { segments })
    }
}

struct Parser<'a> {
    origin: &'a str,
}

impl Parser<'_> {
    fn only_keys(&self, t: &toml::Table, key: &str, allowed: &[&str]) -> Result<(), ScriptError> {
        for k in t.keys() {
            if !allowed.contains(&k.as_str()) {
                let list = allowed
                    .iter()
                    .map(|a| format!("`{a}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(err(
                    self.origin,
                    format!("{key}.{k}"),
                    format!("unknown key (expected one of {list})"),
                ));
            }
        }
        Ok(())
    }

    fn number(&self, key: &str, v: &toml::Value) -> Result<f64, ScriptError> {
        let x = match v {
            toml::Value::Float(f) => *f,
            toml::Value::Integer(i) => *i as f64,
            other => {
                return Err(err(
                    self.origin,
                    key,
                    format!("expected a number, got {}", other.type_str()),
                ));
            }
        };
        if x.is_finite() {
            Ok(x)
        } else {
            Err(err(
                self.origin,
                key,
                format!("expected a finite number, got {x}"),
            ))
        }
    }

    fn array<const N: usize>(&self, key: &str, v: &toml::Value) -> Result<[f64; N], ScriptError> {
        let a = v.as_array().filter(|a| a.len() == N).ok_or_else(|| {
            err(
                self.origin,
                key,
                format!("expected an array of {N} numbers"),
            )
        })?;
        let mut out = [0.0; N];
        for (i, x) in a.iter().enumerate() {
            out[i] = self.number(&format!("{key}[{i}]"), x)?;
        }
        Ok(out)
    }

    fn segment(&self, key: &str, v: &toml::Value) -> Result<Segment, ScriptError> {
        let t = v
            .as_table()
            .ok_or_else(|| err(self.origin, key, "expected a table"))?;
        self.only_keys(t, key, &["duration_s", "mode", "twist", "pose", "deadman"])?;
        let k = |f: &str| format!("{key}.{f}");
        let duration_s = self.number(
            &k("duration_s"),
            t.get("duration_s")
                .ok_or_else(|| err(self.origin, k("duration_s"), "missing key (seconds > 0)"))?,
        )?;
        if duration_s <= 0.0 {
            return Err(err(
                self.origin,
                k("duration_s"),
                format!("expected a number of seconds > 0, got {duration_s}"),
            ));
        }
        let deadman = match t.get("deadman") {
            None => true,
            Some(toml::Value::Boolean(b)) => *b,
            Some(other) => {
                return Err(err(
                    self.origin,
                    k("deadman"),
                    format!("expected true or false, got {}", other.type_str()),
                ));
            }
        };
        let mode = match t.get("mode") {
            Some(toml::Value::String(s)) => s.as_str(),
            Some(_) => return Err(err(self.origin, k("mode"), "expected \"rate\" or \"pose\"")),
            None => {
                return Err(err(
                    self.origin,
                    k("mode"),
                    "missing key (expected \"rate\" or \"pose\")",
                ));
            }
        };
        let command = match mode {
            "rate" => {
                if t.contains_key("pose") {
                    return Err(err(
                        self.origin,
                        k("pose"),
                        "only allowed with mode = \"pose\"",
                    ));
                }
                let twist = t.get("twist").ok_or_else(|| {
                    err(
                        self.origin,
                        k("twist"),
                        "missing key (mode \"rate\" needs [vx, vy, vz, wx, wy, wz] in m/s, rad/s)",
                    )
                })?;
                SegmentCommand::Rate(self.array::<6>(&k("twist"), twist)?)
            }
            "pose" => {
                if t.contains_key("twist") {
                    return Err(err(
                        self.origin,
                        k("twist"),
                        "only allowed with mode = \"rate\"",
                    ));
                }
                let pk = k("pose");
                let pose = t.get("pose").and_then(|p| p.as_table()).ok_or_else(|| {
                    err(
                        self.origin,
                        &pk,
                        "missing table (mode \"pose\" needs pose = { position_m = [..], euler_zyx_deg = [..] })",
                    )
                })?;
                self.only_keys(pose, &pk, &["position_m", "euler_zyx_deg"])?;
                let field = |f: &str| {
                    pose.get(f)
                        .ok_or_else(|| err(self.origin, format!("{pk}.{f}"), "missing key"))
                };
                let p = self.array::<3>(&format!("{pk}.position_m"), field("position_m")?)?;
                let e = self.array::<3>(&format!("{pk}.euler_zyx_deg"), field("euler_zyx_deg")?)?;
                let r = rotation_from_euler_zyx(&Vector3::from(e.map(f64::to_radians)));
                SegmentCommand::Pose(Isometry3::from_parts(
                    Translation3::new(p[0], p[1], p[2]),
                    UnitQuaternion::from_rotation_matrix(&r),
                ))
            }
            other => {
                return Err(err(
                    self.origin,
                    k("mode"),
                    format!("expected \"rate\" or \"pose\", got \"{other}\""),
                ));
            }
        };
        Ok(Segment {
            duration_s,
            command,
            deadman,
        })
    }
}
