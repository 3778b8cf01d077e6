//! End-to-end recording: a 10 s lockstep run at 1 kHz through `reflex up`
//! with the fixture services records every channel with zero `seq` gaps.
//! The MCAP is opened with the mcap crate's reader (schemas, topics, counts,
//! seq continuity), then checked independently by Python's `mcap` +
//! `mcap-ros2-support` (tests/python/check_mcap.py) when those are installed.
//! A lockstep run of the shipped system is checked for its one clock and
//! its ROS 2 profile details (QoS metadata, `/tf_static`), and a logger
//! killed mid-run for what its file keeps.

use crate::support;
use crate::support::faults::sim_tick;
use crate::support::recorded::{header_seq, reader_buffer};
use reflex_test_kit::seq::lockstep_seq_breaks;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use support::{GENEROUS, TempSystem, fixture};

/// Lockstep ticks of the run: 10 s of simulated time at 1 kHz.
const TICKS: u64 = 10_000;

/// `reflex up` with recording; SIGTERM (then SIGKILL) if the test ends early.
struct Up {
    child: Option<Child>,
    log: std::path::PathBuf,
}

impl Up {
    fn start(sys: &TempSystem, record: &Path) -> Up {
        Self::start_with(sys, record, &[])
    }

    /// With `extra` arguments; stdout (the summary) goes to `up-record.stdout`.
    fn start_with(sys: &TempSystem, record: &Path, extra: &[&std::ffi::OsStr]) -> Up {
        let log = sys.dir.join("up-record.stderr");
        let stderr = std::fs::File::create(&log).expect("create log");
        let stdout = std::fs::File::create(sys.dir.join("up-record.stdout")).expect("stdout");
        let child = Command::new(support::reflex_exe())
            .arg("up")
            .arg("--config")
            .arg(&sys.config)
            .arg("--record")
            .arg(record)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .expect("spawn reflex up");
        Up {
            child: Some(child),
            log,
        }
    }

    fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = child.try_wait() {
                self.child = None;
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if let Some(child) = self.child.take() {
            support::stop_child(child);
        }
    }
}

/// The logger first (it must subscribe before anything publishes), then a
/// lockstep source of exactly TICKS ticks and a transformer fed by it.
fn body() -> String {
    format!(
        r#"[supervisor]
startup_timeout_s = 60.0
stop_grace_s = 10.0

[[services]]
name = "logger"
builtin = "logger"
watchdog = {{ heartbeat_timeout_s = 5.0 }}

[[services]]
name = "source"
exe = "{src}"
args = ["--max-ticks", "{TICKS}"]
depends_on = ["logger"]
watchdog = {{ heartbeat_timeout_s = 5.0 }}

[[services]]
name = "transformer"
exe = "{xf}"
depends_on = ["source"]
watchdog = {{ heartbeat_timeout_s = 5.0 }}
"#,
        src = fixture("fixture-source").display(),
        xf = fixture("fixture-transformer").display(),
    )
}

fn python_with_mcap() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2.decoder"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn lockstep_run_records_every_channel_without_seq_gaps() {
    let help = Command::new(support::reflex_exe())
        .args(["up", "--help"])
        .output()
        .expect("run reflex");
    assert!(
        help.status.success(),
        "`reflex up` is not available in this build (tools/reflex/main.rs must dispatch \
         `up`, `down`, `status` and `service`): {}",
        String::from_utf8_lossy(&help.stderr)
    );
    let _turn = support::lockstep_system_turn();
    let sys = TempSystem::new("rec", "lockstep", &body());
    let record = sys.dir.join("run.mcap");
    let mut up = Up::start(&sys, &record);

    // The source is the lockstep clock: after TICKS steps it reports that it
    // finished the run and exits, and the supervisor ends the run cleanly
    // (the transformer and the logger drain what was already sent to them).
    let code = up.wait_exit(GENEROUS);
    assert_eq!(code, Some(0), "reflex up: {}", up.log_text());

    let bytes = std::fs::read(&record)
        .unwrap_or_else(|e| panic!("{}: {e}\n{}", record.display(), up.log_text()));
    let summary = mcap::Summary::read(&bytes)
        .expect("readable summary")
        .expect("the logger finished the file on SIGTERM");
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "ros2msg", "{}", ch.topic);
        assert_eq!(ch.message_encoding, "cdr", "{}", ch.topic);
        schemas.insert(ch.topic.clone(), schema.name.clone());
    }
    // Every registry channel of this system is in the file, with its schema.
    for (topic, schema) in [
        ("/hw/freflex/io", "reflex_msgs/msg/FreflexIo"),
        ("/hw/freflex/motor", "reflex_msgs/msg/MotorCommand"),
        ("/hw/jr3/raw", "reflex_msgs/msg/Jr3Raw"),
        ("/master/freflex/state", "reflex_msgs/msg/MasterState"),
        ("/master/freflex/torque", "reflex_msgs/msg/MasterTorque"),
        ("/teleop/merlin/command", "reflex_msgs/msg/TeleopCommand"),
        ("/slave/merlin/wrench", "reflex_msgs/msg/Wrench"),
        ("/slave/merlin/state", "reflex_msgs/msg/SlaveState"),
        ("/system/state", "reflex_msgs/msg/SystemState"),
        ("/system/health/logger", "reflex_msgs/msg/Health"),
        ("/system/health/source", "reflex_msgs/msg/Health"),
        ("/system/health/transformer", "reflex_msgs/msg/Health"),
        ("/sim/truth", "reflex_msgs/msg/SimTruth"),
        ("/slave/merlin/joint_states", "sensor_msgs/msg/JointState"),
        ("/slave/merlin/mrf_pose", "geometry_msgs/msg/PoseStamped"),
        (
            "/slave/merlin/wrench_crf",
            "geometry_msgs/msg/WrenchStamped",
        ),
        ("/master/freflex/joint_states", "sensor_msgs/msg/JointState"),
        ("/master/freflex/grip_pose", "geometry_msgs/msg/PoseStamped"),
        ("/teleop/merlin/twist", "geometry_msgs/msg/TwistStamped"),
        ("/sim/contact_wrench_crf", "geometry_msgs/msg/WrenchStamped"),
        ("/sim/hand_wrench", "geometry_msgs/msg/WrenchStamped"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/system/events", "reflex_msgs/msg/SystemEvent"),
    ] {
        assert_eq!(
            schemas.get(topic).map(String::as_str),
            Some(schema),
            "{topic} in {schemas:#?}"
        );
    }

    // Counts and seq continuity, message by message.
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("message stream") {
        let m = m.expect("every message decodes");
        assert_eq!(&m.data[..4], &[0, 1, 0, 0], "{}", m.channel.topic);
        let topic = m.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        let schema = &schemas[&topic];
        if schema.starts_with("reflex_msgs/msg/") && schema != "reflex_msgs/msg/SystemEvent" {
            let seq = header_seq(&topic, &m.data);
            seqs.entry(topic).or_default().push(seq);
        }
    }
    // Here the transformer starts while the source already ticks (no start
    // order holds the clock as in the system), so the logger may attach to
    // a publisher late; that loss, and no other, is allowed and printed.
    let mut gaps: Vec<String> = Vec::new();
    let mut late_missed: BTreeMap<&str, u64> = BTreeMap::new();
    for (topic, seqs) in &seqs {
        let (breaks, late) = lockstep_seq_breaks(seqs, reader_buffer(topic));
        gaps.extend(breaks.into_iter().map(|b| format!("{topic}: {b}")));
        if late > 0 {
            println!("{topic}: the logger attached late and missed {late} samples");
            late_missed.insert(topic, late);
        }
    }
    assert!(gaps.is_empty(), "seq gaps: {gaps:#?}");
    for topic in [
        "/hw/jr3/raw",
        "/slave/merlin/wrench",
        "/slave/merlin/wrench_crf",
    ] {
        // The CRF view is derived from each wrench sample.
        let source = topic.trim_end_matches("_crf");
        let missed = late_missed.get(source).copied().unwrap_or(0);
        assert_eq!(
            counts.get(topic).map(|n| n + missed),
            Some(TICKS),
            "{topic}: {counts:#?}"
        );
    }
    // Every 1 kHz sample from tick 0 on, to the last tick.
    for topic in ["/hw/jr3/raw", "/slave/merlin/wrench"] {
        let recorded = &seqs[topic];
        assert_eq!(recorded.first(), Some(&0), "{topic}");
        assert_eq!(recorded.last(), Some(&(TICKS - 1)), "{topic}");
    }
    for topic in [
        "/system/state",
        "/system/health/logger",
        "/system/health/source",
        "/system/health/transformer",
        "/system/events",
    ] {
        assert!(
            counts.get(topic).is_some_and(|&n| n > 0),
            "{topic}: {counts:#?}"
        );
    }

    if python_with_mcap() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_mcap.py");
        let out = Command::new("python3")
            .arg(&script)
            .arg(&record)
            .args(["--view", "/slave/merlin/wrench_crf"])
            .output()
            .expect("run python3");
        assert!(
            out.status.success(),
            "check_mcap.py failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        // CI installs the readers and sets this, so the independent decode
        // can never be skipped there unnoticed.
        assert!(
            std::env::var_os("REFLEX_REQUIRE_PYTHON_MCAP").is_none(),
            "REFLEX_REQUIRE_PYTHON_MCAP is set but python3 cannot import mcap and mcap_ros2"
        );
        println!(
            "notice: python3 with the PyPI packages mcap and mcap-ros2-support is not available; \
             skipping the independent decode (pip install mcap mcap-ros2-support)"
        );
    }
}

/// A lockstep run of the shipped system (`let-go.toml`: 3 s, both arms
/// moving) is on one clock, physics time, and carries the ROS 2 profile's
/// details; checked by the independent Python readers.
#[test]
fn lockstep_recording_is_on_physics_time_with_the_ros2_profile() {
    let sys = support::shipped_system("onetime", |s| s);
    let record = sys.dir.join("let-go.mcap");
    let scenario = reflex_test_kit::repo::path("config/scenarios/let-go.toml");
    let run = support::recorded::run_up(&sys, &scenario, &record);
    assert_eq!(run.code, Some(0), "reflex up: {}", run.log);

    // The same with the mcap crate alone, so this holds without Python too.
    let bytes = std::fs::read(&record).expect("recording");
    let (mut first, mut last) = (u64::MAX, 0);
    for m in mcap::MessageStream::new(&bytes).expect("message stream") {
        let m = m.expect("every message decodes");
        assert_eq!(m.log_time, m.publish_time, "{}", m.channel.topic);
        assert!(
            m.channel.metadata.contains_key("offered_qos_profiles"),
            "{}",
            m.channel.topic
        );
        if !m.channel.topic.starts_with("/system/") {
            first = first.min(m.log_time);
            last = last.max(m.log_time);
        }
    }
    // 3 s of 1 ms ticks, from tick 0.
    assert_eq!(first, 0);
    assert!(
        (2_999_000_000..=3_000_000_000).contains(&last),
        "last log_time {last} ns"
    );

    if python_with_mcap() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_mcap.py");
        let out = Command::new("python3")
            .arg(&script)
            .arg(&record)
            .args([
                "--lockstep-duration",
                "3.0",
                "--tick-s",
                "0.001",
                "--tf-tree",
            ])
            .args(["--view", "/tf", "--view", "/tf_static"])
            .output()
            .expect("run python3");
        assert!(
            out.status.success(),
            "check_mcap.py failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        assert!(
            std::env::var_os("REFLEX_REQUIRE_PYTHON_MCAP").is_none(),
            "REFLEX_REQUIRE_PYTHON_MCAP is set but python3 cannot import mcap and mcap_ros2"
        );
        println!("notice: python3 with mcap and mcap-ros2-support is not available; skipping");
    }
}

/// `kill -9` of the logger mid-run (teleop-wall, lockstep, the shipped
/// system): the file it leaves is readable up to its last chunk, every
/// `sim/truth` sample in it without a gap; the restarted logger continues in
/// `NAME.1.mcap` instead of overwriting it, and that part records the fault
/// with its reason; `reflex up` lists both parts and what they hold.
#[test]
fn a_killed_logger_leaves_a_readable_file_and_the_run_continues_in_a_new_part() {
    let sys = support::shipped_system("logkill", |s| s);
    let record = sys.dir.join("teleop.mcap");
    let scenario = reflex_test_kit::repo::path("config/scenarios/teleop-wall.toml");
    let _turn = support::lockstep_system_turn();
    let mut up = Up::start_with(
        &sys,
        &record,
        &["--scenario".as_ref(), scenario.as_os_str()],
    );
    // In steady contact (6 s of the 12 s run): past the first chunks, which
    // end every 500 ms of wall time (1.5–3 s of lockstep time).
    let st = sys.wait_status("6 s of simulated time", |st| sim_tick(st) >= 6000);
    let killed_at = sim_tick(&st);
    let logger = support::service(&st, "logger")["pid"]
        .as_u64()
        .expect("logger pid");
    // SAFETY: kill(2) of a process of this test's system.
    let killed = unsafe { libc::kill(logger as libc::pid_t, libc::SIGKILL) };
    assert_eq!(killed, 0, "kill -9 logger (pid {logger})");
    let code = up.wait_exit(support::recorded::RUN_LIMIT);
    assert_eq!(
        code,
        Some(1),
        "a dead logger faults the run (exit 1): {}",
        up.log_text()
    );
    let summary = std::fs::read_to_string(sys.dir.join("up-record.stdout")).unwrap_or_default();

    // The cut-off file, with the mcap crate: everything before the cut.
    let bytes = std::fs::read(&record).expect("the first part stays");
    let mut seqs = Vec::new();
    let mut messages = 0u64;
    for m in mcap::MessageStream::new(&bytes).expect("message stream") {
        let Ok(m) = m else { break };
        messages += 1;
        if m.channel.topic == "/sim/truth" {
            let t: reflex_logger::decoded::SimTruth =
                reflex_logger::cdr::decode(&m.data).expect("sim/truth decodes");
            seqs.push(t.header.seq);
        }
    }
    // A kill loses what its last chunk had not yet written: at most a chunk
    // period (500 ms) of wall time, here 1.5–3 s of lockstep time.
    println!(
        "killed at {killed_at} sim ticks or later; {} sim/truth samples kept, {messages} messages",
        seqs.len()
    );
    assert!(
        seqs.len() >= 3000,
        "{} sim/truth samples before the kill at {killed_at} ticks",
        seqs.len()
    );
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "sim/truth without gaps up to the cut"
    );
    assert!(
        summary.contains(&format!(
            "recording       {} (cut off after its last complete chunk: {messages} messages readable",
            record.display()
        )),
        "{summary}"
    );
    let next = sys.dir.join("teleop.1.mcap");
    assert!(
        summary.contains(&format!("                  {} (", next.display())),
        "{summary}"
    );
    let part = reflex_logger::parts::inspect(&next).expect("the continuation");
    assert!(part.complete, "the restarted logger finished its part");
    let mut fault = None;
    let bytes = std::fs::read(&next).expect("continuation");
    for m in mcap::MessageStream::new(&bytes).expect("message stream") {
        let m = m.expect("a finished part decodes whole");
        if m.channel.topic == "/system/events" {
            let e: reflex_logger::events::SystemEvent =
                reflex_logger::cdr::decode(&m.data).expect("event decodes");
            if e.kind == "fault" {
                fault = Some(e.reason);
            }
        }
    }
    // Whichever detection came first latched it: waitpid's exit or the
    // node scan's dead node (a loaded machine can make the scan win).
    let fault = fault.expect("the continuation records the fault");
    assert!(
        fault == "service logger exited: killed by signal 9 (SIGKILL)"
            || fault.starts_with("service logger: node dead (pid "),
        "{fault}"
    );

    // Python's reader, independently: the cut-off file up to its last chunk.
    if python_with_mcap() {
        let script = r#"
import sys
from mcap.stream_reader import StreamReader
from mcap.records import Message
n = 0
try:
    for r in StreamReader(open(sys.argv[1], "rb")).records:
        n += isinstance(r, Message)
except Exception:
    pass  # the cut: everything before it was counted
print(n)
"#;
        let out = Command::new("python3")
            .args(["-c", script])
            .arg(&record)
            .output()
            .expect("run python3");
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            messages.to_string(),
            "python reads as many messages: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        assert!(
            std::env::var_os("REFLEX_REQUIRE_PYTHON_MCAP").is_none(),
            "REFLEX_REQUIRE_PYTHON_MCAP is set but python3 cannot import mcap"
        );
    }
}
