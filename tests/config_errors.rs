//! Bad configuration: exit code 2, a message naming the file and the key, and no
//! shared memory left behind.

use crate::support;

use support::TempSystem;

fn service_body(extra: &str) -> String {
    format!("[[services]]\nname = \"source\"\nexe = \"/bin/true\"\n{extra}\n")
}

/// `reflex up` on the system's config fails with code 2 and a message that
/// starts with the file and names `key`.
fn assert_rejected(sys: &TempSystem, key: &str, also: &str) {
    let before = sys.shm_entries();
    for args in [
        &["up", "--no-record", "--duration", "1"][..],
        &["status"][..],
    ] {
        let out = sys.reflex(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let want = format!("{}: {key}: ", sys.config.display());
        assert!(
            err.contains(&want),
            "{args:?}: message must name file and key `{want}`: {err}"
        );
        assert!(err.contains(also), "{args:?}: expected `{also}` in: {err}");
    }
    assert_eq!(
        sys.shm_entries(),
        before,
        "stale shared memory after a config error"
    );
    assert!(sys.shm_entries().is_empty());
}

#[test]
fn unknown_key_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-key", "realtime", &service_body("colour = \"red\""));
    assert_rejected(&sys, "services[0].colour", "unknown field `colour`");
}

#[test]
fn wrong_type_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-type", "realtime", &service_body("rate_hz = \"fast\""));
    assert_rejected(&sys, "services[0].rate_hz", "expected a number");
}

#[test]
fn negative_rate_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-neg", "realtime", &service_body("rate_hz = -5"));
    assert_rejected(
        &sys,
        "services[0].rate_hz",
        "expected a positive rate in Hz, got -5",
    );
}

#[test]
fn watchdog_bound_below_the_period_is_rejected() {
    let sys = TempSystem::new(
        "cfg-wd",
        "realtime",
        &service_body("rate_hz = 10.0\nwatchdog = { heartbeat_timeout_s = 0.05 }"),
    );
    assert_rejected(
        &sys,
        "services[0].watchdog.heartbeat_timeout_s",
        "expected more than",
    );
}

#[test]
fn bad_scenario_and_duration_are_usage_errors() {
    let sys = TempSystem::new("cfg-scn", "realtime", &service_body(""));
    let scenario = sys.dir.join("scenario.toml");
    std::fs::write(&scenario, "duration_s = \"long\"\n[world]\nanything = 1\n").unwrap();
    let out = sys.reflex(&[
        "up",
        "--no-record",
        "--scenario",
        scenario.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}: duration_s: ", scenario.display())),
        "{err}"
    );
    let out = sys.reflex(&["up", "--no-record", "--duration", "-3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(sys.shm_entries().is_empty());
}

#[test]
fn up_help_documents_the_exit_codes() {
    let out = std::process::Command::new(support::reflex_exe())
        .args(["up", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for line in [
        "0  the run ended without a fault",
        "1  a fault was latched",
        "2  usage or configuration error",
        "3  another supervisor",
        "4  services did not all become healthy",
    ] {
        assert!(help.contains(line), "`{line}` missing from:\n{help}");
    }
}
