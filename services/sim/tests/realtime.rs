//! The sim shell in realtime: a periodic source that steps the world once
//! per tick of wall time (catching up after a late wake), never waits for
//! the host, and reads and writes the pty without blocking. Asserts the
//! accounting and the physics, not the timing.

// Joint-indexed checks read as the physics does.
#![allow(clippy::needless_range_loop)]

use crate::common;

use std::io::{Read, Write};
use std::time::Duration;

use common::Host;
use reflex_msgs::SimTruth;
use reflex_runtime::devices::sim_device_path;
use reflex_runtime::harness::{HarnessOptions, Runner, Service};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Subscriber, SystemContext, SystemNode};
use reflex_sim::{SimPty, SimService, SimSetup};
use reflex_test_kit::iox::unique_prefix;

const STEPS: u64 = 300;

#[test]
fn realtime_ticks_are_contiguous_the_line_works_and_the_idle_arm_holds() {
    let ctx = SystemContext::new(unique_prefix("rt"), ClockMode::Realtime);
    let link = sim_device_path(&ctx.prefix, "merlin");
    let _cleanup = Cleanup(ctx.clone(), link.clone());
    {
        let node = SystemNode::new(&ctx, "probe").unwrap();
        let mut truth = Subscriber::<SimTruth>::new(&node).unwrap();
        let scenario = "[world.merlin]\ninitial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]\n";
        let cfg = common::world_config(scenario);
        let setup = SimSetup {
            world: common::world(scenario),
            faults: cfg.faults.clone(),
            seed: cfg.seed,
            pty: SimPty::open(&link, common::BAUD).unwrap(),
            ticks_per_step: Some(4), // ignored in realtime: nothing waits
            origin: "test.toml".into(),
            master: None,
        };
        let mut port = serialport::new(link.to_string_lossy(), common::BAUD)
            .timeout(Duration::from_millis(5))
            .open_native()
            .unwrap();
        let mut host = Host::new();
        let hb = host.heartbeat(4000);
        port.write_all(&hb).unwrap();

        let thread_ctx = ctx.clone();
        let sim = std::thread::spawn(move || {
            let mut options = HarnessOptions::new("sim", thread_ctx, 1000.0);
            options.max_steps = Some(STEPS);
            options.handle_signals = false;
            let mut runner = Runner::new(options).unwrap();
            let mut service = SimService::new(runner.node(), setup).unwrap();
            runner.run(&mut service).unwrap();
            let handshake = service.world().servo_cpu().host_handshake();
            (
                service.world().tick_count(),
                service.lost_samples(),
                service.servo_tx_bytes(),
                service.host_rx_bytes(),
                handshake,
            )
        });

        let mut samples = Vec::new();
        let mut read = 0u64;
        let mut buf = [0u8; 256];
        while !sim.is_finished() {
            truth.drain(|t| samples.push(*t)).unwrap();
            if let Ok(n) = port.read(&mut buf) {
                read += n as u64;
                host.receive(&buf[..n]);
            }
        }
        let (world_ticks, skipped, servo_tx, host_rx, handshake) = sim.join().unwrap();
        truth.drain(|t| samples.push(*t)).unwrap();
        while let Ok(n) = port.read(&mut buf) {
            if n == 0 {
                break;
            }
            read += n as u64;
            host.receive(&buf[..n]);
        }

        // Every world tick published once, ticks = seq + skipped ones.
        assert!(
            world_ticks >= STEPS,
            "catch-up steps at least one tick per wake"
        );
        let last = samples.last().expect("truth samples");
        assert_eq!(last.header.seq + 1, world_ticks);
        assert_eq!(last.header.tick + 1, world_ticks + skipped);
        if skipped == 0 {
            assert!(samples.iter().all(|t| t.header.tick == t.header.seq));
        }
        assert!(
            samples
                .windows(2)
                .all(|w| w[1].header.tick > w[0].header.tick)
        );

        // The line both ways: the host got the servo's bytes (but for what
        // the closing pty may discard of the last idle frames), the servo
        // the host's heartbeat, and accepted it.
        assert!(
            read <= servo_tx && servo_tx - read <= 128,
            "{read} of {servo_tx}"
        );
        assert!(!host.heartbeats.is_empty(), "servo boot heartbeat read");
        assert_eq!(host_rx, hb.len() as u64);
        assert_eq!(handshake, Some(Ok(())));

        // Physics: no command, the servo holds the start pose.
        let q0 = [0.0f64, -45.0, 30.0, 0.0, 45.0, 0.0].map(f64::to_radians);
        for j in 0..6 {
            assert!((last.merlin_q[j] - q0[j]).abs() < 1e-4, "joint {}", j + 1);
        }
    }
}

/// Removes the test system's iceoryx2 files and device directory, also
/// when an assertion fails.
struct Cleanup(SystemContext, std::path::PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_system_files(&self.0);
        if let Some(dir) = self.1.parent() {
            let _ = std::fs::remove_dir(dir);
        }
    }
}
