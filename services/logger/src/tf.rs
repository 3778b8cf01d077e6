//! `/tf`: the frames of paper Fig. 1 for both arms, from the recorded joint
//! angles (forward kinematics) and the arm files' fixed frames.
//!
//! Tree (parent → child), `<s>` the slave and `<m>` the master instance:
//! `world → <s>/base → <s>/0 → <s>/wrist → {<s>/mrf, <s>/s, <s>/l}`,
//! `world → crf`, `world → <m>/base → <m>/0 → <m>/wrist → <m>/grip`.
//! The frames that never change (all but `0 → wrist`) go once per arm on
//! `/tf_static`, with the arm's first joint sample; `/tf` carries the
//! moving `0 → wrist` of each arm; together they are one tree.

use crate::ros2::{Header, Quaternion, Time, Transform, TransformStamped, Vector3};
use crate::views::{CRF_FRAME, WORLD_FRAME};
use nalgebra::{Isometry3, SVector};
use reflex_kinematics::arm::{ArmChain, ArmSpec};
use serde::Serialize;

/// `tf2_msgs/msg/TFMessage` over borrowed transforms (same layout as
/// [`crate::ros2::TfMessage`], whose schema text it uses), for `/tf` and `/tf_static`.
#[derive(Serialize)]
#[serde(rename = "tf2_msgs/TFMessage")]
pub struct TfView<'a> {
    /// Parent → child edges of the frame tree.
    pub transforms: &'a [TransformStamped],
}

/// Why the `/tf` tree cannot be built from the arm files.
#[derive(Debug, thiserror::Error)]
pub enum TfError {
    /// The arm file has the wrong number of joints for its role.
    #[error(
        "arm file {origin}: expected a {expected}-joint arm for the {role}, found {found} joints"
    )]
    WrongDof {
        /// Path of the arm file.
        origin: String,
        /// `slave` or `master`.
        role: &'static str,
        /// Joints the role needs (6 for the slave, 7 for the master).
        expected: usize,
        /// Joints in the arm file.
        found: usize,
    },
}

/// An isometry (parent ← child) as a ROS transform: translation in m, rotation
/// as a quaternion.
pub fn ros_transform(t: &Isometry3<f64>) -> Transform {
    let p = t.translation.vector;
    let q = t.rotation.coords; // [i, j, k, w]
    Transform {
        translation: Vector3 {
            x: p.x,
            y: p.y,
            z: p.z,
        },
        rotation: Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        },
    }
}

fn frame(parent: &str, child: &str, t: &Isometry3<f64>) -> TransformStamped {
    TransformStamped {
        header: Header::with_frame(parent),
        child_frame_id: child.to_string(),
        transform: ros_transform(t),
    }
}

/// One arm's frames: the fixed ones (for `/tf_static`) and the one its joint
/// angles move (`0 → wrist`, for `/tf`).
struct ArmTf<const N: usize> {
    chain: reflex_kinematics::Chain<N>,
    fixed: Vec<TransformStamped>,
    /// `[0 → wrist]`, a slice of one so it is a `TFMessage` as it stands.
    moving: [TransformStamped; 1],
    fixed_sent: bool,
    last_emit_ns: Option<u64>,
}

/// What one joint sample adds to the frame tree.
#[derive(Default)]
pub struct TfOut<'a> {
    /// The arm's fixed frames, with its first sample only: one `/tf_static` message.
    pub fixed: Option<TfView<'a>>,
    /// The arm's moving frames when a `/tf` message is due.
    pub moving: Option<TfView<'a>>,
}

impl<const N: usize> ArmTf<N> {
    fn new(chain: reflex_kinematics::Chain<N>, mut fixed: Vec<TransformStamped>) -> Self {
        // frame() order: world → base, base → 0, 0 → wrist, then the tool frames.
        let moving = fixed.remove(2);
        ArmTf {
            chain,
            fixed,
            moving: [moving],
            fixed_sent: false,
            last_emit_ns: None,
        }
    }

    fn update(&mut self, q: &[f64; N], stamp_ns: u64, period_ns: u64) -> TfOut<'_> {
        let stamp = Time::from_ns(stamp_ns);
        let fixed = if self.fixed_sent {
            None
        } else {
            self.fixed_sent = true;
            for f in &mut self.fixed {
                f.header.stamp = stamp;
            }
            Some(TfView {
                transforms: &self.fixed,
            })
        };
        let due = match self.last_emit_ns {
            None => true,
            // Only a jump back of more than a second (a restarted sim)
            // starts the spacing anew.
            Some(last) => {
                stamp_ns.saturating_add(RESTART_JUMP_NS) < last
                    || stamp_ns >= last.saturating_add(period_ns)
            }
        };
        let moving = if due {
            self.last_emit_ns = Some(stamp_ns);
            let wrist = self.chain.fk(&SVector::<f64, N>::from(*q));
            self.moving[0].transform = ros_transform(&wrist);
            self.moving[0].header.stamp = stamp;
            Some(TfView {
                transforms: &self.moving,
            })
        } else {
            None
        };
        TfOut { fixed, moving }
    }
}

/// A stamp this far behind the last `/tf` one means the clock restarted.
const RESTART_JUMP_NS: u64 = 1_000_000_000;

/// Builds the `/tf_static` and `/tf` messages of both arms, `/tf` per arm at
/// a fixed rate of sample time.
pub struct TfTree {
    slave: Option<ArmTf<6>>,
    master: Option<ArmTf<7>>,
    period_ns: u64,
}

impl TfTree {
    /// `slave`/`master` are the arm files (either may be absent: its frames
    /// are then left out). `period_ns` spaces one arm's `/tf` messages in sample time.
    pub fn new(
        slave: Option<(&str, &ArmSpec)>,
        master: Option<(&str, &ArmSpec)>,
        period_ns: u64,
    ) -> Result<TfTree, TfError> {
        let slave = match slave {
            None => None,
            Some((name, spec)) => Some(slave_tf(name, spec)?),
        };
        let master = match master {
            None => None,
            Some((name, spec)) => Some(master_tf(name, spec)?),
        };
        Ok(TfTree {
            slave,
            master,
            period_ns,
        })
    }

    /// Whether any arm file was given (without one no `/tf` is emitted).
    pub fn has_arms(&self) -> bool {
        self.slave.is_some() || self.master.is_some()
    }

    /// Records the slave's measured joint angles stamped `stamp_ns` (the
    /// recording's time base).
    pub fn slave_q(&mut self, q: &[f64; 6], stamp_ns: u64) -> TfOut<'_> {
        let period = self.period_ns;
        self.slave
            .as_mut()
            .map_or_else(TfOut::default, |a| a.update(q, stamp_ns, period))
    }

    /// Records the master's joint angles stamped `stamp_ns` (the recording's
    /// time base).
    pub fn master_q(&mut self, q: &[f64; 7], stamp_ns: u64) -> TfOut<'_> {
        let period = self.period_ns;
        self.master
            .as_mut()
            .map_or_else(TfOut::default, |a| a.update(q, stamp_ns, period))
    }
}

fn slave_tf(name: &str, spec: &ArmSpec) -> Result<ArmTf<6>, TfError> {
    let ArmChain::Six(chain) = spec.chain else {
        return Err(TfError::WrongDof {
            origin: spec.origin.clone(),
            role: "slave",
            expected: 6,
            found: spec.dof(),
        });
    };
    let f = &spec.frames;
    let (base, zero, wrist) = (
        format!("{name}/base"),
        format!("{name}/0"),
        format!("{name}/wrist"),
    );
    let mut frames = vec![
        frame(WORLD_FRAME, &base, &f.base_in_world),
        frame(&base, &zero, &f.frame0_in_base),
        frame(&zero, &wrist, &Isometry3::identity()),
    ];
    for (child, t) in [
        ("mrf", f.mrf_in_wrist),
        ("s", f.sensor_in_wrist),
        ("l", f.camera_in_wrist),
    ] {
        if let Some(t) = t {
            frames.push(frame(&wrist, &format!("{name}/{child}"), &t));
        }
    }
    if let Some(crf) = f.crf_in_world {
        frames.push(frame(WORLD_FRAME, CRF_FRAME, &crf));
    }
    Ok(ArmTf::new(chain, frames))
}

fn master_tf(name: &str, spec: &ArmSpec) -> Result<ArmTf<7>, TfError> {
    let ArmChain::Seven(chain) = spec.chain else {
        return Err(TfError::WrongDof {
            origin: spec.origin.clone(),
            role: "master",
            expected: 7,
            found: spec.dof(),
        });
    };
    let f = &spec.frames;
    let (base, zero, wrist) = (
        format!("{name}/base"),
        format!("{name}/0"),
        format!("{name}/wrist"),
    );
    let mut frames = vec![
        frame(WORLD_FRAME, &base, &f.base_in_world),
        frame(&base, &zero, &f.frame0_in_base),
        frame(&zero, &wrist, &Isometry3::identity()),
    ];
    if let Some(g) = f.grip_in_wrist {
        frames.push(frame(&wrist, &format!("{name}/grip"), &g));
    }
    Ok(ArmTf::new(chain, frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm(file: &str) -> ArmSpec {
        let path = format!("{}/../../config/arms/{file}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).expect("arm file in the repo");
        ArmSpec::from_toml_str(&text, &path).expect("valid arm file")
    }

    #[test]
    fn wrist_frame_is_forward_kinematics_and_rate_is_sample_time() {
        let merlin = arm("merlin.toml");
        let freflex = arm("freflex.toml");
        let mut tree = TfTree::new(
            Some(("merlin", &merlin)),
            Some(("freflex", &freflex)),
            10_000_000,
        )
        .unwrap();
        let q = [0.1, -0.4, 0.3, 0.2, -0.5, 0.6];
        let mut fixed: Vec<TransformStamped> = Vec::new();
        let mut moving: Vec<TransformStamped> = Vec::new();
        let out = tree.slave_q(&q, 0);
        fixed.extend(
            out.fixed
                .expect("first sample: the fixed frames")
                .transforms
                .iter()
                .cloned(),
        );
        let msg = out.moving.expect("first sample emits");
        // Only the moving frame on /tf.
        assert_eq!(msg.transforms.len(), 1);
        let wrist = &msg.transforms[0];
        assert_eq!(wrist.child_frame_id, "merlin/wrist");
        assert_eq!(wrist.header.frame_id, "merlin/0");
        let expected = merlin.chain.as_six().unwrap().fk(&SVector::from(q));
        let p = expected.translation.vector;
        assert!((wrist.transform.translation.x - p.x).abs() < 1e-12);
        assert!((wrist.transform.translation.z - p.z).abs() < 1e-12);
        moving.extend(msg.transforms.iter().cloned());
        // Only the slave has been seen.
        assert!(
            fixed
                .iter()
                .all(|t| !t.child_frame_id.starts_with("freflex/"))
        );
        // 5 ms later: not due, and the fixed frames went out once; 10 ms later: due.
        let out = tree.slave_q(&q, 5_000_000);
        assert!(out.fixed.is_none() && out.moving.is_none());
        assert!(tree.slave_q(&q, 10_000_000).moving.is_some());
        let out = tree.master_q(&[0.0; 7], 10_000_000);
        fixed.extend(out.fixed.unwrap().transforms.iter().cloned());
        moving.extend(out.moving.unwrap().transforms.iter().cloned());
        assert!(tree.master_q(&[0.0; 7], 11_000_000).fixed.is_none());
        for child in [
            "merlin/base",
            "merlin/0",
            "merlin/mrf",
            "merlin/s",
            "merlin/l",
            "crf",
            "freflex/base",
            "freflex/0",
            "freflex/grip",
        ] {
            assert_eq!(
                fixed.iter().filter(|t| t.child_frame_id == child).count(),
                1,
                "{child} once in the fixed frames"
            );
        }
        let children: Vec<_> = moving.iter().map(|t| t.child_frame_id.as_str()).collect();
        assert_eq!(children, ["merlin/wrist", "freflex/wrist"]);
        for t in fixed.iter().chain(&moving) {
            let expected_ns = if t.child_frame_id.starts_with("freflex/") {
                10_000_000
            } else {
                0
            };
            assert_eq!(
                t.header.stamp,
                Time::from_ns(expected_ns),
                "{}",
                t.child_frame_id
            );
        }
    }

    #[test]
    fn arm_with_wrong_joint_count_is_rejected() {
        let merlin = arm("merlin.toml");
        let err = TfTree::new(None, Some(("freflex", &merlin)), 1)
            .err()
            .unwrap();
        assert!(err.to_string().contains("7-joint"), "{err}");
    }
}
