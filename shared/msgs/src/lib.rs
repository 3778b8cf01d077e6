//! Sample types, the fixed-capacity text type and the channel registry shared
//! by every reflex service (docs/architecture.md §3).
//!
//! Every sample is a `#[repr(C)]` [`ZeroCopySend`]
//! struct that starts with a [`Header`], is `Copy`, and is zeroed by `Default`.
//! Its iceoryx2 type name is versioned (`reflex_msgs::Wrench@v1`), so a build
//! with a different layout fails to open the channel instead of misreading it.

pub mod registry;
pub mod text;
pub mod types;

pub use registry::{ChannelKind, ChannelSpec, Instances, Qos, RegistryError};
pub use text::FixedText;
pub use types::*;

use iceoryx2::prelude::ZeroCopySend;

/// A sample type of the registry: knows its channel kind, its versioned type
/// name, and where its header is.
pub trait Sample: ZeroCopySend + Copy + Default + core::fmt::Debug + Send + 'static {
    /// The one registry channel kind carrying this type.
    const KIND: ChannelKind;
    /// Versioned iceoryx2 type name; equal to the `#[type_name]` attribute.
    const TYPE_NAME: &'static str;
    /// The sample's header (seq, tick, stamps).
    fn header(&self) -> &Header;
    /// The header, mutable: the publisher fills it in before sending.
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_sample {
    ($($ty:ident => $kind:ident, $name:literal;)*) => {$(
        impl Sample for $ty {
            const KIND: ChannelKind = ChannelKind::$kind;
            const TYPE_NAME: &'static str = $name;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    )*};
}

impl_sample! {
    FreflexIo => FreflexIo, "reflex_msgs::FreflexIo@v1";
    MotorCommand => MotorCommand, "reflex_msgs::MotorCommand@v1";
    Jr3Raw => Jr3Raw, "reflex_msgs::Jr3Raw@v1";
    MasterState => MasterState, "reflex_msgs::MasterState@v2";
    MasterTorque => MasterTorque, "reflex_msgs::MasterTorque@v1";
    TeleopCommand => TeleopCommand, "reflex_msgs::TeleopCommand@v1";
    Wrench => SlaveWrench, "reflex_msgs::Wrench@v1";
    Jr3Command => Jr3Command, "reflex_msgs::Jr3Command@v1";
    SlaveState => SlaveState, "reflex_msgs::SlaveState@v2";
    SystemState => SystemState, "reflex_msgs::SystemState@v1";
    Health => Health, "reflex_msgs::Health@v1";
    SimTruth => SimTruth, "reflex_msgs::SimTruth@v2";
}

#[cfg(test)]
mod tests;
