//! The scenario's `[world]` table: the issue's keys, the additions with
//! their defaults, and errors that name the file and the key.

#![allow(clippy::needless_range_loop)]

use crate::common;

use reflex_config::ConfigError;
use reflex_sim::{PlanePlacement, SlaveWorld, SurfaceShape, WorldConfig};

const ISSUE_EXAMPLE: &str = r#"
duration_s = 10.0
clock = "lockstep"                       # or "realtime"
[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
[[world.surfaces]]
kind = "plane"
normal = [0.0, 0.0, 1.0]                 # in CRF, pointing out of the surface
gap_m = 0.02                             # placed this far from the MRF start, against the normal (or point_m = [x, y, z] in CRF)
stiffness_n_per_m = 20000.0
damping_ns_per_m = 50.0
friction = 0.0
[command]
source = "script"
[[command.segment]]
duration_s = 10.0
mode = "rate"                            # or "pose"
twist = [0.0, 0.0, -0.01, 0.0, 0.0, 0.0] # m/s and rad/s in CRF (pose mode: pose = {...})
deadman = true
[control.slave]                          # overrides config/control.toml; diagonals, CRF axes
k_rate  = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
k_force = [0.0005, 0.0005, 0.0005, 0.02, 0.02, 0.02]   # (m/s)/N, (rad/s)/(N·m)
k_pose  = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
wrench_cmd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]            # F_C
"#;

fn parse_err(text: &str) -> ConfigError {
    WorldConfig::from_scenario_str(text, "config/scenarios/bad.toml").expect_err("must be refused")
}

fn assert_key(e: &ConfigError, key: &str) {
    let shown = e.to_string();
    assert!(shown.starts_with("config/scenarios/bad.toml: "), "{shown}");
    assert!(e.key.contains(key), "error should name `{key}`: {shown}");
}

#[test]
fn the_issue_example_parses_and_other_tables_are_left_alone() {
    let w = WorldConfig::from_scenario_str(ISSUE_EXAMPLE, "x.toml").unwrap();
    let deg = std::f64::consts::PI / 180.0;
    let want = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];
    for j in 0..6 {
        assert!((w.merlin.initial_q_rad[j] - want[j] * deg).abs() < 1e-15);
    }
    assert_eq!(w.surfaces.len(), 1);
    let s = w.surfaces[0];
    assert_eq!(
        s.shape,
        SurfaceShape::Plane {
            normal: [0.0, 0.0, 1.0],
            placement: PlanePlacement::Gap(0.02)
        }
    );
    assert_eq!(
        (s.stiffness_n_per_m, s.damping_ns_per_m, s.friction),
        (20000.0, 50.0, 0.0)
    );
    // Defaults of the additions.
    assert_eq!(w.seed, 0);
    assert_eq!(w.merlin.physics_substeps, 4);
    assert_eq!(w.merlin.servo.period_us, 1000);
    assert_eq!(w.jr3.noise_sigma, [0.0; 6]);
    assert_eq!(w.jr3.payload.mass_kg, 0.0);
    // And it builds a world whose plane is 2 cm below the MRF start.
    let world = SlaveWorld::new(
        &w,
        &common::merlin(),
        common::calibration(),
        115_200,
        "x.toml",
    )
    .unwrap();
    assert!(!world.last_contact().in_contact());
}

#[test]
fn the_additions_parse() {
    let text = r#"
[world]
seed = 42
[world.merlin]
initial_q_deg = [1.0, -40.0, 20.0, 0.0, 30.0, 0.0]
physics_substeps = 8
[world.merlin.joints]
inertia_kg_m2 = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
coulomb_smoothing_rad_s = 0.02
[world.merlin.servo]
period_us = 500
bandwidth_rad_s = 80.0
kd_nms_per_rad = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
max_target_step_deg = 1.5
counts_per_rev = [4096, 4096, 4096, 4096, 4096, 4096]
[[world.surfaces]]
kind = "box"
centre_m = [0.5, 0.0, 0.2]
half_extents_m = [0.1, 0.2, 0.05]
euler_zyx_deg = [0.0, 0.0, 45.0]
stiffness_n_per_m = 1e5
friction = 0.3
friction_velocity_m_s = 0.005
[[world.surfaces]]
kind = "plane"
normal = [0.0, 0.0, 2.0]
point_m = [0.0, 0.0, -0.1]
stiffness_n_per_m = 5e3
[world.jr3]
noise_sigma = [0.1, 0.1, 0.2, 0.01, 0.01, 0.01]
[world.jr3.payload]
mass_kg = 0.8
com_m = [0.0, 0.0, 0.04]
"#;
    let w = WorldConfig::from_scenario_str(text, "x.toml").unwrap();
    assert_eq!(w.seed, 42);
    assert_eq!(w.merlin.physics_substeps, 8);
    assert_eq!(w.merlin.servo.period_us, 500);
    // Kp derived from inertia and bandwidth; Kd as given.
    assert!((w.merlin.servo.kp_nm_per_rad[0] - 6400.0).abs() < 1e-9);
    assert_eq!(
        w.merlin.servo.kd_nms_per_rad,
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    );
    assert!((w.merlin.servo.max_target_step_rad - 1.5f64.to_radians()).abs() < 1e-15);
    assert_eq!(w.merlin.servo.scale.counts_per_rev(), [4096; 6]);
    match w.surfaces[0].shape {
        SurfaceShape::Box {
            centre_m,
            half_extents_m,
            euler_zyx_rad,
        } => {
            assert_eq!(centre_m, [0.5, 0.0, 0.2]);
            assert_eq!(half_extents_m, [0.1, 0.2, 0.05]);
            assert!((euler_zyx_rad[2] - 45f64.to_radians()).abs() < 1e-15);
        }
        other => panic!("{other:?}"),
    }
    // The normal is normalised.
    match w.surfaces[1].shape {
        SurfaceShape::Plane { normal, placement } => {
            assert_eq!(normal, [0.0, 0.0, 1.0]);
            assert_eq!(placement, PlanePlacement::Point([0.0, 0.0, -0.1]));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(w.jr3.payload.mass_kg, 0.8);
    // No [world] at all: defaults.
    let d = WorldConfig::from_scenario_str("duration_s = 1.0\n", "x.toml").unwrap();
    assert_eq!(d, WorldConfig::default());
}

#[test]
fn unknown_keys_are_named() {
    let e = parse_err(&ISSUE_EXAMPLE.replace("damping_ns_per_m", "dampin_ns_per_m"));
    assert_key(&e, "world.surfaces[0]");
    assert!(e.message.contains("dampin_ns_per_m"), "{e}");
    let e = parse_err("[world.merlin]\ninitial_q = [0, 0, 0, 0, 0, 0]\n");
    assert_key(&e, "world.merlin");
    assert!(e.message.contains("initial_q"), "{e}");
    let e = parse_err("[world]\ncolour = 1\n");
    assert!(e.message.contains("colour"), "{e}");
}

#[test]
fn wrong_types_and_lengths_are_named() {
    let e = parse_err(
        &ISSUE_EXAMPLE.replace("[0.0, -45.0, 30.0, 0.0, 45.0, 0.0]", "[0.0, -45.0, 30.0]"),
    );
    assert_key(&e, "world.merlin.initial_q_deg");
    let e = parse_err(&ISSUE_EXAMPLE.replace(
        "stiffness_n_per_m = 20000.0",
        "stiffness_n_per_m = \"stiff\"",
    ));
    assert_key(&e, "world.surfaces[0].stiffness_n_per_m");
    assert!(e.to_string().contains("(line "), "{e}");
    let e = parse_err(&ISSUE_EXAMPLE.replace("kind = \"plane\"", "kind = \"sphere\""));
    assert_key(&e, "world.surfaces[0].kind");
    // A syntax error is about the whole file: no key, but its line.
    let e = parse_err("world = [\n");
    assert_eq!((e.key.as_str(), e.line), ("", Some(1)), "{e}");
}

#[test]
fn bad_values_are_named() {
    let e = parse_err(
        &ISSUE_EXAMPLE.replace("stiffness_n_per_m = 20000.0", "stiffness_n_per_m = -1.0"),
    );
    assert_key(&e, "world.surfaces[0].stiffness_n_per_m");
    let e = parse_err(&ISSUE_EXAMPLE.replace("friction = 0.0", "friction = -0.1"));
    assert_key(&e, "world.surfaces[0].friction");
    let e =
        parse_err(&ISSUE_EXAMPLE.replace("normal = [0.0, 0.0, 1.0]", "normal = [0.0, 0.0, 0.0]"));
    assert_key(&e, "world.surfaces[0].normal");
    let e = parse_err(&ISSUE_EXAMPLE.replace("gap_m = 0.02", "gap_m = 0.02\npoint_m = [0, 0, 0]"));
    assert_key(&e, "world.surfaces[0].point_m");
    let e = parse_err(&ISSUE_EXAMPLE.replace("gap_m = 0.02", ""));
    assert_key(&e, "world.surfaces[0].gap_m");
    let e = parse_err(
        "[[world.surfaces]]\nkind = \"box\"\ncentre_m = [0, 0, 0]\nstiffness_n_per_m = 1e4\n",
    );
    assert_key(&e, "world.surfaces[0].half_extents_m");
    let e = parse_err(
        "[[world.surfaces]]\nkind = \"box\"\ncentre_m = [0, 0, 0]\nhalf_extents_m = [1, 1, 1]\nnormal = [0, 0, 1]\nstiffness_n_per_m = 1e4\n",
    );
    assert_key(&e, "world.surfaces[0].normal");
    let e = parse_err("[world.merlin.servo]\ncounts_per_rev = [0, 1, 1, 1, 1, 1]\n");
    assert_key(&e, "world.merlin.servo.counts_per_rev[0]");
    let e = parse_err("[world.merlin.joints]\ninertia_kg_m2 = [1, 1, 0, 1, 1, 1]\n");
    assert_key(&e, "world.merlin.joints.inertia_kg_m2[2]");
    let e = parse_err("[world.jr3.payload]\nmass_kg = -2\n");
    assert_key(&e, "world.jr3.payload.mass_kg");
}

#[test]
fn a_start_pose_outside_the_joint_limits_is_refused_by_name() {
    let w = WorldConfig::from_scenario_str(
        "[world.merlin]\ninitial_q_deg = [0, -45, 30, 0, 95, 0]\n",
        "s.toml",
    )
    .unwrap();
    let e = SlaveWorld::new(
        &w,
        &common::merlin(),
        common::calibration(),
        115_200,
        "s.toml",
    )
    .unwrap_err();
    assert_eq!(e.key, "world.merlin.initial_q_deg[4]");
    assert!(e.to_string().starts_with("s.toml: "), "{e}");
    assert!(e.message.contains("θ5"), "{e}");
}
