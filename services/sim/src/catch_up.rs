//! Realtime catch-up of the simulated world after a late wake: how much
//! world time one wake may replay, and when a pause of the world is the
//! machine stalling.

/// Realtime: the most world time one wake may replay, ns. The servo CPU's
/// command timeout is 20 ms of its own time; replaying more than half of it
/// in one burst, with no host command in between, made it fault
/// (`command timeout`) whenever this shared machine stalled the sim, which
/// a real servo CPU, a computer of its own, never sees. Further behind, the
/// world pauses: the ticks are skipped (counted as lost samples), not
/// simulated.
pub const MAX_CATCH_UP_NS: u64 =
    reflex_merlin_proto::SERVO_COMMAND_TIMEOUT_MS as u64 * 1_000_000 / 2;
/// Realtime: a pause of the world longer than this is the machine stalling
/// beyond what the loop can ride out; the sim reports it as its fault (the
/// supervisor's own stall bound).
pub const STALL_FAULT_NS: u64 = 250_000_000;

/// Realtime catch-up from `next_tick` to `target` (inclusive) with at most
/// `max_steps` world steps: how many ticks to skip first (the world pauses
/// for them).
pub fn catch_up_skip(next_tick: u64, target: u64, max_steps: u64) -> u64 {
    let behind = (target + 1).saturating_sub(next_tick);
    behind.saturating_sub(max_steps.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_wake_replays_at_most_half_the_servo_command_timeout_and_pauses_the_rest() {
        // 1 kHz ticks: 10 steps, 10 ms of servo time, at most.
        let max = MAX_CATCH_UP_NS / 1_000_000;
        assert_eq!(max, 10);
        // On time: the tick of this wake only.
        assert_eq!(catch_up_skip(100, 100, max), 0);
        // 5 ms late: replayed.
        assert_eq!(catch_up_skip(100, 105, max), 0);
        // The 21 ms stall that used to make the servo time out: 10 steps,
        // the other 12 ticks paused.
        assert_eq!(catch_up_skip(100, 121, max), 12);
        // A wake with nothing to do.
        assert_eq!(catch_up_skip(100, 99, max), 0);
        assert_eq!(catch_up_skip(0, 0, 0), 0);
    }
}
