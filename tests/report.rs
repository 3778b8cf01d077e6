//! `reflex report` on a recording of wall-contact.toml: every PNG written at
//! the stated size, report.html showing them all, and the summary's steady
//! contact force at the NTRFC level K_R v / K_F the scenario implies.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

use crate::support;
use support::recorded::run_up;

/// Width and height from a PNG's IHDR chunk (bytes 16..24).
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.len() < 24 || &bytes[..8] != b"\x89PNG\r\n\x1a\n" || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    Some((be(&bytes[16..20]), be(&bytes[20..24])))
}

/// `reflex report RECORD --out OUT --json`, which must succeed, as JSON.
fn report_json(record: &Path, out: &Path) -> Value {
    let report = Command::new(support::reflex_exe())
        .arg("report")
        .arg(record)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .output()
        .expect("run reflex report");
    let stderr = String::from_utf8_lossy(&report.stderr);
    assert!(report.status.success(), "reflex report failed: {stderr}");
    serde_json::from_slice(&report.stdout).unwrap_or_else(|e| {
        panic!(
            "--json prints JSON ({e}): {}",
            String::from_utf8_lossy(&report.stdout)
        )
    })
}

#[test]
fn report_of_wall_contact_plots_everything_and_finds_the_ntrfc_force() {
    let sys = support::shipped_system("report", |s| s);
    let record = sys.dir.join("wall.mcap");
    let run = run_up(
        &sys,
        &reflex_test_kit::repo::path("config/scenarios/wall-contact.toml"),
        &record,
    );
    assert_eq!(run.code, Some(0), "reflex up failed: {}", run.log);

    let out = sys.dir.join("report");
    let j = report_json(&record, &out);

    let (w, h) = (
        j["report"]["width"].as_u64().expect("width") as u32,
        j["report"]["height"].as_u64().expect("height") as u32,
    );
    let pngs: Vec<&str> = j["report"]["pngs"]
        .as_array()
        .expect("pngs")
        .iter()
        .map(|p| p.as_str().expect("png name"))
        .collect();
    for name in [
        "contact_force.png",
        "mrf_motion.png",
        "hand_force.png",
        "master_torque.png",
        "system_state.png",
        "service_timing.png",
        "chain_latency.png",
    ] {
        assert!(pngs.contains(&name), "{name} not in {pngs:?}");
    }
    let html = std::fs::read_to_string(out.join("report.html")).expect("report.html");
    for name in &pngs {
        let bytes = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(bytes.len() > 1000, "{name} is {} bytes", bytes.len());
        assert_eq!(png_size(&bytes), Some((w, h)), "{name}");
        assert!(
            html.contains(&format!("src=\"{name}\"")),
            "report.html lacks {name}"
        );
    }

    // wall-contact.toml: K_R v / K_F = 1 · 0.01 / 0.0005 = 20 N.
    let expected = j["expected_contact_n"].as_f64().expect("expected level");
    assert!((expected - 20.0).abs() < 1e-9, "{expected}");
    let steady = j["forces"]["steady_contact_n"]
        .as_f64()
        .expect("steady force");
    assert!(
        (steady - expected).abs() <= 0.05 * expected,
        "steady {steady:.3} N vs K_R v / K_F = {expected} N"
    );
    let settling = j["settling_s"].as_f64().expect("settling time");
    assert!(settling > 0.0 && settling < 2.0, "settling {settling} s");
    let duration = j["forces"]["duration_s"].as_f64().expect("duration");
    assert!((duration - 9.0).abs() < 0.01, "duration {duration} s");
    assert_eq!(j["faults"].as_array().map(Vec::len), Some(0), "{j}");
    assert!(
        j["seq_gaps"].as_array().is_some_and(|g| !g.is_empty()),
        "{j}"
    );
    // Lockstep stamps are simulated time: no latency to measure.
    assert!(j["chain_latency"].is_null(), "{}", j["chain_latency"]);
}

/// A realtime teleop-wall run: every chain has latencies from the recorded
/// headers, with ordered percentiles, and the latency plot is drawn. No
/// absolute time is asserted (a shared machine).
#[test]
fn report_of_a_realtime_run_gives_every_chains_latency() {
    let sys = support::shipped_system("report-rt", |s| s);
    let shipped = std::fs::read_to_string(reflex_test_kit::repo::path(
        "config/scenarios/teleop-wall.toml",
    ))
    .expect("teleop-wall.toml");
    assert!(
        shipped.contains("\nduration_s = 12.0\n"),
        "teleop-wall duration"
    );
    let scenario = sys.dir.join("teleop-wall-3s.toml");
    std::fs::write(
        &scenario,
        shipped.replace("\nduration_s = 12.0\n", "\nduration_s = 3.0\n"),
    )
    .expect("write scenario");
    let record = sys.dir.join("realtime.mcap");
    let run = support::recorded::run_up_with(&sys, Some(&scenario), Some(&record), &["--realtime"]);
    assert!(record.is_file(), "no recording: {}", run.log);

    let out = sys.dir.join("report");
    let j = report_json(&record, &out);
    let chains = j["chain_latency"]
        .as_array()
        .unwrap_or_else(|| panic!("{j:#}"));
    let names: Vec<&str> = chains.iter().filter_map(|c| c["chain"].as_str()).collect();
    for want in [
        "JR3 sample → slave wrench",
        "JR3 sample → master torque",
        "grip sample → teleop command",
        "grip sample → joint command",
    ] {
        assert!(
            names.iter().any(|n| n.starts_with(want)),
            "{want} not in {names:?}"
        );
    }
    for c in chains {
        let f = |k: &str| c[k].as_u64().unwrap_or_else(|| panic!("{k} in {c}"));
        assert!(f("samples") > 100, "{c}");
        assert!(
            f("p50_ns") <= f("p99_ns")
                && f("p99_ns") <= f("p999_ns")
                && f("p999_ns") <= f("max_ns"),
            "{c}"
        );
    }
    // The torque reflects a wrench that came from a JR3 sample: that chain
    // is at least as long as the sample's own hop to the wrench.
    let p50 = |prefix: &str| {
        chains
            .iter()
            .find(|c| c["chain"].as_str().is_some_and(|n| n.starts_with(prefix)))
            .and_then(|c| c["p50_ns"].as_u64())
            .expect("chain p50")
    };
    assert!(
        p50("JR3 sample → master torque") >= p50("JR3 sample → slave wrench"),
        "{chains:?}"
    );
    let png = std::fs::read(out.join("chain_latency.png")).expect("chain_latency.png");
    assert!(png.len() > 1000, "chain_latency.png is {} bytes", png.len());
}

/// A run longer than `[logger] part_s` (4 s here, teleop-wall's 12 s) is
/// recorded in whole parts: each finished, with every channel and both arms'
/// `/tf_static`; read as one (the e2e reader, `reflex report`) they hold
/// every tick without a seq gap, `/tf_static` once per arm.
#[test]
fn a_run_recorded_in_parts_reads_and_reports_as_one() {
    let sys = support::shipped_system("parts", |s| {
        assert!(
            s.contains("\npart_s = 300.0\n"),
            "system.toml [logger] part_s"
        );
        s.replace("\npart_s = 300.0\n", "\npart_s = 4.0\n")
    });
    let record = sys.dir.join("parts.mcap");
    let run = run_up(
        &sys,
        &reflex_test_kit::repo::path("config/scenarios/teleop-wall.toml"),
        &record,
    );
    assert_eq!(run.code, Some(0), "reflex up failed: {}", run.log);
    let parts = reflex_runtime::recording_files::parts(&record);
    assert_eq!(parts.len(), 3, "12 s in 4 s parts: {parts:?}");
    let mut channels = Vec::new();
    for part in &parts {
        let bytes = std::fs::read(part).expect("part");
        let summary = mcap::Summary::read(&bytes)
            .expect("readable summary")
            .unwrap_or_else(|| panic!("{}: finished", part.display()));
        channels.push(summary.channels.len());
        let tf_static = mcap::MessageStream::new(&bytes)
            .expect("message stream")
            .filter(|m| m.as_ref().is_ok_and(|m| m.channel.topic == "/tf_static"))
            .count();
        assert_eq!(tf_static, 2, "{}: both arms' fixed frames", part.display());
        assert!(
            run.summary.contains(&part.display().to_string()),
            "the summary lists {}: {}",
            part.display(),
            run.summary
        );
    }
    assert!(
        channels.iter().all(|&n| n == channels[0]),
        "every part has every channel: {channels:?}"
    );

    let topics = support::recorded::read_topics(&record);
    let truth: Vec<support::recorded::SimTruth> = support::recorded::samples(&topics, "/sim/truth");
    let seqs: Vec<u64> = truth.iter().map(|t| t.header.seq).collect();
    assert_eq!(
        seqs,
        (0..12_000).collect::<Vec<u64>>(),
        "every tick, in order"
    );
    assert_eq!(topics["/tf_static"].len(), 2, "once per arm");

    let j = report_json(&record, &sys.dir.join("report"));
    let gaps: Vec<&Value> = j["seq_gaps"]
        .as_array()
        .expect("seq gaps counted")
        .iter()
        .filter(|g| g["missing"].as_u64() != Some(0))
        .collect();
    assert!(gaps.is_empty(), "gaps across the parts: {gaps:?}");
    let duration = j["forces"]["duration_s"].as_f64().expect("duration");
    assert!((duration - 12.0).abs() < 0.01, "duration {duration} s");
}
