//! The `[command]` parser and the pure playback.

use nalgebra::Vector3;
use reflex_kinematics::rotation_from_euler_zyx;
use reflex_msgs::{TeleopCommand, TeleopMode};
use reflex_script::{CommandScript, ScriptPlayer, SegmentCommand};

const ORIGIN: &str = "config/scenarios/x.toml";

fn parse(text: &str) -> Result<CommandScript, String> {
    CommandScript::from_scenario_str(text, ORIGIN).map_err(|e| e.to_string())
}

const THREE: &str = r#"
duration_s = 4.0
[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
[command]
source = "script"
[[command.segment]]
duration_s = 2.0
mode = "rate"
twist = [0.0, 0.0, -0.01, 0.0, 0.0, 0.1]
deadman = true
[[command.segment]]
duration_s = 0.5
mode = "pose"
pose = { position_m = [0.8, 0.3, 0.35], euler_zyx_deg = [180.0, -60.0, 10.0] }
[[command.segment]]
duration_s = 1.0
mode = "rate"
twist = [0.01, 0, 0, 0, 0, 0]
deadman = false
[control.slave]
k_rate = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
"#;

#[test]
fn parses_segments_and_ignores_other_tables() {
    let s = parse(THREE).unwrap();
    assert_eq!(s.segments.len(), 3);
    assert_eq!(
        s.segments[0].command,
        SegmentCommand::Rate([0.0, 0.0, -0.01, 0.0, 0.0, 0.1])
    );
    assert!(s.segments[1].deadman, "deadman defaults to held");
    assert!(!s.segments[2].deadman);
    assert_eq!(
        s.segments[2].command,
        SegmentCommand::Rate([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    );
    assert!((s.duration_s() - 3.5).abs() < 1e-12);
}

#[test]
fn segment_boundaries_fall_on_the_right_ticks() {
    let p = ScriptPlayer::new(parse(THREE).unwrap());
    let at = |tick, period| p.command_at(tick, period);
    // 1 kHz: segment 0 is ticks 0..2000, segment 1 2000..2500, segment 2 2500..3500.
    let ms = 1_000_000;
    assert_eq!(at(0, ms).segment, Some(0));
    assert_eq!(at(1999, ms).segment, Some(0));
    assert_eq!(at(2000, ms).segment, Some(1));
    assert_eq!(at(2499, ms).segment, Some(1));
    assert_eq!(at(2500, ms).segment, Some(2));
    assert_eq!(at(3499, ms).segment, Some(2));
    assert_eq!(at(3500, ms).segment, None);
    // 250 Hz ticks of a 1 kHz base are still 1 ms apart; with 4 ms ticks
    // the boundaries are at 500 and 625.
    assert_eq!(at(499, 4 * ms).segment, Some(0));
    assert_eq!(at(500, 4 * ms).segment, Some(1));
    assert_eq!(at(624, 4 * ms).segment, Some(1));
    assert_eq!(at(625, 4 * ms).segment, Some(2));
    assert_eq!(at(875, 4 * ms).segment, None);

    let c = at(1999, ms);
    assert_eq!(c.mode, TeleopMode::Rate);
    assert_eq!(c.twist, [0.0, 0.0, -0.01, 0.0, 0.0, 0.1]);
    assert!(c.deadman && c.valid);
}

#[test]
fn released_deadman_and_the_end_give_zero_invalid_commands() {
    let p = ScriptPlayer::new(parse(THREE).unwrap());
    let ms = 1_000_000;
    for tick in [2500, 3000, 3499, 3500, 10_000, u64::MAX] {
        let c = p.command_at(tick, ms);
        assert!(!c.deadman, "tick {tick}");
        assert!(!c.valid, "tick {tick}");
        assert_eq!(c.twist, [0.0; 6], "tick {tick}");
    }
    let mut msg = TeleopCommand::default();
    p.command_at(5000, ms).fill(&mut msg);
    assert_eq!(msg.mode(), Some(TeleopMode::Rate));
    assert!(!msg.valid && !msg.deadman);
    assert_eq!(msg.twist.to_array(), [0.0; 6]);
}

#[test]
fn pose_segments_carry_the_target_pose() {
    let p = ScriptPlayer::new(parse(THREE).unwrap());
    let c = p.command_at(2100, 1_000_000);
    assert_eq!(c.mode, TeleopMode::Pose);
    assert!(c.valid && c.deadman);
    assert_eq!(c.twist, [0.0; 6]);
    assert_eq!(c.pose.position, [0.8, 0.3, 0.35]);
    let [x, y, z, w] = c.pose.orientation;
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let want = rotation_from_euler_zyx(&Vector3::new(180.0, -60.0, 10.0).map(f64::to_radians));
    assert!(
        (q.to_rotation_matrix().matrix() - want.matrix())
            .abs()
            .max()
            < 1e-12
    );
    let mut msg = TeleopCommand::default();
    c.fill(&mut msg);
    assert_eq!(msg.mode(), Some(TeleopMode::Pose));
    assert_eq!(msg.pose, c.pose);
}

fn with_segment(seg: &str) -> String {
    format!(
        "[command]\nsource = \"script\"\n[[command.segment]]\nduration_s = 1.0\nmode = \"rate\"\ntwist = [0,0,0,0,0,0]\n[[command.segment]]\n{seg}\n"
    )
}

#[test]
fn errors_name_the_file_and_key() {
    let e = parse(&with_segment(
        "duration_s = 1.0\nmode = \"speed\"\ntwist = [0,0,0,0,0,0]",
    ))
    .unwrap_err();
    assert_eq!(
        e,
        "config/scenarios/x.toml: command.segment[1].mode: expected \"rate\" or \"pose\", got \"speed\" (line 9)"
    );
    let e = parse(&with_segment(
        "duration_s = 1.0\nmode = \"rate\"\ntwist = [0,0,0]",
    ))
    .unwrap_err();
    assert_eq!(
        e,
        "config/scenarios/x.toml: command.segment[1].twist: expected an array of 6 numbers (line 10)"
    );
    let e = parse(&with_segment(
        "duration_s = 1.0\nmode = \"rate\"\ntwist = [0,0,0,0,0,0]\nspeed = 2",
    ))
    .unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.segment[1].speed: unknown field `speed`"),
        "{e}"
    );
    let e = parse(&with_segment(
        "duration_s = 0.0\nmode = \"rate\"\ntwist = [0,0,0,0,0,0]",
    ))
    .unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.segment[1].duration_s: expected"),
        "{e}"
    );
    let e = parse(&with_segment("duration_s = 1.0\nmode = \"pose\"")).unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.segment[1].pose: missing"),
        "{e}"
    );
    let e = parse(&with_segment(
        "duration_s = 1.0\nmode = \"pose\"\npose = { position_m = [0, 0, 0], euler_zyx = [0, 0, 0] }",
    ))
    .unwrap_err();
    assert!(
        e.starts_with(
            "config/scenarios/x.toml: command.segment[1].pose.euler_zyx: unknown field `euler_zyx`"
        ),
        "{e}"
    );
    let e = parse(&with_segment(
        "duration_s = 1.0\nmode = \"rate\"\ntwist = [0,0,0,0,0,0]\ndeadman = 1",
    ))
    .unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.segment[1].deadman: ")
            && e.contains("expected true or false"),
        "{e}"
    );
    let e = parse("[command]\nsource = \"chair\"\n").unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.source: expected \"script\" or \"master\""),
        "{e}"
    );
    let e = parse("[command]\nsource = \"master\"\n").unwrap_err();
    assert!(
        e.starts_with(
            "config/scenarios/x.toml: command.source: source = \"master\" needs an [operator]"
        ),
        "{e}"
    );
    let e = parse("duration_s = 1.0\n").unwrap_err();
    assert_eq!(
        e,
        "config/scenarios/x.toml: command: missing table [command]"
    );
    let e = parse("[command]\nsource = \"script\"\nsegments = []\n").unwrap_err();
    assert!(
        e.starts_with("config/scenarios/x.toml: command.segments: unknown field `segments`"),
        "{e}"
    );
}

#[test]
fn trigger_argument() {
    use reflex_script::LockstepTrigger;
    use reflex_script::service::parse_trigger;
    assert_eq!(parse_trigger(&[]).unwrap(), LockstepTrigger::Truth);
    assert_eq!(
        parse_trigger(&["--trigger=jr3".into()]).unwrap(),
        LockstepTrigger::Jr3
    );
    assert_eq!(
        parse_trigger(&["--trigger".into(), "truth".into()]).unwrap(),
        LockstepTrigger::Truth
    );
    assert!(parse_trigger(&["--trigger".into(), "clock".into()]).is_err());
    assert!(parse_trigger(&["--bogus".into()]).is_err());
}
