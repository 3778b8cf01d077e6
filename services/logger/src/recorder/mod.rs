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
//!
//! A long run is written in parts ([`Recorder::roll`], every `[logger]
//! part_s` of recorded time): the MCAP writer keeps an index entry per chunk
//! in memory until its file's summary is written, so one endless file would
//! grow the logger by ~1 KiB per recorded second. Each part is a whole MCAP
//! file with every schema, channel and metadata record and the latched
//! topics' messages, so it opens on its own; opened together (Foxglove,
//! `reflex report`) they are the run.

mod error;
mod qos;
#[cfg(test)]
mod tests;

pub use error::RecordError;
pub use qos::{Durability, channel_metadata, default_path, is_transient_local};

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

/// Handle of a registered topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicId(usize);

struct Topic {
    name: String,
    schema_name: String,
    schema_text: String,
    durability: Durability,
    channel_id: u16,
    sequence: u32,
    messages: u64,
    /// Transient local: its messages (publish time and CDR body; the
    /// latest [`MAX_LATCHED`]), written again at the start of every later
    /// part, as a late subscriber would get them all (`/tf_static` has one
    /// per arm).
    latched: Vec<(u64, Vec<u8>)>,
}

/// The messages of a transient-local topic a new part repeats: more than
/// `/tf_static`'s one per arm, few enough to write at every roll.
pub const MAX_LATCHED: usize = 16;

/// One file (part) of the recording being written: the MCAP writer, a
/// second handle to cut the file back, what the writes below the writer
/// count, and what is known of it.
struct Part {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<Disk>>,
    /// A second handle of the file, to cut it back after a failed write.
    cut: File,
    disk: Arc<DiskState>,
    /// Bytes on disk after the last successful flush: a record boundary.
    complete_bytes: u64,
    /// `log_time` of the first and the newest message of this part, ns.
    log_ns: Option<(u64, u64)>,
}

impl Part {
    /// Creates `path` (and its parent directory) and writes the MCAP header.
    fn create(path: &Path) -> Result<Part, RecordError> {
        let create_err = |source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            reflex_runtime::access::create_run_dir(dir).map_err(create_err)?;
        }
        let file = reflex_runtime::access::create_new_run_file(path).map_err(create_err)?;
        let cut = file.try_clone().map_err(create_err)?;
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
        Ok(Part {
            path: path.to_path_buf(),
            writer,
            cut,
            disk,
            complete_bytes: 0,
            log_ns: None,
        })
    }
}

/// One MCAP recording being written: its topics, the CDR buffer and the chunk timer.
pub struct Recorder {
    /// The file being written.
    part: Part,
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
    /// Metadata records written, for every later part.
    metadata: Vec<mcap::records::Metadata>,
    /// Recorded time after which [`part_due`](Self::part_due) says to roll.
    part_span: Option<Duration>,
}

impl Recorder {
    /// Creates `path` (and its parent directory) and writes the MCAP header.
    /// An existing file is never overwritten (it may be what a killed logger
    /// left): that is a [`RecordError::Create`] with `AlreadyExists`.
    pub fn create(path: &Path, chunk_period: Duration) -> Result<Recorder, RecordError> {
        Ok(Recorder {
            part: Part::create(path)?,
            lost: false,
            topics: Vec::new(),
            cdr: CdrBuffer::with_capacity(4096),
            chunk_period,
            pending_since: None,
            pending_log_ns: (0, 0),
            finished: false,
            metadata: Vec::new(),
            part_span: None,
        })
    }

    /// Parts of `span` of recorded time each ([`part_due`](Self::part_due));
    /// `None` (the default): one file.
    pub fn set_part_span(&mut self, span: Option<Duration>) {
        self.part_span = span;
    }

    /// Path of the file being written (the current part).
    pub fn path(&self) -> &Path {
        &self.part.path
    }

    /// Adds a metadata record (name + string map), e.g. the run's configuration.
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        if self.finished {
            return Err(RecordError::Finished {
                path: self.part.path.clone(),
            });
        }
        let record = mcap::records::Metadata {
            name: name.to_string(),
            metadata: metadata.clone(),
        };
        let written = self.part.writer.write_metadata(&record);
        self.metadata.push(record);
        written.map_err(|e| self.mcap_err(e))
    }

    /// A failed write of the MCAP writer: the recording is lost. Refuses
    /// every later write, cuts the file back to its last complete chunk and
    /// returns [`RecordError::Lost`]; an error after that is only noted.
    fn mcap_err(&mut self, source: mcap::McapError) -> RecordError {
        if self.lost {
            return RecordError::Mcap {
                path: self.part.path.clone(),
                source,
            };
        }
        self.lost = true;
        // The writer's own finish (on drop) must not try again either.
        self.finished = true;
        self.pending_since = None;
        self.part.disk.stopped.store(true, Ordering::Relaxed);
        let written = self.part.disk.written.load(Ordering::Relaxed);
        if written > self.part.complete_bytes
            && let Err(e) = self.part.cut.set_len(self.part.complete_bytes)
        {
            tracing::error!(
                path = %self.part.path.display(), error = %e, bytes = written,
                "cannot cut the recording back to its last complete chunk: \
                 a reader stops at the partial one"
            );
        }
        RecordError::Lost {
            path: self.part.path.clone(),
            kept_bytes: self.part.complete_bytes.min(written),
            source,
        }
    }

    /// False once a write failed: nothing more is recorded.
    pub fn recording(&self) -> bool {
        !self.lost
    }

    /// Bytes on disk up to the end of the last complete chunk flushed.
    pub fn complete_bytes(&self) -> u64 {
        self.part.complete_bytes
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
                path: self.part.path.clone(),
            });
        }
        let channel_id = self.add_channel(topic, schema_name, schema_text, durability)?;
        self.topics.push(Topic {
            name: topic.to_string(),
            schema_name: schema_name.to_string(),
            schema_text: schema_text.to_string(),
            durability,
            channel_id,
            sequence: 0,
            messages: 0,
            latched: Vec::new(),
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Its schema (shared by name and text) and channel in the current part.
    fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
        durability: Durability,
    ) -> Result<u16, RecordError> {
        let schema_id = self
            .part
            .writer
            .add_schema(schema_name, "ros2msg", schema_text.as_bytes())
            .map_err(|e| self.mcap_err(e))?;
        self.part
            .writer
            .add_channel(
                schema_id,
                topic,
                "cdr",
                &channel_metadata(durability, schema_name, schema_text),
            )
            .map_err(|e| self.mcap_err(e))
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
                path: self.part.path.clone(),
            });
        }
        let Some(topic) = self.topics.get_mut(id.0) else {
            return Err(RecordError::UnknownTopic {
                path: self.part.path.clone(),
                id: id.0,
            });
        };
        let data = match self.cdr.encode(message) {
            Ok(d) => d,
            Err(source) => {
                return Err(RecordError::Encode {
                    path: self.part.path.clone(),
                    topic: topic.name.clone(),
                    source,
                });
            }
        };
        topic.sequence = topic.sequence.wrapping_add(1);
        topic.messages += 1;
        if topic.durability == Durability::TransientLocal {
            // Rare (`/tf_static`, once per arm): allocating here is fine.
            if topic.latched.len() == MAX_LATCHED {
                topic.latched.remove(0);
            }
            topic.latched.push((publish_time, data.to_vec()));
        }
        let header = MessageHeader {
            channel_id: topic.channel_id,
            sequence: topic.sequence,
            log_time,
            publish_time,
        };
        if let Err(e) = self.part.writer.write_to_known_channel(&header, data) {
            return Err(self.mcap_err(e));
        }
        self.part.log_ns = Some(match self.part.log_ns {
            None => (log_time, log_time),
            Some((first, last)) => (first, last.max(log_time)),
        });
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
        match self.part.writer.flush() {
            Ok(()) => {
                self.part.complete_bytes = self.part.disk.written.load(Ordering::Relaxed);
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

    /// This part spans its recorded time (the part span set): time to
    /// [`roll`](Self::roll). False once the recording is lost or finished.
    pub fn part_due(&self) -> bool {
        !self.lost
            && !self.finished
            && self.part_span.is_some_and(|span| {
                self.part.log_ns.is_some_and(|(first, last)| {
                    Duration::from_nanos(last.saturating_sub(first)) >= span
                })
            })
    }

    /// Finishes the current part (its last chunk, summary and footer) and
    /// continues in a new file at `next`: every schema, channel and metadata
    /// record again, and each latched topic's messages, stamped with the
    /// newest log time so far, so the part opens on its own. Topic handles,
    /// sequences and counts go on. A failure finishing the part or creating
    /// the next is [`RecordError::Lost`]: nothing more is recorded.
    pub fn roll(&mut self, next: &Path) -> Result<(), RecordError> {
        if self.lost || self.finished {
            return Ok(());
        }
        let log_ns = self.part.log_ns.map_or(0, |(_, last)| last);
        self.finish()?;
        let part = match Part::create(next) {
            Ok(p) => p,
            Err(e) => {
                self.lost = true;
                let source = match e {
                    RecordError::Create { source, .. } => mcap::McapError::Io(source),
                    RecordError::Mcap { source, .. } => source,
                    other => mcap::McapError::Io(std::io::Error::other(other.to_string())),
                };
                return Err(RecordError::Lost {
                    path: next.to_path_buf(),
                    kept_bytes: 0,
                    source,
                });
            }
        };
        // The finished writer goes with the old part, and its chunk indexes with it.
        self.part = part;
        self.finished = false;
        self.pending_since = None;
        let written = self
            .metadata
            .iter()
            .try_for_each(|record| self.part.writer.write_metadata(record));
        written.map_err(|e| self.mcap_err(e))?;
        for i in 0..self.topics.len() {
            let t = &self.topics[i];
            let (name, schema_name, schema_text) =
                (t.name.clone(), t.schema_name.clone(), t.schema_text.clone());
            let channel_id = self.add_channel(&name, &schema_name, &schema_text, t.durability)?;
            let topic = &mut self.topics[i];
            topic.channel_id = channel_id;
            for (publish_time, body) in &topic.latched {
                topic.sequence = topic.sequence.wrapping_add(1);
                topic.messages += 1;
                let header = MessageHeader {
                    channel_id,
                    sequence: topic.sequence,
                    log_time: log_ns,
                    publish_time: *publish_time,
                };
                if let Err(e) = self.part.writer.write_to_known_channel(&header, body) {
                    return Err(self.mcap_err(e));
                }
                self.part.log_ns = Some((log_ns, log_ns));
            }
        }
        // Its channels at once, as the first part's: a logger killed now
        // leaves a part that lists every topic.
        self.flush()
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
        if let Err(e) = self.part.writer.finish() {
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
            if let Err(e) = self.part.writer.finish() {
                tracing::error!(path = %self.part.path.display(), error = %e, "could not finish recording");
            }
        }
    }
}
