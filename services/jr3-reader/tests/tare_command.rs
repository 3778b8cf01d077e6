//! Tare on command (`slave/<slave>/jr3_command`, what `reflex tare` sends):
//! the reader service under the real harness in lockstep, with a prefix of
//! its own. A sensor with an offset tares to ~0 at start-up while unloaded;
//! a constant load then appears and reads as itself; an unknown command is
//! refused (nothing changes); a TARE takes the load into the bias, so the
//! wrench is back to ~0 when that tare completes, `tare.samples` ticks after
//! the command.

use crate::common;

use common::{build, next_wrench, spawn_reader, unique_prefix, wait_for_heartbeat};

use nalgebra::Vector6;
use reflex_jr3_reader::{CommandOutcome, Jr3Reader, RawSample};
use reflex_msgs::{Health, Jr3Command, Jr3Raw, Wrench};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};

const PERIOD_NS: u64 = 1_000_000;
/// `tare.samples` in config/jr3.toml.
const TARE_SAMPLES: u64 = 200;
const LOAD_AT: u64 = 300;
const UNKNOWN_AT: u64 = 600;
const TARE_AT: u64 = 650;
const TICKS: u64 = 1000;
/// One count is 200 N / 16384 ≈ 0.012 N on Fz (0.0006 N·m on moments):
/// quantisation of the loads below stays well inside this.
const TOL_N: f64 = 0.05;

/// The sensor's own offset (a load in S that is there with the arm unloaded).
fn offset() -> Vector6<f64> {
    Vector6::new(3.0, -2.0, 5.0, 0.1, 0.05, -0.2)
}

/// The load that appears at `LOAD_AT` (in S, on the sensor).
fn load() -> Vector6<f64> {
    Vector6::new(0.0, 4.0, 20.0, 0.3, 0.0, 0.0)
}

/// Raw counts of a load in S through the reader's own calibration.
fn counts(r: &Jr3Reader, load_s: &Vector6<f64>) -> [i32; 6] {
    let (c, saturated) = r.pipeline().calibration().wrench_to_counts(load_s);
    assert!(!saturated);
    c
}

fn s(w: &Wrench) -> Vector6<f64> {
    Vector6::from(w.s.to_array())
}

/// The wrench reads `expected` (the exerted wrench = minus the net load).
fn assert_reads(w: &Wrench, expected: &Vector6<f64>, what: &str) {
    let err = (s(w) - expected).amax();
    assert!(
        err < TOL_N,
        "tick {}: {what}: s = {:?}, expected {:?}",
        w.header.tick,
        s(w).as_slice(),
        expected.as_slice()
    );
}

#[test]
fn a_tare_command_takes_a_constant_load_into_the_bias() {
    let ctx = SystemContext::new(unique_prefix("tare"), ClockMode::Lockstep);
    {
        let reader = spawn_reader(&ctx, TICKS);

        let node = SystemNode::new(&ctx, "sim-stub").unwrap();
        let mut raw = Publisher::<Jr3Raw>::new(&node).unwrap();
        let mut command = Publisher::<Jr3Command>::new(&node).unwrap();
        let mut wrench = Subscriber::<Wrench>::new(&node).unwrap();
        let mut health = Subscriber::<Health>::on(&node, "system/health/jr3-reader").unwrap();
        wait_for_heartbeat(&mut health);
        raw.update_connections();
        command.update_connections();

        let (model, _) = build();
        let unloaded = counts(&model, &offset());
        let loaded = counts(&model, &(offset() + load()));
        let mut outs = Vec::new();
        for k in 0..TICKS {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * PERIOD_NS,
                source_stamp_ns: k * PERIOD_NS,
            };
            // A command sent before the raw sample of tick k is obeyed at tick k.
            if k == UNKNOWN_AT {
                command.publish(stamp, |c| c.command = 7).unwrap();
            }
            if k == TARE_AT {
                command
                    .publish(stamp, |c| c.command = Jr3Command::TARE)
                    .unwrap();
            }
            let c = if k < LOAD_AT { unloaded } else { loaded };
            raw.publish(stamp, |r| r.counts = c).unwrap();
            let w = next_wrench(&mut wrench, &mut health, k);
            assert_eq!(w.header.tick, k);
            outs.push(w);
        }
        let run = reader.join().unwrap();
        assert_eq!(run.stats.cycles, TICKS);
        assert_eq!((run.commanded_tares, run.refused_commands), (1, 1));

        let taring = |w: &Wrench| w.status & Wrench::STATUS_TARING != 0;
        let tared = |w: &Wrench| w.status & Wrench::STATUS_TARED != 0;
        // The sample the TARE was obeyed at is flagged, and only that one
        // (the refused command is not a tare).
        let flagged: Vec<u64> = outs
            .iter()
            .filter(|w| w.status & Wrench::STATUS_TARE_COMMANDED != 0)
            .map(|w| w.header.tick)
            .collect();
        assert_eq!(flagged, [TARE_AT]);
        let zero = Vector6::zeros();
        // Start-up tare: samples 0..200 while unloaded; the offset is gone.
        assert!(outs[..TARE_SAMPLES as usize - 1].iter().all(taring));
        let done = &outs[TARE_SAMPLES as usize - 1];
        assert!(tared(done) && !taring(done));
        for w in &outs[TARE_SAMPLES as usize..LOAD_AT as usize] {
            assert_reads(w, &zero, "tared at start-up while unloaded");
        }
        // The load reads as itself once the 100 Hz filter has settled (20 ms)
        // — through the unknown command, which changes nothing.
        for w in &outs[LOAD_AT as usize + 20..TARE_AT as usize] {
            assert_reads(w, &-load(), "loaded, old bias");
            assert!(tared(w) && !taring(w));
        }
        // The TARE starts at its tick; the old bias stays applied meanwhile.
        let tare_end = (TARE_AT + TARE_SAMPLES - 1) as usize;
        for w in &outs[TARE_AT as usize..tare_end] {
            assert!(taring(w) && tared(w), "tick {}", w.header.tick);
            assert_reads(w, &-load(), "collecting the new bias");
        }
        // Completed exactly `tare.samples` samples after the command: the
        // constant load is in the bias, the wrench is back to ~0 at once.
        for w in &outs[tare_end..] {
            assert!(tared(w) && !taring(w), "tick {}", w.header.tick);
            assert_reads(w, &zero, "re-tared under the constant load");
        }
    }
    remove_system_files(&ctx).unwrap();
}

#[test]
fn a_command_says_whether_the_sensor_was_loaded_and_unknown_values_are_refused() {
    let (mut r, pose) = build();
    let feed = |r: &mut Jr3Reader, from: u64, n: u64, c: [i32; 6]| {
        for k in from..from + n {
            let sample = RawSample {
                tick: k,
                stamp_ns: k * PERIOD_NS,
                counts: c,
                status: 0,
            };
            r.step(&sample, k * PERIOD_NS, pose.initial());
        }
    };
    let unloaded = counts(&r, &offset());
    let loaded = counts(&r, &(offset() + load()));
    feed(&mut r, 0, 300, unloaded);
    feed(&mut r, 300, 100, loaded);
    // Fy is 4 N (> 2 % of 100 N) and comes before Fz: the first axis beyond is named.
    match r.command(Jr3Command::TARE) {
        CommandOutcome::Tare {
            loaded: Some((1, v)),
        } => assert!((v + 4.0).abs() < TOL_N, "Fy reads {v}"),
        other => panic!("expected a loaded tare on Fy, got {other:?}"),
    }
    // Obeyed anyway: the load goes into the bias; unloaded afterwards, a
    // tare is not flagged.
    feed(&mut r, 400, TARE_SAMPLES, loaded);
    assert_eq!(
        r.command(Jr3Command::TARE),
        CommandOutcome::Tare { loaded: None }
    );
    // An unknown value starts no tare.
    let (mut fresh, _) = build();
    feed(&mut fresh, 0, 300, unloaded);
    assert!(!fresh.pipeline().tare().is_collecting());
    assert_eq!(fresh.command(0), CommandOutcome::Refused(0));
    assert_eq!(fresh.command(42), CommandOutcome::Refused(42));
    feed(&mut fresh, 300, 1, loaded);
    assert!(!fresh.pipeline().tare().is_collecting());
    assert_eq!((fresh.commanded_tares(), fresh.refused_commands()), (0, 2));
    assert_eq!((r.commanded_tares(), r.refused_commands()), (2, 0));
    assert!(r.pipeline().tare().is_tared());
}
