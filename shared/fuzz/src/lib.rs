//! What the fuzz targets share: fuzzer bytes turned into a config file's
//! text (raw, the shipped file with edits, or TOML-like text of its words)
//! and the property every config parser keeps, as in the property tests
//! (`reflex_test_kit::mutate`).

use std::path::Path;

use reflex_config::ConfigError;
use reflex_test_kit::mutate::{self, Edit, Mutant, Rejection};

/// Most edits stacked on one shipped file.
const MAX_EDITS: usize = 4;

/// A text for a parser from `data`, and the edit that made it when there was
/// exactly one: byte 0 chooses raw text (the rest as UTF-8, lossy), up to
/// [`MAX_EDITS`] edits of the shipped file `shipped[i]` (10 bytes each: file
/// or edit kind, then where), or TOML-like text of that file's words (two
/// bytes a token). Also returns the chosen file's index.
pub fn text_input(data: &[u8], shipped: &[&str]) -> (usize, String, Option<Mutant>) {
    let Some((&mode, rest)) = data.split_first() else {
        return (0, String::new(), None);
    };
    let file = usize::from(rest.first().copied().unwrap_or(0)) % shipped.len().max(1);
    let base = shipped.get(file).copied().unwrap_or_default();
    match mode % 3 {
        0 => (file, String::from_utf8_lossy(rest).into_owned(), None),
        1 => {
            let mut text = base.to_owned();
            let mut applied = Vec::new();
            for chunk in rest
                .get(1..)
                .unwrap_or_default()
                .chunks_exact(10)
                .take(MAX_EDITS)
            {
                let edit = Edit::ALL[usize::from(chunk[0]) % Edit::ALL.len()];
                let mut pick = [0u8; 8];
                pick.copy_from_slice(&chunk[1..9]);
                let pick = u64::from_le_bytes(pick) as usize;
                if let Some(m) = mutate::mutate(&text, edit, pick) {
                    text.clone_from(&m.text);
                    applied.push(m);
                }
            }
            let single = (applied.len() == 1).then(|| applied.remove(0));
            (file, text, single)
        }
        _ => {
            let picks: Vec<usize> = rest
                .get(1..)
                .unwrap_or_default()
                .chunks_exact(2)
                .map(|p| usize::from(u16::from_le_bytes([p[0], p[1]])))
                .collect();
            (
                file,
                mutate::tomlish(&mutate::vocabulary(base), &picks),
                None,
            )
        }
    }
}

/// Panics (a finding) unless `outcome` keeps the parsers' property: see
/// `reflex_test_kit::mutate::check_rejection`.
pub fn check(
    file: &Path,
    text: &str,
    mutant: Option<&Mutant>,
    free_tables: &[&str],
    outcome: Option<&ConfigError>,
) {
    let display = outcome.map(ToString::to_string).unwrap_or_default();
    let rejection = outcome.map(|e| Rejection {
        file: &e.file,
        key: &e.key,
        line: e.line,
        message: &e.message,
        display: &display,
    });
    if let Err(broken) = mutate::check_rejection(file, text, mutant, free_tables, rejection) {
        panic!("{broken}\n--- text ---\n{text}");
    }
}
