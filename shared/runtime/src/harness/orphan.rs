//! A service's own rule for a dead supervisor (an orphan): it goes safe by
//! itself, keeps the world observable for a grace, and ends within
//! [`ORPHAN_BOUND`] of the death.
//!
//! **Detection.** The supervisor starts every child with
//! `PR_SET_PDEATHSIG` = [`SUPERVISOR_DEATH_SIGNAL`] (SIGHUP, told apart
//! from `reflex down`'s SIGTERM, which means "stop now"), and names itself
//! in [`SUPERVISOR_PID_ENV`]. The handler only stores the death's
//! CLOCK_MONOTONIC and points stderr at `/dev/null` (the supervisor held the
//! pipe's other end: a log line would fail with EPIPE, and tracing's
//! fallback `eprintln!` would panic). As a second way in, a parent pid that
//! is no longer the supervisor's is a death too. Both are checked on every
//! loop turn, in both clock modes: a death is no judgement of wall time.
//!
//! **Going safe.** From then on every step sees a stand-in fault state,
//! the one a hung supervisor gets (`supervisor_watch`), and never the
//! supervisor's state again: the slave holds, force reflection (and
//! master-rt's own fallback) ramps the task force out while gravity
//! compensation goes on. The harness removes the dead supervisor's iceoryx2
//! resources (in lockstep its full subscribers would otherwise hold every
//! publisher back for the 2 s block limit) and reports the fault in its
//! heartbeat, so the logger records it in `/system/events`.
//!
//! **Leaving, in order.** A periodic source (the sim, the clock in
//! lockstep) steps [`ORPHAN_GRACE_NS`] more of its own step time, so in
//! lockstep the ramp is simulated and recorded tick by tick. A triggered
//! service steps while its trigger delivers and leaves once it has been
//! quiet for [`ORPHAN_QUIET_NS`], but not before the grace of wall time
//! (a stalled source in realtime must not end it mid-ramp). The recorder
//! (a [`Trigger::Any`](super::Trigger::Any) service) leaves last, when no
//! other node of its system is alive. Whatever is still running at
//! [`ORPHAN_STOP_NS`] is asked to stop (as by SIGTERM: publishers stop
//! waiting for full readers), and whatever is still alive at
//! [`ORPHAN_EXIT_NS`] ends itself with `_exit`.

use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::{CallbackProgression, NodeState};

use crate::clock::{monotonic_ns, sleep_until_ns};
use crate::node::{IoxNode, SystemNode};
use crate::stop;

use super::Runner;

/// The parent-death signal the supervisor gives its children.
pub const SUPERVISOR_DEATH_SIGNAL: libc::c_int = libc::SIGHUP;

/// Environment variable with the supervisor's pid, set for each child.
pub const SUPERVISOR_PID_ENV: &str = "REFLEX_SUPERVISOR_PID";

/// Step time a periodic source steps on after the death, and wall time
/// before a triggered one may leave: the master's ramp-out
/// (`reflect_ramp_s` and `fallback_ramp_s`, 0.3 s in config/control.toml)
/// plus 0.2 s at gravity-only, so the recording shows the ramp ended. A
/// ramp configured longer is cut at this point.
pub const ORPHAN_GRACE_NS: u64 = 500_000_000;

/// Wall time without a trigger sample after which a triggered orphan
/// takes its source as gone: twenty times the 20 ms a loaded machine may
/// wake a sleeper late, so a slow world is not taken for a stopped one (at
/// 200 ms a lockstep run at load 14 lost its chain mid-ramp).
pub const ORPHAN_QUIET_NS: u64 = 400_000_000;

/// From the death: a stop request to whatever still runs. In lockstep the
/// grace is simulated time and needs the world at ≥ 0.33× real time to fit
/// (a debug build runs it at 3–6× at load 2–8, and was seen at 0.27× at
/// load 17); in realtime it is grace + quiet + the recorder's last scan,
/// ~0.95 s.
pub const ORPHAN_STOP_NS: u64 = 1_500_000_000;

/// From the death: a process still alive ends itself (`_exit`). Between
/// the stop and this, 0.4 s for the shutdown (the logger writing its
/// file's summary takes milliseconds).
pub const ORPHAN_EXIT_NS: u64 = 1_900_000_000;

/// No service of a dead supervisor runs longer than this after the death:
/// [`ORPHAN_EXIT_NS`] and the kernel's teardown of the process.
pub const ORPHAN_BOUND: Duration = Duration::from_secs(2);

// The order the bounds promise: a triggered orphan's grace and quiet end
// before the stop request, which comes before the exit, within the bound.
const _: () = assert!(ORPHAN_GRACE_NS + ORPHAN_QUIET_NS < ORPHAN_STOP_NS);
const _: () = assert!(ORPHAN_STOP_NS < ORPHAN_EXIT_NS);
const _: () = assert!(ORPHAN_EXIT_NS < ORPHAN_BOUND.as_nanos() as u64);

/// How often an orphan cleans up dead nodes and counts the live ones: at
/// the notice the dying supervisor's node may still read as alive, and a
/// scan costs ~1.5 ms of CPU in each process of a loaded machine.
const SCAN_PERIOD_NS: u64 = 50_000_000;

/// CLOCK_MONOTONIC of the death signal; 0 before it.
static SIGNALLED_NS: AtomicU64 = AtomicU64::new(0);
/// `/dev/null`, opened before the handler is installed; -1 if it could not be.
static DEV_NULL: AtomicI32 = AtomicI32::new(-1);

extern "C" fn on_supervisor_death(_signal: libc::c_int) {
    // Async-signal-safe only: clock_gettime, dup2, atomics.
    let _ = SIGNALLED_NS.compare_exchange(
        0,
        monotonic_ns().max(1),
        Ordering::Relaxed,
        Ordering::Relaxed,
    );
    let null = DEV_NULL.load(Ordering::Relaxed);
    if null >= 0 {
        // SAFETY: dup2 of two open descriptors is async-signal-safe.
        unsafe { libc::dup2(null, libc::STDERR_FILENO) };
    }
}

fn parent_pid() -> libc::pid_t {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() }
}

/// Installs the handler of [`SUPERVISOR_DEATH_SIGNAL`] (with the stop
/// handlers, so only in processes that own their signals).
pub(crate) fn install_handler() -> std::io::Result<()> {
    if DEV_NULL.load(Ordering::Relaxed) < 0 {
        // SAFETY: a NUL-terminated path; the descriptor is ours.
        let fd = unsafe { libc::open(c"/dev/null".as_ptr(), libc::O_WRONLY | libc::O_CLOEXEC) };
        DEV_NULL.store(fd, Ordering::Relaxed);
    }
    // SAFETY: a zeroed sigaction is a valid start; the handler only makes
    // async-signal-safe calls.
    let rc = unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_supervisor_death as extern "C" fn(libc::c_int) as usize;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(SUPERVISOR_DEATH_SIGNAL, &action, std::ptr::null_mut())
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// What paces the service, for the order in which orphans leave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) enum Pace {
    /// A periodic source (the clock in lockstep).
    #[default]
    Periodic,
    /// One trigger input.
    Triggered,
    /// Any of several inputs: the recorder.
    Any,
}

/// How a death was noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Noticed {
    /// By the parent-death signal.
    Signal,
    /// By the parent pid (the signal did not come).
    ParentPid,
}

/// One service's watch over its supervisor's life.
#[derive(Debug, Default)]
pub(crate) struct OrphanWatch {
    /// The supervisor's pid, when this process is one of its children.
    supervisor_pid: Option<libc::pid_t>,
    /// CLOCK_MONOTONIC of the death (the signal), or of its notice.
    death_ns: Option<u64>,
    /// Step time of the first and of the latest step since the death.
    first_step_ns: Option<u64>,
    last_step_ns: u64,
    /// CLOCK_MONOTONIC of the latest step since the death.
    last_step_wall_ns: u64,
    /// Other live nodes of the system at the last scan.
    others_alive: Option<usize>,
    next_scan_ns: u64,
}

impl OrphanWatch {
    /// A watch over the supervisor named by [`SUPERVISOR_PID_ENV`], if any.
    pub fn from_env() -> Self {
        let supervisor_pid = std::env::var(SUPERVISOR_PID_ENV)
            .ok()
            .and_then(|v| v.parse::<libc::pid_t>().ok())
            .filter(|&pid| pid > 1);
        Self {
            supervisor_pid,
            ..Self::default()
        }
    }

    /// True when this process is a supervisor's child.
    pub fn watching(&self) -> bool {
        self.supervisor_pid.is_some()
    }

    /// True once the supervisor is known dead.
    pub fn orphaned(&self) -> bool {
        self.death_ns.is_some()
    }

    /// CLOCK_MONOTONIC of the death, once known.
    pub fn death_ns(&self) -> Option<u64> {
        self.death_ns
    }

    /// The first call that finds the supervisor dead: how it was noticed.
    pub fn check(&mut self, now_ns: u64) -> Option<Noticed> {
        if self.death_ns.is_some() {
            return None;
        }
        let signalled = SIGNALLED_NS.load(Ordering::Relaxed);
        let noticed = if signalled != 0 {
            self.death_ns = Some(signalled.min(now_ns));
            Noticed::Signal
        } else if self.supervisor_pid.is_some_and(|pid| parent_pid() != pid) {
            self.death_ns = Some(now_ns);
            // No handler ran: the stderr pipe is as dead as the signal path.
            let null = DEV_NULL.load(Ordering::Relaxed);
            if null >= 0 {
                // SAFETY: dup2 of two open descriptors.
                unsafe { libc::dup2(null, libc::STDERR_FILENO) };
            }
            Noticed::ParentPid
        } else {
            return None;
        };
        self.last_step_wall_ns = now_ns;
        Some(noticed)
    }

    /// A step at step time `step_ns` ran at `wall_ns` (CLOCK_MONOTONIC).
    pub fn stepped(&mut self, step_ns: u64, wall_ns: u64) {
        if self.death_ns.is_none() {
            return;
        }
        self.first_step_ns.get_or_insert(step_ns);
        self.last_step_ns = step_ns;
        self.last_step_wall_ns = wall_ns;
    }

    /// Whether a scan of the system's nodes is due at `now_ns`.
    pub fn scan_due(&self, now_ns: u64) -> bool {
        self.death_ns.is_some() && now_ns >= self.next_scan_ns
    }

    /// Removes the resources of dead nodes (the supervisor's first) and
    /// counts the other live ones.
    pub fn scan(&mut self, node: &SystemNode, now_ns: u64) {
        self.next_scan_ns = now_ns + SCAN_PERIOD_NS;
        let own = *node.iceoryx().id();
        let mut dead = Vec::new();
        let mut others = 0;
        let listed = IoxNode::list(node.iceoryx().config(), |state| {
            match state {
                NodeState::Alive(view) if *view.id() != own => others += 1,
                NodeState::Dead(view) => dead.push(view),
                _ => {}
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            tracing::warn!(error = ?e, "orphan: node list failed");
            return;
        }
        for view in dead {
            // Another orphan may be removing it at the same time; one is enough.
            let _ = view.try_remove_stale_resources();
        }
        self.others_alive = Some(others);
    }

    /// Whether a service paced by `pace` has done its part at `now_ns`.
    pub fn leave_due(&self, pace: Pace, now_ns: u64) -> bool {
        let Some(death) = self.death_ns else {
            return false;
        };
        let since = now_ns.saturating_sub(death);
        if since >= ORPHAN_STOP_NS {
            return true;
        }
        match pace {
            Pace::Periodic => self
                .first_step_ns
                .is_some_and(|first| self.last_step_ns.saturating_sub(first) >= ORPHAN_GRACE_NS),
            Pace::Triggered => {
                since >= ORPHAN_GRACE_NS
                    && now_ns.saturating_sub(self.last_step_wall_ns) >= ORPHAN_QUIET_NS
            }
            Pace::Any => since >= ORPHAN_GRACE_NS && self.others_alive == Some(0),
        }
    }
}

impl Runner {
    /// Notices the supervisor's death once, and keeps the dead nodes'
    /// resources removed while an orphan.
    pub(super) fn watch_orphan(&mut self, now_ns: u64) {
        if let Some(noticed) = self.orphan.check(now_ns) {
            let death_ns = self.orphan.death_ns().unwrap_or(now_ns);
            tracing::warn!(
                service = %self.options.service,
                by = ?noticed,
                after_death_us = now_ns.saturating_sub(death_ns) / 1_000,
                bound_ms = ORPHAN_BOUND.as_millis() as u64,
                "supervisor gone: stepping as in a fault, leaving within the bound"
            );
            self.supervisor_watch.supervisor_gone();
            self.last_fault.set(match noticed {
                Noticed::Signal => "supervisor gone (its death signal): stepping as in a fault",
                Noticed::ParentPid => "supervisor gone (parent pid): stepping as in a fault",
            });
            self.faulted = true;
            self.last_fault_ns = now_ns;
            spawn_bound_keeper(&self.options.service, death_ns);
        }
        if self.orphan.scan_due(now_ns) {
            self.orphan.scan(&self.node, now_ns);
        }
    }
}

/// Starts the thread that enforces the bound even on a blocked loop: a
/// stop request at [`ORPHAN_STOP_NS`] after `death_ns`, `_exit` at
/// [`ORPHAN_EXIT_NS`].
pub(crate) fn spawn_bound_keeper(service: &str, death_ns: u64) {
    let name = service.to_owned();
    let spawned = std::thread::Builder::new()
        .name("orphan-bound".into())
        .spawn(move || {
            while !sleep_until_ns(death_ns + ORPHAN_STOP_NS) {}
            if !stop::requested() {
                tracing::warn!(service = %name, "orphan: still running at the stop bound; stopping");
                stop::request();
            }
            while !sleep_until_ns(death_ns + ORPHAN_EXIT_NS) {}
            tracing::error!(service = %name, "orphan: still alive at the exit bound; exiting");
            // SAFETY: _exit ends the process at once; nothing is left to run.
            unsafe { libc::_exit(1) };
        });
    if let Err(e) = spawned {
        // The loops still stop at ORPHAN_STOP_NS by `leave_due`.
        tracing::warn!(service, error = %e, "orphan: cannot start the bound keeper");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn orphan_at(death_ns: u64) -> OrphanWatch {
        OrphanWatch {
            death_ns: Some(death_ns),
            last_step_wall_ns: death_ns,
            ..OrphanWatch::default()
        }
    }

    #[test]
    fn a_live_supervisor_never_makes_an_orphan() {
        let mut w = OrphanWatch {
            supervisor_pid: Some(parent_pid()),
            ..OrphanWatch::default()
        };
        assert_eq!(w.check(5 * MS), None);
        assert!(!w.orphaned());
        for pace in [Pace::Periodic, Pace::Triggered, Pace::Any] {
            assert!(!w.leave_due(pace, u64::MAX / 2));
        }
        // Without a supervisor named, a changed parent means nothing either.
        let mut w = OrphanWatch::default();
        assert_eq!(w.check(5 * MS), None);
    }

    #[test]
    fn a_parent_that_is_not_the_supervisor_is_a_death() {
        let mut w = OrphanWatch {
            // Not our parent: as after the supervisor's death.
            supervisor_pid: Some(i32::MAX),
            ..OrphanWatch::default()
        };
        assert_eq!(w.check(7 * MS), Some(Noticed::ParentPid));
        assert_eq!(w.death_ns(), Some(7 * MS));
        assert_eq!(w.check(8 * MS), None, "noticed once");
    }

    #[test]
    fn a_periodic_source_steps_the_grace_of_its_own_step_time() {
        // Lockstep: step time runs 4× faster than wall time here.
        let death = 1_000 * MS;
        let mut w = orphan_at(death);
        let mut wall = death;
        let mut step = 5_000 * MS;
        while !w.leave_due(Pace::Periodic, wall) {
            w.stepped(step, wall);
            step += MS;
            wall += MS / 4;
        }
        // Ticks first ..= first + grace.
        assert_eq!(step - 5_000 * MS, ORPHAN_GRACE_NS + MS);
        assert!(wall - death < ORPHAN_STOP_NS);
        // A world that stopped ends at the stop bound.
        let w = orphan_at(death);
        assert!(!w.leave_due(Pace::Periodic, death + ORPHAN_STOP_NS - 1));
        assert!(w.leave_due(Pace::Periodic, death + ORPHAN_STOP_NS));
    }

    #[test]
    fn a_triggered_service_leaves_after_the_grace_once_its_trigger_is_quiet() {
        let death = 1_000 * MS;
        let mut w = orphan_at(death);
        // Quiet at once, but the grace has not passed: it stays.
        assert!(!w.leave_due(Pace::Triggered, death + ORPHAN_QUIET_NS));
        // Steps through the grace: stays while they come.
        w.stepped(1, death + ORPHAN_GRACE_NS - MS);
        assert!(!w.leave_due(Pace::Triggered, death + ORPHAN_GRACE_NS + MS));
        // Its source stopped: quiet for the bound, it leaves.
        let quiet_from = death + ORPHAN_GRACE_NS - MS;
        assert!(!w.leave_due(Pace::Triggered, quiet_from + ORPHAN_QUIET_NS - 1));
        assert!(w.leave_due(Pace::Triggered, quiet_from + ORPHAN_QUIET_NS));
    }

    #[test]
    fn the_recorder_leaves_last_or_at_the_stop_bound() {
        let death = 1_000 * MS;
        let mut w = orphan_at(death);
        w.others_alive = Some(3);
        assert!(!w.leave_due(Pace::Any, death + ORPHAN_GRACE_NS));
        w.others_alive = Some(0);
        assert!(!w.leave_due(Pace::Any, death + ORPHAN_GRACE_NS - 1));
        assert!(w.leave_due(Pace::Any, death + ORPHAN_GRACE_NS));
        w.others_alive = Some(1);
        assert!(w.leave_due(Pace::Any, death + ORPHAN_STOP_NS));
    }
}
