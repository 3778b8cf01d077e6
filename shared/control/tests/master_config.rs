//! `[master]` of config/control.toml and a scenario's `[control.master]`
//! overrides: values, units, and errors that name the file and the key.

use crate::master_common::*;

use reflex_config::{ConfigError, Document};
use reflex_control::{MasterConfig, MasterMode, MasterOverrides};
use serde::Deserialize;

const SHIPPED: &str = include_str!("../../../config/control.toml");

#[derive(Deserialize)]
struct ScenarioControl {
    #[serde(default)]
    control: Control,
}

#[derive(Deserialize, Default)]
struct Control {
    #[serde(default)]
    master: MasterOverrides,
}

fn overrides(text: &str) -> Result<(MasterOverrides, Document), ConfigError> {
    let doc = Document::new("scenarios/x.toml", text);
    let parsed: ScenarioControl = doc.parse()?;
    Ok((parsed.control.master, doc))
}

fn with_master_line(key_line: &str, value_line: &str) -> String {
    SHIPPED
        .lines()
        .map(|l| {
            if l.starts_with(key_line) {
                value_line.to_owned()
            } else {
                l.to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn shipped_file_parses_in_si() {
    let c = shipped_master();
    assert_eq!(c.mode, MasterMode::Rate);
    assert_eq!(c.force_scale, 0.5);
    assert_eq!(c.rate_scale[3], 1.0);
    assert!((c.rate_deadband_rad - 1.0 * DEG).abs() < 1e-15);
    assert!((c.rate_max_angular - 30.0 * DEG).abs() < 1e-12);
    assert_eq!(c.rtc_force_n, 2.0);
    assert_eq!(c.wall_stiffness_n_per_m, 300.0);
    assert!(c.gravity_compensation);
    assert_eq!(c.velocity_window, 5);
    assert_eq!(c.torque_rate_limit_nm_s.len(), 7);
    assert!(c.command_rotation.angle() < 1e-15);
}

#[test]
fn issue_scenario_overrides_apply_on_top() {
    let (o, doc) = overrides(
        r#"
[control.master]
mode = "pose"
force_scale = 0.25
rate_scale = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]
rtc_force_n = 0.0
wall_stiffness_n_per_m = 150
gravity_compensation = false
command_rotation_euler_zyx_deg = [0.0, 0.0, 90.0]
"#,
    )
    .expect("parses");
    assert!(!o.is_empty());
    let c = shipped_master().with_overrides(&o, &doc).expect("valid");
    assert_eq!(c.mode, MasterMode::Pose);
    assert_eq!(c.force_scale, 0.25);
    assert_eq!(c.moment_scale, 0.5, "not overridden: the file's value");
    assert_eq!(c.rtc_force_n, 0.0);
    assert_eq!(c.wall_stiffness_n_per_m, 150.0);
    assert!(!c.gravity_compensation);
    // Rz(90°): master x becomes CRF y.
    let v = c.command_rotation * nalgebra::Vector3::x();
    assert!((v - nalgebra::Vector3::y()).norm() < 1e-12, "{v}");
    let (empty, doc) = overrides("duration_s = 1.0\n").expect("parses");
    assert!(empty.is_empty());
    assert_eq!(
        shipped_master().with_overrides(&empty, &doc).unwrap(),
        shipped_master()
    );
}

#[test]
fn override_errors_name_the_scenario_key_and_line() {
    let e = overrides("[control.master]\nforce_scale = 0.5\nrate_scale = [1, 1, -1, 1, 1, 1]\n")
        .unwrap_err();
    assert_eq!(e.key, "control.master.rate_scale[2]", "{e}");
    assert_eq!(e.line, Some(3), "{e}");
    let e = overrides("[control.master]\nforce_scal = 0.5\n").unwrap_err();
    assert!(e.to_string().contains("force_scal"), "{e}");
    let e = overrides("[control.master]\nmode = \"velocity\"\n").unwrap_err();
    assert_eq!(e.key, "control.master.mode", "{e}");
    let e = overrides("[control.master]\nvelocity_window_samples = 0\n").unwrap_err();
    assert_eq!(e.key, "control.master.velocity_window_samples", "{e}");
    assert!(e.message.contains("1..=32"), "{e}");
    let e =
        overrides("[control.master]\ntorque_rate_limit_nm_s = [1, 1, 1, 1, 1, 1]\n").unwrap_err();
    assert!(
        e.key.starts_with("control.master.torque_rate_limit_nm_s"),
        "{e}"
    );
    let e = overrides("[control.master]\nreflect_ramp_s = 0\n").unwrap_err();
    assert_eq!(e.key, "control.master.reflect_ramp_s", "{e}");
}

#[test]
fn file_errors_name_the_key() {
    let text = with_master_line("grip_force_max_n", "grip_force_max_n = -3.0");
    let e = MasterConfig::from_toml_str(&text, "config/control.toml").unwrap_err();
    assert_eq!(e.key, "master.grip_force_max_n", "{e}");
    assert!(e.to_string().starts_with("config/control.toml: "), "{e}");
    assert!(e.line.is_some(), "{e}");
    let text = with_master_line("damping_nms_per_rad", "");
    let e = MasterConfig::from_toml_str(&text, "config/control.toml").unwrap_err();
    assert_eq!(e.key, "master.damping_nms_per_rad", "{e}");
    assert!(e.message.contains("missing"), "{e}");
    let e = MasterConfig::from_toml_str("[slave]\n", "c.toml").unwrap_err();
    assert_eq!(e.key, "master", "{e}");
}

#[test]
fn values_changed_in_code_are_validated() {
    let mut c = shipped_master();
    c.torque_rate_limit_nm_s[4] = 0.0;
    let e = c.validate("code").unwrap_err();
    assert_eq!(e.key, "master.torque_rate_limit_nm_s[4]", "{e}");
    let mut c = shipped_master();
    c.force_scale = f64::NAN;
    assert_eq!(c.validate("code").unwrap_err().key, "master.force_scale");
    let mut c = shipped_master();
    c.velocity_window = 33;
    assert_eq!(
        c.validate("code").unwrap_err().key,
        "master.velocity_window_samples"
    );
}
