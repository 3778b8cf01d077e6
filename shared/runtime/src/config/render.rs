//! Turns toml/serde errors into `file: key.path: expected …` messages: the error's
//! byte span is mapped back to the key path through toml's spanned document tree.

use std::ops::Range;
use std::path::Path;

use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::ConfigError;

/// Deserialize `text` (the contents of `file`) into `T`.
pub(crate) fn from_toml<T: DeserializeOwned>(file: &Path, text: &str) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let (key, location) = match e.span() {
            Some(span) => {
                let key = DeTable::parse(text)
                    .ok()
                    .and_then(|doc| key_path_at(doc.get_ref(), span.start))
                    .unwrap_or_default();
                (key, format!(" (line {})", line_of(text, span.start)))
            }
            None => (String::new(), String::new()),
        };
        ConfigError::invalid(file, key, format!("{}{location}", tidy(e.message())))
    })
}

fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// serde speaks Rust types; the reader of a config file thinks in TOML forms.
fn tidy(message: &str) -> String {
    let mut m = message.trim().to_string();
    for (rust, form) in [
        ("expected f64", "expected a number"),
        ("expected u32", "expected a non-negative integer"),
        ("expected u64", "expected a non-negative integer"),
        ("expected usize", "expected a non-negative integer"),
        ("expected a string", "expected a string"),
        ("expected a boolean", "expected true or false"),
    ] {
        if let Some(pos) = m.find(rust) {
            m.replace_range(pos..pos + rust.len(), form);
        }
    }
    m
}

fn contains(span: &Range<usize>, offset: usize) -> bool {
    span.start <= offset && offset < span.end.max(span.start + 1)
}

/// The deepest key whose key or value span holds `offset`, as `a.b[2].c`.
fn key_path_at(table: &DeTable<'_>, offset: usize) -> Option<String> {
    let mut path = String::new();
    if walk_table(table, offset, &mut path) {
        Some(path)
    } else {
        None
    }
}

fn push_key(path: &mut String, key: &str) {
    if !path.is_empty() {
        path.push('.');
    }
    path.push_str(key);
}

fn walk_table(table: &DeTable<'_>, offset: usize, path: &mut String) -> bool {
    for (key, value) in table.iter() {
        let before = path.len();
        push_key(path, key.get_ref());
        if contains(&key.span(), offset) {
            return true;
        }
        if walk_value(value, offset, path) || contains(&value.span(), offset) {
            return true;
        }
        path.truncate(before);
    }
    false
}

fn walk_value(value: &Spanned<DeValue<'_>>, offset: usize, path: &mut String) -> bool {
    match value.get_ref() {
        DeValue::Table(t) => walk_table(t, offset, path),
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                let before = path.len();
                path.push_str(&format!("[{i}]"));
                if walk_value(item, offset, path) || contains(&item.span(), offset) {
                    return true;
                }
                path.truncate(before);
            }
            false
        }
        _ => false,
    }
}
