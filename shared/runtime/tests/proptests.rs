//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the `config/system.toml`
//! parser: the shipped file with one edit (a line dropped, a key duplicated
//! or misspelt, a number made a string, NaN, infinite, huge or negative, the
//! text cut short) and TOML-like text never panic, and every refusal is a
//! `ConfigError` naming the file and the key or line. The file is parsed
//! where it lies, so that the iceoryx2 file it names is read as in a run.
//! `cargo +nightly fuzz run config_parse` runs it longer (docs/testing.md).
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use reflex_config::ConfigError;
use reflex_runtime::config::SystemConfig;
use reflex_test_kit::mutate::{self, Edit, Rejection, proptest_config as config};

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
    let path = reflex_test_kit::repo::config_path("system.toml");
    let (text, _) = reflex_test_kit::repo::read("config/system.toml");
    vec![(path, text)]
}

/// The shipped files, read once for every case.
static SHIPPED: std::sync::LazyLock<Vec<(PathBuf, String)>> = std::sync::LazyLock::new(shipped);

fn check(file: &Path, text: &str, mutant: Option<&mutate::Mutant>) -> Result<(), TestCaseError> {
    let result = SystemConfig::from_toml_str(file, text);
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
    #![proptest_config(config(256))]

    /// The shipped `system.toml` with one edit: parsed, or refused by an error naming
    /// the file and the key or line (at the edit, where the edit cannot be
    /// valid).
    #[test]
    fn damaged_system_configs_are_refused_by_key_and_line(
        file in any::<usize>(),
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        mutate::damaged_case(&SHIPPED, file, edit, pick, check)?;
    }

    /// TOML-like text from the files' own words.
    #[test]
    fn tomlish_system_configs_never_panic(
        file in any::<usize>(),
        picks in proptest::collection::vec(any::<usize>(), 0..64),
    ) {
        mutate::tomlish_case(&SHIPPED, file, &picks, check)?;
    }
}
