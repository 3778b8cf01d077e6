//! Harness semantics in one process: system-state awareness, fault reporting
//! in the heartbeat, lockstep stamps, and a clean stop request.

use reflex_msgs::{Health, SystemMode, SystemState};
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};
use reflex_test_kit::iox::unique_prefix;

#[derive(Default)]
struct Watcher {
    saw_fault: Vec<bool>,
    stamps: Vec<Stamp>,
}

impl Service for Watcher {
    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Periodic
    }
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        self.saw_fault.push(cx.system_fault());
        self.stamps.push(cx.stamp());
        if cx.system_fault() {
            let reason = cx.system().map(|s| s.fault_reason).unwrap_or_default();
            cx.report_fault(reason.as_str());
        }
        Ok(())
    }
}

#[test]
fn lockstep_source_sees_system_fault_and_reports_it_in_health() {
    let ctx = SystemContext::new(unique_prefix("sys"), ClockMode::Lockstep);
    {
        let mut options = HarnessOptions::new("watcher", ctx.clone(), 250.0);
        options.max_steps = Some(20);
        options.handle_signals = false;
        let mut runner = Runner::new(options).unwrap();

        let supervisor = SystemNode::new(&ctx, "supervisor-stub").unwrap();
        let mut state = Publisher::<SystemState>::new(&supervisor).unwrap();
        let mut health = Subscriber::<Health>::on(&supervisor, "system/health/watcher").unwrap();
        state
            .publish(Stamp::default(), |s| {
                s.state = SystemMode::Fault as u32;
                s.transition = 1;
                s.fault_reason.set("jr3-reader heartbeat late");
            })
            .unwrap();

        let mut service = Watcher::default();
        let stats = runner.run(&mut service).unwrap();
        assert_eq!(stats.cycles, 20);
        assert!(
            service.saw_fault.iter().all(|&f| f),
            "{:?}",
            service.saw_fault
        );
        // 250 Hz on a 1 kHz base: every 4th tick, stamped tick × 1 ms.
        for (i, s) in service.stamps.iter().enumerate() {
            assert_eq!(s.tick, 4 * i as u64);
            assert_eq!(s.stamp_ns, 4_000_000 * i as u64);
        }
        let mut last = None;
        health.drain(|h| last = Some(*h)).unwrap();
        let last = last.expect("heartbeats");
        assert_eq!(last.service.as_str(), "watcher");
        assert_eq!(last.pid, std::process::id());
        assert_eq!(last.cycles, 20);
        assert_ne!(last.status & Health::STATUS_FAULT, 0);
        assert_ne!(last.status & Health::STATUS_SYSTEM_FAULT, 0);
        assert_ne!(last.status & Health::STATUS_STOPPING, 0);
        assert_eq!(last.last_fault.as_str(), "jr3-reader heartbeat late");
        assert!(last.max_cycle_ns >= last.mean_cycle_ns);
    }
    remove_system_files(&ctx).unwrap();
}

#[test]
fn zero_or_negative_rate_is_refused() {
    let ctx = SystemContext::new(unique_prefix("rate"), ClockMode::Realtime);
    let err = Runner::new(HarnessOptions::new("bad", ctx.clone(), -5.0)).unwrap_err();
    assert!(err.to_string().contains("rate_hz"), "{err}");
    remove_system_files(&ctx).unwrap();
}
