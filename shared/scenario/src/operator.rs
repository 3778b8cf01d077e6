//! The scenario's `[operator]` table: the simulated operator who holds the
//! FreFlex grip when `[command] source = "master"`.
//!
//! The hand is tied to the grip by a 6-dof spring–damper (human-arm
//! impedance); its target is scripted per segment, the switches too.
//!
//! ```toml
//! [operator]                               # the four impedances are optional
//! hand_stiffness_n_per_m = 400.0           # translation (default 400)
//! hand_damping_ns_per_m = 25.0             # (default 25)
//! hand_rot_stiffness_nm_per_rad = 8.0      # rotation (default 8)
//! hand_rot_damping_nms_per_rad = 0.3       # (default 0.3)
//! [[operator.segment]]
//! duration_s = 2.0
//! hand_offset_m = [0.0, 0.0, -0.04] # World axes, from the grip's start position,
//!                                   # reached linearly by the segment's end
//!                                   # (default: the previous segment's offset)
//! grasp = true                      # false: the hand lets go (default true)
//! deadman = true                    # (default true)
//! index = false                     # (default false)
//! reflect = true                    # (default true)
//! ```
//!
//! After the last segment its values hold.

use reflex_config::units::values;
use reflex_config::{ConfigError, Document, Finite, Positive, Seconds};
use serde::Deserialize;

/// Default translational hand stiffness, N/m (a relaxed human arm).
pub const DEFAULT_HAND_STIFFNESS_N_PER_M: f64 = 400.0;
/// Default translational hand damping, N·s/m.
pub const DEFAULT_HAND_DAMPING_NS_PER_M: f64 = 25.0;
/// Default rotational hand stiffness, N·m/rad.
pub const DEFAULT_HAND_ROT_STIFFNESS_NM_PER_RAD: f64 = 8.0;
/// Default rotational hand damping, N·m·s/rad.
pub const DEFAULT_HAND_ROT_DAMPING_NMS_PER_RAD: f64 = 0.3;

/// One `[[operator.segment]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorSegment {
    /// How long it plays, s (> 0).
    pub duration_s: f64,
    /// Hand target at the segment's end, relative to the grip's start
    /// position, World axes, m; reached linearly from the previous
    /// segment's end offset (zero before the first).
    pub hand_offset_m: [f64; 3],
    /// The hand holds the grip (false: no spring, no damper).
    pub grasp: bool,
    /// Deadman switch held.
    pub deadman: bool,
    /// Index (reference/clutch) switch held.
    pub index: bool,
    /// Reflect switch on.
    pub reflect: bool,
}

/// The validated `[operator]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorConfig {
    /// Translational hand stiffness, N/m (> 0).
    pub hand_stiffness_n_per_m: f64,
    /// Translational hand damping, N·s/m (> 0).
    pub hand_damping_ns_per_m: f64,
    /// Rotational hand stiffness, N·m/rad (> 0).
    pub hand_rot_stiffness_nm_per_rad: f64,
    /// Rotational hand damping, N·m·s/rad (> 0).
    pub hand_rot_damping_nms_per_rad: f64,
    /// Played back to back from t = 0; never empty.
    pub segments: Vec<OperatorSegment>,
}

impl OperatorConfig {
    /// Total length of the timeline, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.duration_s).sum()
    }
}

/// `[x, y, z]`: exactly three finite numbers (a fixed-size array would let
/// toml drop surplus items silently).
#[derive(Deserialize, Debug, Clone, Copy)]
#[serde(try_from = "Vec<Finite>")]
struct Offset([Finite; 3]);

impl TryFrom<Vec<Finite>> for Offset {
    type Error = String;
    fn try_from(v: Vec<Finite>) -> Result<Self, String> {
        let n = v.len();
        v.try_into()
            .map(Self)
            .map_err(|_| format!("expected an array of 3 numbers (x, y, z in m), got {n}"))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawOperator {
    hand_stiffness_n_per_m: Option<Positive>,
    hand_damping_ns_per_m: Option<Positive>,
    hand_rot_stiffness_nm_per_rad: Option<Positive>,
    hand_rot_damping_nms_per_rad: Option<Positive>,
    #[serde(default)]
    segment: Vec<RawOperatorSegment>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOperatorSegment {
    duration_s: Seconds,
    hand_offset_m: Option<Offset>,
    grasp: Option<bool>,
    deadman: Option<bool>,
    index: Option<bool>,
    reflect: Option<bool>,
}

impl RawOperator {
    /// The validated table; `doc` locates the errors of checks across keys.
    pub(crate) fn build(&self, doc: &Document) -> Result<OperatorConfig, ConfigError> {
        if self.segment.is_empty() {
            return Err(doc.error(
                "operator.segment",
                "expected at least one [[operator.segment]]",
            ));
        }
        let mut offset = [0.0; 3];
        let segments = self
            .segment
            .iter()
            .map(|s| {
                offset = s.hand_offset_m.map_or(offset, |o| values(o.0));
                OperatorSegment {
                    duration_s: s.duration_s.get(),
                    hand_offset_m: offset,
                    grasp: s.grasp.unwrap_or(true),
                    deadman: s.deadman.unwrap_or(true),
                    index: s.index.unwrap_or(false),
                    reflect: s.reflect.unwrap_or(true),
                }
            })
            .collect();
        let or = |v: Option<Positive>, d: f64| v.map_or(d, Positive::get);
        Ok(OperatorConfig {
            hand_stiffness_n_per_m: or(self.hand_stiffness_n_per_m, DEFAULT_HAND_STIFFNESS_N_PER_M),
            hand_damping_ns_per_m: or(self.hand_damping_ns_per_m, DEFAULT_HAND_DAMPING_NS_PER_M),
            hand_rot_stiffness_nm_per_rad: or(
                self.hand_rot_stiffness_nm_per_rad,
                DEFAULT_HAND_ROT_STIFFNESS_NM_PER_RAD,
            ),
            hand_rot_damping_nms_per_rad: or(
                self.hand_rot_damping_nms_per_rad,
                DEFAULT_HAND_ROT_DAMPING_NMS_PER_RAD,
            ),
            segments,
        })
    }
}
