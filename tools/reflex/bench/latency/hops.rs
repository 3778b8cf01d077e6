//! The ping-pong hops: a peer process (this executable, `--peer KIND`) on
//! the second core echoes every number; a thread of this process on the
//! first core times each round trip. One-way = half of it.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use reflex_runtime::SystemContext;
use reflex_runtime::clock::monotonic_ns;

use super::sched::{self, Granted};
use super::transport::{self, FloorFile, HopKind, Role, STOP};

/// How long the measurer waits for the first pong (the peer connecting).
const CONNECT: Duration = Duration::from_secs(20);
/// How long one later pong may take before that round trip is given up
/// (not counted; the next ping goes out).
const GIVE_UP: Duration = Duration::from_millis(200);

/// What to measure and how.
#[derive(Debug, Clone)]
pub struct HopPlan {
    /// The two cores: the measurer on the first, the peer on the second.
    pub cores: [usize; 2],
    /// Round trips kept (after the warm-up).
    pub samples: usize,
    /// Round trips discarded first.
    pub warmup: usize,
    /// Ask for SCHED_FIFO and mlockall.
    pub rt: bool,
    /// Longest one hop may take; what was measured by then is kept.
    pub limit: Duration,
}

/// One hop's result.
#[derive(Debug)]
pub struct HopRun {
    /// One-way latencies, ns (half of each round trip).
    pub one_way_ns: Vec<u64>,
    /// What the measuring thread got.
    pub measurer: Granted,
    /// What the peer process got.
    pub peer: Granted,
    /// True when the time limit ended the hop before every sample was taken.
    pub truncated: bool,
}

/// Runs one hop: starts its peer, measures on `plan.cores[0]`, stops the
/// peer. `done` counts the kept samples as they are taken (progress bar).
pub fn measure(
    kind: HopKind,
    ctx: &SystemContext,
    plan: &HopPlan,
    done: &Arc<AtomicU64>,
) -> Result<HopRun> {
    let floor = match kind {
        HopKind::Floor => Some(FloorFile::create(&ctx.prefix)?),
        _ => None,
    };
    let floor_path = floor
        .as_ref()
        .map(|f| f.path().to_path_buf())
        .unwrap_or_default();
    let mut peer = Peer::spawn(kind, ctx, plan, &floor_path)?;
    let peer_granted = peer.ready()?;
    let thread_ctx = ctx.clone();
    let thread_plan = plan.clone();
    let counter = Arc::clone(done);
    let measured = std::thread::Builder::new()
        .name(format!("bench-{}", kind.arg()))
        .spawn(move || {
            let granted = sched::enter(thread_plan.cores[0], thread_plan.rt);
            let mut t = transport::open(kind, Role::Measurer, &thread_ctx, &floor_path)?;
            let (one_way_ns, truncated) = ping_pong(t.as_mut(), &thread_plan, &counter)?;
            // The peer may have gone already; its exit is checked below.
            let _ = t.send(STOP);
            Ok::<_, anyhow::Error>((one_way_ns, truncated, granted))
        })
        .context("start the measuring thread")?;
    let result = measured
        .join()
        .map_err(|_| anyhow!("{}: the measuring thread panicked", kind.key()))?;
    let peer_result = peer.finish();
    let (one_way_ns, truncated, measurer) = result.with_context(|| kind.key())?;
    peer_result.with_context(|| format!("{}: peer", kind.key()))?;
    drop(floor);
    Ok(HopRun {
        one_way_ns,
        measurer,
        peer: peer_granted,
        truncated,
    })
}

/// The measuring loop: warm-up, then `plan.samples` timed round trips.
fn ping_pong(
    t: &mut dyn transport::Transport,
    plan: &HopPlan,
    done: &AtomicU64,
) -> Result<(Vec<u64>, bool)> {
    // The first pong proves the peer is connected: ping until it comes.
    let connect_by = Instant::now() + CONNECT;
    let mut seq = 1;
    loop {
        t.send(seq)?;
        if t.recv(Instant::now() + Duration::from_millis(10))? == Some(seq) {
            break;
        }
        if Instant::now() > connect_by {
            bail!("no answer from the peer within {} s", CONNECT.as_secs());
        }
    }
    let total = plan.warmup + plan.samples;
    let mut out = Vec::with_capacity(plan.samples);
    let end_by = Instant::now() + plan.limit;
    let mut truncated = false;
    for i in 0..total {
        seq += 1;
        let t0 = monotonic_ns();
        t.send(seq)?;
        let answered = loop {
            match t.recv(Instant::now() + GIVE_UP)? {
                Some(s) if s == seq => break true,
                // An echo of an older ping (one given up on): keep waiting.
                Some(_) => continue,
                None => break false,
            }
        };
        let t1 = monotonic_ns();
        if answered && i >= plan.warmup {
            out.push((t1 - t0) / 2);
            done.fetch_add(1, Ordering::Relaxed);
        }
        if Instant::now() > end_by {
            truncated = out.len() < plan.samples;
            break;
        }
    }
    Ok((out, truncated))
}

/// The echoing process of one hop.
struct Peer {
    child: Child,
    stdout: BufReader<std::process::ChildStdout>,
    kind: HopKind,
}

impl Peer {
    fn spawn(kind: HopKind, ctx: &SystemContext, plan: &HopPlan, floor: &Path) -> Result<Self> {
        let exe = std::env::current_exe().context("find the reflex executable")?;
        let mut cmd = Command::new(exe);
        cmd.args(["bench", "latency", "--peer", kind.arg(), "--peer-prefix"])
            .arg(&ctx.prefix)
            .arg("--cores")
            .arg(format!("{},{}", plan.cores[0], plan.cores[1]))
            .arg("--peer-limit-s")
            .arg(format!(
                "{}",
                plan.limit.as_secs_f64() + CONNECT.as_secs_f64()
            ))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if !plan.rt {
            cmd.arg("--no-rt");
        }
        if kind == HopKind::Floor {
            cmd.arg("--peer-floor").arg(floor);
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("{}: start the peer", kind.key()))?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| anyhow!("{}: the peer has no stdout", kind.key()))?;
        Ok(Self {
            child,
            stdout: BufReader::new(stdout),
            kind,
        })
    }

    /// Waits for the peer's ready line: what it was granted.
    fn ready(&mut self) -> Result<Granted> {
        let mut line = String::new();
        self.stdout
            .read_line(&mut line)
            .with_context(|| format!("{}: read the peer's ready line", self.kind.key()))?;
        match line
            .trim()
            .strip_prefix("ready ")
            .and_then(Granted::from_line)
        {
            Some(g) => Ok(g),
            None => {
                let status = self.child.wait().ok();
                bail!(
                    "{}: the peer did not start (exit {status:?}, said {:?})",
                    self.kind.key(),
                    line.trim()
                )
            }
        }
    }

    /// Waits for the peer to end (it got STOP); killed after 10 s.
    fn finish(mut self) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait()? {
                if status.success() {
                    return Ok(());
                }
                bail!("exited with {status}");
            }
            if Instant::now() > deadline {
                // Ours, unreaped: kill by its own id.
                let _ = self.child.kill();
                let _ = self.child.wait();
                bail!("did not stop within 10 s; killed");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// `reflex bench latency --peer KIND`: the echo end of one hop, on the
/// second core; prints `ready …` once it listens, ends on STOP or `limit`.
pub fn run_peer(
    kind: HopKind,
    ctx: &SystemContext,
    core: usize,
    rt: bool,
    floor: &Path,
    limit: Duration,
) -> Result<()> {
    // The measuring process starts us; a peer left behind must not spin.
    // SAFETY: prctl with an integer argument; affects only this process.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) };
    let granted = sched::enter(core, rt);
    let mut t = transport::open(kind, Role::Echo, ctx, floor)?;
    {
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        writeln!(out, "ready {}", granted.to_line())?;
        out.flush()?;
    }
    let end_by = Instant::now() + limit;
    while Instant::now() < end_by {
        match t.recv(end_by.min(Instant::now() + Duration::from_millis(100)))? {
            Some(STOP) => return Ok(()),
            Some(seq) => t.send(seq)?,
            None => {}
        }
    }
    bail!("{}: no STOP within {} s", kind.key(), limit.as_secs_f64())
}
