//! The file structure (serde, unknown keys refused) and its validation into
//! the public types of the parent module.

use serde::Deserialize;

use reflex_merlin_proto::{DEFAULT_COUNTS_PER_REV, DEFAULT_SERVO_PERIOD_US, EncoderScale};

use super::faults::{RawFault, fault};
use super::{
    DEFAULT_FRICTION_VELOCITY_M_S, DEFAULT_INITIAL_Q_DEG, DEFAULT_SERVO_BANDWIDTH_RAD_S, JOINTS,
    JointsConfig, Jr3SimConfig, MerlinConfig, PayloadConfig, PlanePlacement, ServoConfig,
    SurfaceConfig, SurfaceShape, WorldConfig, WorldError, world_err,
};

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
    #[serde(default)]
    faults: Vec<RawFault>,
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

impl WorldConfig {
    /// Parses the `[world]` table of a scenario file (`origin` is its path,
    /// used in every error). A file without `[world]` gives the defaults: the
    /// Merlin at [`DEFAULT_INITIAL_Q_DEG`] in free space.
    pub fn from_scenario_str(text: &str, origin: &str) -> Result<Self, WorldError> {
        let de = toml::Deserializer::parse(text).map_err(|e| {
            world_err(
                origin,
                "(syntax)",
                reflex_kinematics::arm::toml_message(text, &e),
            )
        })?;
        let raw: RawScenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let key = if path == "." {
                "(top level)".to_owned()
            } else {
                path
            };
            world_err(
                origin,
                key,
                reflex_kinematics::arm::toml_message(text, e.inner()),
            )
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

    let mut faults = Vec::with_capacity(raw.faults.len());
    for (i, r) in raw.faults.iter().enumerate() {
        faults.push(fault(origin, i, r)?);
    }

    Ok(WorldConfig {
        seed: raw.seed,
        merlin,
        surfaces,
        jr3,
        faults,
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
