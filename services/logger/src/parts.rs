//! What a recording file holds, finished or cut off: `reflex up` lists
//! every part of a run's recording (`reflex_runtime::recording_files`) with
//! this at the end of the run, so a logger that died mid-run is reported
//! with what its file still holds.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, SummaryReadEvent, SummaryReader};

/// The MCAP magic that opens and closes a finished file.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// What one recording file holds.
#[derive(Debug, Clone, PartialEq)]
pub struct FileContents {
    /// The file.
    pub path: PathBuf,
    /// It ends with the MCAP footer: its logger finished it. A file without
    /// one was cut off (its logger died) and holds what came before the cut.
    pub complete: bool,
    /// Messages readable from it.
    pub messages: u64,
    /// `log_time` of its first and last readable message, ns.
    pub log_time_ns: Option<(u64, u64)>,
}

/// Why a file could not be inspected.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// It could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// It does not start like an MCAP file.
    #[error("{path}: not an MCAP file (no MCAP magic at its start)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
}

/// Reads `path` and counts what it holds: from the summary of a finished
/// file, message by message up to the cut of one that was cut off. The file
/// is read through a small buffer, never whole: `reflex up` inspects every
/// part of a run's recording at its end, and a 10-minute lockstep run of the
/// full loop records ~650 MB (read whole, that much resident in the supervisor).
pub fn inspect(path: &Path) -> Result<FileContents, InspectError> {
    let read_err = |source| InspectError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mut file = File::open(path).map_err(read_err)?;
    let len = file.metadata().map_err(read_err)?.len();
    let magic_len = MAGIC.len() as u64;
    let mut magic = [0u8; MAGIC.len()];
    if len < magic_len || file.read_exact(&mut magic).is_err() || magic != MAGIC {
        return Err(InspectError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let complete = len >= 2 * magic_len && {
        file.seek(SeekFrom::End(-(magic_len as i64)))
            .map_err(read_err)?;
        file.read_exact(&mut magic).map_err(read_err)?;
        magic == MAGIC
    };
    if complete
        && let Ok(Some(summary)) = read_summary(&mut file)
        && let Some(stats) = summary.stats
    {
        let times =
            (stats.message_count > 0).then_some((stats.message_start_time, stats.message_end_time));
        return Ok(FileContents {
            path: path.to_path_buf(),
            complete,
            messages: stats.message_count,
            log_time_ns: times,
        });
    }
    // Cut off (or no statistics): every message before the first unreadable record.
    file.seek(SeekFrom::Start(0)).map_err(read_err)?;
    let mut messages = 0;
    let mut times: Option<(u64, u64)> = None;
    let mut reader = LinearReader::new();
    while let Some(Ok(event)) = reader.next_event() {
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(read_err)?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data) {
                Ok(Record::Message { header, .. }) => {
                    messages += 1;
                    let t = header.log_time;
                    times = Some(match times {
                        None => (t, t),
                        Some((lo, hi)) => (lo.min(t), hi.max(t)),
                    });
                }
                Ok(_) => {}
                Err(_) => break,
            },
        }
    }
    Ok(FileContents {
        path: path.to_path_buf(),
        complete,
        messages,
        log_time_ns: times,
    })
}

/// The summary section of a finished file, read from its footer on.
fn read_summary(file: &mut File) -> mcap::McapResult<Option<mcap::Summary>> {
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need))?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(file.seek(to)?),
        }
    }
    Ok(reader.finish())
}

/// Tells a part's opening repeats from new samples while a recording's
/// parts are read in order: every part after the first opens with the
/// latched (transient-local) topics' latest messages again
/// ([`crate::recorder::Recorder::roll`]), and a restarted logger's part with
/// what their publishers' history hands it again. Only latched topics are
/// checked, each against its latest [`crate::recorder::MAX_LATCHED`] kept
/// messages, until its first new message of the part.
#[derive(Debug, Default)]
pub struct OpeningRepeats {
    kept: std::collections::HashMap<String, std::collections::VecDeque<(u64, Vec<u8>)>>,
    started: std::collections::HashSet<String>,
}

impl OpeningRepeats {
    /// The next part begins.
    pub fn next_part(&mut self) {
        self.started.clear();
    }

    /// Whether the message (`publish_time`, CDR `data`) on `topic`, whose
    /// channel has `channel_metadata`, repeats one kept from an earlier
    /// part; a latched topic's new message is remembered.
    pub fn is_repeat(
        &mut self,
        topic: &str,
        channel_metadata: &std::collections::BTreeMap<String, String>,
        publish_time: u64,
        data: &[u8],
    ) -> bool {
        crate::recorder::is_transient_local(channel_metadata)
            && self.is_latched_repeat(topic, publish_time, data)
    }

    /// As [`OpeningRepeats::is_repeat`] for a message of a topic the caller
    /// knows to be latched ([`crate::recorder::is_transient_local`]).
    pub fn is_latched_repeat(&mut self, topic: &str, publish_time: u64, data: &[u8]) -> bool {
        let kept = self.kept.entry(topic.to_string()).or_default();
        if !self.started.contains(topic)
            && kept
                .iter()
                .any(|(p, d)| *p == publish_time && d[..] == data[..])
        {
            return true;
        }
        self.started.insert(topic.to_string());
        if kept.len() == crate::recorder::MAX_LATCHED {
            kept.pop_front();
        }
        kept.push_back((publish_time, data.to_vec()));
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recorder::{DEFAULT_CHUNK_PERIOD, Durability, Recorder, channel_metadata};

    fn temp_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("reflex-logger-parts-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn write(path: &Path, messages: u64) {
        let mut r = Recorder::create(path, DEFAULT_CHUNK_PERIOD).unwrap();
        let t = r.add_topic("/a", "a/msg/B", "float64 x\n").unwrap();
        for i in 0..messages {
            r.write(t, 1_000 + i, 1_000 + i, &1.5f64, std::time::Instant::now())
                .unwrap();
        }
        r.finish().unwrap();
    }

    #[test]
    fn a_finished_file_and_a_cut_off_one_are_told_apart() {
        let dir = temp_dir("inspect");
        let path = dir.join("run.mcap");
        write(&path, 50);
        let whole = inspect(&path).unwrap();
        assert!(whole.complete);
        assert_eq!(whole.messages, 50);
        assert_eq!(whole.log_time_ns, Some((1_000, 1_049)));
        // Cut inside the footer: no longer complete, every message still readable.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() - 4]).unwrap();
        let partial = inspect(&cut).unwrap();
        assert!(!partial.complete);
        assert_eq!(partial.messages, 50);
        std::fs::write(&cut, b"not mcap").unwrap();
        assert!(matches!(inspect(&cut), Err(InspectError::NotMcap { .. })));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_a_latched_topics_opening_repeats_are_left_out() {
        let latched = channel_metadata(Durability::TransientLocal, "tf2_msgs/msg/TFMessage", "");
        let volatile = channel_metadata(Durability::Volatile, "reflex_msgs/msg/Health", "");
        let mut r = OpeningRepeats::default();
        r.next_part();
        assert!(!r.is_repeat("/tf_static", &latched, 1, b"merlin"));
        assert!(!r.is_repeat("/tf_static", &latched, 2, b"freflex"));
        assert!(!r.is_repeat("/health", &volatile, 3, b"same"));
        r.next_part();
        // The new part opens with both fixed frames again: repeats.
        assert!(r.is_repeat("/tf_static", &latched, 1, b"merlin"));
        assert!(r.is_repeat("/tf_static", &latched, 2, b"freflex"));
        // A volatile topic's equal message is a sample of its own.
        assert!(!r.is_repeat("/health", &volatile, 3, b"same"));
        // Once the topic's new messages have started, an equal one is new.
        assert!(!r.is_repeat("/tf_static", &latched, 4, b"new"));
        assert!(!r.is_repeat("/tf_static", &latched, 1, b"merlin"));
    }
}
