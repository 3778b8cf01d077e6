//! Running `reflex up` to its end and reading back what it recorded: the
//! standard views (WrenchStamped, PoseStamped) and reflex's own sample types
//! (`reflex_logger::decoded`, by field order: their schemas mirror the
//! structs in shared/msgs field by field, docs/architecture.md §8).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use reflex_logger::ros2::{PoseStamped, WrenchStamped};
use reflex_msgs::{ChannelKind, ChannelSpec};
use serde::Deserialize;

use super::TempSystem;

/// Lockstep runs of several simulated seconds on a loaded 2-core machine.
pub const RUN_LIMIT: Duration = Duration::from_secs(300);

/// `reflex up` to its end; its exit code, stderr and stdout (the summary).
pub struct Run {
    /// The exit code (`None`: killed at [`RUN_LIMIT`] or by a signal).
    pub code: Option<i32>,
    /// Everything it wrote to stderr.
    pub log: String,
    /// Everything it wrote to stdout: the end-of-run summary.
    pub summary: String,
}

/// `reflex up --config SYS [--scenario S] [--record R] EXTRA` started in
/// the background: stderr to [`up_log_path`], stdout (the end summary) to
/// `up.stdout` in the system's directory. Hold
/// [`super::lockstep_system_turn`] while it runs a lockstep system.
pub fn spawn_up(
    sys: &TempSystem,
    scenario: Option<&Path>,
    record: Option<&Path>,
    extra: &[&str],
) -> Child {
    let stderr = std::fs::File::create(up_log_path(sys)).expect("create log");
    let stdout = std::fs::File::create(sys.dir.join("up.stdout")).expect("create stdout file");
    let mut cmd = Command::new(super::reflex_exe());
    cmd.arg("up").arg("--config").arg(&sys.config);
    if let Some(s) = scenario {
        cmd.arg("--scenario").arg(s);
    }
    if let Some(r) = record {
        cmd.arg("--record").arg(r);
    }
    cmd.args(extra)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .expect("spawn reflex up")
}

/// Where [`spawn_up`] writes the run's stderr.
pub fn up_log_path(sys: &TempSystem) -> std::path::PathBuf {
    sys.dir.join("up.stderr")
}

/// What the run started by [`spawn_up`] has written to stderr so far.
pub fn up_log(sys: &TempSystem) -> String {
    std::fs::read_to_string(up_log_path(sys)).unwrap_or_default()
}

/// Waits for `child` to end, at most [`RUN_LIMIT`] (then it is stopped and
/// `None` returned): its exit code (`None` also when a signal ended it).
pub fn wait_up(child: &mut Child) -> Option<i32> {
    let deadline = Instant::now() + RUN_LIMIT;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        if Instant::now() > deadline {
            // SAFETY: kill(2) on our own unreaped child.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `reflex up --config SYS [--scenario S] [--record R] EXTRA` to its end,
/// one whole lockstep system at a time.
pub fn run_up_with(
    sys: &TempSystem,
    scenario: Option<&Path>,
    record: Option<&Path>,
    extra: &[&str],
) -> Run {
    let _turn = super::lockstep_system_turn();
    let mut child = spawn_up(sys, scenario, record, extra);
    let code = wait_up(&mut child);
    Run {
        code,
        log: up_log(sys),
        summary: std::fs::read_to_string(sys.dir.join("up.stdout")).unwrap_or_default(),
    }
}

/// `reflex up` of `scenario`, recording to `record`.
pub fn run_up(sys: &TempSystem, scenario: &Path, record: &Path) -> Run {
    run_up_with(sys, Some(scenario), Some(record), &[])
}

/// Every message of a recording, by topic: (publish time s, CDR body).
pub type Topics = BTreeMap<String, Vec<(f64, Vec<u8>)>>;

/// Reads every message of the recording at `record`: the file and its
/// continuations (a long run is written in parts), in order, as one; a
/// part's opening repeats of a latched topic's messages are left out.
pub fn read_topics(record: &Path) -> Topics {
    merge_parts(read_each_part(record, false))
}

/// Every part of the recording at `record` (a restarted logger continues in
/// a new one; the one it was killed in is read up to its cut), each part's
/// messages by topic as [`read_topics`] gives them.
pub fn read_parts(record: &Path) -> Vec<Topics> {
    read_each_part(record, true)
}

/// The parts' messages by topic, in part order.
pub fn merge_parts(parts: Vec<Topics>) -> Topics {
    let mut topics = Topics::new();
    for part in parts {
        for (topic, mut messages) in part {
            topics.entry(topic).or_default().append(&mut messages);
        }
    }
    topics
}

/// Each part's messages by topic, without the parts' opening repeats;
/// `to_a_cut`: a part may end in an unreadable message (a killed logger's
/// file), and is read up to it.
fn read_each_part(record: &Path, to_a_cut: bool) -> Vec<Topics> {
    let mut parts = reflex_runtime::recording_files::parts(record);
    if parts.is_empty() {
        parts.push(record.to_path_buf());
    }
    let mut repeats = reflex_logger::parts::OpeningRepeats::default();
    parts
        .iter()
        .map(|part| {
            let bytes = std::fs::read(part).unwrap_or_else(|e| panic!("{}: {e}", part.display()));
            repeats.next_part();
            let mut topics = Topics::new();
            for m in mcap::MessageStream::new(&bytes).expect("message stream") {
                let m = match m {
                    Ok(m) => m,
                    Err(_) if to_a_cut => break,
                    Err(e) => panic!("{}: unreadable message: {e}", part.display()),
                };
                if repeats.is_repeat(
                    &m.channel.topic,
                    &m.channel.metadata,
                    m.publish_time,
                    &m.data,
                ) {
                    continue;
                }
                topics
                    .entry(m.channel.topic.clone())
                    .or_default()
                    .push((m.publish_time as f64 * 1e-9, m.data.into_owned()));
            }
            topics
        })
        .collect()
}

fn messages<'a>(topics: &'a Topics, topic: &str) -> &'a [(f64, Vec<u8>)] {
    topics
        .get(topic)
        .unwrap_or_else(|| panic!("no {topic} in the recording"))
}

/// The `Header.seq` of a `reflex_msgs` sample's CDR `data` on `topic`: the
/// first field after the CDR encapsulation.
pub fn header_seq(topic: &str, data: &[u8]) -> u64 {
    let seq = data
        .get(4..12)
        .unwrap_or_else(|| panic!("{topic}: no header"));
    u64::from_le_bytes(seq.try_into().expect("8 bytes"))
}

/// The `Header.seq` of each `reflex_msgs` sample on `topic`, in order.
pub fn seqs(topics: &Topics, topic: &str) -> Vec<u64> {
    messages(topics, topic)
        .iter()
        .map(|(_, data)| header_seq(topic, data))
        .collect()
}

/// The subscriber buffer of the registry channel that `topic` records
/// (default instances; a `{service}` channel by the rest of its name).
pub fn reader_buffer(topic: &str) -> u64 {
    const SERVICE: &str = "any-service";
    let instances = reflex_msgs::Instances::default();
    ChannelKind::ALL
        .iter()
        .map(|kind| kind.spec())
        .find(|spec| {
            let name = spec
                .name(&instances, Some(SERVICE))
                .expect("every placeholder filled");
            let pattern = ChannelSpec::mcap_topic(&name);
            match pattern.split_once(SERVICE) {
                Some((head, tail)) => topic.starts_with(head) && topic.ends_with(tail),
                None => topic == pattern,
            }
        })
        .unwrap_or_else(|| panic!("{topic}: not a registry channel"))
        .qos
        .subscriber_buffer as u64
}

/// A WrenchStamped view as (t, [fx, fy, fz, nx, ny, nz]).
pub fn wrenches(topics: &Topics, topic: &str) -> Vec<(f64, [f64; 6])> {
    messages(topics, topic)
        .iter()
        .map(|(t, data)| {
            let w: WrenchStamped = reflex_logger::cdr::decode(data).expect("WrenchStamped");
            let (f, n) = (w.wrench.force, w.wrench.torque);
            (*t, [f.x, f.y, f.z, n.x, n.y, n.z])
        })
        .collect()
}

/// A PoseStamped view's positions as (t, [x, y, z]).
pub fn positions(topics: &Topics, topic: &str) -> Vec<(f64, [f64; 3])> {
    messages(topics, topic)
        .iter()
        .map(|(t, data)| {
            let p: PoseStamped = reflex_logger::cdr::decode(data).expect("PoseStamped");
            let x = p.pose.position;
            (*t, [x.x, x.y, x.z])
        })
        .collect()
}

/// Every sample of a raw reflex channel (`/sim/truth`, `/master/freflex/torque`, …).
pub fn samples<T: for<'de> Deserialize<'de>>(topics: &Topics, topic: &str) -> Vec<T> {
    messages(topics, topic)
        .iter()
        .map(|(_, data)| {
            reflex_logger::cdr::decode(data).unwrap_or_else(|e| panic!("{topic}: {e}"))
        })
        .collect()
}

/// Mean of component `axis` over samples with `from <= t < to`.
pub fn mean_between(samples: &[(f64, [f64; 6])], axis: usize, from: f64, to: f64) -> f64 {
    let window: Vec<f64> = samples
        .iter()
        .filter(|(t, _)| *t >= from && *t < to)
        .map(|(_, w)| w[axis])
        .collect();
    assert!(!window.is_empty(), "no samples in [{from}, {to})");
    window.iter().sum::<f64>() / window.len() as f64
}

/// The sample nearest to time `t`.
pub fn at(samples: &[(f64, [f64; 3])], t: f64) -> (f64, [f64; 3]) {
    *samples
        .iter()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .expect("samples")
}

/// The recorded sample types, read back by field order.
pub use reflex_logger::decoded::{MasterState, MasterTorque, SimTruth, TeleopCommand};

/// Euclidean norm of a 3-vector.
pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
