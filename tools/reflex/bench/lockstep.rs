//! `reflex bench lockstep`: the full teleoperation loop in lockstep, first
//! as `reflex up` runs it (one process per service, the supervisor in this
//! process), then the same step cores in one process with no channels
//! (`reflex_inproc::Loop`). Both run the same scenario for the same number
//! of ticks; the report gives ticks/s and the real-time factor of each and
//! their ratio, the cost of process isolation.
//!
//! Recording is off: the logger is one more reader of every channel and an
//! MCAP encoder, which the in-process loop has no counterpart of; the bench
//! compares the control loop alone.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, anyhow};
use reflex_inproc::Loop;
use reflex_msgs::SimTruth;
use reflex_runtime::config::{ClockMode, ServiceKind, SystemConfig};
use reflex_scenario::{CommandSource, Scenario};
use reflex_supervisor::process::StderrSink;
use reflex_supervisor::{DeadmanSource, RunObserver, RunOptions, RunOutcome};
use serde::Serialize;

use crate::usage_error;

/// Arguments of `reflex bench lockstep`.
#[derive(Debug, clap::Args)]
pub struct LockstepArgs {
    /// System configuration (its services, rates, files and system prefix:
    /// refused while a system runs on that prefix, as `reflex up` is).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
    /// Scenario. Default: the config's `[system] scenario`.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Ticks to run each way. Default: the scenario's duration_s.
    #[arg(long)]
    pub ticks: Option<u64>,
    /// Also write the figures as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// The figures of one way of running the loop.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Throughput {
    /// Ticks per second of wall time.
    pub ticks_per_s: f64,
    /// Simulated time per wall time.
    pub realtime_factor: f64,
    /// Wall time of the ticks measured, s.
    pub wall_s: f64,
    /// |F| of the contact force (`sim/truth`) at the last tick, N.
    pub final_contact_force_n: f64,
    /// Mean |F| of the contact force over the last tenth of the ticks, N.
    pub steady_contact_force_n: f64,
}

/// What `--json` writes.
#[derive(Debug, Serialize)]
pub struct Report {
    pub ticks: u64,
    pub scenario: String,
    pub rate_hz: f64,
    pub recording: bool,
    pub nproc: usize,
    pub multi_process: Throughput,
    pub in_process: Throughput,
    /// in_process ticks/s ÷ multi_process ticks/s.
    pub isolation_cost: f64,
}

/// Contact forces of a run: the last one and the mean over the ticks from
/// `window_from` on.
#[derive(Debug, Clone, Copy)]
struct Forces {
    window_from: u64,
    sum: f64,
    n: u64,
    last: f64,
}

impl Forces {
    fn new(ticks: u64) -> Self {
        Self {
            window_from: ticks - (ticks / 10).max(1),
            sum: 0.0,
            n: 0,
            last: 0.0,
        }
    }

    fn push(&mut self, tick: u64, force_n: f64) {
        self.last = force_n;
        if tick >= self.window_from {
            self.sum += force_n;
            self.n += 1;
        }
    }

    fn steady(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }
}

fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Watches `sim/truth` from inside the supervisor: when tick 0 and the last
/// tick were seen (the supervisor drains the channel every 0.5 ms in
/// lockstep, so that is the resolution), and the contact forces.
struct Timing {
    first: Option<(u64, Instant)>,
    last: Option<(u64, Instant)>,
    forces: Forces,
}

impl RunObserver for Timing {
    fn truth(&mut self, t: &SimTruth) {
        let now = Instant::now();
        let tick = t.header.tick;
        if self.first.is_none() {
            self.first = Some((tick, now));
        }
        self.last = Some((tick, now));
        self.forces.push(tick, norm3(t.contact_wrench_crf.force));
    }
}

fn throughput(ticks: f64, wall_s: f64, tick_s: f64, forces: &Forces) -> Throughput {
    let ticks_per_s = ticks / wall_s;
    Throughput {
        ticks_per_s,
        realtime_factor: ticks_per_s * tick_s,
        wall_s,
        final_contact_force_n: forces.last,
        steady_contact_force_n: forces.steady(),
    }
}

/// A copy of the scenario at `path` that lasts `ticks` ticks at `rate_hz`,
/// written to `dir`.
fn scenario_of_length(
    path: &Path,
    ticks: u64,
    rate_hz: f64,
    dir: &Path,
) -> anyhow::Result<PathBuf> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the scenario", path.display()))?;
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e| usage_error!("{}: {e}", path.display()))?;
    doc.insert(
        "duration_s".into(),
        toml::Value::Float(ticks as f64 / rate_hz),
    );
    let out = dir.join("scenario.toml");
    std::fs::write(&out, toml::to_string(&doc)?)
        .with_context(|| format!("{}: cannot write the bench's scenario", out.display()))?;
    Ok(out)
}

/// The multi-process run: `reflex up` in lockstep without recording, this
/// process the supervisor; the services' logs go to `dir`.
fn multi_process(
    mut cfg: SystemConfig,
    scenario: &Path,
    source: CommandSource,
    ticks: u64,
    dir: &Path,
) -> anyhow::Result<Throughput> {
    cfg.run_dir = dir.to_path_buf();
    let is_logger = |kind: &ServiceKind| *kind == ServiceKind::Builtin("logger".into());
    let enabled = cfg
        .services
        .iter()
        .map(|s| !is_logger(&s.kind) && crate::up::serves_source(s, source))
        .collect();
    let tick_s = 1.0 / cfg.rate_hz;
    // Only warnings and errors of the services reach the terminal; their
    // full logs are in the run directory.
    let stderr = StderrSink::Filtered(std::sync::Arc::new(|line: &[u8]| {
        use std::io::Write;
        let _ = std::io::stderr().write_all(line);
    }));
    let opts = RunOptions {
        config: cfg,
        enabled,
        clock: ClockMode::Lockstep,
        scenario: Some(scenario.to_path_buf()),
        duration: None,
        record: None,
        run_id: "multi-process".into(),
        self_exe: std::env::current_exe().context("cannot find the reflex executable")?,
        on_ready: None,
        deadman_source: match source {
            CommandSource::Master => DeadmanSource::Master,
            CommandSource::Script => DeadmanSource::Teleop,
        },
        stderr,
    };
    let mut timing = Timing {
        first: None,
        last: None,
        forces: Forces::new(ticks),
    };
    let report = reflex_supervisor::run_observed(opts, &mut timing)?;
    if let Some(reason) = &report.startup_failure {
        return Err(anyhow!("multi-process run: start-up failed: {reason}"));
    }
    if report.outcome != RunOutcome::Clean {
        return Err(anyhow!(
            "multi-process run: ended with {:?} (faults: {})",
            report.outcome,
            report.faults.join("; ")
        ));
    }
    match (timing.first, timing.last) {
        (Some((t0, w0)), Some((t1, w1))) if t1 > t0 => {
            let wall = w1.duration_since(w0).as_secs_f64();
            Ok(throughput((t1 - t0) as f64, wall, tick_s, &timing.forces))
        }
        _ => Err(anyhow!(
            "multi-process run: too few sim/truth samples seen to time it ({ticks} ticks asked)"
        )),
    }
}

/// The same loop in this process, no channels.
fn in_process(cfg: &SystemConfig, scenario: &Path, ticks: u64) -> anyhow::Result<Throughput> {
    let mut lp = Loop::from_files(cfg, scenario)?;
    let tick_s = lp.tick_ns() as f64 * 1e-9;
    let mut forces = Forces::new(ticks);
    let start = Instant::now();
    for _ in 0..ticks {
        let t = lp.step();
        forces.push(t.k, t.contact_force_n());
    }
    let wall = start.elapsed().as_secs_f64();
    Ok(throughput(ticks as f64, wall, tick_s, &forces))
}

pub fn run(args: LockstepArgs) -> anyhow::Result<()> {
    let cfg = SystemConfig::load(&args.config).map_err(|e| usage_error!("{e}"))?;
    let scenario_path = args
        .scenario
        .clone()
        .or_else(|| cfg.scenario.clone())
        .ok_or_else(|| {
            usage_error!(
                "{}: [system] scenario: none configured; pass --scenario FILE",
                cfg.path.display()
            )
        })?;
    let scenario = Scenario::load(&scenario_path).map_err(|e| usage_error!("{e}"))?;
    let ticks = match args.ticks {
        Some(0) => return Err(usage_error!("--ticks: expected at least 1 tick, got 0")),
        Some(n) => n,
        None => reflex_sim::launch::lockstep_steps(
            scenario.duration_s.ok_or_else(|| {
                usage_error!(
                    "{}: duration_s: not set; pass --ticks N",
                    scenario_path.display()
                )
            })?,
            cfg.rate_hz,
        ),
    };
    if ticks < 2 {
        return Err(usage_error!(
            "--ticks: expected at least 2 ticks (a rate needs two), got {ticks}"
        ));
    }
    crate::preflight::check(&cfg, Some(&scenario_path), false).map_err(|m| usage_error!("{m}"))?;
    let source = scenario.command_source();
    // This process is the supervisor of the multi-process run: its warnings
    // and errors reach the terminal, nothing else.
    crate::service::init_process_with(
        "bench",
        None,
        reflex_runtime::logging::StderrLog::WarningsTo(
            tracing_subscriber::fmt::writer::BoxMakeWriter::new(std::io::stderr),
        ),
    );

    let dir = std::env::temp_dir().join(format!("reflex-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("{}: cannot create the bench directory", dir.display()))?;
    let result = (|| {
        let scenario = scenario_of_length(&scenario_path, ticks, cfg.rate_hz, &dir)?;
        let multi = multi_process(cfg.clone(), &scenario, source, ticks, &dir)?;
        let inproc = in_process(&cfg, &scenario, ticks)?;
        anyhow::Ok((multi, inproc))
    })();
    // The services' logs stay for a failed run, to read why.
    if result.is_ok() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let (multi, inproc) = result?;

    let report = Report {
        ticks,
        scenario: scenario_path.display().to_string(),
        rate_hz: cfg.rate_hz,
        recording: false,
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        multi_process: multi,
        in_process: inproc,
        isolation_cost: inproc.ticks_per_s / multi.ticks_per_s,
    };
    print!("{}", render(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("{}: cannot write the JSON report", path.display()))?;
    }
    Ok(())
}

fn render(r: &Report) -> String {
    let row = |name: &str, t: &Throughput| {
        format!(
            "  {name:<14} {:>9.0} ticks/s  {:>6.2}× real time  ({:.3} s)  contact force final {:.2} N, steady {:.2} N\n",
            t.ticks_per_s,
            t.realtime_factor,
            t.wall_s,
            t.final_contact_force_n,
            t.steady_contact_force_n
        )
    };
    format!(
        "lockstep throughput: {} ticks of {} at {} Hz, recording off, {} CPUs\n{}{}  isolation cost {:.2}× (in-process ticks/s ÷ multi-process ticks/s)\n",
        r.ticks,
        r.scenario,
        r.rate_hz,
        r.nproc,
        row("multi-process", &r.multi_process),
        row("in-process", &r.in_process),
        r.isolation_cost
    )
}
