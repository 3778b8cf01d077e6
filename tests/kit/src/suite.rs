//! Keeps a crate's single integration-test binary complete.
//!
//! With `autotests = false` cargo no longer turns each file of `tests/`
//! into a binary of its own, and a file nobody declares as a module would
//! never be compiled or run. [`assert_every_file_is_a_module`] makes that a
//! test failure.

use std::path::Path;

/// Panics, naming them, if files of `<manifest_dir>/tests/` are not declared
/// as modules (`mod NAME;`) in the entry `tests/main.rs`, whose text is
/// `main_source`.
///
/// Counted as test modules: `tests/NAME.rs` other than `main.rs`, and
/// `tests/NAME/mod.rs`. Other directories (a crate, data) are not.
///
/// # Panics
/// If `tests/` cannot be read, or a module is missing.
pub fn assert_every_file_is_a_module(manifest_dir: &str, main_source: &str) {
    let tests = Path::new(manifest_dir).join("tests");
    let entries = std::fs::read_dir(&tests)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", tests.display()));
    let declared: Vec<&str> = main_source
        .lines()
        .filter_map(|l| l.trim().strip_prefix("mod "))
        .filter_map(|l| l.strip_suffix(';'))
        .map(str::trim)
        .collect();
    let mut missing = Vec::new();
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        let module = if path.is_dir() {
            path.join("mod.rs").is_file().then_some(name)
        } else {
            name.strip_suffix(".rs")
                .filter(|m| *m != "main")
                .map(str::to_owned)
        };
        if let Some(m) = module
            && !declared.contains(&m.as_str())
        {
            missing.push(m);
        }
    }
    missing.sort();
    assert!(
        missing.is_empty(),
        "{}: not declared in tests/main.rs, so never compiled or run: {}; add `mod {};`",
        tests.display(),
        missing.join(", "),
        missing.first().map_or("", String::as_str)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("reflex-kit-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("tests/common")).unwrap();
        std::fs::create_dir_all(dir.join("tests/data")).unwrap();
        for f in ["main.rs", "a.rs", "b.rs", "common/mod.rs"] {
            std::fs::write(dir.join("tests").join(f), "").unwrap();
        }
        dir
    }

    #[test]
    fn every_declared_module_passes() {
        let dir = scratch("ok");
        assert_every_file_is_a_module(
            dir.to_str().unwrap(),
            "mod a;\nmod b;\n#[allow(x)]\n  mod common;\n",
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn an_undeclared_file_fails_by_name() {
        let dir = scratch("missing");
        let r = std::panic::catch_unwind(|| {
            assert_every_file_is_a_module(
                dir.to_str().unwrap(),
                "mod a;\nmod common;\n// mod b;\n",
            );
        });
        let _ = std::fs::remove_dir_all(&dir);
        let msg = r.expect_err("b.rs is not declared");
        let msg = msg.downcast_ref::<String>().expect("a formatted message");
        assert!(msg.contains(": b; add `mod b;`"), "{msg}");
    }
}
