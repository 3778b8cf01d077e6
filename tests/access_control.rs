//! Access control (docs/runtime.md, "Access control"), with the built
//! executable, on the full loop engaged in contact (teleop-wall, lockstep):
//! 1. every `/dev/shm/iox2_<prefix>_*` segment and every file of the
//!    prefix below the user's iceoryx2 root is its owner's only
//!    (`mode & 0o077 == 0`), and so is that root;
//! 2. the recording, the logs and the run directories are not
//!    world-writable (files `0640`, directories `0750` at most);
//! 3. as root (CI): a second user, made for the test, can neither read the
//!    system's segments (a sample) nor list its iceoryx2 files, and
//!    `reflex status|tare|down|up` as that user fail with the "permission
//!    denied" error naming the prefix (exit 6) while the system stays
//!    engaged; that user still runs a system of their own beside it.

use std::cell::OnceCell;

use iceoryx2::prelude::SemanticString;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::Instant;

use crate::support::teleop::{scenario_text, write_scenario};
use crate::support::{self, TempSystem, fixture, reflex_exe};

/// `reflex`'s exit code for a system of another user.
const NOT_OWNER: i32 = 6;

fn euid() -> u32 {
    // SAFETY: geteuid(2) has no preconditions.
    unsafe { libc::geteuid() }
}

fn mode(meta: &std::fs::Metadata) -> u32 {
    meta.mode() & 0o7777
}

/// teleop-wall holding the contact for 10 minutes of simulated time: the
/// run lasts until the test ends it with `reflex down`.
fn long_contact(sys: &TempSystem) -> PathBuf {
    let text = scenario_text("teleop-wall")
        .replacen("duration_s = 12.0", "duration_s = 600.0", 1)
        .replacen("duration_s = 8.5", "duration_s = 596.5", 1);
    assert!(text.contains("duration_s = 600.0") && text.contains("duration_s = 596.5"));
    write_scenario(sys, "acl", &text)
}

/// `reflex up` in the background, stopped (SIGTERM, then SIGKILL) when
/// dropped, so a failed assertion leaves no system running.
struct Up(Option<Child>);

impl Up {
    fn running(&mut self) -> bool {
        self.0
            .as_mut()
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }

    fn wait(&mut self) -> Option<i32> {
        let mut child = self.0.take()?;
        support::recorded::wait_up(&mut child)
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if let Some(child) = self.0.take() {
            support::stop_child(child);
        }
    }
}

/// (1): the system's segments and iceoryx2 files, each printed with its mode.
fn iceoryx2_files_are_owner_only(sys: &TempSystem) {
    let me = euid();
    let shm = sys.shm_entries();
    assert!(
        !shm.is_empty(),
        "the running system has segments in /dev/shm"
    );
    for name in &shm {
        let Ok(meta) = std::fs::metadata(Path::new("/dev/shm").join(name)) else {
            continue; // a port closed meanwhile
        };
        println!("/dev/shm/{name}: {:04o} uid {}", mode(&meta), meta.uid());
        assert_eq!(meta.uid(), me, "/dev/shm/{name} is ours");
        assert_eq!(
            mode(&meta) & 0o077,
            0,
            "/dev/shm/{name} is its owner's only"
        );
    }
    let cfg = reflex_runtime::config::SystemConfig::load(&sys.config).expect("config");
    let root = PathBuf::from(
        String::from_utf8_lossy(cfg.iceoryx2().global.root_path().as_bytes()).into_owned(),
    );
    let meta = std::fs::symlink_metadata(&root).expect("the iceoryx2 root exists");
    println!("{}: {:04o} uid {}", root.display(), mode(&meta), meta.uid());
    assert!(
        meta.is_dir() && meta.uid() == me,
        "the root is our directory"
    );
    assert_eq!(mode(&meta) & 0o077, 0, "the root is its owner's only");
    let start = cfg.iceoryx2_prefix();
    let (mut ours, mut dirs) = (0, 0);
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("read the root").flatten() {
            let Ok(meta) = std::fs::symlink_metadata(entry.path()) else {
                continue; // a node ended meanwhile
            };
            let name = entry.file_name().to_string_lossy().into_owned();
            if meta.is_dir() {
                // iceoryx2's own directories (services/, nodes/, one per
                // node) have its hard-coded modes; the root closes them.
                println!("{}/: {:04o}", entry.path().display(), mode(&meta));
                assert_eq!(mode(&meta) & 0o022, 0, "nobody else writes {name}");
                dirs += 1;
                stack.push(entry.path());
            } else if name.starts_with(&start) {
                println!("{}: {:04o}", entry.path().display(), mode(&meta));
                assert_eq!(meta.uid(), me, "{name} is ours");
                assert_eq!(mode(&meta) & 0o077, 0, "{name} is its owner's only");
                ours += 1;
            }
        }
    }
    assert!(ours > 0, "the system has files below {}", root.display());
    println!(
        "checked {} segments, {ours} files and {dirs} directories below {} (0700)",
        shm.len(),
        root.display()
    );
}

/// (2): everything reflex wrote below the run directory.
fn run_files_are_not_world_writable(runs: &Path) -> usize {
    let mut stack = vec![runs.to_path_buf()];
    let mut checked = 0;
    while let Some(path) = stack.pop() {
        let meta = std::fs::symlink_metadata(&path).expect("run file");
        if meta.file_type().is_symlink() {
            continue; // the sim's link to its pty
        }
        println!("{}: {:04o}", path.display(), mode(&meta));
        if meta.is_dir() {
            assert_eq!(mode(&meta) & 0o027, 0, "{} at most 0750", path.display());
            stack.extend(
                std::fs::read_dir(&path)
                    .expect("run dir")
                    .flatten()
                    .map(|e| e.path()),
            );
        } else {
            assert_eq!(mode(&meta) & 0o137, 0, "{} at most 0640", path.display());
        }
        checked += 1;
    }
    checked
}

#[test]
fn a_system_is_its_owners_segments_files_recordings_and_control() {
    let sys = support::shipped_system("acl", |s| s);
    let scenario = long_contact(&sys);
    let second = if euid() == 0 {
        Some(SecondUser::create())
    } else {
        println!(
            "NOTE: not root (euid {}): the second-user part needs root to create a user; skipped",
            euid()
        );
        None
    };
    let _turn = support::lockstep_system_turn();
    let mut up = Up(Some(support::recorded::spawn_up(
        &sys,
        Some(&scenario),
        None,
        &[],
    )));
    let st = sys.wait_status("engaged in contact", |st| {
        st["system"]["state"] == "engaged" && crate::support::faults::sim_tick(st) >= 4000
    });
    let pids = |st: &serde_json::Value| -> Vec<serde_json::Value> {
        support::services(st)
            .iter()
            .map(|s| s["pid"].clone())
            .collect()
    };
    let before = pids(&st);

    iceoryx2_files_are_owner_only(&sys);
    let runs = sys.dir.join("runs");
    let n = run_files_are_not_world_writable(&runs);
    println!("{n} run files and directories checked while running");

    if let Some(user) = &second {
        user.is_refused(&sys);
        let st = sys.status().expect("the owner still reads the status");
        assert_eq!(
            st["system"]["state"], "engaged",
            "the system kept running, engaged: {st:#}"
        );
        assert_eq!(pids(&st), before, "the same service processes");
        assert!(up.running(), "the same supervisor");
        println!(
            "after the second user: still engaged, same processes, {} segments",
            sys.shm_entries().len()
        );
        user.runs_a_system_of_their_own();
    }

    let out = sys.reflex(&["down"]);
    assert!(
        out.status.success(),
        "the owner's `reflex down`: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let code = up.wait();
    println!("reflex up ended with {code:?} after the owner's `reflex down`");
    assert_eq!(code, Some(0), "{}", support::recorded::up_log(&sys));
    let mcaps = std::fs::read_dir(&runs)
        .expect("run dir")
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .count();
    assert_eq!(mcaps, 1, "one recording in {}", runs.display());
    let n = run_files_are_not_world_writable(&runs);
    println!("{n} run files and directories checked after the run");
}

/// A user made for this test (`useradd`), removed with `userdel -r` on drop,
/// also when the test fails, with whatever of theirs the test left.
struct SecondUser {
    name: String,
    uid: u32,
    gid: u32,
    /// Copies of the binaries for a user who cannot reach the target dir.
    bin: OnceCell<PathBuf>,
}

impl SecondUser {
    fn create() -> Self {
        let name = format!("reflexacl{}", std::process::id());
        let out = Command::new("useradd")
            .args(["--no-create-home", "--shell", "/bin/false", &name])
            .output()
            .expect("run useradd");
        assert!(
            out.status.success(),
            "useradd {name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // From here on the drop removes the user, whatever fails.
        let mut user = Self {
            name,
            uid: 0,
            gid: 0,
            bin: OnceCell::new(),
        };
        user.uid = user.id("-u");
        user.gid = user.id("-g");
        assert_ne!(user.uid, 0, "the second user is not root");
        println!(
            "second user `{}`: uid {} gid {}",
            user.name, user.uid, user.gid
        );
        user
    }

    fn id(&self, flag: &str) -> u32 {
        let out = Command::new("id")
            .args([flag, &self.name])
            .output()
            .expect("id");
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .unwrap_or_else(|e| panic!("id {flag} {}: {e}", self.name))
    }

    /// `exe` itself when every directory above it lets others through,
    /// else a copy in a directory of mode 0755.
    fn runnable(&self, exe: &Path) -> PathBuf {
        let open = exe
            .ancestors()
            .all(|p| std::fs::metadata(p).is_ok_and(|m| m.mode() & 0o001 != 0));
        if open {
            return exe.to_path_buf();
        }
        let bin = self.bin.get_or_init(|| {
            let dir = std::env::temp_dir().join(format!("reflex-acl-bin-{}", std::process::id()));
            std::fs::create_dir_all(&dir).expect("bin dir");
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).expect("0755");
            dir
        });
        let copy = bin.join(exe.file_name().expect("a file"));
        std::fs::copy(exe, &copy).expect("copy the binary");
        std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).expect("0755");
        println!(
            "{} copied to {} for {}",
            exe.display(),
            copy.display(),
            self.name
        );
        copy
    }

    /// Runs `program ARGS` as this user (no supplementary groups: std
    /// drops them when root sets the uid).
    fn run(&self, program: &Path, args: &[&str]) -> Output {
        Command::new(program)
            .args(args)
            .uid(self.uid)
            .gid(self.gid)
            .current_dir("/")
            .env_clear()
            .env("PATH", "/usr/bin:/bin")
            .output()
            .expect("run as the second user")
    }

    /// (3): the system's segments and files are out of reach, and every
    /// command on its prefix fails with a clear error, quickly.
    fn is_refused(&self, sys: &TempSystem) {
        let exe = self.runnable(&reflex_exe());
        let cfg = sys.config.to_str().expect("utf-8 path");
        for args in [
            &["status", "--config", cfg][..],
            &["tare", "--config", cfg],
            &["down", "--config", cfg],
            &["up", "--config", cfg, "--no-record"],
        ] {
            let started = Instant::now();
            let out = self.run(&exe, args);
            let err = String::from_utf8_lossy(&out.stderr);
            println!(
                "as {}: reflex {} → exit {:?} in {:.2} s: {}",
                self.name,
                args[0],
                out.status.code(),
                started.elapsed().as_secs_f64(),
                err.trim()
            );
            assert_eq!(
                out.status.code(),
                Some(NOT_OWNER),
                "reflex {}: {err}",
                args[0]
            );
            assert!(
                err.contains(&format!("system `{}`", sys.prefix))
                    && err.contains("permission denied")
                    && err.contains("uid 0"),
                "reflex {}: the error names the system, its owner and says why: {err}",
                args[0]
            );
        }
        // Below reflex's own check: the operating system refuses every
        // segment (the channels' samples among them) and the root's listing.
        let segments = sys.shm_entries();
        for name in &segments {
            let path = format!("/dev/shm/{name}");
            let out = self.run(Path::new("/bin/cat"), &[&path]);
            let err = String::from_utf8_lossy(&out.stderr);
            if err.contains("No such file") {
                continue; // a port closed meanwhile
            }
            assert!(
                !out.status.success() && err.contains("Permission denied") && out.stdout.is_empty(),
                "{path} as {}: {err}",
                self.name
            );
        }
        println!(
            "as {}: cat of each of the {} segments: Permission denied",
            self.name,
            segments.len()
        );
        let root = reflex_test_kit::iox::iceoryx2_root();
        let out = self.run(Path::new("/bin/ls"), &[root.to_str().expect("utf-8")]);
        let err = String::from_utf8_lossy(&out.stderr);
        println!("as {}: ls {}: {}", self.name, root.display(), err.trim());
        assert!(
            !out.status.success() && err.contains("Permission denied"),
            "{err}"
        );
    }

    /// The second user's own system, beside the first: a realtime fixture
    /// source for two seconds, under a prefix and an iceoryx2 root of theirs.
    fn runs_a_system_of_their_own(&self) {
        let source = self.runnable(&fixture("fixture-source"));
        let body = format!(
            "sched_fifo = false\n\n[supervisor]\nstartup_timeout_s = 60.0\n\n\
             [[services]]\nname = \"source\"\nexe = \"{}\"\n",
            source.display()
        );
        let theirs = TempSystem::new("acl-b", "realtime", &body);
        let chown = Command::new("chown")
            .args(["-R", &format!("{}:{}", self.uid, self.gid)])
            .arg(&theirs.dir)
            .status()
            .expect("chown");
        assert!(chown.success(), "chown {}", theirs.dir.display());
        let exe = self.runnable(&reflex_exe());
        let cfg = theirs.config.to_str().expect("utf-8 path");
        let out = self.run(
            &exe,
            &["up", "--config", cfg, "--no-record", "--duration", "2"],
        );
        println!(
            "as {}: reflex up of their own system `{}` → exit {:?}",
            self.name,
            theirs.prefix,
            out.status.code()
        );
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let root = PathBuf::from(format!("/tmp/iceoryx2-{}", self.uid));
        let meta = std::fs::symlink_metadata(&root).expect("their iceoryx2 root");
        println!("{}: {:04o} uid {}", root.display(), mode(&meta), meta.uid());
        assert!(meta.is_dir() && meta.uid() == self.uid && mode(&meta) & 0o077 == 0);
        assert!(theirs.shm_entries().is_empty(), "their system cleaned up");
    }
}

impl Drop for SecondUser {
    fn drop(&mut self) {
        if self.uid != 0 {
            let _ = std::fs::remove_dir_all(format!("/tmp/iceoryx2-{}", self.uid));
        }
        if let Some(bin) = self.bin.get() {
            let _ = std::fs::remove_dir_all(bin);
        }
        let out = Command::new("userdel").args(["-r", &self.name]).output();
        match out {
            Ok(o) if o.status.success() => println!("userdel -r {}: removed", self.name),
            // -r: "home directory not found" (none was made) still removes the user.
            Ok(o) => println!(
                "userdel -r {}: exit {:?}: {}",
                self.name,
                o.status.code(),
                String::from_utf8_lossy(&o.stderr).trim()
            ),
            Err(e) => println!("userdel -r {}: {e}", self.name),
        }
    }
}
