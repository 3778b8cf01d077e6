//! `reflex tare` end to end against a running system (the sim and the JR3
//! reader as separate processes, realtime clock, own prefix): no supervisor
//! → exit 3; a running reader → exit 0 after a tare of `tare.samples`
//! ticks that started after the command; the reader stopped → exit 5.
//! The tare's physics (a load taken into the bias) is tested in lockstep in
//! services/jr3-reader/tests/tare_command.rs; this checks the CLI's
//! protocol only.

use crate::support;

use support::TempSystem;

/// `tare.samples` in config/jr3.toml.
const TARE_SAMPLES: u64 = 200;

const SERVICES: &str = r#"
[supervisor]
startup_timeout_s = 120.0

[[services]]
name = "sim"
restart = { policy = "never" }
watchdog = { heartbeat_timeout_s = 5.0 }

[[services]]
name = "jr3-reader"
depends_on = ["sim"]
watchdog = { heartbeat_timeout_s = 5.0, trigger_timeout_s = 5.0 }
"#;

const SCENARIO: &str = r#"
duration_s = 600.0

[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
"#;

fn system() -> TempSystem {
    let sys = TempSystem::new("tare", "realtime", SERVICES);
    let config = reflex_test_kit::repo::path("config");
    for file in ["control.toml", "jr3.toml", "merlin-link.toml"] {
        std::fs::copy(config.join(file), sys.dir.join(file)).expect("copy config");
    }
    std::fs::create_dir_all(sys.dir.join("arms")).expect("arms dir");
    for entry in std::fs::read_dir(config.join("arms")).expect("config/arms") {
        let entry = entry.expect("arm file");
        std::fs::copy(entry.path(), sys.dir.join("arms").join(entry.file_name()))
            .expect("copy arm");
    }
    std::fs::write(sys.dir.join("scenario.toml"), SCENARIO).expect("write scenario");
    sys
}

/// `tared: ticks A..=B; ...` → (A, B).
fn tare_ticks(stdout: &str) -> (u64, u64) {
    let rest = stdout
        .strip_prefix("tared: ticks ")
        .unwrap_or_else(|| panic!("unexpected output: {stdout}"));
    let range = rest.split(';').next().expect("a range");
    let (a, b) = range.split_once("..=").expect("A..=B");
    (a.parse().expect("tick"), b.parse().expect("tick"))
}

#[test]
fn reflex_tare_waits_for_a_fresh_tare_and_reports_failures_by_exit_code() {
    let sys = system();
    let none = sys.reflex(&["tare"]);
    assert_eq!(
        none.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&none.stderr)
    );

    let scenario = sys.dir.join("scenario.toml");
    let up = sys.up(&["--scenario", scenario.to_str().expect("utf-8 path")]);
    sys.wait_all_running();

    let mut last_end = 0;
    for _ in 0..2 {
        let out = sys.reflex(&["tare"]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "stdout: {stdout}\nstderr: {}\n{}",
            String::from_utf8_lossy(&out.stderr),
            up.log_text()
        );
        let (start, end) = tare_ticks(stdout.trim());
        // One whole tare (realtime may skip a raw tick under load, so at
        // least `tare.samples` ticks), after the previous one.
        assert!(end + 1 - start >= TARE_SAMPLES, "{stdout}");
        assert!(start > last_end, "{stdout}");
        last_end = end;
    }
    assert!(
        up.log_text().contains("tare on command"),
        "{}",
        up.log_text()
    );

    let stop = sys.reflex(&["stop", "jr3-reader"]);
    assert!(
        stop.status.success(),
        "{}",
        String::from_utf8_lossy(&stop.stderr)
    );
    let out = sys.reflex(&["tare"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "{stderr}");
    assert!(
        stderr.contains("jr3-reader") && stderr.contains("not running"),
        "{stderr}"
    );
    drop(up);
}
