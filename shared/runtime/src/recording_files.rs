//! The file names of one run's recording: `run.mcap`, then `run.1.mcap`,
//! `run.2.mcap`, … A logger never overwrites a file: one restarted during a
//! run continues in the next free part and leaves its predecessor's file
//! (complete up to its last chunk, if that logger was killed) as it is.
//! The supervisor clears the parts of the name before a run, once it holds
//! the system, so a new run with the same `--record` starts afresh.

use std::path::{Path, PathBuf};

/// `run.mcap` → `run.N.mcap` (part `n` ≥ 1 of the recording `path`).
pub fn continuation_path(path: &Path, n: u32) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy());
    let ext = path
        .extension()
        .map_or("mcap".into(), |e| e.to_string_lossy());
    path.with_file_name(format!("{stem}.{n}.{ext}"))
}

/// `path` when nothing is there yet, else its first continuation that does not exist.
pub fn next_free(path: &Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    (1..)
        .map(|n| continuation_path(path, n))
        .find(|p| !p.exists())
        .unwrap_or_else(|| path.to_path_buf())
}

/// `path` and its consecutive continuations that exist, in order.
pub fn parts(path: &Path) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = Vec::new();
    if path.exists() {
        found.push(path.to_path_buf());
        for n in 1.. {
            let p = continuation_path(path, n);
            if !p.exists() {
                break;
            }
            found.push(p);
        }
    }
    found
}

/// Removes `path` and its consecutive continuations; returns how many files went.
pub fn remove_parts(path: &Path) -> std::io::Result<usize> {
    let found = parts(path);
    for p in &found {
        std::fs::remove_file(p)?;
    }
    Ok(found.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("reflex-parts-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn continuations_are_numbered_and_listed_in_order() {
        let dir = temp_dir("names");
        let path = dir.join("run.mcap");
        assert_eq!(continuation_path(&path, 2), dir.join("run.2.mcap"));
        assert_eq!(next_free(&path), path);
        assert!(parts(&path).is_empty());
        std::fs::write(&path, b"x").unwrap();
        assert_eq!(next_free(&path), dir.join("run.1.mcap"));
        std::fs::write(dir.join("run.1.mcap"), b"x").unwrap();
        assert_eq!(next_free(&path), dir.join("run.2.mcap"));
        assert_eq!(parts(&path), vec![path.clone(), dir.join("run.1.mcap")]);
        assert_eq!(remove_parts(&path).unwrap(), 2);
        assert!(parts(&path).is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
