//! `reflex bench …`: measurements of the runtime on this machine.

mod latency;

use anyhow::Result;

/// `reflex bench` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCmd {
    /// One-way latency, pinned to two cores: the shared-memory floor, raw
    /// iceoryx2, reflex's channel (busy-poll and event-woken) and the two
    /// end-to-end chains through the running services.
    Latency(latency::LatencyArgs),
}

/// Runs one bench.
pub fn run(cmd: BenchCmd) -> Result<()> {
    match cmd {
        BenchCmd::Latency(args) => latency::run(args),
    }
}
