//! Shared by the reader's service tests: the shipped config files, a unique
//! system prefix, the reader built from them, and the reader service run
//! under the real lockstep harness on a thread.

#![allow(dead_code)]

use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use reflex_jr3_reader::{Jr3Reader, Jr3ReaderService, PoseSource, SimJr3, build_reader};
use reflex_msgs::Health;
use reflex_runtime::harness::{CycleStats, HarnessOptions, Runner};
use reflex_runtime::{Subscriber, SystemContext};

pub const Q0_DEG: [f64; 6] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];

/// A file of the repository's `config/`.
pub fn config(rel: &str) -> PathBuf {
    reflex_test_kit::repo::config_path(rel)
}

pub use reflex_test_kit::iox::unique_prefix;

/// The reader of the shipped jr3.toml and Merlin arm file, at 1 kHz.
pub fn build() -> (Jr3Reader, PoseSource) {
    build_reader(
        &config("jr3.toml"),
        &config("arms/merlin.toml"),
        1000.0,
        Q0_DEG.map(f64::to_radians),
        vec![],
    )
    .unwrap()
}

/// What a reader thread reports when its run ends.
pub struct ReaderRun {
    pub stats: CycleStats,
    pub commanded_tares: u64,
    pub refused_commands: u64,
}

/// Runs the reader service for `ticks` lockstep steps on its own thread.
pub fn spawn_reader(ctx: &SystemContext, ticks: u64) -> JoinHandle<ReaderRun> {
    let ctx = ctx.clone();
    std::thread::spawn(move || {
        let mut options = HarnessOptions::new("jr3-reader", ctx, 1000.0);
        options.max_steps = Some(ticks);
        options.handle_signals = false;
        let mut runner = Runner::new(options).unwrap();
        let (reader, pose) = build();
        let sensor = SimJr3::new(runner.node()).unwrap();
        let mut service = Jr3ReaderService::new(runner.node(), sensor, reader, pose).unwrap();
        let stats = runner.run(&mut service).unwrap();
        let r = service.reader();
        ReaderRun {
            stats,
            commanded_tares: r.commanded_tares(),
            refused_commands: r.refused_commands(),
        }
    })
}

/// Waits for the reader's first heartbeat: its ports exist from then on.
pub fn wait_for_heartbeat(health: &mut Subscriber<Health>) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while health.latest().unwrap().is_none() {
        assert!(Instant::now() < deadline, "no heartbeat from the reader");
        health.wait(Duration::from_millis(10)).unwrap();
    }
}

/// The reader's wrench of tick `k` (it answers every raw sample with one).
pub fn next_wrench(
    wrench: &mut Subscriber<reflex_msgs::Wrench>,
    health: &mut Subscriber<Health>,
    k: u64,
) -> reflex_msgs::Wrench {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        health.latest().unwrap();
        if let Some(w) = wrench.try_recv().unwrap() {
            return w;
        }
        assert!(Instant::now() < deadline, "no wrench for tick {k}");
        wrench.wait(Duration::from_millis(5)).unwrap();
    }
}
