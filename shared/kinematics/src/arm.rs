//! Arm description files (`config/arms/*.toml`): DH table, limits, fixed
//! frames and (for the FreFlex) the cable coupling matrix.
//!
//! The parser is pure: callers read the file and pass its text together with
//! its path (`origin`), or a `reflex_config::Document`. Every error is a
//! `ConfigError` naming the file, the key path and the line. Values are
//! converted to SI (m, rad) on load (the units are the file's own
//! `length_unit` and `angle_unit`, so the values are read as `Finite` numbers
//! and scaled here); `ArmSpec::length_scale` converts lengths back to the
//! file's unit for display.

use std::collections::BTreeMap;
use std::fmt;

use nalgebra::{Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3};
use reflex_config::units::values;
use reflex_config::{ConfigError, Document, Finite};
use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};

use crate::dh::{Chain, DhRow};
use crate::dynamics::{ArmDynamicsSpec, LinkInertial};
use crate::euler::rotation_from_euler_zyx;
use crate::limits::JointLimit;

/// 7×7 matrix (FreFlex joint/motor coupling).
pub type Matrix7 = SMatrix<f64, 7, 7>;

/// A coupling matrix whose condition number exceeds this is rejected as
/// singular: its inverse would amplify pot noise by more than 1e10.
const MAX_COUPLING_CONDITION: f64 = 1e10;

/// Length unit declared by `length_unit`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
pub enum LengthUnit {
    /// `in`: 0.0254 m.
    #[serde(rename = "in")]
    Inch,
    /// `m`.
    #[serde(rename = "m")]
    Metre,
    /// `mm`: 0.001 m.
    #[serde(rename = "mm")]
    Millimetre,
}

impl LengthUnit {
    /// Metres in one unit.
    pub fn metres(self) -> f64 {
        match self {
            LengthUnit::Inch => 0.0254,
            LengthUnit::Metre => 1.0,
            LengthUnit::Millimetre => 0.001,
        }
    }

    /// The spelling used in arm files (`in`, `m`, `mm`).
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::Inch => "in",
            LengthUnit::Metre => "m",
            LengthUnit::Millimetre => "mm",
        }
    }
}

/// Angle unit declared by `angle_unit`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
pub enum AngleUnit {
    /// `deg`: π/180 rad.
    #[serde(rename = "deg")]
    Degree,
    /// `rad`.
    #[serde(rename = "rad")]
    Radian,
}

impl AngleUnit {
    /// Radians in one unit.
    pub fn radians(self) -> f64 {
        match self {
            AngleUnit::Degree => std::f64::consts::PI / 180.0,
            AngleUnit::Radian => 1.0,
        }
    }

    /// The spelling used in arm files (`deg`, `rad`).
    pub fn symbol(self) -> &'static str {
        match self {
            AngleUnit::Degree => "deg",
            AngleUnit::Radian => "rad",
        }
    }
}

/// The serial chain of an arm: 6 joints (Merlin) or 7 (FreFlex).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArmChain {
    /// The Merlin.
    Six(Chain<6>),
    /// The FreFlex.
    Seven(Chain<7>),
}

impl ArmChain {
    /// Number of joints.
    pub fn dof(&self) -> usize {
        match self {
            ArmChain::Six(_) => 6,
            ArmChain::Seven(_) => 7,
        }
    }

    /// The DH rows, joint 1 first.
    pub fn rows(&self) -> &[DhRow] {
        match self {
            ArmChain::Six(c) => &c.rows,
            ArmChain::Seven(c) => &c.rows,
        }
    }

    /// The joint limits, joint 1 first.
    pub fn limits(&self) -> &[JointLimit] {
        match self {
            ArmChain::Six(c) => &c.limits,
            ArmChain::Seven(c) => &c.limits,
        }
    }

    /// The chain if it has 6 joints.
    pub fn as_six(&self) -> Option<&Chain<6>> {
        match self {
            ArmChain::Six(c) => Some(c),
            ArmChain::Seven(_) => None,
        }
    }

    /// The chain if it has 7 joints.
    pub fn as_seven(&self) -> Option<&Chain<7>> {
        match self {
            ArmChain::Six(_) => None,
            ArmChain::Seven(c) => Some(c),
        }
    }
}

/// The fixed frames of paper Fig. 1 (SI). `x_in_y` is ^y_x T, the pose of x
/// expressed in y. Frames an arm does not have are `None`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedFrames {
    /// ^World_Base T (both arms).
    pub base_in_world: Isometry3<f64>,
    /// ^Base_0 T (identity when the file omits it).
    pub frame0_in_base: Isometry3<f64>,
    /// ^Wrist_Grip T (FreFlex).
    pub grip_in_wrist: Option<Isometry3<f64>>,
    /// ^Wrist_MRF T (Merlin).
    pub mrf_in_wrist: Option<Isometry3<f64>>,
    /// ^Wrist_S T, the JR3 sensor frame (Merlin).
    pub sensor_in_wrist: Option<Isometry3<f64>>,
    /// ^Wrist_L T, the camera lens frame (Merlin).
    pub camera_in_wrist: Option<Isometry3<f64>>,
    /// ^World_CRF T (Merlin).
    pub crf_in_world: Option<Isometry3<f64>>,
}

impl FixedFrames {
    /// ^World_0 T = ^World_Base T · ^Base_0 T.
    pub fn frame0_in_world(&self) -> Isometry3<f64> {
        self.base_in_world * self.frame0_in_base
    }

    /// ^CRF_0 T = (^World_CRF T)⁻¹ · ^World_0 T: maps frame-0 quantities into
    /// the CRF (e.g. `rotate_jacobian` with its rotation). `None` without CRF.
    pub fn frame0_in_crf(&self) -> Option<Isometry3<f64>> {
        self.crf_in_world
            .map(|crf| crf.inverse() * self.frame0_in_world())
    }
}

/// Motor↔joint cable coupling: q_joint = C·θ_motor, τ_motor = Cᵀ·τ_joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coupling {
    /// C: joint angles from motor angles.
    pub joint_from_motor: Matrix7,
    /// C⁻¹: motor angles from joint angles.
    pub motor_from_joint: Matrix7,
}

impl Coupling {
    /// Builds a coupling from C, or `None` when C is (numerically) singular.
    pub fn new(joint_from_motor: Matrix7) -> Option<Self> {
        let sv = joint_from_motor.singular_values();
        let (max, min) = (sv.max(), sv.min());
        if !(min > 0.0 && max / min <= MAX_COUPLING_CONDITION) {
            return None;
        }
        let motor_from_joint = joint_from_motor.try_inverse()?;
        Some(Self {
            joint_from_motor,
            motor_from_joint,
        })
    }

    /// Joint angles from motor angles: C·θ.
    pub fn joints_from_motors(&self, motors: &SMatrix<f64, 7, 1>) -> SMatrix<f64, 7, 1> {
        self.joint_from_motor * motors
    }

    /// Motor angles from joint angles: C⁻¹·q.
    pub fn motors_from_joints(&self, joints: &SMatrix<f64, 7, 1>) -> SMatrix<f64, 7, 1> {
        self.motor_from_joint * joints
    }

    /// Motor torques that produce the given joint torques: Cᵀ·τ_joint
    /// (power balance τ_motorᵀ θ̇ = τ_jointᵀ q̇).
    pub fn motor_torques(&self, joint_torques: &SMatrix<f64, 7, 1>) -> SMatrix<f64, 7, 1> {
        self.joint_from_motor.tr_mul(joint_torques)
    }
}

/// A loaded arm file, in SI.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmSpec {
    /// The arm's `name` (e.g. `merlin`).
    pub name: String,
    /// The path the spec was loaded from (as given to the parser).
    pub origin: String,
    /// The unit lengths are written in.
    pub length_unit: LengthUnit,
    /// The unit angles are written in.
    pub angle_unit: AngleUnit,
    /// File length units per metre: `si_length * length_scale` is the length
    /// as the file would state it (e.g. 1/0.0254 for inches).
    pub length_scale: f64,
    /// Joints and limits.
    pub chain: ArmChain,
    /// The fixed frames the arm file gives.
    pub frames: FixedFrames,
    /// The FreFlex's motor↔joint coupling, if the file has one.
    pub coupling: Option<Coupling>,
    /// Link masses, friction and motor limits (`[[links]]` + `[dynamics]`),
    /// if the file has them.
    pub dynamics: Option<ArmDynamicsSpec>,
}

impl ArmSpec {
    /// Parses an arm file. `origin` (the file path) starts every error.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<ArmSpec, ConfigError> {
        Self::from_document(&Document::new(origin, text))
    }

    /// Parses the arm file `doc`; errors name its file, the key and line.
    pub fn from_document(doc: &Document) -> Result<ArmSpec, ConfigError> {
        let raw: RawArm = doc.parse()?;
        build(doc, raw)
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// Converts an SI length (m) to the file's length unit.
    pub fn to_file_length(&self, metres: f64) -> f64 {
        metres * self.length_scale
    }

    /// Converts an angle in rad to the file's angle unit.
    pub fn to_file_angle(&self, radians: f64) -> f64 {
        radians / self.angle_unit.radians()
    }

    /// Converts an angle stated in the file's unit to rad.
    pub fn from_file_angle(&self, value: f64) -> f64 {
        value * self.angle_unit.radians()
    }
}

// ---------------------------------------------------------------------------
// Raw file structure (serde) and its conversion.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    name: String,
    length_unit: LengthUnit,
    angle_unit: AngleUnit,
    #[serde(default)]
    lengths: BTreeMap<String, Finite>,
    joints: Vec<RawJoint>,
    frames: RawFrames,
    coupling: Option<RawCoupling>,
    links: Option<Vec<RawLink>>,
    dynamics: Option<RawDynamics>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    mass_kg: Finite,
    /// In `length_unit`, in the link's joint frame.
    com: Vec<Finite>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDynamics {
    armature_kg_m2: Vec<Finite>,
    viscous_nms_per_rad: Vec<Finite>,
    coulomb_nm: Vec<Finite>,
    motor_torque_limit_nm: Vec<Finite>,
}

// Lists are vectors, not arrays: toml silently drops the surplus items of a
// too-long fixed-size array, and a length check here names the key.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    alpha_prev: Finite,
    a_prev: LengthValue,
    d: LengthValue,
    theta_offset: Finite,
    limits: Vec<Finite>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrames {
    base_in_world: RawFrame,
    frame0_in_base: Option<RawFrame>,
    grip_in_wrist: Option<RawFrame>,
    mrf_in_wrist: Option<RawFrame>,
    sensor_in_wrist: Option<RawFrame>,
    camera_in_wrist: Option<RawFrame>,
    crf_in_world: Option<RawFrame>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrame {
    xyz: Vec<Finite>,
    euler_zyx: Vec<Finite>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoupling {
    joint_from_motor: Vec<Vec<Finite>>,
}

/// A length: a finite number in `length_unit`, or a name defined in `[lengths]`.
enum LengthValue {
    Number(f64),
    Name(String),
}

impl<'de> Deserialize<'de> for LengthValue {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = LengthValue;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or the name of an entry in [lengths]")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<LengthValue, E> {
                Finite::new(v)
                    .map(|v| LengthValue::Number(v.get()))
                    .map_err(E::custom)
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<LengthValue, E> {
                self.visit_f64(v as f64)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<LengthValue, E> {
                self.visit_f64(v as f64)
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<LengthValue, E> {
                Ok(LengthValue::Name(v.to_owned()))
            }
        }
        deserializer.deserialize_any(V)
    }
}

/// `v` as an array of exactly `N` numbers; otherwise an error at `key`.
fn exactly<const N: usize>(
    doc: &Document,
    key: &str,
    v: &[Finite],
) -> Result<[f64; N], ConfigError> {
    <[Finite; N]>::try_from(v)
        .map(values)
        .map_err(|_| doc.error(key, format!("expected {N} numbers, got {}", v.len())))
}

fn build(doc: &Document, raw: RawArm) -> Result<ArmSpec, ConfigError> {
    if raw.name.trim().is_empty() {
        return Err(doc.error("name", "expected a non-empty name"));
    }
    let metres = raw.length_unit.metres();
    let radians = raw.angle_unit.radians();

    let length = |key: &str, v: &LengthValue| -> Result<f64, ConfigError> {
        let file_value = match v {
            LengthValue::Number(x) => *x,
            LengthValue::Name(n) => raw.lengths.get(n).map(|v| v.get()).ok_or_else(|| {
                doc.error(
                    key,
                    format!("unknown length name `{n}` (not defined in [lengths])"),
                )
            })?,
        };
        Ok(file_value * metres)
    };

    let mut rows = Vec::with_capacity(raw.joints.len());
    let mut limits = Vec::with_capacity(raw.joints.len());
    for (i, j) in raw.joints.iter().enumerate() {
        let key = |field: &str| format!("joints[{i}].{field}");
        rows.push(DhRow {
            alpha_prev: j.alpha_prev.get() * radians,
            a_prev: length(&key("a_prev"), &j.a_prev)?,
            d: length(&key("d"), &j.d)?,
            theta_offset: j.theta_offset.get() * radians,
        });
        let [lo, hi] = exactly(doc, &key("limits"), &j.limits)?;
        if lo == hi {
            return Err(doc.error(
                &key("limits"),
                format!("expected two distinct bounds, got {lo} twice"),
            ));
        }
        limits.push(JointLimit::from_pair(lo * radians, hi * radians));
    }

    let chain = match rows.len() {
        6 => ArmChain::Six(Chain::new(to_array(&rows), to_array(&limits))),
        7 => ArmChain::Seven(Chain::new(to_array(&rows), to_array(&limits))),
        n => {
            return Err(doc.error("joints", format!("expected 6 or 7 joints, got {n}")));
        }
    };

    let frame = |name: &str, f: &RawFrame| -> Result<Isometry3<f64>, ConfigError> {
        let key = format!("frames.{name}");
        let xyz = Vector3::from(exactly::<3>(doc, &format!("{key}.xyz"), &f.xyz)?);
        let e = Vector3::from(exactly::<3>(
            doc,
            &format!("{key}.euler_zyx"),
            &f.euler_zyx,
        )?);
        let rotation = rotation_from_euler_zyx(&(e * radians));
        Ok(Isometry3::from_parts(
            Translation3::from(xyz * metres),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ))
    };
    let opt = |name: &str, f: &Option<RawFrame>| f.as_ref().map(|f| frame(name, f)).transpose();
    let fr = &raw.frames;
    let frames = FixedFrames {
        base_in_world: frame("base_in_world", &fr.base_in_world)?,
        frame0_in_base: opt("frame0_in_base", &fr.frame0_in_base)?
            .unwrap_or_else(Isometry3::identity),
        grip_in_wrist: opt("grip_in_wrist", &fr.grip_in_wrist)?,
        mrf_in_wrist: opt("mrf_in_wrist", &fr.mrf_in_wrist)?,
        sensor_in_wrist: opt("sensor_in_wrist", &fr.sensor_in_wrist)?,
        camera_in_wrist: opt("camera_in_wrist", &fr.camera_in_wrist)?,
        crf_in_world: opt("crf_in_world", &fr.crf_in_world)?,
    };

    let coupling = match &raw.coupling {
        None => None,
        Some(c) => Some(coupling(doc, chain.dof(), &c.joint_from_motor)?),
    };

    let dynamics = dynamics(doc, chain.dof(), metres, &raw.links, &raw.dynamics)?;

    Ok(ArmSpec {
        name: raw.name,
        origin: doc.file().display().to_string(),
        length_unit: raw.length_unit,
        angle_unit: raw.angle_unit,
        length_scale: 1.0 / metres,
        chain,
        frames,
        coupling,
        dynamics,
    })
}

/// `[[links]]` and `[dynamics]`: both or neither, one entry per joint, masses
/// and friction ≥ 0, armature and torque limits > 0.
fn dynamics(
    doc: &Document,
    dof: usize,
    metres: f64,
    links: &Option<Vec<RawLink>>,
    dynamics: &Option<RawDynamics>,
) -> Result<Option<ArmDynamicsSpec>, ConfigError> {
    let (links, d) = match (links, dynamics) {
        (None, None) => return Ok(None),
        (Some(_), None) => {
            return Err(doc.error(
                "links",
                "[[links]] needs a [dynamics] table (armature, friction, motor limits)",
            ));
        }
        (None, Some(_)) => {
            return Err(doc.error(
                "dynamics",
                "[dynamics] needs the link masses in [[links]], one per joint",
            ));
        }
        (Some(l), Some(d)) => (l, d),
    };
    if links.len() != dof {
        return Err(doc.error(
            "links",
            format!(
                "expected {dof} [[links]] (one per joint), got {}",
                links.len()
            ),
        ));
    }
    let mut inertials = Vec::with_capacity(dof);
    for (i, l) in links.iter().enumerate() {
        let mass = l.mass_kg.get();
        if mass < 0.0 {
            return Err(doc.error(
                &format!("links[{i}].mass_kg"),
                format!("expected a mass >= 0 kg, got {mass}"),
            ));
        }
        let com: [f64; 3] = exactly(doc, &format!("links[{i}].com"), &l.com)?;
        inertials.push(LinkInertial {
            mass_kg: mass,
            com: Vector3::from(com) * metres,
        });
    }
    let per_joint = |key: &str, v: &[Finite], positive: bool| -> Result<Vec<f64>, ConfigError> {
        let key = format!("dynamics.{key}");
        if v.len() != dof {
            return Err(doc.error(&key, format!("expected {dof} numbers, got {}", v.len())));
        }
        for (i, x) in v.iter().map(|x| x.get()).enumerate() {
            let bad = if positive { x <= 0.0 } else { x < 0.0 };
            if bad {
                let want = if positive { "> 0" } else { ">= 0" };
                return Err(doc.error(
                    &format!("{key}[{i}]"),
                    format!("expected a number {want}, got {x}"),
                ));
            }
        }
        Ok(values_of(v))
    };
    Ok(Some(ArmDynamicsSpec {
        links: inertials,
        armature_kg_m2: per_joint("armature_kg_m2", &d.armature_kg_m2, true)?,
        viscous_nms_per_rad: per_joint("viscous_nms_per_rad", &d.viscous_nms_per_rad, false)?,
        coulomb_nm: per_joint("coulomb_nm", &d.coulomb_nm, false)?,
        motor_torque_limit_nm: per_joint("motor_torque_limit_nm", &d.motor_torque_limit_nm, true)?,
    }))
}

fn values_of(v: &[Finite]) -> Vec<f64> {
    v.iter().map(|x| x.get()).collect()
}

fn to_array<T: Copy, const N: usize>(v: &[T]) -> [T; N] {
    std::array::from_fn(|i| v[i])
}

fn coupling(doc: &Document, dof: usize, rows: &[Vec<Finite>]) -> Result<Coupling, ConfigError> {
    let key = "coupling.joint_from_motor";
    if dof != 7 {
        return Err(doc.error(
            key,
            format!("a coupling matrix is supported for 7-joint arms only; this arm has {dof}"),
        ));
    }
    if rows.len() != 7 {
        return Err(doc.error(key, format!("expected 7 rows, got {}", rows.len())));
    }
    let mut c = Matrix7::zeros();
    for (r, row) in rows.iter().enumerate() {
        let row: [f64; 7] = exactly(doc, &format!("{key}[{r}]"), row)?;
        for (col, v) in row.into_iter().enumerate() {
            c[(r, col)] = v;
        }
    }
    Coupling::new(c).ok_or_else(|| {
        doc.error(
            key,
            format!(
                "expected an invertible matrix (condition number ≤ {MAX_COUPLING_CONDITION:e})"
            ),
        )
    })
}
