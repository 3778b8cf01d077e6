//! Playback of a [`CommandScript`]: the command of any tick, as a pure function.
//!
//! Segment `i` covers `[start_i, start_i + duration_i)` of script time
//! `t = tick × period`; boundaries are compared in integer nanoseconds so
//! that a boundary falls on exactly one tick. A segment with `deadman =
//! false`, and everything after the last segment, is the released-deadman
//! command: zero rate, not valid (docs/architecture.md §6).

use reflex_msgs::{Pose, TeleopCommand, TeleopMode, Twist};

use reflex_scenario::command::{CommandScript, SegmentCommand};

/// What [`ScriptPlayer::command_at`] produces: the payload fields of a
/// `TeleopCommand`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptCommand {
    /// Rate or pose mode (the segment's mode, also when released).
    pub mode: TeleopMode,
    /// Rate mode: MRF rate in CRF; zero in pose mode and when not valid.
    pub twist: [f64; 6],
    /// Pose mode: target MRF pose in CRF; identity otherwise.
    pub pose: Pose,
    /// The scripted operator deadman switch: pressed during a deadman segment.
    pub deadman: bool,
    /// True while the segment holds the deadman; false in a released segment and after the end.
    pub valid: bool,
    /// Index of the segment playing, `None` after the end.
    pub segment: Option<usize>,
}

impl ScriptCommand {
    /// Writes the fields into a sample (the header is the publisher's).
    pub fn fill(&self, c: &mut TeleopCommand) {
        c.mode = self.mode as u32;
        c.twist = Twist::from_array(self.twist);
        c.pose = self.pose;
        c.deadman = self.deadman;
        c.valid = self.valid;
    }
}

const IDENTITY_POSE: Pose = Pose {
    position: [0.0; 3],
    orientation: [0.0, 0.0, 0.0, 1.0],
};

/// Plays a script back; no allocation after construction.
#[derive(Debug, Clone)]
pub struct ScriptPlayer {
    script: CommandScript,
    /// End of each segment, ns of script time (cumulative).
    ends_ns: Vec<u64>,
}

impl ScriptPlayer {
    /// Precomputes the segment end times from the segments' durations.
    pub fn new(script: CommandScript) -> Self {
        let mut total = 0.0;
        let ends_ns = script
            .segments
            .iter()
            .map(|s| {
                total += s.duration_s;
                (total * 1e9).round() as u64
            })
            .collect();
        Self { script, ends_ns }
    }

    /// The script being played.
    pub fn script(&self) -> &CommandScript {
        &self.script
    }

    /// End of the script, ns of script time.
    pub fn end_ns(&self) -> u64 {
        self.ends_ns.last().copied().unwrap_or(0)
    }

    /// The command of `tick` with ticks of `period_ns` (t = tick × period).
    pub fn command_at(&self, tick: u64, period_ns: u64) -> ScriptCommand {
        let t = tick.saturating_mul(period_ns);
        let index = self.ends_ns.iter().position(|&end| t < end);
        let released = ScriptCommand {
            mode: TeleopMode::Rate,
            twist: [0.0; 6],
            pose: IDENTITY_POSE,
            deadman: false,
            valid: false,
            segment: index,
        };
        let Some(i) = index else {
            return released;
        };
        let seg = &self.script.segments[i];
        if !seg.deadman {
            // Keep the segment's mode so a recording shows what was scripted.
            return ScriptCommand {
                mode: match seg.command {
                    SegmentCommand::Rate(_) => TeleopMode::Rate,
                    SegmentCommand::Pose(_) => TeleopMode::Pose,
                },
                ..released
            };
        }
        match seg.command {
            SegmentCommand::Rate(twist) => ScriptCommand {
                mode: TeleopMode::Rate,
                twist,
                pose: IDENTITY_POSE,
                deadman: true,
                valid: true,
                segment: Some(i),
            },
            SegmentCommand::Pose(p) => {
                let q = p.rotation.coords;
                ScriptCommand {
                    mode: TeleopMode::Pose,
                    twist: [0.0; 6],
                    pose: Pose {
                        position: p.translation.vector.into(),
                        orientation: [q.x, q.y, q.z, q.w],
                    },
                    deadman: true,
                    valid: true,
                    segment: Some(i),
                }
            }
        }
    }
}
