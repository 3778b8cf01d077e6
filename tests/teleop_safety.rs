//! The full loop's safety rules through processes (see tests/teleop.rs):
//! a deadman released and pressed again in contact, the pose-mode clutch,
//! and the force-reflection process killed.

use crate::support;

use support::recorded::{TeleopCommand, norm3, read_topics};
use support::teleop::*;

/// teleop-deadman.toml: released at 7.0 s in steady contact, pressed again
/// at 8.5 s while still in contact.
#[test]
fn deadman_release_in_contact_ramps_out_and_pressing_again_ramps_in_without_a_step() {
    let topics = run(
        "deadman",
        &reflex_test_kit::repo::path("config/scenarios/teleop-deadman.toml"),
    );
    let torques = torques(&topics);
    let truth = truth(&topics);
    assert_torque_rate_limited(&torques, "teleop-deadman");

    // In contact before the release, reflecting.
    let before: Vec<_> = torques
        .iter()
        .filter(|t| (6.9..7.0).contains(&t.header.t()))
        .collect();
    assert!(
        before
            .iter()
            .all(|t| t.reflection_scale > 0.999 && task_norm(t) > 0.1),
        "not reflecting before the release"
    );
    // Released at 7.0 s (+ the 5 ms debounce): the task term is gone one ramp later.
    let released = 7.0 + 0.005 + REFLECT_RAMP_S + 0.01;
    for t in torques
        .iter()
        .filter(|t| (released..8.5).contains(&t.header.t()))
    {
        assert!(
            task_norm(t) < 1e-9 && t.reflection_scale == 0.0,
            "task torque {:?} (scale {}) at {:.3} s",
            t.task,
            t.reflection_scale,
            t.header.t()
        );
    }
    // Gravity compensation stays on throughout.
    assert!(
        torques
            .iter()
            .filter(|t| (7.0..8.5).contains(&t.header.t()))
            .all(|t| t.gravity.iter().any(|g| g.abs() > 0.1)),
        "gravity term dropped after the release"
    );
    // The slave holds within 50 ms: true MRF speed < 1 mm/s from 7.05 s on.
    let mrf: Vec<(f64, [f64; 3])> = truth
        .iter()
        .map(|s| (s.header.t(), s.mrf_pose.position))
        .collect();
    for w in mrf
        .windows(10)
        .filter(|w| w[0].0 >= 7.05 && w[9].0 < 8.5)
        .step_by(10)
    {
        let v = norm3(sub(w[9].1, w[0].1)) / (w[9].0 - w[0].0);
        assert!(
            v < 1e-3,
            "slave moves {:.3} mm/s at {:.3} s",
            v * 1e3,
            w[0].0
        );
    }
    // Still pressing the wall while released (the hold keeps the contact).
    let (contact, _) = mean_forces(&truth, 8.0, 8.5);
    assert!(
        norm3(contact) > 2.0,
        "lost contact while holding: {contact:?}"
    );

    // Pressed again at 8.5 s in contact: the scale ramps from 0, so the task
    // term starts at zero and grows no faster than the ramp.
    let again: Vec<_> = torques.iter().filter(|t| t.header.t() >= 8.5).collect();
    let first = again
        .iter()
        .position(|t| t.reflection_scale > 0.0)
        .expect("reflection resumed after the second press");
    let start = again[first];
    assert!(
        start.reflection_scale <= DT / REFLECT_RAMP_S + 1e-9,
        "reflection resumed at scale {} (a step)",
        start.reflection_scale
    );
    for pair in again[first..].windows(2) {
        let rise = pair[1].reflection_scale - pair[0].reflection_scale;
        assert!(
            rise <= DT / REFLECT_RAMP_S + 1e-9,
            "scale rose {rise} in one tick at {:.3} s",
            pair[1].header.t()
        );
    }
    assert!(
        again.last().is_some_and(|t| t.reflection_scale > 0.999),
        "the reflection did not ramp back in"
    );
}

/// teleop-pose.toml: pose mode, index (clutch) held 5.0–7.5 s while the hand
/// returns to its start; the slave holds, then goes on from where it was.
#[test]
fn pose_mode_clutch_holds_the_slave_and_resumes_without_a_jump() {
    let topics = run(
        "pose",
        &reflex_test_kit::repo::path("config/scenarios/teleop-pose.toml"),
    );
    let truth = truth(&topics);
    let mrf = |t: f64| {
        truth
            .iter()
            .min_by(|a, b| {
                (a.header.t() - t)
                    .abs()
                    .total_cmp(&(b.header.t() - t).abs())
            })
            .expect("truth")
            .mrf_pose
            .position
    };
    let grip = grip(&topics);
    let grip_at = |t: f64| {
        grip.iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .expect("grip")
            .1
    };
    // Followed the grip (pose scale 1) through the first leg: the slave's
    // displacement is the grip's, once its pose loop has caught up.
    let moved = sub(mrf(5.0), mrf(1.0));
    let gripped = sub(grip_at(5.0), grip_at(1.0));
    assert!(
        moved[1] > 0.025 && norm3(sub(moved, gripped)) < 2e-3,
        "first leg: slave moved {moved:?}, grip {gripped:?}"
    );
    // While the index is held (5.0–7.5 s) the slave does not move, though
    // the grip goes back about 3 cm.
    let held = mrf(5.0);
    for t in [5.5, 6.0, 6.5, 7.0, 7.5] {
        let d = norm3(sub(mrf(t), held));
        assert!(
            d < 1e-3,
            "slave moved {:.2} mm while clutched (t = {t})",
            d * 1e3
        );
    }
    let returned = sub(grip_at(7.5), grip_at(5.0));
    assert!(
        returned[1] < -0.02,
        "the grip went back {returned:?} while clutched"
    );
    // After the release it goes on from where it was: from the release on,
    // its displacement is again the grip's.
    let moved = sub(mrf(11.5), held);
    let gripped = sub(grip_at(11.5), grip_at(7.5));
    assert!(
        moved[1] > 0.01 && norm3(sub(moved, gripped)) < 2e-3,
        "after the clutch: slave moved {moved:?}, grip {gripped:?}"
    );
    // No step in the commanded pose anywhere: one tick of grip motion plus
    // pot quantisation (16 bits over 340°, ~0.05 mm at the grip per joint).
    let cmds: Vec<TeleopCommand> = support::recorded::samples(&topics, "/teleop/merlin/command");
    let valid: Vec<_> = cmds.iter().filter(|c| c.valid && c.mode == 1).collect();
    assert!(valid.len() > 5000, "{} valid pose commands", valid.len());
    let max_step = valid
        .windows(2)
        .map(|w| norm3(sub(w[1].pose.position, w[0].pose.position)))
        .fold(0.0, f64::max);
    println!("largest commanded pose step: {:.4} mm", max_step * 1e3);
    assert!(
        max_step < 5e-4,
        "commanded pose stepped {:.3} mm",
        max_step * 1e3
    );
}

/// The force-reflection process killed (`kill -9`) with the hand released:
/// master-rt finds its torque command stale and ramps to the gravity-only
/// torque it computes itself, so the grip does not drop (< 5 mm), and the
/// supervisor latches the fault. A kill happens in wall time, so this runs
/// in realtime (let-go, 15 s of wall time, the kill 3 s after start-up).
#[test]
fn killed_force_reflection_leaves_gravity_only_and_the_grip_does_not_drop() {
    let text = scenario_text("let-go").replace("duration_s = 3.0", "duration_s = 15.0");
    let text = text.replace("duration_s = 2.5", "duration_s = 14.5");
    let text = text.replace("clock = \"lockstep\"", "clock = \"realtime\"");
    let sys = support::shipped_system("frkill", |s| s);
    let scenario = write_scenario(&sys, "frkill", &text);
    let record = sys.dir.join("frkill.mcap");
    let _turn = support::lockstep_system_turn();
    let mut child = support::recorded::spawn_up(&sys, Some(&scenario), Some(&record), &[]);
    let status = sys.wait_all_running();
    // Let the released exoskeleton settle under compensation first.
    std::thread::sleep(std::time::Duration::from_secs(3));
    let pid = support::service(&status, "force-reflection")["pid"]
        .as_u64()
        .expect("force-reflection pid");
    // SAFETY: kill(2) on a pid the supervisor reported for its child.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    let deadline = std::time::Instant::now() + support::recorded::RUN_LIMIT;
    let code = loop {
        if let Ok(Some(s)) = child.try_wait() {
            break s.code();
        }
        assert!(std::time::Instant::now() < deadline, "the run did not end");
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    let log = support::recorded::up_log(&sys);
    assert_eq!(code, Some(1), "a killed service is a fault: {log}");
    assert!(
        log.contains("force-reflection"),
        "fault names the service: {log}"
    );

    let topics = read_topics(&record);
    let torques = torques(&topics);
    // The kill is the longest silence of master/torque (the supervisor
    // restarts the service by its policy; the fault stays latched).
    let (killed, back) = torques
        .windows(2)
        .map(|w| (w[0].header.t(), w[1].header.t()))
        .max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))
        .expect("torques");
    let grip = grip(&topics);
    let end = grip.last().expect("grip").0;
    assert!(
        back - killed > 0.05 && end > killed + 1.0,
        "no outage of master/torque found (longest gap {killed:.3} → {back:.3} s, end {end:.3} s)"
    );
    let drop = grip_drift(&topics, killed, end);
    println!(
        "force-reflection killed: no torque for {:.3} s; grip moved {:.2} mm from the kill to the \
         end of the run {:.3} s later",
        back - killed,
        drop * 1e3,
        end - killed
    );
    assert!(drop < 0.005, "the grip dropped {:.2} mm", drop * 1e3);
}
