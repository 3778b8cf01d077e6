//! Configuration of the resolved-rate solver, validated once at construction.

use core::fmt;

/// Largest accepted condition-number threshold. Singular values come from the
/// eigenvalues of the 6×6 J Jᵀ, whose condition number is the square of J's;
/// beyond ~1e6 (1e12 for J Jᵀ) the smallest eigenvalue approaches rounding
/// noise and the damping decision would be made on noise.
pub const MAX_COND_THRESHOLD: f64 = 1e6;

/// Tuning of [`crate::ResolvedRate`] for an arm with `N` joints.
///
/// Units: `length_scale` in m, `joint_rate_limits` in rad/s (m/s for a
/// prismatic joint); `max_damping` is in the units of the singular values of
/// the *scaled* Jacobian, which are dimensionless (it maps rad/s to task rates
/// in rad/s-equivalents), see [`crate::ResolvedRate`] for the scaling.
///
/// Guidance for the Merlin, from 5000 random in-limit configurations: with
/// L = 0.3–0.6 m the scaled condition number has median ≈ 30–36 and 10th
/// percentile ≈ 12–14, so a threshold of 50–100 keeps damping to the real
/// singular neighbourhoods.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolvedRateConfig<const N: usize> {
    /// Characteristic length L (m) dividing the linear rows of J and Ẋ so that
    /// 1 m/s of tool speed weighs like L rad/s of rotation. A natural choice is
    /// about the arm's reach to the wrist centre (Merlin: ~0.5–0.9 m).
    pub length_scale: f64,
    /// Condition number (2-norm, of the scaled Jacobian) above which damping
    /// starts; must lie in [1, [`MAX_COND_THRESHOLD`]].
    pub cond_threshold: f64,
    /// Damping λ reached at an exact singularity. Joint rates from the damped
    /// path are bounded by ‖Ẋ‖_scaled / (2λ).
    pub max_damping: f64,
    /// Speed fraction reached at an exact singularity, in (0, 1]; 1 disables
    /// the slow-down near singularities (the rate-limit scale remains).
    pub singular_speed_floor: f64,
    /// Per-joint rate limits, each finite and > 0.
    pub joint_rate_limits: [f64; N],
}

/// The configuration field a [`SolverConfigError`] refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigField {
    /// [`ResolvedRateConfig::length_scale`].
    LengthScale,
    /// [`ResolvedRateConfig::cond_threshold`].
    CondThreshold,
    /// [`ResolvedRateConfig::max_damping`].
    MaxDamping,
    /// [`ResolvedRateConfig::singular_speed_floor`].
    SingularSpeedFloor,
    /// One of [`ResolvedRateConfig::joint_rate_limits`].
    JointRateLimit(usize),
}

impl fmt::Display for ConfigField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::LengthScale => f.write_str("length_scale"),
            Self::CondThreshold => f.write_str("cond_threshold"),
            Self::MaxDamping => f.write_str("max_damping"),
            Self::SingularSpeedFloor => f.write_str("singular_speed_floor"),
            Self::JointRateLimit(i) => write!(f, "joint_rate_limits[{i}]"),
        }
    }
}

/// A solver setting outside its valid range (a value in code, not a file:
/// the file parsers turn it into a `reflex_config::ConfigError` at its key).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("resolved-rate config: `{field}` = {value} is invalid, expected {expected}")]
pub struct SolverConfigError {
    /// Which setting.
    pub field: ConfigField,
    /// Its value.
    pub value: f64,
    /// The valid range, in words.
    pub expected: &'static str,
}

fn check(
    field: ConfigField,
    value: f64,
    valid: bool,
    expected: &'static str,
) -> Result<(), SolverConfigError> {
    // `valid` is computed by comparisons that are all false for NaN, so a NaN
    // value is rejected by every rule below.
    if valid && value.is_finite() {
        Ok(())
    } else {
        Err(SolverConfigError {
            field,
            value,
            expected,
        })
    }
}

impl<const N: usize> ResolvedRateConfig<N> {
    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), SolverConfigError> {
        check(
            ConfigField::LengthScale,
            self.length_scale,
            self.length_scale > 0.0,
            "a finite length > 0 (m)",
        )?;
        check(
            ConfigField::CondThreshold,
            self.cond_threshold,
            self.cond_threshold >= 1.0 && self.cond_threshold <= MAX_COND_THRESHOLD,
            "a condition number in [1, 1e6]",
        )?;
        check(
            ConfigField::MaxDamping,
            self.max_damping,
            self.max_damping > 0.0,
            "a finite damping > 0",
        )?;
        check(
            ConfigField::SingularSpeedFloor,
            self.singular_speed_floor,
            self.singular_speed_floor > 0.0 && self.singular_speed_floor <= 1.0,
            "a speed fraction in (0, 1]",
        )?;
        for (i, &limit) in self.joint_rate_limits.iter().enumerate() {
            check(
                ConfigField::JointRateLimit(i),
                limit,
                limit > 0.0,
                "a finite joint rate limit > 0",
            )?;
        }
        Ok(())
    }
}
