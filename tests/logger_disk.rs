//! A full disk under the logger (docs/safety.md): the shipped teleop-wall
//! run, lockstep, recorded into a small tmpfs that fills in steady contact.
//! The logger's write fails with ENOSPC; it cuts the file back to its last
//! complete chunk, stops recording, and stays up and heartbeating (it is not
//! restarted into the same full disk). With the default `[logger]
//! on_write_error = "warning"` the run goes on to its end, engaged and in
//! contact, with the warning in `reflex status`, the supervisor's log and
//! the summary; with `"fault"` the supervisor latches the logger's fault.
//! Either way `reflex up` reports the partial file and what it holds, and
//! the mcap crate reads it up to its last complete chunk.
//!
//! Needs root (mount); otherwise each test says so and returns.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::faults::sim_tick;
use crate::support::{self, TempSystem, recorded};

/// The tmpfs: the recording fills it about 8 s into the 12 s run (~1.2 MB
/// per simulated second), 5 s after the slave met the wall. Not sooner: the
/// file is cut back to its last complete chunk, and a chunk spans up to
/// ~1.8 s of recorded time when lockstep runs ~3.6× real time (a 6 MiB
/// tmpfs, full at ~5 s, once kept only up to 3.4 s, before the contact).
const TMPFS_BYTES: u64 = 9 * 1024 * 1024;
/// teleop-wall is in contact from ~3 s on (the wall is met ~3 s in).
const CONTACT_FROM_S: f64 = 3.5;

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// A tmpfs of a given size mounted on a temp dir; unmounted (lazily if it is
/// still busy) and removed on drop, also when the test fails.
struct Tmpfs {
    dir: PathBuf,
}

impl Tmpfs {
    fn mount(tag: &str, bytes: u64) -> Tmpfs {
        let dir = std::env::temp_dir().join(format!(
            "reflex-disk-{tag}-{}",
            support::unique_prefix("mnt")
        ));
        std::fs::create_dir_all(&dir).expect("mount point");
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(&dir)
            .output()
            .expect("run mount");
        assert!(
            out.status.success(),
            "mount -t tmpfs on {}: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        Tmpfs { dir }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let umount = |lazy: bool| {
            let mut cmd = Command::new("umount");
            if lazy {
                cmd.arg("-l");
            }
            cmd.arg(&self.dir).status().is_ok_and(|s| s.success())
        };
        if !umount(false) {
            umount(true);
        }
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// What one full-disk run showed.
struct Outcome {
    code: Option<i32>,
    /// `reflex status` once the logger reported the loss.
    status: Value,
    /// The sim's cycles (simulated ms) when the loss was first seen.
    seen_at_ticks: u64,
    summary: String,
    log: String,
    record: PathBuf,
}

/// teleop-wall recorded into a tmpfs of [`TMPFS_BYTES`], with the shipped
/// config's `[logger]` key set to `on_write_error`; waits for the logger to report the loss,
/// then for the end of the run.
fn full_disk_run(tag: &str, on_write_error: &str, mnt: &Tmpfs) -> (TempSystem, Outcome) {
    let sys = support::shipped_system(tag, |s| {
        let edited = s.replace("on_write_error = \"warning\"", on_write_error);
        assert!(
            edited.contains(on_write_error),
            "config/system.toml has [logger]"
        );
        edited
    });
    let record = mnt.dir.join("teleop.mcap");
    let scenario = reflex_test_kit::repo::path("config/scenarios/teleop-wall.toml");
    let _turn = support::lockstep_system_turn();
    let mut child = recorded::spawn_up(&sys, Some(&scenario), Some(&record), &[]);
    let deadline = Instant::now() + recorded::RUN_LIMIT;
    let mut seen = None;
    while seen.is_none() && Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        if let Some(st) = sys.status() {
            let logger = support::service(&st, "logger");
            let reported =
                logger["warning"].as_str().is_some() || logger["last_fault"].as_str().is_some();
            if reported {
                let ticks = sim_tick(&st);
                seen = Some((st, ticks));
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let code = recorded::wait_up(&mut child);
    let log = recorded::up_log(&sys);
    let (status, seen_at_ticks) =
        seen.unwrap_or_else(|| panic!("the logger never reported the full disk: {log}"));
    let summary = std::fs::read_to_string(sys.dir.join("up.stdout")).unwrap_or_default();
    let outcome = Outcome {
        code,
        status,
        seen_at_ticks,
        summary,
        log,
        record,
    };
    (sys, outcome)
}

/// What the cut-off file holds, read with the mcap crate as a stream up to
/// its last complete chunk: (messages, sim/truth samples, first and last
/// sim/truth time s, last sample in contact).
fn read_partial(record: &Path) -> (u64, u64, f64, f64, bool) {
    let bytes = std::fs::read(record).expect("the partial recording stays");
    let (mut messages, mut truth) = (0u64, Vec::new());
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let Ok(m) = m else { break };
        messages += 1;
        if m.channel.topic == "/sim/truth" {
            let t: reflex_logger::decoded::SimTruth =
                reflex_logger::cdr::decode(&m.data).expect("sim/truth decodes");
            truth.push((m.log_time, t.header.seq, t.in_contact));
        }
    }
    assert!(
        truth.windows(2).all(|w| w[1].1 == w[0].1 + 1),
        "sim/truth without gaps up to the cut"
    );
    let parts = reflex_logger::parts::inspect(record).expect("inspect the partial file");
    assert!(!parts.complete, "a lost recording has no footer");
    assert_eq!(parts.messages, messages, "inspect and the stream agree");
    let (first, last) = (
        truth.first().expect("sim/truth"),
        truth.last().expect("sim/truth"),
    );
    (
        messages,
        truth.len() as u64,
        first.0 as f64 * 1e-9,
        last.0 as f64 * 1e-9,
        last.2,
    )
}

/// The loss as the logger reports it: names the file and the OS error, and
/// how many bytes it kept; returns that count.
fn check_reason(reason: &str, record: &Path) -> u64 {
    assert!(
        reason.starts_with(&format!("recording {}: ", record.display())),
        "{reason}"
    );
    assert!(reason.contains("No space left on device"), "{reason}");
    let kept = reason
        .split("recording stopped, ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse::<u64>().ok())
        .unwrap_or_else(|| panic!("kept bytes in {reason}"));
    let len = std::fs::metadata(record).expect("the file").len();
    assert_eq!(len, kept, "the file is cut back to what the logger kept");
    kept
}

/// The supervisor's log of the run (`<run_dir>/<run>/supervisor.log`).
fn supervisor_log(sys: &TempSystem) -> String {
    let runs = std::fs::read_dir(sys.dir.join("runs")).expect("the run dir");
    runs.flatten()
        .map(|run| run.path().join("supervisor.log"))
        .filter_map(|p| std::fs::read_to_string(p).ok())
        .collect()
}

/// The recording line of the summary: the partial file and what it holds.
fn check_summary_recording(summary: &str, record: &Path, messages: u64) {
    assert!(
        summary.contains(&format!(
            "recording       {} (cut off after its last complete chunk: {messages} messages readable",
            record.display()
        )),
        "{summary}"
    );
}

fn print_figures(mode: &str, o: &Outcome, kept: u64, partial: (u64, u64, f64, f64, bool)) {
    let (messages, truth, first, last, _) = partial;
    println!(
        "{mode}: tmpfs {TMPFS_BYTES} B; {kept} B kept ({:.1} % of it); the write failed after \
         {last:.3} s of recorded sim time (last complete chunk), seen in status at {:.3} s; \
         recovered {messages} messages, {truth} sim/truth samples ({first:.3}–{last:.3} s)",
        kept as f64 * 100.0 / TMPFS_BYTES as f64,
        o.seen_at_ticks as f64 * 1e-3,
    );
}

#[test]
fn a_full_disk_under_the_logger_is_a_warning_and_the_loop_goes_on_in_contact() {
    if !is_root() {
        println!("notice: this test needs root (it mounts a tmpfs); skipped");
        return;
    }
    let mnt = Tmpfs::mount("warn", TMPFS_BYTES);
    let (sys, o) = full_disk_run("diskwarn", "on_write_error = \"warning\"", &mnt);
    let logger = support::service(&o.status, "logger");
    let reason = logger["warning"].as_str().expect("a warning, not a fault");
    let kept = check_reason(reason, &o.record);
    assert_eq!(logger["state"], "running", "{:#?}", o.status);
    assert_eq!(logger["restarts"], 0, "{:#?}", o.status);
    assert!(
        logger["last_fault"].is_null(),
        "a warning, not a fault: {:#?}",
        o.status
    );
    assert_eq!(
        o.status["system"]["state"], "engaged",
        "the loop goes on: {:#?}",
        o.status
    );
    // The run reaches its end with no fault latched (exit 0).
    assert_eq!(o.code, Some(0), "reflex up: {}\n{}", o.log, o.summary);
    assert!(o.summary.contains("faults          none"), "{}", o.summary);
    assert!(
        o.summary
            .contains(&format!("warnings        service logger: {reason}")),
        "{}",
        o.summary
    );
    let supervisor_log = supervisor_log(&sys);
    assert!(
        supervisor_log.contains("service warning") && supervisor_log.contains(reason),
        "the supervisor logs the warning: {supervisor_log}"
    );
    // Still in contact at the end: the steady contact force of the summary.
    let steady = o
        .summary
        .split("steady ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("steady contact force in {}", o.summary));
    assert!(steady > 5.0, "in contact at the end: {steady} N");
    let partial = read_partial(&o.record);
    let (_, _, _, last, in_contact) = partial;
    assert!(
        (CONTACT_FROM_S..12.0).contains(&last) && in_contact,
        "the disk filled in contact: last recorded sample at {last:.3} s, in contact {in_contact}"
    );
    check_summary_recording(&o.summary, &o.record, partial.0);
    print_figures("warning", &o, kept, partial);
    println!("warning: steady contact force at the end {steady:.2} N");
    drop(sys);
}

#[test]
fn a_full_disk_with_on_write_error_fault_latches_the_loggers_fault_and_it_stays_up() {
    if !is_root() {
        println!("notice: this test needs root (it mounts a tmpfs); skipped");
        return;
    }
    let mnt = Tmpfs::mount("fault", TMPFS_BYTES);
    let (sys, o) = full_disk_run("diskfault", "on_write_error = \"fault\"", &mnt);
    let logger = support::service(&o.status, "logger");
    let fault = logger["last_fault"].as_str().expect("the logger's fault");
    let reason = fault
        .strip_prefix("service logger reports a fault: ")
        .unwrap_or_else(|| panic!("{fault}"));
    let kept = check_reason(reason, &o.record);
    assert_eq!(logger["state"], "running", "{:#?}", o.status);
    assert_eq!(logger["restarts"], 0, "{:#?}", o.status);
    assert_eq!(o.status["system"]["state"], "fault", "{:#?}", o.status);
    assert_eq!(o.status["system"]["fault"], fault, "{:#?}", o.status);
    // The sim still runs the scenario to its end; the latched fault makes it exit 1.
    assert_eq!(o.code, Some(1), "reflex up: {}\n{}", o.log, o.summary);
    assert!(
        o.summary.contains(&format!("faults          {fault}")),
        "{}",
        o.summary
    );
    let partial = read_partial(&o.record);
    check_summary_recording(&o.summary, &o.record, partial.0);
    print_figures("fault", &o, kept, partial);
    drop(sys);
}
