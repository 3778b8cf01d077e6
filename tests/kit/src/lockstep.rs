//! The lockstep rig of a service test (feature `lockstep`): the service
//! under the real harness on a thread of its own, in a system of its own,
//! with the test playing every other service: it publishes their samples of
//! tick k, then waits for the service's output of tick k.
//!
//! - [`in_system`]: a lockstep system under a unique prefix, whose iceoryx2
//!   files are removed once the test is done with it;
//! - [`spawn`], [`spawn_counted`]: the service run for a number of steps,
//!   the latter counting its steps' heap allocations after a warm-up;
//! - [`Heartbeats`]: the service's first heartbeat (its ports exist from
//!   then on), drained while [`next`] waits for its sample of tick k.
//!
//! Which channels, samples and values a test uses stays in the test. No
//! result depends on wall time: the deadlines only turn a hang into a
//! failure that names what never came.

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use reflex_msgs::{Health, Sample};
use reflex_runtime::harness::{AllocCounted, CycleStats, HarnessOptions, Runner, Service};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Subscriber, SystemContext, SystemNode};

use crate::alloc::allocations;
use crate::iox::unique_prefix;

/// How long one wait may last before the test fails instead of hanging.
pub const HANG_AFTER: Duration = Duration::from_secs(30);

/// Runs `test` in a lockstep system of its own, under
/// [`unique_prefix`]`(tag)`, then removes the system's iceoryx2 files.
///
/// Every node and port `test` opens must be dropped, and the service's
/// thread joined, when it returns (the removal refuses while a node of the
/// system is alive): return plain results, and assert on them after this
/// call where a failed assertion should not leave files behind.
///
/// # Panics
/// If the files cannot be removed; whatever `test` panics with (its files
/// are then left for [`crate::iox::remove_leftovers`]).
pub fn in_system<R>(tag: &str, test: impl FnOnce(&SystemContext) -> R) -> R {
    let ctx = SystemContext::new(unique_prefix(tag), ClockMode::Lockstep);
    let result = test(&ctx);
    remove_system_files(&ctx).expect("removing the test system's iceoryx2 files");
    result
}

/// Runs service `name` at `rate_hz` for `steps` lockstep steps on a thread
/// of its own; `build` makes the service with the runner's node (on that
/// thread: the runner stays there). Joining gives the run's stats.
///
/// # Panics
/// On the service's thread, if the runner cannot start or the run fails.
pub fn spawn<S: Service>(
    ctx: &SystemContext,
    name: &str,
    rate_hz: f64,
    steps: u64,
    build: impl FnOnce(&Runner) -> S + Send + 'static,
) -> JoinHandle<CycleStats> {
    let (ctx, name) = (ctx.clone(), name.to_owned());
    std::thread::spawn(move || {
        let mut runner = runner(ctx, &name, rate_hz, steps);
        let mut service = build(&runner);
        run(&mut runner, &mut service, &name)
    })
}

/// [`spawn`], counting the heap allocations of every step after the first
/// `warmup` (channels connect on their first sends, which may allocate).
/// Joining gives the run's stats and that count.
///
/// The count is the kit's per-thread one ([`crate::alloc`]): the test
/// binary must install it (`reflex_test_kit::counting_allocator!()`).
///
/// # Panics
/// On the service's thread, if the counting allocator is not installed,
/// the runner cannot start or the run fails.
pub fn spawn_counted<S: Service>(
    ctx: &SystemContext,
    name: &str,
    rate_hz: f64,
    steps: u64,
    warmup: u64,
    build: impl FnOnce(&Runner) -> S + Send + 'static,
) -> JoinHandle<(CycleStats, usize)> {
    let (ctx, name) = (ctx.clone(), name.to_owned());
    std::thread::spawn(move || {
        // A count of 0 proves nothing unless this thread is being counted.
        crate::alloc::assert_counting_this_thread();
        let mut runner = runner(ctx, &name, rate_hz, steps);
        let mut counted = AllocCounted::new(build(&runner), allocations, warmup);
        let stats = run(&mut runner, &mut counted, &name);
        (stats, counted.allocations())
    })
}

fn runner(ctx: SystemContext, name: &str, rate_hz: f64, steps: u64) -> Runner {
    let mut options = HarnessOptions::new(name, ctx, rate_hz);
    options.max_steps = Some(steps);
    // Signals are the test process's, not this service's.
    options.handle_signals = false;
    Runner::new(options).unwrap_or_else(|e| panic!("{name}: runner: {e}"))
}

fn run<S: Service>(runner: &mut Runner, service: &mut S, name: &str) -> CycleStats {
    runner
        .run(service)
        .unwrap_or_else(|e| panic!("{name}: run: {e}"))
}

/// The heartbeats of the service under test (`system/health/<name>`).
///
/// Drained on every poll: the harness publishes them in lockstep, and a
/// lockstep publisher waits for a full subscriber, so heartbeats left
/// unread would stall the service.
#[derive(Debug)]
pub struct Heartbeats {
    name: String,
    health: Subscriber<Health>,
}

impl Heartbeats {
    /// Subscribes on `node` to service `name`'s heartbeats and waits for the
    /// first: the service's ports exist from then on, so the test's
    /// publishers can connect to them (`update_connections`).
    ///
    /// # Panics
    /// If the channel cannot be opened, or no heartbeat comes within
    /// [`HANG_AFTER`].
    pub fn first(node: &SystemNode, name: &str) -> Self {
        let channel = format!("system/health/{name}");
        let mut health =
            Subscriber::<Health>::on(node, &channel).unwrap_or_else(|e| panic!("{channel}: {e}"));
        let deadline = Instant::now() + HANG_AFTER;
        while health.latest().expect("heartbeats").is_none() {
            assert!(Instant::now() < deadline, "no heartbeat from {name}");
            health.wait(Duration::from_millis(10)).expect("wait");
        }
        Self {
            name: name.to_owned(),
            health,
        }
    }

    /// Reads every heartbeat received so far.
    ///
    /// # Panics
    /// If the channel fails.
    pub fn drain(&mut self) {
        self.health.latest().expect("heartbeats");
    }

    /// The newest heartbeat, once every one received is drained.
    ///
    /// # Panics
    /// If the channel fails (there is one heartbeat at least: [`Self::first`]).
    pub fn last(&mut self) -> Health {
        *self
            .health
            .latest()
            .expect("heartbeats")
            .expect("the first heartbeat at least")
    }
}

/// The next sample on `sub`, the one the service publishes for tick `k`
/// (`k` names the wait in a failure; the test checks the sample's tick),
/// with `health` drained while it waits.
///
/// # Panics
/// If a channel fails, or no sample comes within [`HANG_AFTER`].
pub fn next<T: Sample>(sub: &mut Subscriber<T>, health: &mut Heartbeats, k: u64) -> T {
    let deadline = Instant::now() + HANG_AFTER;
    loop {
        health.drain();
        if let Some(s) = sub.try_recv().expect("receive") {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "no {} from {} for tick {k}",
            sub.channel(),
            health.name
        );
        sub.wait(Duration::from_millis(5)).expect("wait");
    }
}
