//! What a recording file holds, finished or cut off: `reflex up` lists
//! every part of a run's recording (`reflex_runtime::recording_files`) with
//! this at the end of the run, so a logger that died mid-run is reported
//! with what its file still holds.

use std::path::{Path, PathBuf};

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
/// file, message by message up to the cut of one that was cut off.
pub fn inspect(path: &Path) -> Result<FileContents, InspectError> {
    let bytes = std::fs::read(path).map_err(|source| InspectError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    if !bytes.starts_with(MAGIC) {
        return Err(InspectError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let complete = bytes.len() >= 2 * MAGIC.len() && bytes.ends_with(MAGIC);
    if complete
        && let Ok(Some(summary)) = mcap::Summary::read(&bytes)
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
    let mut messages = 0;
    let mut times: Option<(u64, u64)> = None;
    if let Ok(stream) = mcap::MessageStream::new(&bytes) {
        for message in stream {
            let Ok(m) = message else { break };
            messages += 1;
            times = Some(match times {
                None => (m.log_time, m.log_time),
                Some((lo, hi)) => (lo.min(m.log_time), hi.max(m.log_time)),
            });
        }
    }
    Ok(FileContents {
        path: path.to_path_buf(),
        complete,
        messages,
        log_time_ns: times,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recorder::{DEFAULT_CHUNK_PERIOD, Recorder};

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
}
