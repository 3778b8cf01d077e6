//! The full teleoperation loop, as a user runs it: `reflex up` with the
//! shipped system and the full-loop scenarios starts both sites (the sim
//! with the FreFlex and the operator's hand, master-rt, force-reflection, the
//! JR3 reader and the Merlin link) as separate processes in lockstep. Every
//! assertion is on the physics read back from the MCAP recording (the true
//! hand and contact wrenches from `/sim/truth`, the master's torque terms),
//! never on wall-clock time.

use crate::support;

use std::path::{Path, PathBuf};

use support::TempSystem;
use support::recorded::{
    MasterState, MasterTorque, SimTruth, TeleopCommand, Topics, norm3, read_topics, run_up,
};

/// config/control.toml `[master] torque_rate_limit_nm_s`.
const TORQUE_RATE_LIMIT_NM_S: [f64; 7] = [100.0, 100.0, 80.0, 80.0, 40.0, 30.0, 30.0];
/// config/control.toml `[master] reflect_ramp_s`.
const REFLECT_RAMP_S: f64 = 0.3;
/// The system tick, s.
const DT: f64 = 1e-3;

fn scenario_text(name: &str) -> String {
    std::fs::read_to_string(reflex_test_kit::repo::path(&format!(
        "config/scenarios/{name}.toml"
    )))
    .expect("shipped scenario")
}

/// Writes `text` as scenario `name` in the system's directory.
fn write_scenario(sys: &TempSystem, name: &str, text: &str) -> PathBuf {
    let path = sys.dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// `key = value` of `[control.master]` replaced (the key must be there).
fn set_master(text: &str, key: &str, value: &str) -> String {
    let table = text.find("[control.master]").expect("[control.master]");
    let (head, tail) = text.split_at(table);
    let start = tail
        .find(&format!("\n{key} = "))
        .unwrap_or_else(|| panic!("{key} in [control.master]"))
        + 1;
    let end = start + tail[start..].find('\n').unwrap_or(tail.len() - start);
    format!("{head}{}{key} = {value}{}", &tail[..start], &tail[end..])
}

/// Runs `scenario` to its end on the shipped system; the recording.
fn run(tag: &str, scenario: &Path) -> Topics {
    let sys = support::shipped_system(tag, |s| s);
    let record = sys.dir.join(format!("{tag}.mcap"));
    let run = run_up(&sys, scenario, &record);
    assert_eq!(
        run.code,
        Some(0),
        "reflex up {}: {}",
        scenario.display(),
        run.log
    );
    read_topics(&record)
}

fn run_text(tag: &str, text: &str) -> Topics {
    let sys = support::shipped_system(tag, |s| s);
    let scenario = write_scenario(&sys, tag, text);
    let record = sys.dir.join(format!("{tag}.mcap"));
    let run = run_up(&sys, &scenario, &record);
    assert_eq!(run.code, Some(0), "reflex up {tag}: {}", run.log);
    read_topics(&record)
}

fn truth(topics: &Topics) -> Vec<SimTruth> {
    support::recorded::samples(topics, "/sim/truth")
}

fn torques(topics: &Topics) -> Vec<MasterTorque> {
    support::recorded::samples(topics, "/master/freflex/torque")
}

/// Grip positions (World, m) from master-rt's state, by header stamp (the
/// clock of every other sample's header, in either clock mode).
fn grip(topics: &Topics) -> Vec<(f64, [f64; 3])> {
    let states: Vec<MasterState> = support::recorded::samples(topics, "/master/freflex/state");
    states
        .iter()
        .map(|s| (s.header.t(), s.grip_pose.position))
        .collect()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// How far the grip moves from its position at `from` until `to`, m.
fn grip_drift(topics: &Topics, from: f64, to: f64) -> f64 {
    let g = grip(topics);
    let start = g
        .iter()
        .find(|(t, _)| *t >= from)
        .expect("grip at `from`")
        .1;
    g.iter()
        .filter(|(t, _)| *t >= from && *t <= to)
        .map(|(_, p)| norm3(sub(*p, start)))
        .fold(0.0, f64::max)
}

/// Mean of the true contact force (env on tool) and of the hand wrench
/// (grip on hand), World = CRF axes here, over `[from, to)`.
fn mean_forces(truth: &[SimTruth], from: f64, to: f64) -> ([f64; 3], [f64; 3]) {
    let w: Vec<_> = truth
        .iter()
        .filter(|s| s.header.t() >= from && s.header.t() < to)
        .collect();
    assert!(!w.is_empty(), "no truth in [{from}, {to})");
    let n = w.len() as f64;
    let mut c = [0.0; 3];
    let mut h = [0.0; 3];
    for s in &w {
        for i in 0..3 {
            c[i] += s.contact_wrench_crf.force[i] / n;
            h[i] += s.hand_wrench.force[i] / n;
        }
    }
    (c, h)
}

/// Oscillation measure of a signal sampled every `DT`: the RMS of its
/// deviation from its mean, and the largest spectral line (amplitude and
/// frequency, DC excluded) of a plain DFT over the window.
struct Oscillation {
    mean: f64,
    rms: f64,
    peak_amplitude: f64,
    peak_hz: f64,
}

fn oscillation(x: &[f64]) -> Oscillation {
    let n = x.len();
    assert!(n > 100, "{n} samples");
    let mean = x.iter().sum::<f64>() / n as f64;
    let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    let duration = n as f64 * DT;
    let (mut peak_amplitude, mut peak_hz) = (0.0, 0.0);
    // Lines from 1/duration up to 100 Hz (the loop's dynamics are far below).
    let max_k = ((100.0 * duration) as usize).min(n / 2);
    for k in 1..=max_k {
        let w = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x.iter().enumerate() {
            let (s, c) = (w * i as f64).sin_cos();
            re += (v - mean) * c;
            im -= (v - mean) * s;
        }
        let a = 2.0 * (re * re + im * im).sqrt() / n as f64;
        if a > peak_amplitude {
            peak_amplitude = a;
            peak_hz = k as f64 / duration;
        }
    }
    Oscillation {
        mean,
        rms,
        peak_amplitude,
        peak_hz,
    }
}

/// The contact force along z must be steady over `[from, to)`: no
/// sustained oscillation, i.e. no spectral line above 2 % of the mean force
/// (a limit cycle shows as one), and the broadband deviation (sensor noise
/// fed through the force loop) ≤ 5 % RMS.
fn assert_steady_contact(truth: &[SimTruth], from: f64, to: f64, what: &str) -> Oscillation {
    let fz: Vec<f64> = truth
        .iter()
        .filter(|s| s.header.t() >= from && s.header.t() < to)
        .map(|s| s.contact_wrench_crf.force[2])
        .collect();
    let o = oscillation(&fz);
    println!(
        "{what}: contact Fz mean {:.3} N, RMS deviation {:.4} N ({:.2} %), spectral peak {:.4} N at {:.2} Hz",
        o.mean,
        o.rms,
        100.0 * o.rms / o.mean.abs(),
        o.peak_amplitude,
        o.peak_hz
    );
    assert!(
        o.mean > 1.0,
        "{what}: not in contact (mean Fz {:.3} N)",
        o.mean
    );
    assert!(
        o.rms <= 0.05 * o.mean && o.peak_amplitude <= 0.02 * o.mean,
        "{what}: sustained oscillation: RMS {:.4} N, peak {:.4} N at {:.2} Hz (mean {:.3} N)",
        o.rms,
        o.peak_amplitude,
        o.peak_hz,
        o.mean
    );
    o
}

/// No joint's total torque ever changes by more than its rate limit per tick.
fn assert_torque_rate_limited(torques: &[MasterTorque], what: &str) {
    for pair in torques.windows(2) {
        let dt = (pair[1].header.t() - pair[0].header.t()).max(DT);
        for (j, limit) in TORQUE_RATE_LIMIT_NM_S.iter().enumerate() {
            let step = (pair[1].tau[j] - pair[0].tau[j]).abs();
            assert!(
                step <= limit * dt * (1.0 + 1e-9) + 1e-12,
                "{what}: joint {} torque stepped {step:.5} N·m in {dt:.4} s at t = {:.3} s \
                 (limit {limit} N·m/s)",
                j + 1,
                pair[1].header.t(),
            );
        }
    }
}

fn task_norm(t: &MasterTorque) -> f64 {
    t.task.iter().map(|v| v * v).sum::<f64>().sqrt()
}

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
    let log = sys.dir.join("frkill.stderr");
    let mut child = std::process::Command::new(support::reflex_exe())
        .arg("up")
        .arg("--config")
        .arg(&sys.config)
        .arg("--scenario")
        .arg(&scenario)
        .arg("--record")
        .arg(&record)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("spawn reflex up");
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
    let log = std::fs::read_to_string(&log).unwrap_or_default();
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

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read_dir") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copy");
        }
    }
}

/// Removes the checkout copy and its iceoryx2 leftovers.
struct Cleanup {
    dir: PathBuf,
    prefix: String,
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        reflex_test_kit::iox::remove_leftovers(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A rate-mode scenario in free space: engage at rest, then the hand takes
/// the grip to `offset` (World, m) over 1 s; `after` is the rest of the
/// operator timeline and the `[control.master]` table.
fn rate_scenario(duration_s: f64, offset: [f64; 3], after: &str) -> String {
    format!(
        r#"duration_s = {duration_s}
clock = "lockstep"
[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
[world.freflex]
initial_q_deg = [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]
[command]
source = "master"
[operator]
hand_stiffness_n_per_m = 400.0
hand_damping_ns_per_m = 25.0
hand_rot_stiffness_nm_per_rad = 8.0
hand_rot_damping_nms_per_rad = 0.3
[[operator.segment]]
duration_s = 0.5
hand_offset_m = [0.0, 0.0, 0.0]
deadman = false
[[operator.segment]]
duration_s = 0.5
hand_offset_m = [0.0, 0.0, 0.0]
[[operator.segment]]
duration_s = 1.0
hand_offset_m = [{}, {}, {}]
{after}"#,
        offset[0], offset[1], offset[2]
    )
}

/// Grip offset from its reference (World, m) and the hand wrench's force,
/// averaged over `[from, to)`.
fn offset_and_hand(topics: &Topics, from: f64, to: f64) -> ([f64; 3], [f64; 3]) {
    let states: Vec<MasterState> = support::recorded::samples(topics, "/master/freflex/state");
    let (mut d, mut n) = ([0.0; 3], 0.0);
    for s in states.iter().filter(|s| (from..to).contains(&s.header.t())) {
        let o = sub(s.grip_pose.position, s.reference_pose.position);
        for i in 0..3 {
            d[i] += o[i];
        }
        n += 1.0;
    }
    assert!(n > 0.0, "no master state in [{from}, {to})");
    let (_, hand) = mean_forces(&truth(topics), from, to);
    (d.map(|v| v / n), hand)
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
