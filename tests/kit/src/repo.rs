//! Paths of the repository's own files, wherever the test runs from.

use std::path::{Path, PathBuf};

/// The repository's root directory (this crate lives in `tests/kit`).
pub fn root() -> &'static Path {
    let kit = Path::new(env!("CARGO_MANIFEST_DIR"));
    // `tests/kit` has two ancestors below the root by construction.
    kit.ancestors().nth(2).unwrap_or(kit)
}

/// A file of the repository: `rel` is relative to its root.
pub fn path(rel: &str) -> PathBuf {
    root().join(rel)
}

/// A file of the repository's `config/`: `rel` is relative to it.
pub fn config_path(rel: &str) -> PathBuf {
    root().join("config").join(rel)
}

/// The text of repository file `rel` and `rel` itself, the origin the
/// parsers name in their errors.
///
/// # Panics
/// If the file cannot be read; the message names its path.
pub fn read(rel: &str) -> (String, String) {
    let path = path(rel);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    (text, rel.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_holds_the_workspace_and_its_config() {
        assert!(path("Cargo.toml").is_file(), "{}", root().display());
        assert!(config_path("arms/merlin.toml").is_file());
        let (text, origin) = read("config/jr3.toml");
        assert!(!text.is_empty());
        assert_eq!(origin, "config/jr3.toml");
    }
}
