//! The force-reflection processor's law ([`ForceReflection`]), run once per
//! master state by `reflex-force-reflection`. Joint torques of the FreFlex,
//! World axes at the grip point, J the grip's 6×7 Jacobian:
//!
//! * task: τ_T = Jᵀ F_W, F_W = −[force_scale Rᵀ f_M; moment_scale Rᵀ m_M]
//!   (F_M: the wrench the slave exerts on the environment, CRF axes; the
//!   operator feels what the tool feels: pushing the slave down onto a surface
//!   pushes the hand up), each half clipped in magnitude, times the
//!   reflection scale. The scale ramps (over `reflect_ramp_s`) to 1 while the
//!   deadman and reflect are on, the system is engaged and the slave wrench is
//!   fresh, and to 0 otherwise; a stale wrench keeps its last good value while
//!   the scale ramps out;
//! * gravity: the arm's gravity model (the torque that holds the arm), when on;
//! * rate mode, deadman held: return-to-centre, a force of constant magnitude
//!   `rtc_force_n` toward the reference, blended linearly to 0 inside
//!   `rtc_radius_m`; walls, springs of `wall_stiffness_n_per_m` against the
//!   offset off the dominant axis of the grip's offset (master axes, with
//!   hysteresis), outside the rate deadband;
//! * damping, both modes: −D v and −D_r ω of the grip.
//!
//! On a system fault every term but gravity ramps out over `reflect_ramp_s`.
//! The total is limited per joint to `torque_rate_limit_nm_s`, whatever its
//! cause, so no input jump reaches the hand as a torque step.

use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use reflex_kinematics::ArmSpec;
use reflex_kinematics::dynamics::GravityModel;
use reflex_status::{FREFLEX_JOINTS, MasterTorqueStatus};

use super::{
    GripKinematics, Joints, MasterConfig, MasterMode, MasterSetupError, SupervisorState, approach,
    clip_norm, elapsed_s, gravity_model, rotate6,
};

/// Another axis becomes dominant only once its offset exceeds the current
/// dominant one's by this factor (no chatter between two near-equal axes).
pub const DOMINANT_AXIS_HYSTERESIS: f64 = 1.2;

/// The latest `slave/{slave}/wrench` sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlaveWrenchInput {
    /// F_M, `Wrench::crf`: force and moment the slave exerts on the
    /// environment, CRF axes, about the MRF origin, N and N·m.
    pub crf: Vector6<f64>,
    /// Its `header.stamp_ns`.
    pub stamp_ns: u64,
    /// The reader flagged it good (neither stale nor a sensor error).
    pub ok: bool,
}

/// Everything one step reads (from `master/{master}/state`, the latest slave
/// wrench and the system state).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReflectionInputs {
    /// The step's time, ns (`StepContext::now_ns`).
    pub now_ns: u64,
    /// Joint angles, rad.
    pub q: Joints,
    /// Joint rates, rad/s.
    pub qd: Joints,
    /// The reference grip pose in World.
    pub reference: Isometry3<f64>,
    /// Debounced deadman.
    pub deadman: bool,
    /// Debounced reflect switch.
    pub reflect: bool,
    /// The latest slave wrench, if any has arrived.
    pub wrench: Option<SlaveWrenchInput>,
    /// The system state.
    pub system: SupervisorState,
}

/// One step's result (`master/{master}/torque`): the total and every term,
/// joint space, N·m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReflectionOutputs {
    /// The total commanded joint torque, after the rate limit.
    pub tau: Joints,
    /// Task term Jᵀ F_W (times the reflection scale).
    pub task: Joints,
    /// Gravity compensation.
    pub gravity: Joints,
    /// Return-to-centre.
    pub return_to_centre: Joints,
    /// Axis-decoupling walls.
    pub walls: Joints,
    /// Damping.
    pub damping: Joints,
    /// The reflection ramp factor, 0..1.
    pub reflection_scale: f64,
    /// The reflected grip wrench F_W applied (after clipping and the scale),
    /// World axes at the grip, N and N·m.
    pub grip_wrench: Vector6<f64>,
    /// The dominant wall axis (master axes 0..3), if the walls are on.
    pub dominant_axis: Option<usize>,
    /// Bit set of [`MasterTorqueStatus`].
    pub status: u32,
}

/// The master state handed to [`ForceReflection::step`] was not finite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("master state not finite (joint angles, rates or reference pose)")]
pub struct NonFiniteState;

/// The force-reflection law for the FreFlex. `step` does no I/O and never
/// allocates.
#[derive(Clone, Debug)]
pub struct ForceReflection {
    config: MasterConfig,
    kinematics: GripKinematics,
    gravity: GravityModel<FREFLEX_JOINTS>,
    period_s: f64,
    /// CRF-axis vectors to World axes: R_WB Rᵀ.
    world_from_crf: UnitQuaternion<f64>,
    base_from_world: UnitQuaternion<f64>,
    last_now_ns: Option<u64>,
    /// The last fresh reflected wrench (clipped, before the scale), World axes.
    held_wrench: Option<Vector6<f64>>,
    scale: f64,
    /// 1 normally, ramps to 0 on a system fault (every term but gravity).
    assist: f64,
    dominant: Option<usize>,
    last: Option<ReflectionOutputs>,
}

impl ForceReflection {
    /// Builds the law for the FreFlex `arm` (chain, `grip_in_wrist`, link
    /// masses) at control period `period_s`.
    pub fn new(
        config: MasterConfig,
        arm: &ArmSpec,
        period_s: f64,
    ) -> Result<Self, MasterSetupError> {
        let gravity = gravity_model(arm, config.gravity_mass_scale)?;
        Self::with_gravity(config, arm, period_s, gravity)
    }

    /// As [`ForceReflection::new`] with a given gravity model.
    pub fn with_gravity(
        config: MasterConfig,
        arm: &ArmSpec,
        period_s: f64,
        gravity: GravityModel<FREFLEX_JOINTS>,
    ) -> Result<Self, MasterSetupError> {
        config.validate("master config")?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(MasterSetupError::Period(period_s));
        }
        let kinematics = GripKinematics::from_arm(arm)?;
        let world_from_base = *kinematics.world_from_base();
        Ok(Self {
            world_from_crf: world_from_base * config.command_rotation.inverse(),
            base_from_world: world_from_base.inverse(),
            config,
            kinematics,
            gravity,
            period_s,
            last_now_ns: None,
            held_wrench: None,
            scale: 0.0,
            assist: 1.0,
            dominant: None,
            last: None,
        })
    }

    /// The validated settings this law was built with.
    pub fn config(&self) -> &MasterConfig {
        &self.config
    }

    /// The grip kinematics (FK + Jacobian of the grip in World).
    pub fn kinematics(&self) -> &GripKinematics {
        &self.kinematics
    }

    /// The reflected grip wrench for the slave wrench F_M (CRF), before
    /// clipping and the scale: −[force_scale Rᵀ f; moment_scale Rᵀ m] in World axes.
    pub fn reflected(&self, crf: &Vector6<f64>) -> Vector6<f64> {
        let c = &self.config;
        let scaled = Vector6::new(
            crf[0] * c.force_scale,
            crf[1] * c.force_scale,
            crf[2] * c.force_scale,
            crf[3] * c.moment_scale,
            crf[4] * c.moment_scale,
            crf[5] * c.moment_scale,
        );
        -rotate6(&self.world_from_crf, &scaled)
    }

    /// One step. A non-finite joint state or reference computes nothing:
    /// the caller publishes nothing, so master-rt's stale-command fallback
    /// (gravity-only, computed there) takes over.
    pub fn step(&mut self, input: &ReflectionInputs) -> Result<ReflectionOutputs, NonFiniteState> {
        let c = self.config;
        let now = input.now_ns;
        let dt = elapsed_s(self.last_now_ns, now, self.period_s);
        self.last_now_ns = Some(now);
        let mut status = MasterTorqueStatus::empty();

        let finite = input.q.iter().chain(input.qd.iter()).all(|v| v.is_finite())
            && input
                .reference
                .translation
                .vector
                .iter()
                .all(|v| v.is_finite());
        if !finite {
            return Err(NonFiniteState);
        }
        let (grip, j) = self.kinematics.grip(&input.q);
        let v = j * input.qd;

        let gravity = if c.gravity_compensation {
            self.gravity.compensation(&input.q)
        } else {
            Joints::zeros()
        };

        // Task: the last fresh wrench, ramped.
        let fresh = input.wrench.filter(|w| {
            let age_s = now.saturating_sub(w.stamp_ns) as f64 * 1e-9;
            w.ok && age_s <= c.wrench_stale_s && w.crf.iter().all(|x| x.is_finite())
        });
        if let Some(w) = fresh {
            let f = self.reflected(&w.crf);
            let (force, cf) = clip_norm(f.fixed_rows::<3>(0).into_owned(), c.grip_force_max_n);
            let (moment, cm) = clip_norm(f.fixed_rows::<3>(3).into_owned(), c.grip_moment_max_nm);
            if cf || cm {
                status |= MasterTorqueStatus::LIMITED;
            }
            self.held_wrench = Some(Vector6::new(
                force.x, force.y, force.z, moment.x, moment.y, moment.z,
            ));
        } else {
            status |= MasterTorqueStatus::STALE_INPUT;
        }
        let fault = input.system.fault();
        if fault {
            status |= MasterTorqueStatus::FAULT_HOLD;
        }
        let on = input.deadman && input.reflect && input.system.engaged() && fresh.is_some();
        let ramp_step = dt / c.reflect_ramp_s;
        self.scale = approach(self.scale, if on { 1.0 } else { 0.0 }, ramp_step);
        self.assist = approach(self.assist, if fault { 0.0 } else { 1.0 }, ramp_step);
        let grip_wrench = self.held_wrench.unwrap_or_else(Vector6::zeros) * self.scale;
        let task = j.tr_mul(&grip_wrench);

        // Rate-mode assists: return-to-centre and walls (translation).
        let mut rtc_force = Vector3::zeros();
        let mut wall_force = Vector3::zeros();
        if c.mode == MasterMode::Rate && input.deadman {
            let d = grip.translation.vector - input.reference.translation.vector;
            let n = d.norm();
            if c.rtc_force_n > 0.0 && n > 0.0 {
                rtc_force = -d * (c.rtc_force_n * (n / c.rtc_radius_m).min(1.0) / n);
            }
            let d_base = self.base_from_world * d;
            if c.wall_stiffness_n_per_m > 0.0 && n > c.rate_deadband_m {
                let axis = self.dominant_axis(&d_base);
                let mut off = d_base;
                off[axis] = 0.0;
                wall_force = self.base_from_world.inverse() * (-c.wall_stiffness_n_per_m * off);
            } else {
                self.dominant = None;
            }
        } else {
            self.dominant = None;
        }
        let lin = j.fixed_rows::<3>(0);
        let return_to_centre = lin.tr_mul(&rtc_force) * self.assist;
        let walls = lin.tr_mul(&wall_force) * self.assist;
        let damp_wrench = Vector6::new(
            -c.damping_ns_per_m * v[0],
            -c.damping_ns_per_m * v[1],
            -c.damping_ns_per_m * v[2],
            -c.damping_nms_per_rad * v[3],
            -c.damping_nms_per_rad * v[4],
            -c.damping_nms_per_rad * v[5],
        );
        let damping = j.tr_mul(&damp_wrench) * self.assist;

        let desired = gravity + task + return_to_centre + walls + damping;
        // The first step starts from gravity alone: what master-rt applies
        // before any torque command has arrived.
        let previous = self.last.map_or(gravity, |l| l.tau);
        let mut tau = desired;
        for i in 0..FREFLEX_JOINTS {
            let max = c.torque_rate_limit_nm_s[i] * dt;
            let change = desired[i] - previous[i];
            if change.abs() > max {
                tau[i] = previous[i] + change.clamp(-max, max);
                status |= MasterTorqueStatus::LIMITED;
            }
        }
        let out = ReflectionOutputs {
            tau,
            task,
            gravity,
            return_to_centre,
            walls,
            damping,
            reflection_scale: self.scale,
            grip_wrench,
            dominant_axis: self.dominant,
            status: status.bits(),
        };
        self.last = Some(out);
        Ok(out)
    }

    /// The dominant axis of the offset `d` (master axes), with hysteresis.
    fn dominant_axis(&mut self, d: &Vector3<f64>) -> usize {
        let largest = d.iamax();
        let axis = match self.dominant {
            Some(current) if d[largest].abs() <= DOMINANT_AXIS_HYSTERESIS * d[current].abs() => {
                current
            }
            _ => largest,
        };
        self.dominant = Some(axis);
        axis
    }
}
