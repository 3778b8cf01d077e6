//! The file structure of `[world]` (serde, unknown keys refused, every value
//! checked by its type) and the checks that need more than one value, into
//! the public types of the parent module.

use reflex_config::units::{rad, values};
use reflex_config::{ConfigError, Deg, Document, Finite, Hz, NonNegative, Positive, Seconds};
use reflex_merlin_proto::{DEFAULT_COUNTS_PER_REV, DEFAULT_SERVO_PERIOD_US, EncoderScale};
use reflex_status::{FREFLEX_JOINTS, MERLIN_JOINTS};
use serde::Deserialize;

use super::faults::{RawFault, check_port_sequence, fault};
use super::{
    DEFAULT_AMPLIFIER_WATCHDOG_S, DEFAULT_FREFLEX_INITIAL_Q_DEG, DEFAULT_FRICTION_VELOCITY_M_S,
    DEFAULT_INITIAL_Q_DEG, DEFAULT_POT_BITS, DEFAULT_SERVO_BANDWIDTH_RAD_S, FreflexWorldConfig,
    JointsConfig, Jr3SimConfig, MerlinConfig, POT_BITS, PayloadConfig, PlanePlacement, ServoConfig,
    SurfaceConfig, SurfaceShape, WorldConfig,
};

/// Servo periods the sim accepts, µs.
const PERIOD_US: std::ops::RangeInclusive<u32> = 50..=100_000;
/// Dynamics steps per servo tick the sim accepts.
const SUBSTEPS: std::ops::RangeInclusive<u32> = 1..=1000;

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawWorld {
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    merlin: RawMerlin,
    #[serde(default)]
    surfaces: Vec<RawSurface>,
    #[serde(default)]
    jr3: RawJr3,
    #[serde(default)]
    faults: Vec<RawFault>,
    #[serde(default)]
    freflex: RawFreflex,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawFreflex {
    initial_q_deg: Option<FreflexAngles>,
    amplifier_watchdog_s: Option<Seconds>,
    pot_bits: Option<u32>,
}

/// Exactly seven angles in degrees (a fixed-size array would let toml drop
/// surplus items silently).
#[derive(Deserialize, Debug, Clone, Copy)]
#[serde(try_from = "Vec<Deg>")]
struct FreflexAngles([Deg; FREFLEX_JOINTS]);

impl TryFrom<Vec<Deg>> for FreflexAngles {
    type Error = String;
    fn try_from(v: Vec<Deg>) -> Result<Self, String> {
        let n = v.len();
        v.try_into().map(Self).map_err(|_| {
            format!("expected an array of {FREFLEX_JOINTS} angles in degrees (one per FreFlex joint), got {n}")
        })
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawMerlin {
    initial_q_deg: Option<[Deg; MERLIN_JOINTS]>,
    physics_substeps: Option<u32>,
    #[serde(default)]
    joints: RawJoints,
    #[serde(default)]
    servo: RawServo,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawJoints {
    inertia_kg_m2: Option<[Positive; MERLIN_JOINTS]>,
    viscous_nms_per_rad: Option<[NonNegative; MERLIN_JOINTS]>,
    coulomb_nm: Option<[NonNegative; MERLIN_JOINTS]>,
    coulomb_smoothing_rad_s: Option<Positive>,
    torque_limit_nm: Option<[Positive; MERLIN_JOINTS]>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawServo {
    period_us: Option<u32>,
    bandwidth_rad_s: Option<Positive>,
    kp_nm_per_rad: Option<[NonNegative; MERLIN_JOINTS]>,
    ki_nm_per_rad_s: Option<[NonNegative; MERLIN_JOINTS]>,
    kd_nms_per_rad: Option<[NonNegative; MERLIN_JOINTS]>,
    integral_limit_nm: Option<[NonNegative; MERLIN_JOINTS]>,
    velocity_filter_hz: Option<Hz>,
    max_target_step_deg: Option<Positive>,
    at_limit_tolerance_deg: Option<NonNegative>,
    counts_per_rev: Option<[u32; MERLIN_JOINTS]>,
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
    normal: Option<[Finite; 3]>,
    gap_m: Option<Finite>,
    point_m: Option<[Finite; 3]>,
    centre_m: Option<[Finite; 3]>,
    half_extents_m: Option<[Positive; 3]>,
    euler_zyx_deg: Option<[Deg; 3]>,
    stiffness_n_per_m: Positive,
    damping_ns_per_m: Option<NonNegative>,
    friction: Option<NonNegative>,
    friction_velocity_m_s: Option<Positive>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawJr3 {
    noise_sigma: Option<[NonNegative; 6]>,
    #[serde(default)]
    payload: RawPayload,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPayload {
    mass_kg: Option<NonNegative>,
    com_m: Option<[Finite; 3]>,
}

fn or<T: Into<f64> + Copy, const N: usize>(v: Option<[T; N]>, default: [f64; N]) -> [f64; N] {
    v.map_or(default, values)
}

fn or1<T: Into<f64>>(v: Option<T>, default: f64) -> f64 {
    v.map_or(default, Into::into)
}

impl RawWorld {
    /// The validated world; `doc` locates the errors of checks that need
    /// more than one value.
    pub(crate) fn build(&self, doc: &Document) -> Result<WorldConfig, ConfigError> {
        let m = &self.merlin;
        let d = JointsConfig::default();
        let j = &m.joints;
        let joints = JointsConfig {
            inertia_kg_m2: or(j.inertia_kg_m2, d.inertia_kg_m2),
            viscous_nms_per_rad: or(j.viscous_nms_per_rad, d.viscous_nms_per_rad),
            coulomb_nm: or(j.coulomb_nm, d.coulomb_nm),
            coulomb_smoothing_rad_s: or1(j.coulomb_smoothing_rad_s, d.coulomb_smoothing_rad_s),
            torque_limit_nm: or(j.torque_limit_nm, d.torque_limit_nm),
        };

        let sk = |f: &str| format!("world.merlin.servo.{f}");
        let s = &m.servo;
        let bandwidth = or1(s.bandwidth_rad_s, DEFAULT_SERVO_BANDWIDTH_RAD_S);
        let derived = ServoConfig::derived(&joints, bandwidth);
        let period_us = s.period_us.unwrap_or(DEFAULT_SERVO_PERIOD_US);
        if !PERIOD_US.contains(&period_us) {
            return Err(doc.error(
                &sk("period_us"),
                format!(
                    "expected {}..={} µs, got {period_us}",
                    PERIOD_US.start(),
                    PERIOD_US.end()
                ),
            ));
        }
        let scale =
            EncoderScale::new(s.counts_per_rev.unwrap_or(DEFAULT_COUNTS_PER_REV)).map_err(|e| {
                doc.error(
                    &format!("{}[{}]", sk("counts_per_rev"), e.joint),
                    e.to_string(),
                )
            })?;
        let servo = ServoConfig {
            period_us,
            kp_nm_per_rad: or(s.kp_nm_per_rad, derived.kp_nm_per_rad),
            ki_nm_per_rad_s: or(s.ki_nm_per_rad_s, derived.ki_nm_per_rad_s),
            kd_nms_per_rad: or(s.kd_nms_per_rad, derived.kd_nms_per_rad),
            integral_limit_nm: or(s.integral_limit_nm, derived.integral_limit_nm),
            velocity_filter_hz: or1(s.velocity_filter_hz, derived.velocity_filter_hz),
            max_target_step_rad: or1(s.max_target_step_deg, 3.0).to_radians(),
            at_limit_tolerance_rad: or1(s.at_limit_tolerance_deg, 0.1).to_radians(),
            scale,
        };

        let physics_substeps = m.physics_substeps.unwrap_or(4);
        if !SUBSTEPS.contains(&physics_substeps) {
            return Err(doc.error(
                "world.merlin.physics_substeps",
                format!(
                    "expected {}..={}, got {physics_substeps}",
                    SUBSTEPS.start(),
                    SUBSTEPS.end()
                ),
            ));
        }
        let merlin = MerlinConfig {
            initial_q_rad: m
                .initial_q_deg
                .map_or(DEFAULT_INITIAL_Q_DEG.map(f64::to_radians), rad),
            physics_substeps,
            joints,
            servo,
        };

        let surfaces = self
            .surfaces
            .iter()
            .enumerate()
            .map(|(i, r)| r.build(doc, i))
            .collect::<Result<Vec<_>, _>>()?;

        let jr3 = Jr3SimConfig {
            noise_sigma: or(self.jr3.noise_sigma, [0.0; 6]),
            payload: PayloadConfig {
                mass_kg: or1(self.jr3.payload.mass_kg, 0.0),
                com_m: or(self.jr3.payload.com_m, [0.0; 3]),
            },
        };

        let faults = self
            .faults
            .iter()
            .enumerate()
            .map(|(i, r)| fault(doc, i, r))
            .collect::<Result<Vec<_>, _>>()?;
        check_port_sequence(doc, &faults, u64::from(period_us) * 1_000)?;

        let f = &self.freflex;
        let pot_bits = f.pot_bits.unwrap_or(DEFAULT_POT_BITS);
        if !POT_BITS.contains(&pot_bits) {
            return Err(doc.error(
                "world.freflex.pot_bits",
                format!(
                    "expected {}..={} bits, got {pot_bits}",
                    POT_BITS.start(),
                    POT_BITS.end()
                ),
            ));
        }
        let freflex = FreflexWorldConfig {
            initial_q: f
                .initial_q_deg
                .map_or(DEFAULT_FREFLEX_INITIAL_Q_DEG.map(f64::to_radians), |a| {
                    rad(a.0)
                }),
            amplifier_watchdog_s: or1(f.amplifier_watchdog_s, DEFAULT_AMPLIFIER_WATCHDOG_S),
            pot_bits,
        };

        Ok(WorldConfig {
            seed: self.seed,
            freflex,
            merlin,
            surfaces,
            jr3,
            faults,
        })
    }
}

impl RawSurface {
    fn build(&self, doc: &Document, i: usize) -> Result<SurfaceConfig, ConfigError> {
        let key = |f: &str| format!("world.surfaces[{i}].{f}");
        let forbid = |present: bool, field: &str, kind: &str| -> Result<(), ConfigError> {
            if present {
                Err(doc.error(&key(field), format!("not a key of a {kind} surface")))
            } else {
                Ok(())
            }
        };
        let require = |v: Option<[f64; 3]>, field: &str, kind: &str| {
            v.ok_or_else(|| doc.error(&key(field), format!("required for a {kind} surface")))
        };
        let shape = match self.kind {
            RawKind::Plane => {
                forbid(self.centre_m.is_some(), "centre_m", "plane")?;
                forbid(self.half_extents_m.is_some(), "half_extents_m", "plane")?;
                forbid(self.euler_zyx_deg.is_some(), "euler_zyx_deg", "plane")?;
                let n = require(self.normal.map(values), "normal", "plane")?;
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                // Finite components can still overflow the norm (1e200²).
                if !(len.is_finite() && len > 1e-9) {
                    return Err(doc.error(
                        &key("normal"),
                        "expected a non-zero vector of finite length",
                    ));
                }
                let placement = match (self.gap_m, self.point_m) {
                    (Some(g), None) => PlanePlacement::Gap(g.get()),
                    (None, Some(p)) => PlanePlacement::Point(values(p)),
                    (Some(_), Some(_)) => {
                        return Err(
                            doc.error(&key("point_m"), "give either gap_m or point_m, not both")
                        );
                    }
                    (None, None) => {
                        return Err(doc.error(
                            &key("gap_m"),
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
                forbid(self.normal.is_some(), "normal", "box")?;
                forbid(self.gap_m.is_some(), "gap_m", "box")?;
                forbid(self.point_m.is_some(), "point_m", "box")?;
                SurfaceShape::Box {
                    centre_m: require(self.centre_m.map(values), "centre_m", "box")?,
                    half_extents_m: require(
                        self.half_extents_m.map(values),
                        "half_extents_m",
                        "box",
                    )?,
                    euler_zyx_rad: self.euler_zyx_deg.map_or([0.0; 3], rad),
                }
            }
        };
        Ok(SurfaceConfig {
            shape,
            stiffness_n_per_m: self.stiffness_n_per_m.get(),
            damping_ns_per_m: or1(self.damping_ns_per_m, 0.0),
            friction: or1(self.friction, 0.0),
            friction_velocity_m_s: or1(self.friction_velocity_m_s, DEFAULT_FRICTION_VELOCITY_M_S),
        })
    }
}
