//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the scenario parser: every
//! shipped scenario with one edit (a line dropped, a key duplicated or
//! misspelt, a number made a string, NaN, infinite, huge or negative, the
//! text cut short) and TOML-like text never panic, and every refusal is a
//! `ConfigError` naming the file and the key or line.
//! `cargo +nightly fuzz run scenario_parse` runs them longer (docs/testing.md).
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use reflex_config::ConfigError;
use reflex_test_kit::mutate::{self, Edit, Rejection, proptest_config as config};

use crate::Scenario;

/// The parts of `e` the property looks at.
fn rejection<'a>(e: &'a ConfigError, display: &'a str) -> Rejection<'a> {
    Rejection {
        file: &e.file,
        key: &e.key,
        line: e.line,
        message: &e.message,
        display,
    }
}

fn shipped() -> Vec<(PathBuf, String)> {
    let dir = reflex_test_kit::repo::config_path("scenarios");
    let mut files: Vec<(PathBuf, String)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            let text = std::fs::read_to_string(&p)
                .unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
            (p, text)
        })
        .collect();
    files.sort();
    assert!(files.len() >= 9, "the shipped scenarios: {files:?}");
    files
}

/// The shipped files, read once for every case.
static SHIPPED: std::sync::LazyLock<Vec<(PathBuf, String)>> = std::sync::LazyLock::new(shipped);

fn check(file: &Path, text: &str, mutant: Option<&mutate::Mutant>) -> Result<(), TestCaseError> {
    let result = Scenario::from_toml_str(text, file);
    let display = result
        .as_ref()
        .err()
        .map(ToString::to_string)
        .unwrap_or_default();
    mutate::check_rejection(
        file,
        text,
        mutant,
        &[],
        result.as_ref().err().map(|e| rejection(e, &display)),
    )
    .map_err(TestCaseError::fail)
}

proptest! {
    #![proptest_config(config(2048))]

    /// A shipped scenario with one edit: parsed, or refused by an error naming
    /// the file and the key or line (at the edit, where the edit cannot be
    /// valid).
    #[test]
    fn damaged_scenarios_are_refused_by_key_and_line(
        file in any::<usize>(),
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        mutate::damaged_case(&SHIPPED, file, edit, pick, check)?;
    }

    /// TOML-like text from the files' own words.
    #[test]
    fn tomlish_scenarios_never_panic(
        file in any::<usize>(),
        picks in proptest::collection::vec(any::<usize>(), 0..64),
    ) {
        mutate::tomlish_case(&SHIPPED, file, &picks, check)?;
    }
}
