//! `[[world.faults]]`: parsing (errors name file and key) and the plan that
//! applies each fault at tick round(at_s / period) through the servo CPU.

use crate::common;

use common::Host;
use reflex_config::ConfigError;
use reflex_merlin_proto::FaultCode;
use reflex_sim::{FaultKind, FaultPlan, WorldConfig, WorldOutputs};

const GOOD: &str = r#"
[world]
seed = 7
[[world.faults]]
at_s = 0.5
kind = "garbage"
bytes = 64
[[world.faults]]
at_s = 0.2
kind = "drop_tx"
bytes = 10
[[world.faults]]
at_s = 0.2
kind = "drop_rx"
bytes = 3
[[world.faults]]
at_s = 1.0
kind = "estop"
[[world.faults]]
at_s = 1.5
kind = "estop_release"
[[world.faults]]
at_s = 2.0004
kind = "close_port"
"#;

fn err(faults: &str) -> ConfigError {
    let text = format!("[world]\n{faults}");
    WorldConfig::from_scenario_str(&text, "config/scenarios/bad.toml").expect_err("must be refused")
}

fn assert_names(e: &ConfigError, key: &str) {
    let shown = e.to_string();
    assert!(shown.starts_with("config/scenarios/bad.toml: "), "{shown}");
    assert_eq!(e.key, key, "{shown}");
}

#[test]
fn a_good_table_parses_in_file_order() {
    let w = WorldConfig::from_scenario_str(GOOD, "good.toml").unwrap();
    let kinds: Vec<FaultKind> = w.faults.iter().map(|f| f.kind).collect();
    assert_eq!(
        kinds,
        [
            FaultKind::Garbage { bytes: 64 },
            FaultKind::DropTx { bytes: 10 },
            FaultKind::DropRx { bytes: 3 },
            FaultKind::Estop,
            FaultKind::EstopRelease,
            FaultKind::ClosePort,
        ]
    );
    assert_eq!(w.faults[0].at_s, 0.5);
    // round(at_s / period): 2.0004 s at 1 ms is tick 2000.
    assert_eq!(w.faults[5].tick(1_000_000), 2000);
    assert_eq!(w.faults[0].tick(1_000_000), 500);
    // No faults table: none.
    assert!(
        WorldConfig::from_scenario_str("", "x.toml")
            .unwrap()
            .faults
            .is_empty()
    );
}

#[test]
fn an_unknown_key_is_refused_by_name() {
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"estop\"\nwhen = 3\n");
    assert!(e.key.starts_with("world.faults[0]"), "{e}");
    assert!(e.to_string().contains("when"), "{e}");
}

#[test]
fn a_bad_kind_is_refused_naming_the_kind_key() {
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"explode\"\n");
    assert_names(&e, "world.faults[0].kind");
    assert!(e.to_string().contains("explode"), "{e}");
}

#[test]
fn a_negative_or_non_finite_time_is_refused() {
    let e = err("[[world.faults]]\nat_s = -1.0\nkind = \"estop\"\n");
    assert_names(&e, "world.faults[0].at_s");
    assert!(e.message.contains("≥ 0"), "{e}");
    let e = err(
        "[[world.faults]]\nat_s = 1.0\nkind = \"estop\"\n[[world.faults]]\nat_s = nan\nkind = \"estop\"\n",
    );
    assert_names(&e, "world.faults[1].at_s");
}

#[test]
fn bytes_are_required_bounded_or_forbidden_by_kind() {
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"garbage\"\n");
    assert_names(&e, "world.faults[0].bytes");
    assert!(e.message.contains("required for a `garbage` fault"), "{e}");
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"drop_rx\"\nbytes = 0\n");
    assert_names(&e, "world.faults[0].bytes");
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"garbage\"\nbytes = 5000\n");
    assert_names(&e, "world.faults[0].bytes");
    assert!(e.message.contains("1..=2048"), "{e}");
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\nbytes = 4\n");
    assert_names(&e, "world.faults[0].bytes");
    assert!(
        e.message.contains("not a key of a `close_port` fault"),
        "{e}"
    );
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"drop_tx\"\nbytes = -4\n");
    assert!(e.key.starts_with("world.faults[0]"), "{e}");
}

/// Steps `ticks` ticks, applying the plan first each time.
fn run(
    world: &mut reflex_sim::SlaveWorld,
    plan: &mut FaultPlan,
    out: &mut WorldOutputs,
    host: &mut Host,
    ticks: u64,
    applied: &mut Vec<(u64, u64, FaultKind)>,
) {
    for _ in 0..ticks {
        let now = world.tick_count();
        plan.apply_due(world, |t, k| applied.push((now, t, k)));
        world.step(&[], out);
        host.receive(out.tx_bytes());
    }
}

#[test]
fn the_plan_applies_each_fault_at_its_tick_through_the_servo_cpu() {
    let cfg = WorldConfig::from_scenario_str(GOOD, "good.toml").unwrap();
    let mut world = common::world(GOOD);
    let mut plan = FaultPlan::new(&cfg.faults, world.tick_period_ns(), cfg.seed);
    let order: Vec<u64> = plan.schedule().iter().map(|&(t, _)| t).collect();
    assert_eq!(order, [200, 200, 500, 1000, 1500, 2000]);
    let mut out = WorldOutputs::default();
    let mut host = Host::new();
    let mut applied = Vec::new();

    run(
        &mut world,
        &mut plan,
        &mut out,
        &mut host,
        600,
        &mut applied,
    );
    // Each applied just before the step of its own tick.
    assert_eq!(applied.len(), 3);
    for &(now, tick, _) in &applied {
        assert_eq!(now, tick);
    }
    let stats = *world.servo_cpu().stats();
    assert_eq!(stats.tx_garbage_bytes, 64);
    // The garbage reached the host's decoder as errors.
    assert!(host.errors > 0, "garbage should make decode errors");

    run(
        &mut world,
        &mut plan,
        &mut out,
        &mut host,
        500,
        &mut applied,
    );
    assert!(world.servo_cpu().fault_latched(FaultCode::ESTOP));
    assert!(!out.close_port);
    run(
        &mut world,
        &mut plan,
        &mut out,
        &mut host,
        1000,
        &mut applied,
    );
    assert_eq!(plan.pending(), 0);
    assert!(out.close_port, "close_port requested at tick 2000");
    assert_eq!(out.tx_bytes(), &[] as &[u8], "a closed port sends nothing");
}

#[test]
fn garbage_is_seeded_and_contains_zeros() {
    let text = "[world]\nseed = 3\n[[world.faults]]\nat_s = 0.0\nkind = \"garbage\"\nbytes = 512\n";
    let collect = || {
        let cfg = WorldConfig::from_scenario_str(text, "g.toml").unwrap();
        let mut world = common::world(text);
        let mut plan = FaultPlan::new(&cfg.faults, world.tick_period_ns(), cfg.seed);
        let mut out = WorldOutputs::default();
        let mut bytes = Vec::new();
        for _ in 0..100 {
            plan.apply_due(&mut world, |_, _| {});
            world.step(&[], &mut out);
            bytes.extend_from_slice(out.tx_bytes());
        }
        bytes
    };
    let a = collect();
    assert!(a.len() >= 512);
    assert!(
        a.iter().take(512).filter(|&&b| b == 0).count() > 20,
        "zeros among the garbage"
    );
    assert_eq!(a, collect(), "same seed, same bytes");
}

#[test]
fn a_reopen_needs_an_earlier_close_and_is_refused_naming_the_fault() {
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"reopen_port\"\n");
    assert_names(&e, "world.faults[0].kind");
    assert!(e.message.contains("no earlier `close_port`"), "{e}");
    // Before its close in time, whatever the file order.
    let e = err("[[world.faults]]\nat_s = 2.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 1.0\nkind = \"reopen_port\"\n");
    assert_names(&e, "world.faults[1].kind");
    // On the close's own tick.
    let e = err("[[world.faults]]\nat_s = 2.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 2.0002\nkind = \"reopen_port\"\n");
    assert_names(&e, "world.faults[1].kind");
    assert!(e.message.contains("expected a later at_s"), "{e}");
    // Two reopens for one close; two closes in a row.
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 2.0\nkind = \"reopen_port\"\n\
         [[world.faults]]\nat_s = 3.0\nkind = \"reopen_port\"\n");
    assert_names(&e, "world.faults[2].kind");
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 2.0\nkind = \"close_port\"\n");
    assert_names(&e, "world.faults[1].kind");
    assert!(
        e.message.contains("already closed by world.faults[0]"),
        "{e}"
    );
    let e = err("[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 2.0\nkind = \"reopen_port\"\nbytes = 3\n");
    assert_names(&e, "world.faults[1].bytes");
    // Close, reopen, close again, reopen again.
    let ok = "[world]\n[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\n\
              [[world.faults]]\nat_s = 2.0\nkind = \"reopen_port\"\n\
              [[world.faults]]\nat_s = 3.0\nkind = \"close_port\"\n\
              [[world.faults]]\nat_s = 4.0\nkind = \"reopen_port\"\n";
    let w = WorldConfig::from_scenario_str(ok, "ok.toml").unwrap();
    assert_eq!(w.faults[1].kind, FaultKind::ReopenPort);
}

#[test]
fn reopen_port_asks_the_shell_once_and_the_servo_sends_again_after_port_reopened() {
    let text = "[world]\n[[world.faults]]\nat_s = 0.1\nkind = \"close_port\"\n\
                [[world.faults]]\nat_s = 0.5\nkind = \"reopen_port\"\n";
    let cfg = WorldConfig::from_scenario_str(text, "r.toml").unwrap();
    let mut world = common::world(text);
    let mut plan = FaultPlan::new(&cfg.faults, world.tick_period_ns(), cfg.seed);
    let mut out = WorldOutputs::default();
    let mut sent_closed = 0;
    let mut sent_after = 0;
    for _ in 0..1000 {
        plan.apply_due(&mut world, |_, _| {});
        let tick = world.tick_count();
        let reopen = plan.take_reopen();
        assert_eq!(reopen, tick == 500, "asked once, at tick 500 (tick {tick})");
        if reopen {
            assert!(!plan.take_reopen(), "once");
            // The shell could not open it this tick: asked again on the next.
            plan.retry_reopen();
            assert!(plan.take_reopen());
            world.port_reopened();
        }
        world.step(&[], &mut out);
        if (100..500).contains(&tick) {
            assert!(
                out.close_port,
                "closed from tick 100 to the reopen (tick {tick})"
            );
            sent_closed += out.tx_bytes().len();
        } else if tick >= 500 {
            assert!(!out.close_port, "open again after the reopen (tick {tick})");
            sent_after += out.tx_bytes().len();
        }
    }
    assert_eq!(sent_closed, 0, "a closed port sends nothing");
    // An idle servo sends its heartbeat and a JointState every 100 ms.
    assert!(sent_after > 0, "the servo sends again after the reopen");
}
