//! Configuration of the master site's two control cores ([`crate::MasterRt`]
//! and [`crate::ForceReflection`]): the `[master]` table of
//! `config/control.toml`, and a scenario's `[control.master]` overrides (same
//! keys, every key optional), read like the `[slave]` table (see
//! [`crate::slave_config`]): serde does the structure, the value types check
//! each number, errors name the file, the key path and the line. Angles in the
//! file are in degrees (the key says so); the config holds SI.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3, Vector6};
use reflex_config::units::values;
use reflex_config::{ConfigError, Deg, Document, NonNegative, Positive, Seconds};
use reflex_kinematics::rotation_from_euler_zyx;
use reflex_status::FREFLEX_JOINTS;
use serde::Deserialize;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Longest velocity window, samples (the estimator's ring buffer is fixed-size).
pub const MAX_VELOCITY_WINDOW: usize = 32;

/// How the grip commands the slave.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
pub enum MasterMode {
    /// The grip's offset from its reference commands a Cartesian rate.
    #[serde(rename = "rate")]
    Rate,
    /// The grip's scaled pose relative to its reference commands a pose.
    #[serde(rename = "pose")]
    Pose,
}

/// The master site's tuning, SI units. "Master axes" are the FreFlex Base
/// axes (parallel to World in the shipped arm file); 6-vectors are x y z, then
/// rotations about x y z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterConfig {
    /// Rate or pose mode (`mode`).
    pub mode: MasterMode,
    /// Grip force per slave force (`force_scale`).
    pub force_scale: f64,
    /// Grip moment per slave moment (`moment_scale`).
    pub moment_scale: f64,
    /// Rate mode: (m/s) per m and (rad/s) per rad of grip offset beyond the
    /// deadband, per master axis (`rate_scale`).
    pub rate_scale: Vector6<f64>,
    /// Rate mode: translation offsets up to this radius command nothing, m
    /// (`rate_deadband_m`).
    pub rate_deadband_m: f64,
    /// Rate mode: rotation offsets up to this angle command nothing, rad
    /// (`rate_deadband_deg`).
    pub rate_deadband_rad: f64,
    /// Rate mode: the commanded linear rate's magnitude is saturated here, m/s
    /// (`rate_max_m_s`).
    pub rate_max_linear: f64,
    /// Rate mode: the commanded angular rate's magnitude is saturated here,
    /// rad/s (`rate_max_deg_s`).
    pub rate_max_angular: f64,
    /// Pose mode: slave displacement per grip displacement (`pose_scale`).
    pub pose_scale: f64,
    /// Pose mode: slave rotation angle per grip rotation angle
    /// (`pose_rotation_scale`).
    pub pose_rotation_scale: f64,
    /// Rate mode: constant return-to-centre force toward the reference, N;
    /// 0 disables (`rtc_force_n`).
    pub rtc_force_n: f64,
    /// Inside this radius the return-to-centre force blends linearly to 0, m
    /// (`rtc_radius_m`).
    pub rtc_radius_m: f64,
    /// Rate mode: stiffness of the axis-decoupling walls, N/m; 0 disables
    /// (`wall_stiffness_n_per_m`).
    pub wall_stiffness_n_per_m: f64,
    /// Translational damping of the grip (both modes), N·s/m (`damping_ns_per_m`).
    pub damping_ns_per_m: f64,
    /// Rotational damping of the grip (both modes), N·m·s/rad
    /// (`damping_nms_per_rad`).
    pub damping_nms_per_rad: f64,
    /// Gravity compensation term on (`gravity_compensation`).
    pub gravity_compensation: bool,
    /// Link masses of the gravity model are multiplied by this (1: the arm
    /// file's; tests use a wrong one) (`gravity_mass_scale`).
    pub gravity_mass_scale: f64,
    /// The task term ramps in and out over this time, s (`reflect_ramp_s`).
    pub reflect_ramp_s: f64,
    /// The reflected grip force's magnitude is clipped here, N (`grip_force_max_n`).
    pub grip_force_max_n: f64,
    /// The reflected grip moment's magnitude is clipped here, N·m
    /// (`grip_moment_max_nm`).
    pub grip_moment_max_nm: f64,
    /// Largest change rate of each joint's total torque, N·m/s
    /// (`torque_rate_limit_nm_s`).
    pub torque_rate_limit_nm_s: [f64; FREFLEX_JOINTS],
    /// A slave wrench older than this ramps the task term out, s (`wrench_stale_s`).
    pub wrench_stale_s: f64,
    /// master-rt: a torque command older than this is stale, s (`torque_stale_s`).
    pub torque_stale_s: f64,
    /// master-rt: a stale torque command ramps to its own gravity-only
    /// torque (and a fresh one back) over this time, s (`fallback_ramp_s`).
    pub fallback_ramp_s: f64,
    /// A switch changes state after its raw value held this long, s
    /// (`switch_debounce_s`).
    pub switch_debounce_s: f64,
    /// Joint rates are the difference over this many samples
    /// (`velocity_window_samples`, 1..=[`MAX_VELOCITY_WINDOW`]).
    pub velocity_window: usize,
    /// R: the rotation from master axes to the slave's CRF axes
    /// (`command_rotation_euler_zyx_deg`, [γ, β, α] as in the arm files).
    pub command_rotation: UnitQuaternion<f64>,
}

/// A value that is wrong only in the context of the whole config, with its
/// key relative to the `[master]` table.
struct Invalid {
    key: String,
    message: String,
}

impl MasterConfig {
    /// Reads and parses `config/control.toml` at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<MasterConfig, ConfigError> {
        Self::from_document(&Document::read(path)?)
    }

    /// Parses `text` as if read from `file` (see [`MasterConfig::from_document`]).
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<MasterConfig, ConfigError> {
        Self::from_document(&Document::new(file.as_ref(), text))
    }

    /// Parses `config/control.toml`: its `[master]` table. Other top-level
    /// tables belong to the slave's controller and are not looked at; inside
    /// `[master]` every key is required and unknown keys are errors.
    pub fn from_document(doc: &Document) -> Result<MasterConfig, ConfigError> {
        let file: RawControlFile = doc.parse()?;
        let raw = file
            .master
            .ok_or_else(|| doc.error("master", "missing table [master]"))?;
        let config = raw.build(doc, "master")?;
        config
            .check()
            .map_err(|e| doc.error(&format!("master.{}", e.key), e.message))?;
        Ok(config)
    }

    /// This config with `overrides` (the `[control.master]` table of the
    /// scenario `doc`) applied on top, re-validated; errors name the
    /// scenario's file, key and line.
    pub fn with_overrides(
        &self,
        overrides: &MasterOverrides,
        doc: &Document,
    ) -> Result<MasterConfig, ConfigError> {
        let mut out = *self;
        overrides.apply(&mut out);
        out.check()
            .map_err(|e| doc.error(&format!("{}.{}", MasterOverrides::PREFIX, e.key), e.message))?;
        Ok(out)
    }

    /// Checks every value (a config built in code); the error names `origin`
    /// and the key relative to `[master]`.
    pub fn validate(&self, origin: impl AsRef<Path>) -> Result<(), ConfigError> {
        self.check()
            .map_err(|e| ConfigError::new(origin, format!("master.{}", e.key), e.message))
    }

    /// The checks of every value. Parsed values already passed their types'
    /// checks; a config changed in code may not have, and the relations
    /// between values are checked only here.
    fn check(&self) -> Result<(), Invalid> {
        let bad = |key: String, message: String| Err(Invalid { key, message });
        let non_negative = [
            ("force_scale", self.force_scale),
            ("moment_scale", self.moment_scale),
            ("rate_deadband_m", self.rate_deadband_m),
            ("rate_deadband_deg", self.rate_deadband_rad / DEG),
            ("rtc_force_n", self.rtc_force_n),
            ("wall_stiffness_n_per_m", self.wall_stiffness_n_per_m),
            ("damping_ns_per_m", self.damping_ns_per_m),
            ("damping_nms_per_rad", self.damping_nms_per_rad),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(
                    name.into(),
                    format!("expected a finite number >= 0, got {v}"),
                );
            }
        }
        for (i, &s) in self.rate_scale.iter().enumerate() {
            if !(s.is_finite() && s >= 0.0) {
                return bad(
                    format!("rate_scale[{i}]"),
                    format!("expected a finite scale >= 0, got {s}"),
                );
            }
        }
        let positive = [
            ("rate_max_m_s", self.rate_max_linear),
            ("rate_max_deg_s", self.rate_max_angular / DEG),
            ("pose_scale", self.pose_scale),
            ("pose_rotation_scale", self.pose_rotation_scale),
            ("rtc_radius_m", self.rtc_radius_m),
            ("gravity_mass_scale", self.gravity_mass_scale),
            ("reflect_ramp_s", self.reflect_ramp_s),
            ("grip_force_max_n", self.grip_force_max_n),
            ("grip_moment_max_nm", self.grip_moment_max_nm),
            ("wrench_stale_s", self.wrench_stale_s),
            ("torque_stale_s", self.torque_stale_s),
            ("fallback_ramp_s", self.fallback_ramp_s),
            ("switch_debounce_s", self.switch_debounce_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(
                    name.into(),
                    format!("expected a finite number > 0, got {v}"),
                );
            }
        }
        for (i, &r) in self.torque_rate_limit_nm_s.iter().enumerate() {
            if !(r.is_finite() && r > 0.0) {
                return bad(
                    format!("torque_rate_limit_nm_s[{i}]"),
                    format!("expected a finite rate > 0 N·m/s, got {r}"),
                );
            }
        }
        if !(1..=MAX_VELOCITY_WINDOW).contains(&self.velocity_window) {
            return bad(
                "velocity_window_samples".into(),
                format!(
                    "expected a whole number of samples in 1..={MAX_VELOCITY_WINDOW}, got {}",
                    self.velocity_window
                ),
            );
        }
        let q = self.command_rotation.quaternion();
        if !(q.coords.iter().all(|c| c.is_finite()) && (q.norm() - 1.0).abs() < 1e-9) {
            return bad(
                "command_rotation_euler_zyx_deg".into(),
                "expected a rotation (finite angles)".into(),
            );
        }
        Ok(())
    }
}

/// The velocity window: a whole number of samples (range checked with the config).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Samples(usize);

impl<'de> Deserialize<'de> for Samples {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        reflex_config::units::checked_number(d, |v| {
            if v.fract() == 0.0 && (1.0..=MAX_VELOCITY_WINDOW as f64).contains(&v) {
                Ok(Samples(v as usize))
            } else {
                Err(format!(
                    "expected a whole number of samples in 1..={MAX_VELOCITY_WINDOW}, got {v}"
                ))
            }
        })
    }
}

/// A scenario's `[control.master]` table: any subset of the `[master]` keys
/// of `config/control.toml`, applied with [`MasterConfig::with_overrides`].
/// The scenario's parser deserializes it in place; every value is checked by
/// its type while parsing.
#[derive(Deserialize, Clone, Debug, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct MasterOverrides {
    mode: Option<MasterMode>,
    force_scale: Option<NonNegative>,
    moment_scale: Option<NonNegative>,
    rate_scale: Option<[NonNegative; 6]>,
    rate_deadband_m: Option<NonNegative>,
    rate_deadband_deg: Option<NonNegative>,
    rate_max_m_s: Option<Positive>,
    rate_max_deg_s: Option<Positive>,
    pose_scale: Option<Positive>,
    pose_rotation_scale: Option<Positive>,
    rtc_force_n: Option<NonNegative>,
    rtc_radius_m: Option<Positive>,
    wall_stiffness_n_per_m: Option<NonNegative>,
    damping_ns_per_m: Option<NonNegative>,
    damping_nms_per_rad: Option<NonNegative>,
    gravity_compensation: Option<bool>,
    gravity_mass_scale: Option<Positive>,
    reflect_ramp_s: Option<Seconds>,
    grip_force_max_n: Option<Positive>,
    grip_moment_max_nm: Option<Positive>,
    torque_rate_limit_nm_s: Option<[Positive; FREFLEX_JOINTS]>,
    wrench_stale_s: Option<Seconds>,
    torque_stale_s: Option<Seconds>,
    fallback_ramp_s: Option<Seconds>,
    switch_debounce_s: Option<Seconds>,
    velocity_window_samples: Option<Samples>,
    command_rotation_euler_zyx_deg: Option<[Deg; 3]>,
}

#[derive(Deserialize)]
struct RawControlFile {
    master: Option<MasterOverrides>,
}

fn rotation(gba: [Deg; 3]) -> UnitQuaternion<f64> {
    let r = rotation_from_euler_zyx(&Vector3::from(gba.map(Deg::rad)));
    UnitQuaternion::from_rotation_matrix(&r)
}

impl MasterOverrides {
    /// Where the table sits in a scenario file.
    pub const PREFIX: &'static str = "control.master";

    /// True when no key is overridden.
    pub fn is_empty(&self) -> bool {
        *self == MasterOverrides::default()
    }

    /// The complete config from a `[master]` table (at `prefix` of `doc`),
    /// where every key is required.
    fn build(&self, doc: &Document, prefix: &str) -> Result<MasterConfig, ConfigError> {
        fn need<T: Copy>(v: Option<T>, doc: &Document, key: &str) -> Result<T, ConfigError> {
            v.ok_or_else(|| doc.error(key, "missing key"))
        }
        let k = |f: &str| format!("{prefix}.{f}");
        let num = |v: Option<NonNegative>, f: &str| need(v, doc, &k(f)).map(NonNegative::get);
        let pos = |v: Option<Positive>, f: &str| need(v, doc, &k(f)).map(Positive::get);
        let secs = |v: Option<Seconds>, f: &str| need(v, doc, &k(f)).map(Seconds::get);
        Ok(MasterConfig {
            mode: need(self.mode, doc, &k("mode"))?,
            force_scale: num(self.force_scale, "force_scale")?,
            moment_scale: num(self.moment_scale, "moment_scale")?,
            rate_scale: Vector6::from(values(need(self.rate_scale, doc, &k("rate_scale"))?)),
            rate_deadband_m: num(self.rate_deadband_m, "rate_deadband_m")?,
            rate_deadband_rad: num(self.rate_deadband_deg, "rate_deadband_deg")? * DEG,
            rate_max_linear: pos(self.rate_max_m_s, "rate_max_m_s")?,
            rate_max_angular: pos(self.rate_max_deg_s, "rate_max_deg_s")? * DEG,
            pose_scale: pos(self.pose_scale, "pose_scale")?,
            pose_rotation_scale: pos(self.pose_rotation_scale, "pose_rotation_scale")?,
            rtc_force_n: num(self.rtc_force_n, "rtc_force_n")?,
            rtc_radius_m: pos(self.rtc_radius_m, "rtc_radius_m")?,
            wall_stiffness_n_per_m: num(self.wall_stiffness_n_per_m, "wall_stiffness_n_per_m")?,
            damping_ns_per_m: num(self.damping_ns_per_m, "damping_ns_per_m")?,
            damping_nms_per_rad: num(self.damping_nms_per_rad, "damping_nms_per_rad")?,
            gravity_compensation: need(self.gravity_compensation, doc, &k("gravity_compensation"))?,
            gravity_mass_scale: pos(self.gravity_mass_scale, "gravity_mass_scale")?,
            reflect_ramp_s: secs(self.reflect_ramp_s, "reflect_ramp_s")?,
            grip_force_max_n: pos(self.grip_force_max_n, "grip_force_max_n")?,
            grip_moment_max_nm: pos(self.grip_moment_max_nm, "grip_moment_max_nm")?,
            torque_rate_limit_nm_s: values(need(
                self.torque_rate_limit_nm_s,
                doc,
                &k("torque_rate_limit_nm_s"),
            )?),
            wrench_stale_s: secs(self.wrench_stale_s, "wrench_stale_s")?,
            torque_stale_s: secs(self.torque_stale_s, "torque_stale_s")?,
            fallback_ramp_s: secs(self.fallback_ramp_s, "fallback_ramp_s")?,
            switch_debounce_s: secs(self.switch_debounce_s, "switch_debounce_s")?,
            velocity_window: need(
                self.velocity_window_samples,
                doc,
                &k("velocity_window_samples"),
            )?
            .0,
            command_rotation: rotation(need(
                self.command_rotation_euler_zyx_deg,
                doc,
                &k("command_rotation_euler_zyx_deg"),
            )?),
        })
    }

    /// Sets every key present (the caller validates the result).
    fn apply(&self, c: &mut MasterConfig) {
        fn set<T: Copy, U>(slot: &mut U, v: Option<T>, f: impl FnOnce(T) -> U) {
            if let Some(v) = v {
                *slot = f(v);
            }
        }
        set(&mut c.mode, self.mode, |v| v);
        set(&mut c.force_scale, self.force_scale, NonNegative::get);
        set(&mut c.moment_scale, self.moment_scale, NonNegative::get);
        set(&mut c.rate_scale, self.rate_scale, |v| {
            Vector6::from(values(v))
        });
        set(
            &mut c.rate_deadband_m,
            self.rate_deadband_m,
            NonNegative::get,
        );
        set(&mut c.rate_deadband_rad, self.rate_deadband_deg, |v| {
            v.get() * DEG
        });
        set(&mut c.rate_max_linear, self.rate_max_m_s, Positive::get);
        set(&mut c.rate_max_angular, self.rate_max_deg_s, |v| {
            v.get() * DEG
        });
        set(&mut c.pose_scale, self.pose_scale, Positive::get);
        set(
            &mut c.pose_rotation_scale,
            self.pose_rotation_scale,
            Positive::get,
        );
        set(&mut c.rtc_force_n, self.rtc_force_n, NonNegative::get);
        set(&mut c.rtc_radius_m, self.rtc_radius_m, Positive::get);
        set(
            &mut c.wall_stiffness_n_per_m,
            self.wall_stiffness_n_per_m,
            NonNegative::get,
        );
        set(
            &mut c.damping_ns_per_m,
            self.damping_ns_per_m,
            NonNegative::get,
        );
        set(
            &mut c.damping_nms_per_rad,
            self.damping_nms_per_rad,
            NonNegative::get,
        );
        set(
            &mut c.gravity_compensation,
            self.gravity_compensation,
            |v| v,
        );
        set(
            &mut c.gravity_mass_scale,
            self.gravity_mass_scale,
            Positive::get,
        );
        set(&mut c.reflect_ramp_s, self.reflect_ramp_s, Seconds::get);
        set(
            &mut c.grip_force_max_n,
            self.grip_force_max_n,
            Positive::get,
        );
        set(
            &mut c.grip_moment_max_nm,
            self.grip_moment_max_nm,
            Positive::get,
        );
        set(
            &mut c.torque_rate_limit_nm_s,
            self.torque_rate_limit_nm_s,
            values,
        );
        set(&mut c.wrench_stale_s, self.wrench_stale_s, Seconds::get);
        set(&mut c.torque_stale_s, self.torque_stale_s, Seconds::get);
        set(&mut c.fallback_ramp_s, self.fallback_ramp_s, Seconds::get);
        set(
            &mut c.switch_debounce_s,
            self.switch_debounce_s,
            Seconds::get,
        );
        set(&mut c.velocity_window, self.velocity_window_samples, |v| {
            v.0
        });
        set(
            &mut c.command_rotation,
            self.command_rotation_euler_zyx_deg,
            rotation,
        );
    }
}
