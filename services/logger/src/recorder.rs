//! The MCAP file: ros2msg schemas, CDR channels, zstd chunks ended on a timer.
//!
//! Chunks are assembled in memory (`disable_seeking`) and written whole, so
//! the file on disk only ever holds complete records plus, at worst, the tail
//! of one chunk being written at the moment of a SIGKILL; a reader recovers
//! everything before it. Each ended chunk is also flushed to the OS, which
//! keeps it when the process dies.

use crate::cdr::CdrBuffer;
use mcap::records::MessageHeader;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The longest a received message waits in memory before its chunk is ended
/// and written out (docs/architecture.md §8: at least every 100 ms; half that leaves room
/// for a late wake-up of the logger loop).
pub const DEFAULT_CHUNK_PERIOD: Duration = Duration::from_millis(50);

/// Why creating or writing the recording failed; each error names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file or its parent directory could not be created.
    #[error("cannot create recording {path}: {source}")]
    Create {
        /// The recording file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed (I/O or format error).
    #[error("recording {path}: {source}")]
    Mcap {
        /// The recording file.
        path: PathBuf,
        /// The MCAP writer's error.
        source: mcap::McapError,
    },
    /// A message could not be CDR-encoded.
    #[error("recording {path}: topic {topic}: CDR encoding failed: {source}")]
    Encode {
        /// The recording file.
        path: PathBuf,
        /// Topic the message was written to.
        topic: String,
        /// The CDR encoder's error.
        source: cdr_encoding::Error,
    },
    /// A [`TopicId`] that this recorder did not hand out.
    #[error("recording {path}: unknown topic id {id}")]
    UnknownTopic {
        /// The recording file.
        path: PathBuf,
        /// Topic index the id carries (past the end of this recorder's topics).
        id: usize,
    },
    /// A write after the file was finished.
    #[error("recording {path}: already finished")]
    Finished {
        /// The recording file.
        path: PathBuf,
    },
}

/// Handle of a registered topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicId(usize);

struct Topic {
    name: String,
    channel_id: u16,
    sequence: u32,
    messages: u64,
}

/// One MCAP recording being written: its topics, the CDR buffer and the chunk timer.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    topics: Vec<Topic>,
    cdr: CdrBuffer,
    chunk_period: Duration,
    /// When the oldest message not yet written out was added; `None` when
    /// everything received is on disk.
    pending_since: Option<Instant>,
    finished: bool,
}

impl Recorder {
    /// Creates `path` (and its parent directory) and writes the MCAP header.
    /// An existing file is never overwritten (it may be what a killed logger
    /// left): that is a [`RecordError::Create`] with `AlreadyExists`.
    pub fn create(path: &Path, chunk_period: Duration) -> Result<Recorder, RecordError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            reflex_runtime::access::create_run_dir(dir).map_err(|source| RecordError::Create {
                path: path.to_path_buf(),
                source,
            })?;
        }
        let file = reflex_runtime::access::create_new_run_file(path).map_err(|source| {
            RecordError::Create {
                path: path.to_path_buf(),
                source,
            }
        })?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("ros2")
            .library(concat!("reflex-logger ", env!("CARGO_PKG_VERSION")))
            // Chunks end on the timer; this only caps a burst.
            .chunk_size(Some(4 * 1024 * 1024))
            .disable_seeking(true)
            // One compression thread: the machine has two cores shared with
            // the control loops, and a 50 ms chunk compresses in ~1 ms.
            .compression_threads(0);
        let writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| RecordError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Recorder {
            path: path.to_path_buf(),
            writer,
            topics: Vec::new(),
            cdr: CdrBuffer::with_capacity(4096),
            chunk_period,
            pending_since: None,
            finished: false,
        })
    }

    /// Path of the recording file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Adds a metadata record (name + string map), e.g. the run's configuration.
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        if self.finished {
            return Err(RecordError::Finished {
                path: self.path.clone(),
            });
        }
        let record = mcap::records::Metadata {
            name: name.to_string(),
            metadata: metadata.clone(),
        };
        self.writer
            .write_metadata(&record)
            .map_err(|e| self.mcap_err(e))
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Registers a CDR topic with a ros2msg schema (schemas with the same
    /// name and text are shared), offered reliable and volatile.
    pub fn add_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
    ) -> Result<TopicId, RecordError> {
        self.add_topic_with(topic, schema_name, schema_text, Durability::Volatile)
    }

    /// [`Recorder::add_topic`] offered reliable and transient local, as
    /// `/tf_static` is: a late subscriber (and `ros2 bag play`) gets what was sent.
    pub fn add_latched_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
    ) -> Result<TopicId, RecordError> {
        self.add_topic_with(topic, schema_name, schema_text, Durability::TransientLocal)
    }

    fn add_topic_with(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
        durability: Durability,
    ) -> Result<TopicId, RecordError> {
        if self.finished {
            return Err(RecordError::Finished {
                path: self.path.clone(),
            });
        }
        let schema_id = self
            .writer
            .add_schema(schema_name, "ros2msg", schema_text.as_bytes())
            .map_err(|e| self.mcap_err(e))?;
        let channel_id = self
            .writer
            .add_channel(
                schema_id,
                topic,
                "cdr",
                &channel_metadata(durability, schema_name, schema_text),
            )
            .map_err(|e| self.mcap_err(e))?;
        self.topics.push(Topic {
            name: topic.to_string(),
            channel_id,
            sequence: 0,
            messages: 0,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Writes one message with its `publish_time` and `log_time` (ns; the
    /// logger gives both the sample's time on the recording's time base).
    pub fn write<T: Serialize + ?Sized>(
        &mut self,
        id: TopicId,
        publish_time: u64,
        log_time: u64,
        message: &T,
        now: Instant,
    ) -> Result<(), RecordError> {
        if self.finished {
            return Err(RecordError::Finished {
                path: self.path.clone(),
            });
        }
        let Some(topic) = self.topics.get_mut(id.0) else {
            return Err(RecordError::UnknownTopic {
                path: self.path.clone(),
                id: id.0,
            });
        };
        let data = match self.cdr.encode(message) {
            Ok(d) => d,
            Err(source) => {
                return Err(RecordError::Encode {
                    path: self.path.clone(),
                    topic: topic.name.clone(),
                    source,
                });
            }
        };
        topic.sequence = topic.sequence.wrapping_add(1);
        topic.messages += 1;
        let header = MessageHeader {
            channel_id: topic.channel_id,
            sequence: topic.sequence,
            log_time,
            publish_time,
        };
        if let Err(e) = self.writer.write_to_known_channel(&header, data) {
            return Err(self.mcap_err(e));
        }
        if self.pending_since.is_none() {
            self.pending_since = Some(now);
        }
        self.flush_if_due(now)
    }

    /// Ends the open chunk and hands it to the OS when its oldest message has
    /// waited a chunk period. Call this also when idle.
    pub fn flush_if_due(&mut self, now: Instant) -> Result<(), RecordError> {
        match self.pending_since {
            Some(since) if now.saturating_duration_since(since) >= self.chunk_period => {
                self.flush()
            }
            _ => Ok(()),
        }
    }

    /// Ends the open chunk (if any) and flushes it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.pending_since = None;
        if self.finished {
            return Ok(());
        }
        self.writer.flush().map_err(|e| self.mcap_err(e))
    }

    /// How long until [`flush_if_due`](Self::flush_if_due) has work, if anything is pending.
    pub fn time_to_flush(&self, now: Instant) -> Option<Duration> {
        self.pending_since.map(|since| {
            self.chunk_period
                .saturating_sub(now.saturating_duration_since(since))
        })
    }

    /// Messages written per topic name so far.
    pub fn counts(&self) -> impl Iterator<Item = (&str, u64)> {
        self.topics.iter().map(|t| (t.name.as_str(), t.messages))
    }

    /// Writes the last chunk, the summary section (schemas, channels,
    /// statistics, chunk indexes) and the footer.
    /// Later writes fail; finishing twice is harmless.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if !self.finished {
            // Dropped on an error path: the mcap writer would finish the file
            // itself and panic on an I/O error; finish here and report instead.
            if let Err(e) = self.writer.finish() {
                tracing::error!(path = %self.path.display(), error = %e, "could not finish recording");
            }
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_metadata_is_rosbag2_yaml() {
        let m = channel_metadata(Durability::TransientLocal, "a/msg/B", "float64 x\n");
        let qos = &m["offered_qos_profiles"];
        assert!(qos.starts_with("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n"), "{qos}");
        assert!(qos.ends_with("  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false"), "{qos}");
        assert!(
            channel_metadata(Durability::Volatile, "a/msg/B", "float64 x\n")["offered_qos_profiles"]
                .contains("  durability: 2\n")
        );
        assert!(m["topic_type_hash"].starts_with("RIHS01_"), "{m:?}");
        assert!(
            !channel_metadata(Durability::Volatile, "a/msg/B", "x/Y y\n")
                .contains_key("topic_type_hash")
        );
    }

    #[test]
    fn default_path_is_utc_timestamp() {
        // 2026-12-14T09:30:05Z
        let ns = 1_797_240_605u128 * 1_000_000_000;
        assert_eq!(
            default_path(Path::new("runs"), ns),
            PathBuf::from("runs/2026-12-14T09-30-05Z.mcap")
        );
        assert_eq!(
            default_path(Path::new("r"), 0),
            PathBuf::from("r/1970-01-01T00-00-00Z.mcap")
        );
        // Leap day.
        assert_eq!(
            default_path(Path::new("r"), 951_782_400u128 * 1_000_000_000),
            PathBuf::from("r/2000-02-29T00-00-00Z.mcap")
        );
    }
}
