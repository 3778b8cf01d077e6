//! The schema: every table typed, unknown keys refused at every level, the
//! checks across keys and against the arm file, and the warnings. The master
//! site's tables are in `master`.

use std::path::{Path, PathBuf};

use reflex_config::{ClockMode, ConfigError};
use reflex_control::SlaveConfig;
use reflex_kinematics::ArmSpec;

use crate::{
    CommandScript, CommandSource, DEFAULT_FREFLEX_INITIAL_Q_DEG, DEFAULT_INITIAL_Q_DEG,
    EngageThresholds, FreflexWorldConfig, Scenario, SegmentCommand, WorldConfig,
};

mod faults;
mod master;
mod proptests;

const FILE: &str = "config/scenarios/s.toml";

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn merlin() -> ArmSpec {
    let path = repo("config/arms/merlin.toml");
    ArmSpec::from_toml_str(
        &std::fs::read_to_string(&path).unwrap(),
        "config/arms/merlin.toml",
    )
    .unwrap()
}

fn freflex() -> ArmSpec {
    let path = repo("config/arms/freflex.toml");
    ArmSpec::from_toml_str(
        &std::fs::read_to_string(&path).unwrap(),
        "config/arms/freflex.toml",
    )
    .unwrap()
}

fn parse(text: &str) -> Result<Scenario, ConfigError> {
    Scenario::from_toml_str(text, FILE)
}

fn refused(text: &str) -> ConfigError {
    match parse(text) {
        Ok(_) => panic!("must be refused:\n{text}"),
        Err(e) => e,
    }
}

/// `e` names the file, `key` and `line`, in that order on one line.
fn assert_at(e: &ConfigError, key: &str, line: usize) {
    assert_eq!(e.file, Path::new(FILE), "{e}");
    assert_eq!(e.key, key, "{e}");
    assert_eq!(e.line, Some(line), "{e}");
    let shown = e.to_string();
    assert!(shown.starts_with(&format!("{FILE}: {key}: ")), "{shown}");
    assert!(shown.ends_with(&format!("(line {line})")), "{shown}");
}

const SHIPPED_SAFETY: EngageThresholds = EngageThresholds {
    max_linear_rate: 0.005,
    max_angular_rate: 0.01,
};

const SCRIPT: &str = r#"duration_s = 5.0
clock = "lockstep"
[command]
source = "script"
[[command.segment]]
duration_s = 1.0
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[[command.segment]]
duration_s = 2.0
mode = "pose"
pose = { position_m = [0.8, 0.3, 0.35], euler_zyx_deg = [180.0, -60.0, 0.0] }
deadman = false
"#;

#[test]
fn every_shipped_scenario_is_valid_and_warns_of_nothing() {
    let arm = merlin();
    let master = freflex();
    let mut n = 0;
    for entry in std::fs::read_dir(repo("config/scenarios")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        n += 1;
        let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        s.check_arm(&arm).unwrap_or_else(|e| panic!("{e}"));
        s.check_master_arm(&master)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.clock, Some(ClockMode::Lockstep), "{}", path.display());
        assert!(s.duration_s.is_some_and(|d| d > 0.0));
        match s.command_source() {
            CommandSource::Script => {
                assert!(!s.script().unwrap().segments.is_empty());
                assert!(!s.control.slave.is_empty());
            }
            CommandSource::Master => {
                assert!(!s.operator().unwrap().segments.is_empty());
            }
        }
        assert_eq!(s.warnings(SHIPPED_SAFETY), vec![], "{}", path.display());
        assert_eq!(s.file(), path.as_path());
    }
    assert!(n >= 5, "only {n} scenarios found");
}

#[test]
fn a_minimal_scenario_gets_the_defaults() {
    let s = parse("").unwrap();
    assert_eq!(s.command_source(), CommandSource::Script);
    assert!(s.operator.is_none());
    assert_eq!(s.world.freflex, FreflexWorldConfig::default());
    let want = DEFAULT_FREFLEX_INITIAL_Q_DEG.map(f64::to_radians);
    assert_eq!(s.world.freflex.initial_q, want);
    assert_eq!(s.duration_s, None);
    assert_eq!(s.clock, None);
    assert_eq!(s.world, WorldConfig::default());
    let want = DEFAULT_INITIAL_Q_DEG.map(f64::to_radians);
    assert_eq!(s.world.merlin.initial_q_rad, want);
    assert!(s.command.is_none() && s.control.slave.is_empty());
    // The services that need a script say so by file and key.
    let e = s.script().unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("{FILE}: command: missing table [command]")
    );
}

#[test]
fn the_script_parses_in_file_order() {
    let s = parse(SCRIPT).unwrap();
    let script = s.script().unwrap();
    assert_eq!(script.segments.len(), 2);
    assert_eq!(script.segments[0].command, SegmentCommand::Rate([0.0; 6]));
    assert!(script.segments[0].deadman, "deadman defaults to held");
    assert!(!script.segments[1].deadman);
    let SegmentCommand::Pose(p) = script.segments[1].command else {
        panic!("pose segment expected");
    };
    assert!((p.translation.vector - nalgebra::Vector3::new(0.8, 0.3, 0.35)).norm() < 1e-15);
    assert!((script.duration_s() - 3.0).abs() < 1e-12);
    assert_eq!(
        CommandScript::from_scenario_str(SCRIPT, FILE).unwrap(),
        *script
    );
}

#[test]
fn misspelt_tables_and_keys_are_refused_at_every_level() {
    // The issue's three failures: each was found only after start, or never.
    assert_at(
        &refused(&SCRIPT.replace("[command]", "[commands]")),
        "commands",
        3,
    );
    let e = refused(&SCRIPT.replace("duration_s = 5.0", "duraton_s = 5.0"));
    assert_at(&e, "duraton_s", 1);
    assert!(e.message.contains("unknown field `duraton_s`"), "{e}");
    let e = refused("\n[world.merlin]\ninitial_q_deg = [0, -45, 30, 0, 45, 0]\nsubsteps = 2\n");
    assert_at(&e, "world.merlin.substeps", 4);
    let e = refused(
        "[[world.surfaces]]\nkind = \"plane\"\nnormal = [0, 0, 1]\ngap_m = 0.01\nstiffness_n_per_m = 1e4\n\
         [[world.surfaces]]\nkind = \"plane\"\nnormal = [0, 0, 1]\ngap_m = 0.02\nstifness_n_per_m = 1e4\n",
    );
    assert_at(&e, "world.surfaces[1].stifness_n_per_m", 10);
    // Deeper and elsewhere.
    assert_at(
        &refused("[world.merlin.servo]\nperiod = 500\n"),
        "world.merlin.servo.period",
        2,
    );
    assert_at(
        &refused("[world.jr3.payload]\nmass = 1\n"),
        "world.jr3.payload.mass",
        2,
    );
    assert_at(
        &refused("[[world.faults]]\nat_s = 1.0\nkind = \"estop\"\nwhen = 2\n"),
        "world.faults[0].when",
        4,
    );
    assert_at(
        &refused(&SCRIPT.replace("deadman = false", "deadmen = false")),
        "command.segment[1].deadmen",
        13,
    );
    assert_at(
        &refused(&SCRIPT.replace("euler_zyx_deg", "euler_deg")),
        "command.segment[1].pose.euler_deg",
        12,
    );
    assert_at(
        &refused("[control.slave]\nk_rat = [1]\n"),
        "control.slave.k_rat",
        2,
    );
    assert_at(&refused("[control.master]\nk = 1\n"), "control.master.k", 2);
    assert_at(
        &refused("[control.slave.solver]\nlambda = 1\n"),
        "control.slave.solver.lambda",
        2,
    );
    // The master site's tables refuse unknown keys too.
    assert_at(&refused("[operator]\nname = \"a\"\n"), "operator.name", 2);
    assert_at(
        &refused("[world.freflex]\ninitial_q = [0, 0, 0, 0, 0, 0, 0]\n"),
        "world.freflex.initial_q",
        2,
    );
    assert_at(
        &refused(&master::TELEOP.replace("grasp = true", "grip = true")),
        "operator.segment[0].grip",
        10,
    );
}

#[test]
fn wrong_types_and_non_finite_values_are_refused_by_key() {
    assert_at(&refused("duration_s = \"long\"\n"), "duration_s", 1);
    assert_at(&refused("clock = \"wall\"\n"), "clock", 1);
    assert_at(&refused("duration_s = nan\n"), "duration_s", 1);
    assert_at(
        &refused(&SCRIPT.replace("twist = [0.0, 0.0, 0.0,", "twist = [0.0, 0.0, inf,")),
        "command.segment[0].twist[2]",
        8,
    );
    let e = refused(&SCRIPT.replace("twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "twist = [0.0]"));
    assert_at(&e, "command.segment[0].twist", 8);
    assert_eq!(e.message, "expected an array of 6 numbers");
    assert_at(
        &refused(&SCRIPT.replace("mode = \"rate\"", "mode = 1")),
        "command.segment[0].mode",
        7,
    );
    assert_at(
        &refused("[world.merlin]\ninitial_q_deg = [0, -45, 30, 0, nan, 0]\n"),
        "world.merlin.initial_q_deg[4]",
        2,
    );
    assert_at(&refused("[world]\nseed = -1\n"), "world.seed", 2);
    assert_at(&refused("[world]\nseed = 1.5\n"), "world.seed", 2);
    assert_at(
        &refused("[world.jr3]\nnoise_sigma = [0, 0, -1, 0, 0, 0]\n"),
        "world.jr3.noise_sigma[2]",
        2,
    );
    assert_at(
        &refused("[control.slave]\nwrench_cmd = [0, 0, nan, 0, 0, 0]\n"),
        "control.slave.wrench_cmd[2]",
        2,
    );
    let e = refused("[control.slave]\nk_force = [0, 0, -1, 0, 0, 0]\n");
    assert_at(&e, "control.slave.k_force[2]", 2);
    assert!(e.message.contains("gain >= 0"), "{e}");
    assert_at(&refused("world = 3\n"), "world", 1);
    assert_at(
        &refused("[command]\nsource = \"script\"\nsegment = 1\n"),
        "command.segment",
        3,
    );
}

#[test]
fn segments_need_their_own_command_and_at_least_one_segment() {
    let e = refused(&SCRIPT.replace(
        "pose = { position_m = [0.8, 0.3, 0.35], euler_zyx_deg = [180.0, -60.0, 0.0] }\n",
        "",
    ));
    assert_at(&e, "command.segment[1].pose", 9);
    assert!(e.message.starts_with("missing table"), "{e}");
    let e = refused(&SCRIPT.replace("mode = \"pose\"", "mode = \"rate\""));
    assert_at(&e, "command.segment[1].pose", 12);
    assert!(
        e.message.contains("only allowed with mode = \"pose\""),
        "{e}"
    );
    let e = refused(&SCRIPT.replace(
        "mode = \"pose\"",
        "mode = \"pose\"\ntwist = [0, 0, 0, 0, 0, 0]",
    ));
    assert_at(&e, "command.segment[1].twist", 12);
    let e = refused(&SCRIPT.replace(
        "mode = \"rate\"\ntwist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
        "mode = \"rate\"\n",
    ));
    assert_at(&e, "command.segment[0].twist", 5);
    assert_at(
        &refused("[command]\nsource = \"script\"\nsegment = []\n"),
        "command.segment",
        3,
    );
    let e = refused("[command]\nsource = \"script\"\n");
    assert_at(&e, "command.segment", 1);
    assert!(e.message.contains("at least one"), "{e}");
    let e = refused("[command]\nsource = \"chair\"\n");
    assert_at(&e, "command.source", 2);
    assert_eq!(
        e.message,
        "expected \"script\" or \"master\", got \"chair\""
    );
    assert_at(
        &refused(&SCRIPT.replace("duration_s = 1.0", "duration_s = 0")),
        "command.segment[0].duration_s",
        6,
    );
}

#[test]
fn surfaces_need_a_sound_geometry() {
    let plane = |extra: &str| {
        format!("[[world.surfaces]]\nkind = \"plane\"\nstiffness_n_per_m = 1e4\n{extra}\n")
    };
    let e = refused(&plane("normal = [0, 0, 0]\ngap_m = 0.01"));
    assert_at(&e, "world.surfaces[0].normal", 4);
    // Finite components whose length is not.
    assert_at(
        &refused(&plane("normal = [1e200, 1e200, 0]\ngap_m = 0.01")),
        "world.surfaces[0].normal",
        4,
    );
    assert_at(
        &refused(&plane("normal = [0, 0, 1]")),
        "world.surfaces[0].gap_m",
        1,
    );
    assert_at(
        &refused(&plane(
            "normal = [0, 0, 1]\ngap_m = 0.01\npoint_m = [0, 0, 0]",
        )),
        "world.surfaces[0].point_m",
        6,
    );
    assert_at(
        &refused(&plane(
            "normal = [0, 0, 1]\ngap_m = 0.01\ncentre_m = [0, 0, 0]",
        )),
        "world.surfaces[0].centre_m",
        6,
    );
    assert_at(
        &refused(&plane("gap_m = 0.01")),
        "world.surfaces[0].normal",
        1,
    );
    let cube = |extra: &str| {
        format!(
            "[[world.surfaces]]\nkind = \"box\"\ncentre_m = [0.5, 0, 0]\nstiffness_n_per_m = 1e4\n{extra}\n"
        )
    };
    assert_at(
        &refused(&cube("half_extents_m = [0.1, 0, 0.1]")),
        "world.surfaces[0].half_extents_m[1]",
        5,
    );
    assert_at(&refused(&cube("")), "world.surfaces[0].half_extents_m", 1);
    assert_at(
        &refused(&cube("half_extents_m = [0.1, 0.1, 0.1]\ngap_m = 0.0")),
        "world.surfaces[0].gap_m",
        6,
    );
    assert_at(
        &refused(&plane("normal = [0, 0, 1]\ngap_m = 0.01\nfriction = -0.5")),
        "world.surfaces[0].friction",
        6,
    );
    let s = parse(&cube(
        "half_extents_m = [0.1, 0.2, 0.3]\neuler_zyx_deg = [90, 0, 0]",
    ))
    .unwrap();
    assert_eq!(s.world.surfaces.len(), 1);
}

#[test]
fn ranges_of_the_sim_are_checked_by_key() {
    assert_at(
        &refused("[world.merlin.servo]\nperiod_us = 10\n"),
        "world.merlin.servo.period_us",
        2,
    );
    assert_at(
        &refused("[world.merlin]\nphysics_substeps = 0\n"),
        "world.merlin.physics_substeps",
        2,
    );
    assert_at(
        &refused("[world.merlin.servo]\ncounts_per_rev = [4096, 4096, 0, 4096, 4096, 4096]\n"),
        "world.merlin.servo.counts_per_rev[2]",
        2,
    );
}

#[test]
fn the_start_pose_must_lie_inside_the_arms_joint_limits() {
    let s = parse("\n[world.merlin]\ninitial_q_deg = [0, -45, 30, 0, 95, 0]\n").unwrap();
    let e = s.check_arm(&merlin()).unwrap_err();
    assert_at(&e, "world.merlin.initial_q_deg[4]", 3);
    assert!(e.message.contains("θ5"), "{e}");
    assert!(e.message.contains("config/arms/merlin.toml"), "{e}");
    parse("").unwrap().check_arm(&merlin()).unwrap();
}

#[test]
fn control_overrides_apply_over_control_toml_and_name_the_scenario() {
    let control = repo("config/control.toml");
    let base = SlaveConfig::load(&control).unwrap();
    let s = parse("[control.slave]\nk_force = [0.001, 0, 0, 0, 0, 0]\n[control.slave.solver]\ncond_threshold = 80\n").unwrap();
    let c = s.slave_config(&base).unwrap();
    assert_eq!(c.k_force[0], 0.001);
    assert_eq!(c.solver.cond_threshold, 80.0);
    assert_eq!(c.k_rate, base.k_rate);
    // A value valid alone, invalid for the solver: the scenario's key and line.
    let s = parse("[control.slave]\n\n[control.slave.solver]\ncond_threshold = 0.5\n").unwrap();
    let e = s.slave_config(&base).unwrap_err();
    assert_at(&e, "control.slave.solver.cond_threshold", 4);
    assert_eq!(parse("").unwrap().slave_config(&base).unwrap(), base);
}

#[test]
fn master_overrides_apply_over_control_toml_and_name_the_scenario() {
    let control = repo("config/control.toml");
    let base = reflex_control::MasterConfig::load(&control).unwrap();
    let s = parse("[control.master]\nmode = \"pose\"\nforce_scale = 0.25\n").unwrap();
    let c = s.master_config(&base).unwrap();
    assert_eq!(c.mode, reflex_control::MasterMode::Pose);
    assert_eq!(c.force_scale, 0.25);
    assert_eq!(c.moment_scale, base.moment_scale);
    let e = parse("[control.master]\n\nrate_scale = [1, 1, 1, 1, -1, 1]\n").unwrap_err();
    assert_at(&e, "control.master.rate_scale[4]", 3);
    assert_eq!(parse("").unwrap().master_config(&base).unwrap(), base);
}

#[test]
fn a_script_that_cannot_engage_is_a_warning() {
    let fast = "[command]\nsource = \"script\"\n\
        [[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0.01, 0, 0, 0, 0, 0]\n\
        [[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0.02, 0, 0, 0, 0, 0]\n\
        [[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0, 0, 0, 0, 0, 0]\ndeadman = false\n\
        [[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0, 0, 0, 0, 0, 0.5]\n";
    let w = parse(fast).unwrap().warnings(SHIPPED_SAFETY);
    // Segment 1 is entered with the deadman still held: only 0 and 3 are presses.
    let keys: Vec<&str> = w.iter().map(|w| w.key.as_str()).collect();
    assert_eq!(
        keys,
        ["command.segment[0].twist", "command.segment[3].twist"]
    );
    assert_eq!(w[0].line, Some(6));
    assert!(w[0].message.contains("will not engage"), "{}", w[0]);
    assert!(
        w[1].to_string()
            .starts_with(&format!("{FILE}: command.segment[3].twist: ")),
        "{}",
        w[1]
    );
    // Within the thresholds: nothing to say.
    let slow = fast
        .replace("[0.01, 0, 0,", "[0.004, 0, 0,")
        .replace("0, 0, 0.5]", "0, 0, 0.005]");
    assert!(parse(&slow).unwrap().warnings(SHIPPED_SAFETY).is_empty());
    // Looser thresholds (the caller's [safety]) silence it too.
    let loose = EngageThresholds {
        max_linear_rate: 0.05,
        max_angular_rate: 1.0,
    };
    assert!(parse(fast).unwrap().warnings(loose).is_empty());
    // A script longer than the run.
    let w = parse(&format!("duration_s = 3.0\n{}", slow))
        .unwrap()
        .warnings(SHIPPED_SAFETY);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].key, "command.segment");
    assert!(w[0].message.contains("never played"), "{}", w[0]);
}
