//! The force-reflection service under the real lockstep harness, in one
//! process with a prefix of its own; the test plays master-rt
//! (`master/freflex/state`), the JR3 reader (`slave/merlin/wrench`) and the
//! supervisor. Each master state of tick k gives one torque sample of tick k,
//! equal to the pure core's output for the same inputs; the slave pushing down
//! is felt upward at the grip; and a step, counted by the kit's per-thread
//! allocator, never allocates in the steady state.

use nalgebra::Vector6;
use reflex_control::{Joints, ReflectionInputs, SlaveWrenchInput, SupervisorState};
use reflex_force_reflection::ForceReflectionService;
use reflex_master_rt::service::pose;
use reflex_master_rt::{MasterArgs, load};
use reflex_msgs::{MasterState, MasterTorque, SystemMode, SystemState, Wrench, Wrench6};
use reflex_runtime::{Publisher, Stamp, Subscriber, SystemNode};
use reflex_test_kit::lockstep::{self, Heartbeats, next};

const TICKS: u64 = 600;
/// Steps not counted: channel connections are made on the first sends.
const WARMUP: u64 = 50;
const Q0_DEG: [f64; 7] = [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0];

fn setup() -> reflex_master_rt::MasterSetup {
    let files = MasterArgs::default().files(
        &reflex_test_kit::repo::config_path("system.toml"),
        "freflex",
    );
    load(&files, None).expect("shipped files load")
}

#[test]
fn each_master_state_gives_its_torque_and_steps_never_allocate() {
    let allocs = lockstep::in_system("fr", |ctx| {
        let thread =
            lockstep::spawn_counted(ctx, "force-reflection", 1000.0, TICKS, WARMUP, |runner| {
                let core = setup().force_reflection(1000.0).unwrap();
                ForceReflectionService::new(runner.node(), core, Some(1)).unwrap()
            });
        let mrt = SystemNode::new(ctx, "master-rt-stub").unwrap();
        let jr3 = SystemNode::new(ctx, "jr3-stub").unwrap();
        let sup = SystemNode::new(ctx, "supervisor-stub").unwrap();
        let mut state = Publisher::<MasterState>::new(&mrt).unwrap();
        let mut torque = Subscriber::<MasterTorque>::new(&mrt).unwrap();
        let mut wrench = Publisher::<Wrench>::new(&jr3).unwrap();
        let mut system = Publisher::<SystemState>::new(&sup).unwrap();
        let mut health = Heartbeats::first(&mrt, "force-reflection");
        state.update_connections();
        wrench.update_connections();
        system.update_connections();
        system
            .publish(Stamp::default(), |s| s.state = SystemMode::Engaged as u32)
            .unwrap();

        // The same chain, computed here without any channel.
        let mut expect = setup().force_reflection(1000.0).unwrap();
        let q0 = Joints::from(Q0_DEG.map(f64::to_radians));
        let grip = expect.kinematics().grip(&q0).0;
        let crf = Vector6::new(0.0, 0.0, -20.0, 0.0, 0.0, 0.0);
        let mut last = None;
        for k in 0..TICKS {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: k * 1_000_000,
            };
            // The JR3 sample's stamp, distinct from the master state's.
            let jr3 = Stamp {
                source_stamp_ns: k * 1_000_000 + 11,
                ..stamp
            };
            wrench
                .publish(jr3, |w| w.crf = Wrench6::from_array(crf.into()))
                .unwrap();
            state
                .publish(stamp, |m| {
                    m.q = q0.into();
                    m.grip_pose = pose(&grip);
                    m.reference_pose = pose(&grip);
                    m.deadman = true;
                    m.reflect = true;
                })
                .unwrap();
            let t = next(&mut torque, &mut health, k);
            assert_eq!(t.header.tick, k);
            // The torque's source is the force sample it reflects.
            assert_eq!(t.header.source_stamp_ns, k * 1_000_000 + 11);
            let e = expect
                .step(&ReflectionInputs {
                    now_ns: k * 1_000_000,
                    q: q0,
                    qd: Joints::zeros(),
                    reference: reflex_master_rt::service::isometry(&pose(&grip)).unwrap(),
                    deadman: true,
                    reflect: true,
                    wrench: Some(SlaveWrenchInput {
                        crf,
                        stamp_ns: k * 1_000_000,
                        ok: true,
                    }),
                    system: SupervisorState::Engaged,
                })
                .unwrap();
            assert_eq!(Joints::from(t.tau), e.tau, "tick {k}");
            assert_eq!(Joints::from(t.task), e.task);
            assert_eq!(Joints::from(t.gravity), e.gravity);
            assert_eq!(t.reflection_scale, e.reflection_scale);
            last = Some(e);
        }
        let (stats, counted) = thread.join().unwrap();
        assert_eq!(stats.cycles, TICKS);
        // Ramped in (0.3 s): the grip pushes the hand up with force_scale × 20 N.
        let last = last.unwrap();
        assert_eq!(last.reflection_scale, 1.0);
        let f = last.grip_wrench;
        assert!(
            (f[2] - 20.0 * expect.config().force_scale).abs() < 1e-12,
            "{f}"
        );
        counted
    });
    assert_eq!(allocs, 0, "force-reflection steps allocated after warm-up");
}
