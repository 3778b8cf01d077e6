//! `reflex bench lockstep` end to end: the JSON has every key, every figure
//! is finite and positive, the isolation cost is the ratio of the two
//! throughputs, and the in-process loop's physics is the multi-process
//! loop's: the same steady contact force. No assertion on speed.

use crate::support;

use serde_json::Value;

/// teleop-wall with shorter segments (rest 0.2 s, engage 0.3 s, push 1 s,
/// hold 3 s): steady contact by the last tenth of its 4.5 s.
fn short_teleop_wall() -> String {
    let mut text = support::teleop::scenario_text("teleop-wall");
    for (from, to) in [
        ("duration_s = 1.0\n", "duration_s = 0.3\n"),
        ("duration_s = 0.5\n", "duration_s = 0.2\n"),
        ("duration_s = 2.0\n", "duration_s = 1.0\n"),
        ("duration_s = 8.5\n", "duration_s = 3.0\n"),
    ] {
        assert_eq!(
            text.matches(from).count(),
            1,
            "teleop-wall has one `{from}`"
        );
        text = text.replace(from, to);
    }
    text
}

fn figure(v: &Value, path: &[&str]) -> f64 {
    let mut at = v;
    for key in path {
        at = at
            .get(key)
            .unwrap_or_else(|| panic!("JSON has no `{}`: {v}", path.join(".")));
    }
    let x = at
        .as_f64()
        .unwrap_or_else(|| panic!("`{}` is not a number: {at}", path.join(".")));
    assert!(x.is_finite() && x > 0.0, "`{}` = {x}", path.join("."));
    x
}

#[test]
fn bench_lockstep_reports_both_loops_and_their_physics_agree() {
    let _turn = support::lockstep_system_turn();
    let sys = support::shipped_system("benchls", |s| s);
    let scenario = support::teleop::write_scenario(&sys, "short-wall", &short_teleop_wall());
    let json = sys.dir.join("bench.json");
    let out = sys.reflex(&[
        "bench",
        "lockstep",
        "--scenario",
        scenario.to_str().expect("utf-8 path"),
        "--ticks",
        "4500",
        "--json",
        json.to_str().expect("utf-8 path"),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "bench failed: {stdout}\n{stderr}");
    println!("{stdout}");
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("the JSON file"))
            .expect("valid JSON");

    assert_eq!(report["ticks"], 4500, "{report}");
    let mut rates = Vec::new();
    for side in ["multi_process", "in_process"] {
        let ticks_per_s = figure(&report, &[side, "ticks_per_s"]);
        let rtf = figure(&report, &[side, "realtime_factor"]);
        // 1 kHz: the real-time factor is ticks/s × 1 ms.
        assert!(
            (rtf - ticks_per_s * 1e-3).abs() <= 1e-9 * rtf,
            "{side}: {rtf} vs {ticks_per_s}"
        );
        rates.push(ticks_per_s);
    }
    let cost = figure(&report, &["isolation_cost"]);
    assert!(
        (cost - rates[1] / rates[0]).abs() <= 1e-9 * cost,
        "isolation_cost {cost} is not {} / {}",
        rates[1],
        rates[0]
    );

    // Steady contact in both runs (teleop-wall holds ≈ 15 N), the same to 1 %.
    let multi = figure(&report, &["multi_process", "steady_contact_force_n"]);
    let inproc = figure(&report, &["in_process", "steady_contact_force_n"]);
    assert!(
        multi > 5.0,
        "no steady contact in the multi-process run: {multi} N"
    );
    assert!(
        (multi - inproc).abs() <= 0.01 * multi,
        "steady contact force: multi-process {multi:.4} N, in-process {inproc:.4} N"
    );
}
