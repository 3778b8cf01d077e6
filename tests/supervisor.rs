//! End-to-end: `reflex up` with the fixture services, driven through the CLI.

use crate::support;

use std::time::{Duration, Instant};

use support::{GENEROUS, TempSystem, fixture, pid_alive, service, services};

/// A source and a transformer that depends on it.
fn two_service_body(source_policy: &str) -> String {
    format!(
        r#"[supervisor]
startup_timeout_s = 60.0
stop_grace_s = 5.0

[[services]]
name = "source"
exe = "{src}"
restart = {{ policy = "{source_policy}", max_restarts = 3, backoff_s = 0.2 }}
watchdog = {{ heartbeat_timeout_s = 3.0 }}

[[services]]
name = "transformer"
exe = "{xf}"
depends_on = ["source"]
watchdog = {{ heartbeat_timeout_s = 3.0 }}
"#,
        src = fixture("fixture-source").display(),
        xf = fixture("fixture-transformer").display(),
    )
}

#[test]
fn status_lists_every_service_and_stop_start_show_in_it() {
    let sys = TempSystem::new("status", "realtime", &two_service_body("never"));
    let mut sup = sys.up(&[]);
    let st = sys.wait_all_running();
    assert_eq!(st["system"]["state"], "disabled", "{st:#}");
    assert!(st["system"]["fault"].is_null(), "{st:#}");
    let names: Vec<String> = services(&st)
        .iter()
        .map(|s| s["name"].as_str().unwrap_or("").to_string())
        .collect();
    assert_eq!(names, ["source", "transformer"]);
    for s in services(&st) {
        let pid = s["pid"].as_u64().unwrap_or_else(|| panic!("no pid: {s}"));
        assert!(
            pid_alive(pid),
            "pid {pid} of {} is not a live process",
            s["name"]
        );
        for key in ["cycles", "misses", "restarts"] {
            assert!(s[key].is_u64(), "{key} missing in {s}");
        }
        assert!(s.get("last_fault").is_some(), "{s}");
    }
    let old_pid = service(&st, "transformer")["pid"].as_u64().unwrap();

    let out = sys.reflex(&["stop", "transformer"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let st = sys.wait_status("transformer stopped", |s| {
        service(s, "transformer")["state"] == "stopped"
    });
    assert!(service(&st, "transformer")["pid"].is_null(), "{st:#}");
    assert_eq!(service(&st, "source")["state"], "running");
    let deadline = Instant::now() + GENEROUS;
    while pid_alive(old_pid) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        !pid_alive(old_pid),
        "stopped transformer (pid {old_pid}) still runs"
    );

    let out = sys.reflex(&["start", "transformer"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let st = sys.wait_status("transformer running again", |s| {
        service(s, "transformer")["state"] == "running"
    });
    let t = service(&st, "transformer");
    assert_ne!(t["pid"].as_u64().unwrap(), old_pid);
    assert_eq!(t["restarts"], 1);

    // Starting a running service is refused (exit 1), an unknown one too.
    assert_eq!(sys.reflex(&["start", "transformer"]).status.code(), Some(1));
    assert_eq!(sys.reflex(&["stop", "nope"]).status.code(), Some(1));

    let st = sys.status().expect("status");
    assert_eq!(
        st["system"]["state"], "disabled",
        "operator stop/start is no fault: {st:#}"
    );
    let out = sys.reflex(&["down"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(sup.wait_exit(GENEROUS), Some(0), "{}", sup.log_text());
}

#[test]
fn kill_9_faults_naming_the_service_restarts_and_holds_until_reset() {
    let sys = TempSystem::new("kill", "realtime", &two_service_body("on-failure"));
    let mut sup = sys.up(&[]);
    let st = sys.wait_all_running();
    let pid = service(&st, "source")["pid"].as_u64().unwrap();
    // SAFETY: kill(2); the pid is the fixture process the supervisor spawned.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) }, 0);

    // The exit is reaped at once; allow a loaded machine plenty of slack.
    let st = sys.wait_status("fault", |s| s["system"]["state"] == "fault");
    let reason = st["system"]["fault"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        reason.contains("source"),
        "reason must name the service: {reason}"
    );
    // Reaped (`waitpid`) or seen dead by the node scan, whichever came first.
    assert!(
        reason.contains("signal 9") || reason.contains("node dead"),
        "{reason}"
    );

    let st = sys.wait_status("source restarted", |s| {
        let src = service(s, "source");
        src["state"] == "running" && src["restarts"] == 1
    });
    let new_pid = service(&st, "source")["pid"].as_u64().unwrap();
    assert_ne!(new_pid, pid);
    assert_eq!(
        st["system"]["state"], "fault",
        "a restart never clears the fault"
    );
    assert_eq!(st["system"]["fault"].as_str(), Some(reason.as_str()));
    assert_eq!(
        service(&st, "source")["last_fault"].as_str(),
        Some(reason.as_str())
    );

    // Still latched a while later.
    std::thread::sleep(Duration::from_millis(500));
    let st = sys.status().expect("status");
    assert_eq!(st["system"]["state"], "fault");

    let out = sys.reflex(&["reset"]);
    assert!(
        out.status.success(),
        "reset: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let st = sys.wait_status("disabled after reset", |s| {
        s["system"]["state"] == "disabled"
    });
    assert!(st["system"]["fault"].is_null());

    sys.reflex(&["down"]);
    assert_eq!(
        sup.wait_exit(GENEROUS),
        Some(1),
        "a faulted run exits 1: {}",
        sup.log_text()
    );
}

#[test]
fn two_systems_with_different_prefixes_do_not_see_each_other() {
    // A: source → transformer. B: a transformer alone, with no source in its system.
    let a = TempSystem::new("iso-a", "realtime", &two_service_body("never"));
    let b_body = format!(
        r#"[supervisor]
startup_timeout_s = 60.0

[[services]]
name = "transformer"
exe = "{}"
watchdog = {{ heartbeat_timeout_s = 3.0 }}
"#,
        fixture("fixture-transformer").display()
    );
    let b = TempSystem::new("iso-b", "realtime", &b_body);
    let _sup_a = a.up(&[]);
    let _sup_b = b.up(&[]);
    a.wait_all_running();
    b.wait_all_running();
    // A's transformer steps on A's source...
    a.wait_status("A's transformer stepping", |s| {
        service(s, "transformer")["cycles"].as_u64().unwrap_or(0) > 50
    });
    // ...and B's, with the same channel names but another prefix, sees none of it.
    let sb = b.status().expect("status of B");
    assert_eq!(services(&sb).len(), 1, "{sb:#}");
    assert_eq!(
        service(&sb, "transformer")["cycles"],
        0,
        "B saw A's samples: {sb:#}"
    );
    let sa = a.status().expect("status of A");
    assert_eq!(services(&sa).len(), 2, "{sa:#}");
    assert_ne!(
        service(&sa, "transformer")["pid"],
        service(&sb, "transformer")["pid"]
    );
}

#[test]
fn a_second_supervisor_on_the_same_prefix_is_refused() {
    let sys = TempSystem::new("second", "realtime", &two_service_body("never"));
    let _sup = sys.up(&[]);
    sys.wait_all_running();
    let out = sys.reflex(&["up", "--no-record", "--duration", "5"]);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("another supervisor") && err.contains(&sys.prefix),
        "{err}"
    );
    // The first one is unaffected.
    let st = sys.status().expect("first supervisor still answers");
    assert_eq!(services(&st).len(), 2);
}

#[test]
fn duration_ends_the_run_cleanly_and_leaves_no_shared_memory() {
    let sys = TempSystem::new("dur", "realtime", &two_service_body("never"));
    let before = sys.shm_entries();
    assert!(before.is_empty(), "fresh prefix has entries: {before:?}");
    let mut sup = sys.up(&["--duration", "3"]);
    assert_eq!(sup.wait_exit(GENEROUS), Some(0), "{}", sup.log_text());
    assert_eq!(
        sys.shm_entries(),
        before,
        "stale shared memory after a clean run"
    );
    let out = sys.reflex(&["status"]);
    assert_eq!(out.status.code(), Some(3), "no supervisor any more");
}

#[test]
fn detach_returns_once_healthy_and_down_stops_it() {
    let sys = TempSystem::new("detach", "realtime", &two_service_body("never"));
    let out = sys.reflex(&["up", "--no-record", "--detach"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let st = sys.status().expect("detached supervisor answers");
    assert!(
        services(&st).iter().all(|s| s["state"] == "running"),
        "{st:#}"
    );
    let out = sys.reflex(&["down"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let deadline = Instant::now() + GENEROUS;
    while sys.reflex(&["status"]).status.code() != Some(3) {
        assert!(Instant::now() < deadline, "supervisor did not stop");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn status_without_a_supervisor_exits_3() {
    let sys = TempSystem::new("none", "realtime", "");
    let out = sys.reflex(&["status", "--json"]);
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no supervisor"));
}

/// `text` without ANSI colour sequences (tracing colours its stderr lines).
fn plain(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            // ESC [ parameters, up to a final byte in '@'..='~'.
            for c in chars.by_ref() {
                if ('@'..='~').contains(&c) && c != '[' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

#[test]
fn a_service_failing_before_its_first_heartbeat_ends_the_start_up_with_its_error() {
    // The source rejects its arguments, as it would a bad configuration: a restart
    // would only repeat that, so none is made and the timeout is not waited for.
    let body = format!(
        r#"[supervisor]
startup_timeout_s = 600.0

[[services]]
name = "source"
exe = "{src}"
args = ["--bogus"]
restart = {{ policy = "on-failure", max_restarts = 3, backoff_s = 0.2 }}

[[services]]
name = "transformer"
exe = "{xf}"
depends_on = ["source"]
"#,
        src = fixture("fixture-source").display(),
        xf = fixture("fixture-transformer").display(),
    );
    let sys = TempSystem::new("fail-fast", "realtime", &body);
    let mut sup = sys.up(&[]);
    let code = sup.wait_exit(GENEROUS);
    let log = plain(&sup.log_text());
    assert_eq!(code, Some(4), "start-up failure exits 4: {log}");
    let exit_line = log
        .lines()
        .find(|l| l.starts_with("error: start-up failed: "))
        .unwrap_or_else(|| panic!("no start-up failure message: {log}"));
    assert!(
        exit_line.contains("service source")
            && exit_line.contains("exit status 1")
            && exit_line.contains("unknown argument `--bogus`"),
        "the message names the service and carries its own error: {exit_line}"
    );
    assert!(
        !log.contains("restarting per policy"),
        "a start-up failure is not restarted: {log}"
    );
    assert!(
        !log.lines()
            .any(|l| l.contains("spawned") && l.contains("service=transformer")),
        "the dependent service never started: {log}"
    );
}

#[test]
fn a_held_deadman_with_a_moving_command_never_engages_and_the_end_says_why() {
    // The script alone, in realtime: deadman held, 8 mm/s commanded from the start,
    // above the 5 mm/s engage threshold.
    let sys = TempSystem::new(
        "no-engage",
        "realtime",
        r#"[supervisor]
startup_timeout_s = 60.0

[safety]
engage_max_linear_rate = 0.005
engage_max_angular_rate = 0.01

[[services]]
name = "script"
watchdog = { heartbeat_timeout_s = 3.0 }
"#,
    );
    let scenario = sys.dir.join("moving.toml");
    std::fs::write(
        &scenario,
        r#"duration_s = 2.0
clock = "realtime"

[command]
source = "script"

[[command.segment]]
duration_s = 2.0
mode = "rate"
twist = [0.008, 0.0, 0.0, 0.0, 0.0, 0.0]
deadman = true
"#,
    )
    .expect("write scenario");
    let scenario = scenario.to_str().expect("utf-8 temp path");
    let mut sup = sys.up(&["--scenario", scenario]);
    let code = sup.wait_exit(GENEROUS);
    let log = plain(&sup.log_text());
    assert_eq!(code, Some(0), "no fault, so a clean exit: {log}");
    let end = log
        .lines()
        .find(|l| l.starts_with("note: the system never engaged: "))
        .unwrap_or_else(|| panic!("the end of the run does not say it never engaged: {log}"));
    assert!(
        end.contains("linear rate 0.0080 m/s") && end.contains("engage_max_linear_rate 0.0050"),
        "it names the commanded rate and the threshold: {end}"
    );
    let warnings = log.matches("not engaging: ").count();
    assert_eq!(warnings, 1, "warned once, not per cycle: {log}");
}
