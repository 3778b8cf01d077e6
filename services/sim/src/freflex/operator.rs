//! The simulated operator: a scripted hand target (`[[operator.segment]]`)
//! tied to the grip by a 6-dof spring–damper, and the switch timeline.
//!
//! The target position is the grip's start position plus `hand_offset_m`
//! (World axes), moving linearly within each segment from the previous
//! segment's end offset (zero before the first); the target orientation is
//! the grip's start orientation. The force the hand puts on the grip is
//! F = K (p_target − p_grip) − D v_grip and M = K_r rotvec(R_target R_gripᵀ)
//! − D_r ω_grip (World axes, about the grip point); with `grasp = false`
//! there is none. After the last segment its values hold.

use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use reflex_kinematics::pose::rotation_vector;
use reflex_scenario::{OperatorConfig, OperatorSegment};

/// The three switches of the grip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Switches {
    /// Deadman held.
    pub deadman: bool,
    /// Index (reference / clutch) held.
    pub index: bool,
    /// Reflect on.
    pub reflect: bool,
}

/// What the operator does at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandState {
    /// Hand target position, World, m.
    pub target_position: Vector3<f64>,
    /// Hand target orientation, World.
    pub target_orientation: UnitQuaternion<f64>,
    /// The hand holds the grip.
    pub grasp: bool,
    /// The switches the hand presses.
    pub switches: Switches,
}

/// The operator of one scenario.
#[derive(Clone, Debug)]
pub struct OperatorModel {
    config: OperatorConfig,
    start: Isometry3<f64>,
}

impl OperatorModel {
    /// The operator of `config`, whose hand closes on the grip at
    /// `grip_start` (^World_Grip T at t = 0).
    pub fn new(config: &OperatorConfig, grip_start: Isometry3<f64>) -> Self {
        Self {
            config: config.clone(),
            start: grip_start,
        }
    }

    /// The scenario's operator table.
    pub fn config(&self) -> &OperatorConfig {
        &self.config
    }

    /// The grip's pose at t = 0 (the reference of every hand offset).
    pub fn grip_start(&self) -> &Isometry3<f64> {
        &self.start
    }

    /// The hand at time `t_s` since the start of the run.
    pub fn at(&self, t_s: f64) -> HandState {
        let mut from = [0.0; 3];
        let mut begin = 0.0;
        let segments = &self.config.segments;
        // Non-empty by the scenario's check; an empty list holds the start.
        let mut current: Option<(&OperatorSegment, f64)> = None;
        for s in segments {
            let end = begin + s.duration_s;
            if t_s < end {
                let frac = ((t_s - begin) / s.duration_s).clamp(0.0, 1.0);
                current = Some((s, frac));
                break;
            }
            from = s.hand_offset_m;
            begin = end;
        }
        let (seg, offset) = match current {
            Some((s, frac)) => (
                Some(s),
                Vector3::from(from) + (Vector3::from(s.hand_offset_m) - Vector3::from(from)) * frac,
            ),
            None => (segments.last(), Vector3::from(from)),
        };
        let (grasp, switches) = seg.map_or((false, Switches::default()), |s| {
            (
                s.grasp,
                Switches {
                    deadman: s.deadman,
                    index: s.index,
                    reflect: s.reflect,
                },
            )
        });
        HandState {
            target_position: self.start.translation.vector + offset,
            target_orientation: self.start.rotation,
            grasp,
            switches,
        }
    }

    /// The wrench the hand `hand` applies to the grip at `grip` moving with
    /// `twist` (`[v; ω]`), World axes, about the grip point. Zero when the
    /// hand does not hold the grip.
    pub fn wrench_on_grip(
        &self,
        hand: &HandState,
        grip: &Isometry3<f64>,
        twist: &Vector6<f64>,
    ) -> Vector6<f64> {
        if !hand.grasp {
            return Vector6::zeros();
        }
        let c = &self.config;
        let dp = hand.target_position - grip.translation.vector;
        let dr = rotation_vector(&(hand.target_orientation * grip.rotation.inverse()));
        let f = dp * c.hand_stiffness_n_per_m - twist.fixed_rows::<3>(0) * c.hand_damping_ns_per_m;
        let m = dr * c.hand_rot_stiffness_nm_per_rad
            - twist.fixed_rows::<3>(3) * c.hand_rot_damping_nms_per_rad;
        Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z)
    }
}
