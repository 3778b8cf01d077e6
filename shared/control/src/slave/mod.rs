//! The slave Cartesian controller of paper Fig. 7 (docs/architecture.md §5–§6): the pure
//! control law `reflex-merlin-link` runs once per link cycle.
//!
//! Every path is a Cartesian rate of the MRF relative to the CRF, in CRF
//! coordinates, weighted per axis by a diagonal gain and behind a switch:
//! * operator rate (rate mode): Ẋ_R = K_R · Ẋ_HC;
//! * pose (pose mode): Ẋ_P = K_P · [p_cmd − p_act; rotvec(R_cmd R_actᵀ)],
//!   the actual pose ᶜ_M T from FK of the measured joint angles;
//! * wrench: Ẋ_F = K_F · (F_C − F_M), F_M the wrench the slave exerts on the
//!   environment (CRF axes, about the MRF origin).
//!
//! Their sum is resolved to joint rates through [`ResolvedRate`] with the
//! Jacobian of the MRF origin in CRF axes, speed-scaled, acceleration-limited,
//! kept inside the joint limits minus a margin and integrated to commanded
//! angles. Rate control plus force accommodation on the same axes is the
//! NTRFC: in free motion F_M = 0 and the arm moves at K_R Ẋ_HC; in steady
//! contact the sum is zero, so F_M = K_F⁻¹ K_R Ẋ_HC whatever the stiffness
//! of what is touched. Nothing here knows whether the arm is in contact.
//! Hybrid position/force control is zeros in K_R/K_P on the force axes and in
//! K_F on the motion axes.
//!
//! Safety (docs/architecture.md §6): the arm decelerates within the acceleration limits and
//! then holds its commanded angles exactly while the deadman is released, the
//! command is invalid or stale, the wrench is stale (when the wrench path is
//! on), the system reports a fault, or this controller has latched one (a
//! non-finite input or a failed solve). Motion resumes only on engage: deadman
//! pressed, inputs good, and the operator paths asking for nearly zero rate;
//! after a fault the deadman must also have been released since.

mod io;

use nalgebra::{Isometry3, Vector6};
use reflex_kinematics::{ArmSpec, ToolInFixedFrame, pose_difference};

use crate::resolved_rate::{ResolvedRate, SolvePath};
use crate::slave_config::SlaveConfig;

pub use io::{
    EngageLimits, NonFiniteInput, OperatorCommand, QUATERNION_NORM_TOLERANCE, REPORTED_COND_MAX,
    SlaveFault, SlaveInputs, SlaveOutputs, SlaveSetupError, status,
};
use io::{non_finite_input, unit_quaternion};

/// A joint this close (rad) to its limit − margin counts as at the limit.
const AT_LIMIT_TOLERANCE: f64 = 1e-9;

/// The Fig. 7 slave controller for a 6-joint arm (the Merlin). `step` does
/// no I/O and never allocates.
#[derive(Clone, Debug)]
pub struct SlaveController {
    config: SlaveConfig,
    engage: EngageLimits,
    solver: ResolvedRate<6>,
    /// The MRF on the arm's chain, seen from the CRF.
    mrf: ToolInFixedFrame<6>,
    /// Joint limits with the margin applied.
    lower: [f64; 6],
    upper: [f64; 6],
    dt: f64,
    q_cmd: Vector6<f64>,
    qd_cmd: Vector6<f64>,
    engaged: bool,
    /// Set by a fault, cleared by a deadman release after it: engage needs
    /// a fresh press.
    await_release: bool,
    fault: Option<SlaveFault>,
    last_pose: Isometry3<f64>,
}

impl SlaveController {
    /// Builds the controller for `arm` (its chain, limits, `mrf_in_wrist`
    /// and `crf_in_world`), link period `dt` (s), starting from the measured
    /// angles `q_initial` (commanded = measured, at rest, not engaged).
    pub fn new(
        config: SlaveConfig,
        arm: &ArmSpec,
        dt: f64,
        q_initial: Vector6<f64>,
    ) -> Result<Self, SlaveSetupError> {
        config.validate("slave config")?;
        let solver = ResolvedRate::new(config.resolved_rate_config())?;
        let chain = arm
            .chain
            .as_six()
            .ok_or_else(|| SlaveSetupError::NotSixJoints {
                origin: arm.origin.clone(),
                dof: arm.dof(),
            })?;
        let missing = |frame| SlaveSetupError::MissingFrame {
            origin: arm.origin.clone(),
            frame,
        };
        let mrf = arm
            .frames
            .mrf_in_wrist
            .ok_or_else(|| missing("mrf_in_wrist"))?;
        let crf_from_0 = arm
            .frames
            .frame0_in_crf()
            .ok_or_else(|| missing("crf_in_world"))?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SlaveSetupError::Period(dt));
        }
        let mut lower = [0.0; 6];
        let mut upper = [0.0; 6];
        for (i, limit) in chain.limits.iter().enumerate() {
            lower[i] = limit.min + config.joint_margin;
            upper[i] = limit.max - config.joint_margin;
            if lower[i] >= upper[i] {
                return Err(SlaveSetupError::Margin {
                    joint: i,
                    margin: config.joint_margin,
                    min: limit.min,
                    max: limit.max,
                });
            }
        }
        let mut controller = Self {
            config,
            engage: EngageLimits::DEFAULT,
            solver,
            mrf: ToolInFixedFrame::new(chain, &mrf, &crf_from_0),
            lower,
            upper,
            dt,
            q_cmd: q_initial,
            qd_cmd: Vector6::zeros(),
            engaged: false,
            await_release: false,
            fault: None,
            last_pose: Isometry3::identity(),
        };
        controller.reset(q_initial)?;
        Ok(controller)
    }

    /// Restarts from measured angles `q` (e.g. after the link reconnects):
    /// commanded = `q`, at rest, not engaged. A latched fault stays.
    pub fn reset(&mut self, q: Vector6<f64>) -> Result<(), SlaveSetupError> {
        if let Some((joint, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SlaveSetupError::InitialAngles { joint, value });
        }
        self.q_cmd = q;
        self.qd_cmd = Vector6::zeros();
        self.engaged = false;
        self.last_pose = self.mrf_pose(&q).0;
        Ok(())
    }

    /// Clears a latched fault (on `reflex reset`). Motion still needs a
    /// deadman release and a fresh press with near-zero rate.
    pub fn clear_fault(&mut self) {
        self.fault = None;
    }

    /// The validated settings this controller was built with.
    pub fn config(&self) -> &SlaveConfig {
        &self.config
    }

    /// Sets the engage thresholds (the system config's `[safety]`); until
    /// then [`EngageLimits::DEFAULT`] applies. Non-finite or negative values
    /// are refused and the thresholds stay as they were.
    pub fn set_engage_limits(&mut self, limits: EngageLimits) -> Result<(), SlaveSetupError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(limits.max_linear_rate) && ok(limits.max_angular_rate)) {
            return Err(SlaveSetupError::EngageLimits(limits));
        }
        self.engage = limits;
        Ok(())
    }

    /// The engage thresholds in force.
    pub fn engage_limits(&self) -> EngageLimits {
        self.engage
    }

    /// Link period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Commanded joint angles after the last step, rad.
    pub fn q_cmd(&self) -> &Vector6<f64> {
        &self.q_cmd
    }

    /// Commanded joint rates after the last step, rad/s.
    pub fn qd_cmd(&self) -> &Vector6<f64> {
        &self.qd_cmd
    }

    /// Moving on command (engaged and no hold condition at the last step).
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// The latched fault, if any; cleared only by [`Self::clear_fault`].
    pub fn fault(&self) -> Option<SlaveFault> {
        self.fault
    }

    /// The bounds commanded angles stay within: limits ∓ margin, rad.
    pub fn joint_bounds(&self) -> ([f64; 6], [f64; 6]) {
        (self.lower, self.upper)
    }

    /// MRF pose in CRF and the Jacobian of the MRF origin in CRF axes,
    /// ᶜJ = diag(ᶜ₀R, ᶜ₀R) ⁰J (the CRF is fixed relative to frame 0, so the
    /// point's velocity needs no shift).
    pub fn mrf_pose(&self, q: &Vector6<f64>) -> (Isometry3<f64>, nalgebra::Matrix6<f64>) {
        self.mrf.pose_and_jacobian(q)
    }

    /// One link cycle.
    pub fn step(&mut self, input: &SlaveInputs) -> SlaveOutputs {
        let mut status = 0u32;
        let mut out = SlaveOutputs {
            q_cmd: self.q_cmd,
            qd_cmd: self.qd_cmd,
            mrf_pose: self.last_pose,
            xdot_rate: Vector6::zeros(),
            xdot_pose: Vector6::zeros(),
            xdot_force: Vector6::zeros(),
            xdot_total: Vector6::zeros(),
            condition_number: 0.0,
            damping: 0.0,
            speed_scale: 0.0,
            solver: None,
            status: 0,
            fault: None,
        };

        let finite = match non_finite_input(input) {
            Some(which) => {
                self.latch(SlaveFault::NonFinite(which));
                false
            }
            None => true,
        };

        let mut command_ok = input.command_valid;
        let mut operator_rate = Vector6::zeros();
        let mut solved_qdot = Vector6::zeros();
        let mut solved = false;
        if finite {
            let (pose, jacobian) = self.mrf_pose(&input.q);
            self.last_pose = pose;
            out.mrf_pose = pose;
            let c = &self.config;
            match input.command {
                OperatorCommand::Rate(twist) => {
                    if c.rate_path {
                        out.xdot_rate = c.k_rate.component_mul(&twist);
                    }
                }
                OperatorCommand::Pose {
                    position,
                    orientation,
                } => match unit_quaternion(&orientation) {
                    Some(rotation) => {
                        if c.pose_path {
                            let target = Isometry3::from_parts(position.into(), rotation);
                            out.xdot_pose =
                                c.k_pose.component_mul(&pose_difference(&target, &pose));
                        }
                    }
                    None => command_ok = false,
                },
            }
            if c.force_path {
                out.xdot_force = c.k_force.component_mul(&(c.wrench_cmd - input.wrench));
            }
            operator_rate = out.xdot_rate + out.xdot_pose;
            out.xdot_total = operator_rate + out.xdot_force;

            match self.solver.solve(&jacobian, &out.xdot_total) {
                Ok(sol) => {
                    out.condition_number = sol.cond.min(REPORTED_COND_MAX);
                    out.damping = sol.damping;
                    out.speed_scale = sol.scale;
                    out.solver = Some(sol.path);
                    if sol.path == SolvePath::Damped {
                        status |= status::SINGULAR_DAMPED;
                    }
                    if sol.rate_limit_scale < 1.0 {
                        status |= status::RATE_LIMITED;
                    }
                    solved_qdot = sol.scaled_qdot();
                    solved = true;
                }
                Err(e) => self.latch(SlaveFault::Solver(e)),
            }
        }

        // Hold conditions.
        let stale = finite
            && (input.command_age_s > self.config.command_stale_s
                || (self.config.force_path && input.wrench_age_s > self.config.wrench_stale_s));
        let faulted = self.fault.is_some() || input.system_fault;
        if stale {
            status |= status::STALE_INPUT;
        }
        if !command_ok {
            status |= status::INVALID_COMMAND;
        }
        if !input.deadman {
            status |= status::DEADMAN_RELEASED;
        }
        if faulted {
            status |= status::FAULT;
            self.await_release = true;
        } else if !input.deadman {
            self.await_release = false;
        }
        let hold = !input.deadman || !command_ok || stale || faulted || !solved;
        if hold {
            self.engaged = false;
        } else if !self.engaged {
            let near_zero = operator_rate.fixed_rows::<3>(0).norm() <= self.engage.max_linear_rate
                && operator_rate.fixed_rows::<3>(3).norm() <= self.engage.max_angular_rate;
            if near_zero && !self.await_release {
                self.engaged = true;
            } else {
                status |= status::AWAITING_ENGAGE;
            }
        }
        if !self.engaged {
            status |= status::HOLDING;
        }
        let desired = if self.engaged {
            solved_qdot
        } else {
            Vector6::zeros()
        };

        let qd = self.limit_rates(&desired, &mut status);
        self.integrate(qd, &mut status);
        out.q_cmd = self.q_cmd;
        out.qd_cmd = self.qd_cmd;
        out.status = status;
        out.fault = self.fault;
        out
    }

    fn latch(&mut self, fault: SlaveFault) {
        // The first fault is kept: it is the cause, later ones its echoes.
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
    }

    /// Acceleration, then velocity limits: the change from the last rate is
    /// scaled uniformly so that no joint exceeds its acceleration limit (the
    /// joint-space direction of the change, hence roughly the Cartesian one,
    /// is kept; a hold decelerates along the path it was on).
    fn limit_rates(&self, desired: &Vector6<f64>, status_bits: &mut u32) -> Vector6<f64> {
        let change = desired - self.qd_cmd;
        let mut fraction = 1.0f64;
        for i in 0..6 {
            let max_change = self.config.joint_accel_limits[i] * self.dt;
            let magnitude = change[i].abs();
            if magnitude > max_change {
                fraction = fraction.min(max_change / magnitude);
            }
        }
        if fraction < 1.0 {
            *status_bits |= status::ACCEL_LIMITED;
        }
        let mut qd = self.qd_cmd + change * fraction;
        for i in 0..6 {
            // Both ends are within the rate limits, so is their blend; the
            // clamp only guards against rounding.
            let limit = self.config.joint_rate_limits[i];
            qd[i] = qd[i].clamp(-limit, limit);
        }
        qd
    }

    /// Position limits, then q_cmd += q̇ dt. Toward a bound a joint's rate is
    /// capped by the braking curve √(2 a d) and by d/dt (d: distance left),
    /// so it stops at the bound, never beyond; away from it, it moves freely.
    fn integrate(&mut self, mut qd: Vector6<f64>, status_bits: &mut u32) {
        let dt = self.dt;
        for i in 0..6 {
            let q = self.q_cmd[i];
            let accel = self.config.joint_accel_limits[i];
            let (room, sign) = if qd[i] > 0.0 {
                ((self.upper[i] - q).max(0.0), 1.0)
            } else if qd[i] < 0.0 {
                ((q - self.lower[i]).max(0.0), -1.0)
            } else {
                (f64::INFINITY, 0.0)
            };
            if sign != 0.0 {
                let cap = (2.0 * accel * room).sqrt().min(room / dt);
                if qd[i].abs() > cap {
                    qd[i] = sign * cap;
                    *status_bits |= status::JOINT_LIMIT;
                }
            }
            let mut next = q + qd[i] * dt;
            // Rounding of q + (room/dt)·dt must not step past the bound; a
            // joint already outside (start-up) is not pulled in by a jump.
            if qd[i] > 0.0 {
                next = next.min(self.upper[i].max(q));
            } else if qd[i] < 0.0 {
                next = next.max(self.lower[i].min(q));
            }
            self.q_cmd[i] = next;
            if next >= self.upper[i] - AT_LIMIT_TOLERANCE
                || next <= self.lower[i] + AT_LIMIT_TOLERANCE
            {
                *status_bits |= status::at_limit(i);
            }
        }
        self.qd_cmd = qd;
    }
}
