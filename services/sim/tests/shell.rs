//! The sim shell under the real harness in lockstep, against an in-test
//! "merlin-link" that follows the link contract over the real pseudo-
//! terminal: it opens the symlink with serialport, reads exactly the
//! truth's `servo_tx_bytes` on every link tick, handshakes, streams
//! `JointTargets` and publishes `SlaveState` with its `host_tx_bytes`.

#![allow(clippy::needless_range_loop)]

use crate::common;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::Host;
use reflex_merlin_proto::{EncoderScale, FaultCode, TargetFlags};
use reflex_msgs::{SimTruth, SlaveState};
use reflex_runtime::devices::sim_device_path;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_sim::{SimPty, SimService, SimSetup};
use reflex_test_kit::alloc;
use reflex_test_kit::iox::unique_prefix;

/// The sim service with its own code (step, inputs_ready, idle) counted
/// for heap allocations from step `count_from` on.
struct Counted {
    inner: SimService,
    steps: u64,
    count_from: u64,
}

impl Counted {
    fn on(&self) -> bool {
        self.steps >= self.count_from
    }
}

fn counted<R>(on: bool, f: impl FnOnce() -> R) -> R {
    alloc::set_counting(on);
    let r = f();
    alloc::set_counting(false);
    r
}

impl Service for Counted {
    fn init(&mut self, node: &SystemNode) -> Result<(), ServiceError> {
        self.inner.init(node)
    }
    fn trigger(&mut self) -> Trigger<'_> {
        self.inner.trigger()
    }
    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        counted(self.on(), || self.inner.inputs_ready(tick))
    }
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        let r = counted(self.on(), || self.inner.step(cx));
        self.steps += 1;
        r
    }
    fn idle(&mut self) -> Result<(), ServiceError> {
        counted(self.on(), || self.inner.idle())
    }
    fn lost_samples(&self) -> u64 {
        self.inner.lost_samples()
    }
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        self.inner.shutdown()
    }
}

/// Base ticks per link tick (1 kHz system, 250 Hz link).
const N: u64 = 4;
const Q0_DEG: [f64; 6] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];
/// The joint target: a few degrees from the start.
const GOAL_OFFSET_DEG: [f64; 6] = [4.0, 0.0, -3.0, 0.0, 2.0, 0.0];
/// Target ramp per link cycle (well inside the servo's 3° step limit).
const RAMP_DEG_PER_CYCLE: f64 = 0.25;

/// What the sim thread reports after its run.
#[derive(Debug)]
struct SimSummary {
    cycles: u64,
    servo_tx: u64,
    host_rx: u64,
    port_open: bool,
    timeout_fault: bool,
    /// Heap allocations by the sim's own code after warm-up.
    allocs: u64,
}

/// The test's merlin-link.
struct LinkHost {
    port: Option<serialport::TTYPort>,
    host: Host,
    read_total: u64,
    tx_total: u64,
    cycle: u64,
    read_error: Option<std::io::ErrorKind>,
}

impl LinkHost {
    fn open(link: &Path) -> Self {
        let port = serialport::new(link.to_string_lossy(), common::BAUD)
            .timeout(Duration::from_millis(20))
            .open_native()
            .expect("the host opens the sim's symlink");
        Self {
            port: Some(port),
            host: Host::new(),
            read_total: 0,
            tx_total: 0,
            cycle: 0,
            read_error: None,
        }
    }

    /// Reads until the total read reaches `servo_tx` (what the sim says
    /// it wrote); a read error (the sim closed the line) is recorded.
    fn read_to(&mut self, servo_tx: u64) {
        let Some(port) = &mut self.port else { return };
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut buf = [0u8; 1024];
        while self.read_total < servo_tx && self.read_error.is_none() {
            let want = ((servo_tx - self.read_total) as usize).min(buf.len());
            match port.read(&mut buf[..want]) {
                Ok(n) => {
                    self.read_total += n as u64;
                    self.host.receive(&buf[..n]);
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => self.read_error = Some(e.kind()),
            }
            assert!(
                Instant::now() < deadline,
                "read {} of {servo_tx} servo bytes",
                self.read_total
            );
        }
    }

    /// One read attempt with nothing due (to see the line's state).
    fn probe(&mut self) {
        let Some(port) = &mut self.port else { return };
        let mut buf = [0u8; 64];
        match port.read(&mut buf) {
            Ok(n) => {
                self.read_total += n as u64;
                self.host.receive(&buf[..n]);
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => self.read_error = Some(e.kind()),
        }
    }

    /// The bytes of this link cycle: the host heartbeat first, then
    /// targets ramping from the first reported position to the goal.
    fn cycle_bytes(&mut self) -> Vec<u8> {
        self.cycle += 1;
        if self.cycle == 1 {
            return self.host.heartbeat(4000);
        }
        let Some(first) = self.host.states.first() else {
            return Vec::new();
        };
        let c0 = first.positions;
        let per_rad = EncoderScale::DEFAULT.counts_per_rad();
        let frac_deg = RAMP_DEG_PER_CYCLE * (self.cycle - 1) as f64;
        let targets = std::array::from_fn(|j| {
            let off = GOAL_OFFSET_DEG[j];
            let d = off.signum() * frac_deg.min(off.abs());
            c0[j] + (d.to_radians() * per_rad[j]).round() as i32
        });
        self.host.targets(TargetFlags::ENABLE, targets)
    }

    fn write(&mut self, bytes: &[u8]) {
        let Some(port) = &mut self.port else { return };
        if self.read_error.is_some() {
            return; // the sim closed the line; a real link would be faulted
        }
        match port.write_all(bytes) {
            Ok(()) => self.tx_total += bytes.len() as u64,
            Err(e) => self.read_error = Some(e.kind()),
        }
    }
}

/// Runs the sim for `ticks` lockstep ticks against the test host; calls
/// `check(truth, host, link_path)` on every truth. Returns every truth.
fn run_link(
    tag: &str,
    scenario: &str,
    ticks: u64,
    mut check: impl FnMut(&SimTruth, &LinkHost, &Path),
) -> (Vec<SimTruth>, LinkHost, SimSummary) {
    let ctx = SystemContext::new(unique_prefix(tag), ClockMode::Lockstep);
    let link: PathBuf = sim_device_path(&ctx.prefix, "merlin");
    let _cleanup = Cleanup(ctx.clone(), link.clone());
    {
        // The host's ports exist before the sim's first tick.
        let node = SystemNode::new(&ctx, "merlin-link").unwrap();
        let mut truth = Subscriber::<SimTruth>::new(&node).unwrap();
        let mut state = Publisher::<SlaveState>::new(&node).unwrap();

        let cfg = common::world_config(scenario);
        let setup = SimSetup {
            world: common::world(scenario),
            faults: cfg.faults.clone(),
            seed: cfg.seed,
            pty: SimPty::open(&link, common::BAUD).unwrap(),
            ticks_per_step: Some(N),
            origin: "test.toml".into(),
            master: None,
        };
        let mut host = LinkHost::open(&link);
        let thread_ctx = ctx.clone();
        let sim = std::thread::spawn(move || {
            let mut options = HarnessOptions::new("sim", thread_ctx, 1000.0);
            options.max_steps = Some(ticks);
            options.handle_signals = false;
            let mut runner = Runner::new(options).unwrap();
            let mut counted = Counted {
                inner: SimService::new(runner.node(), setup).unwrap(),
                steps: 0,
                count_from: WARM_UP,
            };
            let stats = runner.run(&mut counted).unwrap();
            let allocs = alloc::counted().allocs;
            let service = counted.inner;
            SimSummary {
                allocs,
                cycles: stats.cycles,
                servo_tx: service.servo_tx_bytes(),
                host_rx: service.host_rx_bytes(),
                port_open: service.port_open(),
                timeout_fault: service
                    .world()
                    .servo_cpu()
                    .fault_latched(FaultCode::COMMAND_TIMEOUT),
            }
        });

        let mut truths = Vec::with_capacity(ticks as usize);
        for k in 0..ticks {
            let deadline = Instant::now() + Duration::from_secs(30);
            let t = loop {
                if let Some(t) = truth.try_recv().unwrap() {
                    break t;
                }
                assert!(Instant::now() < deadline, "no truth for tick {k}");
                truth.wait(Duration::from_millis(5)).unwrap();
            };
            assert_eq!(t.header.tick, k);
            if k % N == 0 {
                host.read_to(t.servo_tx_bytes);
                if host.read_error.is_none() && std::fs::symlink_metadata(&link).is_err() {
                    host.probe();
                }
                let bytes = host.cycle_bytes();
                host.write(&bytes);
                state.update_connections();
                let stamp = Stamp {
                    tick: k,
                    stamp_ns: k * 1_000_000,
                    source_stamp_ns: t.header.stamp_ns,
                };
                let tx = host.tx_total;
                state.publish(stamp, |s| s.host_tx_bytes = tx).unwrap();
            }
            check(&t, &host, &link);
            truths.push(t);
        }
        let summary = sim.join().expect("the sim thread does not panic");
        (truths, host, summary)
    }
}

/// Removes the test system's iceoryx2 files and device directory, also
/// when an assertion fails.
struct Cleanup(SystemContext, PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_system_files(&self.0);
        if let Some(dir) = self.1.parent() {
            let _ = std::fs::remove_dir(dir);
        }
    }
}

const FREE: &str = "[world.merlin]\ninitial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]\n";
const TICKS: u64 = 1500;
/// Steps before allocations are counted (handshake, first frames, first warnings).
const WARM_UP: u64 = 200;

#[test]
fn streamed_targets_move_the_arm_there_and_two_runs_are_bit_identical() {
    // The counter counts (on this thread, only while on).
    let before = alloc::counted().allocs;
    let v = counted(true, || Vec::<u8>::with_capacity(8));
    assert_eq!(alloc::counted().allocs, before + 1, "{}", v.capacity());
    let mut link_ticks_checked = 0;
    let (a, host, summary) = run_link("move", FREE, TICKS, |t, host, _| {
        if t.header.tick % N == 0 {
            // The host read exactly what the sim reported as written.
            assert_eq!(host.read_total, t.servo_tx_bytes);
            link_ticks_checked += 1;
        }
    });
    assert_eq!(summary.cycles, TICKS);
    assert_eq!(link_ticks_checked, TICKS / N);
    assert!(!host.host.heartbeats.is_empty(), "servo heartbeat seen");
    assert!(
        host.host.faults.is_empty(),
        "no servo fault: {:?}",
        host.host.faults
    );
    assert_eq!(host.host.errors, 0, "a clean line");
    // Streaming: one JointState per JointTargets, from the second cycle on.
    assert!(host.host.states.len() as u64 > TICKS / N - 10);
    // Every host byte of the last-but-one link tick reached the servo.
    assert!(summary.host_rx <= host.tx_total);
    assert!(
        summary.host_rx + 64 >= host.tx_total,
        "{summary:?} vs {}",
        host.tx_total
    );
    assert_eq!(summary.servo_tx, a.last().unwrap().servo_tx_bytes);
    assert!(!summary.port_open, "shutdown closes the pty");
    assert!(!summary.timeout_fault);
    assert_eq!(
        summary.allocs, 0,
        "steady-state sim cycles allocate nothing"
    );

    // Physics: the arm is at the goal, at rest.
    let last = a.last().unwrap();
    for j in 0..6 {
        let goal = (Q0_DEG[j] + GOAL_OFFSET_DEG[j]).to_radians();
        let err = (last.merlin_q[j] - goal).abs();
        assert!(
            err < 0.05_f64.to_radians(),
            "joint {}: {:.4}° off",
            j + 1,
            err.to_degrees()
        );
        assert!(
            last.merlin_qd[j].abs() < 0.01,
            "joint {} still moving",
            j + 1
        );
    }
    let moved = (last.merlin_q[0] - a[0].merlin_q[0]).to_degrees();
    assert!((moved - 4.0).abs() < 0.05, "joint 1 moved {moved}°");
    assert!(a.iter().all(|t| !t.in_contact));

    // Determinism across the serial link: the same run again.
    let (b, _, _) = run_link("move2", FREE, TICKS, |_, _, _| {});
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!(x == y, "truth differs at tick {}", x.header.tick);
    }
}

#[test]
fn close_port_removes_the_link_and_the_hosts_read_fails() {
    // Closed at tick 300, with the host streaming.
    let scenario = format!("{FREE}[[world.faults]]\nat_s = 0.3\nkind = \"close_port\"\n");
    let (truths, host, summary) = run_link("close", &scenario, 700, |t, _, link| {
        let exists = std::fs::symlink_metadata(link).is_ok();
        let k = t.header.tick;
        // The sim runs at most one link period ahead of the host's states,
        // so the link still exists well before tick 300, and is gone from it on.
        if k >= 300 {
            assert!(!exists, "link still there at tick {k}");
        } else if k + 2 * N < 300 {
            assert!(exists, "link gone at tick {k}");
        }
    });
    assert_eq!(summary.cycles, 700);
    assert!(!summary.port_open);
    assert!(
        host.read_error.is_some(),
        "the host's read errors after the close"
    );
    // The sim wrote nothing more once closed.
    let at_close = truths[300].servo_tx_bytes;
    assert_eq!(truths.last().unwrap().servo_tx_bytes, at_close);
    // The arm holds by the servo's own command timeout.
    assert!(
        summary.timeout_fault,
        "command timeout latched: {summary:?}"
    );
    let q_close = truths[330].merlin_q;
    let q_end = truths.last().unwrap().merlin_q;
    for j in 0..6 {
        assert!(
            (q_end[j] - q_close[j]).abs() < 1e-3,
            "joint {} drifted",
            j + 1
        );
    }
}
