//! `reflex bench latency`, briefly: a few thousand round trips per hop and
//! two seconds of the realtime chains. Shape and consistency of the figures
//! only; never an absolute time.

use std::process::{Command, Output};

use serde_json::Value;

use crate::support::{lockstep_system_turn, reflex_exe};

const HOPS: [&str; 6] = [
    "floor_shm",
    "iceoryx2_raw",
    "reflex_channel",
    "reflex_event",
    "chain_wrench_to_torque",
    "chain_grip_to_joint_cmd",
];

/// Runs the bench with `extra` into a temp dir; (output, JSON, PNG path, pid).
fn bench(tag: &str, extra: &[&str]) -> (Output, Option<Value>, std::path::PathBuf, u32) {
    let dir = std::env::temp_dir().join(format!("reflex-bench-test-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let json = dir.join("lat.json");
    let png = dir.join("lat.png");
    let config = reflex_test_kit::repo::path("config/system.toml");
    let child = Command::new(reflex_exe())
        .args(["bench", "latency", "--cores", "0,1", "--samples", "2000"])
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&png)
        .arg("--config")
        .arg(&config)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run reflex bench latency");
    let pid = child.id();
    let out = child.wait_with_output().expect("bench output");
    let doc = std::fs::read_to_string(&json)
        .ok()
        .map(|t| serde_json::from_str(&t).expect("the JSON parses"));
    let kept = dir.join("kept.png");
    if png.exists() {
        std::fs::rename(&png, &kept).expect("keep the png");
    }
    (out, doc, kept, pid)
}

fn ns(h: &Value, key: &str) -> f64 {
    let v = h[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number: {h}"));
    assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    v
}

/// No iceoryx2 file of the bench's systems and no floor file is left.
fn assert_clean(pid: u32) {
    for prefix in [format!("bench{pid}"), format!("bench{pid}-sys")] {
        let left = reflex_test_kit::iox::shm_entries(&prefix);
        reflex_test_kit::iox::remove_leftovers(&prefix);
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    }
    let floor = format!("/dev/shm/reflex-bench-bench{pid}-floor");
    assert!(!std::path::Path::new(&floor).exists(), "{floor} left");
}

#[test]
fn every_hop_and_chain_has_ordered_figures_against_the_floor_and_a_histogram() {
    let _turn = lockstep_system_turn();
    let (out, doc, png, pid) = bench("all", &["--chain-seconds", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {:?}; stderr:\n{stderr}",
        out.status
    );
    assert_clean(pid);
    let doc = doc.expect("the JSON was written");
    assert_eq!(doc["cores"], serde_json::json!([0, 1]));
    assert_eq!(doc["samples"], 2000);
    for key in ["cpu_model", "kernel", "nproc"] {
        assert!(!doc["machine"][key].is_null(), "machine.{key}: {doc:#}");
    }
    let sched = doc["sched"].as_str().expect("sched is a string");
    assert!(
        sched.starts_with("SCHED_FIFO") || sched.starts_with("SCHED_OTHER ("),
        "{sched}"
    );
    let hops = doc["hops"].as_object().expect("hops");
    assert_eq!(hops.len(), HOPS.len(), "{hops:#?}");
    let floor = ns(&doc["hops"]["floor_shm"], "p50_ns");
    for name in HOPS {
        let h = &doc["hops"][name];
        let (p50, p99, p999, max) = (
            ns(h, "p50_ns"),
            ns(h, "p99_ns"),
            ns(h, "p999_ns"),
            ns(h, "max_ns"),
        );
        assert!(p50 <= p99 && p99 <= p999 && p999 <= max, "{name}: {h}");
        let ratio = h["ratio_to_floor_p50"].as_f64().expect("ratio");
        assert!(
            (ratio - p50 / floor).abs() <= 1e-9 * ratio,
            "{name}: {ratio} vs {p50}/{floor}"
        );
        assert!(h["samples"].as_u64().is_some_and(|n| n > 0), "{name}: {h}");
        if name.starts_with("chain_") {
            assert!(p50 >= floor, "{name}: a chain faster than the floor: {h}");
        } else {
            assert_eq!(h["samples"], 2000, "{name}: {h}");
        }
    }
    let r = &doc["reflex_channel_to_iceoryx2_raw"];
    let expect =
        ns(&doc["hops"]["reflex_channel"], "p50_ns") / ns(&doc["hops"]["iceoryx2_raw"], "p50_ns");
    assert!(
        (r["p50"].as_f64().expect("p50 ratio") - expect).abs() < 1e-9,
        "{r}"
    );
    assert!(
        r["p99"].as_f64().is_some_and(|v| v.is_finite() && v > 0.0),
        "{r}"
    );
    // Every service of the chains reported a scheduling policy.
    let services = doc["sched_detail"]["services"]
        .as_object()
        .expect("services");
    for s in [
        "sim",
        "jr3-reader",
        "master-rt",
        "force-reflection",
        "merlin-link",
    ] {
        assert!(
            services
                .get(s)
                .and_then(Value::as_str)
                .is_some_and(|p| p.starts_with("SCHED_")),
            "{s}: {services:?}"
        );
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in HOPS {
        assert!(stdout.contains(name), "{name} not in the table:\n{stdout}");
    }
    // A PNG of the stated size: the IHDR chunk's width and height.
    let bytes = std::fs::read(&png).expect("the PNG was written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    assert_eq!((be(16), be(20)), (1400, 850));
    assert!(
        bytes.len() > 10_000,
        "a nearly empty PNG: {} bytes",
        bytes.len()
    );
    let _ = std::fs::remove_dir_all(png.parent().expect("dir"));
}

#[test]
fn no_rt_says_so_and_bad_arguments_are_usage_errors() {
    // Busy-polling peers on both cores: no other system beside them.
    let turn = lockstep_system_turn();
    let (out, doc, png, pid) = bench("nort", &["--no-rt", "--no-chains"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_clean(pid);
    let doc = doc.expect("the JSON was written");
    assert_eq!(doc["sched"], "SCHED_OTHER (--no-rt)");
    assert_eq!(
        doc["sched_detail"]["floor_shm"]["peer"],
        "pinned=1 fifo=0 locked=0"
    );
    assert_eq!(doc["hops"].as_object().map(|h| h.len()), Some(4), "{doc:#}");
    let _ = std::fs::remove_dir_all(png.parent().expect("dir"));
    drop(turn);

    for (args, says) in [
        (&["--cores", "0"][..], "--cores"),
        (&["--cores", "1,1"][..], "--cores"),
        (&["--samples", "5"][..], "--samples"),
        (&["--chain-seconds=0"][..], "--chain-seconds"),
    ] {
        let out = Command::new(reflex_exe())
            .args(["bench", "latency"])
            .args(args)
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
