//! The cycle statistics a heartbeat reports.

/// Cycle statistics, as reported in the heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleStats {
    /// Steps run.
    pub cycles: u64,
    /// Deadlines missed (realtime only).
    pub deadline_misses: u64,
    /// Longest step, ns.
    pub max_cycle_ns: u64,
    /// Sum of all step durations, ns.
    pub total_cycle_ns: u128,
}

impl CycleStats {
    /// Mean step duration, ns (0 before the first step).
    pub fn mean_cycle_ns(&self) -> u64 {
        if self.cycles == 0 {
            0
        } else {
            (self.total_cycle_ns / self.cycles as u128) as u64
        }
    }
    pub(super) fn record(&mut self, ns: u64) {
        self.cycles += 1;
        self.max_cycle_ns = self.max_cycle_ns.max(ns);
        self.total_cycle_ns += ns as u128;
    }
}
