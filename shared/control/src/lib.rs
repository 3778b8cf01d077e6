//! Control laws of the reflex teleoperation runtime (docs/architecture.md §5). Pure math
//! over nalgebra fixed-size types: no I/O, no heap in any per-cycle path.
//!
//! The resolved-rate solver ([`ResolvedRate`]) and the slave Cartesian
//! controller of paper Fig. 7 ([`SlaveController`]).

pub mod config;
pub mod linalg;
pub mod resolved_rate;
pub mod slave;
pub mod slave_config;

pub use config::{ConfigField, MAX_COND_THRESHOLD, ResolvedRateConfig, SolverConfigError};
pub use linalg::{SingularPivot, lu_solve};
pub use resolved_rate::{RateSolution, ResolvedRate, SolveError, SolvePath};
pub use slave::{
    EngageLimits, NonFiniteInput, OperatorCommand, QUATERNION_NORM_TOLERANCE, REPORTED_COND_MAX,
    SlaveController, SlaveFault, SlaveInputs, SlaveOutputs, SlaveSetupError, status,
};
pub use slave_config::{SlaveConfig, SlaveOverrides, SolverSettings};
