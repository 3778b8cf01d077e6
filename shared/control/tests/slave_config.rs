//! `[slave]` of config/control.toml and a scenario's `[control.slave]`
//! overrides: values, units, and errors that name the file and the key.

use crate::slave_common;

use reflex_config::{ConfigError, Document};
use reflex_control::{SlaveConfig, SlaveOverrides};
use serde::Deserialize;
use slave_common::*;

const SHIPPED: &str = include_str!("../../../config/control.toml");

fn parse(text: &str) -> Result<SlaveConfig, ConfigError> {
    SlaveConfig::from_toml_str(text, "config/control.toml")
}

/// A scenario's `[control.slave]`, as the scenario's parser deserializes it
/// in place (the other tables are reflex-scenario's, not looked at here).
#[derive(Deserialize)]
struct ScenarioControl {
    #[serde(default)]
    control: Control,
}

#[derive(Deserialize, Default)]
struct Control {
    #[serde(default)]
    slave: SlaveOverrides,
}

fn overrides(text: &str, origin: &str) -> Result<(SlaveOverrides, Document), ConfigError> {
    let doc = Document::new(origin, text);
    let parsed: ScenarioControl = doc.parse()?;
    Ok((parsed.control.slave, doc))
}

#[test]
fn shipped_file_parses_in_si() {
    let c = parse(SHIPPED).expect("shipped config");
    assert_eq!(c.k_rate[0], 1.0);
    assert_eq!(c.k_force[2], 0.0005);
    assert!(c.rate_path && c.pose_path && c.force_path);
    assert!((c.joint_margin - 2.0 * DEG).abs() < 1e-15);
    assert!((c.joint_rate_limits[3] - 120.0 * DEG).abs() < 1e-12);
    assert!((c.joint_accel_limits[0] - 1000.0 * DEG).abs() < 1e-12);
    assert_eq!(c.solver.cond_threshold, 60.0);
    let rr = c.resolved_rate_config();
    assert_eq!(rr.joint_rate_limits, c.joint_rate_limits);
    assert_eq!(rr.length_scale, 0.5);
}

#[test]
fn issue_scenario_overrides_apply_on_top() {
    let scenario = r#"
duration_s = 10.0
clock = "lockstep"
[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
[command]
source = "script"
[control.slave]
k_rate  = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
k_force = [0.001, 0.001, 0.001, 0.02, 0.02, 0.02]
k_pose  = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
wrench_cmd = [0.0, 0.0, -5.0, 0.0, 0.0, 0.0]
[control.slave.solver]
cond_threshold = 80.0
"#;
    let base = parse(SHIPPED).unwrap();
    let (o, doc) = overrides(scenario, "config/scenarios/x.toml").unwrap();
    assert!(!o.is_empty());
    let c = base.with_overrides(&o, &doc).unwrap();
    assert_eq!(c.k_force[0], 0.001);
    assert_eq!(c.k_pose[3], 0.0);
    assert_eq!(c.wrench_cmd[2], -5.0);
    assert_eq!(c.solver.cond_threshold, 80.0);
    // Untouched keys keep the base values.
    assert_eq!(c.solver.max_damping, base.solver.max_damping);
    assert_eq!(c.joint_rate_limits, base.joint_rate_limits);

    // No [control.slave]: nothing changes.
    let (none, doc) = overrides("duration_s = 1.0\n", "s.toml").unwrap();
    assert!(none.is_empty());
    assert_eq!(base.with_overrides(&none, &doc).unwrap(), base);

    // The same from the table alone (the keys are relative to it).
    let table: toml::Table = toml::from_str(scenario).unwrap();
    let slave = toml::to_string(table["control"]["slave"].as_table().unwrap()).unwrap();
    let doc = Document::new("config/scenarios/x.toml", slave);
    let o2: SlaveOverrides = doc.parse().unwrap();
    assert_eq!(base.with_overrides(&o2, &doc).unwrap(), c);
}

fn expect_err(result: Result<SlaveConfig, ConfigError>, origin: &str, key: &str) -> String {
    let e = result.expect_err("must be rejected");
    assert_eq!(e.file, std::path::Path::new(origin), "{e}");
    assert_eq!(e.key, key, "{e}");
    let text = e.to_string();
    assert!(text.starts_with(&format!("{origin}: {key}: ")), "{text}");
    text
}

#[test]
fn errors_name_file_and_key() {
    let f = "config/control.toml";
    let text = expect_err(
        parse(&SHIPPED.replace(
            "k_force = [0.0005, 0.0005, 0.0005, 0.02,",
            "k_force = [0.0005, 0.0005, 0.0005, -0.02,",
        )),
        f,
        "slave.k_force[3]",
    );
    assert!(text.contains(">= 0"), "{text}");
    expect_err(
        parse(&SHIPPED.replace("rate_path = true", "rate_path = true\nrate_pth = true")),
        f,
        "slave.rate_pth",
    );
    expect_err(
        parse(&SHIPPED.replace(
            "wrench_cmd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            "wrench_cmd = [0.0, 0.0]",
        )),
        f,
        "slave.wrench_cmd",
    );
    expect_err(
        parse(&SHIPPED.replace("command_stale_s = 0.05", "")),
        f,
        "slave.command_stale_s",
    );
    expect_err(
        parse(&SHIPPED.replace("cond_threshold = 60.0", "cond_threshold = 0.5")),
        f,
        "slave.solver.cond_threshold",
    );
    expect_err(
        parse(&SHIPPED.replace(
            "joint_rate_limits_deg_s = [60.0,",
            "joint_rate_limits_deg_s = [0.0,",
        )),
        f,
        "slave.joint_rate_limits_deg_s[0]",
    );
    expect_err(
        parse(&SHIPPED.replace("max_damping = 0.05", "max_damping = 0.05\nlambda = 1")),
        f,
        "slave.solver.lambda",
    );
    expect_err(
        parse(&SHIPPED.replace("force_path = true", "force_path = 1")),
        f,
        "slave.force_path",
    );
    expect_err(parse("[master]\nx = 1\n"), f, "slave");
    // A syntax error is about the whole file: no key, but its line.
    let e = parse("[slave\n").expect_err("syntax");
    assert_eq!(e.file, std::path::Path::new(f), "{e}");
    assert_eq!((e.key.as_str(), e.line), ("", Some(1)), "{e}");

    // Overrides: the scenario file and its own key path. A gain is checked
    // by its type while the scenario is parsed, so the parse refuses it.
    let base = parse(SHIPPED).unwrap();
    let s = "config/scenarios/bad.toml";
    let bad = overrides("[control.slave]\nk_rate = [1, 1, 1, 1, 1, -1]\n", s).map(|_| base);
    expect_err(bad, s, "control.slave.k_rate[5]");
    let (range, doc) = overrides("[control.slave.solver]\ncond_threshold = 0.5\n", s).unwrap();
    expect_err(
        base.with_overrides(&range, &doc),
        s,
        "control.slave.solver.cond_threshold",
    );
    let unknown = overrides("[control.slave]\nk_rat = [1]\n", s).map(|_| ());
    let e = unknown.expect_err("unknown key");
    assert_eq!(e.file, std::path::Path::new(s));
    assert_eq!(e.key, "control.slave.k_rat", "{e}");
    assert!(e.message.contains("k_rat"), "{e}");
    let e = overrides("[control.slave]\nwrench_stale_s = \"soon\"", s)
        .map(|_| ())
        .expect_err("wrong type");
    assert_eq!(e.key, "control.slave.wrench_stale_s", "{e}");
}
