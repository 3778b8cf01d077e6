//! Soak: the full teleoperation loop in lockstep for minutes of simulated
//! time (longer with `REFLEX_SOAK_S`).
//!
//! teleop-wall (the operator at the FreFlex drives the Merlin down onto the
//! wall and feels the contact) with its last segment, "hold the push",
//! stretched to the whole run: after 3.5 s the loop is in steady contact for
//! the rest of it, every service busy every tick (rate command, NTRFC force
//! path, reflection, JR3 noise), and the logger records everything into the
//! test's temp dir. Measured and asserted:
//! - the run ends by itself, exit code 0, no fault, with every tick of the
//!   sim in the recording;
//! - zero deadline misses (the summary and each service's last heartbeat);
//! - zero `seq` gaps on every reflex channel of the recording, read as a
//!   stream (the file is ~1 MB per simulated second);
//! - the contact stays steady: every sample in contact after 10 s, each
//!   minute's mean contact force within 1 % of the run's;
//! - flat memory: VmRSS of every service and of the supervisor (`reflex up`
//!   itself), from /proc, grows < 1 MiB from the warm-up (60 s of simulated
//!   time) to the last sample before the end (≥ 95 % of the run), the
//!   logger's included: its MCAP writer keeps ~0.9 KiB of index per chunk
//!   until its file's summary is written, and a chunk ends at 4 MiB or once
//!   it spans 1 s of recorded time, so the logger writes the run in parts of
//!   `[logger] part_s` (300 s) of recorded time (services/logger/src/recorder),
//!   and the soak reads them as one, its seq continuity across them included.
//!   The chunks per part are printed beside the growth.
//!
//! The wall time, real-time factor and load are printed, never asserted.
//!
//! `REFLEX_SOAK_S=<seconds>` sets the simulated duration (default 600, the
//! issue's CI soak; longer runs opt in through it). A value below 600 is
//! accepted for a local try (≥ 20 s), with the warm-up at a tenth of the
//! run instead of 60 s; it is then no soak in the sense, and the
//! test says so.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;
use std::time::{Duration, Instant};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader};
use reflex_logger::decoded::{Health, SimTruth};
use reflex_logger::parts::OpeningRepeats;

use crate::support::recorded::header_seq;
use crate::support::{self, teleop};

/// The soak: 10 minutes of simulated time.
const DEFAULT_SOAK_S: u64 = 600;
/// The shortest local try that still has a warm-up, a steady stretch and an end.
const MIN_TRY_S: u64 = 20;
/// Warm-up of a full soak: allocator pools, iceoryx2 connections, the
/// logger's buffers and the first chunk indexes are in place by then.
const WARM_UP_S: u64 = 60;
/// The end sample is the last one taken at or after this fraction of the run
/// while every service still runs.
const END_FRACTION: f64 = 0.95;
/// ... or at least this many ticks before the end, for a short local try.
const END_WINDOW_TICKS: u64 = 10_000;
/// Resident set growth allowed per process from warm-up to end (issue #12).
const MAX_GROWTH_KIB: i64 = 1024;
/// What one chunk index costs the logger's resident set, for the printed
/// estimate: 963 B measured for 27 channels a chunk with mcap 0.26's Writer
/// (the `ChunkIndex` in its Vec, its "zstd" String and a 4-leaf BTreeMap).
const CHUNK_INDEX_BYTES: usize = 963;
/// teleop-wall's timeline before its last segment: 0.5 s grasp, 1 s at rest
/// with the deadman, 2 s pushing down (config/scenarios/teleop-wall.toml).
const LEAD_IN_S: f64 = 3.5;
/// From here on the slave is in steady contact (it meets the wall ~3 s in).
const STEADY_FROM_S: f64 = 10.0;
/// `reflex status` polls: often enough for several samples in the last 5 %.
const POLL: Duration = Duration::from_millis(500);

fn soak_seconds() -> u64 {
    match std::env::var("REFLEX_SOAK_S") {
        Err(_) => DEFAULT_SOAK_S,
        Ok(v) => {
            let s: u64 = v
                .trim()
                .parse()
                .unwrap_or_else(|e| panic!("REFLEX_SOAK_S={v:?}: whole seconds expected ({e})"));
            assert!(
                s >= MIN_TRY_S,
                "REFLEX_SOAK_S={s}: at least {MIN_TRY_S} s (warm-up, steady contact, end)"
            );
            s
        }
    }
}

/// teleop-wall lasting `soak_s`, its last segment ("hold the push") held to
/// the end, so that the timeline says what the loop does the whole time.
fn soak_scenario(soak_s: u64) -> String {
    let text = teleop::scenario_text("teleop-wall");
    assert!(
        text.contains("\nduration_s = 12.0\n") && text.matches("duration_s = 8.5\n").count() == 1,
        "teleop-wall.toml's timeline changed: 12 s in all, a last segment of 8.5 s"
    );
    let hold = soak_s as f64 - LEAD_IN_S;
    text.replacen(
        "\nduration_s = 12.0\n",
        &format!("\nduration_s = {soak_s}.0\n"),
        1,
    )
    .replacen(
        "duration_s = 8.5\n",
        &format!("duration_s = {hold:.1}\n"),
        1,
    )
}

/// VmRSS of `pid` from /proc, KiB; None once the process is gone.
fn vm_rss_kib(pid: u32) -> Option<i64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The processes measured: every service that is running, and the
/// supervisor. None unless every one of them is running and readable.
fn processes(status: &serde_json::Value, supervisor: u32) -> Option<BTreeMap<String, u32>> {
    let mut pids = BTreeMap::from([("supervisor".to_owned(), supervisor)]);
    for s in support::services(status) {
        if s["state"] != "running" {
            return None;
        }
        let name = s["name"].as_str()?.to_owned();
        pids.insert(name, u32::try_from(s["pid"].as_u64()?).ok()?);
    }
    Some(pids)
}

/// One reading of every process's resident set.
#[derive(Clone)]
struct Sample {
    /// Simulated ticks (ms) the sim had reported.
    tick: u64,
    wall: Instant,
    rss_kib: BTreeMap<String, (u32, i64)>,
}

fn sample(tick: u64, pids: &BTreeMap<String, u32>) -> Option<Sample> {
    let rss_kib = pids
        .iter()
        .map(|(name, &pid)| Some((name.clone(), (pid, vm_rss_kib(pid)?))))
        .collect::<Option<_>>()?;
    Some(Sample {
        tick,
        wall: Instant::now(),
        rss_kib,
    })
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|e| format!("unreadable ({e})"))
}

/// What one channel of the recording held.
#[derive(Default)]
struct Channel {
    topic: String,
    schema: String,
    messages: u64,
    /// The seq the next sample must carry (reflex samples only).
    next_seq: Option<u64>,
    missing: u64,
    gaps: Vec<String>,
    /// Its metadata offers transient-local durability (a latched topic).
    latched: bool,
    /// The last body (heartbeats only: a heartbeat's is read at the end).
    last: Vec<u8>,
}

/// Contact force per minute of simulated time, from `/sim/truth`.
#[derive(Default, Clone, Copy)]
struct Minute {
    samples: u64,
    contact_fz: f64,
    hand_fz: f64,
    out_of_contact: u64,
}

/// Everything the soak checks in the recording, read in one pass.
struct Recording {
    channels: Vec<Channel>,
    minutes: Vec<Minute>,
    truth_samples: u64,
    /// Per part, each chunk's first log time (simulated time here, ns) and
    /// how many channels it holds (its index's `message_index_offsets`).
    parts: Vec<Vec<(u64, usize)>>,
    /// The parts' files, bytes in all.
    bytes: u64,
}

/// Reads the recording `path` and its continuations (its parts) in order,
/// record by record (constant memory however long the run): per-channel
/// counts and `seq` continuity of every reflex sample across the parts (the
/// header's seq is the first field after the 4-byte CDR encapsulation, as in
/// tests/recording.rs), the last heartbeat per service and the contact
/// force per minute.
fn read_recording(path: &Path) -> Recording {
    let mut rec = Recording {
        channels: Vec::new(),
        minutes: Vec::new(),
        truth_samples: 0,
        parts: Vec::new(),
        bytes: 0,
    };
    let parts = reflex_runtime::recording_files::parts(path);
    assert!(!parts.is_empty(), "{}: no recording", path.display());
    let mut by_topic: HashMap<String, usize> = HashMap::new();
    let mut repeats = OpeningRepeats::default();
    for part in &parts {
        rec.bytes += std::fs::metadata(part).expect("a recording part").len();
        read_part(part, &mut rec, &mut by_topic, &mut repeats);
    }
    rec
}

/// One part into `rec`; channels are matched to `rec`'s by topic (ids are per file).
fn read_part(
    path: &Path,
    rec: &mut Recording,
    by_topic: &mut HashMap<String, usize>,
    repeats: &mut OpeningRepeats,
) {
    let mut file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = LinearReader::new();
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut by_id: HashMap<u16, usize> = HashMap::new();
    let Recording {
        channels,
        minutes,
        truth_samples,
        parts,
        ..
    } = rec;
    parts.push(Vec::new());
    let chunks = parts.last_mut().expect("just pushed");
    repeats.next_part();
    while let Some(event) = reader.next_event() {
        match event.expect("the recording reads to its end") {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).expect("read the recording");
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                match mcap::parse_record(opcode, data).expect("a well-formed record") {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    // The summary section repeats every channel.
                    Record::Channel(c) if by_id.contains_key(&c.id) => {}
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        let i = *by_topic.entry(c.topic.clone()).or_insert_with(|| {
                            channels.push(Channel {
                                topic: c.topic,
                                schema,
                                latched: reflex_logger::recorder::is_transient_local(&c.metadata),
                                ..Channel::default()
                            });
                            channels.len() - 1
                        });
                        by_id.insert(c.id, i);
                    }
                    Record::Message { header, data } => {
                        let ch = by_id
                            .get(&header.channel_id)
                            .map(|&i| &mut channels[i])
                            .unwrap_or_else(|| {
                                panic!("message on unknown channel {}", header.channel_id)
                            });
                        if ch.latched
                            && repeats.is_latched_repeat(&ch.topic, header.publish_time, &data)
                        {
                            continue;
                        }
                        if ch.schema == "reflex_msgs/msg/Health" {
                            ch.last.clear();
                            ch.last.extend_from_slice(&data);
                        }
                        ch.messages += 1;
                        // SystemEvent has no Header; the ROS 2 views carry their own.
                        if ch.schema.starts_with("reflex_msgs/msg/")
                            && ch.schema != "reflex_msgs/msg/SystemEvent"
                        {
                            let seq = header_seq(&ch.topic, &data);
                            if let Some(expected) = ch.next_seq
                                && seq != expected
                            {
                                ch.missing += seq.saturating_sub(expected);
                                if ch.gaps.len() < 10 {
                                    ch.gaps.push(format!(
                                        "seq {seq} after {} at log time {:.3} s",
                                        expected.wrapping_sub(1),
                                        header.log_time as f64 * 1e-9
                                    ));
                                }
                            }
                            ch.next_seq = Some(seq + 1);
                        }
                        if ch.topic == "/sim/truth" {
                            *truth_samples += 1;
                            let s: SimTruth =
                                reflex_logger::cdr::decode(&data).expect("a SimTruth sample");
                            let t = s.header.t();
                            if t >= STEADY_FROM_S {
                                let i = (t / 60.0) as usize;
                                if minutes.len() <= i {
                                    minutes.resize(i + 1, Minute::default());
                                }
                                let m = &mut minutes[i];
                                m.samples += 1;
                                m.contact_fz += s.contact_wrench_crf.force[2];
                                m.hand_fz += s.hand_wrench.force[2];
                                m.out_of_contact += u64::from(!s.in_contact);
                            }
                        }
                    }
                    Record::ChunkIndex(c) => {
                        chunks.push((c.message_start_time, c.message_index_offsets.len()));
                    }
                    _ => {}
                }
            }
        }
    }
}

#[test]
fn soak_full_loop_lockstep_no_gaps_no_misses_flat_memory() {
    let soak_s = soak_seconds();
    let ticks = soak_s * 1000;
    let warm_up_s = if soak_s >= DEFAULT_SOAK_S {
        WARM_UP_S
    } else {
        soak_s / 10
    };
    let warm_ticks = warm_up_s * 1000;
    // A short try's last 5 % can pass between two polls; 10 s cannot.
    let end_ticks = ((ticks as f64 * END_FRACTION) as u64).min(ticks - END_WINDOW_TICKS);
    if soak_s < DEFAULT_SOAK_S {
        println!(
            "soak: REFLEX_SOAK_S={soak_s} is a local try, shorter than the {DEFAULT_SOAK_S} s soak"
        );
    }

    let sys = support::shipped_system("soak", |s| s);
    let scenario = teleop::write_scenario(&sys, "soak", &soak_scenario(soak_s));
    let record = sys.dir.join("soak.mcap");
    let _turn = support::lockstep_system_turn();
    let load_before = loadavg();
    let summary_path = sys.dir.join("up.stdout");
    let started = Instant::now();
    let mut up = support::recorded::spawn_up(&sys, Some(&scenario), Some(&record), &[]);
    let supervisor = up.id();
    let log_text = || support::recorded::up_log(&sys);
    // Not a time assertion: a guard that ends a hung run, far beyond any
    // real-time factor the loop has shown (≥ 1).
    let guard = Duration::from_secs(300 + 4 * soak_s);

    let mut warm: Option<Sample> = None;
    let mut end: Option<Sample> = None;
    // One sample per simulated minute, for the growth's shape.
    let mut minutes: Vec<Sample> = Vec::new();
    // The supervisor after the sim finished: stopping the services and
    // inspecting the recording for the summary.
    let mut supervisor_after_kib = 0;
    let mut finished = false;
    let mut next_poll = Instant::now();
    let code = loop {
        if let Some(status) = up.try_wait().expect("wait for reflex up") {
            break status.code();
        }
        if started.elapsed() > guard {
            // SAFETY: kill(2) on our own unreaped child.
            unsafe { libc::kill(supervisor as libc::pid_t, libc::SIGTERM) };
            let _ = up.wait();
            panic!(
                "the soak did not end within {guard:?} (warm-up sample: {}, end sample: {}): {}",
                warm.is_some(),
                end.is_some(),
                log_text()
            );
        }
        // The sim gone after the end sample: the run is over, the supervisor
        // stops the services and writes the summary (reading the recording).
        finished = finished
            || end
                .as_ref()
                .is_some_and(|e| !support::pid_alive(u64::from(e.rss_kib["sim"].0)));
        if finished {
            supervisor_after_kib = supervisor_after_kib.max(vm_rss_kib(supervisor).unwrap_or(0));
        } else if Instant::now() >= next_poll {
            next_poll = Instant::now() + POLL;
            let status = sys.status();
            let tick = status.as_ref().map_or(0, crate::support::faults::sim_tick);
            finished = tick >= ticks;
            if let Some(pids) = status
                .as_ref()
                .and_then(|st| processes(st, supervisor))
                .filter(|_| !finished)
                && let Some(s) = sample(tick, &pids)
            {
                if warm.is_none() && tick >= warm_ticks {
                    warm = Some(s.clone());
                }
                if tick >= end_ticks {
                    end = Some(s.clone());
                }
                if tick / 60_000 >= minutes.len() as u64 {
                    minutes.push(s);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let wall = started.elapsed();
    let load_after = loadavg();
    let summary = std::fs::read_to_string(&summary_path).unwrap_or_default();
    assert_eq!(code, Some(0), "reflex up: {summary}{}", log_text());

    let (warm, end) = (
        warm.expect("a warm-up sample with every service running"),
        end.expect("an end sample with every service running"),
    );
    let rtf = soak_s as f64 / wall.as_secs_f64();
    let steady_rtf = (end.tick - warm.tick) as f64 * 1e-3 / (end.wall - warm.wall).as_secs_f64();
    println!(
        "soak: {soak_s} s simulated in {:.1} s wall: real-time factor {rtf:.2} \
         ({steady_rtf:.2} from warm-up to end); load {load_before} before, {load_after} after",
        wall.as_secs_f64()
    );

    let sim_min = (end.tick - warm.tick) as f64 / 60_000.0;
    let wall_min = (end.wall - warm.wall).as_secs_f64() / 60.0;
    println!(
        "VmRSS, KiB: warm-up at {:.1} s, end at {:.1} s (simulated)",
        warm.tick as f64 * 1e-3,
        end.tick as f64 * 1e-3
    );
    println!(
        "{:<18} {:>8} {:>10} {:>10} {:>8} {:>12} {:>13}",
        "process", "pid", "warm-up", "end", "growth", "/sim minute", "/wall minute"
    );
    let mut growths = BTreeMap::new();
    for (name, &(pid, at_warm)) in &warm.rss_kib {
        let &(end_pid, at_end) = end
            .rss_kib
            .get(name)
            .unwrap_or_else(|| panic!("{name} missing from the end sample"));
        assert_eq!(pid, end_pid, "{name} was restarted during the soak");
        let growth = at_end - at_warm;
        println!(
            "{name:<18} {pid:>8} {at_warm:>10} {at_end:>10} {growth:>+8} {:>+12.1} {:>+13.1}",
            growth as f64 / sim_min,
            growth as f64 / wall_min
        );
        growths.insert(name.clone(), growth);
    }
    let names: Vec<&String> = warm.rss_kib.keys().collect();
    println!(
        "VmRSS per simulated minute, KiB: {:>7} {}",
        "t_s",
        names
            .iter()
            .map(|n| format!("{:>10}", &n[..n.len().min(10)]))
            .collect::<String>()
    );
    for m in &minutes {
        println!(
            "{:>40.1} {}",
            m.tick as f64 * 1e-3,
            names
                .iter()
                .map(|n| format!("{:>10}", m.rss_kib[*n].1))
                .collect::<String>()
        );
    }
    println!("supervisor after the sim finished (stop, summary): up to {supervisor_after_kib} KiB");

    // Lockstep: no deadline is missed; the summary's line and each
    // service's last heartbeat in the recording say so.
    assert!(
        summary.contains("deadline misses none") && summary.contains("faults          none"),
        "summary: {summary}"
    );
    let reading = Instant::now();
    let rec = read_recording(&record);
    println!(
        "recording: {:.0} MB in {} parts, read as a stream in {:.1} s",
        rec.bytes as f64 * 1e-6,
        rec.parts.len(),
        reading.elapsed().as_secs_f64()
    );
    let mut heartbeats = Vec::new();
    for name in end.rss_kib.keys().filter(|n| *n != "supervisor") {
        let topic = format!("/system/health/{name}");
        let ch = rec
            .channels
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("no {topic} in the recording"));
        let h: Health = reflex_logger::cdr::decode(&ch.last).expect("a Health sample");
        heartbeats.push(format!(
            "{} {} cycles, {} misses, cycle mean {:.0} µs max {:.1} ms",
            h.service,
            h.cycles,
            h.deadline_misses,
            h.mean_cycle_ns as f64 * 1e-3,
            h.max_cycle_ns as f64 * 1e-6
        ));
        assert_eq!(h.deadline_misses, 0, "{}: {h:?}", ch.topic);
    }
    println!("last heartbeats:\n  {}", heartbeats.join("\n  "));

    println!("{:<34} {:>9} {:>8}", "channel", "samples", "missing");
    for ch in rec.channels.iter().filter(|c| c.messages > 0) {
        println!("{:<34} {:>9} {:>8}", ch.topic, ch.messages, ch.missing);
    }
    let silent: Vec<&str> = rec
        .channels
        .iter()
        .filter(|c| c.messages == 0)
        .map(|c| c.topic.as_str())
        .collect();
    println!("channels without samples (not used by this system): {silent:?}");
    let gaps: Vec<String> = rec
        .channels
        .iter()
        .filter(|c| c.missing > 0 || !c.gaps.is_empty())
        .map(|c| format!("{} ({} missing): {}", c.topic, c.missing, c.gaps.join("; ")))
        .collect();
    assert!(gaps.is_empty(), "seq gaps: {gaps:#?}");
    assert_eq!(rec.truth_samples, ticks, "every tick's sim/truth recorded");

    // The loop did something the whole time: in contact, the force steady
    // minute after minute (no drift, no limit cycle), the operator feeling it.
    let total: Minute = rec.minutes.iter().fold(Minute::default(), |a, m| Minute {
        samples: a.samples + m.samples,
        contact_fz: a.contact_fz + m.contact_fz,
        hand_fz: a.hand_fz + m.hand_fz,
        out_of_contact: a.out_of_contact + m.out_of_contact,
    });
    let mean = total.contact_fz / total.samples as f64;
    println!("contact Fz mean {mean:.3} N from {STEADY_FROM_S} s on; per minute:");
    for (i, m) in rec.minutes.iter().enumerate() {
        let (c, h) = (
            m.contact_fz / m.samples as f64,
            m.hand_fz / m.samples as f64,
        );
        println!(
            "  minute {i:>3}: contact {c:.4} N, hand {h:.4} N, {} samples",
            m.samples
        );
        assert!(
            (c - mean).abs() <= 0.01 * mean,
            "minute {i}: contact {c:.4} N vs the run's {mean:.4} N"
        );
        assert!(
            h > 1.0,
            "minute {i}: the operator feels the wall ({h:.4} N)"
        );
    }
    assert_eq!(
        total.out_of_contact, 0,
        "out of contact after {STEADY_FROM_S} s"
    );
    assert!(mean > 1.0, "in contact: {mean:.3} N");

    // The logger's MCAP writer keeps one chunk index per chunk until its
    // part's summary is written: bounded by the part span, not by the run.
    let (from_ns, to_ns) = (warm.tick * 1_000_000, end.tick * 1_000_000);
    let logged: usize = rec
        .parts
        .iter()
        .flatten()
        .filter(|(t, _)| (from_ns..to_ns).contains(t))
        .count();
    let per_part: Vec<usize> = rec.parts.iter().map(Vec::len).collect();
    let largest = per_part.iter().copied().max().unwrap_or(0);
    let widest = rec
        .parts
        .iter()
        .flatten()
        .map(|&(_, c)| c)
        .max()
        .unwrap_or(0);
    let index_kib = (largest * CHUNK_INDEX_BYTES).div_ceil(1024);
    let logger = growths.get("logger").expect("the logger measured");
    println!(
        "logger: {logged} chunks from warm-up to end ({:.2} per wall second, up to {widest} \
         channels each), chunks per part {per_part:?}: at most ~{index_kib} KiB of index held \
         at once; its growth {logger:+} KiB",
        logged as f64 / (end.wall - warm.wall).as_secs_f64(),
    );
    let over: Vec<String> = growths
        .iter()
        .filter(|&(_, &g)| g >= MAX_GROWTH_KIB)
        .map(|(name, g)| format!("{name} +{g} KiB"))
        .collect();
    assert!(
        over.is_empty(),
        "resident set grew by {MAX_GROWTH_KIB} KiB or more from warm-up to end: {}",
        over.join(", ")
    );
}
