//! Access control: a reflex system belongs to the user who started it
//! (docs/runtime.md, "Access control").
//!
//! - Every iceoryx2 segment in `/dev/shm` is its owner's only (`0600`;
//!   [`crate::owner_only`] closes the one iceoryx2 opens to everybody).
//! - iceoryx2's files (service and node files, event sockets) go below a
//!   root directory of the user's own, [`user_root`]: the configured root
//!   with `-<uid>` appended (`/tmp/iceoryx2-1000/`), created `0700`. The
//!   configured root itself (`/tmp/iceoryx2/`) is shared by every user of
//!   the machine, and iceoryx2 creates its directories `0750`/`0755` and
//!   re-applies that mode after `mkdir`, so a umask cannot close them and
//!   the first user to create it would lock every other user out of it.
//! - A prefix whose segments belong to another user is refused before
//!   iceoryx2 is asked ([`check_owner`]): iceoryx2 itself would wait out its
//!   creation timeout and report an uninitialised segment.
//! - Recordings, logs and run directories are created `0640` / `0750`
//!   ([`create_run_dir`], [`create_new_run_file`], [`append_run_file`]).

use std::fs::{DirBuilder, File, OpenOptions};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::SemanticString;

/// Where iceoryx2 keeps its shared-memory segments (not below its root path).
pub const SHM_DIR: &str = "/dev/shm";
/// Mode of the directories of a run (its logs, bias file, recordings).
pub const RUN_DIR_MODE: u32 = 0o750;
/// Mode of a recording or log file: the owner writes, the group may read.
pub const RUN_FILE_MODE: u32 = 0o640;
/// Mode of the user's iceoryx2 root directory.
pub const ROOT_DIR_MODE: u32 = 0o700;

/// Why this process may not use a system's iceoryx2 resources.
#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    /// The prefix's segments belong to another user.
    #[error(
        "system `{prefix}` belongs to {owner}, not to {me}: permission denied \
         ({} is its owner's only; only that user can join or command the system)",
        file.display()
    )]
    NotOwner {
        /// The system prefix.
        prefix: String,
        /// The owner of its segments, e.g. "user `alice` (uid 1001)".
        owner: String,
        /// This process's user, in the same form.
        me: String,
        /// One segment of the system that is not ours.
        file: PathBuf,
    },
    /// The user's iceoryx2 root directory is missing, unsafe or not ours.
    #[error("iceoryx2 root directory {}: {reason}", path.display())]
    Root {
        /// The root directory (`global.root-path` with `-<uid>` appended).
        path: PathBuf,
        /// What is wrong, and what was expected.
        reason: String,
    },
}

/// The effective user id of this process.
pub fn euid() -> u32 {
    // SAFETY: geteuid(2) has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// `user `NAME` (uid N)`, or `uid N` for a uid without a passwd entry.
pub fn user_label(uid: u32) -> String {
    // SAFETY: passwd is plain C data; all-zero is a valid (empty) value.
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut buf = vec![0 as libc::c_char; 4096];
    let mut found: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: every pointer refers to a live local of the size given.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pwd, buf.as_mut_ptr(), buf.len(), &mut found) };
    if rc != 0 || found.is_null() || pwd.pw_name.is_null() {
        return format!("uid {uid}");
    }
    // SAFETY: getpwuid_r succeeded: pw_name is a NUL-terminated string in `buf`.
    let name = unsafe { std::ffi::CStr::from_ptr(pwd.pw_name) };
    format!("user `{}` (uid {uid})", name.to_string_lossy())
}

/// The iceoryx2 root directory of user `uid` for the configured root
/// path: `/tmp/iceoryx2/` → `/tmp/iceoryx2-1000/`.
pub fn user_root(configured: &str, uid: u32) -> String {
    let base = configured.trim_end_matches('/');
    let base = if base.is_empty() { "/iceoryx2" } else { base };
    format!("{base}-{uid}/")
}

/// Points `config`'s root path at this user's own ([`user_root`]).
/// Applied once, where a system's iceoryx2 config is made from a file or
/// from iceoryx2's defaults; an error says what the path would have been.
pub fn apply_user_root(config: &mut iceoryx2::config::Config) -> Result<(), String> {
    let configured = String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned();
    let root = user_root(&configured, euid());
    let path = iceoryx2_cal::named_concept::Path::new(root.as_bytes())
        .map_err(|e| format!("`{root}` (from root-path `{configured}`) is not a path: {e:?}"))?;
    config.global.set_root_path(&path);
    Ok(())
}

/// Refuses a system prefix whose `/dev/shm` segments belong to another user.
pub fn check_owner(prefix: &str) -> Result<(), AccessError> {
    let start = crate::config::iceoryx2_prefix(prefix);
    let me = euid();
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        if !entry.file_name().to_string_lossy().starts_with(&start) {
            continue;
        }
        // Gone meanwhile (a node ended): nothing to judge.
        let Ok(meta) = entry.metadata() else { continue };
        if meta.uid() != me {
            return Err(AccessError::NotOwner {
                prefix: prefix.to_owned(),
                owner: user_label(meta.uid()),
                me: user_label(me),
                file: entry.path(),
            });
        }
    }
    Ok(())
}

/// Creates this user's iceoryx2 root directory `0700` if it is missing,
/// and refuses one that is a symbolic link, another user's, or open to
/// group or others (it may be in `/tmp`, where anyone can create it first).
pub fn ensure_private_dir(path: &Path) -> Result<(), AccessError> {
    let err = |reason: String| AccessError::Root {
        path: path.to_path_buf(),
        reason,
    };
    DirBuilder::new()
        .recursive(true)
        .mode(ROOT_DIR_MODE)
        .create(path)
        .map_err(|e| err(format!("cannot create it: {e}")))?;
    let meta = std::fs::symlink_metadata(path).map_err(|e| err(format!("cannot stat it: {e}")))?;
    if !meta.file_type().is_dir() {
        return Err(err(
            "expected a directory of your own, found a symbolic link or a file".into(),
        ));
    }
    let me = euid();
    if meta.uid() != me {
        return Err(err(format!(
            "expected a directory of {}, found one of {} (remove it, or set another \
             `global.root-path` in the iceoryx2 config)",
            user_label(me),
            user_label(meta.uid())
        )));
    }
    let mode = meta.mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(err(format!(
            "mode {mode:04o} lets other users in; expected {ROOT_DIR_MODE:04o} (`chmod 700` it)"
        )));
    }
    Ok(())
}

/// What every process checks before it creates an iceoryx2 node of system
/// `prefix`: the prefix is not another user's, and the root is private.
pub fn prepare(config: &iceoryx2::config::Config, prefix: &str) -> Result<(), AccessError> {
    check_owner(prefix)?;
    let root = String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned();
    ensure_private_dir(Path::new(&root))
}

/// Creates a run directory (and its missing parents) `0750`.
pub fn create_run_dir(path: &Path) -> std::io::Result<()> {
    DirBuilder::new()
        .recursive(true)
        .mode(RUN_DIR_MODE)
        .create(path)
}

/// Creates a new recording file `0640`; an existing one is an
/// `AlreadyExists` error (never overwritten).
pub fn create_new_run_file(path: &Path) -> std::io::Result<File> {
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(RUN_FILE_MODE)
        .open(path)
}

/// Opens a log file for appending, creating it `0640`.
pub fn append_run_file(path: &Path) -> std::io::Result<File> {
    OpenOptions::new()
        .create(true)
        .append(true)
        .mode(RUN_FILE_MODE)
        .open(path)
}

/// Creates (or truncates) a file of a run `0640`.
pub fn create_run_file(path: &Path) -> std::io::Result<File> {
    OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(RUN_FILE_MODE)
        .open(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("reflex-access-{tag}-{}", std::process::id()))
    }

    #[test]
    fn the_user_root_is_the_configured_one_with_the_uid_appended() {
        assert_eq!(user_root("/tmp/iceoryx2/", 1000), "/tmp/iceoryx2-1000/");
        assert_eq!(user_root("/var/run/iox", 0), "/var/run/iox-0/");
        assert_eq!(user_root("/", 7), "/iceoryx2-7/");
    }

    #[test]
    fn a_missing_root_is_created_owner_only_and_an_open_one_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = temp("root");
        let _ = std::fs::remove_dir_all(&dir);
        ensure_private_dir(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "created {mode:04o}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = ensure_private_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("mode 0755 lets other users in"), "{e}");
        let link = temp("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = ensure_private_dir(&link).unwrap_err().to_string();
        assert!(e.contains("found a symbolic link"), "{e}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn run_files_are_not_world_writable_whatever_the_umask() {
        let dir = temp("run").join("a/b");
        create_run_dir(&dir).unwrap();
        let file = dir.join("x.log");
        drop(append_run_file(&file).unwrap());
        let dmode = std::fs::metadata(&dir).unwrap().mode() & 0o777;
        let fmode = std::fs::metadata(&file).unwrap().mode() & 0o777;
        assert_eq!(dmode & 0o027, 0, "dir {dmode:04o}");
        assert_eq!(fmode & 0o137, 0, "file {fmode:04o}");
        assert!(create_new_run_file(&file).is_err(), "never overwritten");
        std::fs::remove_dir_all(temp("run")).unwrap();
    }

    #[test]
    fn a_node_makes_every_segment_and_file_of_its_prefix_owner_only() {
        use crate::{ClockMode, SystemContext, SystemNode};
        let ctx = SystemContext::new(
            format!("acl-node{}", std::process::id()),
            ClockMode::Realtime,
        );
        let node = SystemNode::new(&ctx, "probe").unwrap();
        let start = ctx.iceoryx2_prefix();
        let config = ctx.iceoryx2_config().unwrap();
        let root = String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned();
        let mut seen = Vec::new();
        let mut dirs = vec![PathBuf::from(SHM_DIR), PathBuf::from(&root)];
        while let Some(dir) = dirs.pop() {
            for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                let meta = std::fs::symlink_metadata(e.path()).unwrap();
                if meta.is_dir() && dir != Path::new(SHM_DIR) {
                    dirs.push(e.path());
                } else if e.file_name().to_string_lossy().starts_with(&start) {
                    seen.push((e.path(), meta.mode() & 0o777));
                }
            }
        }
        drop(node);
        let removed = crate::node::remove_system_files(&ctx);
        let root_mode = std::fs::metadata(&root).unwrap().mode() & 0o777;
        assert_eq!(root_mode & 0o077, 0, "{root}: {root_mode:04o}");
        assert!(
            seen.iter()
                .any(|(p, _)| p.to_string_lossy().ends_with(".global_mgmt")),
            "the node counter segment: {seen:?}"
        );
        for (path, mode) in &seen {
            assert_eq!(mode & 0o077, 0, "{}: {mode:04o}", path.display());
        }
        removed.unwrap();
    }

    #[test]
    fn a_prefix_of_another_user_is_refused_by_name() {
        let prefix = format!("acl{}", std::process::id());
        let file = Path::new(SHM_DIR).join(format!("iox2_{prefix}_probe"));
        std::fs::write(&file, b"").unwrap();
        assert!(check_owner(&prefix).is_ok(), "our own segment");
        if euid() != 0 {
            eprintln!("not root: cannot give a segment to another user; checked our own only");
            std::fs::remove_file(&file).unwrap();
            return;
        }
        std::os::unix::fs::chown(&file, Some(65534), Some(65534)).unwrap();
        let e = check_owner(&prefix).unwrap_err().to_string();
        std::fs::remove_file(&file).unwrap();
        assert!(
            e.contains(&format!("system `{prefix}` belongs to"))
                && e.contains("uid 65534")
                && e.contains("permission denied"),
            "{e}"
        );
    }
}
