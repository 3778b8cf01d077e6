//! The sim shell with the master site under the real harness in lockstep,
//! against an in-test "master-rt" that reads `hw/freflex/io` and answers
//! each tick with a gravity-compensating `hw/freflex/motor`: the sim steps
//! tick k + 1 only once it holds motor(k), the released grip holds still,
//! and the truth carries the FreFlex joints and the hand's wrench.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use reflex_kinematics::{ArmSpec, GravityModel};
use reflex_msgs::{FreflexIo, MotorCommand, SimTruth};
use reflex_runtime::devices::sim_device_path;
use reflex_runtime::harness::{HarnessOptions, Runner};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_scenario::Scenario;
use reflex_sim::{FreflexWorld, MasterSetup, SimPty, SimService, SimSetup};
use reflex_test_kit::iox::unique_prefix;

use crate::common;

const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");
const TICKS: u64 = 1000;
/// Let go for 0.5 s, then grasp with the hand target 1 cm below the start.
const SCENARIO: &str = "[command]\nsource = \"master\"\n[operator]\n\
    [[operator.segment]]\nduration_s = 0.5\ngrasp = false\ndeadman = false\n\
    [[operator.segment]]\nduration_s = 0.1\nhand_offset_m = [0.0, 0.0, -0.01]\n\
    [[operator.segment]]\nduration_s = 1.0\n";

struct Cleanup(SystemContext, PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_system_files(&self.0);
        if let Some(dir) = self.1.parent() {
            let _ = std::fs::remove_dir(dir);
        }
    }
}

fn next<T: reflex_msgs::Sample + Copy + std::fmt::Debug>(sub: &mut Subscriber<T>, what: &str) -> T {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(s) = sub.try_recv().unwrap() {
            return s;
        }
        assert!(Instant::now() < deadline, "no {what}");
        sub.wait(Duration::from_millis(5)).unwrap();
    }
}

#[test]
fn lockstep_waits_for_each_motor_command_and_the_grip_holds() {
    let arm = ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").unwrap();
    let scenario = Scenario::from_toml_str(SCENARIO, "test.toml").unwrap();
    let gravity = GravityModel::from_arm7(&arm, 1.0).unwrap();
    let coupling = arm.coupling.unwrap();
    let world = FreflexWorld::new(
        &arm,
        &scenario.world.freflex,
        scenario.operator.as_ref(),
        1_000_000,
    )
    .unwrap();
    let start = Vector3::from(world.outputs().grip_position);

    let ctx = SystemContext::new(unique_prefix("master"), ClockMode::Lockstep);
    let link: PathBuf = sim_device_path(&ctx.prefix, "merlin");
    let _cleanup = Cleanup(ctx.clone(), link.clone());
    {
        let node = SystemNode::new(&ctx, "master-rt").unwrap();
        let mut io = Subscriber::<FreflexIo>::new(&node).unwrap();
        let mut truth = Subscriber::<SimTruth>::new(&node).unwrap();
        let mut motor = Publisher::<MotorCommand>::new(&node).unwrap();
        let setup = SimSetup {
            world: common::world(""),
            faults: Vec::new(),
            seed: 0,
            pty: SimPty::open(&link, common::BAUD).unwrap(),
            ticks_per_step: None,
            origin: "test.toml".into(),
            master: Some(MasterSetup {
                world,
                ticks_per_step: Some(1),
            }),
        };
        let thread_ctx = ctx.clone();
        let sim = std::thread::spawn(move || {
            let mut options = HarnessOptions::new("sim", thread_ctx, 1000.0);
            options.max_steps = Some(TICKS);
            options.handle_signals = false;
            let mut runner = Runner::new(options).unwrap();
            let mut service = SimService::new(runner.node(), setup).unwrap();
            runner.run(&mut service).unwrap();
            service.master().unwrap().outputs().tick
        });

        let mut worst_released: f64 = 0.0;
        let mut hand_up = 0.0_f64;
        let mut last_q = [0.0; 7];
        for k in 0..TICKS {
            let s = next(&mut io, "io");
            assert_eq!(s.header.tick, k);
            let t = next(&mut truth, "truth");
            assert_eq!(t.header.tick, k);
            let q = coupling.joints_from_motors(&s.motor_angle.into());
            // The pots read the truth to their resolution.
            for j in 0..7 {
                assert!((q[j] - t.freflex_q[j]).abs() < 1e-3, "tick {k} joint {j}");
            }
            last_q = t.freflex_q;
            if k < 500 {
                assert!(!s.deadman, "released for 0.5 s");
                assert_eq!(t.hand_wrench.force, [0.0; 3]);
            } else {
                assert!(s.deadman, "pressed from 0.5 s");
                hand_up = hand_up.max(t.hand_wrench.force[2]);
            }
            if k == 300 {
                // Without motor(300) the sim must not step tick 301.
                std::thread::sleep(Duration::from_millis(50));
                assert!(
                    io.try_recv().unwrap().is_none(),
                    "stepped without motor(300)"
                );
            }
            let torque: [f64; 7] = coupling.motor_torques(&gravity.compensation(&q)).into();
            motor.update_connections();
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: s.header.stamp_ns,
            };
            motor
                .publish(stamp, |m| {
                    m.torque = torque;
                    m.enable = true;
                })
                .unwrap();
            if k < 500 {
                let fk = arm.chain.as_seven().unwrap().fk(&t.freflex_q.into());
                let grip = arm.frames.frame0_in_world() * fk * arm.frames.grip_in_wrist.unwrap();
                worst_released = worst_released.max((grip.translation.vector - start).norm());
            }
        }
        let ticks = sim.join().expect("the sim thread does not panic");
        assert_eq!(
            ticks,
            TICKS - 1,
            "the FreFlex stepped every tick but the first"
        );
        eprintln!(
            "lockstep with master-rt: released grip drift {:.3} mm in 0.5 s; hand pushed up by {:.2} N \
             once grasped 1 cm below; final q {last_q:.3?}",
            worst_released * 1e3,
            hand_up
        );
        assert!(worst_released < 0.005, "drift {worst_released}");
        // The hand pulls the grip down, so the grip pushes the hand up.
        assert!(hand_up > 1.0, "hand force {hand_up}");
    }
}
