//! Realtime loops: a periodic source on an absolute timer, or a service
//! triggered by one input (newest sample wins).

use crate::channel::Stamp;
use crate::clock::{monotonic_ns, sleep_until_ns};

use super::{Runner, Service, ServiceError, Trigger, WAIT_SLICE, trigger_changed};

impl Runner {
    pub(super) fn run_realtime<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        if matches!(service.trigger(), Trigger::Periodic) {
            self.run_realtime_periodic(service, stop)
        } else {
            self.run_realtime_triggered(service, stop)
        }
    }

    fn run_realtime_periodic<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        let period = self.period_ns;
        let start = monotonic_ns();
        let mut deadline = start + period;
        // Ticks count base-rate periods in both modes (a 250 Hz source on a
        // 1 kHz system steps ticks 0, 4, 8, …); missed periods are skipped.
        let ticks_per_step = self.ticks_per_step();
        let mut index: u64 = 0;
        while !self.done(stop) {
            if !sleep_until_ns(deadline) {
                continue; // interrupted: re-check stop, sleep again
            }
            let woke = monotonic_ns();
            let late = woke.saturating_sub(deadline);
            if late >= period {
                let skipped = late / period;
                self.stats.deadline_misses += skipped;
                deadline += skipped * period;
                index += skipped;
            }
            let stamp = Stamp {
                tick: index * ticks_per_step,
                stamp_ns: woke,
                source_stamp_ns: woke,
            };
            index += 1;
            let end = self.do_step(service, stamp)?;
            if end > deadline + period {
                self.stats.deadline_misses += 1;
            }
            deadline += period;
            self.housekeeping(service)?;
        }
        Ok(())
    }

    fn run_realtime_triggered<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        let period = self.period_ns;
        while !self.done(stop) {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    return Err(trigger_changed());
                };
                match trigger.next_header()? {
                    Some(_) => {
                        let skipped = trigger.skip_to_newest()?;
                        self.stats.deadline_misses += skipped;
                        trigger.next_header()?
                    }
                    None => {
                        trigger.wait_for(WAIT_SLICE)?;
                        None
                    }
                }
            };
            if let Some(h) = header {
                let stamp = Stamp {
                    tick: h.tick,
                    stamp_ns: monotonic_ns(),
                    source_stamp_ns: h.source_stamp_ns,
                };
                let end = self.do_step(service, stamp)?;
                if end > h.stamp_ns + period {
                    self.stats.deadline_misses += 1;
                }
                if let Trigger::Input(trigger) = service.trigger() {
                    trigger.consume_through(h.tick)?;
                }
            }
            self.housekeeping(service)?;
        }
        Ok(())
    }
}
