//! The merlin-link service under the real harness in lockstep, over a real
//! pseudo-terminal, against a sim stub in this process that follows the
//! link contract: before step k it waits for the state of the last link
//! tick ≤ k − 1 and reads exactly that state's `host_tx_bytes`; it steps
//! the `SlaveWorld`, writes the servo's bytes, then publishes `sim/truth`
//! (with `servo_tx_bytes`), the command and the wrench of tick k.

use crate::rig::link::*;

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use nalgebra::Vector6;
use reflex_merlin_link::{MerlinLinkService, MerlinPort, SerialMerlinPort};
use reflex_merlin_proto::EncoderScale;
use reflex_msgs::{Health, SimTruth, SlaveState, TeleopCommand, Twist, Wrench};
use reflex_runtime::{Publisher, Stamp, Subscriber, SystemNode};
use reflex_sim::WorldOutputs;
use reflex_test_kit::lockstep::{self, Heartbeats, next};
use serialport::{SerialPort, TTYPort};

const TICKS: u64 = 1200;
/// The command starts moving at this tick (deadman pressed from tick 0).
const MOVE_AT: u64 = 300;
const VZ: f64 = -0.01;

fn open_serial(path: &std::path::Path, baud: u32) -> std::io::Result<Box<dyn MerlinPort>> {
    Ok(Box::new(SerialMerlinPort::open(path, baud)?))
}

/// Reopening is refused in these tests: a freed /dev/pts number may be
/// another test's pty by then.
fn no_reopen(path: &std::path::Path, _baud: u32) -> std::io::Result<Box<dyn MerlinPort>> {
    Err(std::io::Error::other(format!(
        "{}: not reopened in tests",
        path.display()
    )))
}

struct Run {
    states: Vec<SlaveState>,
    final_q: [f64; 6],
    z_at_move: f64,
    z_end: f64,
    host_bytes_read: u64,
    /// The service's last heartbeat.
    health: Health,
}

/// One lockstep run; with `hang_up_at`, the sim stub closes its end of the
/// pty at that tick and steps on without the host.
fn run_once(hang_up_at: Option<u64>) -> Run {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let mut master = Some(master);
    let path = PathBuf::from(slave.name().expect("pty name"));
    drop(slave);
    if let Some(m) = master.as_mut() {
        m.set_timeout(Duration::from_millis(1))
            .expect("master timeout");
    }

    lockstep::in_system("ls", move |ctx| {
        let service = lockstep::spawn(ctx, "merlin-link", 250.0, TICKS, move |runner| {
            let world = world("");
            let core = link_core(
                control_config(),
                Vector6::from(world.arm().q),
                EncoderScale::DEFAULT,
            );
            let port = open_serial(&path, BAUD).expect("opens the pty");
            MerlinLinkService::new(
                runner.node(),
                core,
                Some(port),
                path,
                BAUD,
                no_reopen,
                250.0,
            )
            .expect("service")
        });

        let node = SystemNode::new(ctx, "sim-stub").expect("node");
        let mut truth = Publisher::<SimTruth>::new(&node).expect("truth");
        let mut command = Publisher::<TeleopCommand>::new(&node).expect("command");
        let mut wrench = Publisher::<Wrench>::new(&node).expect("wrench");
        let mut state = Subscriber::<SlaveState>::new(&node).expect("state");
        let mut health = Heartbeats::first(&node, "merlin-link");
        truth.update_connections();
        command.update_connections();
        wrench.update_connections();

        let mut world = world("");
        let mut out = WorldOutputs::default();
        let mut states: Vec<SlaveState> = Vec::new();
        let mut read_total = 0u64;
        let mut servo_total = 0u64;
        let mut buf = [0u8; 1024];
        let mut z_at_move = 0.0;
        for k in 0..TICKS {
            let mut host_bytes = Vec::new();
            if Some(k) == hang_up_at {
                master = None;
            }
            if k >= 1 {
                let m = (k - 1) / LINK_EVERY * LINK_EVERY;
                while states.last().is_none_or(|s| s.header.tick < m) {
                    states.push(next(&mut state, &mut health, m));
                }
            }
            if let Some(master) = master.as_mut() {
                let want = states.last().map_or(0, |s| s.host_tx_bytes);
                let deadline = Instant::now() + Duration::from_secs(5);
                while read_total < want {
                    let n = master.bytes_to_read().expect("bytes_to_read") as usize;
                    if n > 0 {
                        let n = master.read(&mut buf[..n.min(1024)]).expect("read");
                        host_bytes.extend_from_slice(&buf[..n]);
                        read_total += n as u64;
                    } else {
                        assert!(Instant::now() < deadline, "host bytes missing at {k}");
                        std::thread::sleep(Duration::from_micros(100));
                    }
                }
            }
            if let (Some(s), Some(_)) = (states.last(), &master) {
                assert_eq!(read_total, s.host_tx_bytes, "exact byte count at tick {k}");
            }
            world.step(&host_bytes, &mut out);
            if let Some(master) = master.as_mut() {
                master.write_all(out.tx_bytes()).expect("write");
            }
            servo_total += out.tx_bytes().len() as u64;
            if k == MOVE_AT {
                z_at_move = out.truth.mrf_position_crf[2];
            }
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * TICK_NS,
                source_stamp_ns: k * TICK_NS,
            };
            truth
                .publish(stamp, |t| {
                    t.merlin_q = out.truth.q;
                    t.servo_tx_bytes = servo_total;
                })
                .expect("truth");
            let vz = if k >= MOVE_AT { VZ } else { 0.0 };
            // The grip sample's stamp, distinct from the tick's.
            let grip = Stamp {
                source_stamp_ns: k * TICK_NS + 7,
                ..stamp
            };
            command
                .publish(grip, |c| {
                    c.mode = 0;
                    c.twist = Twist::from_array([0.0, 0.0, vz, 0.0, 0.0, 0.0]);
                    c.deadman = true;
                    c.valid = true;
                })
                .expect("command");
            wrench.publish(stamp, |_| {}).expect("wrench");
        }
        let stats = service.join().expect("service thread");
        assert_eq!(stats.cycles, TICKS);
        while let Some(s) = state.try_recv().expect("state") {
            states.push(s);
        }
        for s in &states {
            // The joint command's source is the operator command it acted on.
            assert_eq!(
                s.header.source_stamp_ns,
                s.header.tick * TICK_NS + 7,
                "tick {}",
                s.header.tick
            );
        }
        Run {
            states,
            final_q: out.truth.q,
            z_at_move,
            z_end: out.truth.mrf_position_crf[2],
            host_bytes_read: read_total,
            health: health.last(),
        }
    })
}

#[test]
fn lockstep_service_streams_over_the_pty_and_is_deterministic() {
    let a = run_once(None);
    assert_eq!(
        a.states.len() as u64,
        TICKS / LINK_EVERY,
        "a state per link tick"
    );
    for (i, s) in a.states.iter().enumerate() {
        assert_eq!(s.header.tick, i as u64 * LINK_EVERY, "state {i}");
    }
    let streaming_from = a
        .states
        .iter()
        .position(|s| s.status & SlaveState::STATUS_LINK_DOWN == 0)
        .expect("the link comes up");
    assert!(
        streaming_from <= 10,
        "streaming from state {streaming_from}"
    );
    for s in &a.states[streaming_from..] {
        assert_eq!(
            s.status & SlaveState::STATUS_LINK_DOWN,
            0,
            "tick {}",
            s.header.tick
        );
        assert_eq!(s.crc_errors + s.framing_errors + s.sequence_errors, 0);
    }
    // Every byte the host wrote, up to the last state the sim used, read.
    let last = a.states.last().expect("states");
    assert!(last.host_tx_bytes >= a.host_bytes_read);
    assert!(a.host_bytes_read > 33 * 250, "{} bytes", a.host_bytes_read);
    // The command moves the arm: 10 mm/s down for 0.9 s, less the ramp.
    let dz = a.z_end - a.z_at_move;
    let expected = VZ * (TICKS - MOVE_AT) as f64 * 1e-3;
    assert!(
        (dz - expected).abs() < 0.25 * expected.abs(),
        "moved {dz} m, expected about {expected} m"
    );

    // Lockstep is bit-identical run to run.
    let b = run_once(None);
    assert_eq!(a.final_q, b.final_q);
    assert_eq!(a.states.len(), b.states.len());
    for (x, y) in a.states.iter().zip(&b.states) {
        assert_eq!(x.q, y.q, "tick {}", x.header.tick);
        assert_eq!(x.q_cmd, y.q_cmd, "tick {}", x.header.tick);
    }
}

#[test]
fn a_hang_up_latches_a_port_fault_at_once() {
    const HANG_UP: u64 = 400;
    let run = run_once(Some(HANG_UP));
    let faulted = run
        .states
        .iter()
        .find(|s| s.status & SlaveState::STATUS_FAULT != 0)
        .expect("a fault");
    assert!(faulted.header.tick >= HANG_UP);
    assert!(
        faulted.header.tick <= HANG_UP + 2 * LINK_EVERY,
        "fault at tick {}, hang-up at {HANG_UP}",
        faulted.header.tick
    );
    assert_ne!(faulted.status & SlaveState::STATUS_LINK_DOWN, 0);
    let last = run.states.last().expect("states");
    assert_ne!(last.status & SlaveState::STATUS_LINK_DOWN, 0, "stays down");
    assert_ne!(
        run.health.status & Health::STATUS_FAULT,
        0,
        "{:?}",
        run.health
    );
    let reason = run.health.last_fault.as_str();
    assert!(reason.contains("serial port failed"), "{reason}");
}
