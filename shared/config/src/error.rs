//! The one configuration error type.

use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration file that could not be read or is wrong.
///
/// `Display` gives the whole story: `file: key: message (line N)`; the key
/// is omitted for whole-file errors and the line where it is not known.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    /// The file the error is about, as given to the parser.
    pub file: PathBuf,
    /// Key path of the offending value, e.g. `services[1].rate_hz`; empty for
    /// errors about the whole file (unreadable, not TOML).
    pub key: String,
    /// 1-based line of the offending key or value, when known.
    pub line: Option<usize>,
    /// What was wrong and what was expected.
    pub message: String,
}

impl ConfigError {
    /// An error about `key` of `file`, without a line.
    pub fn new(file: impl AsRef<Path>, key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            file: file.as_ref().to_path_buf(),
            key: key.into(),
            line: None,
            message: message.into(),
        }
    }

    /// `file` could not be read.
    pub fn read(file: impl AsRef<Path>, source: &std::io::Error) -> Self {
        Self::new(file, "", format!("cannot read: {source}"))
    }

    /// The same error, located at `line`.
    pub fn at_line(mut self, line: usize) -> Self {
        self.line = Some(line);
        self
    }

    /// The same error with `prefix` put before its key: a sub-table validated
    /// on its own reports its keys relative to itself.
    pub fn within(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.key = join_key(prefix, &self.key);
        }
        self
    }
}

/// `prefix` and `key` joined as a key path (`a.b` + `c[1]` → `a.b.c[1]`,
/// `a.b` + `[2].c` → `a.b[2].c`).
pub(crate) fn join_key(prefix: &str, key: &str) -> String {
    if key.is_empty() {
        prefix.to_owned()
    } else if prefix.is_empty() || key.starts_with('[') {
        format!("{prefix}{key}")
    } else {
        format!("{prefix}.{key}")
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.file.display())?;
        if !self.key.is_empty() {
            write!(f, "{}: ", self.key)?;
        }
        f.write_str(&self.message)?;
        if let Some(line) = self.line {
            write!(f, " (line {line})")?;
        }
        Ok(())
    }
}
