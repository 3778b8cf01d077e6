//! The master site as one deterministic, I/O-free step: the FreFlex
//! exoskeleton ([`arm`]), its amplifiers and pots, and the operator holding
//! its grip ([`operator`]).
//!
//! [`FreflexWorld::step`] advances one system tick. The motor torques of the
//! latest [`FreflexWorld::command`] pass the amplifiers (per-motor
//! saturation, the watchdog, the enable line), reach the joints through the
//! cable transmission (τ_joint = C⁻ᵀ τ_motor, the arm file's τ_motor =
//! Cᵀ τ_joint inverted), and are held over the tick; the hand's wrench acts
//! through the grip's Jacobian (τ_hand = J_gripᵀ F_on_grip). The outputs are
//! what the I/O board reads (quantised motor pots, the three switches) and
//! the truth (joint state, the wrench the grip applies to the hand).
//! Nothing is allocated per step.

pub mod arm;
pub mod operator;

use nalgebra::Vector6;
use reflex_config::ConfigError;
use reflex_kinematics::ArmSpec;
use reflex_scenario::{FreflexWorldConfig, OperatorConfig};

pub use arm::{FreflexArm, FreflexParams, GripState, N, Vector7};
pub use operator::{HandState, OperatorModel, Switches};

/// The FreFlex's motor amplifiers: they saturate each motor torque at its
/// limit, output nothing while disabled, and zero every output when no
/// command arrived for longer than the watchdog bound (the hardware's last
/// resort when master-rt itself is gone).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Amplifiers {
    limit_nm: [f64; N],
    watchdog_ns: u64,
    torque: [f64; N],
    enable: bool,
    last_command_ns: Option<u64>,
    trips: u64,
    tripped: bool,
}

impl Amplifiers {
    /// Amplifiers saturating at `limit_nm` (motor side, N·m) with a watchdog
    /// of `watchdog_ns`.
    pub fn new(limit_nm: [f64; N], watchdog_ns: u64) -> Self {
        Self {
            limit_nm,
            watchdog_ns,
            torque: [0.0; N],
            enable: false,
            last_command_ns: None,
            trips: 0,
            tripped: false,
        }
    }

    /// A command arrives at `now_ns`: `torque` (N·m per motor) and the
    /// enable line. A non-finite torque is taken as zero (the DAC cannot
    /// output it).
    pub fn command(&mut self, torque: &[f64; N], enable: bool, now_ns: u64) {
        for (j, t) in torque.iter().enumerate() {
            let l = self.limit_nm[j];
            self.torque[j] = if t.is_finite() { t.clamp(-l, l) } else { 0.0 };
        }
        self.enable = enable;
        self.last_command_ns = Some(now_ns);
        self.tripped = false;
    }

    /// No command newer than the bound at `now_ns` (also before the first).
    pub fn timed_out(&self, now_ns: u64) -> bool {
        self.last_command_ns
            .is_none_or(|t| now_ns.saturating_sub(t) > self.watchdog_ns)
    }

    /// The motor torques output at `now_ns`, N·m; records a watchdog trip.
    pub fn output(&mut self, now_ns: u64) -> [f64; N] {
        if self.timed_out(now_ns) {
            if !self.tripped && self.last_command_ns.is_some() {
                self.trips += 1;
            }
            self.tripped = true;
            return [0.0; N];
        }
        if self.enable { self.torque } else { [0.0; N] }
    }

    /// The watchdog bound, ns.
    pub fn watchdog_ns(&self) -> u64 {
        self.watchdog_ns
    }

    /// Times the watchdog zeroed the outputs after commands stopped.
    pub fn trips(&self) -> u64 {
        self.trips
    }
}

/// One pot reading of `angle` (rad) at resolution `step` (rad): the nearest
/// step. The pots' 340° range is assumed to cover each motor's travel; only
/// their resolution is modelled.
pub fn quantise(angle: f64, step: f64) -> f64 {
    (angle / step).round() * step
}

/// What one tick produces, state at the end of it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FreflexOutputs {
    /// Ticks simulated so far (0 before the first step).
    pub tick: u64,
    /// Simulated time of this state, ns (tick × period).
    pub time_ns: u64,
    /// Motor pot angles as the I/O board reads them, rad (quantised).
    pub motor_angle: [f64; N],
    /// The switches.
    pub switches: Switches,
    /// The hand holds the grip.
    pub grasp: bool,
    /// True joint angles, rad.
    pub q: [f64; N],
    /// True joint rates, rad/s.
    pub qd: [f64; N],
    /// The wrench the grip applies to the hand (−F_on_grip), World axes,
    /// about the grip point: `[fx, fy, fz, nx, ny, nz]`.
    pub hand_wrench: [f64; 6],
    /// Grip position, World, m.
    pub grip_position: [f64; 3],
    /// Motor torques the amplifiers output during the last tick, N·m.
    pub motor_torque_nm: [f64; N],
    /// The amplifiers' watchdog has zeroed the outputs.
    pub watchdog_tripped: bool,
}

/// The simulated FreFlex, its amplifiers and pots, and the operator.
#[derive(Clone, Debug)]
pub struct FreflexWorld {
    arm: FreflexArm,
    amps: Amplifiers,
    pot_step_rad: f64,
    operator: Option<OperatorModel>,
    tick_ns: u64,
    tick: u64,
    out: FreflexOutputs,
}

impl FreflexWorld {
    /// The FreFlex of the arm file `arm` (its dynamics from the file) set up
    /// by `[world.freflex]`, held by `operator` if any, stepped every
    /// `tick_ns`.
    pub fn new(
        arm: &ArmSpec,
        config: &FreflexWorldConfig,
        operator: Option<&OperatorConfig>,
        tick_ns: u64,
    ) -> Result<Self, ConfigError> {
        Self::with_params(
            arm,
            &FreflexParams::from_arm(arm)?,
            config,
            operator,
            tick_ns,
        )
    }

    /// As [`Self::new`] with explicit physical parameters.
    pub fn with_params(
        arm: &ArmSpec,
        params: &FreflexParams,
        config: &FreflexWorldConfig,
        operator: Option<&OperatorConfig>,
        tick_ns: u64,
    ) -> Result<Self, ConfigError> {
        let arm = FreflexArm::new(arm, params, config.initial_q)?;
        let start = arm.grip().pose;
        let watchdog_ns = (config.amplifier_watchdog_s * 1e9).round() as u64;
        let mut this = Self {
            amps: Amplifiers::new(params.motor_torque_limit_nm, watchdog_ns),
            arm,
            pot_step_rad: config.pot_step_rad(),
            operator: operator.map(|o| OperatorModel::new(o, start)),
            tick_ns: tick_ns.max(1),
            tick: 0,
            out: FreflexOutputs::default(),
        };
        this.update_outputs([0.0; N]);
        Ok(this)
    }

    /// The arm.
    pub fn arm(&self) -> &FreflexArm {
        &self.arm
    }

    /// The arm, to change its state or gravity (tests, diagnostics).
    pub fn arm_mut(&mut self) -> &mut FreflexArm {
        &mut self.arm
    }

    /// The amplifiers.
    pub fn amplifiers(&self) -> &Amplifiers {
        &self.amps
    }

    /// The operator, if the scenario has one.
    pub fn operator(&self) -> Option<&OperatorModel> {
        self.operator.as_ref()
    }

    /// One pot step, rad.
    pub fn pot_step_rad(&self) -> f64 {
        self.pot_step_rad
    }

    /// The tick period the world is stepped at, ns.
    pub fn tick_ns(&self) -> u64 {
        self.tick_ns
    }

    /// Simulated time of the current state, ns.
    pub fn time_ns(&self) -> u64 {
        self.tick * self.tick_ns
    }

    /// The latest outputs (the initial state before the first step).
    pub fn outputs(&self) -> &FreflexOutputs {
        &self.out
    }

    /// A motor command reaches the amplifiers now (at [`Self::time_ns`]).
    pub fn command(&mut self, torque: &[f64; N], enable: bool) {
        self.amps.command(torque, enable, self.time_ns());
    }

    /// The hand at the current time.
    fn hand(&self) -> Option<HandState> {
        let t = self.time_ns() as f64 * 1e-9;
        self.operator.as_ref().map(|o| o.at(t))
    }

    /// The wrench the hand applies to the grip at the current state and time.
    fn hand_on_grip(&self, grip: &GripState) -> Vector6<f64> {
        match (self.operator.as_ref(), self.hand()) {
            (Some(op), Some(hand)) => op.wrench_on_grip(&hand, &grip.pose, &grip.twist),
            _ => Vector6::zeros(),
        }
    }

    /// Advances one tick: the amplifiers' output at the tick's start is held
    /// over it; the hand's wrench follows the state at every substep.
    pub fn step(&mut self) -> &FreflexOutputs {
        let motor = self.amps.output(self.time_ns());
        let tau_motor = Vector7::from(motor);
        // τ_motor = Cᵀ τ_joint  ⇒  τ_joint = C⁻ᵀ τ_motor.
        let tau_joint = self.arm.coupling().motor_from_joint.tr_mul(&tau_motor);
        let substeps = self.arm.params().substeps.max(1);
        let dt = self.tick_ns as f64 * 1e-9 / f64::from(substeps);
        let hand = self.hand();
        for _ in 0..substeps {
            let grip = self.arm.grip();
            let f = match (self.operator.as_ref(), hand.as_ref()) {
                (Some(op), Some(h)) => op.wrench_on_grip(h, &grip.pose, &grip.twist),
                _ => Vector6::zeros(),
            };
            let tau = tau_joint + grip.jacobian.tr_mul(&f);
            self.arm.integrate(dt, &tau);
        }
        self.tick += 1;
        self.update_outputs(motor);
        &self.out
    }

    fn update_outputs(&mut self, motor: [f64; N]) {
        let grip = self.arm.grip();
        let f = self.hand_on_grip(&grip);
        let hand = self.hand();
        let theta = self.arm.coupling().motors_from_joints(self.arm.q());
        let step = self.pot_step_rad;
        self.out = FreflexOutputs {
            tick: self.tick,
            time_ns: self.time_ns(),
            motor_angle: std::array::from_fn(|j| quantise(theta[j], step)),
            switches: hand.map(|h| h.switches).unwrap_or_default(),
            grasp: hand.is_some_and(|h| h.grasp),
            q: (*self.arm.q()).into(),
            qd: (*self.arm.qd()).into(),
            hand_wrench: (-f).into(),
            grip_position: grip.pose.translation.vector.into(),
            motor_torque_nm: motor,
            watchdog_tripped: self.amps.timed_out(self.time_ns())
                && self.amps.last_command_ns.is_some(),
        };
    }
}
