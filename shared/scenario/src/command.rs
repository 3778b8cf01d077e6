//! The scenario's `[command]` table: the scripted operator.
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
//! With `source = "master"` there are no segments: the simulated operator of
//! `[operator]` drives the FreFlex and master-rt commands the slave.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use reflex_config::units::{rad, values};
use reflex_config::{ConfigError, Deg, Document, Finite, Seconds};
use reflex_kinematics::rotation_from_euler_zyx;
use serde::Deserialize;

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
    /// How long it plays, s (> 0).
    pub duration_s: f64,
    /// What it commands.
    pub command: SegmentCommand,
    /// Whether the operator holds the deadman during it.
    pub deadman: bool,
}

/// The validated `[command]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandScript {
    /// Played back to back from t = 0; never empty.
    pub segments: Vec<Segment>,
}

impl CommandScript {
    /// Total length of the script, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.duration_s).sum()
    }
}

/// Who commands the slave: `[command] source`.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(try_from = "String")]
pub enum CommandSource {
    /// `"script"`: the `[[command.segment]]` script (also without `[command]`).
    #[default]
    Script,
    /// `"master"`: the operator drives the FreFlex (`[operator]`), and
    /// master-rt publishes the teleoperation command.
    Master,
}

impl CommandSource {
    /// The name used in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Script => "script",
            Self::Master => "master",
        }
    }
}

impl TryFrom<String> for CommandSource {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        match s.as_str() {
            "script" => Ok(Self::Script),
            "master" => Ok(Self::Master),
            other => Err(format!(
                "expected \"script\" or \"master\", got \"{other}\""
            )),
        }
    }
}

#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(try_from = "String")]
enum Mode {
    Rate,
    Pose,
}

impl TryFrom<String> for Mode {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        match s.as_str() {
            "rate" => Ok(Self::Rate),
            "pose" => Ok(Self::Pose),
            other => Err(format!("expected \"rate\" or \"pose\", got \"{other}\"")),
        }
    }
}

/// `[vx, vy, vz, ωx, ωy, ωz]`: exactly six finite numbers.
#[derive(Deserialize, Debug, Clone, Copy)]
#[serde(try_from = "Vec<Finite>")]
struct Twist([Finite; 6]);

impl TryFrom<Vec<Finite>> for Twist {
    type Error = String;
    fn try_from(v: Vec<Finite>) -> Result<Self, String> {
        v.try_into()
            .map(Self)
            .map_err(|_| "expected an array of 6 numbers".to_owned())
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCommand {
    pub(crate) source: CommandSource,
    #[serde(default)]
    segment: Vec<RawSegment>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSegment {
    duration_s: Seconds,
    mode: Mode,
    twist: Option<Twist>,
    pose: Option<RawPose>,
    deadman: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPose {
    position_m: [Finite; 3],
    euler_zyx_deg: [Deg; 3],
}

impl RawCommand {
    /// The validated script (`None` for `source = "master"`, which has
    /// none); `doc` locates the errors of checks across keys.
    pub(crate) fn build(&self, doc: &Document) -> Result<Option<CommandScript>, ConfigError> {
        if self.source == CommandSource::Master {
            if !self.segment.is_empty() {
                return Err(doc.error(
                    "command.segment",
                    "not allowed with source = \"master\" (the operator drives the \
                     exoskeleton; script the hand in [[operator.segment]])",
                ));
            }
            return Ok(None);
        }
        if self.segment.is_empty() {
            return Err(doc.error(
                "command.segment",
                "expected at least one [[command.segment]]",
            ));
        }
        let segments = self
            .segment
            .iter()
            .enumerate()
            .map(|(i, s)| s.build(doc, &format!("command.segment[{i}]")))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(CommandScript { segments }))
    }
}

impl RawSegment {
    fn build(&self, doc: &Document, key: &str) -> Result<Segment, ConfigError> {
        let k = |f: &str| format!("{key}.{f}");
        let command = match self.mode {
            Mode::Rate => {
                if self.pose.is_some() {
                    return Err(doc.error(&k("pose"), "only allowed with mode = \"pose\""));
                }
                let twist = self.twist.ok_or_else(|| {
                    doc.error(
                        &k("twist"),
                        "missing key (mode \"rate\" needs [vx, vy, vz, wx, wy, wz] in m/s, rad/s)",
                    )
                })?;
                SegmentCommand::Rate(values(twist.0))
            }
            Mode::Pose => {
                if self.twist.is_some() {
                    return Err(doc.error(&k("twist"), "only allowed with mode = \"rate\""));
                }
                let pose = self.pose.as_ref().ok_or_else(|| {
                    doc.error(
                        &k("pose"),
                        "missing table (mode \"pose\" needs pose = { position_m = [..], euler_zyx_deg = [..] })",
                    )
                })?;
                let [x, y, z] = values(pose.position_m);
                let r = rotation_from_euler_zyx(&Vector3::from(rad(pose.euler_zyx_deg)));
                SegmentCommand::Pose(Isometry3::from_parts(
                    Translation3::new(x, y, z),
                    UnitQuaternion::from_rotation_matrix(&r),
                ))
            }
        };
        Ok(Segment {
            duration_s: self.duration_s.get(),
            command,
            deadman: self.deadman.unwrap_or(true),
        })
    }
}
