//! Raw JR3 counts ↔ the load on the sensor, in S (docs/architecture.md §7: decoupling
//! matrix → full-scale scaling).
//!
//! # Convention (exact)
//!
//! Six raw channels `c = [c_fx, c_fy, c_fz, c_mx, c_my, c_mz]` (integer
//! counts, i16 range), a dimensionless 6×6 decoupling matrix `D` (row = output
//! axis, column = raw channel), the full scale per axis `fs` (N, N, N, N·m,
//! N·m, N·m) and `count_full_scale` (the count that stands for full scale,
//! 16384 on the JR3 DSP boards):
//!
//! ```text
//! load_i = fs_i · Σ_j D_ij · c_j / count_full_scale
//! ```
//!
//! so with `D = I` a count of `count_full_scale` on one channel is exactly
//! the full-scale load on that axis. The inverse
//! `c = count_full_scale · D⁻¹ · (load ./ fs)` is rounded to the nearest
//! integer (half away from zero) and clamped to `±count_limit`; any channel
//! whose exact value reaches the limit marks the sample saturated.
//!
//! The load is the wrench that the tool side applies *to the sensor*, force
//! and moment about the S origin in S axes (what a strain-gauge sensor
//! reads): the environment's reaction on the tool plus the payload's weight.
//! See [`crate::frames`] for the sign flip to the wrench the slave exerts on
//! the environment.

use nalgebra::{Matrix6, Vector6};

use reflex_config::ConfigError;

use crate::config::Jr3Config;

/// Largest raw count magnitude a JR3 channel can carry (16-bit words).
pub const MAX_COUNT_LIMIT: i32 = 32767;

/// Decoupling matrices worse conditioned than this are rejected: their
/// inverse (used by the sim) would amplify rounding into whole counts.
pub const MAX_DECOUPLING_CONDITION: f64 = 1.0e6;

/// The sensor's calibration: decoupling matrix, full scale and count limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jr3Calibration {
    decoupling: Matrix6<f64>,
    full_scale: Vector6<f64>,
    count_full_scale: i32,
    count_limit: i32,
    /// diag(fs) · D / count_full_scale.
    load_per_count: Matrix6<f64>,
    /// Its inverse: count_full_scale · D⁻¹ · diag(1 / fs).
    counts_per_load: Matrix6<f64>,
}

impl Jr3Calibration {
    /// Builds and validates a calibration. `origin` names where the values
    /// came from (a file path, or e.g. `"sim"`) and prefixes every error;
    /// keys are named as in `config/jr3.toml`'s `[calibration]` table.
    pub fn new(
        decoupling: Matrix6<f64>,
        full_scale: Vector6<f64>,
        count_full_scale: i32,
        count_limit: i32,
        origin: &str,
    ) -> Result<Self, ConfigError> {
        let invalid = |key: String, message: String| ConfigError::new(origin, key, message);
        for (i, v) in full_scale.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0) {
                return Err(invalid(
                    format!("calibration.full_scale[{i}]"),
                    format!("expected a finite number > 0 (N or N·m), got {v}"),
                ));
            }
        }
        if count_full_scale <= 0 || count_full_scale > MAX_COUNT_LIMIT {
            return Err(invalid(
                "calibration.count_full_scale".into(),
                format!("expected an integer in 1..={MAX_COUNT_LIMIT}, got {count_full_scale}"),
            ));
        }
        if count_limit <= 0 || count_limit > MAX_COUNT_LIMIT {
            return Err(invalid(
                "calibration.count_limit".into(),
                format!("expected an integer in 1..={MAX_COUNT_LIMIT}, got {count_limit}"),
            ));
        }
        for r in 0..6 {
            for c in 0..6 {
                let v = decoupling[(r, c)];
                if !v.is_finite() {
                    return Err(invalid(
                        format!("calibration.decoupling[{r}][{c}]"),
                        format!("expected a finite number, got {v}"),
                    ));
                }
            }
        }
        let sv = decoupling.singular_values();
        let (max, min) = (sv.max(), sv.min());
        if !(min > 0.0 && max / min <= MAX_DECOUPLING_CONDITION) {
            return Err(invalid(
                "calibration.decoupling".into(),
                format!(
                    "expected an invertible matrix (condition number ≤ {MAX_DECOUPLING_CONDITION:e}); \
                     singular values range {min:e} … {max:e}"
                ),
            ));
        }
        let scale = Matrix6::from_diagonal(&full_scale) / f64::from(count_full_scale);
        let load_per_count = scale * decoupling;
        // Each value finite is not enough: full_scale near f64::MAX with
        // cross-coupling decodes in-range counts to ±∞. The largest reading
        // (±count_limit on every channel, worst signs) bounds every decoded
        // load; the factor 2 leaves room for the rounding of the sums.
        for (i, row) in load_per_count.row_iter().enumerate() {
            let largest = row.iter().map(|v| v.abs()).sum::<f64>() * f64::from(count_limit);
            if !(2.0 * largest).is_finite() {
                return Err(invalid(
                    format!("calibration.full_scale[{i}]"),
                    format!(
                        "expected a full scale whose largest reading is finite: \
                         full_scale[{i}] · Σ_j |decoupling[{i}][j]| · count_limit / count_full_scale \
                         overflows ({v} · {largest:e})",
                        v = full_scale[i]
                    ),
                ));
            }
        }
        let Some(counts_per_load) = load_per_count.try_inverse() else {
            return Err(invalid(
                "calibration.decoupling".into(),
                "expected a matrix still invertible after full-scale scaling".into(),
            ));
        };
        Ok(Self {
            decoupling,
            full_scale,
            count_full_scale,
            count_limit,
            load_per_count,
            counts_per_load,
        })
    }

    /// Parses `config/jr3.toml` (the whole file is validated) and returns its
    /// calibration. `origin` (the file path) starts every error.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Jr3Config::from_toml_str(text, origin).map(|c| c.calibration)
    }

    /// Raw counts → load on the sensor in S (N, N·m). Counts outside the
    /// limit are converted as given; [`Self::count_out_of_range`] finds them.
    pub fn counts_to_wrench(&self, counts: &[i32; 6]) -> Vector6<f64> {
        let c = Vector6::from_fn(|i, _| f64::from(counts[i]));
        self.load_per_count * c
    }

    /// Load on the sensor in S → raw counts, rounded to integers and clamped
    /// to ±count_limit; `true` when any channel reached the limit (or a
    /// component was not finite, which is mapped to the limit as well, so a
    /// broken model is never reported as a valid small reading).
    pub fn wrench_to_counts(&self, wrench: &Vector6<f64>) -> ([i32; 6], bool) {
        let exact = self.counts_per_load * wrench;
        let limit = f64::from(self.count_limit);
        let mut counts = [0i32; 6];
        let mut saturated = false;
        for (out, x) in counts.iter_mut().zip(exact.iter()) {
            let r = if x.is_nan() { limit } else { x.round() };
            if r.abs() >= limit {
                saturated = true;
            }
            // Clamped to ±count_limit ≤ 32767 first, so the cast is exact.
            *out = r.clamp(-limit, limit) as i32;
        }
        (counts, saturated)
    }

    /// Whether any raw channel sits at (or beyond) the count limit.
    pub fn is_saturated(&self, counts: &[i32; 6]) -> bool {
        counts
            .iter()
            .any(|c| c.unsigned_abs() >= self.count_limit.unsigned_abs())
    }

    /// The first channel whose count lies beyond ±count_limit (impossible for
    /// a real board: a corrupt sample), with its value.
    pub fn count_out_of_range(&self, counts: &[i32; 6]) -> Option<(usize, i32)> {
        counts
            .iter()
            .enumerate()
            .find(|(_, c)| c.unsigned_abs() > self.count_limit.unsigned_abs())
            .map(|(i, c)| (i, *c))
    }

    /// The decoupling matrix D (dimensionless).
    pub fn decoupling(&self) -> &Matrix6<f64> {
        &self.decoupling
    }

    /// Full scale per axis (N, N, N, N·m, N·m, N·m).
    pub fn full_scale(&self) -> &Vector6<f64> {
        &self.full_scale
    }

    /// The count that stands for full scale.
    pub fn count_full_scale(&self) -> i32 {
        self.count_full_scale
    }

    /// The largest count magnitude; a channel there is saturated.
    pub fn count_limit(&self) -> i32 {
        self.count_limit
    }

    /// diag(fs) · D / count_full_scale: load per count.
    pub fn load_per_count(&self) -> &Matrix6<f64> {
        &self.load_per_count
    }

    /// Its inverse: counts per unit load.
    pub fn counts_per_load(&self) -> &Matrix6<f64> {
        &self.counts_per_load
    }
}
