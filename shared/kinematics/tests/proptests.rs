//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the arm file parser: the
//! shipped arm files with one edit (a line dropped, a key duplicated or
//! misspelt, a number made a string, NaN, infinite, huge or negative, the
//! text cut short) and TOML-like text never panic, and every refusal is a
//! `ConfigError` naming the file and the key or line.
//! `cargo +nightly fuzz run config_parse` runs them longer (docs/testing.md).
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use reflex_config::ConfigError;
use reflex_kinematics::ArmSpec;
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
    ["config/arms/merlin.toml", "config/arms/freflex.toml"]
        .map(|rel| {
            let (text, origin) = reflex_test_kit::repo::read(rel);
            (PathBuf::from(origin), text)
        })
        .to_vec()
}

/// The shipped files, read once for every case.
static SHIPPED: std::sync::LazyLock<Vec<(PathBuf, String)>> = std::sync::LazyLock::new(shipped);

fn check(file: &Path, text: &str, mutant: Option<&mutate::Mutant>) -> Result<(), TestCaseError> {
    let result = ArmSpec::from_toml_str(text, &file.display().to_string());
    let display = result
        .as_ref()
        .err()
        .map(ToString::to_string)
        .unwrap_or_default();
    // `[lengths]` names lengths freely: a misspelt one is a new length.
    mutate::check_rejection(
        file,
        text,
        mutant,
        &["lengths"],
        result.as_ref().err().map(|e| rejection(e, &display)),
    )
    .map_err(TestCaseError::fail)?;
    if let Ok(arm) = result {
        prop_assert!(arm.dof() > 0);
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(512))]

    /// A shipped arm file with one edit: parsed, or refused by an error naming
    /// the file and the key or line (at the edit, where the edit cannot be
    /// valid).
    #[test]
    fn damaged_arm_files_are_refused_by_key_and_line(
        file in any::<usize>(),
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        mutate::damaged_case(&SHIPPED, file, edit, pick, check)?;
    }

    /// TOML-like text from the files' own words.
    #[test]
    fn tomlish_arm_files_never_panic(
        file in any::<usize>(),
        picks in proptest::collection::vec(any::<usize>(), 0..64),
    ) {
        mutate::tomlish_case(&SHIPPED, file, &picks, check)?;
    }
}
