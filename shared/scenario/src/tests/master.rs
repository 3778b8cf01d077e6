//! The master site's tables: `[command] source = "master"`, `[operator]`,
//! `[world.freflex]`, and their checks and warnings.

use super::*;

pub(super) const TELEOP: &str = r#"duration_s = 6.0
clock = "lockstep"
[command]
source = "master"
[operator]
hand_stiffness_n_per_m = 500.0
[[operator.segment]]
duration_s = 2.0
hand_offset_m = [0.0, 0.0, -0.04]
grasp = true
deadman = true
[[operator.segment]]
duration_s = 1.0
grasp = false
deadman = false
reflect = false
[world.freflex]
initial_q_deg = [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]
"#;

#[test]
fn the_master_source_reads_the_operator_and_has_no_script() {
    let s = parse(TELEOP).unwrap();
    assert_eq!(s.command_source(), CommandSource::Master);
    assert!(s.command.is_none());
    let op = s.operator().unwrap();
    assert_eq!(op.hand_stiffness_n_per_m, 500.0);
    // The other impedances take their defaults.
    assert_eq!(op.hand_damping_ns_per_m, 25.0);
    assert_eq!(op.hand_rot_stiffness_nm_per_rad, 8.0);
    assert_eq!(op.hand_rot_damping_nms_per_rad, 0.3);
    assert_eq!(op.segments.len(), 2);
    let [a, b] = [op.segments[0], op.segments[1]];
    assert_eq!(a.hand_offset_m, [0.0, 0.0, -0.04]);
    assert!(a.grasp && a.deadman && !a.index && a.reflect);
    // Without an offset the hand holds the previous segment's target.
    assert_eq!(b.hand_offset_m, [0.0, 0.0, -0.04]);
    assert!(!b.grasp && !b.deadman && !b.index && !b.reflect);
    assert!((op.duration_s() - 3.0).abs() < 1e-12);
    let want = DEFAULT_FREFLEX_INITIAL_Q_DEG.map(f64::to_radians);
    for (got, want) in s.world.freflex.initial_q.iter().zip(want) {
        assert!((got - want).abs() < 1e-15);
    }
    // The services that need a script are told why there is none.
    let e = s.script().unwrap_err();
    assert_at(&e, "command.source", 4);
    assert!(e.message.contains("no script"), "{e}");
    assert!(CommandScript::from_scenario_str(TELEOP, FILE).is_err());
    assert!(s.warnings(SHIPPED_SAFETY).is_empty());
    // A script scenario has no operator to give.
    let e = parse(SCRIPT).unwrap().operator().unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("{FILE}: operator: missing table [operator]")
    );
}

#[test]
fn the_master_source_needs_an_operator_and_no_segments() {
    let e = refused("[command]\nsource = \"master\"\n");
    assert_at(&e, "command.source", 2);
    assert!(e.message.contains("needs an [operator]"), "{e}");
    let e = refused(&TELEOP.replace(
        "source = \"master\"\n",
        "source = \"master\"\n[[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0, 0, 0, 0, 0, 0]\n",
    ));
    assert_at(&e, "command.segment", 5);
    assert!(
        e.message.contains("not allowed with source = \"master\""),
        "{e}"
    );
}

#[test]
fn operator_values_are_checked_by_key() {
    let e = refused("[command]\nsource = \"master\"\n[operator]\n");
    assert_at(&e, "operator.segment", 3);
    assert!(
        e.message.contains("at least one [[operator.segment]]"),
        "{e}"
    );
    let e = refused(&TELEOP.replace(
        "hand_stiffness_n_per_m = 500.0",
        "hand_stiffness_n_per_m = -1",
    ));
    assert_at(&e, "operator.hand_stiffness_n_per_m", 6);
    assert!(e.message.contains("positive"), "{e}");
    let e = refused(&TELEOP.replace(
        "hand_stiffness_n_per_m = 500.0",
        "hand_rot_damping_nms_per_rad = 0.0",
    ));
    assert_at(&e, "operator.hand_rot_damping_nms_per_rad", 6);
    for (bad, n) in [("[0.0, -0.04]", 2), ("[0.0, 0.0, -0.04, 0.0]", 4)] {
        let e = refused(&TELEOP.replace("[0.0, 0.0, -0.04]", bad));
        assert_at(&e, "operator.segment[0].hand_offset_m", 9);
        assert_eq!(
            e.message,
            format!("expected an array of 3 numbers (x, y, z in m), got {n}")
        );
    }
    assert_at(
        &refused(&TELEOP.replace("[0.0, 0.0, -0.04]", "[0.0, nan, -0.04]")),
        "operator.segment[0].hand_offset_m[1]",
        9,
    );
    assert_at(
        &refused(&TELEOP.replace("duration_s = 1.0", "duration_s = 0.0")),
        "operator.segment[1].duration_s",
        13,
    );
    assert_at(
        &refused(&TELEOP.replace("grasp = false", "grasp = 0")),
        "operator.segment[1].grasp",
        14,
    );
}

#[test]
fn the_freflex_start_pose_has_seven_angles_inside_the_limits() {
    let q = "[-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]";
    for (bad, n) in [
        ("[-5.0, 40.0, 10.0, -90.0, 10.0, 100.0]", 6),
        ("[-5, 40, 10, -90, 10, 100, 0, 0]", 8),
    ] {
        let e = refused(&TELEOP.replace(q, bad));
        assert_at(&e, "world.freflex.initial_q_deg", 18);
        assert!(e.message.contains("array of 7 angles"), "{e}");
        assert!(e.message.ends_with(&format!("got {n}")), "{e}");
    }
    assert_at(
        &refused(&TELEOP.replace(q, "[-5.0, 40.0, inf, -90.0, 10.0, 100.0, 0.0]")),
        "world.freflex.initial_q_deg[2]",
        18,
    );
    let s = parse(&TELEOP.replace(q, "[-5.0, 40.0, 10.0, -90.0, 10.0, 30.0, 0.0]")).unwrap();
    let e = s.check_master_arm(&freflex()).unwrap_err();
    assert_at(&e, "world.freflex.initial_q_deg[5]", 18);
    assert!(e.message.contains("θ6 = 30.000°"), "{e}");
    assert!(e.message.contains("config/arms/freflex.toml"), "{e}");
    parse(TELEOP).unwrap().check_master_arm(&freflex()).unwrap();
    // The default pose is inside the limits too.
    parse("").unwrap().check_master_arm(&freflex()).unwrap();
    // The Merlin's file is not a master arm.
    let e = parse(TELEOP)
        .unwrap()
        .check_master_arm(&merlin())
        .unwrap_err();
    assert_eq!(e.key, "joints");
    assert!(e.message.contains("7-joint arm, this one has 6"), "{e}");
    // The sim's own keys.
    let s = parse("[world.freflex]\namplifier_watchdog_s = 0.05\npot_bits = 12\n").unwrap();
    assert_eq!(s.world.freflex.amplifier_watchdog_s, 0.05);
    assert!((s.world.freflex.pot_step_rad() - 340f64.to_radians() / 4096.0).abs() < 1e-15);
    assert_at(
        &refused("[world.freflex]\npot_bits = 4\n"),
        "world.freflex.pot_bits",
        2,
    );
    assert_at(
        &refused("[world.freflex]\namplifier_watchdog_s = 0\n"),
        "world.freflex.amplifier_watchdog_s",
        2,
    );
}

#[test]
fn an_unused_or_too_long_operator_is_a_warning() {
    let op = "[operator]\n[[operator.segment]]\nduration_s = 4.0\n";
    let w = parse(&format!("{SCRIPT}{op}"))
        .unwrap()
        .warnings(SHIPPED_SAFETY);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].key, "operator");
    assert_eq!(w[0].line, Some(14));
    assert!(w[0].message.contains("unused"), "{}", w[0]);
    let long = TELEOP.replace("duration_s = 6.0", "duration_s = 2.5");
    let w = parse(&long).unwrap().warnings(SHIPPED_SAFETY);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].key, "operator.segment");
    assert!(w[0].message.contains("never played"), "{}", w[0]);
}
