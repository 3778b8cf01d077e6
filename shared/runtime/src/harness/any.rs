//! The loop of a [`Trigger::Any`] service, in both clock modes: step while
//! any input holds a sample, hand every sample to the service, skip nothing.

use std::time::Duration;

use reflex_msgs::Header;

use crate::channel::Stamp;
use crate::clock::monotonic_ns;
use crate::config::ClockMode;

use super::trigger::first_pending;
use super::{Runner, Service, ServiceError, Trigger, trigger_changed};

/// Realtime: longest sleep of a [`Trigger::Any`] loop before it polls every
/// input again. Short, because a subscriber connects to a publisher that
/// appeared meanwhile only when it next receives, and iceoryx2 drops (even in
/// lockstep) what exceeds the buffer of a subscriber not yet connected.
pub const ANY_WAIT_SLICE: Duration = Duration::from_micros(200);

impl Runner {
    pub(super) fn run_any<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        let lockstep = self.node.clock() == ClockMode::Lockstep;
        // The input that delivered last: realtime sleeps on its listener,
        // since the channels of one tick arrive together.
        let mut pacer = None;
        while !self.done(stop) {
            match pending(service)? {
                Some((index, h)) => {
                    pacer = Some(index);
                    if lockstep && !self.wait_ready(service, h.tick, stop)? {
                        break;
                    }
                    self.step_any(service, &h)?;
                }
                None if lockstep => {
                    // Never sleep: a publisher starting mid-run sends its
                    // first ticks within microseconds (see ANY_WAIT_SLICE).
                    // Lockstep runs are batch runs; the CPU spent only slows them.
                    std::thread::yield_now();
                }
                None => wait(service, pacer)?,
            }
            self.housekeeping(service)?;
        }
        // Samples delivered before the stop still reach the service.
        while !self.reached_max_steps() {
            let Some((_, h)) = pending(service)? else {
                break;
            };
            if lockstep && !service.inputs_ready(h.tick)? {
                break;
            }
            self.step_any(service, &h)?;
        }
        Ok(())
    }

    /// Steps for the pending sample `h` (the service consumes what it takes).
    fn step_any<S: Service>(&mut self, service: &mut S, h: &Header) -> Result<(), ServiceError> {
        let stamp = match self.node.clock() {
            ClockMode::Realtime => Stamp {
                tick: h.tick,
                stamp_ns: monotonic_ns(),
                source_stamp_ns: h.source_stamp_ns,
            },
            ClockMode::Lockstep => self.lockstep_stamp(h.tick, Some(h.source_stamp_ns)),
        };
        self.do_step(service, stamp)?;
        Ok(())
    }
}

/// The first input holding a sample, and that sample's header.
fn pending<S: Service>(service: &mut S) -> Result<Option<(usize, Header)>, ServiceError> {
    let Trigger::Any(set) = service.trigger() else {
        return Err(trigger_changed());
    };
    Ok(first_pending(set)?)
}

/// Realtime: sleeps on the pacer's listener (or plainly) for at most
/// [`ANY_WAIT_SLICE`].
fn wait<S: Service>(service: &mut S, pacer: Option<usize>) -> Result<(), ServiceError> {
    let Trigger::Any(set) = service.trigger() else {
        return Err(trigger_changed());
    };
    match pacer.and_then(|i| set.get(i)) {
        Some(input) => {
            input.wait_for(ANY_WAIT_SLICE)?;
        }
        None => std::thread::sleep(ANY_WAIT_SLICE),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::time::Instant;

    use reflex_msgs::{Health, Jr3Raw};

    use super::*;
    use crate::channel::{Publisher, Subscriber};
    use crate::harness::{HarnessOptions, StepContext};
    use crate::node::{SystemContext, SystemNode, remove_system_files};

    const OTHER: &str = "test/any/other";

    /// Takes every sample of two channels; records (input, tick) in order.
    struct Both {
        inputs: [Subscriber<Jr3Raw>; 2],
        seen: Vec<(usize, u64)>,
        steps: Vec<(Stamp, u64)>,
        count: Arc<AtomicU64>,
    }

    impl Service for Both {
        fn trigger(&mut self) -> Trigger<'_> {
            Trigger::Any(&mut self.inputs)
        }
        fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
            self.steps.push((cx.stamp(), cx.now_ns()));
            for (i, input) in self.inputs.iter_mut().enumerate() {
                while let Some(s) = input.try_recv()? {
                    self.seen.push((i, s.header.tick));
                    self.count.fetch_add(1, Ordering::Relaxed);
                }
            }
            Ok(())
        }
    }

    fn setup(ctx: &SystemContext) -> (Runner, Both, Arc<AtomicU64>) {
        let mut options = HarnessOptions::new("any", ctx.clone(), 1000.0);
        options.handle_signals = false;
        let runner = Runner::new(options).unwrap();
        let node = runner.node();
        let count = Arc::new(AtomicU64::new(0));
        let service = Both {
            inputs: [
                Subscriber::new(node).unwrap(),
                Subscriber::on(node, OTHER).unwrap(),
            ],
            seen: Vec::new(),
            steps: Vec::new(),
            count: count.clone(),
        };
        (runner, service, count)
    }

    fn stamp(tick: u64, stamp_ns: u64) -> Stamp {
        Stamp {
            tick,
            stamp_ns,
            source_stamp_ns: stamp_ns + 7,
        }
    }

    #[test]
    fn lockstep_any_steps_every_sample_already_delivered_even_after_a_stop() {
        let ctx = SystemContext::new(format!("anyls{}", std::process::id()), ClockMode::Lockstep);
        {
            let (mut runner, mut service, _) = setup(&ctx);
            let node = SystemNode::new(&ctx, "any-pub").unwrap();
            let mut a = Publisher::<Jr3Raw>::new(&node).unwrap();
            let mut b = Publisher::<Jr3Raw>::on(&node, OTHER).unwrap();
            let mut health = Subscriber::<Health>::on(&node, "system/health/any").unwrap();
            for k in 0..5 {
                a.publish(stamp(10 + k, 0), |_| {}).unwrap();
            }
            for k in 0..3 {
                b.publish(stamp(20 + k, 0), |_| {}).unwrap();
            }
            // Stopped before the loop starts: only the drain steps.
            let stats = runner.run_until(&mut service, &|| true).unwrap();
            let a_ticks: Vec<u64> = service
                .seen
                .iter()
                .filter(|s| s.0 == 0)
                .map(|s| s.1)
                .collect();
            let b_ticks: Vec<u64> = service
                .seen
                .iter()
                .filter(|s| s.0 == 1)
                .map(|s| s.1)
                .collect();
            assert_eq!(a_ticks, [10, 11, 12, 13, 14]);
            assert_eq!(b_ticks, [20, 21, 22]);
            assert_eq!(stats.cycles, service.steps.len() as u64);
            // The first step is stamped with the first input's sample; now is tick × period.
            let (first, now) = service.steps[0];
            assert_eq!(
                (first.tick, first.stamp_ns, first.source_stamp_ns),
                (10, 10_000_000, 7)
            );
            assert_eq!(now, first.stamp_ns);
            let mut last = None;
            health.drain(|h| last = Some(*h)).unwrap();
            let last = last.expect("the last heartbeat");
            assert_ne!(last.status & Health::STATUS_STOPPING, 0);
            assert_eq!(last.cycles, stats.cycles);
        }
        remove_system_files(&ctx).unwrap();
    }

    #[test]
    fn realtime_any_wakes_on_either_input_and_skips_nothing() {
        let ctx = SystemContext::new(format!("anyrt{}", std::process::id()), ClockMode::Realtime);
        {
            let (mut runner, mut service, count) = setup(&ctx);
            let node_ctx = ctx.clone();
            const N: u64 = 20;
            let publisher = std::thread::spawn(move || {
                let node = SystemNode::new(&node_ctx, "any-pub").unwrap();
                let mut a = Publisher::<Jr3Raw>::new(&node).unwrap();
                let mut b = Publisher::<Jr3Raw>::on(&node, OTHER).unwrap();
                for k in 0..N {
                    let now = crate::clock::monotonic_ns();
                    let p = if k % 2 == 0 { &mut a } else { &mut b };
                    p.publish(stamp(k, now), |_| {}).unwrap();
                    std::thread::sleep(Duration::from_millis(2));
                }
            });
            let deadline = Instant::now() + Duration::from_secs(20);
            let stop = || count.load(Ordering::Relaxed) == N || Instant::now() > deadline;
            runner.run_until(&mut service, &stop).unwrap();
            publisher.join().unwrap();
            // Every sample of each input, in order (a step takes input 0's
            // first, so the order across inputs is not the publish order).
            for input in 0..2 {
                let ticks: Vec<u64> = service
                    .seen
                    .iter()
                    .filter(|s| s.0 == input)
                    .map(|s| s.1)
                    .collect();
                let expected: Vec<u64> = (0..N).filter(|k| k % 2 == input as u64).collect();
                assert_eq!(ticks, expected, "input {input}: {:?}", service.seen);
            }
            for (stamp, now) in &service.steps {
                assert_eq!(*now, stamp.stamp_ns);
                assert!(stamp.stamp_ns >= stamp.source_stamp_ns - 7, "{stamp:?}");
            }
        }
        remove_system_files(&ctx).unwrap();
    }
}
