//! Reading a recording back: every message by topic, the reflex sample types
//! decoded from CDR by field order (serde mirrors of the structs in
//! reflex-msgs), and the check that a channel's recorded schema is the one
//! this build writes, so a recording of another version of a sample type is
//! refused by name instead of being misread.

// CDR is decoded by field order: each mirror keeps every field, read or not.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use reflex_logger::records::{Recordable, schema_text};
use serde::Deserialize;

/// One message: its MCAP log time (ns) and CDR body.
pub struct Msg {
    pub log_ns: u64,
    pub data: Vec<u8>,
}

/// One channel: its schema name and text, and its messages in file order.
pub struct Topic {
    pub schema: String,
    pub schema_text: String,
    pub messages: Vec<Msg>,
}

/// The whole recording.
pub struct Recording {
    pub topics: BTreeMap<String, Topic>,
    /// The `reflex` metadata record (config, scenario, clock, …), if any.
    pub metadata: BTreeMap<String, String>,
}

impl Recording {
    /// Reads every message and the `reflex` metadata of the file at `path`.
    pub fn read(path: &Path) -> Result<Recording> {
        let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
        let mut topics = BTreeMap::<String, Topic>::new();
        let stream = mcap::MessageStream::new(&bytes)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?;
        for m in stream {
            let m = m.with_context(|| format!("{}: unreadable message", path.display()))?;
            let topic = topics.entry(m.channel.topic.clone()).or_insert_with(|| {
                let (schema, text) = m.channel.schema.as_ref().map_or_else(
                    || (String::new(), String::new()),
                    |s| {
                        (
                            s.name.clone(),
                            String::from_utf8_lossy(&s.data).into_owned(),
                        )
                    },
                );
                Topic {
                    schema,
                    schema_text: text,
                    messages: Vec::new(),
                }
            });
            topic.messages.push(Msg {
                log_ns: m.log_time,
                data: m.data.into_owned(),
            });
        }
        let mut metadata = BTreeMap::new();
        // A file without a summary section (cut short) still has its messages.
        if let Ok(Some(summary)) = mcap::read::Summary::read(&bytes) {
            for index in summary
                .metadata_indexes
                .iter()
                .filter(|i| i.name == "reflex")
            {
                if let Ok(m) = mcap::read::metadata(&bytes, index) {
                    metadata.extend(m.metadata);
                }
            }
        }
        Ok(Recording { topics, metadata })
    }

    /// Every sample of `topic` as `T` (`R` is the reflex-msgs type whose
    /// recorded schema `T` mirrors), with its log time; empty when the
    /// topic is absent. A channel recorded under another definition of the
    /// type is an error naming the topic and the schema.
    pub fn samples<R, T>(&self, topic: &str) -> Result<Vec<(u64, T)>>
    where
        R: Recordable,
        for<'a> reflex_logger::records::Rec<'a, R>: serde::Serialize,
        T: for<'de> Deserialize<'de>,
    {
        let Some(t) = self.topics.get(topic) else {
            return Ok(Vec::new());
        };
        check_schema::<R>(topic, t)?;
        t.messages
            .iter()
            .map(|m| {
                reflex_logger::cdr::decode::<T>(&m.data)
                    .map(|v| (m.log_ns, v))
                    .with_context(|| format!("topic {topic}: a {} sample", t.schema))
            })
            .collect()
    }

    /// The header of every reflex-typed channel's samples (every reflex
    /// sample type starts with one), by topic.
    pub fn headers(&self) -> BTreeMap<&str, Vec<Header>> {
        self.topics
            .iter()
            .filter(|(_, t)| t.schema.starts_with(reflex_logger::records::PACKAGE))
            .filter(|(_, t)| t.schema != reflex_logger::events::SCHEMA_NAME)
            .map(|(name, t)| {
                let headers = t
                    .messages
                    .iter()
                    .filter_map(|m| reflex_logger::cdr::decode::<Header>(&m.data).ok())
                    .collect();
                (name.as_str(), headers)
            })
            .collect()
    }
}

/// A channel must carry `R`'s schema as this build writes it.
pub fn check_schema<R>(topic: &str, t: &Topic) -> Result<()>
where
    R: Recordable,
    for<'a> reflex_logger::records::Rec<'a, R>: serde::Serialize,
{
    let current = schema_text::<R>().map_err(|e| anyhow::anyhow!("{}: {e}", R::SCHEMA_NAME))?;
    if t.schema != R::SCHEMA_NAME || t.schema_text != current {
        return Err(crate::usage_error!(
            "topic {topic}: schema {} is not this build's {} (recorded by another version of the \
             sample type, e.g. an older @v1 layout); this reflex cannot read it",
            t.schema,
            R::SCHEMA_NAME
        ));
    }
    Ok(())
}

/// `reflex_msgs/msg/Header`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Header {
    pub seq: u64,
    pub tick: u64,
    pub stamp_ns: u64,
    pub source_stamp_ns: u64,
}

impl Header {
    /// `stamp_ns` in s (simulated time in lockstep).
    pub fn t(&self) -> f64 {
        self.stamp_ns as f64 * 1e-9
    }
}

/// `reflex_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

/// `reflex_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Twist {
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

/// `reflex_msgs/msg/Wrench6`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Wrench6 {
    pub force: [f64; 3],
    pub torque: [f64; 3],
}

/// `reflex_msgs/msg/SimTruth`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct SimTruth {
    pub header: Header,
    pub contact_wrench_crf: Wrench6,
    pub hand_wrench: Wrench6,
    pub merlin_q: [f64; 6],
    pub merlin_qd: [f64; 6],
    pub freflex_q: [f64; 7],
    pub freflex_qd: [f64; 7],
    pub mrf_pose: Pose,
    pub in_contact: bool,
    pub servo_tx_bytes: u64,
}

/// `reflex_msgs/msg/Wrench` (the JR3 reader's output).
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Wrench {
    pub header: Header,
    pub s: Wrench6,
    pub mrf: Wrench6,
    pub crf: Wrench6,
    pub status: u32,
}

/// `reflex_msgs/msg/SlaveState`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct SlaveState {
    pub header: Header,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub q_cmd: [f64; 6],
    pub qd_cmd: [f64; 6],
    pub mrf_pose: Pose,
    pub xdot_rate: Twist,
    pub xdot_pose: Twist,
    pub xdot_force: Twist,
    pub xdot_total: Twist,
    pub condition_number: f64,
    pub damping: f64,
    pub speed_scale: f64,
    pub solver: u32,
    pub status: u32,
    pub crc_errors: u32,
    pub framing_errors: u32,
    pub sequence_errors: u32,
    pub host_tx_bytes: u64,
}

/// `reflex_msgs/msg/TeleopCommand`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct TeleopCommand {
    pub header: Header,
    pub mode: u32,
    pub twist: Twist,
    pub pose: Pose,
    pub deadman: bool,
    pub valid: bool,
}

/// `reflex_msgs/msg/MasterTorque`.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct MasterTorque {
    pub header: Header,
    pub tau: [f64; 7],
    pub task: [f64; 7],
    pub gravity: [f64; 7],
    pub return_to_centre: [f64; 7],
    pub walls: [f64; 7],
    pub damping: [f64; 7],
    pub reflection_scale: f64,
    pub status: u32,
}

/// `reflex_msgs/msg/SystemState`.
#[derive(Debug, Clone, Deserialize)]
pub struct SystemState {
    pub header: Header,
    pub state: u32,
    pub deadman: bool,
    pub transition: u64,
    pub fault_reason: String,
}

/// `reflex_msgs/msg/Health`.
#[derive(Debug, Clone, Deserialize)]
pub struct Health {
    pub header: Header,
    pub pid: u32,
    pub status: u32,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub max_cycle_ns: u64,
    pub mean_cycle_ns: u64,
    pub lost_samples: u64,
    pub service: String,
    pub last_fault: String,
}
