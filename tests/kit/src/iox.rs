//! A system prefix per test, and the removal of what a failed test left.
//!
//! Tests of one binary run in parallel, each in a system of its own: the
//! prefix keeps their iceoryx2 files (`/dev/shm/iox2_<prefix>_…`) apart.
//! A test that passes removes its system with
//! `reflex_runtime::node::remove_system_files`; [`remove_leftovers`] is the
//! backstop for a test that panicked or SIGKILLed its processes.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// The longest system prefix `reflex_runtime::node::validate_prefix` takes.
pub const MAX_PREFIX_LEN: usize = 32;

/// A system prefix no other call in any running process returns:
/// `t<pid>-<n>-<tag>`, `n` counting calls in this process.
///
/// # Panics
/// If `tag` has characters other than a-z, 0-9 and `-`, or makes the
/// prefix longer than [`MAX_PREFIX_LEN`]: the runtime would refuse it.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let prefix = format!(
        "t{}-{}-{tag}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    );
    assert!(
        tag.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-'),
        "prefix tag `{tag}`: expected a-z, 0-9 or `-` only"
    );
    assert!(
        prefix.len() <= MAX_PREFIX_LEN,
        "prefix `{prefix}`: longer than {MAX_PREFIX_LEN} characters; shorten the tag `{tag}`"
    );
    prefix
}

/// The start of every iceoryx2 file name of a system (what
/// `reflex_runtime::config::iceoryx2_prefix` gives): `_` is not allowed in
/// a system prefix, so it never matches another system's files.
pub fn iceoryx2_prefix(prefix: &str) -> String {
    format!("iox2_{prefix}_")
}

/// This user's iceoryx2 root with iceoryx2's default root path: what
/// `reflex_runtime::access::user_root` makes of `/tmp/iceoryx2/`. The owner
/// of `/proc/self` is this process's effective uid (the kit links no libc).
pub fn iceoryx2_root() -> PathBuf {
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    PathBuf::from(format!("/tmp/iceoryx2-{uid}"))
}

/// Names of the `/dev/shm` entries of system `prefix`, sorted.
pub fn shm_entries(prefix: &str) -> Vec<String> {
    let start = iceoryx2_prefix(prefix);
    let mut names: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&start))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// Removes whatever iceoryx2 files of system `prefix` remain in `/dev/shm`
/// and under this user's iceoryx2 root, [`iceoryx2_root`] (after a panic
/// or a SIGKILL); how many.
/// Best effort: a file that cannot be removed is left.
pub fn remove_leftovers(prefix: &str) -> usize {
    let mut removed = 0;
    for name in shm_entries(prefix) {
        if std::fs::remove_file(Path::new("/dev/shm").join(name)).is_ok() {
            removed += 1;
        }
    }
    removed + remove_matching(&iceoryx2_root(), &iceoryx2_prefix(prefix), 0)
}

fn remove_matching(dir: &Path, start: &str, depth: u32) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(start) {
            let gone = if path.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            removed += usize::from(gone.is_ok());
        } else if path.is_dir() && depth < 4 {
            removed += remove_matching(&path, start, depth + 1);
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_unique_and_valid() {
        let a = unique_prefix("ls");
        let b = unique_prefix("ls");
        assert_ne!(a, b);
        assert!(a.ends_with("-ls") && a.starts_with('t'), "{a}");
        assert!(a.len() <= MAX_PREFIX_LEN);
    }

    #[test]
    #[should_panic(expected = "expected a-z, 0-9 or `-`")]
    fn an_underscore_in_a_tag_is_refused() {
        unique_prefix("a_b");
    }

    #[test]
    #[should_panic(expected = "longer than 32")]
    fn a_long_tag_is_refused() {
        unique_prefix("a-tag-far-too-long-for-the-runtime");
    }

    #[test]
    fn leftovers_of_one_prefix_only_are_removed() {
        let mine = unique_prefix("mine");
        let other = unique_prefix("mine-too");
        let shm = Path::new("/dev/shm");
        let file = |p: &str| shm.join(format!("{}x", iceoryx2_prefix(p)));
        std::fs::write(file(&mine), b"").unwrap();
        std::fs::write(file(&other), b"").unwrap();
        assert_eq!(shm_entries(&mine).len(), 1);
        assert_eq!(remove_leftovers(&mine), 1);
        assert!(shm_entries(&mine).is_empty());
        assert_eq!(shm_entries(&other).len(), 1, "another system's file stays");
        assert_eq!(remove_leftovers(&other), 1);
    }
}
