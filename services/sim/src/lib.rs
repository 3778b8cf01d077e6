//! reflex-sim: the simulated world (docs/architecture.md §7): the slave half — the
//! Merlin's servo CPU and joint dynamics, the contact surfaces and the JR3 —
//! and the master half — the FreFlex exoskeleton and the operator's hand.
//!
//! Everything here is pure: [`SlaveWorld::step`] advances one servo period
//! from the host's bytes to the servo's bytes, the raw JR3 counts and the
//! truth, with no I/O, no clock and no heap allocation, deterministic given
//! the scenario's seed. The process shell ([`service`]: iceoryx2
//! publishing, the pseudo-terminal, the lockstep clock across the serial
//! link, pacing in realtime mode) wraps it; `reflex service sim` is [`run`].
//!
//! The scenario's `[world]` table (the types below from `reflex_scenario`)
//! is parsed with the rest of the scenario by `reflex_scenario::Scenario`.
//!
//! Modules:
//! - [`joints`]: joint dynamics and the PID loops;
//! - [`servo_cpu`]: the servo end of `docs/merlin-link.md`;
//! - [`mod@line`]: byte-time pacing of one direction of the serial line;
//! - [`contact`]: planes and boxes against the tool tip (MRF origin);
//! - [`jr3_model`]: contact wrench → load in S → raw counts;
//! - [`world`]: all of it, one tick at a time;
//! - [`freflex`]: the FreFlex, its amplifiers and pots, and the operator,
//!   one tick at a time (only when the scenario's command source is the master);
//! - [`inject`]: the scenario's serial fault script, applied at its ticks;
//! - [`pty`]: the pseudo-terminal the servo end is served on;
//! - [`service`]: the process shell under the harness;
//! - [`launch`]: `reflex service sim` (arguments, files, start-up).

pub mod catch_up;
pub mod contact;
pub mod freflex;
pub mod inject;
pub mod joints;
pub mod jr3_model;
pub mod launch;
pub mod line;
pub mod pty;
pub mod rng;
pub mod service;
pub mod servo_cpu;
pub mod world;

pub use contact::{BoxFace, ContactSample, ContactWorld, Surface};
pub use freflex::{FreflexOutputs, FreflexWorld};
pub use inject::FaultPlan;
pub use joints::{ArmDynamics, JointServos};
pub use jr3_model::{JR3_STATUS_SATURATED, JR3_STATUS_SENSOR_ERROR, Jr3Model, Jr3Reading};
pub use launch::{SimArgs, build_world, run};
pub use line::{LINE_QUEUE_BYTES, SerialLine};
pub use pty::{PtyError, SimPty};
pub use reflex_scenario::world::{
    FaultConfig, FaultKind, JointsConfig, Jr3SimConfig, MerlinConfig, PayloadConfig,
    PlanePlacement, ServoConfig, SurfaceConfig, SurfaceShape, WorldConfig,
};
pub use rng::NoiseRng;
pub use service::{MasterSetup, SimService, SimSetup};
pub use servo_cpu::{ServoCpu, ServoCpuConfig, ServoCpuStats, ServoMode};
pub use world::{MAX_TX_BYTES_PER_TICK, SlaveTruth, SlaveWorld, WorldOutputs};
