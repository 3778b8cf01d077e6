//! `reflex replay`: each deterministic service re-run against a lockstep
//! recording of the shipped system reproduces its recorded outputs bit for
//! bit; a changed controller gain is found at the first tick it changes.
//! One recording per scenario, shared by the tests that read it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

use crate::support::{self, TempSystem};
use support::recorded::{TeleopCommand, read_topics, run_up, samples};

/// A recording and the system it ran on (kept for the whole test binary:
/// the tests of one scenario share it).
struct Recorded {
    sys: TempSystem,
    record: PathBuf,
}

fn record(tag: &str, scenario: impl FnOnce(&TempSystem) -> PathBuf) -> Recorded {
    let sys = support::shipped_system(tag, |s| s);
    let scenario = scenario(&sys);
    let record = sys.dir.join(format!("{tag}.mcap"));
    let run = run_up(&sys, &scenario, &record);
    assert_eq!(
        run.code,
        Some(0),
        "reflex up {}: {}",
        scenario.display(),
        run.log
    );
    Recorded { sys, record }
}

/// The shipped wall-contact.toml (9 s, slave site only).
fn wall_contact() -> &'static Recorded {
    static REC: OnceLock<Recorded> = OnceLock::new();
    REC.get_or_init(|| {
        record("replay-wall", |_| {
            reflex_test_kit::repo::path("config/scenarios/wall-contact.toml")
        })
    })
}

/// teleop-wall.toml cut to 5 s: engage, reflection ramped in, the push
/// down and the first contact.
fn teleop_wall() -> &'static Recorded {
    static REC: OnceLock<Recorded> = OnceLock::new();
    REC.get_or_init(|| {
        record("replay-teleop", |sys| {
            let text = support::teleop::scenario_text("teleop-wall");
            assert!(
                text.contains("\nduration_s = 12.0\n"),
                "teleop-wall duration"
            );
            let text = text.replace("\nduration_s = 12.0\n", "\nduration_s = 5.0\n");
            support::teleop::write_scenario(sys, "teleop-wall-5s", &text)
        })
    })
}

fn replay(record: &Path, service: &str, extra: &[&str]) -> (Output, Value) {
    let out = Command::new(support::reflex_exe())
        .arg("replay")
        .arg(record)
        .args(["--service", service, "--json"])
        .args(extra)
        .output()
        .expect("run reflex replay");
    let j = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "reflex replay --json prints JSON ({e}): stdout {} stderr {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out, j)
}

/// Replays `service` and requires bit-identical outputs on `channels`,
/// at least `min_samples` of them compared.
fn assert_bit_identical(rec: &Recorded, service: &str, channels: &[&str], min_samples: u64) {
    let (out, j) = replay(&rec.record, service, &[]);
    assert_eq!(j["bit_identical"], true, "{service}: {j:#}");
    assert_eq!(out.status.code(), Some(0), "{service}: {j:#}");
    assert_eq!(j["clock"], "lockstep");
    let got: Vec<&str> = j["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(got, channels, "{service}: {j:#}");
    let samples = j["samples"].as_u64().expect("samples");
    assert!(
        samples >= min_samples,
        "{service}: only {samples} samples compared: {j:#}"
    );
    assert_eq!(j["differing_ticks"], 0);

    // The text form says the same in one line.
    let text = Command::new(support::reflex_exe())
        .arg("replay")
        .arg(&rec.record)
        .args(["--service", service])
        .output()
        .expect("run reflex replay");
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert_eq!(text.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.starts_with(&format!(
            "bit-identical: {} ticks, {samples} samples compared on {}",
            j["ticks"],
            channels.join(", ")
        )),
        "{stdout}"
    );
}

#[test]
fn merlin_link_replays_wall_contact_bit_identically() {
    // 9 s at the 250 Hz link rate.
    assert_bit_identical(wall_contact(), "merlin-link", &["slave/merlin/state"], 2250);
}

#[test]
fn jr3_reader_replays_wall_contact_bit_identically() {
    assert_bit_identical(wall_contact(), "jr3-reader", &["slave/merlin/wrench"], 9000);
}

#[test]
fn a_changed_k_rate_differs_first_where_the_rate_command_starts() {
    let rec = wall_contact();
    let shipped = std::fs::read_to_string(reflex_test_kit::repo::path(
        "config/scenarios/wall-contact.toml",
    ))
    .expect("wall-contact.toml");
    let line = "\nk_rate = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n";
    let table = shipped.find("[control.slave]").expect("[control.slave]");
    assert!(shipped[table..].contains(line), "k_rate in [control.slave]");
    let changed = format!(
        "{}{}",
        &shipped[..table],
        shipped[table..].replace(line, "\nk_rate = [1.5, 1.5, 1.5, 1.5, 1.5, 1.5]\n")
    );
    let scenario = rec.sys.dir.join("wall-contact-k-rate.toml");
    std::fs::write(&scenario, changed).expect("write scenario");

    // From the recording: the first tick whose teleop command asks for a
    // non-zero rate (the link steps on every 4th tick; the script's segments
    // change on one of them).
    let topics = read_topics(&rec.record);
    let commands: Vec<TeleopCommand> = samples(&topics, "/teleop/merlin/command");
    let first_rate = commands
        .iter()
        .find(|c| {
            c.twist
                .linear
                .iter()
                .chain(&c.twist.angular)
                .any(|v| *v != 0.0)
        })
        .expect("a non-zero rate command")
        .header
        .tick;

    let (out, j) = replay(
        &rec.record,
        "merlin-link",
        &["--scenario", scenario.to_str().unwrap()],
    );
    assert_eq!(out.status.code(), Some(1), "{j:#}");
    assert_eq!(j["bit_identical"], false);
    let first = &j["first_difference"];
    assert_eq!(first["tick"].as_u64(), Some(first_rate), "{j:#}");
    assert_eq!(first["channel"], "slave/merlin/state");
    assert_ne!(first["recorded"], first["replayed"]);
    let differing = j["differing_ticks"].as_u64().expect("differing_ticks");
    assert!(
        differing > 0 && differing <= j["ticks"].as_u64().unwrap(),
        "{j:#}"
    );
}

#[test]
fn master_services_replay_teleop_wall_bit_identically() {
    let rec = teleop_wall();
    assert_bit_identical(
        rec,
        "master-rt",
        &[
            "master/freflex/state",
            "teleop/merlin/command",
            "hw/freflex/motor",
        ],
        3 * 5000,
    );
    assert_bit_identical(rec, "force-reflection", &["master/freflex/torque"], 5000);
}

#[test]
fn bad_input_exits_2_and_says_why() {
    let rec = wall_contact();
    let unknown = Command::new(support::reflex_exe())
        .arg("replay")
        .arg(&rec.record)
        .args(["--service", "logger"])
        .output()
        .expect("run reflex replay");
    assert_eq!(unknown.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&unknown.stderr);
    assert!(
        stderr.contains("--service logger: not a replayable service"),
        "{stderr}"
    );

    // wall-contact runs no master site: nothing to feed master-rt.
    let absent = Command::new(support::reflex_exe())
        .arg("replay")
        .arg(&rec.record)
        .args(["--service", "master-rt"])
        .output()
        .expect("run reflex replay");
    assert_eq!(absent.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&absent.stderr);
    assert!(stderr.contains("no samples on /hw/freflex/io"), "{stderr}");
}

#[test]
fn a_realtime_recording_is_compared_but_exits_2_with_the_reason() {
    let sys = support::shipped_system("replay-rt", |s| s);
    let shipped = std::fs::read_to_string(reflex_test_kit::repo::path(
        "config/scenarios/wall-contact.toml",
    ))
    .expect("wall-contact.toml");
    assert!(
        shipped.contains("\nduration_s = 9.0\n"),
        "wall-contact duration"
    );
    let scenario = sys.dir.join("wall-contact-2s.toml");
    std::fs::write(
        &scenario,
        shipped.replace("\nduration_s = 9.0\n", "\nduration_s = 2.0\n"),
    )
    .expect("write scenario");
    let record = sys.dir.join("realtime.mcap");
    let run = support::recorded::run_up_with(&sys, Some(&scenario), Some(&record), &["--realtime"]);
    assert!(record.is_file(), "no recording: {}", run.log);

    let (out, j) = replay(&record, "merlin-link", &[]);
    assert_eq!(out.status.code(), Some(2), "{j:#}");
    assert_eq!(j["clock"], "realtime");
    let note = j["note"].as_str().expect("a note");
    assert!(
        note.contains("bit-identity only holds for lockstep"),
        "{note}"
    );
    assert!(
        j["samples"].as_u64().expect("samples") > 0,
        "compared anyway: {j:#}"
    );
}
