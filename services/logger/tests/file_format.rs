//! The MCAP file itself: every message type encoded, written and read back
//! with the mcap crate's reader; a file cut off as a SIGKILL leaves it.

use mcap::sans_io::LinearReaderOptions;
use reflex_logger::cdr::{self, ENCAPSULATION_CDR_LE};
use reflex_logger::events::{self, SystemEvent};
use reflex_logger::recorder::{Recorder, TopicId};
use reflex_logger::records::{self, Rec, Recordable};
use reflex_logger::ros2::{
    JointState, PoseStamped, RosMessage, TfMessage, TwistStamped, WrenchStamped,
};
use reflex_msgs::{
    FreflexIo, Health, Jr3Raw, MasterState, MasterTorque, MotorCommand, SimTruth, SlaveState,
    SystemState, TeleopCommand, Wrench,
};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("reflex-logger-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Removes a test file, and its directory once the last test's file is gone.
fn remove_temp(path: &std::path::Path) {
    std::fs::remove_file(path).unwrap();
    if let Some(dir) = path.parent() {
        // Fails while another test's file is still there: that test removes it.
        let _ = std::fs::remove_dir(dir);
    }
}

struct Written {
    schema: String,
    topic: String,
    count: u64,
}

fn add_record<T: Recordable>(rec: &mut Recorder, topic: &str, out: &mut Vec<Written>) -> TopicId
where
    for<'a> Rec<'a, T>: Serialize,
{
    let text = records::schema_text::<T>().unwrap();
    out.push(Written {
        schema: T::SCHEMA_NAME.into(),
        topic: topic.into(),
        count: 0,
    });
    rec.add_topic(topic, T::SCHEMA_NAME, &text).unwrap()
}

fn add_ros<M: RosMessage>(rec: &mut Recorder, topic: &str, out: &mut Vec<Written>) -> TopicId {
    out.push(Written {
        schema: M::SCHEMA_NAME.into(),
        topic: topic.into(),
        count: 0,
    });
    rec.add_topic(topic, M::SCHEMA_NAME, &M::schema_text().unwrap())
        .unwrap()
}

/// Writes `n` messages of every type the logger records and reads them back.
#[test]
fn every_message_type_round_trips_through_the_file() {
    let path = temp_path("all-types.mcap");
    let mut rec = Recorder::create(&path, Duration::from_millis(50)).unwrap();
    let mut w = Vec::new();
    let t_io = add_record::<FreflexIo>(&mut rec, "/hw/freflex/io", &mut w);
    let t_motor = add_record::<MotorCommand>(&mut rec, "/hw/freflex/motor", &mut w);
    let t_jr3 = add_record::<Jr3Raw>(&mut rec, "/hw/jr3/raw", &mut w);
    let t_ms = add_record::<MasterState>(&mut rec, "/master/freflex/state", &mut w);
    let t_mt = add_record::<MasterTorque>(&mut rec, "/master/freflex/torque", &mut w);
    let t_tc = add_record::<TeleopCommand>(&mut rec, "/teleop/merlin/command", &mut w);
    let t_wr = add_record::<Wrench>(&mut rec, "/slave/merlin/wrench", &mut w);
    let t_ss = add_record::<SlaveState>(&mut rec, "/slave/merlin/state", &mut w);
    let t_sys = add_record::<SystemState>(&mut rec, "/system/state", &mut w);
    let t_h = add_record::<Health>(&mut rec, "/system/health/sim", &mut w);
    let t_st = add_record::<SimTruth>(&mut rec, "/sim/truth", &mut w);
    let t_js = add_ros::<JointState>(&mut rec, "/slave/merlin/joint_states", &mut w);
    let t_ps = add_ros::<PoseStamped>(&mut rec, "/slave/merlin/mrf_pose", &mut w);
    let t_ws = add_ros::<WrenchStamped>(&mut rec, "/slave/merlin/wrench_crf", &mut w);
    let t_tw = add_ros::<TwistStamped>(&mut rec, "/teleop/merlin/twist", &mut w);
    let t_tf = add_ros::<TfMessage>(&mut rec, "/tf", &mut w);
    w.push(Written {
        schema: events::SCHEMA_NAME.into(),
        topic: "/system/events".into(),
        count: 0,
    });
    let t_ev = rec
        .add_topic(
            "/system/events",
            events::SCHEMA_NAME,
            &events::schema_text().unwrap(),
        )
        .unwrap();

    let n = 250u64;
    let start = Instant::now();
    for k in 0..n {
        // 1 ms apart in wall and in recorded time: a chunk ends once its
        // oldest message has waited 50 ms and it spans 100 ms.
        let now = start + Duration::from_millis(k);
        let (stamp, log) = (k * 1_000_000, 1_700_000_000_000_000_000 + k * 1_000_000);
        let h = reflex_msgs::Header {
            seq: k,
            tick: k,
            stamp_ns: stamp,
            source_stamp_ns: stamp,
        };
        macro_rules! put {
            ($topic:expr, $value:expr) => {
                rec.write($topic, stamp, log, &$value, now).unwrap()
            };
        }
        let io = FreflexIo {
            header: h,
            deadman: k % 2 == 0,
            ..Default::default()
        };
        put!(t_io, io.rec());
        put!(
            t_motor,
            MotorCommand {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(
            t_jr3,
            Jr3Raw {
                header: h,
                counts: [k as i32; 6],
                status: 1
            }
            .rec()
        );
        put!(
            t_ms,
            MasterState {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(
            t_mt,
            MasterTorque {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(
            t_tc,
            TeleopCommand {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(
            t_wr,
            Wrench {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(
            t_ss,
            SlaveState {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        let mut sys = SystemState {
            header: h,
            ..Default::default()
        };
        sys.fault_reason.set("watchdog: sim heartbeat late");
        put!(t_sys, sys.rec());
        let mut health = Health {
            header: h,
            ..Default::default()
        };
        health.service.set("sim");
        put!(t_h, health.rec());
        put!(
            t_st,
            SimTruth {
                header: h,
                ..Default::default()
            }
            .rec()
        );
        put!(t_js, JointState::schema_sample());
        put!(t_ps, PoseStamped::default());
        put!(t_ws, WrenchStamped::default());
        put!(t_tw, TwistStamped::default());
        put!(t_tf, TfMessage::schema_sample());
        put!(
            t_ev,
            SystemEvent {
                kind: "state".into(),
                reason: format!("event {k}"),
                ..Default::default()
            }
        );
    }
    for x in &mut w {
        x.count = n;
    }
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    // Finished file: summary with statistics, one channel per topic.
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, n * w.len() as u64);
    assert!(
        summary.chunk_indexes.len() >= 2,
        "250 ms of messages must span several 100 ms chunks, got {}",
        summary.chunk_indexes.len()
    );
    for c in &summary.chunk_indexes {
        assert_eq!(c.compression, "zstd");
    }
    let mut by_topic: BTreeMap<String, (String, u64)> = BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(ch.message_encoding, "cdr");
        by_topic.insert(ch.topic.clone(), (schema.name.clone(), 0));
    }
    let mut decoded_event = None;
    let mut decoded_js = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(&m.data[..4], &ENCAPSULATION_CDR_LE, "{}", m.channel.topic);
        by_topic.get_mut(&m.channel.topic).unwrap().1 += 1;
        if m.channel.topic == "/system/events" && m.sequence == 8 {
            decoded_event = Some(cdr::decode::<SystemEvent>(&m.data).unwrap());
        }
        if m.channel.topic == "/slave/merlin/joint_states" && decoded_js.is_none() {
            decoded_js = Some(cdr::decode::<JointState>(&m.data).unwrap());
        }
        if m.channel.topic == "/hw/jr3/raw" {
            // Header first: seq (u64) at body offset 0; publish_time = stamp_ns.
            let seq = u64::from_le_bytes(m.data[4..12].try_into().unwrap());
            assert_eq!(m.publish_time, seq * 1_000_000);
            assert_eq!(m.log_time, 1_700_000_000_000_000_000 + seq * 1_000_000);
        }
    }
    for x in &w {
        assert_eq!(
            by_topic.get(&x.topic),
            Some(&(x.schema.clone(), x.count)),
            "{}",
            x.topic
        );
    }
    assert_eq!(decoded_event.unwrap().reason, "event 7");
    assert_eq!(decoded_js.unwrap(), JointState::schema_sample());
    remove_temp(&path);
}

/// What a SIGKILL leaves: the chunks ended so far, plus possibly a chunk cut
/// off mid-write. The reader recovers every message of the complete chunks.
#[test]
fn killed_recording_is_readable_up_to_its_last_chunk() {
    let path = temp_path("killed.mcap");
    let mut rec = Recorder::create(&path, Duration::from_millis(50)).unwrap();
    let topic = rec
        .add_topic(
            "/hw/jr3/raw",
            Jr3Raw::SCHEMA_NAME,
            &records::schema_text::<Jr3Raw>().unwrap(),
        )
        .unwrap();
    rec.flush().unwrap();
    let start = Instant::now();
    let write = |rec: &mut Recorder, k: u64| {
        let s = Jr3Raw {
            header: reflex_msgs::Header {
                seq: k,
                ..Default::default()
            },
            ..Default::default()
        };
        // All at one instant: no chunk ends by the timer.
        rec.write(topic, k, k, &s.rec(), start).unwrap();
    };
    for k in 0..300 {
        write(&mut rec, k);
    }
    rec.flush().unwrap(); // chunk 1 on disk
    let after_first = std::fs::metadata(&path).unwrap().len();
    for k in 300..500 {
        write(&mut rec, k);
    }
    rec.flush().unwrap(); // chunk 2 on disk
    for k in 500..700 {
        write(&mut rec, k); // only in memory when the process dies
    }
    // The file as the OS holds it at the moment of a SIGKILL.
    let on_disk = std::fs::read(&path).unwrap();
    drop(rec);
    remove_temp(&path);

    let recover = |bytes: &[u8]| -> Vec<u64> {
        let mut seqs = Vec::new();
        let reader = mcap::io::MessageReader::new_with_options(
            bytes,
            LinearReaderOptions::default().with_skip_end_magic(true),
        );
        for m in reader {
            match m {
                Ok(m) => seqs.push(u64::from_le_bytes(m.data[4..12].try_into().unwrap())),
                Err(_) => break,
            }
        }
        seqs
    };
    assert_eq!(recover(&on_disk), (0..500).collect::<Vec<_>>());
    // Killed while the second chunk was being written: the first survives.
    // Chunk 2's record starts where the file ended after chunk 1: opcode
    // 0x06, u64 length, body. Cut it in the middle of its body.
    let at = after_first as usize;
    assert_eq!(
        on_disk[at], 0x06,
        "a chunk record follows chunk 1's indexes"
    );
    let len = u64::from_le_bytes(on_disk[at + 1..at + 9].try_into().unwrap()) as usize;
    let cut = at + 9 + len / 2;
    assert_eq!(recover(&on_disk[..cut]), (0..300).collect::<Vec<_>>());
    // The unfinished file has no footer/summary, which readers report.
    assert!(
        mcap::Summary::read(&on_disk).is_err() || mcap::Summary::read(&on_disk).unwrap().is_none()
    );
}

/// A finished recording refuses further writes instead of panicking.
#[test]
fn writes_after_finish_are_errors() {
    let path = temp_path("finished.mcap");
    let mut rec = Recorder::create(&path, Duration::from_millis(50)).unwrap();
    let t = rec
        .add_topic(
            "/x",
            Jr3Raw::SCHEMA_NAME,
            &records::schema_text::<Jr3Raw>().unwrap(),
        )
        .unwrap();
    rec.finish().unwrap();
    let err = rec
        .write(t, 0, 0, &Jr3Raw::default().rec(), Instant::now())
        .unwrap_err();
    assert!(err.to_string().contains("already finished"), "{err}");
    rec.finish().unwrap();
    remove_temp(&path);
}

/// A chunk ends at [`CHUNK_SIZE`] of messages before its period: a lockstep
/// run records several times faster than real time, and a chunk's in-memory
/// buffer stays bounded.
#[test]
fn chunks_end_at_their_size_before_their_period() {
    use reflex_logger::recorder::CHUNK_SIZE;
    let path = temp_path("sized.mcap");
    let mut rec = Recorder::create(&path, Duration::from_secs(3600)).unwrap();
    let t = rec
        .add_topic("/blob", "a/msg/Blob", "uint8[] data\n")
        .unwrap();
    let body: Vec<u8> = (0..1024u32).map(|i| (i * 7 % 251) as u8).collect();
    let now = Instant::now();
    let n = 3 * CHUNK_SIZE / 1024;
    for k in 0..n {
        rec.write(t, k, k, &body, now).unwrap();
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    assert!(
        summary.chunk_indexes.len() >= 3,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    for c in &summary.chunk_indexes {
        assert!(c.uncompressed_size <= CHUNK_SIZE + 2048, "{c:?}");
    }
    remove_temp(&path);
}
