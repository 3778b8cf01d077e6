//! The Merlin's six joints: rigid-body joint dynamics with friction, torque
//! limits and hard stops, and the six PID position loops of the servo CPU.
//!
//! Each joint is `I q̈ = τ_motor + τ_ext − b q̇ − τ_c tanh(q̇ / v_s)`, with
//! τ_ext = J_MRFᵀ F_contact supplied by the caller. Integration is
//! semi-implicit Euler (velocity first, then position) with the friction
//! linearised implicitly, so that the steep Coulomb slope near zero velocity
//! never destabilises it however small `v_s` is.

use reflex_kinematics::JointLimit;

use reflex_scenario::world::{JointsConfig, ServoConfig};
use reflex_status::MERLIN_JOINTS;

/// True state of the six joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmDynamics {
    params: JointsConfig,
    limits: [JointLimit; MERLIN_JOINTS],
    /// Joint angles, rad.
    pub q: [f64; MERLIN_JOINTS],
    /// Joint rates, rad/s.
    pub qd: [f64; MERLIN_JOINTS],
}

impl ArmDynamics {
    /// Joints at rest at `q0` (clamped into the hard stops `limits`).
    pub fn new(
        params: JointsConfig,
        limits: [JointLimit; MERLIN_JOINTS],
        q0: [f64; MERLIN_JOINTS],
    ) -> Self {
        Self {
            params,
            limits,
            q: std::array::from_fn(|j| limits[j].clamp(q0[j])),
            qd: [0.0; MERLIN_JOINTS],
        }
    }

    /// The joint parameters.
    pub fn params(&self) -> &JointsConfig {
        &self.params
    }

    /// The hard stops.
    pub fn limits(&self) -> &[JointLimit; MERLIN_JOINTS] {
        &self.limits
    }

    /// Friction torque at rate `v` of joint `j` and its slope d/dv (≤ 0).
    fn friction(&self, j: usize, v: f64) -> (f64, f64) {
        let b = self.params.viscous_nms_per_rad[j];
        let tc = self.params.coulomb_nm[j];
        let vs = self.params.coulomb_smoothing_rad_s;
        let t = (v / vs).tanh();
        (-b * v - tc * t, -b - tc / vs * (1.0 - t * t))
    }

    /// Advances by `h` seconds under motor torques `tau_motor` (clamped here to
    /// the torque limits as well, so no caller can exceed them) and external
    /// joint torques `tau_ext`. Joints reaching a hard stop stop there
    /// (inelastic).
    pub fn integrate(
        &mut self,
        tau_motor: &[f64; MERLIN_JOINTS],
        tau_ext: &[f64; MERLIN_JOINTS],
        h: f64,
    ) {
        for j in 0..MERLIN_JOINTS {
            let limit = self.params.torque_limit_nm[j];
            let tau = tau_motor[j].clamp(-limit, limit) + tau_ext[j];
            let inertia = self.params.inertia_kg_m2[j];
            let v = self.qd[j];
            let (f, df) = self.friction(j, v);
            // One Newton step of the implicit friction update: denominator ≥ 1.
            let v_new = v + h / inertia * (tau + f) / (1.0 - h / inertia * df);
            let mut q_new = self.q[j] + h * v_new;
            let mut v_out = v_new;
            let lim = self.limits[j];
            if q_new > lim.max {
                q_new = lim.max;
                v_out = v_out.min(0.0);
            } else if q_new < lim.min {
                q_new = lim.min;
                v_out = v_out.max(0.0);
            }
            self.q[j] = q_new;
            self.qd[j] = v_out;
        }
    }
}

/// The six PID position loops of the servo CPU, run once per servo period on
/// encoder readings:
///
/// τ = Kp·e + I + Kd·(q̇_ref − q̇_est), e = q_ref − q_meas, I = ∫Ki·e dt,
///
/// where q_meas comes from the encoder counts, q̇_est is their difference
/// over one period through a first-order low-pass, and q̇_ref is the slope of
/// the servo's target interpolation (0 for a held or stepped target). Output
/// is clamped to the torque limit. Anti-windup: the integral is clamped to
/// ± `integral_limit_nm` and does not integrate further into a saturated
/// output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointServos {
    kp: [f64; MERLIN_JOINTS],
    ki: [f64; MERLIN_JOINTS],
    kd: [f64; MERLIN_JOINTS],
    integral_limit: [f64; MERLIN_JOINTS],
    torque_limit: [f64; MERLIN_JOINTS],
    period_s: f64,
    filter_alpha: f64,
    integral: [f64; MERLIN_JOINTS],
    velocity: [f64; MERLIN_JOINTS],
    last_q_meas: Option<[f64; MERLIN_JOINTS]>,
    torque: [f64; MERLIN_JOINTS],
    saturated: [bool; MERLIN_JOINTS],
}

impl JointServos {
    /// Loops with the gains of `servo` and the torque limits of `joints`.
    pub fn new(servo: &ServoConfig, joints: &JointsConfig) -> Self {
        let period_s = servo.period_s();
        let wc = std::f64::consts::TAU * servo.velocity_filter_hz;
        Self {
            kp: servo.kp_nm_per_rad,
            ki: servo.ki_nm_per_rad_s,
            kd: servo.kd_nms_per_rad,
            integral_limit: servo.integral_limit_nm,
            torque_limit: joints.torque_limit_nm,
            period_s,
            filter_alpha: 1.0 - (-wc * period_s).exp(),
            integral: [0.0; MERLIN_JOINTS],
            velocity: [0.0; MERLIN_JOINTS],
            last_q_meas: None,
            torque: [0.0; MERLIN_JOINTS],
            saturated: [false; MERLIN_JOINTS],
        }
    }

    /// One servo period: measured angles (from the encoders), reference angles
    /// and their rates → motor torques (within the limits).
    pub fn update(
        &mut self,
        q_meas: &[f64; MERLIN_JOINTS],
        q_ref: &[f64; MERLIN_JOINTS],
        qd_ref: &[f64; MERLIN_JOINTS],
    ) -> [f64; MERLIN_JOINTS] {
        for j in 0..MERLIN_JOINTS {
            let raw_rate = match self.last_q_meas {
                Some(last) => (q_meas[j] - last[j]) / self.period_s,
                None => 0.0,
            };
            self.velocity[j] += self.filter_alpha * (raw_rate - self.velocity[j]);
            let e = q_ref[j] - q_meas[j];
            let pd = self.kp[j] * e + self.kd[j] * (qd_ref[j] - self.velocity[j]);
            let limit = self.torque_limit[j];
            // Conditional integration: not further into a saturated output.
            let pushing_out = self.saturated[j] && (e * self.torque[j]) > 0.0;
            if !pushing_out {
                let il = self.integral_limit[j];
                self.integral[j] =
                    (self.integral[j] + self.ki[j] * e * self.period_s).clamp(-il, il);
            }
            let unclamped = pd + self.integral[j];
            self.torque[j] = unclamped.clamp(-limit, limit);
            self.saturated[j] = unclamped.abs() > limit;
        }
        self.last_q_meas = Some(*q_meas);
        self.torque
    }

    /// The torques of the last update, N·m.
    pub fn torque(&self) -> &[f64; MERLIN_JOINTS] {
        &self.torque
    }

    /// The integral terms, N·m.
    pub fn integral(&self) -> &[f64; MERLIN_JOINTS] {
        &self.integral
    }

    /// The filtered velocity estimate, rad/s.
    pub fn velocity_estimate(&self) -> &[f64; MERLIN_JOINTS] {
        &self.velocity
    }

    /// Which outputs were clamped at the last update.
    pub fn saturated(&self) -> &[bool; MERLIN_JOINTS] {
        &self.saturated
    }
}
