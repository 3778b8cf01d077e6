//! `reflex bench latency`: one-way latency from the shared-memory floor of
//! the machine to the end-to-end chains through the running services, all
//! in one invocation so the ratios are fair (docs/runtime.md, "Latency").
//!
//! Ping-pong hops (each a peer process, this executable with `--peer`):
//! floor_shm, iceoryx2_raw, reflex_channel, reflex_event. Chains (`reflex up
//! --realtime` under a prefix of its own): JR3 sample → master torque and
//! grip sample → joint command on the serial link.

mod chains;
mod hops;
mod plot;
mod sched;
pub mod stats;
mod transport;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use reflex_runtime::config::ClockMode;
use reflex_runtime::{SystemContext, node::remove_system_files};
use serde_json::{Map, Value, json};

use crate::usage_error;
use chains::{ChainPlan, ChainRun};
use hops::{HopPlan, HopRun};
use sched::Granted;
use stats::{Figures, Samples};
use transport::HopKind;

/// `reflex bench latency` arguments.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// The two cores: each hop's measuring side on the first, its echoing
    /// peer on the second; the services alternate between them.
    #[arg(long, value_delimiter = ',', default_value = "0,1", value_name = "A,B")]
    pub cores: Vec<usize>,
    /// Round trips kept per hop (after a warm-up of a tenth, 100..10 000).
    #[arg(long, default_value_t = 10_000, value_name = "N")]
    pub samples: usize,
    /// Write the figures as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Draw the latency histogram (PNG) here.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Default scheduler everywhere (no SCHED_FIFO, no mlockall), to measure
    /// the difference.
    #[arg(long)]
    pub no_rt: bool,
    /// Seconds of chain samples kept (the chains run at 1 kHz and 250 Hz).
    #[arg(long, default_value_t = 10.0, value_name = "SECS")]
    pub chain_seconds: f64,
    /// Skip the chains (hops only; no services are started).
    #[arg(long)]
    pub no_chains: bool,
    /// Longest one hop may take; what it measured by then is kept.
    #[arg(long, default_value_t = 60.0, value_name = "SECS")]
    pub hop_limit_s: f64,
    /// System configuration to run the chains with (copied; the copy gets a
    /// prefix of its own, the realtime clock and the two cores).
    #[arg(long, default_value = "config/system.toml")]
    pub config: PathBuf,
    /// Scenario of the chain run (default: the config's); its command source
    /// must be the master.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Internal: run as the echoing peer of this hop.
    #[arg(long, hide = true)]
    pub peer: Option<HopKind>,
    /// Internal: the peer's system prefix.
    #[arg(long, hide = true)]
    pub peer_prefix: Option<String>,
    /// Internal: the floor hop's shared-memory file.
    #[arg(long, hide = true)]
    pub peer_floor: Option<PathBuf>,
    /// Internal: the peer's time limit, s.
    #[arg(long, hide = true)]
    pub peer_limit_s: Option<f64>,
}

/// Seconds of the chain run discarded once every service runs.
const CHAIN_WARMUP_S: f64 = 1.0;

/// Runs the bench (or, with `--peer`, one hop's peer).
pub fn run(args: LatencyArgs) -> Result<()> {
    let cores = cores(&args.cores)?;
    if let Some(kind) = args.peer {
        let prefix = args
            .peer_prefix
            .clone()
            .ok_or_else(|| usage_error!("--peer needs --peer-prefix"))?;
        let ctx = SystemContext::new(prefix, ClockMode::Realtime);
        let floor = args.peer_floor.clone().unwrap_or_default();
        let limit = Duration::from_secs_f64(args.peer_limit_s.unwrap_or(120.0).clamp(1.0, 3600.0));
        return hops::run_peer(kind, &ctx, cores[1], !args.no_rt, &floor, limit);
    }
    if args.samples < 10 {
        return Err(usage_error!(
            "--samples: expected at least 10, got {}",
            args.samples
        ));
    }
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(usage_error!(
                "{name}: expected a positive number of seconds, got {v}"
            ))
        }
    };
    let chain_seconds = positive("--chain-seconds", args.chain_seconds)?;
    let hop_limit = positive("--hop-limit-s", args.hop_limit_s)?;
    if let Err(e) =
        reflex_runtime::logging::init_with("bench", None, reflex_runtime::logging::StderrLog::All)
    {
        eprintln!("warning: logging: {e}");
    }
    // Every process started from here on inherits the two cores.
    sched::restrict_to(cores).map_err(|e| usage_error!("{e:#}"))?;
    let rt = !args.no_rt;
    let prefix = format!("bench{}", std::process::id());
    let ctx = SystemContext::new(prefix.clone(), ClockMode::Realtime);
    let plan = HopPlan {
        cores,
        samples: args.samples,
        warmup: (args.samples / 10).clamp(100, 10_000),
        rt,
        limit: Duration::from_secs_f64(hop_limit),
    };
    let hop_runs = run_hops(&ctx, &plan);
    // The peers are gone: their iceoryx2 files can go, whatever happened.
    let _ = remove_system_files(&ctx);
    let hop_runs = hop_runs?;
    let chain_run = if args.no_chains {
        None
    } else {
        let chain_plan = ChainPlan {
            config: args.config.clone(),
            scenario: args.scenario.clone(),
            cores,
            seconds: chain_seconds,
            warmup_s: CHAIN_WARMUP_S,
            rt,
        };
        let bar = bar(1000, "chains (realtime)");
        let run = chains::measure(&chain_plan, &format!("{prefix}-sys"), &|f| {
            bar.set_position((f * 1000.0) as u64)
        });
        bar.finish_and_clear();
        Some(run.context("chains")?)
    };
    let report = Report::new(&args, cores, &plan, hop_runs, chain_run)?;
    print!("{}", report.text());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report.json)? + "\n")
            .with_context(|| format!("write {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        let series: Vec<plot::Series> = report
            .series
            .iter()
            .map(|(name, samples, figures)| plot::Series {
                name,
                samples,
                figures: *figures,
            })
            .collect();
        let subtitle = format!(
            "cores {},{} · {} · {} round trips per hop (one-way = half) · chains: {} s of realtime run",
            cores[0], cores[1], report.sched, args.samples, chain_seconds
        );
        plot::draw(path, &series, &subtitle)?;
    }
    Ok(())
}

fn cores(list: &[usize]) -> Result<[usize; 2]> {
    match list {
        [a, b] if a != b => Ok([*a, *b]),
        _ => Err(usage_error!(
            "--cores: expected two different cores, e.g. 0,1, got {list:?}"
        )),
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template("{msg:>18} [{bar:40}] {percent:>3}%") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}

fn run_hops(ctx: &SystemContext, plan: &HopPlan) -> Result<Vec<(HopKind, HopRun)>> {
    let mut out = Vec::new();
    for kind in HopKind::ALL {
        let bar = bar(plan.samples as u64, kind.key());
        let done = Arc::new(AtomicU64::new(0));
        let finished = Arc::new(AtomicBool::new(false));
        // The bar is redrawn from here, not from the measuring thread, so
        // that drawing never lands inside a timed round trip.
        let ticker = {
            let (bar, done, finished) = (bar.clone(), done.clone(), finished.clone());
            std::thread::spawn(move || {
                while !finished.load(Ordering::Relaxed) {
                    bar.set_position(done.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(100));
                }
            })
        };
        let run = hops::measure(kind, ctx, plan, &done);
        finished.store(true, Ordering::Relaxed);
        let _ = ticker.join();
        bar.finish_and_clear();
        let run = run?;
        if run.truncated {
            tracing::warn!(
                hop = kind.key(),
                samples = run.one_way_ns.len(),
                "the hop's time limit ended it early; its figures use the samples taken"
            );
        }
        out.push((kind, run));
    }
    Ok(out)
}

/// The figures of one run, as JSON and as text.
struct Report {
    json: Value,
    sched: String,
    series: Vec<(String, Samples, Figures)>,
}

impl Report {
    fn new(
        args: &LatencyArgs,
        cores: [usize; 2],
        plan: &HopPlan,
        hop_runs: Vec<(HopKind, HopRun)>,
        chain_run: Option<ChainRun>,
    ) -> Result<Self> {
        let mut granted: Vec<Granted> = Vec::new();
        let mut detail = Map::new();
        let mut named: Vec<(String, Samples, bool)> = Vec::new();
        for (kind, run) in hop_runs {
            granted.extend([run.measurer, run.peer]);
            detail.insert(
                kind.key().into(),
                json!({ "measurer": run.measurer.to_line(), "peer": run.peer.to_line() }),
            );
            named.push((
                kind.key().into(),
                Samples::new(run.one_way_ns),
                run.truncated,
            ));
        }
        let mut lost = None;
        if let Some(chain) = chain_run {
            let mut services = Map::new();
            for (name, (policy, locked)) in &chain.services {
                granted.push(Granted {
                    pinned: true,
                    fifo: policy.starts_with("SCHED_FIFO"),
                    locked: *locked,
                });
                services.insert(
                    name.clone(),
                    json!(format!(
                        "{policy}{}",
                        if *locked { ", mlockall" } else { "" }
                    )),
                );
            }
            detail.insert("services".into(), Value::Object(services));
            named.push((
                "chain_wrench_to_torque".into(),
                Samples::new(chain.wrench_to_torque),
                false,
            ));
            named.push((
                "chain_grip_to_joint_cmd".into(),
                Samples::new(chain.grip_to_joint_cmd),
                false,
            ));
            lost = Some(chain.lost);
        }
        let sched = sched::describe(plan.rt, &granted);
        let floor_p50 = named
            .iter()
            .find(|(n, _, _)| n == "floor_shm")
            .and_then(|(_, s, _)| s.quantile(0.5));
        let mut hops = Map::new();
        let mut series = Vec::new();
        for (name, samples, truncated) in named {
            let figures = samples.figures(floor_p50).with_context(|| {
                format!("{name}: no samples (nothing arrived; see the warnings above)")
            })?;
            let mut h = serde_json::to_value(figures)?;
            h["truncated"] = json!(truncated);
            hops.insert(name.clone(), h);
            series.push((name, samples, figures));
        }
        let get = |k: &str| series.iter().find(|(n, _, _)| n == k).map(|(_, _, f)| *f);
        let channel_vs_raw = match (get("reflex_channel"), get("iceoryx2_raw")) {
            (Some(c), Some(r)) => json!({
                "p50": stats::ratio(c.p50_ns, Some(r.p50_ns)),
                "p99": stats::ratio(c.p99_ns, Some(r.p99_ns)),
            }),
            _ => Value::Null,
        };
        let json = json!({
            "cores": cores,
            "samples": args.samples,
            "warmup_samples": plan.warmup,
            "machine": sched::machine(),
            "sched": sched,
            "sched_detail": detail,
            "chain_seconds": (!args.no_chains).then_some(args.chain_seconds),
            "chain_lost_samples": lost,
            "reflex_channel_to_iceoryx2_raw": channel_vs_raw,
            "hops": hops,
        });
        Ok(Self {
            json,
            sched,
            series,
        })
    }

    fn text(&self) -> String {
        let mut out = format!("latency (one-way), {}\n", self.sched);
        out.push_str(&format!(
            "  {:<24} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
            "hop", "p50", "p99", "p99.9", "max", "×floor"
        ));
        for (name, _, f) in &self.series {
            let ratio = f
                .ratio_to_floor_p50
                .map_or("-".to_string(), |r| format!("{r:.1}"));
            out.push_str(&format!(
                "  {:<24} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
                name,
                plot::fmt_ns(f.p50_ns as f64),
                plot::fmt_ns(f.p99_ns as f64),
                plot::fmt_ns(f.p999_ns as f64),
                plot::fmt_ns(f.max_ns as f64),
                ratio
            ));
        }
        if let Some(r) = self.json["reflex_channel_to_iceoryx2_raw"]["p50"].as_f64() {
            let p99 = self.json["reflex_channel_to_iceoryx2_raw"]["p99"]
                .as_f64()
                .unwrap_or(f64::NAN);
            out.push_str(&format!(
                "  reflex_channel / iceoryx2_raw: {r:.2} at p50, {p99:.2} at p99\n"
            ));
        }
        out
    }
}
