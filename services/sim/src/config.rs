//! The scenario's `[world]` table: the simulated Merlin, its servo CPU, the
//! contact surfaces and the JR3 model.
//!
//! Only `world` is read; every other table of a scenario file belongs to
//! another service and is ignored here (but must still be valid TOML).
//! Unknown keys inside `world` are refused. Every error names the file, the
//! dotted key and what was expected.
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
//! ```

use serde::Deserialize;

use reflex_merlin_proto::{DEFAULT_COUNTS_PER_REV, DEFAULT_SERVO_PERIOD_US, EncoderScale};

/// Joints of the Merlin.
pub const JOINTS: usize = 6;

/// A malformed `[world]` table. Display: `<file>: <key>: <what was expected>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: {key}: {message}")]
pub struct WorldError {
    /// The file the table came from (as given to the parser).
    pub origin: String,
    /// Dotted key, e.g. `world.surfaces[1].stiffness_n_per_m`.
    pub key: String,
    /// What was wrong and what was expected.
    pub message: String,
}

pub(crate) fn world_err(
    origin: &str,
    key: impl Into<String>,
    message: impl Into<String>,
) -> WorldError {
    WorldError {
        origin: origin.to_owned(),
        key: key.into(),
        message: message.into(),
    }
}

/// Joint dynamics of the simulated Merlin (per joint 1…6, SI). The inertia is
/// the constant reflected inertia each joint's motor sees (the gear ratio makes
/// the motors' own inertia dominate); configuration-dependent coupling
/// between joints is not modelled. Gravity on the arm is not modelled either:
/// a real Merlin's servo holds it, so it would only add a constant load that
/// the integral action cancels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointsConfig {
    /// kg·m².
    pub inertia_kg_m2: [f64; JOINTS],
    /// Viscous friction, N·m·s/rad.
    pub viscous_nms_per_rad: [f64; JOINTS],
    /// Coulomb friction level, N·m.
    pub coulomb_nm: [f64; JOINTS],
    /// The Coulomb term is `coulomb · tanh(q̇ / smoothing)`: smooth through
    /// zero velocity so that a holding joint does not chatter.
    pub coulomb_smoothing_rad_s: f64,
    /// Motor torque limit, N·m (the servo saturates its output here).
    pub torque_limit_nm: [f64; JOINTS],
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
    pub kp_nm_per_rad: [f64; JOINTS],
    /// Integral gain, N·m/(rad·s).
    pub ki_nm_per_rad_s: [f64; JOINTS],
    /// Derivative gain on the rate error, N·m·s/rad.
    pub kd_nms_per_rad: [f64; JOINTS],
    /// The integral term is clamped to ± this (anti-windup), N·m.
    pub integral_limit_nm: [f64; JOINTS],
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
        let kp: [f64; JOINTS] =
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
    pub initial_q_rad: [f64; JOINTS],
    /// Dynamics steps per servo tick (the contact is stiff).
    pub physics_substeps: u32,
    pub joints: JointsConfig,
    pub servo: ServoConfig,
}

/// Default start pose, deg (the issue's example scenario: away from the
/// wrist singularity θ5 = 0 and inside every limit).
pub const DEFAULT_INITIAL_Q_DEG: [f64; JOINTS] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];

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
        normal: [f64; 3],
        placement: PlanePlacement,
    },
    /// A solid box: centre (CRF, m), half-extents (m, > 0) and orientation
    /// (Z-Y-X Euler angles `[γ, β, α]`, rad, of the box axes in CRF).
    Box {
        centre_m: [f64; 3],
        half_extents_m: [f64; 3],
        euler_zyx_rad: [f64; 3],
    },
}

/// One contact surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceConfig {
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
    pub mass_kg: f64,
    /// Centre of mass in S, m.
    pub com_m: [f64; 3],
}

/// The simulated JR3.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jr3SimConfig {
    /// Gaussian noise σ per axis (N, N, N, N·m, N·m, N·m), added to the load in S.
    pub noise_sigma: [f64; 6],
    pub payload: PayloadConfig,
}

/// The validated `[world]` table.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct WorldConfig {
    /// Seed of every random stream (JR3 noise).
    pub seed: u64,
    pub merlin: MerlinConfig,
    pub surfaces: Vec<SurfaceConfig>,
    pub jr3: Jr3SimConfig,
}

// ---------------------------------------------------------------------------
// File structure.

#[derive(Deserialize)]
struct RawScenario {
    #[serde(default)]
    world: Option<RawWorld>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawWorld {
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    merlin: RawMerlin,
    #[serde(default)]
    surfaces: Vec<RawSurface>,
    #[serde(default)]
    jr3: RawJr3,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawMerlin {
    initial_q_deg: Option<[f64; JOINTS]>,
    physics_substeps: Option<u32>,
    #[serde(default)]
    joints: RawJoints,
    #[serde(default)]
    servo: RawServo,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawJoints {
    inertia_kg_m2: Option<[f64; JOINTS]>,
    viscous_nms_per_rad: Option<[f64; JOINTS]>,
    coulomb_nm: Option<[f64; JOINTS]>,
    coulomb_smoothing_rad_s: Option<f64>,
    torque_limit_nm: Option<[f64; JOINTS]>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawServo {
    period_us: Option<u32>,
    bandwidth_rad_s: Option<f64>,
    kp_nm_per_rad: Option<[f64; JOINTS]>,
    ki_nm_per_rad_s: Option<[f64; JOINTS]>,
    kd_nms_per_rad: Option<[f64; JOINTS]>,
    integral_limit_nm: Option<[f64; JOINTS]>,
    velocity_filter_hz: Option<f64>,
    max_target_step_deg: Option<f64>,
    at_limit_tolerance_deg: Option<f64>,
    counts_per_rev: Option<[u32; JOINTS]>,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "lowercase")]
enum RawKind {
    Plane,
    Box,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSurface {
    kind: RawKind,
    normal: Option<[f64; 3]>,
    gap_m: Option<f64>,
    point_m: Option<[f64; 3]>,
    centre_m: Option<[f64; 3]>,
    half_extents_m: Option<[f64; 3]>,
    euler_zyx_deg: Option<[f64; 3]>,
    stiffness_n_per_m: f64,
    #[serde(default)]
    damping_ns_per_m: f64,
    #[serde(default)]
    friction: f64,
    friction_velocity_m_s: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawJr3 {
    noise_sigma: Option<[f64; 6]>,
    #[serde(default)]
    payload: RawPayload,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPayload {
    #[serde(default)]
    mass_kg: f64,
    #[serde(default)]
    com_m: [f64; 3],
}

/// Default regularisation speed of the friction law, m/s.
pub const DEFAULT_FRICTION_VELOCITY_M_S: f64 = 0.001;

fn line_of(text: &str, byte: usize) -> usize {
    text.as_bytes()[..byte.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

fn toml_message(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => format!("{} (line {})", e.message(), line_of(text, span.start)),
        None => e.message().to_owned(),
    }
}

impl WorldConfig {
    /// Parses the `[world]` table of a scenario file (`origin` is its path,
    /// used in every error). A file without `[world]` gives the defaults: the
    /// Merlin at [`DEFAULT_INITIAL_Q_DEG`] in free space.
    pub fn from_scenario_str(text: &str, origin: &str) -> Result<Self, WorldError> {
        let de = toml::Deserializer::parse(text)
            .map_err(|e| world_err(origin, "(syntax)", toml_message(text, &e)))?;
        let raw: RawScenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let key = if path == "." {
                "(top level)".to_owned()
            } else {
                path
            };
            world_err(origin, key, toml_message(text, e.inner()))
        })?;
        build(raw.world.unwrap_or_default(), origin)
    }
}

struct Check<'a> {
    origin: &'a str,
}

impl Check<'_> {
    fn finite(&self, key: &str, v: f64) -> Result<f64, WorldError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(world_err(
                self.origin,
                key,
                format!("expected a finite number, got {v}"),
            ))
        }
    }
    fn positive(&self, key: &str, v: f64, unit: &str) -> Result<f64, WorldError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(world_err(
                self.origin,
                key,
                format!("expected a finite number > 0 ({unit}), got {v}"),
            ))
        }
    }
    fn non_negative(&self, key: &str, v: f64, unit: &str) -> Result<f64, WorldError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(world_err(
                self.origin,
                key,
                format!("expected a finite number ≥ 0 ({unit}), got {v}"),
            ))
        }
    }
    fn each<const N: usize>(
        &self,
        key: &str,
        v: [f64; N],
        f: impl Fn(&Self, &str, f64) -> Result<f64, WorldError>,
    ) -> Result<[f64; N], WorldError> {
        for (i, &x) in v.iter().enumerate() {
            f(self, &format!("{key}[{i}]"), x)?;
        }
        Ok(v)
    }
}

fn build(raw: RawWorld, origin: &str) -> Result<WorldConfig, WorldError> {
    let c = Check { origin };
    let m = raw.merlin;
    let d = JointsConfig::default();
    let jk = |f: &str| format!("world.merlin.joints.{f}");
    let j = &m.joints;
    let joints = JointsConfig {
        inertia_kg_m2: c.each(
            &jk("inertia_kg_m2"),
            j.inertia_kg_m2.unwrap_or(d.inertia_kg_m2),
            |c, k, v| c.positive(k, v, "kg·m²"),
        )?,
        viscous_nms_per_rad: c.each(
            &jk("viscous_nms_per_rad"),
            j.viscous_nms_per_rad.unwrap_or(d.viscous_nms_per_rad),
            |c, k, v| c.non_negative(k, v, "N·m·s/rad"),
        )?,
        coulomb_nm: c.each(
            &jk("coulomb_nm"),
            j.coulomb_nm.unwrap_or(d.coulomb_nm),
            |c, k, v| c.non_negative(k, v, "N·m"),
        )?,
        coulomb_smoothing_rad_s: c.positive(
            &jk("coulomb_smoothing_rad_s"),
            j.coulomb_smoothing_rad_s
                .unwrap_or(d.coulomb_smoothing_rad_s),
            "rad/s",
        )?,
        torque_limit_nm: c.each(
            &jk("torque_limit_nm"),
            j.torque_limit_nm.unwrap_or(d.torque_limit_nm),
            |c, k, v| c.positive(k, v, "N·m"),
        )?,
    };

    let sk = |f: &str| format!("world.merlin.servo.{f}");
    let s = &m.servo;
    let bandwidth = c.positive(
        &sk("bandwidth_rad_s"),
        s.bandwidth_rad_s.unwrap_or(DEFAULT_SERVO_BANDWIDTH_RAD_S),
        "rad/s",
    )?;
    let derived = ServoConfig::derived(&joints, bandwidth);
    let period_us = s.period_us.unwrap_or(DEFAULT_SERVO_PERIOD_US);
    if !(50..=100_000).contains(&period_us) {
        return Err(world_err(
            origin,
            sk("period_us"),
            format!("expected 50..=100000 µs, got {period_us}"),
        ));
    }
    let scale =
        EncoderScale::new(s.counts_per_rev.unwrap_or(DEFAULT_COUNTS_PER_REV)).map_err(|e| {
            world_err(
                origin,
                format!("{}[{}]", sk("counts_per_rev"), e.joint),
                e.to_string(),
            )
        })?;
    let servo = ServoConfig {
        period_us,
        kp_nm_per_rad: c.each(
            &sk("kp_nm_per_rad"),
            s.kp_nm_per_rad.unwrap_or(derived.kp_nm_per_rad),
            |c, k, v| c.non_negative(k, v, "N·m/rad"),
        )?,
        ki_nm_per_rad_s: c.each(
            &sk("ki_nm_per_rad_s"),
            s.ki_nm_per_rad_s.unwrap_or(derived.ki_nm_per_rad_s),
            |c, k, v| c.non_negative(k, v, "N·m/(rad·s)"),
        )?,
        kd_nms_per_rad: c.each(
            &sk("kd_nms_per_rad"),
            s.kd_nms_per_rad.unwrap_or(derived.kd_nms_per_rad),
            |c, k, v| c.non_negative(k, v, "N·m·s/rad"),
        )?,
        integral_limit_nm: c.each(
            &sk("integral_limit_nm"),
            s.integral_limit_nm.unwrap_or(derived.integral_limit_nm),
            |c, k, v| c.non_negative(k, v, "N·m"),
        )?,
        velocity_filter_hz: c.positive(
            &sk("velocity_filter_hz"),
            s.velocity_filter_hz.unwrap_or(derived.velocity_filter_hz),
            "Hz",
        )?,
        max_target_step_rad: c
            .positive(
                &sk("max_target_step_deg"),
                s.max_target_step_deg.unwrap_or(3.0),
                "deg",
            )?
            .to_radians(),
        at_limit_tolerance_rad: c
            .non_negative(
                &sk("at_limit_tolerance_deg"),
                s.at_limit_tolerance_deg.unwrap_or(0.1),
                "deg",
            )?
            .to_radians(),
        scale,
    };

    let initial_q_deg = c.each(
        "world.merlin.initial_q_deg",
        m.initial_q_deg.unwrap_or(DEFAULT_INITIAL_Q_DEG),
        |c, k, v| c.finite(k, v),
    )?;
    let physics_substeps = m.physics_substeps.unwrap_or(4);
    if !(1..=1000).contains(&physics_substeps) {
        return Err(world_err(
            origin,
            "world.merlin.physics_substeps",
            format!("expected 1..=1000, got {physics_substeps}"),
        ));
    }
    let merlin = MerlinConfig {
        initial_q_rad: initial_q_deg.map(f64::to_radians),
        physics_substeps,
        joints,
        servo,
    };

    let mut surfaces = Vec::with_capacity(raw.surfaces.len());
    for (i, r) in raw.surfaces.iter().enumerate() {
        surfaces.push(surface(&c, i, r)?);
    }

    let jr3 = Jr3SimConfig {
        noise_sigma: c.each(
            "world.jr3.noise_sigma",
            raw.jr3.noise_sigma.unwrap_or([0.0; 6]),
            |c, k, v| c.non_negative(k, v, "N or N·m"),
        )?,
        payload: PayloadConfig {
            mass_kg: c.non_negative("world.jr3.payload.mass_kg", raw.jr3.payload.mass_kg, "kg")?,
            com_m: c.each(
                "world.jr3.payload.com_m",
                raw.jr3.payload.com_m,
                |c, k, v| c.finite(k, v),
            )?,
        },
    };

    Ok(WorldConfig {
        seed: raw.seed,
        merlin,
        surfaces,
        jr3,
    })
}

fn surface(c: &Check, i: usize, r: &RawSurface) -> Result<SurfaceConfig, WorldError> {
    let key = |f: &str| format!("world.surfaces[{i}].{f}");
    let forbid = |present: bool, field: &str, kind: &str| -> Result<(), WorldError> {
        if present {
            Err(world_err(
                c.origin,
                key(field),
                format!("not a key of a {kind} surface"),
            ))
        } else {
            Ok(())
        }
    };
    let require = |v: Option<[f64; 3]>, field: &str, kind: &str| -> Result<[f64; 3], WorldError> {
        v.ok_or_else(|| {
            world_err(
                c.origin,
                key(field),
                format!("required for a {kind} surface"),
            )
        })
    };
    let shape = match r.kind {
        RawKind::Plane => {
            forbid(r.centre_m.is_some(), "centre_m", "plane")?;
            forbid(r.half_extents_m.is_some(), "half_extents_m", "plane")?;
            forbid(r.euler_zyx_deg.is_some(), "euler_zyx_deg", "plane")?;
            let n = c.each(
                &key("normal"),
                require(r.normal, "normal", "plane")?,
                |c, k, v| c.finite(k, v),
            )?;
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len.is_nan() || len <= 1e-9 {
                return Err(world_err(
                    c.origin,
                    key("normal"),
                    "expected a non-zero vector",
                ));
            }
            let placement = match (r.gap_m, r.point_m) {
                (Some(g), None) => PlanePlacement::Gap(c.finite(&key("gap_m"), g)?),
                (None, Some(p)) => {
                    PlanePlacement::Point(c.each(&key("point_m"), p, |c, k, v| c.finite(k, v))?)
                }
                (Some(_), Some(_)) => {
                    return Err(world_err(
                        c.origin,
                        key("point_m"),
                        "give either gap_m or point_m, not both",
                    ));
                }
                (None, None) => {
                    return Err(world_err(
                        c.origin,
                        key("gap_m"),
                        "a plane needs gap_m (from the MRF start, against the normal) or point_m (in CRF)",
                    ));
                }
            };
            SurfaceShape::Plane {
                normal: n.map(|x| x / len),
                placement,
            }
        }
        RawKind::Box => {
            forbid(r.normal.is_some(), "normal", "box")?;
            forbid(r.gap_m.is_some(), "gap_m", "box")?;
            forbid(r.point_m.is_some(), "point_m", "box")?;
            SurfaceShape::Box {
                centre_m: c.each(
                    &key("centre_m"),
                    require(r.centre_m, "centre_m", "box")?,
                    |c, k, v| c.finite(k, v),
                )?,
                half_extents_m: c.each(
                    &key("half_extents_m"),
                    require(r.half_extents_m, "half_extents_m", "box")?,
                    |c, k, v| c.positive(k, v, "m"),
                )?,
                euler_zyx_rad: c
                    .each(
                        &key("euler_zyx_deg"),
                        r.euler_zyx_deg.unwrap_or([0.0; 3]),
                        |c, k, v| c.finite(k, v),
                    )?
                    .map(f64::to_radians),
            }
        }
    };
    Ok(SurfaceConfig {
        shape,
        stiffness_n_per_m: c.positive(&key("stiffness_n_per_m"), r.stiffness_n_per_m, "N/m")?,
        damping_ns_per_m: c.non_negative(&key("damping_ns_per_m"), r.damping_ns_per_m, "N·s/m")?,
        friction: c.non_negative(&key("friction"), r.friction, "dimensionless μ")?,
        friction_velocity_m_s: c.positive(
            &key("friction_velocity_m_s"),
            r.friction_velocity_m_s
                .unwrap_or(DEFAULT_FRICTION_VELOCITY_M_S),
            "m/s",
        )?,
    })
}
