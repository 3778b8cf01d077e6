//! The logger in-process: publisher threads feed every channel over iceoryx2
//! (own system prefix, lockstep delivery), the logger records, the file is
//! read back with the mcap crate.

use reflex_kinematics::arm::ArmSpec;
use reflex_logger::cdr;
use reflex_logger::events::SystemEvent;
use reflex_logger::ros2::{JointState, PoseStamped, TfMessage, TwistStamped};
use reflex_logger::{Logger, RecordingPlan};
use reflex_msgs::{
    FreflexIo, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque, MotorCommand, Sample,
    SimTruth, SlaveState, SystemMode, SystemState, TeleopCommand, Wrench,
};
use reflex_runtime::ClockMode;
use reflex_runtime::channel::{Publisher, Stamp};
use reflex_runtime::node::{SystemContext, SystemNode};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

const N: u64 = 2000;

fn arm(file: &str) -> ArmSpec {
    let (text, origin) = reflex_test_kit::repo::read(&format!("config/arms/{file}"));
    ArmSpec::from_toml_str(&text, &origin).unwrap()
}

fn stamp(k: u64) -> Stamp {
    Stamp {
        tick: k,
        stamp_ns: k * 1_000_000,
        source_stamp_ns: k * 1_000_000,
    }
}

/// iceoryx2 drops what a publisher sends to a subscriber that has not yet
/// connected its side (it connects on its next receive) once the buffer is
/// full, even with blocking delivery. A fresh publisher therefore sends one
/// sample and gives the logger time to connect before the burst.
fn connect<T: Sample>(p: &mut Publisher<T>, fill: impl Fn(u64, &mut T)) {
    p.publish(stamp(0), |s| fill(0, s)).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
}

fn publish_n<T: Sample>(node: &SystemNode, n: u64, fill: impl Fn(u64, &mut T)) {
    let mut p = Publisher::<T>::new(node).unwrap();
    connect(&mut p, &fill);
    for k in 1..n {
        p.publish(stamp(k), |s| fill(k, s)).unwrap();
    }
}

#[test]
fn publisher_threads_are_recorded_completely() {
    let prefix = reflex_test_kit::iox::unique_prefix("log");
    let context = SystemContext::new(prefix, ClockMode::Lockstep);
    let dir = std::env::temp_dir().join(format!("reflex-logger-inproc-{}", std::process::id()));
    let path = dir.join("run.mcap");
    let mut plan = RecordingPlan::new(context.clone(), "logger", path.clone());
    plan.services = vec!["fixa".into(), "logger".into()];
    plan.slave_arm = Some(arm("merlin.toml"));
    plan.master_arm = Some(arm("freflex.toml"));
    let mut logger = Logger::new(plan).unwrap();

    let done = Arc::new(AtomicUsize::new(0));
    let mut threads = Vec::new();
    let spawn = |name: &'static str, body: fn(&SystemNode)| {
        let context = context.clone();
        let done = done.clone();
        std::thread::spawn(move || {
            let node = SystemNode::new(&context, name).unwrap();
            body(&node);
            done.fetch_add(1, Ordering::SeqCst);
        })
    };
    threads.push(spawn("pubslave", |node| {
        let mut state = Publisher::<SlaveState>::new(node).unwrap();
        let mut wrench = Publisher::<Wrench>::new(node).unwrap();
        let mut teleop = Publisher::<TeleopCommand>::new(node).unwrap();
        connect(&mut state, |_, s| {
            s.mrf_pose.orientation = [0.0, 0.0, 0.0, 1.0]
        });
        connect(&mut wrench, |_, _| {});
        connect(&mut teleop, |_, _| {});
        for k in 1..N {
            state
                .publish(stamp(k), |s| {
                    s.q = [0.001 * k as f64; 6];
                    s.mrf_pose.orientation = [0.0, 0.0, 0.0, 1.0];
                })
                .unwrap();
            wrench
                .publish(stamp(k), |w| w.crf.force[2] = k as f64)
                .unwrap();
            teleop
                .publish(stamp(k), |c| {
                    c.valid = k % 2 == 0;
                    c.twist.linear[0] = 0.01;
                })
                .unwrap();
        }
    }));
    threads.push(spawn("pubmaster", |node| {
        publish_n::<MasterState>(node, N, |k, s| {
            s.q[0] = 0.0005 * k as f64;
            s.grip_pose.orientation = [0.0, 0.0, 0.0, 1.0];
        });
    }));
    threads.push(spawn("pubhw", |node| {
        publish_n::<FreflexIo>(node, N, |_, _| {});
        publish_n::<MotorCommand>(node, N, |_, _| {});
        publish_n::<Jr3Raw>(node, N, |k, s| s.counts[0] = k as i32);
        publish_n::<MasterTorque>(node, N, |_, s| s.tau[1] = 0.5);
        publish_n::<SimTruth>(node, N, |_, _| {});
        // Sporadic, fewer than the channel's small buffer holds.
        publish_n::<Jr3Command>(node, 3, |_, c| c.command = Jr3Command::TARE);
    }));
    threads.push(spawn("fixa", |node| {
        publish_n::<Health>(node, 100, |k, h| {
            if k >= 50 {
                h.last_fault.set("fixa: input stale");
            }
        });
        publish_n::<SystemState>(node, 30, |k, s| {
            let (mode, transition) = match k {
                0..10 => (SystemMode::Disabled, 0),
                10..20 => (SystemMode::Engaged, 1),
                _ => (SystemMode::Fault, 2),
            };
            s.state = mode as u32;
            s.transition = transition;
            if mode == SystemMode::Fault {
                s.fault_reason.set("watchdog: fixa heartbeat late");
            }
        });
    }));
    let publishers = threads.len();
    logger
        .run_until(|| done.load(Ordering::SeqCst) == publishers)
        .unwrap();
    for t in threads {
        t.join().unwrap();
    }
    let summary = logger.finish().unwrap();
    assert_eq!(summary.lost_samples, 0);
    reflex_runtime::node::remove_system_files(&context).unwrap();

    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    let mut last_seq: BTreeMap<String, u64> = BTreeMap::new();
    let mut events = Vec::new();
    let mut twists = Vec::new();
    // Children of the /tf and /tf_static messages: how many times each was sent.
    let mut tf_frames: BTreeMap<String, u64> = BTreeMap::new();
    let mut tf_static_frames: BTreeMap<String, u64> = BTreeMap::new();
    let mut master_effort = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.log_time, m.publish_time, "{}", m.channel.topic);
        let topic = m.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        let schema = m.channel.schema.as_ref().unwrap().name.clone();
        schemas.insert(topic.clone(), schema.clone());
        if schema.starts_with("reflex_msgs/msg/") && schema != "reflex_msgs/msg/SystemEvent" {
            // Header.seq first: samples in order, none missing.
            let seq = u64::from_le_bytes(m.data[4..12].try_into().unwrap());
            let expected = last_seq.get(&topic).map_or(0, |s| s + 1);
            assert_eq!(seq, expected, "{topic}");
            last_seq.insert(topic.clone(), seq);
        }
        match topic.as_str() {
            "/system/events" => events.push(cdr::decode::<SystemEvent>(&m.data).unwrap()),
            "/teleop/merlin/twist" => twists.push(cdr::decode::<TwistStamped>(&m.data).unwrap()),
            "/tf" | "/tf_static" => {
                let into = if topic == "/tf" {
                    &mut tf_frames
                } else {
                    &mut tf_static_frames
                };
                for t in cdr::decode::<TfMessage>(&m.data).unwrap().transforms {
                    // One time base: lockstep stamps are the sample times.
                    let ns =
                        t.header.stamp.sec as u64 * 1_000_000_000 + t.header.stamp.nanosec as u64;
                    assert_eq!(ns, m.log_time, "{topic} {}", t.child_frame_id);
                    *into.entry(t.child_frame_id).or_default() += 1;
                }
            }
            "/master/freflex/joint_states" => {
                master_effort = Some(cdr::decode::<JointState>(&m.data).unwrap().effort)
            }
            "/slave/merlin/mrf_pose" => {
                let p = cdr::decode::<PoseStamped>(&m.data).unwrap();
                assert_eq!(p.header.frame_id, "crf");
                assert_eq!(p.pose.orientation.w, 1.0);
            }
            _ => {}
        }
    }
    for topic in [
        "/hw/freflex/io",
        "/hw/freflex/motor",
        "/hw/jr3/raw",
        "/master/freflex/state",
        "/master/freflex/torque",
        "/teleop/merlin/command",
        "/slave/merlin/wrench",
        "/slave/merlin/state",
        "/sim/truth",
        "/slave/merlin/joint_states",
        "/slave/merlin/mrf_pose",
        "/slave/merlin/wrench_crf",
        "/master/freflex/joint_states",
        "/master/freflex/grip_pose",
        "/teleop/merlin/twist",
        "/sim/contact_wrench_crf",
        "/sim/hand_wrench",
    ] {
        assert_eq!(counts.get(topic), Some(&N), "{topic}");
    }
    assert_eq!(counts.get("/system/health/fixa"), Some(&100));
    assert_eq!(counts.get("/system/state"), Some(&30));
    assert_eq!(counts.get("/slave/merlin/jr3_command"), Some(&3));
    assert_eq!(
        schemas.get("/slave/merlin/jr3_command").map(String::as_str),
        Some("reflex_msgs/msg/Jr3Command")
    );
    assert!(counts.get("/system/health/logger").is_some_and(|&n| n > 0));
    // /tf at most every 10 ms of sample time per arm stream, with both arms
    // once both were seen (the threads run unsynchronised, so the exact
    // count depends on how their stamps interleave).
    let tf = counts["/tf"];
    assert!((N / 10 - 1..=2 * N).contains(&tf), "/tf count {tf}");
    // The 11 frames of both arms: the fixed ones once on /tf_static, the
    // moving ones (0 → wrist) on /tf.
    assert_eq!(counts.get("/tf_static"), Some(&2));
    assert_eq!(tf_frames.len() + tf_static_frames.len(), 11);
    assert!(
        tf_static_frames.values().all(|&n| n == 1),
        "{tf_static_frames:?}"
    );
    assert_eq!(
        tf_frames.keys().map(String::as_str).collect::<Vec<_>>(),
        ["freflex/wrist", "merlin/wrist"]
    );
    // Invalid commands read as zero twist.
    assert_eq!(twists[1].twist.linear.x, 0.0);
    assert_eq!(twists[2].twist.linear.x, 0.01);
    // Effort is the commanded torque once one arrived (none before).
    assert!(
        master_effort.is_some_and(|e| e.is_empty() || e == vec![0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    );
    // Three state changes and one service fault, each once.
    let kinds: Vec<_> = events
        .iter()
        .map(|e| (e.kind.as_str(), e.source.as_str(), e.state.as_str()))
        .collect();
    assert_eq!(events.len(), 4, "{kinds:?}");
    assert!(kinds.contains(&("state", "supervisor", "disabled")));
    assert!(kinds.contains(&("state", "supervisor", "engaged")));
    let fault = events.iter().find(|e| e.kind == "fault").unwrap();
    assert_eq!(fault.reason, "watchdog: fixa heartbeat late");
    assert_eq!(fault.previous_state, "engaged");
    let sf = events.iter().find(|e| e.kind == "service_fault").unwrap();
    assert_eq!(
        (sf.source.as_str(), sf.reason.as_str()),
        ("fixa", "fixa: input stale")
    );
}
