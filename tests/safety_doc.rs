//! docs/safety.md stays true to the code: every test it names (the
//! backquoted names in the `test` column of its tables) is a function of
//! the workspace, so a renamed or deleted test cannot leave the table
//! claiming a proof that no longer runs.

use std::collections::BTreeSet;
use std::path::Path;

/// Every `fn NAME(` in the workspace's Rust sources (target and fuzz
/// builds aside).
fn function_names(dir: &Path, names: &mut BTreeSet<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let file_name = entry.file_name();
        let name = file_name.to_string_lossy();
        if path.is_dir() {
            if !name.starts_with('.') && name != "target" {
                function_names(&path, names);
            }
        } else if name.ends_with(".rs") {
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            for rest in text.split("fn ").skip(1) {
                let ident: String = rest
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if rest[ident.len()..].starts_with('(') {
                    names.insert(ident);
                }
            }
        }
    }
}

/// The test names `text` cites: the backquoted names in the `test` column
/// of its tables.
fn cited_tests(text: &str) -> BTreeSet<String> {
    let mut cited = BTreeSet::new();
    let mut column = None;
    for line in text.lines() {
        let Some(row) = line.trim().strip_prefix('|') else {
            column = None;
            continue;
        };
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        match column {
            None => column = cells.iter().position(|c| *c == "test"),
            Some(i) => {
                let cell = cells.get(i).copied().unwrap_or_default();
                cited.extend(cell.split('`').skip(1).step_by(2).map(str::to_string));
            }
        }
    }
    cited.retain(|name| !name.starts_with('-'));
    cited
}

#[test]
fn every_test_docs_safety_names_exists() {
    let root = reflex_test_kit::repo::root();
    let text = std::fs::read_to_string(root.join("docs/safety.md")).expect("docs/safety.md");
    let cited = cited_tests(&text);
    assert!(cited.len() >= 20, "safety.md names its tests: {cited:?}");
    let mut defined = BTreeSet::new();
    for dir in ["shared", "services", "tests", "tools"] {
        function_names(&root.join(dir), &mut defined);
    }
    let missing: Vec<&String> = cited.difference(&defined).collect();
    assert!(
        missing.is_empty(),
        "docs/safety.md names tests that do not exist: {missing:?}"
    );
}
