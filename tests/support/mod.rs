//! Helpers of the end-to-end tests: temp systems with unique prefixes, the
//! built `reflex` executable and fixture binaries, a supervisor guard that
//! always cleans up, and generous polling (the CI machine has 2 loaded cores).

#![allow(dead_code)]

pub mod faults;
pub mod recorded;
pub mod teleop;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;

/// Long enough for a loaded 2-core VM; a healthy run takes a fraction of it.
pub const GENEROUS: Duration = Duration::from_secs(60);

/// One whole lockstep system at a time among the tests that run one (the
/// slave site, the recording): each is several processes that poll, and on a
/// 2-core machine two of them side by side would only crawl, and starve the
/// late connection of a new publisher to the logger (the recording test
/// counts every sequence number).
pub fn lockstep_system_turn() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A system with the shipped `config/system.toml` services (everything from
/// `[instances]` on) and copies of the files they read beside it.
pub fn shipped_system(tag: &str, edit: impl FnOnce(String) -> String) -> TempSystem {
    let shipped = std::fs::read_to_string(reflex_test_kit::repo::path("config/system.toml"))
        .expect("config/system.toml");
    let services = shipped
        .find("[instances]")
        .map(|i| shipped[i..].to_owned())
        .expect("config/system.toml has [instances]");
    // Room for the debug build on a busy CI machine.
    let services = services.replace("startup_timeout_s = 20.0", "startup_timeout_s = 120.0");
    let sys = TempSystem::new(tag, "lockstep", &edit(services));
    for file in ["control.toml", "jr3.toml", "merlin-link.toml"] {
        std::fs::copy(
            reflex_test_kit::repo::path("config").join(file),
            sys.dir.join(file),
        )
        .expect("copy config");
    }
    std::fs::create_dir_all(sys.dir.join("arms")).expect("arms dir");
    for entry in std::fs::read_dir(reflex_test_kit::repo::path("config/arms")).expect("config/arms")
    {
        let entry = entry.expect("arm file");
        std::fs::copy(entry.path(), sys.dir.join("arms").join(entry.file_name()))
            .expect("copy arm");
    }
    sys
}

pub fn reflex_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_reflex"))
}

/// A fixture binary next to the reflex binary (target/<profile>/NAME).
pub fn fixture(name: &str) -> PathBuf {
    let dir = reflex_exe()
        .parent()
        .expect("the reflex binary lives in a directory")
        .to_path_buf();
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "fixture binary {} is not built: run `cargo build -p reflex-fixtures` \
         (or `cargo test --workspace`, which builds it) with the same profile and target dir",
        path.display()
    );
    path
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A unique system prefix for this test (a-z, 0-9, '-').
pub use reflex_test_kit::iox::unique_prefix;

/// A temp directory holding one system's config, removed on drop.
pub struct TempSystem {
    pub dir: PathBuf,
    pub config: PathBuf,
    pub prefix: String,
}

impl TempSystem {
    /// Write `body` (everything after the `[system]` table) as this system's config.
    pub fn new(tag: &str, clock: &str, body: &str) -> Self {
        let prefix = unique_prefix(tag);
        let dir = std::env::temp_dir().join(format!("reflex-{prefix}"));
        std::fs::create_dir_all(&dir).expect("create temp dir");
        let config = dir.join("system.toml");
        let text = format!(
            "[system]\nprefix = \"{prefix}\"\nclock = \"{clock}\"\nrate_hz = 1000.0\nrun_dir = \"{}\"\n\n{body}",
            dir.join("runs").display()
        );
        std::fs::write(&config, text).expect("write config");
        Self {
            dir,
            config,
            prefix,
        }
    }

    /// Run `reflex ARGS --config <this config>` to completion.
    pub fn reflex(&self, args: &[&str]) -> Output {
        let mut all: Vec<&str> = args.to_vec();
        let cfg = self.config.to_str().expect("utf-8 temp path");
        all.extend(["--config", cfg]);
        Command::new(reflex_exe())
            .args(&all)
            .output()
            .expect("run reflex")
    }

    /// `reflex status --json`, parsed; None when no supervisor answers.
    pub fn status(&self) -> Option<Value> {
        let out = self.reflex(&["status", "--json"]);
        if !out.status.success() {
            return None;
        }
        serde_json::from_slice(&out.stdout).ok()
    }

    /// Start `reflex up --no-record EXTRA` in the background.
    pub fn up(&self, extra: &[&str]) -> SupervisorGuard {
        let log = self.dir.join(format!(
            "up-{}.stderr",
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let stderr = std::fs::File::create(&log).expect("create log");
        let child = Command::new(reflex_exe())
            .arg("up")
            .arg("--config")
            .arg(&self.config)
            .arg("--no-record")
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("spawn reflex up");
        SupervisorGuard {
            child: Some(child),
            log,
        }
    }

    /// Poll status until `pred` holds; panics with the last status after GENEROUS.
    pub fn wait_status(&self, what: &str, mut pred: impl FnMut(&Value) -> bool) -> Value {
        let deadline = Instant::now() + GENEROUS;
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(s) = self.status() {
                if pred(&s) {
                    return s;
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("timed out waiting for {what}; last status: {last:#?}");
    }

    /// Wait until every service is running.
    pub fn wait_all_running(&self) -> Value {
        self.wait_status("all services running", |s| {
            services(s).iter().all(|x| x["state"] == "running")
        })
    }

    /// /dev/shm entries of this system's prefix.
    pub fn shm_entries(&self) -> Vec<String> {
        reflex_test_kit::iox::shm_entries(&self.prefix)
    }
}

impl Drop for TempSystem {
    fn drop(&mut self) {
        reflex_test_kit::iox::remove_leftovers(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn services(status: &Value) -> Vec<Value> {
    status["services"].as_array().cloned().unwrap_or_default()
}

pub fn service<'a>(status: &'a Value, name: &str) -> &'a Value {
    status["services"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s["name"] == name))
        .unwrap_or_else(|| panic!("no service {name} in {status:#?}"))
}

pub fn pid_alive(pid: u64) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// A running `reflex up`: stopped (SIGTERM, then SIGKILL) when dropped.
pub struct SupervisorGuard {
    child: Option<Child>,
    pub log: PathBuf,
}

impl SupervisorGuard {
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// Wait for the supervisor to exit; its exit code.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = child.try_wait() {
                self.child = None;
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for SupervisorGuard {
    fn drop(&mut self) {
        if let Some(child) = self.child.take() {
            stop_child(child);
        }
    }
}

/// Ends a `reflex up` (or supervisor) child: SIGTERM, as `reflex down` would,
/// then SIGKILL if it is still there after 20 s. Its services get SIGHUP from
/// PR_SET_PDEATHSIG when it dies and leave within
/// reflex_runtime::harness::ORPHAN_BOUND.
pub fn stop_child(mut child: Child) {
    // SAFETY: kill(2) on our own unreaped child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
}
