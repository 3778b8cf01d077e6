//! The scenario's `[world]` table: the simulated Merlin, its servo CPU, the
//! contact surfaces, the JR3 model and the serial fault script.
//!
//! Unknown keys are refused at every level; every value is checked while it
//! is parsed (the error names the file, the key path and the line), and the
//! checks that need several values (a plane's placement, a fault's `bytes`)
//! follow through [`reflex_config::Document::error`]. All values here are SI.
//!
//! ```toml
//! [world]
//! seed = 1                                  # noise stream (default 0)
//! [world.merlin]
//! initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
//! physics_substeps = 4                      # dynamics steps per servo tick
//! [world.merlin.joints]                     # all optional, per joint 1…6
//! inertia_kg_m2 = [...]; viscous_nms_per_rad = [...]; coulomb_nm = [...]
//! coulomb_smoothing_rad_s = 0.002; torque_limit_nm = [...]
//! [world.merlin.servo]                      # all optional
//! period_us = 1000; bandwidth_rad_s = 60.0  # gains derived from it …
//! kp_nm_per_rad = [...]; ki_nm_per_rad_s = [...]; kd_nms_per_rad = [...]  # … or given
//! integral_limit_nm = [...]; velocity_filter_hz = 200.0
//! max_target_step_deg = 3.0; at_limit_tolerance_deg = 0.1
//! counts_per_rev = [800000, 800000, 800000, 400000, 400000, 400000]
//! [[world.surfaces]]
//! kind = "plane"                            # or "box"
//! normal = [0.0, 0.0, 1.0]                  # plane: CRF, out of the surface
//! gap_m = 0.02                              # plane: or point_m = [x, y, z]
//! # box: centre_m = [x, y, z], half_extents_m = [a, b, c], euler_zyx_deg = [γ, β, α]
//! stiffness_n_per_m = 20000.0
//! damping_ns_per_m = 50.0
//! friction = 0.0                            # Coulomb μ
//! friction_velocity_m_s = 0.001             # regularisation of the friction law
//! [world.jr3]
//! noise_sigma = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # N, N, N, N·m, N·m, N·m
//! [world.jr3.payload]
//! mass_kg = 0.0
//! com_m = [0.0, 0.0, 0.0]                   # in S
//! [world.freflex]                           # the simulated exoskeleton (master site)
//! initial_q_deg = [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]  # exactly 7 joint variables
//! amplifier_watchdog_s = 0.02               # amplifiers zero after this without a command
//! pot_bits = 16                             # pot resolution over the pot's 340° range
//! [[world.faults]]                          # serial fault script (see `faults`)
//! at_s = 3.0
//! kind = "garbage"                          # drop_tx, drop_rx, close_port, reopen_port, estop, estop_release
//! bytes = 64
//! ```

use reflex_merlin_proto::{DEFAULT_SERVO_PERIOD_US, EncoderScale};
use reflex_status::{FREFLEX_JOINTS, MERLIN_JOINTS};

/// Joint dynamics of the simulated Merlin (per joint 1…6, SI). The inertia is
/// the constant reflected inertia each joint's motor sees (the gear ratio makes
/// the motors' own inertia dominate); configuration-dependent coupling
/// between joints is not modelled. Gravity on the arm is not modelled either:
/// a real Merlin's servo holds it, so it would only add a constant load that
/// the integral action cancels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointsConfig {
    /// kg·m².
    pub inertia_kg_m2: [f64; MERLIN_JOINTS],
    /// Viscous friction, N·m·s/rad.
    pub viscous_nms_per_rad: [f64; MERLIN_JOINTS],
    /// Coulomb friction level, N·m.
    pub coulomb_nm: [f64; MERLIN_JOINTS],
    /// The Coulomb term is `coulomb · tanh(q̇ / smoothing)`: smooth through
    /// zero velocity so that a holding joint does not chatter.
    pub coulomb_smoothing_rad_s: f64,
    /// Motor torque limit, N·m (the servo saturates its output here).
    pub torque_limit_nm: [f64; MERLIN_JOINTS],
}

impl Default for JointsConfig {
    fn default() -> Self {
        // Plausible for a 1980s industrial arm with 100:1 (joints 1–3) and
        // 50:1 (wrist) reductions; the service manual is not available.
        Self {
            inertia_kg_m2: [4.0, 4.0, 1.5, 0.2, 0.2, 0.1],
            viscous_nms_per_rad: [6.0, 6.0, 3.0, 0.3, 0.3, 0.2],
            coulomb_nm: [2.0, 2.0, 1.5, 0.2, 0.2, 0.1],
            coulomb_smoothing_rad_s: 0.01,
            torque_limit_nm: [300.0, 400.0, 200.0, 40.0, 40.0, 25.0],
        }
    }
}

/// The servo CPU: its loop period, the six PID loops, target checks and the
/// encoder scaling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoConfig {
    /// Servo loop period (the simulation tick), µs.
    pub period_us: u32,
    /// Proportional gain, N·m/rad.
    pub kp_nm_per_rad: [f64; MERLIN_JOINTS],
    /// Integral gain, N·m/(rad·s).
    pub ki_nm_per_rad_s: [f64; MERLIN_JOINTS],
    /// Derivative gain on the rate error, N·m·s/rad.
    pub kd_nms_per_rad: [f64; MERLIN_JOINTS],
    /// The integral term is clamped to ± this (anti-windup), N·m.
    pub integral_limit_nm: [f64; MERLIN_JOINTS],
    /// Cutoff of the first-order filter on the encoder-difference velocity, Hz.
    pub velocity_filter_hz: f64,
    /// A `JointTargets` whose target moved further than this from the
    /// previous one is refused (`TARGET_STEP`), rad.
    pub max_target_step_rad: f64,
    /// A joint within this of a limit reports `AT_LIMIT`, rad.
    pub at_limit_tolerance_rad: f64,
    /// Encoder scaling (both link ends must agree).
    pub scale: EncoderScale,
}

/// Default closed-loop bandwidth from which gains are derived, rad/s.
pub const DEFAULT_SERVO_BANDWIDTH_RAD_S: f64 = 60.0;

impl ServoConfig {
    /// Gains placing each joint's PD loop at `bandwidth` rad/s, critically
    /// damped, with the integral zero far below it: Kp = I·ω², Kd = 2·I·ω − b,
    /// Ki = Kp·ω/20. A target step then overshoots by about 8 % (the
    /// integral's zero; ω/10 would give 14 %, ω/40 4 % but a tail four times
    /// slower), and a constant load's error decays with a time constant of
    /// about 20/ω (0.33 s at 60 rad/s). Targets arrive interpolated into
    /// ramps, which the loop follows without lag thanks to the rate term.
    /// The integral may use the whole torque range.
    pub fn derived(joints: &JointsConfig, bandwidth: f64) -> Self {
        let kp: [f64; MERLIN_JOINTS] =
            std::array::from_fn(|j| joints.inertia_kg_m2[j] * bandwidth.powi(2));
        Self {
            period_us: DEFAULT_SERVO_PERIOD_US,
            kp_nm_per_rad: kp,
            ki_nm_per_rad_s: std::array::from_fn(|j| kp[j] * bandwidth / 20.0),
            kd_nms_per_rad: std::array::from_fn(|j| {
                (2.0 * joints.inertia_kg_m2[j] * bandwidth - joints.viscous_nms_per_rad[j]).max(0.0)
            }),
            integral_limit_nm: joints.torque_limit_nm,
            velocity_filter_hz: 50.0,
            max_target_step_rad: 3.0_f64.to_radians(),
            at_limit_tolerance_rad: 0.1_f64.to_radians(),
            scale: EncoderScale::DEFAULT,
        }
    }

    /// The servo period in seconds.
    pub fn period_s(&self) -> f64 {
        f64::from(self.period_us) * 1e-6
    }
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self::derived(&JointsConfig::default(), DEFAULT_SERVO_BANDWIDTH_RAD_S)
    }
}

/// The simulated Merlin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MerlinConfig {
    /// Joint angles at start, rad.
    pub initial_q_rad: [f64; MERLIN_JOINTS],
    /// Dynamics steps per servo tick (the contact is stiff).
    pub physics_substeps: u32,
    /// Joint dynamics.
    pub joints: JointsConfig,
    /// The servo CPU.
    pub servo: ServoConfig,
}

/// Default start pose of the Merlin, deg: away from the wrist singularity
/// θ5 = 0 and inside every limit. The one definition; the JR3 reader's
/// initial pose and the sim's both come from here.
pub const DEFAULT_INITIAL_Q_DEG: [f64; MERLIN_JOINTS] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];

impl Default for MerlinConfig {
    fn default() -> Self {
        Self {
            initial_q_rad: DEFAULT_INITIAL_Q_DEG.map(f64::to_radians),
            physics_substeps: 4,
            joints: JointsConfig::default(),
            servo: ServoConfig::default(),
        }
    }
}

/// Where a plane lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanePlacement {
    /// `gap_m` from the MRF start position, against the normal.
    Gap(f64),
    /// Through this point, CRF, m.
    Point([f64; 3]),
}

/// The shape of a surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfaceShape {
    /// A half-space bounded by a plane; `normal` (CRF, unit) points out of it.
    Plane {
        /// Unit normal, CRF.
        normal: [f64; 3],
        /// Where the plane lies.
        placement: PlanePlacement,
    },
    /// A solid box: centre (CRF, m), half-extents (m, > 0) and orientation
    /// (Z-Y-X Euler angles `[γ, β, α]`, rad, of the box axes in CRF).
    Box {
        /// Centre, CRF, m.
        centre_m: [f64; 3],
        /// Half-extents along the box axes, m, each > 0.
        half_extents_m: [f64; 3],
        /// Orientation of the box axes in CRF, Z-Y-X Euler angles, rad.
        euler_zyx_rad: [f64; 3],
    },
}

/// One contact surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceConfig {
    /// Its geometry.
    pub shape: SurfaceShape,
    /// N/m, > 0.
    pub stiffness_n_per_m: f64,
    /// N·s/m, ≥ 0; acts only while penetrating and never pulls.
    pub damping_ns_per_m: f64,
    /// Coulomb coefficient μ ≥ 0.
    pub friction: f64,
    /// Sliding speed at which the regularised friction reaches 71 % of μ·F_n, m/s.
    pub friction_velocity_m_s: f64,
}

/// The payload hanging on the JR3 (its weight loads the sensor).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PayloadConfig {
    /// Mass, kg, ≥ 0.
    pub mass_kg: f64,
    /// Centre of mass in S, m.
    pub com_m: [f64; 3],
}

/// The simulated JR3.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jr3SimConfig {
    /// Gaussian noise σ per axis (N, N, N, N·m, N·m, N·m), added to the load in S.
    pub noise_sigma: [f64; 6],
    /// The payload on the sensor.
    pub payload: PayloadConfig,
}

/// Default start pose of the FreFlex, deg: arm forward and bent, inside every
/// limit of `config/arms/freflex.toml`.
pub const DEFAULT_FREFLEX_INITIAL_Q_DEG: [f64; FREFLEX_JOINTS] =
    [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0];
/// Default bound of the amplifiers' command watchdog, s (20 master ticks).
pub const DEFAULT_AMPLIFIER_WATCHDOG_S: f64 = 0.02;
/// Default resolution of the FreFlex motor pots, bits over [`POT_RANGE_DEG`].
pub const DEFAULT_POT_BITS: u32 = 16;
/// Electrical range of a FreFlex motor pot, deg (a single-turn pot).
pub const POT_RANGE_DEG: f64 = 340.0;
/// Pot resolutions the sim accepts, bits.
pub const POT_BITS: std::ops::RangeInclusive<u32> = 8..=24;

/// The simulated FreFlex exoskeleton (`[world.freflex]`). Its link masses,
/// friction and motor limits come from the arm file, not from here.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreflexWorldConfig {
    /// Joint variables at start, rad.
    pub initial_q: [f64; FREFLEX_JOINTS],
    /// The amplifiers zero their outputs when no motor command newer than
    /// this arrived, s (> 0).
    pub amplifier_watchdog_s: f64,
    /// Pot resolution: 2^bits steps over [`POT_RANGE_DEG`].
    pub pot_bits: u32,
}

impl FreflexWorldConfig {
    /// One pot step, rad (motor side).
    pub fn pot_step_rad(&self) -> f64 {
        POT_RANGE_DEG.to_radians() / f64::from(1u32 << self.pot_bits)
    }
}

impl Default for FreflexWorldConfig {
    fn default() -> Self {
        Self {
            initial_q: DEFAULT_FREFLEX_INITIAL_Q_DEG.map(f64::to_radians),
            amplifier_watchdog_s: DEFAULT_AMPLIFIER_WATCHDOG_S,
            pot_bits: DEFAULT_POT_BITS,
        }
    }
}

/// The validated `[world]` table.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct WorldConfig {
    /// Seed of every random stream (JR3 noise).
    pub seed: u64,
    /// The simulated Merlin.
    pub merlin: MerlinConfig,
    /// Contact surfaces, in file order.
    pub surfaces: Vec<SurfaceConfig>,
    /// The simulated JR3.
    pub jr3: Jr3SimConfig,
    /// The simulated FreFlex (used when the command source is the master).
    pub freflex: FreflexWorldConfig,
    /// The serial fault script, in file order (`[[world.faults]]`).
    pub faults: Vec<FaultConfig>,
}

/// Default regularisation speed of the friction law, m/s.
pub const DEFAULT_FRICTION_VELOCITY_M_S: f64 = 0.001;

mod faults;
mod parse;

pub use faults::{FaultConfig, FaultKind, MAX_DROP_BYTES, MAX_GARBAGE_BYTES};
pub(crate) use parse::RawWorld;
