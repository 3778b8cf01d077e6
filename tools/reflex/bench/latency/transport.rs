//! The four ping-pong transports, one sequence number per message: each side
//! sends on one path and receives on the other. The measuring side and the
//! echoing peer (another process) open the same transport with the roles
//! swapped.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher as RawPublisher;
use iceoryx2::port::subscriber::Subscriber as RawSubscriber;
use iceoryx2::prelude::{NodeBuilder, ServiceName, SignalHandlingMode};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use reflex_msgs::{Sample, Wrench};
use reflex_runtime::node::Ipc;
use reflex_runtime::{Publisher, Subscriber, SystemContext, SystemNode};

/// The sequence number that ends a peer.
pub const STOP: u64 = u64::MAX;

/// Which hop a transport measures (also the peer's `--peer` value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HopKind {
    /// Two atomics on one cache line of a shared mapping, busy-polled.
    Floor,
    /// Plain iceoryx2 publish/subscribe on reflex's service type.
    Iceoryx2Raw,
    /// reflex's typed Publisher/Subscriber, receiver busy-polling `try_recv`.
    ReflexChannel,
    /// reflex's typed channel, receiver sleeping in `Subscriber::wait`.
    ReflexEvent,
}

impl HopKind {
    /// Every hop, in the order measured (the floor first: the others' ratios need it).
    pub const ALL: [HopKind; 4] = [
        HopKind::Floor,
        HopKind::Iceoryx2Raw,
        HopKind::ReflexChannel,
        HopKind::ReflexEvent,
    ];

    /// The hop's key in the JSON.
    pub fn key(self) -> &'static str {
        match self {
            HopKind::Floor => "floor_shm",
            HopKind::Iceoryx2Raw => "iceoryx2_raw",
            HopKind::ReflexChannel => "reflex_channel",
            HopKind::ReflexEvent => "reflex_event",
        }
    }

    /// The `--peer` value of this hop.
    pub fn arg(self) -> &'static str {
        match self {
            HopKind::Floor => "floor",
            HopKind::Iceoryx2Raw => "iceoryx2-raw",
            HopKind::ReflexChannel => "reflex-channel",
            HopKind::ReflexEvent => "reflex-event",
        }
    }
}

/// Which end of the ping-pong a process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Sends pings, times the pongs.
    Measurer,
    /// Answers every ping with a pong of the same number.
    Echo,
}

/// One end of a hop.
pub trait Transport {
    /// Sends `seq` on this end's outgoing path.
    fn send(&mut self, seq: u64) -> Result<()>;
    /// The next number on the incoming path, waiting at most until `deadline`.
    fn recv(&mut self, deadline: Instant) -> Result<Option<u64>>;
}

/// A busy-poll wait that cannot hog a core: it spins for 50 µs, then sleeps
/// a microsecond between polls (not a yield: under SCHED_FIFO a yield lets
/// no ordinary process run), and polls only every 200 µs once nothing has
/// come for a millisecond (set-up, end).
struct Backoff {
    start: Instant,
    polls: u32,
}

impl Backoff {
    const SPIN: Duration = Duration::from_micros(50);
    const IDLE: Duration = Duration::from_millis(1);

    fn new() -> Self {
        Self {
            start: Instant::now(),
            polls: 0,
        }
    }

    /// False once `deadline` has passed.
    fn pause(&mut self, deadline: Instant) -> bool {
        self.polls = self.polls.wrapping_add(1);
        // Reading the clock costs about as much as a poll: every 64th.
        if !self.polls.is_multiple_of(64) {
            std::hint::spin_loop();
            return true;
        }
        let now = Instant::now();
        if now >= deadline {
            return false;
        }
        let waited = now - self.start;
        if waited < Self::SPIN {
            std::hint::spin_loop();
        } else if waited < Self::IDLE {
            std::thread::sleep(Duration::from_micros(1));
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
        true
    }
}

/// Opens `kind`'s transport as `role` in the system of `ctx` (the floor's
/// mapping is the file `floor`).
pub fn open(
    kind: HopKind,
    role: Role,
    ctx: &SystemContext,
    floor: &Path,
) -> Result<Box<dyn Transport>> {
    let (tx, rx) = match role {
        Role::Measurer => ("ping", "pong"),
        Role::Echo => ("pong", "ping"),
    };
    let name = |path: &str| format!("bench/{}/{path}", kind.arg());
    Ok(match kind {
        HopKind::Floor => Box::new(Floor::open(floor, role)?),
        HopKind::Iceoryx2Raw => Box::new(Raw::open(ctx, role, &name(tx), &name(rx))?),
        HopKind::ReflexChannel | HopKind::ReflexEvent => {
            let node = SystemNode::new(ctx, &format!("bench-{}", role_name(role)))?;
            Box::new(Channel {
                tx: Publisher::on(&node, &name(tx))?,
                rx: Subscriber::on(&node, &name(rx))?,
                event: kind == HopKind::ReflexEvent,
                _node: node,
            })
        }
    })
}

fn role_name(role: Role) -> &'static str {
    match role {
        Role::Measurer => "measure",
        Role::Echo => "echo",
    }
}

/// The floor's cache line: the ping and the pong counter.
#[repr(C, align(64))]
struct Line {
    ping: AtomicU64,
    pong: AtomicU64,
}

/// The shared-memory floor: `Line` at the start of a mapped `/dev/shm` file.
struct Floor {
    map: memmap2::MmapMut,
    role: Role,
    last: u64,
    _file: File,
}

/// A `/dev/shm` file of the floor hop, removed on drop (the measurer's).
pub struct FloorFile {
    path: PathBuf,
}

impl FloorFile {
    /// Creates `/dev/shm/reflex-bench-<prefix>-floor`, one page of zeros.
    pub fn create(prefix: &str) -> Result<Self> {
        let path = PathBuf::from(format!("/dev/shm/reflex-bench-{prefix}-floor"));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            // Like iceoryx2's segments: its owner's only.
            .mode(0o600)
            .open(&path)
            .with_context(|| format!("create {}", path.display()))?;
        file.set_len(4096)
            .with_context(|| format!("size {}", path.display()))?;
        Ok(Self { path })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FloorFile {
    fn drop(&mut self) {
        // Gone already is fine; anything else leaves a file the next run
        // refuses to overwrite, with its path in that error.
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Floor {
    fn open(path: &Path, role: Role) -> Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .with_context(|| format!("open {}", path.display()))?;
        // SAFETY: the file is ours (created by the measuring process for this
        // hop); both processes only touch it through the atomics of `Line`.
        let map = unsafe { memmap2::MmapMut::map_mut(&file) }
            .with_context(|| format!("map {}", path.display()))?;
        if map.len() < std::mem::size_of::<Line>() {
            return Err(anyhow!("{}: smaller than one cache line", path.display()));
        }
        Ok(Self {
            map,
            role,
            last: 0,
            _file: file,
        })
    }

    fn line(&self) -> &Line {
        // SAFETY: the mapping is page-aligned (so 64-byte aligned), at least
        // `size_of::<Line>()` long (checked in `open`), and `Line` is two
        // atomics, valid for any bit pattern, shared only atomically.
        unsafe { &*(self.map.as_ptr() as *const Line) }
    }

    fn paths(&self) -> (&AtomicU64, &AtomicU64) {
        let line = self.line();
        match self.role {
            Role::Measurer => (&line.ping, &line.pong),
            Role::Echo => (&line.pong, &line.ping),
        }
    }
}

impl Transport for Floor {
    fn send(&mut self, seq: u64) -> Result<()> {
        self.paths().0.store(seq, Ordering::Release);
        Ok(())
    }

    fn recv(&mut self, deadline: Instant) -> Result<Option<u64>> {
        let mut backoff = Backoff::new();
        loop {
            let v = self.paths().1.load(Ordering::Acquire);
            if v != self.last {
                self.last = v;
                return Ok(Some(v));
            }
            if !backoff.pause(deadline) {
                return Ok(None);
            }
        }
    }
}

/// Raw iceoryx2: a node and two publish-subscribe services of `Wrench`,
/// with the registry's QoS for it and no reflex code on the path.
struct Raw {
    tx: RawPublisher<Ipc, Wrench, ()>,
    rx: RawSubscriber<Ipc, Wrench, ()>,
    _services: [PortFactory<Ipc, Wrench, ()>; 2],
    _node: Node<Ipc>,
}

impl Raw {
    fn open(ctx: &SystemContext, role: Role, tx: &str, rx: &str) -> Result<Self> {
        let config = ctx.iceoryx2_config()?;
        reflex_runtime::access::prepare(&config, &ctx.prefix)?;
        let node = NodeBuilder::new()
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .with_context(|| format!("iceoryx2 node ({})", role_name(role)))?;
        let qos = Wrench::KIND.spec().qos;
        let service = |name: &str| -> Result<PortFactory<Ipc, Wrench, ()>> {
            let service_name =
                ServiceName::new(name).with_context(|| format!("service name {name}"))?;
            node.service_builder(&service_name)
                .publish_subscribe::<Wrench>()
                .history_size(qos.history)
                .subscriber_max_buffer_size(qos.subscriber_buffer)
                .enable_safe_overflow(true)
                .open_or_create()
                .with_context(|| format!("iceoryx2 service {name}"))
        };
        let tx_service = service(tx)?;
        let rx_service = service(rx)?;
        let publisher = tx_service
            .publisher_builder()
            .create()
            .with_context(|| format!("iceoryx2 publisher {tx}"))?;
        let subscriber = rx_service
            .subscriber_builder()
            .create()
            .with_context(|| format!("iceoryx2 subscriber {rx}"))?;
        Ok(Self {
            tx: publisher,
            rx: subscriber,
            _services: [tx_service, rx_service],
            _node: node,
        })
    }
}

impl Transport for Raw {
    fn send(&mut self, seq: u64) -> Result<()> {
        let sample = self.tx.loan_uninit().context("iceoryx2 loan")?;
        let mut w = Wrench::default();
        w.header.seq = seq;
        sample.write_payload(w).send().context("iceoryx2 send")?;
        Ok(())
    }

    fn recv(&mut self, deadline: Instant) -> Result<Option<u64>> {
        let mut backoff = Backoff::new();
        loop {
            let got = self.rx.receive().context("iceoryx2 receive")?;
            if let Some(sample) = got {
                return Ok(Some(sample.payload().header.seq));
            }
            if !backoff.pause(deadline) {
                return Ok(None);
            }
        }
    }
}

/// reflex's typed channel; the number travels as the wrench's `tick` (the
/// publisher owns `seq`).
struct Channel {
    tx: Publisher<Wrench>,
    rx: Subscriber<Wrench>,
    event: bool,
    _node: SystemNode,
}

impl Transport for Channel {
    fn send(&mut self, seq: u64) -> Result<()> {
        let stamp = reflex_runtime::Stamp {
            tick: seq,
            stamp_ns: seq,
            source_stamp_ns: seq,
        };
        self.tx.publish(stamp, |w| w.crf.force[2] = 1.0)?;
        Ok(())
    }

    fn recv(&mut self, deadline: Instant) -> Result<Option<u64>> {
        let mut backoff = Backoff::new();
        loop {
            if let Some(w) = self.rx.try_recv()? {
                return Ok(Some(w.header.tick));
            }
            if self.event {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    return Ok(None);
                }
                // Sliced, so that a peer that is gone ends the wait in time.
                self.rx.wait(left.min(Duration::from_millis(10)))?;
            } else if !backoff.pause(deadline) {
                return Ok(None);
            }
        }
    }
}
