use std::path::Path;
use std::time::Duration;

use super::*;

const FILE: &str = "config/system.toml";

const BASE: &str = r#"
[system]
prefix = "unit"
clock = "lockstep"
rate_hz = 1000.0

[[services]]
name = "src"
exe = "/bin/src"
watchdog = { heartbeat_timeout_s = 0.5, trigger_timeout_s = 0.05 }
restart = { policy = "on-failure", max_restarts = 2, backoff_s = 0.1 }

[[services]]
name = "xform"
exe = "bin/xform"
rate_hz = 250.0
depends_on = ["src"]

[[services]]
name = "logger"
depends_on = ["xform", "src"]
"#;

fn load(text: &str) -> Result<SystemConfig, ConfigError> {
    SystemConfig::from_toml_str(Path::new(FILE), text)
}

fn err(text: &str) -> String {
    match load(text) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn valid_config_parses_with_defaults() {
    let c = load(BASE).expect("base config is valid");
    assert_eq!(c.prefix, "unit");
    assert_eq!(c.clock, ClockMode::Lockstep);
    assert_eq!(c.instances.master, "freflex");
    assert_eq!(c.instances.slave, "merlin");
    assert_eq!(c.services.len(), 3);
    let src = &c.services[0];
    assert_eq!(src.kind, ServiceKind::External("/bin/src".into()));
    assert_eq!(src.restart.mode, RestartMode::OnFailure);
    assert_eq!(src.restart.max_restarts, 2);
    assert_eq!(
        src.watchdog.trigger_timeout,
        Some(Duration::from_millis(50))
    );
    let xform = &c.services[1];
    assert_eq!(xform.kind, ServiceKind::External("config/bin/xform".into()));
    assert_eq!(xform.divider, 4);
    assert_eq!(c.services[2].kind, ServiceKind::Builtin("logger".into()));
    assert_eq!(c.services[2].restart.mode, RestartMode::Never);
    assert_eq!(c.start_order, vec![0, 1, 2]);
    assert_eq!(c.iceoryx2().global.prefix.to_string(), "iox2_unit_");
}

#[test]
fn start_order_puts_dependencies_first() {
    let text = r#"
[system]
prefix = "unit"
clock = "realtime"
rate_hz = 100.0
[[services]]
name = "c"
exe = "/c"
depends_on = ["b"]
[[services]]
name = "b"
exe = "/b"
depends_on = ["a"]
[[services]]
name = "a"
exe = "/a"
"#;
    let c = load(text).unwrap();
    let names: Vec<&str> = c
        .start_order
        .iter()
        .map(|&i| c.services[i].name.as_str())
        .collect();
    assert_eq!(names, ["a", "b", "c"]);
}

#[test]
fn unknown_key_names_file_and_key() {
    let text = BASE.replace("name = \"xform\"", "name = \"xform\"\nspeed = 3");
    let e = err(&text);
    assert!(
        e.starts_with("config/system.toml: services[1].speed: unknown field `speed`"),
        "{e}"
    );
}

#[test]
fn a_lost_recording_is_a_warning_unless_the_logger_table_says_fault() {
    use crate::config::RecordingLoss;
    assert_eq!(
        load(BASE).unwrap().logger.on_write_error,
        RecordingLoss::Warning
    );
    let fault = load(&format!("{BASE}\n[logger]\non_write_error = \"fault\"\n")).unwrap();
    assert_eq!(fault.logger.on_write_error, RecordingLoss::Fault);
    assert_eq!(fault.logger.part_span, DEFAULT_PART_SPAN);
    let parts = load(&format!("{BASE}\n[logger]\npart_s = 2.5\n")).unwrap();
    assert_eq!(parts.logger.part_span, Duration::from_millis(2500));
    let e = err(&format!("{BASE}\n[logger]\npart_s = 0\n"));
    assert!(e.starts_with("config/system.toml: logger.part_s: "), "{e}");
    let e = err(&format!("{BASE}\n[logger]\non_write_error = \"ignore\"\n"));
    assert!(e.starts_with("config/system.toml: logger.on_write_error: unknown variant `ignore`, expected `warning` or `fault`"), "{e}");
    let e = err(&format!("{BASE}\n[logger]\non_full_disk = \"fault\"\n"));
    assert!(
        e.starts_with("config/system.toml: logger.on_full_disk: unknown field"),
        "{e}"
    );
}

#[test]
fn unknown_top_level_key() {
    let e = err(&format!("{BASE}\n[extra]\nx = 1\n"));
    assert!(
        e.starts_with("config/system.toml: extra: unknown field `extra`"),
        "{e}"
    );
}

#[test]
fn wrong_type_names_key_and_expected_form() {
    let e = err(&BASE.replace("rate_hz = 250.0", "rate_hz = \"fast\""));
    assert!(e.starts_with("config/system.toml: services[1].rate_hz: invalid type: string \"fast\", expected a number"), "{e}");
    assert!(e.contains("(line "), "{e}");
}

#[test]
fn negative_rate_is_rejected() {
    let e = err(&BASE.replace("rate_hz = 250.0", "rate_hz = -5.0"));
    assert_eq!(
        e,
        "config/system.toml: services[1].rate_hz: expected a positive rate in Hz, from 1e-9 to 1e9, got -5 (line 16)"
    );
    let e = err(&BASE.replace("rate_hz = 1000.0", "rate_hz = 0.0"));
    assert_eq!(
        e,
        "config/system.toml: system.rate_hz: expected a positive rate in Hz, from 1e-9 to 1e9, got 0 (line 5)"
    );
}

#[test]
fn integer_rate_is_accepted_as_a_number() {
    let c = load(&BASE.replace("rate_hz = 250.0", "rate_hz = 250")).unwrap();
    assert_eq!(c.services[1].rate_hz, 250.0);
}

#[test]
fn rate_above_system_rate_is_rejected() {
    let e = err(&BASE.replace("rate_hz = 250.0", "rate_hz = 2000.0"));
    assert!(
        e.starts_with("config/system.toml: services[1].rate_hz: expected at most the system rate"),
        "{e}"
    );
}

#[test]
fn rate_and_divider_together_are_rejected() {
    let e = err(&BASE.replace("rate_hz = 250.0", "rate_hz = 250.0\ndivider = 4"));
    assert_eq!(
        e,
        "config/system.toml: services[1]: expected either `rate_hz` or `divider`, not both (line 13)"
    );
}

#[test]
fn zero_divider_is_rejected() {
    let e = err(&BASE.replace("rate_hz = 250.0", "divider = 0"));
    assert_eq!(
        e,
        "config/system.toml: services[1].divider: expected a positive integer, got 0 (line 16)"
    );
}

#[test]
fn watchdog_bounds_must_exceed_the_period() {
    let e = err(&BASE.replace("trigger_timeout_s = 0.05", "trigger_timeout_s = 0.001"));
    assert!(e.starts_with("config/system.toml: services[0].watchdog.trigger_timeout_s: expected more than the step period"), "{e}");
    let e = err(&BASE.replace("heartbeat_timeout_s = 0.5", "heartbeat_timeout_s = 0.005"));
    assert!(
        e.starts_with(
            "config/system.toml: services[0].watchdog.heartbeat_timeout_s: expected more than"
        ),
        "{e}"
    );
}

#[test]
fn unknown_builtin_is_rejected() {
    let e = err(&BASE.replace("name = \"logger\"", "name = \"logr\""));
    assert!(
        e.starts_with("config/system.toml: services[2].name: expected a built-in service (logger, sim, jr3-reader, script, merlin-link, master-rt, force-reflection)"),
        "{e}"
    );
    let e = err(&BASE.replace("name = \"logger\"", "name = \"rec\"\nbuiltin = \"nope\""));
    assert!(
        e.starts_with("config/system.toml: services[2].builtin: expected a built-in service"),
        "{e}"
    );
}

#[test]
fn builtin_and_exe_together_are_rejected() {
    let e = err(&BASE.replace(
        "exe = \"/bin/src\"",
        "exe = \"/bin/src\"\nbuiltin = \"logger\"",
    ));
    assert_eq!(
        e,
        "config/system.toml: services[0]: expected either `builtin` or `exe`, not both (line 7)"
    );
}

#[test]
fn duplicate_names_are_rejected() {
    let e = err(&BASE.replace("name = \"xform\"", "name = \"src\""));
    assert!(
        e.starts_with("config/system.toml: services[1].name: expected a unique service name"),
        "{e}"
    );
}

#[test]
fn missing_dependency_is_rejected() {
    let e = err(&BASE.replace("depends_on = [\"src\"]", "depends_on = [\"sim\"]"));
    assert_eq!(
        e,
        "config/system.toml: services[1].depends_on[0]: expected the name of a configured service, got \"sim\" (line 17)"
    );
}

#[test]
fn dependency_cycle_is_rejected() {
    let text = BASE.replace(
        "restart = { policy",
        "depends_on = [\"logger\"]\nrestart = { policy",
    );
    let e = err(&text);
    assert!(e.contains("expected no dependency cycle, found"), "{e}");
    assert!(e.contains("src -> ") && e.contains("logger"), "{e}");
}

#[test]
fn bad_prefix_and_clock_are_rejected() {
    let e = err(&BASE.replace("prefix = \"unit\"", "prefix = \"my_sys\""));
    assert!(
        e.starts_with("config/system.toml: system.prefix: expected 1-32 characters of a-z"),
        "{e}"
    );
    let e = err(&BASE.replace("clock = \"lockstep\"", "clock = \"fast\""));
    assert!(
        e.starts_with("config/system.toml: system.clock: unknown variant `fast`"),
        "{e}"
    );
}

#[test]
fn missing_field_names_the_table() {
    let e = err(&BASE.replace("rate_hz = 1000.0\n", ""));
    assert!(e.contains("missing field `rate_hz`"), "{e}");
    assert!(e.starts_with("config/system.toml: system"), "{e}");
}

#[test]
fn syntax_error_names_the_file_and_line() {
    let e = err("[system\nprefix = 1");
    assert!(e.starts_with("config/system.toml: "), "{e}");
    assert!(e.contains("(line 1)"), "{e}");
}

#[test]
fn restart_backoff_doubles_up_to_its_cap() {
    let p = RestartPolicy {
        mode: RestartMode::OnFailure,
        max_restarts: 10,
        backoff: Duration::from_millis(100),
        backoff_max: Duration::from_millis(500),
    };
    assert_eq!(p.delay(0), Duration::from_millis(100));
    assert_eq!(p.delay(1), Duration::from_millis(200));
    assert_eq!(p.delay(2), Duration::from_millis(400));
    assert_eq!(p.delay(3), Duration::from_millis(500));
    assert_eq!(p.delay(40), Duration::from_millis(500));
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("reflex-config-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn iceoryx2_file_is_loaded_and_prefix_overrides_it() {
    let dir = temp_dir("iox");
    std::fs::write(
        dir.join("iceoryx2.toml"),
        "[global]\nprefix = \"other_\"\n[defaults.publish-subscribe]\nmax-subscribers = 17\n",
    )
    .unwrap();
    let sys = dir.join("system.toml");
    std::fs::write(
        &sys,
        BASE.replace(
            "rate_hz = 1000.0",
            "rate_hz = 1000.0\niceoryx2_config = \"iceoryx2.toml\"",
        ),
    )
    .unwrap();
    let c = SystemConfig::load(&sys).unwrap();
    assert_eq!(c.iceoryx2().global.prefix.to_string(), "iox2_unit_");
    assert_eq!(c.iceoryx2().defaults.publish_subscribe.max_subscribers, 17);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn iceoryx2_file_errors_name_that_file() {
    let dir = temp_dir("ioxbad");
    let iox = dir.join("iceoryx2.toml");
    std::fs::write(
        &iox,
        "[defaults.publish-subscribe]\nmax-subscribers = \"many\"\n",
    )
    .unwrap();
    let sys = dir.join("system.toml");
    std::fs::write(
        &sys,
        BASE.replace(
            "rate_hz = 1000.0",
            "rate_hz = 1000.0\niceoryx2_config = \"iceoryx2.toml\"",
        ),
    )
    .unwrap();
    let e = SystemConfig::load(&sys).unwrap_err().to_string();
    let want = format!(
        "{}: defaults.publish-subscribe.max-subscribers: invalid type",
        iox.display()
    );
    assert!(e.starts_with(&want), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_file_is_a_read_error() {
    let e = SystemConfig::load("/nonexistent/system.toml").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/system.toml: cannot read"),
        "{e}"
    );
}

#[test]
fn repository_config_files_are_valid() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/system.toml");
    let c = SystemConfig::load(&root).unwrap_or_else(|e| panic!("{e}"));
    assert!(c.iceoryx2_path.is_some());
}

/// In lockstep merlin-link's first state lets the clock pass tick 0; every
/// other service must be subscribed by then, or it gets only the newest
/// sample of a channel (history 1) and waits for a tick 0 it never sees
/// (force-reflection started beside the link once missed wrench 0 so).
#[test]
fn the_shipped_link_starts_after_every_other_service() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/system.toml");
    let c = SystemConfig::load(&root).unwrap_or_else(|e| panic!("{e}"));
    let index = |name: &str| {
        c.services
            .iter()
            .position(|s| s.name == name)
            .unwrap_or_else(|| panic!("no service {name} in {}", root.display()))
    };
    let mut before = vec![false; c.services.len()];
    let mut todo = vec![index("merlin-link")];
    while let Some(i) = todo.pop() {
        for dep in &c.services[i].depends_on {
            let d = index(dep);
            if !before[d] {
                before[d] = true;
                todo.push(d);
            }
        }
    }
    let link = index("merlin-link");
    let not_before: Vec<&str> = (0..c.services.len())
        .filter(|&i| i != link && !before[i])
        .map(|i| c.services[i].name.as_str())
        .collect();
    assert!(
        not_before.is_empty(),
        "merlin-link may start before {not_before:?}"
    );
}

#[test]
fn omitted_settings_get_their_defaults() {
    let c = load(BASE).unwrap();
    assert_eq!(c.supervisor.startup_timeout, Duration::from_secs(10));
    assert_eq!(c.supervisor.stop_grace, Duration::from_secs(2));
    assert_eq!(c.supervisor.state_rate_hz, 100.0);
    assert_eq!(c.supervisor.node_scan_hz, 10.0);
    assert_eq!(c.safety.engage_max_linear_rate, 0.005);
    assert_eq!(c.safety.engage_max_angular_rate, 0.01);
    let logger = &c.services[2];
    assert_eq!(logger.restart.max_restarts, 3);
    assert_eq!(logger.restart.backoff, Duration::from_millis(500));
    assert_eq!(logger.restart.backoff_max, Duration::from_secs(5));
    assert_eq!(
        logger.watchdog.heartbeat_timeout,
        Duration::from_millis(500)
    );
    assert_eq!(logger.watchdog.trigger_timeout, None);
    // The restart table of services[0] gives only some keys.
    assert_eq!(c.services[0].restart.backoff, Duration::from_millis(100));
    assert_eq!(c.services[0].restart.backoff_max, Duration::from_secs(5));
}

#[test]
fn values_refused_while_parsing_name_key_and_line() {
    let line_of = |text: &str, needle: &str| {
        let at = text
            .find(needle)
            .unwrap_or_else(|| panic!("`{needle}` not in the text"));
        text[..at].matches('\n').count() + 1
    };
    let cases = [
        (
            BASE.replace("heartbeat_timeout_s = 0.5", "heartbeat_timeout_s = nan"),
            "services[0].watchdog.heartbeat_timeout_s",
            "trigger_timeout_s",
            "expected a positive number of seconds, at most 1e9, got NaN",
        ),
        (
            format!("{BASE}[supervisor]\nnode_scan_hz = inf\n"),
            "supervisor.node_scan_hz",
            "node_scan_hz",
            "expected a positive rate in Hz, from 1e-9 to 1e9, got inf",
        ),
        (
            format!("{BASE}[safety]\nengage_max_angular_rate = -0.1\n"),
            "safety.engage_max_angular_rate",
            "engage_max_angular_rate",
            "expected a positive number, got -0.1",
        ),
        (
            format!("{BASE}[instances]\nslave = \"Merlin\"\n"),
            "instances.slave",
            "slave = ",
            "got \"Merlin\"",
        ),
        (
            BASE.replace("name = \"xform\"", "name = \"x_form\""),
            "services[1].name",
            "x_form",
            "got \"x_form\"",
        ),
        (
            BASE.replace("backoff_s = 0.1", "backoff_s = 0"),
            "services[0].restart.backoff_s",
            "backoff_s = 0",
            "expected a positive number of seconds, at most 1e9, got 0",
        ),
    ];
    for (text, key, needle, message) in cases {
        let e = load(&text).expect_err(key);
        assert_eq!(e.file, Path::new(FILE), "{e}");
        assert_eq!(e.key, key, "{e}");
        assert_eq!(e.line, Some(line_of(&text, needle)), "{e}");
        assert!(e.message.contains(message), "{e}");
    }
}

#[test]
fn sched_fifo_defaults_on_and_can_be_turned_off() {
    assert!(load(BASE).expect("base").sched_fifo);
    let off = BASE.replace(
        "rate_hz = 1000.0\n",
        "rate_hz = 1000.0\nsched_fifo = false\n",
    );
    let c = load(&off).expect("sched_fifo = false is valid");
    assert!(!c.sched_fifo);
    let realtime = crate::harness::HarnessOptions::from_config(&c, ClockMode::Realtime, "src")
        .expect("options");
    assert_eq!(
        realtime.sched_fifo_priority, None,
        "turned off in realtime too"
    );
    let on = load(BASE).expect("base");
    let realtime = crate::harness::HarnessOptions::from_config(&on, ClockMode::Realtime, "src")
        .expect("options");
    assert_eq!(
        realtime.sched_fifo_priority,
        Some(crate::harness::SCHED_FIFO_PRIORITY)
    );
    let e = err(&BASE.replace("rate_hz = 1000.0\n", "rate_hz = 1000.0\nsched_fifo = 1\n"));
    assert!(e.contains("sched_fifo"), "{e}");
}

#[test]
fn a_state_rate_too_slow_for_the_services_silence_bound_is_refused() {
    // Services judge the supervisor hung after 500 ms without a state.
    let text = BASE.replace("[system]", "[supervisor]\nstate_rate_hz = 5.0\n\n[system]");
    let e = load(&text).expect_err("5 Hz");
    assert_eq!(e.key, "supervisor.state_rate_hz", "{e}");
    assert!(e.message.starts_with("expected at least 20 Hz"), "{e}");
    let text = BASE.replace("[system]", "[supervisor]\nstate_rate_hz = 20.0\n\n[system]");
    assert!(load(&text).is_ok());
}
