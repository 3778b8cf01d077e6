//! One way to parse reflex configuration files.
//!
//! Every config file of the project (system, arms, control, JR3 calibration,
//! serial link, scenarios) is read through [`Document`]: serde does the
//! structure (`deny_unknown_fields` on every table), the validated newtypes of
//! [`units`] reject values that are wrong on their own (a negative period, a
//! NaN gain) and convert file units to SI, and semantic checks that need
//! context report through [`Document::error`]. Whatever the source, the error
//! is one [`ConfigError`] that reads `file: key: message (line N)`, with the key
//! path found by the parser rather than typed by hand.

mod clock;
mod document;
mod error;
mod keypath;
pub mod units;

pub use clock::ClockMode;
pub use document::Document;
pub use error::ConfigError;
pub use units::{Deg, Finite, Hz, MAX_SECONDS, Name, NonNegative, Positive, Seconds};

#[cfg(test)]
mod tests;
