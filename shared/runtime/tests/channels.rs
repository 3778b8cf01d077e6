//! Channel behaviour over real iceoryx2 shared memory, each test in its own prefix.

use std::time::Duration;

use reflex_msgs::{Jr3Raw, Wrench};
use reflex_runtime::channel::backpressure_discards;
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_test_kit::iox::unique_prefix;

/// Removes the system's iceoryx2 files when dropped; declare it before the
/// nodes so it drops after them.
struct Cleanup(SystemContext);

impl Drop for Cleanup {
    fn drop(&mut self) {
        if let Err(e) = remove_system_files(&self.0) {
            eprintln!("cleanup of {}: {e}", self.0.prefix);
        }
    }
}

fn shm_files_of(ctx: &SystemContext) -> usize {
    let prefix = ctx.iceoryx2_prefix();
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .count()
}

#[test]
fn cleanup_removes_every_file_of_a_stopped_system_only() {
    let ctx = SystemContext::new(unique_prefix("clean"), ClockMode::Realtime);
    let other = SystemContext::new(unique_prefix("other"), ClockMode::Realtime);
    let _other_cleanup = Cleanup(other.clone());
    let other_node = SystemNode::new(&other, "keep").unwrap();
    let _other_pub = Publisher::<Jr3Raw>::new(&other_node).unwrap();
    {
        let node = SystemNode::new(&ctx, "clean").unwrap();
        let mut publ = Publisher::<Jr3Raw>::new(&node).unwrap();
        let _sub = Subscriber::<Jr3Raw>::new(&node).unwrap();
        publ.publish(stamp(1), |_| {}).unwrap();
        assert!(shm_files_of(&ctx) > 0);
        // Refused while a node of the system lives.
        assert!(remove_system_files(&ctx).is_err());
    }
    remove_system_files(&ctx).unwrap();
    assert_eq!(shm_files_of(&ctx), 0, "files of {} left", ctx.prefix);
    assert!(
        shm_files_of(&other) > 0,
        "another system's files were touched"
    );
}

fn stamp(tick: u64) -> Stamp {
    Stamp {
        tick,
        stamp_ns: tick * 1_000_000,
        source_stamp_ns: tick * 1_000_000 - 5,
    }
}

#[test]
fn publisher_to_subscriber_round_trip_fills_header() {
    for clock in [ClockMode::Realtime, ClockMode::Lockstep] {
        let ctx = SystemContext::new(unique_prefix("rt"), clock);
        let _cleanup_ctx = Cleanup(ctx.clone());
        let node = SystemNode::new(&ctx, "roundtrip").unwrap();
        let mut sub = Subscriber::<Jr3Raw>::new(&node).unwrap();
        let mut publ = Publisher::<Jr3Raw>::new(&node).unwrap();
        assert_eq!(publ.channel(), "hw/jr3/raw");
        for tick in 1..=3u64 {
            let seq = publ
                .publish(stamp(tick), |s| {
                    s.counts = [tick as i32, -2, 3, -4, 5, -6];
                    s.status = Jr3Raw::STATUS_SATURATED;
                })
                .unwrap();
            assert_eq!(seq, tick - 1);
        }
        assert!(sub.wait(Duration::from_millis(100)).unwrap());
        let mut got = Vec::new();
        sub.drain(|s| got.push(*s)).unwrap();
        assert_eq!(got.len(), 3, "{clock:?}");
        for (i, s) in got.iter().enumerate() {
            let tick = i as u64 + 1;
            assert_eq!(s.header.seq, i as u64);
            assert_eq!(s.header.tick, tick);
            assert_eq!(s.header.stamp_ns, tick * 1_000_000);
            assert_eq!(s.header.source_stamp_ns, tick * 1_000_000 - 5);
            assert_eq!(s.counts[0], tick as i32);
            assert_eq!(s.status, Jr3Raw::STATUS_SATURATED);
        }
        assert_eq!(sub.lost_samples(), 0);
        assert_eq!(sub.last().unwrap().header.tick, 3);
    }
}

#[test]
fn two_prefixes_do_not_see_each_other() {
    let a = SystemContext::new(unique_prefix("a"), ClockMode::Realtime);
    let _cleanup_a = Cleanup(a.clone());
    let b = SystemContext::new(unique_prefix("b"), ClockMode::Realtime);
    let _cleanup_b = Cleanup(b.clone());
    let node_a = SystemNode::new(&a, "iso").unwrap();
    let node_b = SystemNode::new(&b, "iso").unwrap();
    let mut sub_a = Subscriber::<Wrench>::new(&node_a).unwrap();
    let mut sub_b = Subscriber::<Wrench>::new(&node_b).unwrap();
    let mut pub_a = Publisher::<Wrench>::new(&node_a).unwrap();
    pub_a.publish(stamp(1), |w| w.crf.force[2] = -10.0).unwrap();
    assert!(sub_a.wait(Duration::from_millis(100)).unwrap());
    assert_eq!(sub_a.try_recv().unwrap().unwrap().crf.force[2], -10.0);
    assert!(!sub_b.wait(Duration::from_millis(20)).unwrap());
    assert!(sub_b.try_recv().unwrap().is_none());
    // And the other way round.
    let mut pub_b = Publisher::<Wrench>::new(&node_b).unwrap();
    pub_b.publish(stamp(2), |w| w.crf.force[0] = 1.0).unwrap();
    assert_eq!(sub_b.try_recv().unwrap().unwrap().header.tick, 2);
    assert!(sub_a.try_recv().unwrap().is_none());
}

/// One node's JR3 raw subscriber and publisher, the subscriber made first;
/// fields drop in order, so the ports and the node go before the files.
struct Jr3Pair {
    sub: Subscriber<Jr3Raw>,
    publ: Publisher<Jr3Raw>,
    _node: SystemNode,
    _cleanup: Cleanup,
}

fn jr3_pair(tag: &str, clock: ClockMode) -> Jr3Pair {
    let ctx = SystemContext::new(unique_prefix(tag), clock);
    let cleanup = Cleanup(ctx.clone());
    let node = SystemNode::new(&ctx, tag).unwrap();
    Jr3Pair {
        sub: Subscriber::<Jr3Raw>::new(&node).unwrap(),
        publ: Publisher::<Jr3Raw>::new(&node).unwrap(),
        _node: node,
        _cleanup: cleanup,
    }
}

/// A JR3 raw subscriber's buffer, samples.
fn jr3_buffer() -> u64 {
    reflex_msgs::ChannelKind::Jr3Raw
        .spec()
        .qos
        .subscriber_buffer as u64
}

#[test]
fn tick_matched_receive_skips_older_and_keeps_newer() {
    let mut p = jr3_pair("tick", ClockMode::Lockstep);
    for tick in [1u64, 2, 3, 5] {
        p.publ.publish(stamp(tick), |_| {}).unwrap();
    }
    assert!(p.sub.recv_tick(0).unwrap().is_none());
    assert_eq!(p.sub.recv_tick(2).unwrap().unwrap().header.tick, 2);
    // Tick 4 never comes: 3 is consumed, 5 stays pending.
    assert!(!p.sub.has_tick(4).unwrap());
    assert_eq!(p.sub.next_tick().unwrap(), Some(5));
    assert_eq!(p.sub.recv_tick(5).unwrap().unwrap().header.tick, 5);
    assert!(p.sub.try_recv().unwrap().is_none());
}

#[test]
fn realtime_overflow_keeps_latest_and_counts_loss() {
    let mut p = jr3_pair("ovf", ClockMode::Realtime);
    let buffer = jr3_buffer();
    // One sample received first, so the subscriber knows where it stands.
    p.publ.publish(stamp(1), |_| {}).unwrap();
    assert_eq!(p.sub.try_recv().unwrap().unwrap().header.seq, 0);
    let n = buffer * 3;
    for tick in 0..n {
        p.publ.publish(stamp(tick + 2), |_| {}).unwrap();
    }
    let latest = *p.sub.latest().unwrap().unwrap();
    assert_eq!(latest.header.tick, n + 1, "latest wins");
    // The buffer held the newest `buffer` samples; the ones before were overwritten.
    assert_eq!(p.sub.received(), 1 + buffer);
    assert_eq!(p.sub.lost_samples(), n - buffer);
}

#[test]
fn late_subscriber_gets_history_of_one() {
    let ctx = SystemContext::new(unique_prefix("hist"), ClockMode::Lockstep);
    let _cleanup_ctx = Cleanup(ctx.clone());
    let node = SystemNode::new(&ctx, "hist").unwrap();
    let mut publ = Publisher::<Jr3Raw>::new(&node).unwrap();
    publ.publish(stamp(7), |_| {}).unwrap();
    let mut sub = Subscriber::<Jr3Raw>::new(&node).unwrap();
    publ.update_connections();
    assert_eq!(sub.try_recv().unwrap().unwrap().header.tick, 7);
}

/// iceoryx2 waits for a full lockstep reader only once that reader has
/// attached to the publisher, which it does on its first receive after the
/// publisher appeared. Until then its buffer takes the first samples and the
/// publisher goes on without it: a reader outside the lockstep chain must be
/// receiving before the chain can run a buffer ahead (docs/runtime.md).
#[test]
fn a_lockstep_reader_is_waited_for_only_from_its_first_receive() {
    let mut p = jr3_pair("attach", ClockMode::Lockstep);
    let buffer = jr3_buffer();
    let discards = backpressure_discards();

    // Not attached yet: the samples past its buffer are dropped at once,
    // without the publisher waiting for it (no discard at the block limit).
    for tick in 1..=buffer + 4 {
        p.publ.publish(stamp(tick), |_| {}).unwrap();
    }
    assert_eq!(
        backpressure_discards(),
        discards,
        "waited for a reader that never received"
    );
    let mut ticks = Vec::new();
    p.sub.drain(|s| ticks.push(s.header.tick)).unwrap();
    assert_eq!(ticks, (1..=buffer).collect::<Vec<_>>());

    // Attached by that receive: a full buffer now holds the publisher up to
    // the block limit, and only then is the sample skipped and counted.
    let first = buffer + 5;
    for tick in first..first + buffer {
        p.publ.publish(stamp(tick), |_| {}).unwrap();
    }
    assert_eq!(backpressure_discards(), discards);
    p.publ.publish(stamp(first + buffer), |_| {}).unwrap();
    assert_eq!(
        backpressure_discards(),
        discards + 1,
        "the full reader was waited for"
    );
    ticks.clear();
    p.sub.drain(|s| ticks.push(s.header.tick)).unwrap();
    assert_eq!(ticks, (first..first + buffer).collect::<Vec<_>>());
}

#[test]
fn bad_prefix_is_a_clear_error() {
    let ctx = SystemContext::new("Bad_Prefix", ClockMode::Realtime);
    let err = SystemNode::new(&ctx, "x").unwrap_err().to_string();
    assert!(err.contains("Bad_Prefix") && err.contains("a-z"), "{err}");
}
