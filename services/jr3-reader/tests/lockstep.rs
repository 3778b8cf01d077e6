//! The reader service under the real harness in lockstep, in one process
//! with a prefix of its own: every `hw/jr3/raw` sample of tick k gives one
//! `slave/merlin/wrench` of tick k, carrying the raw stamp as its source
//! stamp and the wrench the pure step computes.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use reflex_jr3_reader::{Jr3ReaderService, RawSample, SimJr3, build_reader};
use reflex_msgs::{Health, Jr3Raw, Wrench};
use reflex_runtime::harness::{HarnessOptions, Runner};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{Clock, Publisher, Stamp, Subscriber, SystemContext, SystemNode};

const TICKS: u64 = 400;
const Q0_DEG: [f64; 6] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];

fn config(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(rel)
}

fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "jr{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn counts(tick: u64) -> [i32; 6] {
    // A slowly varying load well inside full scale, different per channel.
    std::array::from_fn(|i| ((tick as i64 * (i as i64 + 3)) % 2000 - 1000) as i32)
}

fn build() -> (reflex_jr3_reader::Jr3Reader, reflex_jr3_reader::PoseSource) {
    build_reader(
        &config("jr3.toml"),
        &config("arms/merlin.toml"),
        1000.0,
        Q0_DEG.map(f64::to_radians),
        vec![],
    )
    .unwrap()
}

#[test]
fn each_raw_tick_gives_one_wrench_of_the_same_tick() {
    let ctx = SystemContext::new(unique_prefix("ls"), Clock::Lockstep);
    {
        let thread_ctx = ctx.clone();
        let reader = std::thread::spawn(move || {
            let mut options = HarnessOptions::new("jr3-reader", thread_ctx, 1000.0);
            options.max_steps = Some(TICKS);
            options.handle_signals = false;
            let mut runner = Runner::new(options).unwrap();
            let (reader, pose) = build();
            let sensor = SimJr3::new(runner.node()).unwrap();
            let mut service = Jr3ReaderService::new(runner.node(), sensor, reader, pose).unwrap();
            runner.run(&mut service).unwrap()
        });

        let node = SystemNode::new(&ctx, "sim-stub").unwrap();
        let mut raw = Publisher::<Jr3Raw>::new(&node).unwrap();
        let mut wrench = Subscriber::<Wrench>::new(&node).unwrap();
        let mut health = Subscriber::<Health>::on(&node, "system/health/jr3-reader").unwrap();
        // The first heartbeat means the reader's ports exist.
        let deadline = Instant::now() + Duration::from_secs(30);
        while health.latest().unwrap().is_none() {
            assert!(Instant::now() < deadline, "no heartbeat from the reader");
            health.wait(Duration::from_millis(10)).unwrap();
        }
        raw.update_connections();

        // The same chain, computed here without any channel.
        let (mut expect, pose) = build();
        let mut outs = Vec::new();
        for k in 0..TICKS {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: k * 1_000_000 + 17,
            };
            raw.publish(stamp, |r| r.counts = counts(k)).unwrap();
            let deadline = Instant::now() + Duration::from_secs(30);
            let w = loop {
                health.latest().unwrap();
                if let Some(w) = wrench.try_recv().unwrap() {
                    break w;
                }
                assert!(Instant::now() < deadline, "no wrench for tick {k}");
                wrench.wait(Duration::from_millis(5)).unwrap();
            };
            let sample = RawSample {
                tick: k,
                stamp_ns: k * 1_000_000,
                counts: counts(k),
                status: 0,
            };
            let e = expect.step(&sample, k * 1_000_000, pose.initial());
            assert_eq!(w.header.tick, k);
            assert_eq!(w.header.seq, k);
            assert_eq!(
                w.header.stamp_ns,
                k * 1_000_000,
                "lockstep stamp = tick × period"
            );
            assert_eq!(
                w.header.source_stamp_ns,
                k * 1_000_000,
                "raw sample's stamp"
            );
            assert_eq!((w.s, w.mrf, w.crf, w.status), (e.s, e.mrf, e.crf, e.status));
            outs.push(w);
        }
        let stats = reader.join().unwrap();
        assert_eq!(stats.cycles, TICKS);
        assert_eq!(outs.len() as u64, TICKS);
        // The start-up tare (200 samples in config/jr3.toml) completed.
        assert_ne!(outs.last().unwrap().status & Wrench::STATUS_TARED, 0);
        assert_eq!(outs[0].status & Wrench::STATUS_TARED, 0);
    }
    remove_system_files(&ctx).unwrap();
}
