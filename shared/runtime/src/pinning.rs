//! Core pinning, SCHED_FIFO and memory locking. Each is attempted and, when
//! the OS refuses, reported with a tracing warning: a service still runs
//! (with worse latency) on a laptop without privileges.

/// What was actually applied.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Applied {
    /// The calling thread is pinned to the requested core.
    pub pinned: bool,
    /// The calling thread runs under SCHED_FIFO.
    pub sched_fifo: bool,
    /// All current and future memory is locked in RAM (no page faults).
    pub memory_locked: bool,
}

/// Pins the calling thread to `core`. Returns false (with a warning) when the
/// core does not exist or pinning is refused.
pub fn pin_to_core(core: usize) -> bool {
    let Some(ids) = core_affinity::get_core_ids() else {
        tracing::warn!(core, "cannot list CPU cores; not pinning");
        return false;
    };
    match ids.into_iter().find(|id| id.id == core) {
        Some(id) if core_affinity::set_for_current(id) => true,
        Some(_) => {
            tracing::warn!(core, "pinning to core refused by the OS");
            false
        }
        None => {
            tracing::warn!(core, "core does not exist on this machine; not pinning");
            false
        }
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=99).
pub fn set_sched_fifo(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority.clamp(1, 99),
    };
    // SAFETY: plain syscall on the calling thread with a valid parameter struct.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        true
    } else {
        let err = std::io::Error::last_os_error();
        tracing::warn!(priority, %err, "SCHED_FIFO not permitted; running with the default scheduler");
        false
    }
}

/// Locks current and future pages in RAM (no page faults in the loop).
pub fn lock_memory() -> bool {
    // SAFETY: plain syscall without pointers.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        true
    } else {
        let err = std::io::Error::last_os_error();
        tracing::warn!(%err, "mlockall not permitted; memory may page");
        false
    }
}

/// Applies what is asked for; see [`Applied`] for the outcome.
pub fn apply(core: Option<usize>, sched_fifo_priority: Option<i32>) -> Applied {
    let mut applied = Applied::default();
    if let Some(core) = core {
        applied.pinned = pin_to_core(core);
    }
    if let Some(priority) = sched_fifo_priority {
        applied.memory_locked = lock_memory();
        applied.sched_fifo = set_sched_fifo(priority);
    }
    applied
}
