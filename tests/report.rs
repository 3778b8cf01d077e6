//! `reflex report` on a recording of wall-contact.toml: every PNG written at
//! the stated size, report.html showing them all, and the summary's steady
//! contact force at the NTRFC level K_R v / K_F the scenario implies.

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
    let report = Command::new(support::reflex_exe())
        .arg("report")
        .arg(&record)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .output()
        .expect("run reflex report");
    let stderr = String::from_utf8_lossy(&report.stderr);
    assert!(report.status.success(), "reflex report failed: {stderr}");
    let j: Value = serde_json::from_slice(&report.stdout).unwrap_or_else(|e| {
        panic!(
            "--json prints JSON ({e}): {}",
            String::from_utf8_lossy(&report.stdout)
        )
    });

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
}
