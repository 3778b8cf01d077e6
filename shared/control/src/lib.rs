//! Control laws of the reflex teleoperation runtime (DESIGN §5). Pure math
//! over nalgebra fixed-size types: no I/O, no heap in any per-cycle path.
//!
//! This first part is the resolved-rate solver ([`ResolvedRate`]).

pub mod config;
pub mod linalg;
pub mod resolved_rate;

pub use config::{ConfigError, ConfigField, MAX_COND_THRESHOLD, ResolvedRateConfig};
pub use linalg::{SingularPivot, lu_solve};
pub use resolved_rate::{RateSolution, ResolvedRate, SolveError, SolvePath};
