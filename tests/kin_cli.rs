//! `reflex kin` end to end: the built executable against the shipped arm files.

use std::io::Write;
use std::process::{Command, Stdio};

use serde_json::Value;

struct Output {
    code: i32,
    stdout: String,
    stderr: String,
}

fn reflex(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_reflex"))
        .args(args)
        // Arm names resolve to config/arms/ under the working directory.
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn reflex");
    let mut pipe = child.stdin.take().expect("stdin is piped");
    let input = stdin.unwrap_or("").to_owned();
    // Written from a thread so a large input cannot deadlock against stdout.
    // A write error only means reflex exited before reading all of its input
    // (an error case); what it printed is checked by the caller.
    let writer = std::thread::spawn(move || {
        let _ = pipe.write_all(input.as_bytes());
    });
    let output = child.wait_with_output().expect("reflex runs");
    writer.join().expect("writer thread");
    Output {
        code: output.status.code().expect("exited, not killed"),
        stdout: String::from_utf8(output.stdout).expect("utf-8 stdout"),
        stderr: String::from_utf8(output.stderr).expect("utf-8 stderr"),
    }
}

fn json(text: &str) -> Value {
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

fn fk(arm: &str, q_deg: &[f64]) -> Value {
    let q: Vec<String> = q_deg.iter().map(|v| v.to_string()).collect();
    let mut args = vec!["kin", "fk", arm, "--deg"];
    args.extend(q.iter().map(String::as_str));
    let out = reflex(&args, None);
    assert_eq!(out.code, 0, "stderr: {}", out.stderr);
    json(&out.stdout)
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

fn matrix(value: &Value) -> Vec<Vec<f64>> {
    value
        .as_array()
        .expect("rows")
        .iter()
        .map(numbers)
        .collect()
}

/// Exit code 2 with exactly one line on stderr that mentions `needle`.
fn assert_usage_error(out: &Output, needle: &str) {
    assert_eq!(out.code, 2, "stderr: {}", out.stderr);
    let message = out.stderr.trim_end();
    assert!(
        !message.is_empty() && !message.contains('\n'),
        "{message:?}"
    );
    assert!(message.contains(needle), "{message:?} lacks {needle:?}");
}

#[test]
fn merlin_zero_pose_puts_the_wrist_at_the_paper_position() {
    let out = fk("merlin", &[0.0; 6]);
    assert_eq!(out["arm"], "merlin");
    let t = matrix(&out["T"]);
    assert_eq!(t.len(), 4);
    let expected = [34.625, 11.9, 0.0];
    for (row, want) in t.iter().zip(expected) {
        assert!((row[3] - want).abs() < 1e-9, "{t:?}");
    }
    assert_eq!(t[3], vec![0.0, 0.0, 0.0, 1.0]);
    assert_eq!(out["within_limits"], true);
    let j0 = matrix(&out["J0"]);
    assert_eq!(j0.len(), 6);
    assert!(j0.iter().all(|row| row.len() == 6));
    // Joint 1 spins the wrist about z0: v = z0 × p = (−11.9, 34.625, 0) in/rad.
    assert!((j0[0][0] + 11.9).abs() < 1e-9 && (j0[1][0] - 34.625).abs() < 1e-9);
    assert_eq!(numbers(&out["euler_zyx_deg"]).len(), 3);
    // Stretched elbow (θ3 = 0) is singular.
    assert!(out["manipulability"].as_f64().expect("number").abs() < 1e-9);
}

#[test]
fn freflex_takes_seven_angles() {
    let out = fk("freflex", &[-5.0, 40.0, 10.0, -60.0, 20.0, 90.0, 5.0]);
    assert_eq!(numbers(&out["q_deg"]).len(), 7);
    let j0 = matrix(&out["J0"]);
    assert_eq!(j0.len(), 6);
    assert!(j0.iter().all(|row| row.len() == 7));
    assert_eq!(out["within_limits"], true);
    assert!(out["cond"].as_f64().expect("finite condition number") >= 1.0);
    assert!(out["manipulability"].as_f64().expect("number") > 0.0);

    // A path works as well as a name.
    let by_path = reflex(
        &[
            "kin",
            "fk",
            "config/arms/freflex.toml",
            "--deg",
            "-5",
            "40",
            "10",
            "-60",
            "20",
            "90",
            "5",
        ],
        None,
    );
    assert_eq!(by_path.code, 0, "{}", by_path.stderr);
    assert_eq!(json(&by_path.stdout), out);
}

/// Deterministic pseudo-random angles without extra dev-dependencies.
fn lcg_angles(state: &mut u64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            *state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // 1/100 degree steps in [-150, 150).
            ((*state >> 33) % 30000) as f64 / 100.0 - 150.0
        })
        .collect()
}

#[test]
fn jsonl_agrees_with_single_shot() {
    let mut state = 7;
    let inputs: Vec<Vec<f64>> = (0..1200).map(|_| lcg_angles(&mut state, 6)).collect();
    let stdin: String = inputs
        .iter()
        .map(|q| format!("{}\n", serde_json::json!({ "q_deg": q })))
        .collect();
    let out = reflex(&["kin", "fk", "merlin", "--jsonl"], Some(&stdin));
    assert_eq!(out.code, 0, "{}", out.stderr);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert_eq!(lines.len(), inputs.len());
    for (index, q) in inputs.iter().enumerate().step_by(100) {
        let streamed = json(lines[index]);
        let single = fk("merlin", q);
        assert!(
            agree(&streamed, &single),
            "line {}: {streamed} vs {single}",
            index + 1
        );
    }
}

/// Same keys and values; numbers to 1e-12 (relative). serde_json without
/// `float_roundtrip` may parse a decimal one ulp away from `str::parse`, so
/// the JSON-lines input can differ from `--deg` in the last bit.
fn agree(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().expect("f64"), y.as_f64().expect("f64"));
            (x - y).abs() <= 1e-12 * (1.0 + x.abs().max(y.abs()))
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(x, y)| agree(x, y))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(key, value)| y.get(key).is_some_and(|other| agree(value, other)))
        }
        _ => a == b,
    }
}

#[test]
fn bad_input_is_a_one_line_error_with_exit_code_2() {
    let wrong_count = reflex(&["kin", "fk", "merlin", "--deg", "0", "0", "0"], None);
    assert_usage_error(&wrong_count, "6 joints");
    let wrong_count = reflex(
        &[
            "kin", "fk", "freflex", "--deg", "0", "0", "0", "0", "0", "0",
        ],
        None,
    );
    assert_usage_error(&wrong_count, "7 joints");

    let unknown = reflex(&["kin", "fk", "puma", "--deg", "0"], None);
    assert_usage_error(&unknown, "puma");

    let bad_number = reflex(
        &[
            "kin", "fk", "merlin", "--deg", "0", "0", "x1", "0", "0", "0",
        ],
        None,
    );
    assert_usage_error(&bad_number, "x1");

    let not_finite = reflex(
        &[
            "kin", "fk", "merlin", "--deg", "0", "0", "nan", "0", "0", "0",
        ],
        None,
    );
    assert_usage_error(&not_finite, "not finite");

    let stdin = "{\"q_deg\": [0,0,0,0,0,0]}\n{\"q_deg\": [1,2,3,4,5,6]}\n{\"q_deg\": [1,2,\n";
    let bad_line = reflex(&["kin", "fk", "merlin", "--jsonl"], Some(stdin));
    assert_usage_error(&bad_line, "line 3");
    // The good lines before it were still written.
    assert_eq!(bad_line.stdout.lines().count(), 2);

    let short_line = reflex(
        &["kin", "fk", "merlin", "--jsonl"],
        Some("{\"q_deg\": [1,2]}\n"),
    );
    assert_usage_error(&short_line, "line 1");

    let ik_on_freflex = reflex(&["kin", "ik", "freflex", "--pose-json", "-"], Some("{}"));
    assert_usage_error(&ik_on_freflex, "7 joints");
}

#[test]
fn out_of_limit_angles_are_computed_but_flagged() {
    let out = fk("merlin", &[170.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(out["within_limits"], false);
    let t = matrix(&out["T"]);
    // Rz(170°) applied to the zero pose.
    let (s, c) = 170f64.to_radians().sin_cos();
    assert!((t[0][3] - (c * 34.625 - s * 11.9)).abs() < 1e-9);
    assert!((t[1][3] - (s * 34.625 + c * 11.9)).abs() < 1e-9);
}

fn contains_q(ik: &Value, q: &[f64]) -> bool {
    ik["solutions"]
        .as_array()
        .expect("solutions")
        .iter()
        .any(|s| {
            numbers(&s["q_deg"])
                .iter()
                .zip(q)
                .all(|(a, b)| (a - b).abs() < 1e-6)
        })
}

#[test]
fn ik_inverts_fk() {
    let q = [30.0, -60.0, 25.0, 40.0, -35.0, 120.0];
    let forward = fk("merlin", &q);
    let pose = serde_json::json!({ "T": forward["T"] }).to_string();
    let out = reflex(&["kin", "ik", "merlin", "--pose-json", "-"], Some(&pose));
    assert_eq!(out.code, 0, "{}", out.stderr);
    let ik = json(&out.stdout);
    assert_eq!(ik["reachability"], "reachable");
    assert!(contains_q(&ik, &q), "{ik}");
    let rejected = ik["rejected_by_limits"].as_u64().expect("count");
    assert!(rejected < 8);

    // From a file, as position + Euler angles, sorted towards q.
    let t = matrix(&forward["T"]);
    let pose = serde_json::json!({
        "position": [t[0][3], t[1][3], t[2][3]],
        "euler_zyx_deg": forward["euler_zyx_deg"],
    });
    let path = std::env::temp_dir().join(format!("reflex-kin-cli-{}.json", std::process::id()));
    std::fs::write(&path, pose.to_string()).expect("write pose file");
    let q_text: Vec<String> = q.iter().map(|v| v.to_string()).collect();
    let mut args = vec![
        "kin",
        "ik",
        "merlin",
        "--pose-json",
        path.to_str().expect("utf-8 path"),
    ];
    args.push("--current-deg");
    args.extend(q_text.iter().map(String::as_str));
    let out = reflex(&args, None);
    std::fs::remove_file(&path).expect("remove pose file");
    assert_eq!(out.code, 0, "{}", out.stderr);
    let ik = json(&out.stdout);
    let solutions = ik["solutions"].as_array().expect("solutions");
    let first = numbers(&solutions[0]["q_deg"]);
    assert!(
        first.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6),
        "{first:?}"
    );
    let distances: Vec<f64> = solutions
        .iter()
        .map(|s| s["distance_deg"].as_f64().expect("number"))
        .collect();
    assert!(distances.windows(2).all(|w| w[0] <= w[1]));
    for s in solutions {
        assert!(["left", "right"].contains(&s["shoulder"].as_str().expect("label")));
        assert!(["up", "down"].contains(&s["elbow"].as_str().expect("label")));
        assert!(["flip", "no_flip"].contains(&s["wrist"].as_str().expect("label")));
    }
}

#[test]
fn ik_reports_unreachable_and_rejects_bad_poses() {
    let far = r#"{"position": [60, 0, 0], "euler_zyx_deg": [0, 0, 0]}"#;
    let out = reflex(&["kin", "ik", "merlin", "--pose-json", "-"], Some(far));
    assert_eq!(out.code, 0, "{}", out.stderr);
    let ik = json(&out.stdout);
    assert_eq!(ik["reachability"], "outside_elbow_range");
    assert_eq!(ik["in_workspace"], false);
    assert!(ik["solutions"].as_array().expect("solutions").is_empty());

    let not_rotation = r#"{"T": [[2,0,0,30],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#;
    let out = reflex(
        &["kin", "ik", "merlin", "--pose-json", "-"],
        Some(not_rotation),
    );
    assert_usage_error(&out, "not a rotation");

    let both = r#"{"T": [[1,0,0,30],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "position": [1,2,3]}"#;
    let out = reflex(&["kin", "ik", "merlin", "--pose-json", "-"], Some(both));
    assert_usage_error(&out, "either");

    let out = reflex(
        &[
            "kin",
            "ik",
            "merlin",
            "--pose-json",
            "-",
            "--current-deg",
            "0",
            "0",
        ],
        Some(far),
    );
    assert_usage_error(&out, "6 angles");
}
