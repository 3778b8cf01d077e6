//! The MCAP file: ros2msg schemas, CDR channels, zstd chunks ended on size
//! or on a timer, whichever comes first.
//!
//! Chunks are assembled in memory (`disable_seeking`) and written whole, so
//! the file on disk only ever holds complete records plus, at worst, the tail
//! of one chunk being written at the moment of a SIGKILL; a reader recovers
//! everything before it. Each ended chunk is also flushed to the OS, which
//! keeps it when the process dies.
//!
//! A failed write (a full disk, any I/O error) loses the recording, not the
//! logger: the file is cut back to the end of its last complete chunk, every
//! later write is refused below the MCAP writer (so nothing lands after the
//! cut), and [`Recorder::write`] becomes a no-op. The caller reports the
//! [`RecordError::Lost`] it got once.

use crate::cdr::CdrBuffer;
use mcap::records::MessageHeader;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;

use crate::disk::{Disk, DiskState};
use std::time::{Duration, Instant};

/// The chunk period P: a chunk ends once its oldest message has waited P of
/// wall time and it spans 2 P of recorded time (or 4 MiB, or after 20 P;
/// [`Recorder::flush_if_due`]): what a SIGKILL can lose (docs/architecture.md
/// §8). Not shorter, because the MCAP writer keeps ~0.9 KiB of index per
/// chunk until the file's summary is written: a chunk per recorded second
/// keeps a 10-minute run's index near 0.5 MiB (at 50 ms of wall time, 20 per
/// wall second, it was 10 MiB, more on a loaded machine).
pub const DEFAULT_CHUNK_PERIOD: Duration = Duration::from_millis(500);

/// Uncompressed bytes at which a chunk ends before its period: a lockstep
/// run records several times faster than real time, and bigger chunks would
/// only grow the in-memory chunk buffer (its compressed size, ~1.3 MiB).
pub const CHUNK_SIZE: u64 = 4 * 1024 * 1024;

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
    #[error("recording {path}: {}", mcap_text(.source))]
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
    /// A write failed (a full disk, an I/O error): recording stopped, the
    /// file cut back to its last complete chunk.
    // Short: it travels in a heartbeat's 160-byte reason text.
    #[error("recording {path}: {}; recording stopped, {kept_bytes} bytes kept", mcap_text(.source))]
    Lost {
        /// The recording file.
        path: PathBuf,
        /// Its length after the cut.
        kept_bytes: u64,
        /// The MCAP writer's error (the OS error, for an I/O failure).
        source: mcap::McapError,
    },
}

/// An MCAP error as text, the OS error itself for an I/O failure (the
/// writer's own text for it names no cause).
fn mcap_text(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    }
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
    writer: mcap::Writer<BufWriter<Disk>>,
    /// A second handle of the file, to cut it back after a failed write.
    cut: File,
    disk: Arc<DiskState>,
    /// Bytes on disk after the last successful flush: a record boundary.
    complete_bytes: u64,
    /// Set once a write failed: nothing more is recorded.
    lost: bool,
    topics: Vec<Topic>,
    cdr: CdrBuffer,
    chunk_period: Duration,
    /// When the oldest message not yet written out was added; `None` when
    /// everything received is on disk.
    pending_since: Option<Instant>,
    /// `log_time` span of the messages not yet written out, ns.
    pending_log_ns: (u64, u64),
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
        let cut = file.try_clone().map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let disk = Arc::new(DiskState::default());
        let file = Disk {
            file,
            state: disk.clone(),
        };
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("ros2")
            .library(concat!("reflex-logger ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(CHUNK_SIZE))
            .disable_seeking(true)
            // No compression thread: the machine has two cores shared with
            // the control loops, and zstd compresses as messages come (a
            // block at a time), so a chunk's end costs little more than its write.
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
            cut,
            disk,
            complete_bytes: 0,
            lost: false,
            topics: Vec::new(),
            cdr: CdrBuffer::with_capacity(4096),
            chunk_period,
            pending_since: None,
            pending_log_ns: (0, 0),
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

    /// A failed write of the MCAP writer: the recording is lost. Refuses
    /// every later write, cuts the file back to its last complete chunk and
    /// returns [`RecordError::Lost`]; an error after that is only noted.
    fn mcap_err(&mut self, source: mcap::McapError) -> RecordError {
        if self.lost {
            return RecordError::Mcap {
                path: self.path.clone(),
                source,
            };
        }
        self.lost = true;
        // The writer's own finish (on drop) must not try again either.
        self.finished = true;
        self.pending_since = None;
        self.disk.stopped.store(true, Ordering::Relaxed);
        let written = self.disk.written.load(Ordering::Relaxed);
        if written > self.complete_bytes
            && let Err(e) = self.cut.set_len(self.complete_bytes)
        {
            tracing::error!(
                path = %self.path.display(), error = %e, bytes = written,
                "cannot cut the recording back to its last complete chunk: \
                 a reader stops at the partial one"
            );
        }
        RecordError::Lost {
            path: self.path.clone(),
            kept_bytes: self.complete_bytes.min(written),
            source,
        }
    }

    /// False once a write failed: nothing more is recorded.
    pub fn recording(&self) -> bool {
        !self.lost
    }

    /// Bytes on disk up to the end of the last complete chunk flushed.
    pub fn complete_bytes(&self) -> u64 {
        self.complete_bytes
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
        if self.lost {
            return Ok(());
        }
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
            self.pending_log_ns = (log_time, log_time);
        }
        let (first, last) = self.pending_log_ns;
        self.pending_log_ns = (first.min(log_time), last.max(log_time));
        self.flush_if_due(now)
    }

    /// Ends the open chunk and hands it to the OS once its oldest message has
    /// waited a chunk period P of wall time and the chunk spans 2 P of
    /// recorded time, or once that message has waited 20 P (no recorded time
    /// passes while a lockstep system waits). So the number of chunks, and
    /// the writer's index of them, follows the recorded time, however slowly
    /// a loaded machine runs a lockstep system (chunks per wall second made
    /// the index grow with the load). Call this also when idle.
    pub fn flush_if_due(&mut self, now: Instant) -> Result<(), RecordError> {
        let Some(since) = self.pending_since else {
            return Ok(());
        };
        let waited = now.saturating_duration_since(since);
        let (first, last) = self.pending_log_ns;
        let span = Duration::from_nanos(last.saturating_sub(first));
        let due = waited >= self.chunk_period
            && (span >= 2 * self.chunk_period || waited >= 20 * self.chunk_period);
        if due { self.flush() } else { Ok(()) }
    }

    /// Ends the open chunk (if any) and flushes it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.pending_since = None;
        if self.finished {
            return Ok(());
        }
        match self.writer.flush() {
            Ok(()) => {
                self.complete_bytes = self.disk.written.load(Ordering::Relaxed);
                Ok(())
            }
            Err(e) => Err(self.mcap_err(e)),
        }
    }

    /// The least time until [`flush_if_due`](Self::flush_if_due) may have
    /// work, if anything is pending.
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
        if let Err(e) = self.writer.finish() {
            // Not finished after all: cut back and report it lost.
            self.finished = false;
            return Err(self.mcap_err(e));
        }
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
    fn a_failed_write_cuts_the_file_back_to_its_last_complete_chunk_and_stops_recording() {
        let dir = std::env::temp_dir().join(format!("reflex-logger-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("full.mcap");
        let mut r = Recorder::create(&path, Duration::from_secs(3600)).unwrap();
        let t = r.add_topic("/a", "a/msg/B", "float64 x\n").unwrap();
        let now = Instant::now();
        for i in 0..100u64 {
            r.write(t, i, i, &(i as f64), now).unwrap();
        }
        r.flush().unwrap();
        let kept = r.complete_bytes();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), kept);
        // The next chunk finds room for only part of itself.
        r.disk.capacity.store(kept + 64, Ordering::Relaxed);
        for i in 100..5_000u64 {
            r.write(t, i, i, &(i as f64 * 0.37).sin(), now).unwrap();
        }
        let e = r.flush().unwrap_err();
        let text = e.to_string();
        assert!(
            matches!(e, RecordError::Lost { kept_bytes, .. } if kept_bytes == kept),
            "{text}"
        );
        assert!(
            text.starts_with(&format!(
                "recording {}: No space left on device",
                path.display()
            )),
            "{text}"
        );
        assert!(!r.recording());
        assert_eq!(std::fs::metadata(&path).unwrap().len(), kept, "cut back");
        // Nothing more is written, and nothing fails any more.
        r.write(t, 9, 9, &1.0f64, now).unwrap();
        r.flush().unwrap();
        r.finish().unwrap();
        drop(r);
        assert_eq!(
            std::fs::metadata(&path).unwrap().len(),
            kept,
            "nothing after the cut"
        );
        let c = crate::parts::inspect(&path).unwrap();
        assert!(!c.complete);
        assert_eq!(c.messages, 100);
        assert_eq!(c.log_time_ns, Some((0, 99)));
        let _ = std::fs::remove_dir_all(&dir);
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
