//! The full teleoperation loop, as a user runs it: `reflex up` with the
//! shipped system and the full-loop scenarios starts both sites (the sim
//! with the FreFlex and the operator's hand, master-rt, force-reflection, the
//! JR3 reader and the Merlin link) as separate processes in lockstep. Every
//! assertion is on the physics read back from the MCAP recording (the true
//! hand and contact wrenches from `/sim/truth`, the master's torque terms),
//! never on wall-clock time. This file: what the operator feels (gravity
//! compensation, reflection, walls, return-to-centre, stability) and the
//! README's run; tests/teleop_safety.rs: deadman, clutch and a dead process.

use crate::support;

use support::recorded::{norm3, read_topics};
use support::teleop::*;

/// let-go.toml: the hand releases the grip at 0.5 s with the deadman
/// released. With gravity compensation from the right masses the grip
/// stays within 5 mm for 2 s; without it the arm falls; with the masses
/// 20 % high in the force-reflection processor (the sim keeps the true ones)
/// it drifts measurably: the test can fail.
#[test]
fn gravity_compensation_holds_the_released_exoskeleton_and_a_wrong_mass_drifts() {
    let shipped = scenario_text("let-go");
    let held = run(
        "letgo-on",
        &reflex_test_kit::repo::path("config/scenarios/let-go.toml"),
    );
    let drift_on = grip_drift(&held, 0.5, 2.5);

    let off = set_master(&shipped, "gravity_compensation", "false");
    let fallen = run_text("letgo-off", &off);
    let drift_off = grip_drift(&fallen, 0.5, 2.5);

    let wrong = format!("{shipped}gravity_mass_scale = 1.2\n");
    let wrong_run = run_text("letgo-mass", &wrong);
    let drift_wrong = grip_drift(&wrong_run, 0.5, 2.5);

    println!(
        "grip drift over 2 s after letting go: compensated {:.2} mm, \
         uncompensated {:.1} mm, masses +20 % {:.1} mm",
        drift_on * 1e3,
        drift_off * 1e3,
        drift_wrong * 1e3
    );
    assert!(
        drift_on < 0.005,
        "compensated grip drifted {:.2} mm",
        drift_on * 1e3
    );
    assert!(
        drift_off > 0.05,
        "uncompensated grip moved only {:.2} mm",
        drift_off * 1e3
    );
    assert!(
        drift_wrong > 0.005,
        "a 20 % mass error drifted only {:.2} mm",
        drift_wrong * 1e3
    );
    // The gravity term is what held it: present while compensated, zero when off.
    let g_on = torques(&held).last().map(|t| t.gravity).expect("torques");
    let g_off = torques(&fallen).last().map(|t| t.gravity).expect("torques");
    assert!(g_on.iter().any(|v| v.abs() > 0.1), "gravity term {g_on:?}");
    assert!(
        g_off.iter().all(|v| *v == 0.0),
        "gravity term off {g_off:?}"
    );
}

/// teleop-wall with return-to-centre, walls and damping off: in steady
/// contact the force the grip applies to the hand is force_scale × the
/// slave's contact force (both true, from the sim) within 5 %, for two
/// force scales and two wall stiffnesses; and the contact does not
/// oscillate.
#[test]
fn the_hand_feels_force_scale_times_the_contact_force() {
    let base = scenario_text("teleop-wall");
    let base = base.replace("duration_s = 12.0", "duration_s = 9.0");
    let base = base.replace("duration_s = 8.5", "duration_s = 5.5");
    let base = set_master(&base, "rtc_force_n", "0.0");
    let base = set_master(&base, "wall_stiffness_n_per_m", "0.0");
    let base = set_master(&base, "damping_ns_per_m", "0.0");
    for (scale, stiffness) in [(0.5, 2.0e4), (0.25, 2.0e4), (0.5, 2.0e5), (0.25, 2.0e5)] {
        let text = set_master(&base, "force_scale", &format!("{scale}"));
        let text = text.replace(
            "stiffness_n_per_m = 20000.0",
            &format!("stiffness_n_per_m = {stiffness:.1}"),
        );
        let tag = format!(
            "reflect-{}-{}",
            (scale * 100.0) as u32,
            (stiffness / 1e3) as u32
        );
        let topics = run_text(&tag, &text);
        let truth = truth(&topics);
        let (contact, hand) = mean_forces(&truth, 8.0, 9.0);
        let expected = contact.map(|c| scale * c);
        let err = norm3(sub(hand, expected));
        println!(
            "force_scale {scale}, wall {stiffness:.0} N/m: contact {:.3} N, hand {:.3} N, \
             ratio {:.4}, error {:.2} %",
            norm3(contact),
            norm3(hand),
            norm3(hand) / norm3(contact),
            100.0 * err / norm3(expected)
        );
        assert!(norm3(contact) > 2.0, "{tag}: no contact ({contact:?})");
        assert!(
            err <= 0.05 * norm3(expected),
            "{tag}: hand {hand:?} vs force_scale × contact {expected:?}"
        );
        // Pushing the slave down: the surface pushes the tool up, the grip the hand up.
        assert!(hand[2] > 0.0, "{tag}: the hand is pushed {hand:?}");
        assert_steady_contact(&truth, 5.0, 9.0, &tag);
    }
}

/// Rate mode, measured through the loop: the virtual walls push back off
/// the dominant axis with the configured stiffness (force per displacement
/// within 10 %), and a released grip returns to its reference under the
/// return-to-centre force.
#[test]
fn walls_have_their_stiffness_and_a_released_grip_returns_to_centre() {
    // Walls: the hand holds the grip 3 cm down and 8 mm off along x; with
    // return-to-centre off the grip's x offset is held by the wall alone.
    let walls = rate_scenario(
        3.5,
        [0.008, 0.0, -0.03],
        "[[operator.segment]]\nduration_s = 1.5\nhand_offset_m = [0.008, 0.0, -0.03]\n\
         [control.master]\nmode = \"rate\"\nrtc_force_n = 0.0\nwall_stiffness_n_per_m = 300.0\n",
    );
    let topics = run_text("walls", &walls);
    let (offset, hand) = offset_and_hand(&topics, 3.0, 3.5);
    let stiffness = -hand[0] / offset[0];
    println!(
        "wall: grip {:.3} mm off the z axis, hand pushed {:.4} N back: {stiffness:.1} N/m (configured 300)",
        offset[0] * 1e3,
        hand[0]
    );
    assert!(
        offset[0] > 0.001,
        "the grip is not off the axis: {offset:?}"
    );
    assert!(
        (stiffness - 300.0).abs() <= 30.0,
        "wall stiffness {stiffness:.1} N/m"
    );

    // Return-to-centre: the hand pulls the grip 3 cm along x, then lets go
    // with the deadman still held (a foot pedal, say).
    let rtc = rate_scenario(
        6.0,
        [0.03, 0.0, 0.0],
        "[[operator.segment]]\nduration_s = 0.5\nhand_offset_m = [0.03, 0.0, 0.0]\n\
         [[operator.segment]]\nduration_s = 3.5\ngrasp = false\n\
         [control.master]\nmode = \"rate\"\n",
    );
    let topics = run_text("rtc", &rtc);
    let (before, _) = offset_and_hand(&topics, 2.4, 2.5);
    let (after, _) = offset_and_hand(&topics, 5.9, 6.0);
    println!(
        "return to centre: grip {:.2} mm from its reference when let go, {:.2} mm 3.5 s later",
        norm3(before) * 1e3,
        norm3(after) * 1e3
    );
    assert!(
        norm3(before) > 0.02,
        "the hand did not displace the grip: {before:?}"
    );
    // Inside the blend radius (config/control.toml rtc_radius_m = 5 mm).
    assert!(
        norm3(after) < 0.005,
        "the grip stayed {:.2} mm away",
        norm3(after) * 1e3
    );
}

/// The README's run command: `reflex up` with no arguments in a checkout
/// runs teleop-wall in lockstep, records `runs/<UTC time>.mcap`, ends with
/// exit code 0 and a summary, and the independent Python reader decodes the
/// master's views. The contact is steady over the last 5 s.
#[test]
fn the_readme_run_command_is_a_recorded_teleoperation_session() {
    let prefix = support::unique_prefix("readme");
    let dir = std::env::temp_dir().join(format!("reflex-{prefix}"));
    let config = dir.join("config");
    copy_dir(&reflex_test_kit::repo::path("config"), &config);
    let system = std::fs::read_to_string(config.join("system.toml")).expect("system.toml");
    assert!(system.contains("prefix = \"reflex\""), "shipped prefix");
    let system = system
        .replace("prefix = \"reflex\"", &format!("prefix = \"{prefix}\""))
        .replace("startup_timeout_s = 20.0", "startup_timeout_s = 120.0");
    std::fs::write(config.join("system.toml"), system).expect("write system.toml");
    let _cleanup = Cleanup {
        dir: dir.clone(),
        prefix: prefix.clone(),
    };

    let _turn = support::lockstep_system_turn();
    let out = std::process::Command::new(support::reflex_exe())
        .arg("up")
        .current_dir(&dir)
        .stdin(std::process::Stdio::null())
        .output()
        .expect("run reflex up");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "reflex up: {stdout}{stderr}");
    let text = format!("{stdout}{stderr}");
    for needle in ["contact force", "hand", "recording"] {
        assert!(text.contains(needle), "summary lacks `{needle}`: {text}");
    }
    let runs: Vec<_> = std::fs::read_dir(dir.join("runs"))
        .expect("runs/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(runs.len(), 1, "one recording in runs/: {runs:?}");
    let record = &runs[0];
    assert!(
        text.contains(&*record.file_name().unwrap().to_string_lossy()),
        "{text}"
    );

    let topics = read_topics(record);
    let truth = truth(&topics);
    assert_eq!(truth.len(), 12000, "every tick of the 12 s scenario");
    assert_steady_contact(&truth, 7.0, 12.0, "teleop-wall");
    let (contact, hand) = mean_forces(&truth, 11.0, 12.0);
    println!(
        "teleop-wall steady: contact {:.3} N, hand {:.3} N",
        norm3(contact),
        norm3(hand)
    );
    assert!(hand[2] > 1.0, "the operator feels the wall: {hand:?}");

    let script = reflex_test_kit::repo::path("tests/python/check_mcap.py");
    let check = std::process::Command::new("python3")
        .arg(&script)
        .arg(record)
        .args([
            "--view",
            "/master/freflex/joint_states",
            "--view",
            "/master/freflex/grip_pose",
            "--view",
            "/sim/hand_wrench",
        ])
        .output();
    match check {
        Ok(o) if o.status.code() == Some(3) => assert!(
            std::env::var_os("REFLEX_REQUIRE_PYTHON_MCAP").is_none(),
            "REFLEX_REQUIRE_PYTHON_MCAP is set but check_mcap.py lacks its packages"
        ),
        Ok(o) => assert!(
            o.status.success(),
            "check_mcap.py:\n{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => assert!(
            std::env::var_os("REFLEX_REQUIRE_PYTHON_MCAP").is_none(),
            "python3: {e}"
        ),
    }
}
