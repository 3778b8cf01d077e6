//! The master-rt service under the real lockstep harness, in one process
//! with a prefix of its own; the test plays the sim (`hw/freflex/io` in,
//! `hw/freflex/motor` out), force-reflection (`master/freflex/torque`) and
//! the supervisor (`system/state`). Each I/O tick gives one state, command
//! and motor sample of that tick; the motor torques are Cᵀ τ of the previous
//! tick's torque command once the start-up ramp is done; and a step, counted
//! by the kit's per-thread allocator, never allocates in the steady state.

use reflex_control::Joints;
use reflex_master_rt::{MasterArgs, MasterRtService, SimFreflexIo, load};
use reflex_msgs::{
    FreflexIo, MasterState, MasterTorque, MotorCommand, SystemMode, SystemState, TeleopCommand,
};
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
fn each_io_tick_gives_state_command_and_motor_and_steps_never_allocate() {
    let allocs = lockstep::in_system("mrt", |ctx| {
        let thread = lockstep::spawn_counted(ctx, "master-rt", 1000.0, TICKS, WARMUP, |runner| {
            let core = setup().master_rt(1000.0).unwrap();
            let device = SimFreflexIo::new(runner.node()).unwrap();
            MasterRtService::new(runner.node(), device, core).unwrap()
        });
        let sim = SystemNode::new(ctx, "sim-stub").unwrap();
        let fr = SystemNode::new(ctx, "fr-stub").unwrap();
        let sup = SystemNode::new(ctx, "supervisor-stub").unwrap();
        let mut io = Publisher::<FreflexIo>::new(&sim).unwrap();
        let mut motor = Subscriber::<MotorCommand>::new(&sim).unwrap();
        let mut state = Subscriber::<MasterState>::new(&sim).unwrap();
        let mut command = Subscriber::<TeleopCommand>::new(&sim).unwrap();
        let mut torque = Publisher::<MasterTorque>::new(&fr).unwrap();
        let mut system = Publisher::<SystemState>::new(&sup).unwrap();
        let mut health = Heartbeats::first(&sim, "master-rt");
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
        assert_eq!(stats.cycles, TICKS);
        counted
    });
    assert_eq!(allocs, 0, "master-rt steps allocated after warm-up");
}
