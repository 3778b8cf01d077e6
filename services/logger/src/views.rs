//! Standard ROS 2 views of the samples (docs/architecture.md §8 table), built in place in
//! messages that are kept between samples, so a view costs no allocation.
//! Each view's header stamp is the `time_ns` it is given: the sample's time
//! on the recording's one time base ([`crate::inputs::TimeBase`]).

use crate::ros2::{
    Header, JointState, PoseStamped, Quaternion, Time, Twist, TwistStamped, Vector3, Wrench,
    WrenchStamped,
};
use reflex_msgs::{MasterState, MasterTorque, Pose, SimTruth, SlaveState, TeleopCommand, Wrench6};

/// Frame ids used by the views and by `/tf`.
pub const WORLD_FRAME: &str = "world";
/// Frame id of the CRF, the frame the slave's MRF is controlled relative to.
pub const CRF_FRAME: &str = "crf";

/// A `reflex_msgs` pose as a ROS pose (position in m, quaternion `[x, y, z, w]`).
pub fn ros_pose(p: &Pose) -> crate::ros2::Pose {
    let [x, y, z] = p.position;
    let [qx, qy, qz, qw] = p.orientation;
    crate::ros2::Pose {
        position: crate::ros2::Point { x, y, z },
        orientation: Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        },
    }
}

/// A `reflex_msgs` wrench as a ROS wrench (N, N·m; axes unchanged).
pub fn ros_wrench(w: &Wrench6) -> Wrench {
    Wrench {
        force: Vector3::from_slice(&w.force),
        torque: Vector3::from_slice(&w.torque),
    }
}

fn joint_state(instance: &str, dof: usize) -> JointState {
    JointState {
        header: Header::with_frame(""),
        name: (1..=dof).map(|i| format!("{instance}_joint{i}")).collect(),
        position: vec![0.0; dof],
        velocity: vec![0.0; dof],
        effort: Vec::with_capacity(dof),
    }
}

/// Views of the slave (`/slave/<slave>/…`), the teleop command and the sim truth.
pub struct SlaveViews {
    joint_states: JointState,
    mrf_pose: PoseStamped,
    wrench_crf: WrenchStamped,
    twist: TwistStamped,
    contact_wrench: WrenchStamped,
    hand_wrench: WrenchStamped,
}

impl SlaveViews {
    /// Empty views for slave instance `slave` (joints `<slave>_joint1…6`).
    pub fn new(slave: &str) -> SlaveViews {
        SlaveViews {
            joint_states: joint_state(slave, reflex_status::MERLIN_JOINTS),
            mrf_pose: PoseStamped {
                header: Header::with_frame(CRF_FRAME),
                ..Default::default()
            },
            wrench_crf: WrenchStamped {
                header: Header::with_frame(CRF_FRAME),
                ..Default::default()
            },
            twist: TwistStamped {
                header: Header::with_frame(CRF_FRAME),
                ..Default::default()
            },
            contact_wrench: WrenchStamped {
                header: Header::with_frame(CRF_FRAME),
                ..Default::default()
            },
            hand_wrench: WrenchStamped {
                header: Header::with_frame(WORLD_FRAME),
                ..Default::default()
            },
        }
    }

    /// Measured q (rad) and q̇ (rad/s); no effort is measured on the slave.
    pub fn joint_states(&mut self, s: &SlaveState, time_ns: u64) -> &JointState {
        let js = &mut self.joint_states;
        js.header.stamp = Time::from_ns(time_ns);
        js.position.copy_from_slice(&s.q);
        js.velocity.copy_from_slice(&s.qd);
        js
    }

    /// MRF in CRF, frame_id `crf`.
    pub fn mrf_pose(&mut self, s: &SlaveState, time_ns: u64) -> &PoseStamped {
        self.mrf_pose.header.stamp = Time::from_ns(time_ns);
        self.mrf_pose.pose = ros_pose(&s.mrf_pose);
        &self.mrf_pose
    }

    /// The measured wrench the slave exerts on the environment, CRF axes,
    /// about the MRF origin.
    pub fn wrench_crf(&mut self, w: &reflex_msgs::Wrench, time_ns: u64) -> &WrenchStamped {
        self.wrench_crf.header.stamp = Time::from_ns(time_ns);
        self.wrench_crf.wrench = ros_wrench(&w.crf);
        &self.wrench_crf
    }

    /// Commanded Cartesian rate in CRF; zero whenever the command is invalid
    /// (deadman released, stale, fault), as the slave treats it.
    pub fn twist(&mut self, c: &TeleopCommand, time_ns: u64) -> &TwistStamped {
        self.twist.header.stamp = Time::from_ns(time_ns);
        self.twist.twist = if c.valid {
            Twist {
                linear: Vector3::from_slice(&c.twist.linear),
                angular: Vector3::from_slice(&c.twist.angular),
            }
        } else {
            Twist::default()
        };
        &self.twist
    }

    /// True contact wrench (CRF axes, about the MRF origin).
    pub fn contact_wrench(&mut self, t: &SimTruth, time_ns: u64) -> &WrenchStamped {
        self.contact_wrench.header.stamp = Time::from_ns(time_ns);
        self.contact_wrench.wrench = ros_wrench(&t.contact_wrench_crf);
        &self.contact_wrench
    }

    /// Wrench the master grip applies to the operator's hand, World axes.
    pub fn hand_wrench(&mut self, t: &SimTruth, time_ns: u64) -> &WrenchStamped {
        self.hand_wrench.header.stamp = Time::from_ns(time_ns);
        self.hand_wrench.wrench = ros_wrench(&t.hand_wrench);
        &self.hand_wrench
    }
}

/// Views of the master (`/master/<master>/…`).
pub struct MasterViews {
    joint_states: JointState,
    grip_pose: PoseStamped,
    /// Latest commanded joint torque (from `master/<m>/torque`), used as the
    /// effort of the joint states; empty until one arrived.
    tau: Option<[f64; reflex_status::FREFLEX_JOINTS]>,
}

impl MasterViews {
    /// Empty views for master instance `master` (joints `<master>_joint1…7`).
    pub fn new(master: &str) -> MasterViews {
        MasterViews {
            joint_states: joint_state(master, reflex_status::FREFLEX_JOINTS),
            grip_pose: PoseStamped {
                header: Header::with_frame(WORLD_FRAME),
                ..Default::default()
            },
            tau: None,
        }
    }

    /// Keeps the latest commanded joint torque (N·m) as the effort of later joint states.
    pub fn note_torque(&mut self, t: &MasterTorque) {
        self.tau = Some(t.tau);
    }

    /// q, q̇ and effort = the latest commanded joint torque.
    pub fn joint_states(&mut self, s: &MasterState, time_ns: u64) -> &JointState {
        let js = &mut self.joint_states;
        js.header.stamp = Time::from_ns(time_ns);
        js.position.copy_from_slice(&s.q);
        js.velocity.copy_from_slice(&s.qd);
        js.effort.clear();
        if let Some(tau) = &self.tau {
            js.effort.extend_from_slice(tau);
        }
        js
    }

    /// Grip in World, frame_id `world`.
    pub fn grip_pose(&mut self, s: &MasterState, time_ns: u64) -> &PoseStamped {
        self.grip_pose.header.stamp = Time::from_ns(time_ns);
        self.grip_pose.pose = ros_pose(&s.grip_pose);
        &self.grip_pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_teleop_command_reads_as_zero_twist() {
        let mut v = SlaveViews::new("merlin");
        let mut c = TeleopCommand::default();
        c.twist.linear = [0.1, 0.2, 0.3];
        c.twist.angular = [0.0, 0.0, 0.5];
        c.valid = true;
        c.header.stamp_ns = 2_500_000_000;
        let t = v.twist(&c, c.header.stamp_ns).clone();
        assert_eq!(t.twist.linear.y, 0.2);
        assert_eq!(t.twist.angular.z, 0.5);
        assert_eq!(
            t.header.stamp,
            Time {
                sec: 2,
                nanosec: 500_000_000
            }
        );
        assert_eq!(t.header.frame_id, "crf");
        c.valid = false;
        assert_eq!(v.twist(&c, 0).twist, Twist::default());
    }

    #[test]
    fn master_effort_is_commanded_torque() {
        let mut v = MasterViews::new("freflex");
        let mut s = MasterState::default();
        s.q[6] = 0.7;
        assert!(v.joint_states(&s, 0).effort.is_empty());
        let mut t = MasterTorque::default();
        t.tau[2] = -1.25;
        v.note_torque(&t);
        let js = v.joint_states(&s, 0);
        assert_eq!(js.effort.len(), 7);
        assert_eq!(js.effort[2], -1.25);
        assert_eq!(js.position[6], 0.7);
        assert_eq!(js.name[0], "freflex_joint1");
    }

    #[test]
    fn slave_views_copy_fields_and_frames() {
        let mut v = SlaveViews::new("merlin");
        let mut w = reflex_msgs::Wrench::default();
        w.crf.force = [1.0, 2.0, 3.0];
        w.s.force = [9.0, 9.0, 9.0];
        let m = v.wrench_crf(&w, 0).clone();
        assert_eq!((m.wrench.force.x, m.wrench.force.z), (1.0, 3.0));
        assert_eq!(m.header.frame_id, "crf");
        let mut s = SlaveState::default();
        s.mrf_pose.position = [0.5, 0.0, 0.25];
        s.mrf_pose.orientation = [0.0, 0.0, 0.0, 1.0];
        let p = v.mrf_pose(&s, 0);
        assert_eq!(p.pose.position.x, 0.5);
        assert_eq!(p.pose.orientation.w, 1.0);
        let mut truth = SimTruth::default();
        truth.hand_wrench.torque = [0.0, -4.0, 0.0];
        assert_eq!(v.hand_wrench(&truth, 0).wrench.torque.y, -4.0);
        assert_eq!(v.hand_wrench(&truth, 0).header.frame_id, "world");
    }
}
