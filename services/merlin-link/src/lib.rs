//! reflex-merlin-link: the host end of the Merlin serial link
//! (docs/merlin-link.md) with the slave Cartesian controller of paper
//! Fig. 7 (docs/architecture.md §5–§7).
//!
//! - [`HostLink`]: the protocol state machine (handshake, anchoring,
//!   streaming, timeouts, fault latch and reset), pure;
//! - [`LinkCore`]: `HostLink` + `SlaveController`, one call per link cycle,
//!   pure and allocation-free;
//! - [`setup`]: arguments, files and the link-rate check;
//! - [`port`]: the `MerlinPort` device trait and its serial implementation;
//! - [`service`]: the process shell ([`run`], builtin `merlin-link`).

mod fault;
pub mod host;
mod link_core;
pub mod port;
pub mod service;
pub mod setup;

pub use crate::link_core::{LinkCore, LinkOutputs, LinkView, controller_cycle};
pub use host::{HostEvents, HostLink, LinkFault, LinkPhase, Measurement, TX_CAPACITY};
pub use port::{MerlinPort, SerialMerlinPort};
pub use service::{MerlinLinkService, run};
