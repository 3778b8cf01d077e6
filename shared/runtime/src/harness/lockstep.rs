//! Lockstep loops: a source is the clock; a triggered service steps tick k
//! once per trigger sample of tick k, each only once its inputs are ready.

use std::time::Duration;

use reflex_msgs::Header;

use super::{Runner, Service, ServiceError, Trigger, WAIT_SLICE, trigger_changed};

/// Polls of a lockstep wait that only yield the CPU before it starts sleeping.
const YIELD_POLLS: u32 = 32;

/// Lockstep waits sleep for tens of microseconds at a time (here and in a
/// publisher waiting for a full reader); Linux's default timer slack of
/// 50 µs would stretch each such sleep to ~70 µs, longer than a whole tick
/// of the other services' work. A 1 µs slack for this thread keeps the
/// sleeps as short as asked. Best effort: without it the run is slower,
/// not different.
pub(super) fn fine_timer_slack() {
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes a plain integer and touches no memory.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1_000 as libc::c_ulong) };
    if rc != 0 {
        tracing::debug!(err = %std::io::Error::last_os_error(), "timer slack unchanged");
    }
}

impl Runner {
    pub(super) fn run_lockstep<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        if matches!(service.trigger(), Trigger::Periodic) {
            return self.run_lockstep_source(service, stop);
        }
        while !self.done(stop) {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    return Err(trigger_changed());
                };
                match trigger.next_header()? {
                    Some(h) => Some(h),
                    None => {
                        trigger.wait_for(WAIT_SLICE)?;
                        None
                    }
                }
            };
            if let Some(h) = header {
                if !self.wait_ready(service, h.tick, stop)? {
                    break;
                }
                self.step_trigger(service, &h)?;
            }
            self.housekeeping(service)?;
        }
        self.drain_lockstep(service)
    }

    fn run_lockstep_source<S: Service>(
        &mut self,
        service: &mut S,
        stop: &dyn Fn() -> bool,
    ) -> Result<(), ServiceError> {
        let ticks_per_step = self.ticks_per_step();
        let mut tick = 0u64;
        while !self.done(stop) {
            if !self.wait_ready(service, tick, stop)? {
                break;
            }
            let stamp = self.lockstep_stamp(tick, None);
            self.do_step(service, stamp)?;
            self.housekeeping(service)?;
            tick += ticks_per_step;
        }
        Ok(())
    }

    /// Waits (polling with backoff, chores in between) until
    /// `inputs_ready(tick)`; false when a stop came first.
    pub(super) fn wait_ready<S: Service>(
        &mut self,
        service: &mut S,
        tick: u64,
        stop: &dyn Fn() -> bool,
    ) -> Result<bool, ServiceError> {
        let mut polls: u32 = 0;
        loop {
            if service.inputs_ready(tick)? {
                return Ok(true);
            }
            if Self::stop_requested(stop) {
                return Ok(false);
            }
            polls = polls.saturating_add(1);
            if polls < YIELD_POLLS {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(if polls < 1000 { 20 } else { 200 }));
            }
            // The chores (a connection refresh per publisher, the system
            // state, the heartbeat clock) cost more than the poll itself;
            // every 8th yield is often enough for them, and so is every sleep.
            if polls >= YIELD_POLLS || polls.is_multiple_of(8) {
                self.housekeeping(service)?;
            }
        }
    }

    /// Steps the trigger sample `h` (its inputs are ready) and consumes the
    /// trigger through its tick.
    fn step_trigger<S: Service>(
        &mut self,
        service: &mut S,
        h: &Header,
    ) -> Result<(), ServiceError> {
        let stamp = self.lockstep_stamp(h.tick, Some(h.source_stamp_ns));
        self.do_step(service, stamp)?;
        if let Trigger::Input(trigger) = service.trigger() {
            trigger.consume_through(h.tick)?;
        }
        Ok(())
    }

    /// After a stop: step every trigger sample already delivered whose
    /// inputs are ready, without waiting for more, so the last ticks of a
    /// finished run reach the recording.
    fn drain_lockstep<S: Service>(&mut self, service: &mut S) -> Result<(), ServiceError> {
        while !self.reached_max_steps() {
            let header = {
                let Trigger::Input(trigger) = service.trigger() else {
                    return Err(trigger_changed());
                };
                trigger.next_header()?
            };
            let Some(h) = header else { break };
            if !service.inputs_ready(h.tick)? {
                break;
            }
            self.step_trigger(service, &h)?;
        }
        Ok(())
    }
}
