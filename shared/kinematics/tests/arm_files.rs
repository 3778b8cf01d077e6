//! The shipped arm files load with the paper's values; malformed files give
//! errors that name the file and the key.

use nalgebra::{SMatrix, Vector3};
use reflex_config::ConfigError;
use reflex_kinematics::arm::{AngleUnit, ArmSpec, LengthUnit, Matrix7};
use reflex_kinematics::{DhRow, JointLimit};

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");
const IN: f64 = 0.0254;
const DEG: f64 = std::f64::consts::PI / 180.0;

fn merlin() -> ArmSpec {
    ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").expect("shipped file loads")
}
fn freflex() -> ArmSpec {
    ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").expect("shipped file loads")
}

fn row(alpha_deg: f64, a_in: f64, d_in: f64, off_deg: f64) -> DhRow {
    DhRow {
        alpha_prev: alpha_deg * DEG,
        a_prev: a_in * IN,
        d: d_in * IN,
        theta_offset: off_deg * DEG,
    }
}

fn assert_rows(got: &[DhRow], want: &[DhRow]) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        for (x, y) in [
            (g.alpha_prev, w.alpha_prev),
            (g.a_prev, w.a_prev),
            (g.d, w.d),
            (g.theta_offset, w.theta_offset),
        ] {
            assert!((x - y).abs() < 1e-12, "row {}: {g:?} vs {w:?}", i + 1);
        }
    }
}

fn assert_limits(got: &[JointLimit], want_deg: &[(f64, f64)]) {
    for (i, (g, &(lo, hi))) in got.iter().zip(want_deg).enumerate() {
        assert!(
            (g.min - lo * DEG).abs() < 1e-12 && (g.max - hi * DEG).abs() < 1e-12,
            "joint {}: {g:?}",
            i + 1
        );
    }
}

#[test]
fn merlin_matches_table_2() {
    let m = merlin();
    assert_eq!(m.name, "merlin");
    assert_eq!(m.dof(), 6);
    assert_eq!(m.length_unit, LengthUnit::Inch);
    assert_eq!(m.angle_unit, AngleUnit::Degree);
    assert!((m.length_scale * IN - 1.0).abs() < 1e-15);
    assert_rows(
        m.chain.rows(),
        &[
            row(0.0, 0.0, 0.0, 0.0),
            row(-90.0, 0.0, 11.9, 0.0),
            row(0.0, 17.375, 0.0, -90.0),
            row(-90.0, 0.0, 17.25, 0.0),
            row(90.0, 0.0, 0.0, 0.0),
            row(-90.0, 0.0, 0.0, 0.0),
        ],
    );
    assert_limits(
        m.chain.limits(),
        &[
            (-147.0, 147.0),
            (-230.0, 56.0),
            (-230.0, 56.0),
            (-360.0, 360.0),
            (-90.0, 90.0),
            (-360.0, 360.0),
        ],
    );
    assert!(m.chain.as_six().is_some() && m.chain.as_seven().is_none());
    assert!(m.coupling.is_none());
    let f = &m.frames;
    assert!(f.mrf_in_wrist.is_some() && f.sensor_in_wrist.is_some());
    assert!(f.camera_in_wrist.is_some() && f.crf_in_world.is_some());
    assert!(f.grip_in_wrist.is_none());
    // CRF is the Merlin Base, which is the World origin: 0 coincides with CRF.
    let zero_in_crf = f.frame0_in_crf().unwrap();
    assert!(zero_in_crf.translation.vector.norm() < 1e-15 && zero_in_crf.rotation.angle() < 1e-15);
    let mrf = f.mrf_in_wrist.unwrap();
    assert!((mrf.translation.vector - Vector3::new(0.0, 0.0, 6.0 * IN)).norm() < 1e-15);
}

#[test]
fn freflex_matches_table_1() {
    let f = freflex();
    assert_eq!(f.name, "freflex");
    assert_eq!(f.dof(), 7);
    assert_rows(
        f.chain.rows(),
        &[
            row(0.0, 0.0, 0.0, 0.0),
            row(90.0, 0.0, 0.0, 0.0),
            row(-120.0, 0.0, 14.64, 0.0),
            row(120.0, 1.969, 0.625, 0.0),
            row(-70.0, -1.969, 11.77, 0.0),
            row(70.0, 0.0, 0.0, 90.0),
            row(90.0, 0.0, 0.0, 0.0),
        ],
    );
    assert_limits(
        f.chain.limits(),
        &[
            (-28.0, 18.0),
            (-52.0, 130.0),
            (-90.0, 90.0),
            (-166.0, -3.0),
            (-90.0, 90.0),
            (51.0, 128.0),
            (-52.0, 57.0),
        ],
    );
    assert!(f.frames.grip_in_wrist.is_some() && f.frames.mrf_in_wrist.is_none());
    assert!(f.frames.frame0_in_crf().is_none());
    let base = f.frames.base_in_world.translation.vector;
    assert!((base - Vector3::new(-120.0 * IN, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn freflex_coupling_is_invertible_and_not_identity() {
    let c = freflex().coupling.expect("freflex ships a coupling");
    assert!((c.joint_from_motor - Matrix7::identity()).amax() > 0.1);
    let prod = c.joint_from_motor * c.motor_from_joint;
    assert!((prod - Matrix7::identity()).amax() < 1e-12);
    // Power balance: τ_motorᵀ θ̇ = τ_jointᵀ q̇ for q̇ = C θ̇.
    let theta_dot = SMatrix::<f64, 7, 1>::from_fn(|i, _| 0.3 * i as f64 - 1.0);
    let tau_joint = SMatrix::<f64, 7, 1>::from_fn(|i, _| 1.0 + 0.7 * i as f64);
    let q_dot = c.joints_from_motors(&theta_dot);
    let p_joint = tau_joint.dot(&q_dot);
    let p_motor = c.motor_torques(&tau_joint).dot(&theta_dot);
    assert!((p_joint - p_motor).abs() < 1e-12);
    let back = c.motors_from_joints(&q_dot);
    assert!((back - theta_dot).amax() < 1e-12);
}

fn load_err(text: &str) -> ConfigError {
    ArmSpec::from_toml_str(text, "config/arms/test.toml").expect_err("must be rejected")
}

fn assert_names(e: &ConfigError, key: &str) {
    let shown = e.to_string();
    assert!(
        shown.starts_with("config/arms/test.toml: ") && e.key.contains(key),
        "error should name key `{key}`: {shown}"
    );
}

#[test]
fn unknown_key_is_named() {
    let text = MERLIN.replacen("theta_offset = -90", "theta_offset = -90\nthet = 1", 1);
    let e = load_err(&text);
    assert_names(&e, "joints[2]");
    assert!(e.message.contains("thet"), "{e}");
    let e = load_err(&format!("colour = \"red\"\n{MERLIN}"));
    assert!(e.message.contains("colour"), "{e}");
}

#[test]
fn wrong_type_is_named() {
    let text = MERLIN.replacen("alpha_prev = 90", "alpha_prev = \"ninety\"", 1);
    assert_names(&load_err(&text), "joints[4].alpha_prev");
    let text = MERLIN.replacen("d = \"d2\"", "d = true", 1);
    assert_names(&load_err(&text), "joints[1].d");
}

#[test]
fn wrong_counts_are_named() {
    let text = MERLIN.replacen("limits = [56, -230]", "limits = [56, -230, 3]", 1);
    let e = load_err(&text);
    assert_names(&e, "joints[1].limits");
    assert!(e.message.contains("expected 2 numbers"), "{e}");
    let text = MERLIN.replacen("xyz = [0, 0, 6.0]", "xyz = [0, 6.0]", 1);
    assert_names(&load_err(&text), "frames.mrf_in_wrist.xyz");
    // Drop the last joint: 5 joints.
    let cut = MERLIN.rfind("[[joints]]").unwrap();
    let rest = &MERLIN[cut..];
    let frames = rest.find("[frames]").unwrap();
    let text = format!("{}{}", &MERLIN[..cut], &rest[frames..]);
    let e = load_err(&text);
    assert_names(&e, "joints");
    assert!(e.message.contains("6 or 7"), "{e}");
}

#[test]
fn bad_unit_is_named() {
    let text = MERLIN.replacen("length_unit = \"in\"", "length_unit = \"ft\"", 1);
    assert_names(&load_err(&text), "length_unit");
    let text = MERLIN.replacen("angle_unit = \"deg\"", "angle_unit = \"grad\"", 1);
    assert_names(&load_err(&text), "angle_unit");
}

#[test]
fn units_convert_to_si() {
    let text = MERLIN
        .replacen("length_unit = \"in\"", "length_unit = \"mm\"", 1)
        .replacen("angle_unit = \"deg\"", "angle_unit = \"rad\"", 1);
    let m = ArmSpec::from_toml_str(&text, "x.toml").unwrap();
    assert!((m.chain.rows()[2].a_prev - 0.017375).abs() < 1e-15);
    assert!((m.chain.rows()[1].alpha_prev + 90.0).abs() < 1e-12);
    assert!((m.length_scale - 1000.0).abs() < 1e-9);
}

#[test]
fn unknown_length_name_and_equal_limits_and_nonfinite() {
    let text = MERLIN.replacen("d = \"d4\"", "d = \"d9\"", 1);
    let e = load_err(&text);
    assert_names(&e, "joints[3].d");
    assert!(e.message.contains("d9"), "{e}");
    let text = MERLIN.replacen("limits = [90, -90]", "limits = [90, 90]", 1);
    assert_names(&load_err(&text), "joints[4].limits");
    let text = MERLIN.replacen("a2 = 17.375", "a2 = nan", 1);
    assert_names(&load_err(&text), "lengths.a2");
}

#[test]
fn singular_coupling_is_rejected() {
    let text = FREFLEX.replacen(
        "[0.0, 0.0,   0.0,  0.0, 0.0, 0.5, -0.5]",
        "[0.0, 0.0,   0.0,  0.0, 0.0, 0.5,  0.5]",
        1,
    );
    assert_ne!(text, FREFLEX);
    let e = load_err(&text);
    assert_names(&e, "coupling.joint_from_motor");
    assert!(e.message.contains("invertible"), "{e}");
    let text = FREFLEX.replacen("[1.0, 0.0,   0.0,  0.0, 0.0, 0.0,  0.0],", "", 1);
    let e = load_err(&text);
    assert!(e.message.contains("expected 7 rows"), "{e}");
}

#[test]
fn syntax_error_names_file_and_line() {
    let e = load_err("name = \"x\"\nlength_unit = \n");
    assert!(e.to_string().starts_with("config/arms/test.toml: "), "{e}");
    assert_eq!(e.line, Some(2), "{e}");
}

#[test]
fn errors_carry_the_key_path_and_line() {
    let line_of =
        |text: &str, needle: &str| text[..text.find(needle).unwrap()].matches('\n').count() + 1;
    // A value the parser refuses (not finite) ...
    let text = MERLIN.replacen("alpha_prev = 90", "alpha_prev = nan", 1);
    let e = load_err(&text);
    assert_eq!(e.key, "joints[4].alpha_prev", "{e}");
    assert_eq!(e.line, Some(line_of(&text, "alpha_prev = nan")), "{e}");
    assert!(e.message.contains("finite"), "{e}");
    // ... a named length that is not finite ...
    let text = MERLIN.replacen(
        "a_prev = 0
d = 0
theta_offset = 0
limits = [147",
        "a_prev = inf
d = 0
theta_offset = 0
limits = [147",
        1,
    );
    assert_ne!(text, MERLIN);
    assert_eq!(load_err(&text).key, "joints[0].a_prev");
    // ... and a check made after parsing all point at the offending line.
    let text = MERLIN.replacen("limits = [90, -90]", "limits = [90, 90]", 1);
    let e = load_err(&text);
    assert_eq!(e.line, Some(line_of(&text, "limits = [90, 90]")), "{e}");
    assert!(
        e.to_string()
            .ends_with(&format!("(line {})", e.line.unwrap())),
        "{e}"
    );
}
