//! Damaged config files for the parsers' property tests and fuzz targets.
//!
//! [`mutate`] applies one [`Edit`] (drop a line, duplicate a key, change a
//! number to a string / NaN / infinity / a huge or negative value, misspell a
//! key, cut the file short) to a shipped file; [`tomlish`] strings tokens of
//! a file's own vocabulary into TOML-like text. Both take plain indices as
//! their choices, so that proptest (which shrinks them) or a fuzzer's bytes
//! can drive them while this crate stays free of dependencies.
//! [`check_rejection`] is the property every parser must keep: an error
//! names the file, and the key or the line; an edit that no valid file can
//! contain is refused, at the edited line.

use std::path::Path;

/// The seed of every property test: fixed, so that a CI run is reproducible
/// and its time known; `REFLEX_PROPTEST_SEED=<u64>` explores other cases.
pub fn proptest_seed() -> u64 {
    std::env::var("REFLEX_PROPTEST_SEED")
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0x5EED_2026_0012)
}

/// The configuration of every property test: `cases` cases from
/// [`proptest_seed`], no failure files written into the source tree.
pub fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(proptest_seed()),
        ..proptest::test_runner::Config::default()
    }
}

/// One kind of damage to a config file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Edit {
    /// Removes a line that is neither blank nor a comment.
    DropLine,
    /// Writes a one-line `key = value` twice: TOML refuses the second.
    DuplicateKey,
    /// Quotes a number: `x = 1.5` → `x = "1.5"`.
    NumberToString,
    /// `x = 1.5` → `x = nan`.
    NumberToNan,
    /// `x = 1.5` → `x = inf`.
    NumberToInf,
    /// `x = 1.5` → `x = 1e300`, an integer → `i64::MAX`.
    NumberToHuge,
    /// Flips a number's sign.
    NumberToNegative,
    /// `baud = 1` → `baudd = 1`: an unknown key.
    MisspellKey,
    /// Cuts the text short at a character boundary.
    Truncate,
}

impl Edit {
    /// Every kind, for strategies that pick one by index.
    pub const ALL: [Edit; 9] = [
        Self::DropLine,
        Self::DuplicateKey,
        Self::NumberToString,
        Self::NumberToNan,
        Self::NumberToInf,
        Self::NumberToHuge,
        Self::NumberToNegative,
        Self::MisspellKey,
        Self::Truncate,
    ];

    /// True for an edit that no valid file can contain, so that the parser
    /// must refuse it (TOML's duplicate key, `deny_unknown_fields`).
    pub const fn must_reject(self) -> bool {
        matches!(self, Self::DuplicateKey | Self::MisspellKey)
    }
}

/// A damaged copy of a file and where the damage is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mutant {
    /// What was done.
    pub edit: Edit,
    /// 1-based line of the edit in the damaged text (for a dropped line, the
    /// line that took its place).
    pub line: usize,
    /// The bare key of the edited `key = value` line (as written after the
    /// edit), empty for edits not tied to one.
    pub key: String,
    /// The `[table]` or `[[table]]` header above the edited line, empty at
    /// the top level.
    pub table: String,
    /// The damaged text.
    pub text: String,
}

/// One `key = value` line whose value ends on the same line.
struct Assignment {
    index: usize,
    key: String,
    table: String,
}

fn is_bare_key(key: &str) -> bool {
    !key.is_empty()
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// The value part of `rest` (after `=`), without a trailing comment, when it
/// closes on this line: balanced brackets and no multi-line string.
fn one_line_value(rest: &str) -> Option<std::ops::Range<usize>> {
    if rest.contains("\"\"\"") || rest.contains("'''") {
        return None;
    }
    let mut depth = 0i32;
    let mut in_string = None;
    let mut end = rest.len();
    let mut escaped = false;
    for (i, c) in rest.char_indices() {
        match in_string {
            Some(q) => {
                if escaped {
                    escaped = false;
                } else if c == '\\' && q == '"' {
                    escaped = true;
                } else if c == q {
                    in_string = None;
                }
            }
            None => match c {
                '"' | '\'' => in_string = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                '#' => {
                    end = i;
                    break;
                }
                _ => {}
            },
        }
    }
    if depth != 0 || in_string.is_some() {
        return None;
    }
    let value = &rest[..end];
    let start = value.len() - value.trim_start().len();
    let stop = value.trim_end().len();
    (start < stop).then_some(start..stop)
}

/// A number written in the file: a value, or an item of a list.
struct Number {
    index: usize,
    key: String,
    table: String,
    /// Byte range of the number within its line.
    range: std::ops::Range<usize>,
}

/// The one-line assignments of `lines`, and every number of their values and
/// of the lines of multi-line lists (attributed to the list's key).
fn scan(lines: &[&str]) -> (Vec<Assignment>, Vec<Number>) {
    let mut table = String::new();
    let mut found = Vec::new();
    let mut numbers = Vec::new();
    // Lines inside a multi-line list belong to the key above them.
    let mut open: Option<(i32, String)> = None;
    for (index, line) in lines.iter().enumerate() {
        if let Some((depth, key)) = open.take() {
            numbers.extend(numbers_in(line, 0..line.len()).map(|range| Number {
                index,
                key: key.clone(),
                table: table.clone(),
                range,
            }));
            let depth = depth + bracket_balance(line);
            if depth > 0 {
                open = Some((depth, key));
            }
            continue;
        }
        let trimmed = line.trim();
        if trimmed.starts_with('[') {
            table = trimmed
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or_default()
                .trim()
                .to_owned();
            continue;
        }
        let Some((key, rest)) = line.split_once('=') else {
            continue;
        };
        let key = key.trim();
        if !is_bare_key(key) {
            continue;
        }
        let offset = line.len() - rest.len();
        numbers.extend(numbers_in(line, offset..line.len()).map(|range| Number {
            index,
            key: key.to_owned(),
            table: table.clone(),
            range,
        }));
        match one_line_value(rest) {
            Some(_) => found.push(Assignment {
                index,
                key: key.to_owned(),
                table: table.clone(),
            }),
            None => {
                let depth = bracket_balance(rest);
                if depth > 0 {
                    open = Some((depth, key.to_owned()));
                }
            }
        }
    }
    (found, numbers)
}

/// Byte ranges of the numbers in `line[within]`, before any comment; none in
/// a part that holds a string (a number there may be text).
fn numbers_in(
    line: &str,
    within: std::ops::Range<usize>,
) -> impl Iterator<Item = std::ops::Range<usize>> {
    let part = &line[within.clone()];
    let code = part.split('#').next().unwrap_or_default();
    let quoted = code.contains('"') || code.contains('\'');
    let mut ranges = Vec::new();
    let mut start = None;
    for (i, c) in code
        .char_indices()
        .chain(std::iter::once((code.len(), ' ')))
    {
        let number_char = c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.' | '_');
        match (start, number_char) {
            (None, true) => start = Some(i),
            (Some(s), false) => {
                if is_number(&code[s..i]) {
                    ranges.push(within.start + s..within.start + i);
                }
                start = None;
            }
            _ => {}
        }
    }
    if quoted {
        ranges.clear();
    }
    ranges.into_iter()
}

/// Opening minus closing brackets outside strings and comments (rough: what
/// the shipped files use).
fn bracket_balance(text: &str) -> i32 {
    let code = text.split('#').next().unwrap_or_default();
    let mut balance = 0;
    let mut in_string = false;
    for c in code.chars() {
        match c {
            '"' => in_string = !in_string,
            '[' | '{' if !in_string => balance += 1,
            ']' | '}' if !in_string => balance -= 1,
            _ => {}
        }
    }
    balance
}

fn is_number(value: &str) -> bool {
    let v = value.replace('_', "");
    !v.is_empty() && (v.parse::<i64>().is_ok() || v.parse::<f64>().is_ok_and(f64::is_finite))
}

fn join(lines: &[String], trailing_newline: bool) -> String {
    let mut text = lines.join("\n");
    if trailing_newline {
        text.push('\n');
    }
    text
}

/// `text` with one `edit`; `pick` chooses where (taken modulo the number of
/// places the edit applies to). None when the edit applies nowhere (a file
/// without numbers has nothing to turn into NaN).
pub fn mutate(text: &str, edit: Edit, pick: usize) -> Option<Mutant> {
    let lines: Vec<&str> = text.lines().collect();
    let trailing_newline = text.ends_with('\n');
    let mut owned: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
    let (found, numbers) = scan(&lines);
    let mutant = |line: usize, key: &str, table: &str, text: String| Mutant {
        edit,
        line,
        key: key.to_owned(),
        table: table.to_owned(),
        text,
    };
    match edit {
        Edit::DropLine => {
            let content: Vec<usize> = (0..lines.len())
                .filter(|&i| {
                    let t = lines[i].trim();
                    !t.is_empty() && !t.starts_with('#')
                })
                .collect();
            let index = *content.get(pick % content.len().max(1))?;
            owned.remove(index);
            Some(mutant(index + 1, "", "", join(&owned, trailing_newline)))
        }
        Edit::DuplicateKey => {
            let a = found.get(pick % found.len().max(1))?;
            owned.insert(a.index + 1, lines[a.index].to_owned());
            Some(mutant(
                a.index + 2,
                &a.key,
                &a.table,
                join(&owned, trailing_newline),
            ))
        }
        Edit::MisspellKey => {
            let a = found.get(pick % found.len().max(1))?;
            let last = a.key.chars().last()?;
            let key = format!("{}{last}", a.key);
            let line = lines[a.index];
            let at = line.find(a.key.as_str())?;
            owned[a.index] = format!("{}{key}{}", &line[..at], &line[at + a.key.len()..]);
            Some(mutant(
                a.index + 1,
                &key,
                &a.table,
                join(&owned, trailing_newline),
            ))
        }
        Edit::NumberToString
        | Edit::NumberToNan
        | Edit::NumberToInf
        | Edit::NumberToHuge
        | Edit::NumberToNegative => {
            let a = numbers.get(pick % numbers.len().max(1))?;
            let line = lines[a.index];
            let value = &line[a.range.clone()];
            let integer = value.replace('_', "").parse::<i64>().is_ok();
            let new = match edit {
                Edit::NumberToString => format!("\"{value}\""),
                Edit::NumberToNan => "nan".to_owned(),
                Edit::NumberToInf => "inf".to_owned(),
                Edit::NumberToHuge if integer => i64::MAX.to_string(),
                Edit::NumberToHuge => "1e300".to_owned(),
                _ => match value.strip_prefix('-') {
                    Some(positive) => positive.to_owned(),
                    None => format!("-{}", value.trim_start_matches('+')),
                },
            };
            owned[a.index] = format!("{}{new}{}", &line[..a.range.start], &line[a.range.end..]);
            Some(mutant(
                a.index + 1,
                &a.key,
                &a.table,
                join(&owned, trailing_newline),
            ))
        }
        Edit::Truncate => {
            let mut at = pick % (text.len() + 1);
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            let line = text[..at].matches('\n').count() + 1;
            Some(mutant(line, "", "", text[..at].to_owned()))
        }
    }
}

/// Tokens of TOML-like text built from `vocabulary` (the words of a file)
/// and TOML's punctuation; `picks` chooses each token (modulo the count).
pub fn tomlish(vocabulary: &[String], picks: &[usize]) -> String {
    const PUNCTUATION: [&str; 30] = [
        " = ",
        "\n",
        "\n",
        "[",
        "]",
        "[[",
        "]]",
        "{",
        "}",
        ", ",
        ".",
        "\"",
        "'",
        "#",
        "-",
        "0",
        "1",
        "-1",
        "2.5",
        "1e309",
        "nan",
        "inf",
        "-inf",
        "true",
        "false",
        "\"\"\"",
        "\\",
        "9223372036854775808",
        "1979-05-27",
        "\u{fffd}",
    ];
    let count = PUNCTUATION.len() + vocabulary.len();
    let mut text = String::new();
    for &p in picks {
        let i = p % count;
        match PUNCTUATION.get(i) {
            Some(t) => text.push_str(t),
            None => text.push_str(&vocabulary[i - PUNCTUATION.len()]),
        }
    }
    text
}

/// The words of `text` (keys, table names, quoted strings' contents): the
/// vocabulary that makes [`tomlish`] text reach past the first key check.
pub fn vocabulary(text: &str) -> Vec<String> {
    let mut words: Vec<String> = text
        .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '-' || c == '.'))
        .filter(|w| !w.is_empty())
        .map(str::to_owned)
        .collect();
    words.sort();
    words.dedup();
    words
}

/// The parts of a config error the property looks at (the kit has no
/// dependency on `reflex-config`; callers copy the fields of `ConfigError`).
#[derive(Clone, Copy, Debug)]
pub struct Rejection<'a> {
    /// `ConfigError::file`.
    pub file: &'a Path,
    /// `ConfigError::key`.
    pub key: &'a str,
    /// `ConfigError::line`.
    pub line: Option<usize>,
    /// `ConfigError::message`.
    pub message: &'a str,
    /// The error's `Display`.
    pub display: &'a str,
}

/// The property of every parser's outcome on damaged text: an error names
/// `file`, has a message, and a key or a line that lies within the text (its
/// `Display` showing them); an edit that no valid file can contain
/// (`Edit::must_reject`, outside `free_tables`, whose keys are free-form) is
/// One case of the damaged-file property: shipped file `file` (modulo how
/// many there are) with `edit` at `pick`, handed to `check` with its mutant
/// (nothing to check where the edit does not apply).
pub fn damaged_case<E>(
    files: &[(std::path::PathBuf, String)],
    file: usize,
    edit: Edit,
    pick: usize,
    check: impl Fn(&Path, &str, Option<&Mutant>) -> Result<(), E>,
) -> Result<(), E> {
    let (path, text) = &files[file % files.len()];
    match mutate(text, edit, pick) {
        Some(m) => check(path, &m.text, Some(&m)),
        None => Ok(()),
    }
}

/// One case of the TOML-like-text property: text from the words of shipped
/// file `file` (modulo how many), chosen by `picks`, handed to `check`.
pub fn tomlish_case<E>(
    files: &[(std::path::PathBuf, String)],
    file: usize,
    picks: &[usize],
    check: impl Fn(&Path, &str, Option<&Mutant>) -> Result<(), E>,
) -> Result<(), E> {
    let (path, text) = &files[file % files.len()];
    check(path, &tomlish(&vocabulary(text), picks), None)
}

/// refused at its line. `Err` says what broke.
pub fn check_rejection(
    file: &Path,
    text: &str,
    mutant: Option<&Mutant>,
    free_tables: &[&str],
    outcome: Option<Rejection<'_>>,
) -> Result<(), String> {
    let must_reject = mutant.is_some_and(|m| {
        m.edit.must_reject() && !(m.edit == Edit::MisspellKey && free_tables.contains(&&*m.table))
    });
    let Some(r) = outcome else {
        return if must_reject {
            Err(format!("accepted a file the edit made invalid: {mutant:?}"))
        } else {
            Ok(())
        };
    };
    if r.file != file {
        return Err(format!(
            "error names file {}, not {}: {}",
            r.file.display(),
            file.display(),
            r.display
        ));
    }
    if r.message.trim().is_empty() {
        return Err(format!("error without a message: {}", r.display));
    }
    if r.key.is_empty() && r.line.is_none() {
        return Err(format!(
            "error names neither a key nor a line: {}",
            r.display
        ));
    }
    // A line past the end only for text that ends in a newline (the parser
    // points at the empty last line).
    let lines = text.lines().count() + 1;
    if let Some(line) = r.line
        && !(1..=lines).contains(&line)
    {
        return Err(format!(
            "error points at line {line} of a {lines}-line text: {}",
            r.display
        ));
    }
    let shown = r.display.starts_with(&file.display().to_string())
        && r.display.contains(r.key)
        && r.line
            .is_none_or(|l| r.display.contains(&format!("line {l}")));
    if !shown {
        return Err(format!(
            "Display does not show file, key and line ({}, {:?}, {:?}): {}",
            file.display(),
            r.key,
            r.line,
            r.display
        ));
    }
    if must_reject && let Some(m) = mutant {
        let at_edit = r.line == Some(m.line) || r.key.rsplit('.').next() == Some(m.key.as_str());
        if !at_edit {
            return Err(format!(
                "{:?} at line {} (key {:?}) reported elsewhere: {}",
                m.edit, m.line, m.key, r.display
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
