//! `reflex bench`: measurements of the running system, beside the criterion
//! benches of single operations (`cargo bench`).

pub mod lockstep;

/// Measure the runtime.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub command: BenchCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Lockstep throughput: the full loop multi-process, then the same step
    /// cores in one process; ticks/s, real-time factor, cost of isolation.
    Lockstep(lockstep::LockstepArgs),
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.command {
        BenchCommand::Lockstep(a) => lockstep::run(a),
    }
}
