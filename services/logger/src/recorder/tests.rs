use super::*;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[test]
fn qos_metadata_is_rosbag2_yaml() {
    let m = channel_metadata(Durability::TransientLocal, "a/msg/B", "float64 x\n");
    let qos = &m["offered_qos_profiles"];
    assert!(qos.starts_with("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n"), "{qos}");
    assert!(qos.ends_with("  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false"), "{qos}");
    assert!(
        channel_metadata(Durability::Volatile, "a/msg/B", "float64 x\n")["offered_qos_profiles"]
            .contains("  durability: 2\n")
    );
    assert!(m["topic_type_hash"].starts_with("RIHS01_"), "{m:?}");
    assert!(
        !channel_metadata(Durability::Volatile, "a/msg/B", "x/Y y\n")
            .contains_key("topic_type_hash")
    );
}

#[test]
fn a_failed_write_cuts_the_file_back_to_its_last_complete_chunk_and_stops_recording() {
    let dir = std::env::temp_dir().join(format!("reflex-logger-full-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("full.mcap");
    let mut r = Recorder::create(&path, Duration::from_secs(3600)).unwrap();
    let t = r.add_topic("/a", "a/msg/B", "float64 x\n").unwrap();
    let now = Instant::now();
    for i in 0..100u64 {
        r.write(t, i, i, &(i as f64), now).unwrap();
    }
    r.flush().unwrap();
    let kept = r.complete_bytes();
    assert_eq!(std::fs::metadata(&path).unwrap().len(), kept);
    // The next chunk finds room for only part of itself.
    r.part.disk.capacity.store(kept + 64, Ordering::Relaxed);
    for i in 100..5_000u64 {
        r.write(t, i, i, &(i as f64 * 0.37).sin(), now).unwrap();
    }
    let e = r.flush().unwrap_err();
    let text = e.to_string();
    assert!(
        matches!(e, RecordError::Lost { kept_bytes, .. } if kept_bytes == kept),
        "{text}"
    );
    assert!(
        text.starts_with(&format!(
            "recording {}: No space left on device",
            path.display()
        )),
        "{text}"
    );
    assert!(!r.recording());
    assert_eq!(std::fs::metadata(&path).unwrap().len(), kept, "cut back");
    // Nothing more is written, and nothing fails any more.
    r.write(t, 9, 9, &1.0f64, now).unwrap();
    r.flush().unwrap();
    r.finish().unwrap();
    drop(r);
    assert_eq!(
        std::fs::metadata(&path).unwrap().len(),
        kept,
        "nothing after the cut"
    );
    let c = crate::parts::inspect(&path).unwrap();
    assert!(!c.complete);
    assert_eq!(c.messages, 100);
    assert_eq!(c.log_time_ns, Some((0, 99)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn default_path_is_utc_timestamp() {
    // 2026-12-14T09:30:05Z
    let ns = 1_797_240_605u128 * 1_000_000_000;
    assert_eq!(
        default_path(Path::new("runs"), ns),
        PathBuf::from("runs/2026-12-14T09-30-05Z.mcap")
    );
    assert_eq!(
        default_path(Path::new("r"), 0),
        PathBuf::from("r/1970-01-01T00-00-00Z.mcap")
    );
    // Leap day.
    assert_eq!(
        default_path(Path::new("r"), 951_782_400u128 * 1_000_000_000),
        PathBuf::from("r/2000-02-29T00-00-00Z.mcap")
    );
}

/// A part that opens on its own: every channel, the metadata, the latched
/// topic's messages (one per arm, as `/tf_static`); its chunk indexes only its own.
#[test]
fn a_rolled_recording_continues_in_a_whole_new_part_with_its_own_index() {
    let dir = std::env::temp_dir().join(format!("reflex-logger-roll-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = dir.join("run.mcap");
    let second = dir.join("run.1.mcap");
    let mut r = Recorder::create(&first, Duration::ZERO).unwrap();
    r.set_part_span(Some(Duration::from_secs(2)));
    r.write_metadata(
        "reflex",
        &BTreeMap::from([("clock".into(), "lockstep".into())]),
    )
    .unwrap();
    let fixed = r
        .add_latched_topic("/tf_static", "a/msg/Fixed", "float64 x\n")
        .unwrap();
    let a = r.add_topic("/a", "a/msg/B", "float64 x\n").unwrap();
    let now = Instant::now();
    r.write(fixed, 0, 0, &7.0f64, now).unwrap();
    r.write(fixed, 1, 1, &8.0f64, now).unwrap();
    let mut rolled_at = None;
    for i in 0..40u64 {
        let t = i * 100_000_000; // 0.1 s apart: 4 s in all
        r.write(a, t, t, &(i as f64), now).unwrap();
        r.flush().unwrap();
        if r.part_due() {
            assert!(rolled_at.is_none(), "one roll in 4 s at 2 s parts");
            r.roll(&second).unwrap();
            rolled_at = Some(i);
        }
    }
    r.finish().unwrap();
    assert_eq!(rolled_at, Some(20), "due once the part spans 2 s");
    assert_eq!(r.path(), second);
    let counts: BTreeMap<&str, u64> = r.counts().collect();
    assert_eq!(counts["/a"], 40);
    assert_eq!(
        counts["/tf_static"], 4,
        "both written again in the new part"
    );

    for (path, a_messages) in [(&first, 21), (&second, 19)] {
        let bytes = std::fs::read(path).unwrap();
        let summary = mcap::read::Summary::read(&bytes)
            .unwrap()
            .expect("a summary");
        let topics: Vec<&str> = summary
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        assert_eq!(topics.len(), 2, "{}: {topics:?}", path.display());
        assert_eq!(summary.metadata_indexes.len(), 1, "{}", path.display());
        // This part's own chunks only, not the run's: one per message (a
        // zero chunk period), but the roll's latched pair, flushed as one.
        let messages = summary.stats.as_ref().unwrap().message_count;
        let chunks = summary.chunk_indexes.len() as u64;
        let expected = if path == &first {
            messages
        } else {
            messages - 1
        };
        assert_eq!(chunks, expected, "{}", path.display());
        let mut on_a = Vec::new();
        let mut latched = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let v: f64 = crate::cdr::decode(&m.data).unwrap();
            match m.channel.topic.as_str() {
                "/a" => on_a.push((m.sequence, v)),
                _ => latched.push((m.log_time, v)),
            }
        }
        assert_eq!(on_a.len(), a_messages, "{}", path.display());
        let values: Vec<f64> = latched.iter().map(|l| l.1).collect();
        assert_eq!(values, [7.0, 8.0], "{}: {latched:?}", path.display());
        if path == &second {
            assert_eq!(on_a[0], (22, 21.0), "sequences go on");
            assert!(
                latched.iter().all(|l| l.0 == 20 * 100_000_000),
                "stamped at the roll: {latched:?}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
