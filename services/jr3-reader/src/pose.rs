//! Where the reader gets ᶜT_M (MRF in CRF), needed for the CRF wrench and
//! the direction of the payload's weight.
//!
//! In order of preference:
//! 1. `slave/<slave>/state` (merlin-link's measured MRF pose in CRF), latest
//!    value, if it is at most [`PoseSource::max_age_ticks`] older than the raw
//!    sample and finite (a non-unit quaternion falls back to the FK of its `q`);
//! 2. FK of the initial joint angles (the scenario's
//!    `world.merlin.initial_q_deg`): before the first state arrives (taring
//!    at start-up) or while the link is silent.
//!
//! Never `sim/*`: a device service runs the same on real hardware, where the
//! simulator does not exist.
//!
//! The arm moves little in the few ticks between a state and the sample
//! (in lockstep the state of an earlier link step is used, since
//! merlin-link itself waits for this tick's wrench), so the error is
//! second order in the tool's angular rate × lag.

use nalgebra::{Isometry3, IsometryMatrix3, Quaternion, SVector, Translation3, UnitQuaternion};
use reflex_config::ConfigError;
use reflex_kinematics::{ArmSpec, PreparedChain};
use reflex_msgs::{Pose, SlaveState};

/// Which input gave the pose of a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseOrigin {
    /// A fresh `slave/<slave>/state`.
    SlaveState,
    /// The initial pose (no fresh state).
    Initial,
}

/// FK of the Merlin to ᶜT_M, and the choice among the inputs.
#[derive(Debug, Clone)]
pub struct PoseSource {
    chain: PreparedChain<6>,
    mrf_in_wrist: IsometryMatrix3<f64>,
    crf_from_0: Isometry3<f64>,
    initial: Isometry3<f64>,
    /// A state older than this many ticks (vs the raw sample) is not used.
    pub max_age_ticks: u64,
}

fn pose_is_usable(p: &Pose) -> Option<Isometry3<f64>> {
    let o = p.orientation;
    let finite = p.position.iter().chain(o.iter()).all(|v| v.is_finite());
    let norm = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3]).sqrt();
    if !finite || (norm - 1.0).abs() > 1e-6 {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(p.position[0], p.position[1], p.position[2]),
        UnitQuaternion::new_unchecked(Quaternion::new(o[3], o[0], o[1], o[2])),
    ))
}

impl PoseSource {
    /// From the Merlin arm file and the initial joint angles (rad).
    /// An arm file that lacks what the reader needs is a [`ConfigError`] of
    /// that file.
    pub fn new(
        arm: &ArmSpec,
        initial_q: [f64; 6],
        max_age_ticks: u64,
    ) -> Result<Self, ConfigError> {
        let e = |key: &str, message: &str| ConfigError::new(&arm.origin, key, message);
        let chain = arm
            .chain
            .as_six()
            .ok_or_else(|| e("joints", "the JR3 reader needs the 6-joint Merlin"))?
            .prepared();
        let mrf = arm
            .frames
            .mrf_in_wrist
            .ok_or_else(|| e("frames.mrf_in_wrist", "missing; needed for ᶜT_M"))?;
        let crf_from_0 = arm
            .frames
            .frame0_in_crf()
            .ok_or_else(|| e("frames.crf_in_world", "missing; needed for ᶜT_M"))?;
        let mut source = Self {
            chain,
            mrf_in_wrist: IsometryMatrix3::from_parts(
                mrf.translation,
                mrf.rotation.to_rotation_matrix(),
            ),
            crf_from_0,
            initial: Isometry3::identity(),
            max_age_ticks,
        };
        if !initial_q.iter().all(|v| v.is_finite()) {
            return Err(e("initial_q", "initial joint angles must be finite"));
        }
        source.initial = source.fk(&initial_q);
        Ok(source)
    }

    /// ᶜT_M at joint angles `q` (rad).
    pub fn fk(&self, q: &[f64; 6]) -> Isometry3<f64> {
        let q = SVector::<f64, 6>::from(*q);
        self.crf_from_0 * self.chain.fk_and_jacobian_of(&q, &self.mrf_in_wrist).pose()
    }

    /// The pose at start (before any input).
    pub fn initial(&self) -> &Isometry3<f64> {
        &self.initial
    }

    fn fresh(&self, input_tick: u64, sample_tick: u64) -> bool {
        sample_tick.saturating_sub(input_tick) <= self.max_age_ticks
    }

    /// ᶜT_M for a raw sample of `tick`, given the latest slave state.
    pub fn select(&self, tick: u64, state: Option<&SlaveState>) -> (Isometry3<f64>, PoseOrigin) {
        if let Some(s) = state.filter(|s| self.fresh(s.header.tick, tick)) {
            if let Some(p) = pose_is_usable(&s.mrf_pose) {
                return (p, PoseOrigin::SlaveState);
            }
            if s.q.iter().all(|v| v.is_finite()) {
                return (self.fk(&s.q), PoseOrigin::SlaveState);
            }
        }
        (self.initial, PoseOrigin::Initial)
    }
}
