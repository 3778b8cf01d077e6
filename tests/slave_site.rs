//! The slave site end to end, as a user runs it: `reflex up` with the shipped
//! system config and scenarios starts the logger, the simulated world, the
//! JR3 reader, the scripted operator and the Merlin link as separate
//! processes over iceoryx2, the arm reached through the sim's pseudo-terminal.
//! Lockstep runs; the assertions are on the physics read back from the MCAP
//! recording (docs/architecture.md §4, §8), never on wall-clock time.

use crate::support;

use support::recorded::{at, mean_between, positions, read_topics, run_up, wrenches};

/// wall-contact.toml: 1 s at rest, then 10 mm/s down onto a 2e4 N/m plane
/// 20 mm below; NTRFC with K_R = 1, K_F = 0.0005 (m/s)/N.
#[test]
fn wall_contact_session_tracks_free_motion_then_holds_the_ntrfc_force() {
    let sys = support::shipped_system("wall", |s| s);
    let record = sys.dir.join("wall.mcap");
    let run = run_up(
        &sys,
        &reflex_test_kit::repo::path("config/scenarios/wall-contact.toml"),
        &record,
    );
    assert_eq!(run.code, Some(0), "reflex up: {}", run.log);
    let topics = read_topics(&record);

    // Every tick of the 9 s scenario is recorded: the sim's 1 kHz channels
    // and the link's 250 Hz state.
    let truth = topics.get("/sim/truth").map_or(0, Vec::len);
    let state = topics.get("/slave/merlin/state").map_or(0, Vec::len);
    assert_eq!(truth, 9000, "sim/truth samples");
    assert!(
        (2249..=2251).contains(&state),
        "slave state samples: {state}"
    );

    // Free motion (1.5–2.5 s, before contact at ≈ 3 s): the measured MRF
    // moves down at the commanded 10 mm/s within 2 %.
    let pose = positions(&topics, "/slave/merlin/mrf_pose");
    let (t0, p0) = at(&pose, 1.5);
    let (t1, p1) = at(&pose, 2.5);
    let vz = (p1[2] - p0[2]) / (t1 - t0);
    assert!(
        (vz + 0.01).abs() <= 0.02 * 0.01,
        "free-motion z rate {vz:.6} m/s, commanded -0.010"
    );
    for (axis, (a, b)) in p0.iter().zip(&p1).enumerate().take(2) {
        assert!((b - a).abs() < 2e-4, "axis {axis} drifted {:.6} m", b - a);
    }

    // Steady contact (8–9 s): |F| = K_R v / K_F = 20 N within 5 %, both the
    // true contact force and the JR3 reader's measurement (tared, payload
    // gravity compensated, in CRF, the wrench the slave exerts).
    let contact = wrenches(&topics, "/sim/contact_wrench_crf");
    let fz_true = mean_between(&contact, 2, 8.0, 9.0);
    assert!(
        (fz_true - 20.0).abs() <= 1.0,
        "true contact Fz {fz_true:.3} N"
    );
    let measured = wrenches(&topics, "/slave/merlin/wrench_crf");
    let fz_meas = mean_between(&measured, 2, 8.0, 9.0);
    assert!((fz_meas + 20.0).abs() <= 1.0, "measured Fz {fz_meas:.3} N");
    // No overshoot beyond 20 % on the way in.
    let peak = contact.iter().map(|(_, w)| w[2]).fold(0.0, f64::max);
    assert!(peak <= 24.0, "peak contact force {peak:.2} N");
    // First order from contact onset: 63 % of the final force after
    // τ = 1 / (K_F k_e) = 0.1 s, within 30 %.
    let onset = contact
        .iter()
        .find(|(_, w)| w[2] > 0.0)
        .map(|(t, _)| *t)
        .expect("the tool reached the wall");
    let t63 = contact
        .iter()
        .find(|(t, w)| *t > onset && w[2] >= 0.632 * 20.0)
        .map(|(t, _)| t - onset)
        .expect("the force rose");
    assert!(
        (t63 - 0.1).abs() <= 0.03,
        "63 % rise after {t63:.3} s, τ = 0.100 s"
    );

    // A scripted scenario starts no master service, though the shipped
    // config has them.
    let up_line = run
        .log
        .lines()
        .find(|l| l.contains("supervisor up"))
        .unwrap_or_else(|| panic!("no `supervisor up` line: {}", run.log));
    assert!(up_line.contains("script"), "{up_line}");
    assert!(
        !up_line.contains("master-rt") && !up_line.contains("force-reflection"),
        "{up_line}"
    );

    // The run's summary on stdout: the same peak and steady (last second,
    // 8–9 s) contact force as the recording, no fault, the recording's path.
    let figure = |label: &str| -> f64 {
        let line = run
            .summary
            .lines()
            .find(|l| l.trim_start().starts_with("contact force"))
            .unwrap_or_else(|| panic!("no contact force line: {}", run.summary));
        let at = line
            .find(label)
            .unwrap_or_else(|| panic!("no {label} in {line}"));
        line[at + label.len()..]
            .split_whitespace()
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no number after {label} in {line}"))
    };
    let peak_all = contact
        .iter()
        .map(|(_, w)| (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt())
        .fold(0.0, f64::max);
    assert!(
        (figure("peak ") - peak_all).abs() <= 0.01,
        "summary peak vs recording {peak_all:.3} N: {}",
        run.summary
    );
    assert!(
        (figure("steady ") - fz_true).abs() <= 0.05,
        "summary steady vs recording {fz_true:.3} N: {}",
        run.summary
    );
    assert!(
        run.summary.contains("simulated time  9.00 s"),
        "{}",
        run.summary
    );
    assert!(
        run.summary.contains("faults          none"),
        "{}",
        run.summary
    );
    assert!(
        run.summary
            .contains(&format!("recording       {}", record.display())),
        "{}",
        run.summary
    );
}

/// The sim closes the pseudo-terminal at 2 s, before contact: the link
/// faults, the supervisor latches FAULT naming merlin-link, the servo holds
/// the arm by its command timeout, and the run ends when the scenario does.
#[test]
fn closed_serial_port_faults_the_system_and_the_arm_holds() {
    let sys = support::shipped_system("pty", |s| s);
    let scenario = sys.dir.join("closed-port.toml");
    let text = std::fs::read_to_string(reflex_test_kit::repo::path(
        "config/scenarios/wall-contact.toml",
    ))
    .expect("wall-contact.toml");
    std::fs::write(
        &scenario,
        text.replace("duration_s = 9.0", "duration_s = 4.0")
            + "\n[[world.faults]]\nat_s = 2.0\nkind = \"close_port\"\n",
    )
    .expect("write scenario");
    let record = sys.dir.join("pty.mcap");
    let run = run_up(&sys, &scenario, &record);
    assert_eq!(run.code, Some(1), "a faulted run exits 1: {}", run.log);
    let topics = read_topics(&record);

    let events = topics.get("/system/events").expect("/system/events");
    let texts: Vec<String> = events
        .iter()
        .map(|(_, d)| String::from_utf8_lossy(d).into_owned())
        .collect();
    assert!(
        texts.iter().any(|t| t.contains("merlin-link")),
        "no fault naming merlin-link in {texts:?}"
    );

    // Contact would start near 3 s; the arm stopped at 2 s, 10 mm above.
    let contact = wrenches(&topics, "/sim/contact_wrench_crf");
    // The recording goes on past the time contact would have begun.
    let last = contact.last().map_or(0.0, |(t, _)| *t);
    assert!(last >= 3.9, "the recording ends at {last:.3} s");
    let max_force = contact
        .iter()
        .filter(|(t, _)| *t > 2.0)
        .map(|(_, w)| w[2].abs())
        .fold(0.0, f64::max);
    assert_eq!(
        max_force, 0.0,
        "the arm reached the wall after the port closed"
    );
}

/// A link rate the baud rate cannot carry is refused at start-up with the
/// arithmetic (docs/merlin-link.md §7), and the run does not start.
#[test]
fn link_rate_beyond_the_baud_rate_is_refused() {
    let sys = support::shipped_system("baud", |s| s.replace("rate_hz = 250.0", "rate_hz = 1000.0"));
    let record = sys.dir.join("baud.mcap");
    let run = run_up(
        &sys,
        &reflex_test_kit::repo::path("config/scenarios/free-motion.toml"),
        &record,
    );
    assert!(
        run.code.is_some_and(|c| c != 0),
        "reflex up should fail: {:?}\n{}",
        run.code,
        run.log
    );
    assert!(
        run.log.contains("115200") && run.log.contains("252.9"),
        "the refusal names the baud and the highest rate it carries: {}",
        run.log
    );
}
