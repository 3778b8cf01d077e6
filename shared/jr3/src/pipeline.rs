//! The per-sample chain of the JR3 reader (docs/architecture.md §7).
//!
//! ```text
//! counts ─ calibration ─► load_s ─ − payload weight (current pose) ─► c
//!   c ─► tare averaging (while taring, good samples only)
//!   c ─► low-pass ─► − bias ─► negate ─► exerted in S ─► MRF ─► CRF
//! ```
//!
//! The bias is subtracted after the filter rather than before it. The
//! filter is linear with DC gain exactly 1, so for a constant bias the two
//! orders give the same output; this one makes a new tare take effect at
//! once instead of through a filter transient. The payload's weight is
//! removed before the filter, at the pose of the same sample, so rotating
//! the wrist does not leak a lagged gravity term into the output; and before
//! the tare, so a tare taken in any orientation holds the sensor offset only.

use nalgebra::{Isometry3, Vector6};

use crate::calibration::Jr3Calibration;
use reflex_config::ConfigError;

use crate::config::Jr3Config;
use crate::filter::LowPass6;
use crate::frames::{Jr3Frames, wrench_mrf_to_crf, wrench_s_to_mrf};
use crate::gravity::Payload;
use crate::status;
use crate::tare::Tare;

/// One raw sample, as the reader receives it on `hw/jr3/raw`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jr3Sample {
    /// Raw counts Fx, Fy, Fz, Mx, My, Mz.
    pub counts: [i32; 6],
    /// `Jr3Raw::status` bits ([`status::RAW_SATURATED`], [`status::RAW_SENSOR_ERROR`]).
    pub raw_status: u32,
    /// How old the sample is when processed (s), by the caller's clock.
    pub age_s: f64,
}

/// One processed sample. Wrenches are the ones the slave exerts ON the
/// environment (see [`crate::frames`]), `[f; n]` in N and N·m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jr3Output {
    /// The calibrated load on the sensor, in S (before payload, tare, filter).
    pub load_s: Vector6<f64>,
    /// The payload's weight as a load on the sensor at this pose, in S.
    pub gravity_load_s: Vector6<f64>,
    /// In S axes, about the S origin.
    pub s: Vector6<f64>,
    /// In MRF axes, about the MRF origin.
    pub mrf: Vector6<f64>,
    /// In CRF axes, about the MRF origin.
    pub crf: Vector6<f64>,
    /// Bit set of [`crate::status`] constants.
    pub status: u32,
}

/// A sample the pipeline refuses (its state is left untouched).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Jr3Error {
    /// A raw count lies beyond the calibration's count limit.
    #[error("JR3 raw channel {channel} reads {count} counts, beyond the count limit ±{limit}")]
    CountOutOfRange {
        /// Channel index, 0-based, in the order Fx, Fy, Fz, Mx, My, Mz.
        channel: usize,
        /// The raw count read.
        count: i32,
        /// The count limit: valid counts lie in ±`limit`.
        limit: i32,
    },
    /// An input to [`Jr3Pipeline::process`] was NaN or infinite, or made the wrench overflow.
    #[error("JR3 pipeline input `{input}` is not finite")]
    NonFinite {
        /// Name of the offending input (`age_s` or `crf_from_mrf`).
        input: &'static str,
    },
}

/// Calibration → payload compensation → tare → filter → frames, with status.
#[derive(Clone, Debug)]
pub struct Jr3Pipeline {
    calibration: Jr3Calibration,
    payload: Payload,
    tare: Tare,
    filter: LowPass6,
    frames: Jr3Frames,
    stale_after_s: f64,
}

fn isometry_is_finite(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
}

impl Jr3Pipeline {
    /// Builds the chain from `config/jr3.toml` and the arm's frames. Starts a
    /// tare at once when `tare.at_startup` is set. `origin` prefixes errors.
    pub fn new(config: &Jr3Config, frames: Jr3Frames, origin: &str) -> Result<Self, ConfigError> {
        let filter = LowPass6::from_config(&config.filter, origin)?;
        if !(isometry_is_finite(&frames.mrf_from_s) && isometry_is_finite(&frames.world_from_crf)) {
            return Err(ConfigError::new(
                origin,
                "frames",
                "expected finite ᴹT_S and ᵂT_C",
            ));
        }
        let mut tare = Tare::new(config.tare.samples);
        if config.tare.at_startup {
            tare.start();
        }
        Ok(Self {
            calibration: config.calibration,
            payload: config.payload,
            tare,
            filter,
            frames,
            stale_after_s: config.stale_after_s,
        })
    }

    /// Processes one raw sample with the current ᶜT_M (MRF in CRF, from the
    /// slave's forward kinematics). Allocation-free.
    pub fn process(
        &mut self,
        sample: &Jr3Sample,
        crf_from_mrf: &Isometry3<f64>,
    ) -> Result<Jr3Output, Jr3Error> {
        if sample.age_s.is_nan() || sample.age_s.is_infinite() {
            return Err(Jr3Error::NonFinite { input: "age_s" });
        }
        if !isometry_is_finite(crf_from_mrf) {
            return Err(Jr3Error::NonFinite {
                input: "crf_from_mrf",
            });
        }
        if let Some((channel, count)) = self.calibration.count_out_of_range(&sample.counts) {
            return Err(Jr3Error::CountOutOfRange {
                channel,
                count,
                limit: self.calibration.count_limit(),
            });
        }

        let mut bits = 0;
        if self.calibration.is_saturated(&sample.counts)
            || sample.raw_status & status::RAW_SATURATED != 0
        {
            bits |= status::SATURATED;
        }
        if sample.raw_status & status::RAW_SENSOR_ERROR != 0 {
            bits |= status::SENSOR_ERROR;
        }
        if sample.age_s > self.stale_after_s {
            bits |= status::STALE;
        }

        let load_s = self.calibration.counts_to_wrench(&sample.counts);
        let world_from_s = self.frames.world_from_s_rotation(crf_from_mrf);
        let gravity_load_s = self.payload.gravity_load_in_s(&world_from_s);
        let compensated = load_s - gravity_load_s;
        // Inputs are finite and bounded, so this holds unless a pose is so
        // large that products overflow; checked before any state changes.
        if !compensated.iter().all(|v| v.is_finite()) {
            return Err(Jr3Error::NonFinite {
                input: "crf_from_mrf",
            });
        }

        // A saturated or faulty sample would corrupt the bias.
        if bits & (status::SATURATED | status::SENSOR_ERROR) == 0 {
            self.tare.feed(&compensated);
        }
        let filtered = self.filter.step(&compensated);
        let s = -self.tare.remove(&filtered);
        let mrf = wrench_s_to_mrf(&self.frames.mrf_from_s, &s);
        let crf = wrench_mrf_to_crf(crf_from_mrf, &mrf);
        if !(mrf.iter().all(|v| v.is_finite()) && crf.iter().all(|v| v.is_finite())) {
            return Err(Jr3Error::NonFinite {
                input: "crf_from_mrf",
            });
        }

        if self.tare.is_tared() {
            bits |= status::TARED;
        }
        if self.tare.is_collecting() {
            bits |= status::TARING;
        }
        Ok(Jr3Output {
            load_s,
            gravity_load_s,
            s,
            mrf,
            crf,
            status: bits,
        })
    }

    /// Starts a tare (on command): the next `tare.samples` good samples are
    /// averaged; the sensor must be unloaded meanwhile.
    pub fn start_tare(&mut self) {
        self.tare.start();
    }

    /// Puts a bias measured earlier in force (see [`Tare::restore`]).
    pub fn restore_tare(&mut self, bias: Vector6<f64>) {
        self.tare.restore(bias);
    }

    /// Drops the bias (untared) and any tare in progress.
    pub fn reset_tare(&mut self) {
        self.tare.reset();
    }

    /// Restarts the filter from the next sample (e.g. after a gap in input).
    pub fn reset_filter(&mut self) {
        self.filter.reset();
    }

    /// The tare (bias) state.
    pub fn tare(&self) -> &Tare {
        &self.tare
    }

    /// The counts-to-wrench calibration of the sensor.
    pub fn calibration(&self) -> &Jr3Calibration {
        &self.calibration
    }

    /// The payload whose weight is removed from each sample.
    pub fn payload(&self) -> &Payload {
        &self.payload
    }

    /// The sensor frame in MRF (ᴹT_S) and the CRF in world (ᵂT_C).
    pub fn frames(&self) -> &Jr3Frames {
        &self.frames
    }

    /// The low-pass applied to the compensated load in S.
    pub fn filter(&self) -> &LowPass6 {
        &self.filter
    }

    /// Sample age (s) above which an output carries [`status::STALE`].
    pub fn stale_after_s(&self) -> f64 {
        self.stale_after_s
    }
}
