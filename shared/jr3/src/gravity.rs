//! Payload gravity compensation with a general centre of mass.
//!
//! The payload (everything outboard of the sensor: gripper, tool) of mass m
//! with its centre of mass at c (in S) hangs on the sensor. Gravity is
//! −g ẑ_world with g = 9.80665 m/s². In S axes its weight is
//! f = m · ˢR_W · (0, 0, −g) and, applied at c, it loads the sensor with the
//! moment n = c × f about the S origin. Quasi-static: the payload's inertial
//! forces under acceleration are not modelled.

use nalgebra::{UnitQuaternion, Vector3, Vector6};

use reflex_config::ConfigError;

/// Standard gravity (m/s²).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The payload carried by the sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Payload {
    mass_kg: f64,
    com_in_s: Vector3<f64>,
}

impl Payload {
    /// Validates mass ≥ 0 and a finite COM (m, in S). Errors name
    /// `payload.mass_kg` / `payload.com_m[i]` of the file `origin`.
    pub fn new(mass_kg: f64, com_in_s: Vector3<f64>, origin: &str) -> Result<Self, ConfigError> {
        if !(mass_kg.is_finite() && mass_kg >= 0.0) {
            return Err(ConfigError::new(
                origin,
                "payload.mass_kg",
                format!("expected a finite mass ≥ 0 kg, got {mass_kg}"),
            ));
        }
        if let Some(i) = com_in_s.iter().position(|v| !v.is_finite()) {
            return Err(ConfigError::new(
                origin,
                format!("payload.com_m[{i}]"),
                format!("expected a finite number (m, in S), got {}", com_in_s[i]),
            ));
        }
        // A finite mass and COM can still weigh ±∞ (mass near f64::MAX) or
        // turn ∞ in the moment c × f: then every sample would be refused as
        // if its pose were broken. The factor 2 leaves room for rounding.
        let weight = STANDARD_GRAVITY * mass_kg;
        let moment = weight * com_in_s.abs().sum();
        if !(2.0 * weight).is_finite() || !(2.0 * moment).is_finite() {
            let key = if (2.0 * weight).is_finite() {
                "payload.com_m"
            } else {
                "payload.mass_kg"
            };
            return Err(ConfigError::new(
                origin,
                key,
                format!(
                    "expected a payload whose weight and moment are finite: {mass_kg} kg at {} m \
                     weighs {weight:e} N with a moment up to {moment:e} N·m",
                    com_in_s.abs().sum()
                ),
            ));
        }
        Ok(Self { mass_kg, com_in_s })
    }

    /// No payload.
    pub fn none() -> Self {
        Self {
            mass_kg: 0.0,
            com_in_s: Vector3::zeros(),
        }
    }

    /// Mass (kg).
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Centre of mass in S (m).
    pub fn com_in_s(&self) -> &Vector3<f64> {
        &self.com_in_s
    }

    /// The payload's weight as a load on the sensor: `[f; c × f]` in S
    /// axes about the S origin, for S oriented as `world_from_s` (ᵂR_S).
    pub fn gravity_load_in_s(&self, world_from_s: &UnitQuaternion<f64>) -> Vector6<f64> {
        let g_world = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY * self.mass_kg);
        let f = world_from_s.inverse_transform_vector(&g_world);
        let n = self.com_in_s.cross(&f);
        Vector6::new(f.x, f.y, f.z, n.x, n.y, n.z)
    }
}
