//! A config file's text with its path: parse it, and point errors at lines.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::de::DeTable;

use crate::error::ConfigError;
use crate::keypath::{key_path_at, line_of, span_of};

/// The text of one TOML config file and where it came from.
///
/// [`Document::parse`] deserializes it with every serde error turned into a
/// [`ConfigError`] that names the key path and line the parser pointed at;
/// [`Document::error`] makes the same kind of error for a semantic check
/// (a value that is wrong only in context) by looking the key path up.
#[derive(Debug, Clone)]
pub struct Document {
    file: PathBuf,
    text: String,
}

impl Document {
    /// The document `text`, as if read from `file`.
    pub fn new(file: impl Into<PathBuf>, text: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            text: text.into(),
        }
    }

    /// Reads `path`.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::read(path, &e))?;
        Ok(Self::new(path, text))
    }

    /// The file this document came from (the name every error starts with).
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// The file's text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The whole file deserialized as `T`.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        toml::from_str(&self.text).map_err(|e| self.toml_error(&e))
    }

    /// An error about `key` (a path like `world.surfaces[1].gap_m`), located
    /// at the line where the key, or its deepest present ancestor, is written.
    pub fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        let err = ConfigError::new(&self.file, key, message);
        match self.line_of(key) {
            Some(line) => err.at_line(line),
            None => err,
        }
    }

    /// `err` (from a parser of a sub-table, with keys relative to `prefix`)
    /// re-based onto this document: file, full key path and line.
    pub fn locate(&self, err: ConfigError, prefix: &str) -> ConfigError {
        let err = err.within(prefix);
        let line = err.line.or_else(|| self.line_of(&err.key));
        ConfigError {
            file: self.file.clone(),
            line,
            ..err
        }
    }

    /// The line where `key` is written (or its deepest present ancestor).
    pub fn line_of(&self, key: &str) -> Option<usize> {
        let doc = DeTable::parse(&self.text).ok()?;
        let span = span_of(doc.get_ref(), key)?;
        Some(line_of(&self.text, span.start))
    }

    /// `e`, an error of toml over this document's text (from a parse done
    /// outside [`Document::parse`]), with the key path and line it points at.
    fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        let message = tidy(e.message());
        match e.span() {
            Some(span) => {
                let key = DeTable::parse(&self.text)
                    .ok()
                    .and_then(|doc| key_path_at(doc.get_ref(), span.start))
                    .unwrap_or_default();
                ConfigError::new(&self.file, key, message).at_line(line_of(&self.text, span.start))
            }
            None => ConfigError::new(&self.file, "", message),
        }
    }
}

/// serde speaks Rust types; the reader of a config file thinks in TOML forms.
fn tidy(message: &str) -> String {
    let mut m = message.trim().to_string();
    for (rust, form) in [
        ("expected f64", "expected a number"),
        ("expected u8", "expected a non-negative integer"),
        ("expected u16", "expected a non-negative integer"),
        ("expected u32", "expected a non-negative integer"),
        ("expected u64", "expected a non-negative integer"),
        ("expected usize", "expected a non-negative integer"),
        ("expected a boolean", "expected true or false"),
    ] {
        if let Some(pos) = m.find(rust) {
            m.replace_range(pos..pos + rust.len(), form);
        }
    }
    m
}
