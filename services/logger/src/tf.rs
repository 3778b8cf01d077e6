//! `/tf`: the frames of paper Fig. 1 for both arms, from the recorded joint
//! angles (forward kinematics) and the arm files' fixed frames.
//!
//! Tree (parent → child), `<s>` the slave and `<m>` the master instance:
//! `world → <s>/base → <s>/0 → <s>/wrist → {<s>/mrf, <s>/s, <s>/l}`,
//! `world → crf`, `world → <m>/base → <m>/0 → <m>/wrist → <m>/grip`.
//! Every message carries the whole tree of each arm whose joint angles have
//! been seen, so a reader needs no `/tf_static`.

use crate::ros2::{Header, Quaternion, Time, Transform, TransformStamped, Vector3};
use crate::views::{CRF_FRAME, WORLD_FRAME};
use nalgebra::{Isometry3, SVector};
use reflex_kinematics::arm::{ArmChain, ArmSpec};
use serde::Serialize;

/// `tf2_msgs/msg/TFMessage` over borrowed transforms (same layout as
/// [`crate::ros2::TfMessage`], whose schema text it uses).
#[derive(Serialize)]
#[serde(rename = "tf2_msgs/TFMessage")]
pub struct TfView<'a> {
    /// Every edge of the tree of each arm seen.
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

/// One arm's frames: fixed ones filled at construction, the FK one per sample.
struct ArmTf<const N: usize> {
    chain: reflex_kinematics::Chain<N>,
    /// Index (within the arm's slice) of the `0 → wrist` transform.
    wrist_index: usize,
    frames: Vec<TransformStamped>,
    seen: bool,
}

impl<const N: usize> ArmTf<N> {
    fn update(&mut self, q: &[f64; N], stamp: Time) {
        let wrist = self.chain.fk(&SVector::<f64, N>::from(*q));
        self.frames[self.wrist_index].transform = ros_transform(&wrist);
        for f in &mut self.frames {
            f.header.stamp = stamp;
        }
        self.seen = true;
    }
}

/// A stamp this far behind the last `/tf` one means the clock restarted.
const RESTART_JUMP_NS: u64 = 1_000_000_000;

/// Builds `/tf` messages at a fixed rate of sample time.
pub struct TfTree {
    slave: Option<ArmTf<6>>,
    master: Option<ArmTf<7>>,
    /// Both arms' frames back to back (slave first), rebuilt on emit.
    all: Vec<TransformStamped>,
    period_ns: u64,
    last_emit_ns: Option<u64>,
}

impl TfTree {
    /// `slave`/`master` are the arm files (either may be absent: its frames
    /// are then left out). `period_ns` spaces messages in sample time.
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
        let capacity = slave.as_ref().map_or(0, |a| a.frames.len())
            + master.as_ref().map_or(0, |a| a.frames.len());
        Ok(TfTree {
            slave,
            master,
            all: Vec::with_capacity(capacity),
            period_ns,
            last_emit_ns: None,
        })
    }

    /// Whether any arm file was given (without one no `/tf` is emitted).
    pub fn has_arms(&self) -> bool {
        self.slave.is_some() || self.master.is_some()
    }

    /// Records the slave's measured joint angles; returns a message when one is due.
    pub fn slave_q(&mut self, q: &[f64; 6], stamp_ns: u64) -> Option<TfView<'_>> {
        let arm = self.slave.as_mut()?;
        arm.update(q, Time::from_ns(stamp_ns));
        self.emit_if_due(stamp_ns)
    }

    /// Records the master's joint angles; returns a message when one is due.
    pub fn master_q(&mut self, q: &[f64; 7], stamp_ns: u64) -> Option<TfView<'_>> {
        let arm = self.master.as_mut()?;
        arm.update(q, Time::from_ns(stamp_ns));
        self.emit_if_due(stamp_ns)
    }

    fn emit_if_due(&mut self, stamp_ns: u64) -> Option<TfView<'_>> {
        if let Some(last) = self.last_emit_ns {
            // Samples of the two arms arrive interleaved, a little out of
            // stamp order; only a jump back of more than a second (a
            // restarted sim) starts the spacing anew.
            let restarted = stamp_ns.saturating_add(RESTART_JUMP_NS) < last;
            if !restarted && stamp_ns < last.saturating_add(self.period_ns) {
                return None;
            }
        }
        self.last_emit_ns = Some(stamp_ns);
        // clone_from reuses the Strings already in `all`: no allocation once
        // both arms have been seen.
        let mut n = 0;
        let slave = self.slave.iter().filter(|a| a.seen).flat_map(|a| &a.frames);
        let master = self
            .master
            .iter()
            .filter(|a| a.seen)
            .flat_map(|a| &a.frames);
        for f in slave.chain(master) {
            if n < self.all.len() {
                self.all[n].clone_from(f);
            } else {
                self.all.push(f.clone());
            }
            n += 1;
        }
        self.all.truncate(n);
        Some(TfView {
            transforms: &self.all,
        })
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
    Ok(ArmTf {
        chain,
        wrist_index: 2,
        frames,
        seen: false,
    })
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
    Ok(ArmTf {
        chain,
        wrist_index: 2,
        frames,
        seen: false,
    })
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
        let msg = tree.slave_q(&q, 0).expect("first sample emits");
        // Only the slave has been seen.
        assert!(
            msg.transforms
                .iter()
                .all(|t| !t.child_frame_id.starts_with("freflex/"))
        );
        let wrist = msg
            .transforms
            .iter()
            .find(|t| t.child_frame_id == "merlin/wrist")
            .unwrap();
        assert_eq!(wrist.header.frame_id, "merlin/0");
        let expected = merlin.chain.as_six().unwrap().fk(&SVector::from(q));
        let p = expected.translation.vector;
        assert!((wrist.transform.translation.x - p.x).abs() < 1e-12);
        assert!((wrist.transform.translation.z - p.z).abs() < 1e-12);
        // 5 ms later: not due; 10 ms later: due and holds both arms.
        assert!(tree.master_q(&[0.0; 7], 5_000_000).is_none());
        let msg = tree.master_q(&[0.0; 7], 10_000_000).unwrap();
        for child in [
            "merlin/base",
            "merlin/0",
            "merlin/wrist",
            "merlin/mrf",
            "merlin/s",
            "merlin/l",
            "crf",
            "freflex/base",
            "freflex/0",
            "freflex/wrist",
            "freflex/grip",
        ] {
            assert!(
                msg.transforms.iter().any(|t| t.child_frame_id == child),
                "{child} missing"
            );
        }
        for t in msg.transforms {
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
