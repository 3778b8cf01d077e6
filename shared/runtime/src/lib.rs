//! The runtime every service runs on: iceoryx2 nodes with a per-system
//! prefix, typed zero-copy channels, the service harness and its clocks,
//! heartbeats, configuration, tracing and core pinning.

pub mod access;
pub mod channel;
pub mod clock;
pub mod config;
pub mod devices;
pub mod harness;
pub mod logging;
pub mod node;
pub mod owner_only;
pub mod pinning;
pub mod pooled;
pub mod recording_files;
pub mod stop;

pub use channel::{ChannelError, Publisher, Stamp, Subscriber};
pub use config::ClockMode;
pub use harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger, TriggerInput, TriggerSet,
};
pub use node::{SystemContext, SystemNode};
