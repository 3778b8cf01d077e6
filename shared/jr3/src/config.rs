//! `config/jr3.toml`: the sensor's calibration and the reader's processing
//! settings (filter, tare, payload, staleness). The sensor's mounting (Wrist →
//! S) is not here: it lives in the arm file (`config/arms/merlin.toml`).

use nalgebra::{Matrix6, Vector3, Vector6};
use serde::Deserialize;

use crate::calibration::Jr3Calibration;
use crate::gravity::Payload;

/// A bad `config/jr3.toml` (or bad values given in code): names the origin
/// (file path), the key and what was expected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Jr3ConfigError {
    /// Not TOML, an unknown key, a missing key or a value of the wrong type
    /// (the message of the TOML parser names the key and shows the line).
    #[error("{origin}: {message}")]
    Syntax { origin: String, message: String },
    /// A value that parsed but is out of range.
    #[error("{origin}: `{key}` {problem}")]
    Invalid {
        origin: String,
        key: String,
        problem: String,
    },
}

/// Low-pass filter settings (`[filter]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterConfig {
    /// −3 dB frequency (Hz); must lie strictly between 0 and Nyquist.
    pub cutoff_hz: f64,
    /// The rate `process` is called at (Hz).
    pub sample_rate_hz: f64,
}

impl FilterConfig {
    /// Checks 0 < cutoff < sample_rate / 2, both finite.
    pub fn validate(&self, origin: &str) -> Result<(), Jr3ConfigError> {
        let invalid = |key: &str, problem: String| Jr3ConfigError::Invalid {
            origin: origin.to_owned(),
            key: key.to_owned(),
            problem,
        };
        let fs = self.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0) {
            return Err(invalid(
                "filter.sample_rate_hz",
                format!("must be a finite rate > 0 Hz, got {fs}"),
            ));
        }
        let fc = self.cutoff_hz;
        if !(fc.is_finite() && fc > 0.0 && fc < 0.5 * fs) {
            return Err(invalid(
                "filter.cutoff_hz",
                format!(
                    "must lie strictly between 0 and the Nyquist frequency {} Hz \
                     (sample_rate_hz / 2), got {fc}",
                    0.5 * fs
                ),
            ));
        }
        Ok(())
    }
}

/// Bias (tare) settings (`[tare]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TareConfig {
    /// Samples averaged per tare (≥ 1).
    pub samples: usize,
    /// Tare at start-up (the arm must be unloaded then).
    pub at_startup: bool,
}

/// Everything in `config/jr3.toml`.
#[derive(Clone, Debug, PartialEq)]
pub struct Jr3Config {
    /// Free-text sensor model label.
    pub sensor: String,
    pub calibration: Jr3Calibration,
    pub filter: FilterConfig,
    pub tare: TareConfig,
    pub payload: Payload,
    /// A sample older than this (s) is flagged stale.
    pub stale_after_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    sensor: String,
    calibration: RawCalibration,
    filter: RawFilter,
    tare: RawTare,
    payload: RawPayload,
    status: RawStatus,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    count_full_scale: i64,
    count_limit: i64,
    // Vectors, not arrays, so a wrong length gets an error naming the key
    // (the TOML parser's message shows only the offending line).
    full_scale: Vec<f64>,
    decoupling: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFilter {
    cutoff_hz: f64,
    sample_rate_hz: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTare {
    samples: i64,
    at_startup: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPayload {
    mass_kg: f64,
    com_m: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStatus {
    stale_after_s: f64,
}

impl Jr3Config {
    /// Parses and validates `config/jr3.toml`. `origin` (the file path)
    /// prefixes every error.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, Jr3ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| Jr3ConfigError::Syntax {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        let invalid = |key: &str, problem: String| Jr3ConfigError::Invalid {
            origin: origin.to_owned(),
            key: key.to_owned(),
            problem,
        };
        let count = |key: &str, v: i64| {
            i32::try_from(v).map_err(|_| invalid(key, format!("must fit in 32 bits, got {v}")))
        };
        let c = &raw.calibration;
        let length = |key: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(invalid(key, format!("must have {want} entries, got {got}")))
            }
        };
        length("calibration.full_scale", c.full_scale.len(), 6)?;
        length("calibration.decoupling", c.decoupling.len(), 6)?;
        for (r, row) in c.decoupling.iter().enumerate() {
            length(&format!("calibration.decoupling[{r}]"), row.len(), 6)?;
        }
        length("payload.com_m", raw.payload.com_m.len(), 3)?;
        let calibration = Jr3Calibration::new(
            Matrix6::from_fn(|r, k| c.decoupling[r][k]),
            Vector6::from_column_slice(&c.full_scale),
            count("calibration.count_full_scale", c.count_full_scale)?,
            count("calibration.count_limit", c.count_limit)?,
            origin,
        )?;
        let filter = FilterConfig {
            cutoff_hz: raw.filter.cutoff_hz,
            sample_rate_hz: raw.filter.sample_rate_hz,
        };
        filter.validate(origin)?;
        let samples = usize::try_from(raw.tare.samples)
            .ok()
            .filter(|n| *n >= 1)
            .ok_or_else(|| {
                invalid(
                    "tare.samples",
                    format!("must be an integer ≥ 1, got {}", raw.tare.samples),
                )
            })?;
        let payload = Payload::new(
            raw.payload.mass_kg,
            Vector3::from_column_slice(&raw.payload.com_m),
            origin,
        )?;
        let stale = raw.status.stale_after_s;
        if !(stale.is_finite() && stale > 0.0) {
            return Err(invalid(
                "status.stale_after_s",
                format!("must be a finite time > 0 s, got {stale}"),
            ));
        }
        Ok(Self {
            sensor: raw.sensor,
            calibration,
            filter,
            tare: TareConfig {
                samples,
                at_startup: raw.tare.at_startup,
            },
            payload,
            stale_after_s: stale,
        })
    }
}
