//! Control laws of the reflex teleoperation runtime (docs/architecture.md §5). Pure math
//! over nalgebra fixed-size types: no I/O, no heap in any per-cycle path.
//!
//! The resolved-rate solver ([`ResolvedRate`]), the slave Cartesian
//! controller of paper Fig. 7 ([`SlaveController`]), and the master site's
//! cores of paper Fig. 8 ([`MasterRt`], [`ForceReflection`]).

pub mod config;
pub mod linalg;
pub mod master;
pub mod resolved_rate;
pub mod slave;
pub mod slave_config;

pub use config::{ConfigField, MAX_COND_THRESHOLD, ResolvedRateConfig, SolverConfigError};
pub use linalg::{SingularPivot, lu_solve};
pub use master::reflection::{
    DOMINANT_AXIS_HYSTERESIS, ForceReflection, NonFiniteState, ReflectionInputs, ReflectionOutputs,
    SlaveWrenchInput,
};
pub use master::rt::{
    MasterRt, MasterRtInputs, MasterRtOutputs, TeleopOutput, TorqueCommand, rt_status,
};
pub use master::{
    GripKinematics, Joints, MAX_VELOCITY_WINDOW, MasterConfig, MasterMode, MasterOverrides,
    MasterSetupError, SupervisorState,
};
pub use resolved_rate::{RateSolution, ResolvedRate, SolveError, SolvePath};
pub use slave::{
    EngageLimits, NonFiniteInput, OperatorCommand, QUATERNION_NORM_TOLERANCE, REPORTED_COND_MAX,
    SlaveController, SlaveFault, SlaveInputs, SlaveOutputs, SlaveSetupError, status,
};
pub use slave_config::{SlaveConfig, SlaveOverrides, SolverSettings};
