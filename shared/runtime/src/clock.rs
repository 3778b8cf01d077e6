//! CLOCK_MONOTONIC reads and absolute sleeps (the realtime pacing of sources).

/// CLOCK_MONOTONIC now, ns. Comparable across processes of one machine.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so periods do
/// not drift). Returns early (false) when interrupted by a signal, so the
/// caller can check for a stop request.
pub fn sleep_until_ns(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
    rc == 0
}

/// Base ticks per step of a service at `rate_hz` on a system ticking at
/// `tick_rate_hz` (a 250 Hz service on a 1 kHz system steps every 4th tick);
/// at least 1.
pub fn ticks_per_step(tick_rate_hz: f64, rate_hz: f64) -> u64 {
    ((tick_rate_hz / rate_hz).round() as u64).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back_and_sleep_reaches_deadline() {
        let a = monotonic_ns();
        let deadline = a + 200_000;
        while !sleep_until_ns(deadline) {}
        let b = monotonic_ns();
        assert!(b >= deadline, "woke before the absolute deadline");
    }
}
