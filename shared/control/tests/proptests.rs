//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the `config/control.toml`
//! parsers (`SlaveConfig` reads `[slave]`, `MasterConfig` `[master]`): the
//! shipped file with one edit (a line dropped, a key duplicated or misspelt,
//! a number made a string, NaN, infinite, huge or negative, the text cut
//! short) and TOML-like text never panic, and every refusal is a
//! `ConfigError` naming the file and the key or line.
//! `cargo +nightly fuzz run config_parse` runs them longer (docs/testing.md).
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use reflex_config::ConfigError;
use reflex_control::{MasterConfig, SlaveConfig};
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
    let (text, origin) = reflex_test_kit::repo::read("config/control.toml");
    vec![(PathBuf::from(origin), text)]
}

/// The shipped files, read once for every case.
static SHIPPED: std::sync::LazyLock<Vec<(PathBuf, String)>> = std::sync::LazyLock::new(shipped);

fn check(file: &Path, text: &str, mutant: Option<&mutate::Mutant>) -> Result<(), TestCaseError> {
    let slave = SlaveConfig::from_toml_str(text, file).err();
    let master = MasterConfig::from_toml_str(text, file).err();
    for e in [&slave, &master].into_iter().flatten() {
        let display = e.to_string();
        mutate::check_rejection(file, text, None, &[], Some(rejection(e, &display)))
            .map_err(TestCaseError::fail)?;
    }
    // The file is refused when either reader refuses it; an edit that no
    // valid file can contain must be refused by one of them, at the edit.
    let refused = slave.or(master);
    let display = refused
        .as_ref()
        .map(ToString::to_string)
        .unwrap_or_default();
    mutate::check_rejection(
        file,
        text,
        mutant,
        &[],
        refused.as_ref().map(|e| rejection(e, &display)),
    )
    .map_err(TestCaseError::fail)
}

proptest! {
    #![proptest_config(config(512))]

    /// The shipped `control.toml` with one edit: parsed, or refused by an error naming
    /// the file and the key or line (at the edit, where the edit cannot be
    /// valid).
    #[test]
    fn damaged_control_configs_are_refused_by_key_and_line(
        file in any::<usize>(),
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        mutate::damaged_case(&SHIPPED, file, edit, pick, check)?;
    }

    /// TOML-like text from the files' own words.
    #[test]
    fn tomlish_control_configs_never_panic(
        file in any::<usize>(),
        picks in proptest::collection::vec(any::<usize>(), 0..64),
    ) {
        mutate::tomlish_case(&SHIPPED, file, &picks, check)?;
    }
}
