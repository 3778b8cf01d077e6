//! `config/jr3.toml`: the sensor's calibration and the reader's processing
//! settings (filter, tare, payload, staleness). The sensor's mounting (Wrist →
//! S) is not here: it lives in the arm file (`config/arms/merlin.toml`).

use nalgebra::{Matrix6, Vector3, Vector6};
use reflex_config::{ConfigError, Document, Hz, NonNegative, Seconds};
use serde::Deserialize;

use crate::calibration::Jr3Calibration;
use crate::gravity::Payload;

/// Low-pass filter settings (`[filter]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterConfig {
    /// −3 dB frequency (Hz); must lie strictly between 0 and Nyquist.
    pub cutoff_hz: f64,
    /// The rate `process` is called at (Hz).
    pub sample_rate_hz: f64,
}

impl FilterConfig {
    /// Checks 0 < cutoff < sample_rate / 2, both finite. `origin` (a file
    /// path) starts every error; keys are those of `[filter]`.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let fs = self.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0) {
            return Err(ConfigError::new(
                origin,
                "filter.sample_rate_hz",
                format!("expected a finite rate > 0 Hz, got {fs}"),
            ));
        }
        let fc = self.cutoff_hz;
        if !(fc.is_finite() && fc > 0.0 && fc < 0.5 * fs) {
            return Err(ConfigError::new(
                origin,
                "filter.cutoff_hz",
                format!(
                    "expected a rate strictly between 0 and the Nyquist frequency {} Hz \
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
    /// Counts ↔ load (`[calibration]`).
    pub calibration: Jr3Calibration,
    /// Low-pass filter (`[filter]`).
    pub filter: FilterConfig,
    /// Bias estimation (`[tare]`).
    pub tare: TareConfig,
    /// What hangs on the sensor (`[payload]`).
    pub payload: Payload,
    /// A sample older than this (s) is flagged stale.
    pub stale_after_s: f64,
    /// `status.stuck_after_samples`: this many consecutive fresh samples
    /// with identical counts on all six channels mean a dead sensor (a live
    /// JR3 always shows count noise); `None` (the key absent): not checked,
    /// as a noise-free simulated sensor reads identical counts at rest.
    pub stuck_after_samples: Option<u32>,
}

/// The smallest `status.stuck_after_samples`: one sample is no run.
pub const MIN_STUCK_AFTER_SAMPLES: u32 = 2;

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

// Lists are vectors checked here, not arrays: toml drops the surplus items of
// a too-long fixed-size array without an error. Their items are plain numbers
// because `Jr3Calibration::new` and `Payload::new` check them and name the
// index (a serde error inside a list points at the whole list).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    count_full_scale: i64,
    count_limit: i64,
    full_scale: Vec<f64>,
    decoupling: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFilter {
    cutoff_hz: Hz,
    sample_rate_hz: Hz,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTare {
    samples: usize,
    at_startup: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPayload {
    mass_kg: NonNegative,
    com_m: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStatus {
    stale_after_s: Seconds,
    stuck_after_samples: Option<u32>,
}

impl Jr3Config {
    /// Parses and validates `config/jr3.toml`. `origin` (the file path)
    /// starts every error.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::from_document(&Document::new(origin, text))
    }

    /// Parses and validates the JR3 config `doc`; errors name its file, the
    /// key and the line.
    pub fn from_document(doc: &Document) -> Result<Self, ConfigError> {
        let raw: RawConfig = doc.parse()?;
        // The constructors below check values given in code too; their errors
        // name the key, and the document adds the line.
        let origin = doc.file().display().to_string();
        let located = |e: ConfigError| doc.locate(e, "");
        let count = |key: &str, v: i64| {
            i32::try_from(v)
                .map_err(|_| doc.error(key, format!("expected a 32-bit integer, got {v}")))
        };
        let length = |key: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(doc.error(key, format!("expected {want} entries, got {got}")))
            }
        };
        let c = &raw.calibration;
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
            &origin,
        )
        .map_err(located)?;
        let filter = FilterConfig {
            cutoff_hz: raw.filter.cutoff_hz.get(),
            sample_rate_hz: raw.filter.sample_rate_hz.get(),
        };
        filter.validate(&origin).map_err(located)?;
        if raw.tare.samples == 0 {
            return Err(doc.error("tare.samples", "expected an integer ≥ 1, got 0"));
        }
        if let Some(n) = raw.status.stuck_after_samples
            && n < MIN_STUCK_AFTER_SAMPLES
        {
            return Err(doc.error(
                "status.stuck_after_samples",
                format!(
                    "expected an integer ≥ {MIN_STUCK_AFTER_SAMPLES} (a run of identical samples), got {n}"
                ),
            ));
        }
        let payload = Payload::new(
            raw.payload.mass_kg.get(),
            Vector3::from_column_slice(&raw.payload.com_m),
            &origin,
        )
        .map_err(located)?;
        Ok(Self {
            sensor: raw.sensor,
            calibration,
            filter,
            tare: TareConfig {
                samples: raw.tare.samples,
                at_startup: raw.tare.at_startup,
            },
            payload,
            stale_after_s: raw.status.stale_after_s.get(),
            stuck_after_samples: raw.status.stuck_after_samples,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/jr3.toml");
        std::fs::read_to_string(path).expect("config/jr3.toml")
    }

    fn with_status(extra: &str) -> String {
        shipped().replace(
            "stale_after_s = 0.02",
            &format!("stale_after_s = 0.02\n{extra}"),
        )
    }

    #[test]
    fn stuck_after_samples_is_optional_and_at_least_two() {
        let c = Jr3Config::from_toml_str(&shipped(), "jr3.toml").unwrap();
        assert_eq!(c.stuck_after_samples, None);
        let c =
            Jr3Config::from_toml_str(&with_status("stuck_after_samples = 20"), "jr3.toml").unwrap();
        assert_eq!(c.stuck_after_samples, Some(20));
        let text = with_status("stuck_after_samples = 1");
        let e = Jr3Config::from_toml_str(&text, "jr3.toml").unwrap_err();
        assert_eq!(e.key, "status.stuck_after_samples", "{e}");
        let line = text
            .lines()
            .position(|l| l.starts_with("stuck_after_samples"))
            .unwrap()
            + 1;
        assert_eq!(e.line, Some(line), "{e}");
        assert!(e.message.contains("≥ 2"), "{e}");
        // Not an integer, or a misspelt key: refused by name too.
        let e = Jr3Config::from_toml_str(&with_status("stuck_after_samples = -3"), "jr3.toml")
            .unwrap_err();
        assert_eq!(e.key, "status.stuck_after_samples", "{e}");
        let e = Jr3Config::from_toml_str(&with_status("stuck_after_sample = 20"), "jr3.toml")
            .unwrap_err();
        assert!(e.to_string().contains("stuck_after_sample"), "{e}");
    }
}
