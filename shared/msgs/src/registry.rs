//! The one channel registry (docs/architecture.md §3): every channel's name template, sample
//! type, default rate, QoS and MCAP mapping. Publishers, subscribers and the
//! logger all read it, so they always agree on a channel's settings.

use core::fmt;

use crate::Sample;
use crate::types::{
    FreflexIo, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque, MotorCommand, SimTruth,
    SlaveState, SystemState, TeleopCommand, Wrench,
};

/// Default master instance name.
pub const DEFAULT_MASTER: &str = "freflex";
/// Default slave instance name.
pub const DEFAULT_SLAVE: &str = "merlin";
/// Longest instance or service name accepted in a channel name.
pub const MAX_INSTANCE_LEN: usize = 32;

/// Every kind of channel. Each sample type belongs to exactly one kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ChannelKind {
    /// `hw/{master}/io`: FreFlex inputs from the I/O board.
    FreflexIo,
    /// `hw/{master}/motor`: FreFlex motor torques to the amplifiers.
    MotorCommand,
    /// `hw/jr3/raw`: raw JR3 counts.
    Jr3Raw,
    /// `master/{master}/state`: FreFlex joint state and grip pose.
    MasterState,
    /// `master/{master}/torque`: commanded FreFlex torques and their terms.
    MasterTorque,
    /// `teleop/{slave}/command`: operator command to the slave.
    TeleopCommand,
    /// `slave/{slave}/wrench`: measured wrench in S, MRF and CRF.
    SlaveWrench,
    /// `slave/{slave}/state`: Merlin state and control-path contributions.
    SlaveState,
    /// `system/state`: the supervisor's system state.
    SystemState,
    /// `system/health/{service}`: one service's heartbeat.
    Health,
    /// `sim/truth`: simulator ground truth.
    SimTruth,
    /// `slave/{slave}/jr3_command`: requests to the JR3 reader (tare).
    Jr3Command,
}

/// Delivery settings of a channel (iceoryx2 publish-subscribe QoS).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late-joining subscriber receives on connect.
    pub history: usize,
    /// Samples a subscriber can hold unread before overflow/backpressure.
    pub subscriber_buffer: usize,
    /// Realtime mode: overwrite the oldest unread sample (latest wins).
    /// Lockstep mode always disables it and blocks instead (no sample lost).
    pub safe_overflow: bool,
    /// Most publishers the service admits.
    pub max_publishers: usize,
    /// Most subscribers the service admits.
    pub max_subscribers: usize,
    /// Most nodes that may open the service.
    pub max_nodes: usize,
}

/// Placeholder that a template may contain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placeholder {
    /// `{master}`: the master instance name.
    Master,
    /// `{slave}`: the slave instance name.
    Slave,
    /// `{service}`: a service name.
    Service,
}

impl Placeholder {
    fn token(self) -> &'static str {
        match self {
            Placeholder::Master => "{master}",
            Placeholder::Slave => "{slave}",
            Placeholder::Service => "{service}",
        }
    }
}

/// One registry entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelSpec {
    /// Which channel this entry is (one entry per kind).
    pub kind: ChannelKind,
    /// iceoryx2 service name template, e.g. `slave/{slave}/wrench`.
    pub template: &'static str,
    /// Rust type name, e.g. `Wrench`.
    pub type_ident: &'static str,
    /// Versioned iceoryx2 type name of the payload, e.g. `reflex_msgs::Wrench@v1`.
    pub type_name: &'static str,
    /// Payload size in bytes.
    pub size: usize,
    /// Default publish rate, Hz.
    pub rate_hz: f64,
    /// Delivery settings (history, buffers, overflow, port limits).
    pub qos: Qos,
    /// MCAP schema name, e.g. `reflex_msgs/msg/Wrench`.
    pub schema_name: &'static str,
}

/// Device instance names that fill a template.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Instances {
    /// Master device instance, fills `{master}` (e.g. `freflex`).
    pub master: String,
    /// Slave device instance, fills `{slave}` (e.g. `merlin`).
    pub slave: String,
}

impl Default for Instances {
    fn default() -> Self {
        Self {
            master: DEFAULT_MASTER.to_owned(),
            slave: DEFAULT_SLAVE.to_owned(),
        }
    }
}

/// Why a channel name could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RegistryError {
    /// A template placeholder has no name to fill it.
    #[error("channel template `{template}` needs a {what} name, none given")]
    MissingName {
        /// The template that needs the name.
        template: &'static str,
        /// Which name the template needs (master, slave or service).
        what: &'static str,
    },
    /// An instance or service name breaks the naming rule.
    #[error(
        "{what} name `{value}` is invalid: expected 1..={MAX_INSTANCE_LEN} characters of a-z, 0-9, `_` or `-`"
    )]
    BadName {
        /// Which name it is (master, slave or service).
        what: &'static str,
        /// The name given.
        value: String,
    },
    /// No registry template matches this channel name.
    #[error("no registry channel matches `{0}`")]
    UnknownChannel(String),
}

/// Checks an instance or service name: lowercase ASCII letters, digits, `_`, `-`.
pub fn validate_name(what: &'static str, value: &str) -> Result<(), RegistryError> {
    let ok = !value.is_empty()
        && value.len() <= MAX_INSTANCE_LEN
        && value
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(RegistryError::BadName {
            what,
            value: value.to_owned(),
        })
    }
}

impl ChannelSpec {
    /// Placeholders this template contains.
    pub fn placeholders(&self) -> impl Iterator<Item = Placeholder> + '_ {
        [
            Placeholder::Master,
            Placeholder::Slave,
            Placeholder::Service,
        ]
        .into_iter()
        .filter(|p| self.template.contains(p.token()))
    }

    /// The concrete channel (iceoryx2 service) name. `service` is needed only
    /// by per-service channels (`system/health/{service}`).
    pub fn name(
        &self,
        instances: &Instances,
        service: Option<&str>,
    ) -> Result<String, RegistryError> {
        let mut name = self.template.to_owned();
        for p in self.placeholders() {
            let (what, value) = match p {
                Placeholder::Master => ("master", Some(instances.master.as_str())),
                Placeholder::Slave => ("slave", Some(instances.slave.as_str())),
                Placeholder::Service => ("service", service),
            };
            let value = value.ok_or(RegistryError::MissingName {
                template: self.template,
                what,
            })?;
            validate_name(what, value)?;
            name = name.replace(p.token(), value);
        }
        Ok(name)
    }

    /// MCAP topic of a concrete channel name: `/` + name.
    pub fn mcap_topic(channel_name: &str) -> String {
        format!("/{channel_name}")
    }

    /// Time between samples at the default rate, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// Fast channels (1 kHz device and control loops).
const FAST: Qos = Qos {
    history: 1,
    subscriber_buffer: 16,
    safe_overflow: true,
    max_publishers: 4,
    max_subscribers: 8,
    max_nodes: 16,
};

/// Slow status channels: a small history so late joiners (status CLI,
/// a restarted service) see the current value at once. Their publishers
/// never wait for a reader (the supervisor must not stall on a stuck one),
/// so the buffer is what lets the logger miss none: 128 samples are 1.28 s
/// of a 100 Hz channel, far past any pause of its pass on a loaded machine.
const STATUS: Qos = Qos {
    history: 1,
    subscriber_buffer: 128,
    safe_overflow: true,
    max_publishers: 4,
    max_subscribers: 16,
    max_nodes: 24,
};

/// Sporadic command channels: no history (a late joiner must never re-run
/// an old command) and a small buffer (commands are rare; the receiver
/// drains them every cycle).
const COMMAND: Qos = Qos {
    history: 0,
    subscriber_buffer: 4,
    safe_overflow: true,
    max_publishers: 4,
    max_subscribers: 8,
    max_nodes: 16,
};

macro_rules! spec {
    ($kind:ident, $ty:ident, $template:literal, $rate:expr, $qos:expr) => {
        ChannelSpec {
            kind: ChannelKind::$kind,
            template: $template,
            type_ident: stringify!($ty),
            type_name: <$ty as Sample>::TYPE_NAME,
            size: core::mem::size_of::<$ty>(),
            rate_hz: $rate,
            qos: $qos,
            schema_name: concat!("reflex_msgs/msg/", stringify!($ty)),
        }
    };
}

/// The registry, one entry per [`ChannelKind`], in docs/architecture.md §3 order (channels
/// added later at the end).
pub const ALL: [ChannelSpec; 12] = [
    spec!(FreflexIo, FreflexIo, "hw/{master}/io", 1000.0, FAST),
    spec!(
        MotorCommand,
        MotorCommand,
        "hw/{master}/motor",
        1000.0,
        FAST
    ),
    spec!(Jr3Raw, Jr3Raw, "hw/jr3/raw", 1000.0, FAST),
    spec!(
        MasterState,
        MasterState,
        "master/{master}/state",
        1000.0,
        FAST
    ),
    spec!(
        MasterTorque,
        MasterTorque,
        "master/{master}/torque",
        1000.0,
        FAST
    ),
    spec!(
        TeleopCommand,
        TeleopCommand,
        "teleop/{slave}/command",
        1000.0,
        FAST
    ),
    spec!(SlaveWrench, Wrench, "slave/{slave}/wrench", 1000.0, FAST),
    spec!(SlaveState, SlaveState, "slave/{slave}/state", 250.0, FAST),
    spec!(SystemState, SystemState, "system/state", 100.0, STATUS),
    spec!(Health, Health, "system/health/{service}", 100.0, STATUS),
    spec!(SimTruth, SimTruth, "sim/truth", 1000.0, FAST),
    // Sporadic: the rate is nominal (at most a few per second).
    spec!(
        Jr3Command,
        Jr3Command,
        "slave/{slave}/jr3_command",
        1.0,
        COMMAND
    ),
];

impl ChannelKind {
    /// All kinds, in registry order.
    pub const ALL: [ChannelKind; 12] = [
        ChannelKind::FreflexIo,
        ChannelKind::MotorCommand,
        ChannelKind::Jr3Raw,
        ChannelKind::MasterState,
        ChannelKind::MasterTorque,
        ChannelKind::TeleopCommand,
        ChannelKind::SlaveWrench,
        ChannelKind::SlaveState,
        ChannelKind::SystemState,
        ChannelKind::Health,
        ChannelKind::SimTruth,
        ChannelKind::Jr3Command,
    ];

    /// The registry entry of this kind.
    pub fn spec(self) -> &'static ChannelSpec {
        // `ALL` is in enum order (checked by a unit test), so the index is exact.
        &ALL[self as usize]
    }
}

impl fmt::Display for ChannelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.spec().template)
    }
}

/// The registry entry of a sample type.
pub fn spec_of<T: Sample>() -> &'static ChannelSpec {
    T::KIND.spec()
}

/// Finds the registry entry that a concrete channel name was built from
/// (e.g. `slave/merlin/wrench` → `SlaveWrench`).
pub fn lookup(channel_name: &str) -> Result<&'static ChannelSpec, RegistryError> {
    ALL.iter()
        .find(|spec| template_matches(spec.template, channel_name))
        .ok_or_else(|| RegistryError::UnknownChannel(channel_name.to_owned()))
}

/// True when `name` fits `template`, each `{...}` matching one valid name segment.
fn template_matches(template: &str, name: &str) -> bool {
    let mut t = template.split('/');
    let mut n = name.split('/');
    loop {
        match (t.next(), n.next()) {
            (None, None) => return true,
            (Some(ts), Some(ns)) => {
                let ok = if ts.starts_with('{') && ts.ends_with('}') {
                    validate_name("instance", ns).is_ok()
                } else {
                    ts == ns
                };
                if !ok {
                    return false;
                }
            }
            _ => return false,
        }
    }
}
