//! Steady-state cycles allocate nothing (docs/architecture.md §9): a counting
//! global allocator counts heap allocations made by the measuring thread
//! only, after a warm-up, over channel publish/receive and over whole harness
//! cycles.
//!
//! That includes iceoryx2's own work: its `ipc` service wraps every loaned
//! sample's bookkeeping in a fresh `Rc`; reflex's service type
//! (`reflex_runtime::pooled::PooledIpc`) recycles those blocks, so a
//! steady-state publish calls the allocator not at all.

use std::time::Duration;

use reflex_msgs::Jr3Raw;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_test_kit::alloc::{Counted, start_counting, stop_counting};
use reflex_test_kit::iox::unique_prefix;

#[test]
fn the_counter_sees_allocations() {
    start_counting();
    let v: Vec<u64> = std::hint::black_box(vec![1, 2, 3]);
    let n = stop_counting();
    drop(v);
    assert!(n.allocs >= 1, "counting allocator is not counting");
}

#[test]
fn steady_state_publish_and_receive_allocate_nothing() {
    for clock in [ClockMode::Realtime, ClockMode::Lockstep] {
        let ctx = SystemContext::new(unique_prefix("ch"), clock);
        publish_receive_cycles(&ctx);
        remove_system_files(&ctx).unwrap();
    }
}

fn publish_receive_cycles(ctx: &SystemContext) {
    let clock = ctx.clock;
    {
        let node = SystemNode::new(ctx, "alloc").unwrap();
        let mut sub = Subscriber::<Jr3Raw>::new(&node).unwrap();
        let mut publ = Publisher::<Jr3Raw>::new(&node).unwrap();
        let mut cycle = |tick: u64| {
            let stamp = Stamp {
                tick,
                stamp_ns: tick,
                source_stamp_ns: tick,
            };
            publ.publish(stamp, |s| s.counts[0] = tick as i32).unwrap();
            assert!(sub.wait(Duration::from_millis(100)).unwrap());
            let got = sub.recv_tick(tick).unwrap().unwrap();
            assert_eq!(got.counts[0], tick as i32);
            let _ = sub.latest().unwrap();
        };
        for tick in 0..100 {
            cycle(tick);
        }
        start_counting();
        for tick in 100..2100 {
            cycle(tick);
        }
        let n = stop_counting();
        assert_eq!(
            n.allocs, 0,
            "{clock:?}: {n:?} in 2000 publish/receive cycles"
        );
    }
}

/// Publishes its tick on `hw/jr3/raw` and reads it back: a loop through
/// shared memory inside one service, stepping under the real harness.
struct Loopback {
    out: Publisher<Jr3Raw>,
    input: Subscriber<Jr3Raw>,
    warmup: u64,
    steps: u64,
    last_tick: Option<u64>,
    received: u64,
    published: u64,
    published_at_warmup: u64,
    allocs: Option<Counted>,
}

impl Service for Loopback {
    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Periodic
    }
    fn inputs_ready(&mut self, _tick: u64) -> Result<bool, ServiceError> {
        // Lockstep: the previous tick's sample must have come back.
        Ok(match self.last_tick {
            None => true,
            Some(prev) => self.input.has_tick(prev)?,
        })
    }
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        if self.steps == self.warmup {
            self.published_at_warmup = self.published;
            start_counting();
        }
        self.steps += 1;
        if let Some(prev) = self.last_tick
            && self.input.recv_tick(prev)?.is_some()
        {
            self.received += 1;
        }
        self.input.latest()?;
        let tick = cx.tick();
        self.out
            .publish(cx.stamp(), |s| s.counts[0] = tick as i32)?;
        self.published += 1;
        self.last_tick = Some(tick);
        Ok(())
    }
    fn lost_samples(&self) -> u64 {
        self.input.lost_samples()
    }
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        self.allocs = Some(stop_counting());
        self.published -= self.published_at_warmup;
        Ok(())
    }
}

/// What a loopback run measured.
struct Measured {
    received: u64,
    published: u64,
    allocs: Option<Counted>,
}

fn run_loopback(clock: ClockMode, steps: u64) -> Measured {
    let ctx = SystemContext::new(unique_prefix("h"), clock);
    let measured = run_loopback_in(&ctx, steps);
    remove_system_files(&ctx).unwrap();
    measured
}

fn run_loopback_in(ctx: &SystemContext, steps: u64) -> Measured {
    let ctx = ctx.clone();
    let mut options = HarnessOptions::new("loopback", ctx, 1000.0);
    options.max_steps = Some(steps);
    options.handle_signals = false;
    let mut runner = Runner::new(options).unwrap();
    let mut service = Loopback {
        out: Publisher::new(runner.node()).unwrap(),
        input: Subscriber::new(runner.node()).unwrap(),
        warmup: 50,
        steps: 0,
        last_tick: None,
        received: 0,
        published: 0,
        published_at_warmup: 0,
        allocs: None,
    };
    let stats = runner.run(&mut service).unwrap();
    assert_eq!(stats.cycles, steps);
    Measured {
        received: service.received,
        published: service.published,
        allocs: service.allocs,
    }
}

/// Nothing allocates in the measured window: the service's own samples,
/// its heartbeats, the waits and the system-state reads.
fn check_counted(s: &Measured) {
    let n = s.allocs.expect("measured");
    assert!(s.published > 0, "nothing was published in the window");
    assert_eq!(
        n.allocs, 0,
        "allocations over {} published samples: {n:?}",
        s.published
    );
}

#[test]
fn steady_state_harness_cycles_allocate_nothing_lockstep() {
    let s = run_loopback(ClockMode::Lockstep, 3000);
    // Every step after the first read back the previous tick.
    assert_eq!(s.received, 2999);
    check_counted(&s);
}

#[test]
fn steady_state_harness_cycles_allocate_nothing_realtime() {
    // 300 periods at 1 kHz: also covers the absolute timer and ~30 heartbeats.
    let s = run_loopback(ClockMode::Realtime, 300);
    check_counted(&s);
}
