//! The standard ROS 2 message types the logger writes as views (docs/architecture.md §8).
//!
//! Each struct is named with its ROS package through `serde(rename)`, so
//! [`crate::msgdef::definition_text`] produces the standard `.msg` text with
//! the right dependency blocks, from the same impl that encodes the CDR body.

use crate::msgdef::{self, MsgDefError};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/Time`: a stamp split into whole seconds and nanoseconds.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "builtin_interfaces/Time")]
pub struct Time {
    /// Whole seconds (s).
    pub sec: i32,
    /// Nanoseconds within the second (0 to 999 999 999).
    pub nanosec: u32,
}

impl Time {
    /// Splits a stamp in ns into seconds and nanoseconds.
    pub const fn from_ns(ns: u64) -> Time {
        Time {
            // int32 seconds as in ROS 2 itself: physics time, and UTC until 2038.
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/Header`: when the data was sampled and which frame it is expressed in.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "std_msgs/Header")]
pub struct Header {
    /// Sample time of the data (the sample's `stamp_ns`).
    pub stamp: Time,
    /// Frame the data is expressed in (`world`, `crf`, …; empty for joint states).
    pub frame_id: String,
}

impl Header {
    /// A header in frame `frame_id` with a zero stamp.
    pub fn with_frame(frame_id: &str) -> Header {
        Header {
            stamp: Time::default(),
            frame_id: frame_id.to_string(),
        }
    }
}

/// `geometry_msgs/Vector3`: a 3-vector; units and axes are given by its use.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Vector3")]
pub struct Vector3 {
    /// Component along the x axis.
    pub x: f64,
    /// Component along the y axis.
    pub y: f64,
    /// Component along the z axis.
    pub z: f64,
}

impl Vector3 {
    /// The first three elements of `v` as x, y, z; missing ones are 0.
    pub fn from_slice(v: &[f64]) -> Vector3 {
        let g = |i: usize| v.get(i).copied().unwrap_or(0.0);
        Vector3 {
            x: g(0),
            y: g(1),
            z: g(2),
        }
    }
}

/// `geometry_msgs/Point`: a position (m).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Point")]
pub struct Point {
    /// x coordinate (m).
    pub x: f64,
    /// y coordinate (m).
    pub y: f64,
    /// z coordinate (m).
    pub z: f64,
}

/// `geometry_msgs/Quaternion`: an orientation as a unit quaternion.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
#[serde(rename = "geometry_msgs/Quaternion")]
pub struct Quaternion {
    /// Vector part, i component.
    pub x: f64,
    /// Vector part, j component.
    pub y: f64,
    /// Vector part, k component.
    pub z: f64,
    /// Scalar part.
    pub w: f64,
}

impl Default for Quaternion {
    /// Identity, as the ROS 2 definition's default value `w = 1`.
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/Pose`: position and orientation of a frame in a reference frame.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Pose")]
pub struct Pose {
    /// Origin of the frame (m).
    pub position: Point,
    /// Orientation of the frame.
    pub orientation: Quaternion,
}

/// `geometry_msgs/PoseStamped`: a pose in the reference frame `header.frame_id`.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/PoseStamped")]
pub struct PoseStamped {
    /// Stamp and reference frame.
    pub header: Header,
    /// Pose relative to the header's frame.
    pub pose: Pose,
}

/// `geometry_msgs/Wrench`: force and moment.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Wrench")]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Moment (N·m).
    pub torque: Vector3,
}

/// `geometry_msgs/WrenchStamped`: a wrench in the axes of `header.frame_id`.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/WrenchStamped")]
pub struct WrenchStamped {
    /// Stamp and the frame whose axes the wrench uses.
    pub header: Header,
    /// Wrench in the header frame's axes.
    pub wrench: Wrench,
}

/// `geometry_msgs/Twist`: a Cartesian rate.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Twist")]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/TwistStamped`: a twist in the axes of `header.frame_id`.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/TwistStamped")]
pub struct TwistStamped {
    /// Stamp and the frame whose axes the twist uses.
    pub header: Header,
    /// Twist in the header frame's axes.
    pub twist: Twist,
}

/// `geometry_msgs/Transform`: pose of a child frame in its parent frame.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/Transform")]
pub struct Transform {
    /// Child origin in the parent frame (m).
    pub translation: Vector3,
    /// Orientation of the child frame in the parent frame.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`: one parent → child edge of the `/tf` tree.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "geometry_msgs/TransformStamped")]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// Frame placed by the transform.
    pub child_frame_id: String,
    /// Pose of the child frame in the parent frame.
    pub transform: Transform,
}

/// `sensor_msgs/JointState`: one arm's joint positions, velocities and efforts.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "sensor_msgs/JointState")]
pub struct JointState {
    /// Stamp (frame_id empty).
    pub header: Header,
    /// Joint names, `<instance>_joint1…N`; the other fields follow this order.
    pub name: Vec<String>,
    /// Joint angles (rad).
    pub position: Vec<f64>,
    /// Joint rates (rad/s).
    pub velocity: Vec<f64>,
    /// Joint torques (N·m); empty when none is known.
    pub effort: Vec<f64>,
}

/// `tf2_msgs/TFMessage`: a batch of frame-tree transforms.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
#[serde(rename = "tf2_msgs/TFMessage")]
pub struct TfMessage {
    /// One transform per parent → child edge.
    pub transforms: Vec<TransformStamped>,
}

/// A message type with a fixed MCAP schema name and ros2msg text.
pub trait RosMessage: Serialize {
    /// The MCAP schema name, `pkg/msg/Name`.
    const SCHEMA_NAME: &'static str;
    /// A value whose sequences have one element each, so the element types
    /// can be seen by [`msgdef`].
    fn schema_sample() -> Self;

    /// ros2msg schema text, with the package taken from [`Self::SCHEMA_NAME`]
    /// and the official default values ([`OFFICIAL_DEFAULTS`]).
    fn schema_text() -> Result<String, MsgDefError>
    where
        Self: Sized,
    {
        let package = Self::SCHEMA_NAME.split('/').next().unwrap_or_default();
        let text = msgdef::definition_text(package, &Self::schema_sample())?;
        Ok(with_official_defaults(
            &Self::SCHEMA_NAME.replace("/msg/", "/"),
            &text,
        ))
    }
}

/// Default values the official definitions of the types above declare, as
/// (type, field line, value): the schema text keeps them, as rosbag2 does.
pub const OFFICIAL_DEFAULTS: &[(&str, &str, &str)] = &[
    ("geometry_msgs/Quaternion", "float64 x", "0"),
    ("geometry_msgs/Quaternion", "float64 y", "0"),
    ("geometry_msgs/Quaternion", "float64 z", "0"),
    ("geometry_msgs/Quaternion", "float64 w", "1"),
];

/// `text` (the definition of `root`, `pkg/Name`, with its dependency blocks)
/// with the default value of every field listed in [`OFFICIAL_DEFAULTS`].
fn with_official_defaults(root: &str, text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 16);
    let mut block = root;
    for line in text.lines() {
        if let Some(name) = line.strip_prefix("MSG: ") {
            block = name;
        }
        out.push_str(line);
        if let Some((_, _, value)) = OFFICIAL_DEFAULTS
            .iter()
            .find(|(ty, field, _)| *ty == block && *field == line)
        {
            out.push(' ');
            out.push_str(value);
        }
        out.push('\n');
    }
    out
}

macro_rules! fixed_size_ros_message {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl RosMessage for $t {
            const SCHEMA_NAME: &'static str = $name;
            fn schema_sample() -> Self {
                <$t>::default()
            }
        })*
    };
}

fixed_size_ros_message! {
    PoseStamped => "geometry_msgs/msg/PoseStamped",
    WrenchStamped => "geometry_msgs/msg/WrenchStamped",
    TwistStamped => "geometry_msgs/msg/TwistStamped",
}

impl RosMessage for JointState {
    const SCHEMA_NAME: &'static str = "sensor_msgs/msg/JointState";
    fn schema_sample() -> Self {
        JointState {
            header: Header::default(),
            name: vec![String::new()],
            position: vec![0.0],
            velocity: vec![0.0],
            effort: vec![0.0],
        }
    }
}

impl RosMessage for TfMessage {
    const SCHEMA_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    fn schema_sample() -> Self {
        TfMessage {
            transforms: vec![TransformStamped::default()],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgdef::SEPARATOR;

    /// The standard definitions (comments stripped).
    #[test]
    fn joint_state_text_is_the_standard_definition() {
        let expected = format!(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
             float64[] effort\n{SEPARATOR}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n\
             string frame_id\n{SEPARATOR}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
        );
        assert_eq!(JointState::schema_text().unwrap(), expected);
    }

    #[test]
    fn tf_message_text_lists_every_dependency_once() {
        let text = TfMessage::schema_text().unwrap();
        assert!(text.starts_with("geometry_msgs/TransformStamped[] transforms\n"));
        for dep in [
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ] {
            assert_eq!(
                text.matches(&format!("MSG: {dep}\n")).count(),
                1,
                "{dep} in\n{text}"
            );
        }
        assert!(text.contains(
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        ));
    }

    #[test]
    fn wrench_and_pose_texts() {
        let w = WrenchStamped::schema_text().unwrap();
        assert!(w.starts_with("std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"));
        assert!(w.contains(
            "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
        ));
        let p = PoseStamped::schema_text().unwrap();
        assert!(p.contains("MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"));
        let t = TwistStamped::schema_text().unwrap();
        assert!(t.contains("MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"));
    }

    #[test]
    fn time_from_ns() {
        assert_eq!(
            Time::from_ns(3_000_000_123),
            Time {
                sec: 3,
                nanosec: 123
            }
        );
    }
}
