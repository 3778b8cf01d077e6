//! The reader service under the real harness in lockstep, in one process
//! with a prefix of its own: every `hw/jr3/raw` sample of tick k gives one
//! `slave/merlin/wrench` of tick k, carrying the raw stamp as its source
//! stamp and the wrench the pure step computes.

use crate::common;

use common::{build, next_wrench, spawn_reader, unique_prefix, wait_for_heartbeat};

use reflex_jr3_reader::{PoseOrigin, RawSample};
use reflex_msgs::{Health, Jr3Raw, SlaveState, Wrench};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};

const TICKS: u64 = 400;

fn counts(tick: u64) -> [i32; 6] {
    // A slowly varying load well inside full scale, different per channel.
    std::array::from_fn(|i| ((tick as i64 * (i as i64 + 3)) % 2000 - 1000) as i32)
}

#[test]
fn each_raw_tick_gives_one_wrench_of_the_same_tick() {
    let ctx = SystemContext::new(unique_prefix("ls"), ClockMode::Lockstep);
    {
        let reader = spawn_reader(&ctx, TICKS);

        let node = SystemNode::new(&ctx, "sim-stub").unwrap();
        let mut raw = Publisher::<Jr3Raw>::new(&node).unwrap();
        let mut wrench = Subscriber::<Wrench>::new(&node).unwrap();
        let mut health = Subscriber::<Health>::on(&node, "system/health/jr3-reader").unwrap();
        // The first heartbeat means the reader's ports exist.
        wait_for_heartbeat(&mut health);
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
            let w = next_wrench(&mut wrench, &mut health, k);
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
        let stats = reader.join().unwrap().stats;
        assert_eq!(stats.cycles, TICKS);
        assert_eq!(outs.len() as u64, TICKS);
        // The start-up tare (200 samples in config/jr3.toml) completed.
        assert_ne!(outs.last().unwrap().status & Wrench::STATUS_TARED, 0);
        assert_eq!(outs[0].status & Wrench::STATUS_TARED, 0);
    }
    remove_system_files(&ctx).unwrap();
}

/// The MRF pose comes from merlin-link's `slave/merlin/state`, read as a
/// latest value: a state published before the raw sample of tick k is used
/// for tick k, and the reader never waits for one (the test above has none).
#[test]
fn the_slave_state_pose_is_used_as_a_latest_value() {
    const N: u64 = 100;
    let ctx = SystemContext::new(unique_prefix("pose"), ClockMode::Lockstep);
    {
        let reader = spawn_reader(&ctx, N);

        let node = SystemNode::new(&ctx, "sim-stub").unwrap();
        let link = SystemNode::new(&ctx, "link-stub").unwrap();
        let mut raw = Publisher::<Jr3Raw>::new(&node).unwrap();
        let mut state = Publisher::<SlaveState>::new(&link).unwrap();
        let mut wrench = Subscriber::<Wrench>::new(&node).unwrap();
        let mut health = Subscriber::<Health>::on(&node, "system/health/jr3-reader").unwrap();
        wait_for_heartbeat(&mut health);
        raw.update_connections();
        state.update_connections();

        let (mut expect, pose) = build();
        let mut initial_model = build().0;
        // A pose away from the initial one, so using it changes the CRF wrench.
        let q1 = [10.0, -40.0, 25.0, 5.0, 50.0, -5.0].map(f64::to_radians);
        let mut differs = false;
        for k in 0..N {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: k * 1_000_000,
            };
            // merlin-link's rate: a state every 4th tick, before that tick's
            // raw sample (no pose set: the reader takes the FK of its q).
            if k % 4 == 0 {
                state.publish(stamp, |m| m.q = q1).unwrap();
            }
            raw.publish(stamp, |r| r.counts = counts(k)).unwrap();
            let w = next_wrench(&mut wrench, &mut health, k);
            let mut latest = SlaveState::default();
            latest.header.tick = k - k % 4;
            latest.q = q1;
            let (x, origin) = pose.select(k, Some(&latest));
            assert_eq!(origin, PoseOrigin::SlaveState);
            let sample = RawSample {
                tick: k,
                stamp_ns: k * 1_000_000,
                counts: counts(k),
                status: 0,
            };
            let e = expect.step(&sample, k * 1_000_000, &x);
            assert_eq!(
                (w.s, w.mrf, w.crf, w.status),
                (e.s, e.mrf, e.crf, e.status),
                "tick {k}"
            );
            let i = initial_model.step(&sample, k * 1_000_000, pose.initial());
            differs |= i.crf != w.crf;
        }
        assert!(
            differs,
            "the state's pose made no difference to the CRF wrench"
        );
        assert_eq!(reader.join().unwrap().stats.cycles, N);
    }
    remove_system_files(&ctx).unwrap();
}
