//! reflex-master-rt: the FreFlex master's real-time unit (paper Fig. 8), a
//! thin shell over [`reflex_control::MasterRt`].
//!
//! - [`device`]: the [`FreflexIo`] device trait (read the pots and switches,
//!   write the motor torques) and its sim backend ([`SimFreflexIo`], on
//!   `hw/{master}/io` and `hw/{master}/motor`);
//! - [`setup`]: the service's arguments and files (`control.toml` with the
//!   scenario's `[control.master]`, the master's arm file);
//! - [`service`]: the harness shell and the entry point [`run`].

pub mod device;
pub mod service;
pub mod setup;

pub use device::{FreflexIo, IoError, IoSample, SimFreflexIo};
pub use service::{LOCKSTEP_TORQUE_WAIT, MasterRtService, run};
pub use setup::{MasterArgs, MasterFiles, MasterSetup, load};
