//! JR3 wrist force/torque sensor model (docs/architecture.md §7): raw counts → decoupling
//! matrix → full-scale scaling → bias (tare) → low-pass filter → wrench in S,
//! transformed to MRF and CRF, with payload gravity compensation and
//! saturation / stale flags.
//!
//! Pure math over nalgebra fixed-size types: no I/O, no iceoryx2, no heap in
//! the per-sample path. The sim uses [`Jr3Calibration::wrench_to_counts`] to
//! produce raw counts; the reader uses the same calibration the other way.
//!
//! Conventions, each documented where it is implemented:
//! - counts ↔ load: [`calibration`] (16384 counts = full scale by default);
//! - the sensor reads the *load* (tool side on sensor); every reported
//!   wrench is the one the slave exerts ON the environment: [`frames`];
//! - payload weight with a general centre of mass: [`gravity`];
//! - the order of the per-sample chain, and why the bias is subtracted after
//!   the (linear, unit-DC-gain) filter: [`pipeline`];
//! - status bits (the `reflex_msgs::Wrench` word, one definition in
//!   `reflex-status`): [`status`].

pub mod calibration;
pub mod config;
pub mod filter;
pub mod frames;
pub mod gravity;
pub mod pipeline;
pub mod status;
pub mod tare;

pub use calibration::{Jr3Calibration, MAX_COUNT_LIMIT, MAX_DECOUPLING_CONDITION};
pub use config::{FilterConfig, Jr3Config, MIN_STUCK_AFTER_SAMPLES, TareConfig};
pub use filter::{Biquad, LowPass6};
pub use frames::{
    Jr3Frames, exerted_from_load, load_from_exerted, wrench_mrf_to_crf, wrench_s_to_mrf,
};
pub use gravity::{Payload, STANDARD_GRAVITY};
pub use pipeline::{Jr3Error, Jr3Output, Jr3Pipeline, Jr3Sample};
/// The error of every JR3 configuration check (file, key, line, message).
pub use reflex_config::ConfigError;
pub use tare::Tare;
