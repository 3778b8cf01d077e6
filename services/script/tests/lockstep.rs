//! The script service under the real harness in lockstep, in one process
//! with a prefix of its own: every `sim/truth` tick k gives exactly one
//! `teleop/merlin/command` of tick k, the player's command of that tick.

use std::time::{Duration, Instant};

use reflex_msgs::{Health, SimTruth, TeleopCommand, TeleopMode};
use reflex_runtime::harness::{HarnessOptions, Runner};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_script::{CommandScript, LockstepTrigger, ScriptPlayer, ScriptService};
use reflex_test_kit::iox::unique_prefix;

const SCRIPT: &str = r#"
[command]
source = "script"
[[command.segment]]
duration_s = 0.1
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[[command.segment]]
duration_s = 0.15
mode = "rate"
twist = [0.0, 0.0, -0.01, 0.0, 0.0, 0.0]
[[command.segment]]
duration_s = 0.05
mode = "pose"
pose = { position_m = [0.8, 0.3, 0.3], euler_zyx_deg = [180.0, -60.0, 0.0] }
"#;
const TICKS: u64 = 400;

fn script() -> CommandScript {
    CommandScript::from_scenario_str(SCRIPT, "test.toml").unwrap()
}

#[test]
fn each_sim_tick_gives_the_command_of_that_tick() {
    let ctx = SystemContext::new(unique_prefix("ls"), ClockMode::Lockstep);
    {
        let thread_ctx = ctx.clone();
        let service = std::thread::spawn(move || {
            let mut options = HarnessOptions::new("script", thread_ctx, 1000.0);
            options.max_steps = Some(TICKS);
            options.handle_signals = false;
            let mut runner = Runner::new(options).unwrap();
            let player = ScriptPlayer::new(script());
            let mut s = ScriptService::new(&runner, player, LockstepTrigger::Truth).unwrap();
            runner.run(&mut s).unwrap()
        });

        let node = SystemNode::new(&ctx, "sim-stub").unwrap();
        let mut truth = Publisher::<SimTruth>::new(&node).unwrap();
        let mut cmd = Subscriber::<TeleopCommand>::new(&node).unwrap();
        let mut health = Subscriber::<Health>::on(&node, "system/health/script").unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        while health.latest().unwrap().is_none() {
            assert!(Instant::now() < deadline, "no heartbeat from the script");
            health.wait(Duration::from_millis(10)).unwrap();
        }
        truth.update_connections();

        let player = ScriptPlayer::new(script());
        let mut seen = Vec::new();
        for k in 0..TICKS {
            let stamp = Stamp {
                tick: k,
                stamp_ns: k * 1_000_000,
                source_stamp_ns: k * 1_000_000,
            };
            truth.publish(stamp, |_| {}).unwrap();
            let deadline = Instant::now() + Duration::from_secs(30);
            let c = loop {
                health.latest().unwrap();
                if let Some(c) = cmd.try_recv().unwrap() {
                    break c;
                }
                assert!(Instant::now() < deadline, "no command for tick {k}");
                cmd.wait(Duration::from_millis(5)).unwrap();
            };
            assert_eq!(c.header.tick, k);
            assert_eq!(c.header.seq, k);
            assert_eq!(c.header.stamp_ns, k * 1_000_000);
            let mut want = TeleopCommand::default();
            player.command_at(k, 1_000_000).fill(&mut want);
            want.header = c.header;
            assert_eq!(c, want, "tick {k}");
            seen.push(c);
        }
        let stats = service.join().unwrap();
        assert_eq!(stats.cycles, TICKS);
        // The physics of the script at its boundaries (1 kHz ticks).
        assert_eq!(seen[99].twist.to_array(), [0.0; 6]);
        assert_eq!(seen[100].twist.linear, [0.0, 0.0, -0.01]);
        assert_eq!(seen[249].mode(), Some(TeleopMode::Rate));
        assert_eq!(seen[250].mode(), Some(TeleopMode::Pose));
        assert!(seen[299].valid && seen[299].deadman);
        assert!(
            !seen[300].valid && !seen[300].deadman,
            "released after the end"
        );
        assert_eq!(seen[399].twist.to_array(), [0.0; 6]);
    }
    remove_system_files(&ctx).unwrap();
}
