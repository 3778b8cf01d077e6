//! The ros2 profile's per-channel QoS metadata and the default file name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// DDS durability of a topic's offered QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Samples go to the subscribers present when they are sent.
    Volatile,
    /// The last samples are kept for late subscribers (`/tf_static`).
    TransientLocal,
}

/// The ros2 profile's channel metadata: `offered_qos_profiles`, one
/// publisher's QoS as the YAML list rosbag2 (Humble) writes, with its enum
/// numbers (history 3 = unknown, depth 0: rosbag2 records no history of an
/// offered profile; reliability 1 = reliable; durability 1 = transient local,
/// 2 = volatile; liveliness 1 = automatic; durations "infinite").
/// Beside it `topic_type_hash`, the RIHS01 hash of the schema's type
/// ([`crate::typehash`]), where the schema text yields one.
pub fn channel_metadata(
    durability: Durability,
    schema_name: &str,
    schema_text: &str,
) -> BTreeMap<String, String> {
    let durability = match durability {
        Durability::TransientLocal => 1,
        Durability::Volatile => 2,
    };
    let infinite = "\n    sec: 2147483647\n    nsec: 4294967295";
    let qos = format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  \
         deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  \
         liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false"
    );
    let mut metadata = BTreeMap::from([("offered_qos_profiles".to_string(), qos)]);
    if let Some(hash) = crate::typehash::rihs01(schema_name, schema_text) {
        metadata.insert("topic_type_hash".to_string(), hash);
    }
    metadata
}

/// Whether a channel's metadata (as [`channel_metadata`] writes it) offers
/// transient-local durability: a latched topic, whose messages every part
/// of a recording repeats at its start.
pub fn is_transient_local(metadata: &BTreeMap<String, String>) -> bool {
    metadata
        .get("offered_qos_profiles")
        .is_some_and(|qos| qos.lines().any(|l| l.trim() == "durability: 1"))
}

/// `runs/<UTC timestamp>.mcap`, e.g. `runs/2026-12-14T09-30-00Z.mcap`
/// (no `:` so the name is valid everywhere).
pub fn default_path(runs_dir: &Path, unix_ns: u128) -> PathBuf {
    let secs = (unix_ns / 1_000_000_000) as i64;
    let (y, mo, d) = reflex_runtime::logging::civil_from_days(secs.div_euclid(86_400));
    let s = secs.rem_euclid(86_400);
    runs_dir.join(format!(
        "{y:04}-{mo:02}-{d:02}T{:02}-{:02}-{:02}Z.mcap",
        s / 3600,
        (s / 60) % 60,
        s % 60
    ))
}
