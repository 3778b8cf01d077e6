//! `reflex bench …`: measurements of the running system on this machine,
//! beside the criterion benches of single operations (`cargo bench`).

pub mod latency;
pub mod lockstep;

use anyhow::Result;

/// `reflex bench` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCmd {
    /// One-way latency, pinned to two cores: the shared-memory floor, raw
    /// iceoryx2, reflex's channel (busy-poll and event-woken) and the two
    /// end-to-end chains through the running services.
    Latency(latency::LatencyArgs),
    /// Lockstep throughput: the full loop multi-process, then the same step
    /// cores in one process; ticks/s, real-time factor, cost of isolation.
    Lockstep(lockstep::LockstepArgs),
}

/// Runs one bench.
pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Latency(args) => latency::run(args),
        BenchCmd::Lockstep(args) => lockstep::run(args),
    }
}
