//! The device interface of the FreFlex I/O board (one trait per device, the
//! simulated one the default) and its sim backend on the `hw/{master}/`
//! channels.

use reflex_msgs::{FreflexIo as IoMsg, MotorCommand};
use reflex_runtime::harness::Trigger;
use reflex_runtime::{ChannelError, Publisher, Stamp, Subscriber, SystemNode};

/// One sample of the I/O board: pots and switches.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IoSample {
    /// Control tick the sample belongs to.
    pub tick: u64,
    /// When it was taken, ns of the system clock.
    pub stamp_ns: u64,
    /// Motor pot angles θ, rad.
    pub motor_angle: [f64; 7],
    /// Deadman switch (raw).
    pub deadman: bool,
    /// Index switch (raw).
    pub index: bool,
    /// Reflect switch (raw).
    pub reflect: bool,
}

impl From<&IoMsg> for IoSample {
    fn from(m: &IoMsg) -> Self {
        Self {
            tick: m.header.tick,
            stamp_ns: m.header.stamp_ns,
            motor_angle: m.motor_angle,
            deadman: m.deadman,
            index: m.index,
            reflect: m.reflect,
        }
    }
}

/// Why a read gave no sample.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// Nothing new since the last read.
    #[error("no new FreFlex I/O sample")]
    NoSample,
    /// A channel of the backend failed.
    #[error(transparent)]
    Channel(#[from] ChannelError),
}

/// The FreFlex I/O board: pots and switches in, motor torques out.
pub trait FreflexIo {
    /// The next unread sample, in order.
    fn read(&mut self) -> Result<IoSample, IoError>;
    /// Sends motor torques (N·m, motor side) to the amplifiers, stamped
    /// `stamp`; `enable = false` lets the amplifiers apply none.
    fn write(&mut self, stamp: Stamp, torque: &[f64; 7], enable: bool) -> Result<(), IoError>;
    /// What paces the unit: the sample's arrival for the sim; a board polled
    /// at a fixed rate would be `Trigger::Periodic`.
    fn trigger(&mut self) -> Trigger<'_>;
    /// Called while the harness waits (connect late subscribers).
    fn idle(&mut self) {}
    /// Samples lost on the way (sequence gaps).
    fn lost_samples(&self) -> u64 {
        0
    }
}

/// The simulated board: the sim publishes `hw/{master}/io` and reads
/// `hw/{master}/motor`.
pub struct SimFreflexIo {
    input: Subscriber<IoMsg>,
    output: Publisher<MotorCommand>,
}

impl SimFreflexIo {
    /// Its ports on `node`.
    pub fn new(node: &SystemNode) -> Result<Self, ChannelError> {
        Ok(Self {
            input: Subscriber::new(node)?,
            output: Publisher::new(node)?,
        })
    }
}

impl FreflexIo for SimFreflexIo {
    fn read(&mut self) -> Result<IoSample, IoError> {
        match self.input.try_recv()? {
            Some(m) => Ok(IoSample::from(&m)),
            None => Err(IoError::NoSample),
        }
    }

    fn write(&mut self, stamp: Stamp, torque: &[f64; 7], enable: bool) -> Result<(), IoError> {
        self.output.publish(stamp, |m| {
            m.torque = *torque;
            m.enable = enable;
        })?;
        Ok(())
    }

    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Input(&mut self.input)
    }

    fn idle(&mut self) {
        self.output.update_connections();
    }

    fn lost_samples(&self) -> u64 {
        self.input.lost_samples()
    }
}
