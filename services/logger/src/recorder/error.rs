//! What can go wrong creating or writing a recording.

use std::path::PathBuf;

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
    /// A [`TopicId`](super::TopicId) that this recorder did not hand out.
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
