//! reflex-jr3-reader: the JR3 board's service (docs/architecture.md §1, §7; issue #4
//! item 4). Raw counts → `reflex_jr3::Jr3Pipeline` → `slave/<slave>/wrench`.
//!
//! - [`sensor`]: the [`ForceSensor`] device trait and the sim backend
//!   ([`SimJr3`], on `hw/jr3/raw`);
//! - [`reader`]: the pure per-sample step ([`Jr3Reader::step`]): tare on
//!   command (`slave/<slave>/jr3_command`, [`Jr3Reader::command`]) or at
//!   configured ticks, sample age → stale, fault verdict;
//! - [`pose`]: where ᶜT_M comes from (`slave/<slave>/state`, else the
//!   initial pose; never `sim/*`);
//! - [`bias_store`]: the run's bias, kept for a reader restarted mid-run;
//! - [`service`]: the harness shell and the entry point [`run`].

pub mod bias_store;
pub mod pose;
pub mod reader;
pub mod sensor;
pub mod service;

pub use pose::{PoseOrigin, PoseSource};
pub use reader::{
    CommandOutcome, Jr3Reader, ReaderFault, ReaderOutput, UNLOADED_FRACTION_OF_FULL_SCALE,
};
pub use sensor::{ForceSensor, RawSample, SensorError, SimJr3};
pub use service::{Jr3ReaderService, ReaderArgs, build_reader, load_reader, run};
