//! The device interface of the JR3 (docs/architecture.md §1: one trait per device, the
//! simulated one the default) and its sim backend on `hw/jr3/raw`.

use reflex_msgs::Jr3Raw;
use reflex_runtime::harness::Trigger;
use reflex_runtime::{ChannelError, Subscriber, SystemNode};

/// One raw sample as the board delivers it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RawSample {
    /// Control tick the sample belongs to.
    pub tick: u64,
    /// When the sample was taken, ns of the system clock.
    pub stamp_ns: u64,
    /// Raw counts Fx, Fy, Fz, Mx, My, Mz.
    pub counts: [i32; 6],
    /// `Jr3Raw::STATUS_*` bits.
    pub status: u32,
}

impl From<&Jr3Raw> for RawSample {
    fn from(r: &Jr3Raw) -> Self {
        Self {
            tick: r.header.tick,
            stamp_ns: r.header.stamp_ns,
            counts: r.counts,
            status: r.status,
        }
    }
}

/// Why a read gave no sample.
#[derive(Debug, thiserror::Error)]
pub enum SensorError {
    /// Nothing new since the last read (not a fault by itself: staleness is
    /// judged from the sample stamps and the supervisor's trigger watchdog).
    #[error("no new JR3 sample")]
    NoSample,
    /// The raw-sample channel failed.
    #[error(transparent)]
    Channel(#[from] ChannelError),
}

/// A JR3 force/torque sensor.
pub trait ForceSensor {
    /// The next unread sample, in order.
    fn read(&mut self) -> Result<RawSample, SensorError>;
    /// What paces the reader: the sample's arrival for an event-driven device
    /// (the sim); a board polled at a fixed rate would be `Trigger::Periodic`.
    fn trigger(&mut self) -> Trigger<'_>;
    /// Samples lost on the way (sequence gaps).
    fn lost_samples(&self) -> u64 {
        0
    }
}

/// The simulated JR3: the sim publishes raw counts on `hw/jr3/raw`.
pub struct SimJr3 {
    input: Subscriber<Jr3Raw>,
}

impl SimJr3 {
    /// Subscribes to `hw/jr3/raw` on `node`.
    pub fn new(node: &SystemNode) -> Result<Self, ChannelError> {
        Ok(Self {
            input: Subscriber::new(node)?,
        })
    }
}

impl ForceSensor for SimJr3 {
    fn read(&mut self) -> Result<RawSample, SensorError> {
        match self.input.try_recv()? {
            Some(r) => Ok(RawSample::from(&r)),
            None => Err(SensorError::NoSample),
        }
    }
    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Input(&mut self.input)
    }
    fn lost_samples(&self) -> u64 {
        self.input.lost_samples()
    }
}
