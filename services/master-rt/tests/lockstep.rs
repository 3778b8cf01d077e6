//! The master-rt service under the real lockstep harness, in one process
//! with a prefix of its own; the test plays the sim (`hw/freflex/io` in,
//! `hw/freflex/motor` out), force-reflection (`master/freflex/torque`) and
//! the supervisor (`system/state`). Each I/O tick gives one state, command
//! and motor sample of that tick; the motor torques are Cᵀ τ of the previous
//! tick's torque command once the start-up ramp is done; and a step, counted
//! by the kit's per-thread allocator, never allocates in the steady state.

use std::time::{Duration, Instant};

use reflex_control::Joints;
use reflex_master_rt::{MasterArgs, MasterRtService, SimFreflexIo, load};
use reflex_msgs::{
    FreflexIo, Health, MasterState, MasterTorque, MotorCommand, Sample, SystemMode, SystemState,
    TeleopCommand,
};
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

fn next<T: Sample>(sub: &mut Subscriber<T>, health: &mut Subscriber<Health>, k: u64) -> T {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        health.latest().unwrap();
        if let Some(s) = sub.try_recv().unwrap() {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "no {} for tick {k}",
            sub.channel()
        );
        sub.wait(Duration::from_millis(5)).unwrap();
    }
}

#[test]
fn each_io_tick_gives_state_command_and_motor_and_steps_never_allocate() {
    let ctx = SystemContext::new(unique_prefix("mrt"), ClockMode::Lockstep);
    let allocs;
    {
        let thread = {
            let ctx = ctx.clone();
            std::thread::spawn(move || {
                let before = allocations();
                drop(std::hint::black_box(vec![1u8; 16]));
                assert_eq!(allocations() - before, 1, "counting allocator not active");
                let mut options = HarnessOptions::new("master-rt", ctx, 1000.0);
                options.max_steps = Some(TICKS);
                options.handle_signals = false;
                let mut runner = Runner::new(options).unwrap();
                let core = setup().master_rt(1000.0).unwrap();
                let device = SimFreflexIo::new(runner.node()).unwrap();
                let service = MasterRtService::new(runner.node(), device, core).unwrap();
                let mut counted = AllocCounted::new(service, allocations, WARMUP);
                let stats = runner.run(&mut counted).unwrap();
                (stats, counted.allocations())
            })
        };
        let sim = SystemNode::new(&ctx, "sim-stub").unwrap();
        let fr = SystemNode::new(&ctx, "fr-stub").unwrap();
        let sup = SystemNode::new(&ctx, "supervisor-stub").unwrap();
        let mut io = Publisher::<FreflexIo>::new(&sim).unwrap();
        let mut motor = Subscriber::<MotorCommand>::new(&sim).unwrap();
        let mut state = Subscriber::<MasterState>::new(&sim).unwrap();
        let mut command = Subscriber::<TeleopCommand>::new(&sim).unwrap();
        let mut torque = Publisher::<MasterTorque>::new(&fr).unwrap();
        let mut system = Publisher::<SystemState>::new(&sup).unwrap();
        let mut health = Subscriber::<Health>::on(&sim, "system/health/master-rt").unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while health.latest().unwrap().is_none() {
            assert!(Instant::now() < deadline, "no heartbeat from master-rt");
            health.wait(Duration::from_millis(10)).unwrap();
        }
        io.update_connections();
        torque.update_connections();
        system.update_connections();
        system
            .publish(Stamp::default(), |s| s.state = SystemMode::Engaged as u32)
            .unwrap();

        let arm = setup().arm;
        let coupling = arm.coupling.unwrap();
        let q0 = Joints::from(Q0_DEG.map(f64::to_radians));
        let theta: [f64; 7] = coupling.motors_from_joints(&q0).into();
        let tau = Joints::from([1.0, -0.5, 0.25, 0.5, -0.2, 0.1, 0.05]);
        for k in 0..TICKS {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: k * 1_000_000 + 3,
            };
            io.publish(stamp, |m| {
                m.motor_angle = theta;
                m.deadman = true;
                m.reflect = true;
            })
            .unwrap();
            let s = next(&mut state, &mut health, k);
            let c = next(&mut command, &mut health, k);
            let m = next(&mut motor, &mut health, k);
            for (what, tick) in [
                ("state", s.header.tick),
                ("command", c.header.tick),
                ("motor", m.header.tick),
            ] {
                assert_eq!(tick, k, "{what}");
            }
            // The I/O sample's own stamp is the source of everything derived from it.
            assert_eq!(m.header.source_stamp_ns, k * 1_000_000);
            let q = Joints::from(s.q);
            assert!((q - q0).amax() < 1e-12);
            assert!(m.enable);
            // Debounced deadman (5 ms) and engaged: valid from tick 5 on.
            assert_eq!(c.deadman, k >= 5, "tick {k}");
            assert_eq!(c.valid, k >= 5, "tick {k}");
            if k > 350 {
                // The start-up ramp from gravity-only (0.3 s) is done.
                let expected = coupling.motor_torques(&tau);
                let got = Joints::from(m.torque);
                assert!(
                    (got - expected).amax() < 1e-12,
                    "tick {k}: {got} vs {expected}"
                );
            }
            torque.publish(stamp, |t| t.tau = tau.into()).unwrap();
        }
        let (stats, counted) = thread.join().unwrap();
        allocs = counted;
        assert_eq!(stats.cycles, TICKS);
    }
    remove_system_files(&ctx).unwrap();
    assert_eq!(allocs, 0, "master-rt steps allocated after warm-up");
}
