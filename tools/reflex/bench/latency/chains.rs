//! The two end-to-end chains through the real services: `reflex up
//! --realtime` under a prefix of its own, on a copy of the config with each
//! service pinned to one of the two cores, while a subscriber here reads the
//! chains' last samples and takes `stamp_ns − source_stamp_ns` of each.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use reflex_msgs::{Header, MasterTorque, SlaveState};
use reflex_runtime::config::{ClockMode, ServiceKind, SystemConfig};
use reflex_runtime::{Subscriber, SystemContext, SystemNode};
use reflex_supervisor::{Command as Control, StatusReport};

/// The services on the chains; the run is measured once all are running.
const CHAIN_SERVICES: [&str; 5] = [
    "sim",
    "jr3-reader",
    "master-rt",
    "force-reflection",
    "merlin-link",
];
/// Longest the system may take to become healthy (a debug build on a busy machine).
const STARTUP: Duration = Duration::from_secs(180);

/// How to run the chains.
#[derive(Debug, Clone)]
pub struct ChainPlan {
    /// The system config to copy (its directory goes along).
    pub config: PathBuf,
    /// The scenario (default: the config's); its command source must be the master.
    pub scenario: Option<PathBuf>,
    /// The two cores the services are spread over.
    pub cores: [usize; 2],
    /// Seconds of samples kept.
    pub seconds: f64,
    /// Seconds discarded after every service is running.
    pub warmup_s: f64,
    /// Services ask for SCHED_FIFO (`[system] sched_fifo`).
    pub rt: bool,
}

/// What the chains gave.
#[derive(Debug, Default)]
pub struct ChainRun {
    /// JR3 sample → master torque, ns.
    pub wrench_to_torque: Vec<u64>,
    /// Grip sample → joint command on the serial link, ns.
    pub grip_to_joint_cmd: Vec<u64>,
    /// Scheduling of every service process: policy and whether memory is locked.
    pub services: BTreeMap<String, (String, bool)>,
    /// Samples of the two channels this subscriber missed (seq gaps).
    pub lost: u64,
}

/// The core of each service. The sim publishes a tick's master I/O before
/// its JR3 sample: with the JR3 reader beside master-rt, master-rt always
/// ran first and force-reflection reflected the previous tick's wrench (one
/// tick added to the chain by placement alone). So the JR3 reader shares the
/// first core with the sim and force-reflection, where it runs (woken
/// first) before force-reflection; master-rt and merlin-link take the second.
fn core_of(builtin: &str, cores: [usize; 2]) -> usize {
    match builtin {
        "master-rt" | "merlin-link" => cores[1],
        _ => cores[0],
    }
}

/// Runs the system for `plan.warmup_s + plan.seconds`; `progress(f)` gets
/// the kept fraction done.
pub fn measure(plan: &ChainPlan, prefix: &str, progress: &dyn Fn(f64)) -> Result<ChainRun> {
    let system = TempSystem::create(plan, prefix)?;
    let cfg = SystemConfig::load(&system.config)
        .map_err(|e| anyhow!("the bench's copy of the config: {e}"))?;
    let ctx = SystemContext::from_config(&cfg, ClockMode::Realtime);
    let mut up = Supervisor::start(&system, plan)?;
    let result = (|| -> Result<ChainRun> {
        let status = up.wait_running(&cfg)?;
        let node = SystemNode::new(&ctx, "bench-chains")?;
        let mut torque = Subscriber::<MasterTorque>::new(&node)?;
        let mut state = Subscriber::<SlaveState>::new(&node)?;
        let mut run = ChainRun::default();
        let start = Instant::now();
        let keep_from = start + Duration::from_secs_f64(plan.warmup_s);
        let end = keep_from + Duration::from_secs_f64(plan.seconds);
        while Instant::now() < end {
            torque.wait(Duration::from_millis(5))?;
            let keep = Instant::now() >= keep_from;
            let take = |h: &Header, into: &mut Vec<u64>| {
                if keep && h.source_stamp_ns > 0 && h.stamp_ns >= h.source_stamp_ns {
                    into.push(h.stamp_ns - h.source_stamp_ns);
                }
            };
            torque.drain(|t| take(&t.header, &mut run.wrench_to_torque))?;
            state.drain(|s| take(&s.header, &mut run.grip_to_joint_cmd))?;
            if keep {
                let done = keep_from.elapsed().as_secs_f64() / plan.seconds;
                progress(done.min(1.0));
            }
            up.check_alive()?;
        }
        run.lost = torque.lost_samples() + state.lost_samples();
        for s in &status.services {
            if let Some(pid) = s.pid
                && let Some(sched) = super::sched::of_process(pid)
            {
                run.services.insert(s.name.clone(), sched);
            }
        }
        Ok(run)
    })();
    let stopped = up.stop(&cfg);
    // Every node of the system is gone now: its files can go.
    let _ = reflex_runtime::node::remove_system_files(&ctx);
    let run = result?;
    stopped?;
    Ok(run)
}

/// A copy of the config's directory under the temp dir, removed on drop.
struct TempSystem {
    dir: PathBuf,
    config: PathBuf,
}

impl TempSystem {
    fn create(plan: &ChainPlan, prefix: &str) -> Result<Self> {
        let original = SystemConfig::load(&plan.config).map_err(|e| anyhow!("{e}"))?;
        let scenario = plan
            .scenario
            .clone()
            .or_else(|| original.scenario.clone())
            .ok_or_else(|| {
                anyhow!(
                    "{}: no [system] scenario; pass --scenario (one with [command] source = \"master\")",
                    plan.config.display()
                )
            })?;
        let parsed = reflex_scenario::Scenario::load(&scenario).map_err(|e| anyhow!("{e}"))?;
        if parsed.command_source() != reflex_scenario::CommandSource::Master {
            bail!(
                "{}: command.source: the chains need the master as command source (\"master\"), \
                 so that master-rt and force-reflection run",
                scenario.display()
            );
        }
        let src_dir = plan
            .config
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let dir = std::env::temp_dir().join(format!("reflex-bench-{prefix}"));
        let system = Self {
            config: dir.join("config").join(
                plan.config
                    .file_name()
                    .ok_or_else(|| anyhow!("--config: not a file: {}", plan.config.display()))?,
            ),
            dir,
        };
        copy_dir(src_dir, &system.dir.join("config"))?;
        let text = std::fs::read_to_string(&plan.config)
            .with_context(|| format!("read {}", plan.config.display()))?;
        let mut doc: toml::Table = toml::from_str(&text)
            .with_context(|| format!("{}: not TOML", plan.config.display()))?;
        let sys = doc
            .get_mut("system")
            .and_then(|s| s.as_table_mut())
            .ok_or_else(|| anyhow!("{}: system: expected a table", plan.config.display()))?;
        sys.insert("prefix".into(), prefix.into());
        sys.insert("clock".into(), "realtime".into());
        sys.insert("sched_fifo".into(), plan.rt.into());
        let runs = system.dir.join("runs");
        sys.insert("run_dir".into(), runs.display().to_string().into());
        if let Some(scenario) = &plan.scenario {
            let abs = std::path::absolute(scenario)
                .with_context(|| format!("--scenario {}", scenario.display()))?;
            sys.insert("scenario".into(), abs.display().to_string().into());
        }
        let supervisor = doc
            .entry("supervisor")
            .or_insert_with(|| toml::Table::new().into());
        if let Some(t) = supervisor.as_table_mut() {
            t.insert("startup_timeout_s".into(), STARTUP.as_secs_f64().into());
        }
        if let Some(services) = doc.get_mut("services").and_then(|s| s.as_array_mut()) {
            for (raw, svc) in services.iter_mut().zip(&original.services) {
                let builtin = match &svc.kind {
                    ServiceKind::Builtin(b) => b.as_str(),
                    ServiceKind::External(_) => "",
                };
                if let Some(t) = raw.as_table_mut() {
                    t.insert("core".into(), (core_of(builtin, plan.cores) as i64).into());
                }
            }
        }
        std::fs::write(&system.config, toml::to_string(&doc)?)
            .with_context(|| format!("write {}", system.config.display()))?;
        Ok(system)
    }
}

impl Drop for TempSystem {
    fn drop(&mut self) {
        // A temp dir left behind is harmless; nothing to report.
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("create {}", to.display()))?;
    for entry in std::fs::read_dir(from).with_context(|| format!("read {}", from.display()))? {
        let entry = entry?;
        let path = entry.path();
        let target = to.join(entry.file_name());
        if path.is_dir() {
            copy_dir(&path, &target)?;
        } else {
            std::fs::copy(&path, &target)
                .with_context(|| format!("copy {} to {}", path.display(), target.display()))?;
        }
    }
    Ok(())
}

/// The `reflex up` child; stopped (SIGTERM, then SIGKILL) when dropped.
struct Supervisor {
    child: Option<Child>,
    log: PathBuf,
}

impl Supervisor {
    fn start(system: &TempSystem, plan: &ChainPlan) -> Result<Self> {
        let log = system.dir.join("up.stderr");
        let stderr =
            std::fs::File::create(&log).with_context(|| format!("create {}", log.display()))?;
        let exe = std::env::current_exe().context("find the reflex executable")?;
        // A safety net: the run ends by itself even if this process dies.
        let duration = plan.warmup_s + plan.seconds + STARTUP.as_secs_f64() + 60.0;
        let child = Command::new(exe)
            .arg("up")
            .arg("--config")
            .arg(&system.config)
            .args(["--realtime", "--no-record", "--duration"])
            .arg(format!("{duration}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .context("start `reflex up --realtime`")?;
        Ok(Self {
            child: Some(child),
            log,
        })
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(8)..].join("\n")
    }

    /// An error when the supervisor has ended.
    fn check_alive(&mut self) -> Result<()> {
        if let Some(child) = self.child.as_mut()
            && let Some(status) = child.try_wait()?
        {
            self.child = None;
            bail!(
                "`reflex up --realtime` ended early ({status}); its last lines:\n{}",
                self.log_tail()
            );
        }
        Ok(())
    }

    /// Polls the status until every chain service runs.
    fn wait_running(&mut self, cfg: &SystemConfig) -> Result<StatusReport> {
        let deadline = Instant::now() + STARTUP;
        loop {
            self.check_alive()?;
            if let Ok((true, text)) =
                reflex_supervisor::control::request(cfg, &Control::Status, Duration::from_secs(2))
                && let Ok(report) = serde_json::from_str::<StatusReport>(&text)
            {
                let running = |name: &str| {
                    report
                        .services
                        .iter()
                        .any(|s| s.name == name && s.state == "running")
                };
                if CHAIN_SERVICES.iter().all(|s| running(s)) {
                    return Ok(report);
                }
            }
            if Instant::now() > deadline {
                bail!(
                    "the chain services were not all running within {} s; the supervisor's last lines:\n{}",
                    STARTUP.as_secs(),
                    self.log_tail()
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// `reflex down`, then waits for the supervisor to end.
    fn stop(&mut self, cfg: &SystemConfig) -> Result<()> {
        let Some(child) = self.child.as_mut() else {
            return Ok(());
        };
        // If the request fails the supervisor gets SIGTERM below instead.
        let _ = reflex_supervisor::control::request(cfg, &Control::Down, Duration::from_secs(10));
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if child.try_wait()?.is_some() {
                self.child = None;
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.terminate();
        bail!("`reflex up` did not stop within 30 s of `down`; terminated")
    }

    fn terminate(&mut self) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        // SAFETY: kill(2) on our own child, not yet reaped.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.terminate();
    }
}
