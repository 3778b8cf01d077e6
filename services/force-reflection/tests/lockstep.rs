//! The force-reflection service under the real lockstep harness, in one
//! process with a prefix of its own; the test plays master-rt
//! (`master/freflex/state`), the JR3 reader (`slave/merlin/wrench`) and the
//! supervisor. Each master state of tick k gives one torque sample of tick k,
//! equal to the pure core's output for the same inputs; the slave pushing down
//! is felt upward at the grip; and a step, counted by the kit's per-thread
//! allocator, never allocates in the steady state.

use std::time::{Duration, Instant};

use nalgebra::Vector6;
use reflex_control::{Joints, ReflectionInputs, SlaveWrenchInput, SupervisorState};
use reflex_force_reflection::ForceReflectionService;
use reflex_master_rt::service::pose;
use reflex_master_rt::{MasterArgs, load};
use reflex_msgs::{Health, MasterState, MasterTorque, SystemMode, SystemState, Wrench, Wrench6};
use reflex_runtime::harness::{AllocCounted, HarnessOptions, Runner};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_test_kit::alloc::allocations;
use reflex_test_kit::iox::unique_prefix;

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
    let ctx = SystemContext::new(unique_prefix("fr"), ClockMode::Lockstep);
    let allocs;
    {
        let thread = {
            let ctx = ctx.clone();
            std::thread::spawn(move || {
                let before = allocations();
                drop(std::hint::black_box(vec![1u8; 16]));
                assert_eq!(allocations() - before, 1, "counting allocator not active");
                let mut options = HarnessOptions::new("force-reflection", ctx, 1000.0);
                options.max_steps = Some(TICKS);
                options.handle_signals = false;
                let mut runner = Runner::new(options).unwrap();
                let core = setup().force_reflection(1000.0).unwrap();
                let service = ForceReflectionService::new(runner.node(), core, Some(1)).unwrap();
                let mut counted = AllocCounted::new(service, allocations, WARMUP);
                let stats = runner.run(&mut counted).unwrap();
                (stats, counted.allocations())
            })
        };
        let mrt = SystemNode::new(&ctx, "master-rt-stub").unwrap();
        let jr3 = SystemNode::new(&ctx, "jr3-stub").unwrap();
        let sup = SystemNode::new(&ctx, "supervisor-stub").unwrap();
        let mut state = Publisher::<MasterState>::new(&mrt).unwrap();
        let mut torque = Subscriber::<MasterTorque>::new(&mrt).unwrap();
        let mut wrench = Publisher::<Wrench>::new(&jr3).unwrap();
        let mut system = Publisher::<SystemState>::new(&sup).unwrap();
        let mut health = Subscriber::<Health>::on(&mrt, "system/health/force-reflection").unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while health.latest().unwrap().is_none() {
            assert!(
                Instant::now() < deadline,
                "no heartbeat from force-reflection"
            );
            health.wait(Duration::from_millis(10)).unwrap();
        }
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
            let t = loop {
                health.latest().unwrap();
                if let Some(t) = torque.try_recv().unwrap() {
                    break t;
                }
                assert!(
                    Instant::now() < deadline + Duration::from_secs(60),
                    "no torque {k}"
                );
                torque.wait(Duration::from_millis(5)).unwrap();
            };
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
        allocs = counted;
        assert_eq!(stats.cycles, TICKS);
        // Ramped in (0.3 s): the grip pushes the hand up with force_scale × 20 N.
        let last = last.unwrap();
        assert_eq!(last.reflection_scale, 1.0);
        let f = last.grip_wrench;
        assert!(
            (f[2] - 20.0 * expect.config().force_scale).abs() < 1e-12,
            "{f}"
        );
    }
    remove_system_files(&ctx).unwrap();
    assert_eq!(allocs, 0, "force-reflection steps allocated after warm-up");
}
