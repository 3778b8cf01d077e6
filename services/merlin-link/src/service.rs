//! The process shell: [`LinkCore`] under the harness, owning the Merlin
//! serial port, publishing `slave/<slave>/state` every link cycle.
//!
//! - **lockstep** (link contract, docs/architecture.md §4): triggered by `sim/truth`; on link
//!   ticks only (k % n == 0, n = system rate / link rate), once the command
//!   and the wrench of tick k are in, it reads from the port until its total
//!   since opening reaches `truth(k).servo_tx_bytes` (0.5 s wall guard),
//!   runs one cycle at simulated time k × tick period, writes its bytes and
//!   then publishes the state of tick k with the running `host_tx_bytes`.
//! - **realtime**: a periodic source at its rate; each cycle reads what the
//!   port holds (non-blocking), inputs as latest values, ages from stamps.
//!
//! A read/write error or hang-up latches a link fault at once; the port is
//! tried again every `IDLE_PERIOD_MS` after that until it opens (failed
//! attempts logged once per second at most), and the fault can be reset
//! once the servo answers on it. Faults go to the supervisor
//! through `cx.report_fault`. Nothing is allocated per cycle.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use nalgebra::{Quaternion, Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveInputs};
use reflex_msgs::{ReasonText, SimTruth, SlaveState, TeleopCommand, TeleopMode, Wrench};
use reflex_runtime::config::Invocation;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::{ClockMode, Publisher, Subscriber, SystemNode};

use crate::fault::LinkFault;
use crate::link_core::{LinkCore, LinkOutputs};
use crate::port::{MerlinPort, SerialMerlinPort, device_path, wait_for_path};
use crate::setup::{LinkArgs, LinkFiles, LinkSetup, load};

/// Longest the lockstep read waits for the bytes the sim says it wrote.
const READ_GUARD: Duration = Duration::from_millis(500);
/// One blocking slice of that wait.
const READ_SLICE: Duration = Duration::from_millis(1);
/// How long start-up waits for the sim's pseudo-terminal link.
const DEVICE_WAIT: Duration = Duration::from_secs(5);
/// Reopen attempts after a port failure, ns apart.
const REOPEN_NS: u64 = reflex_merlin_proto::IDLE_PERIOD_MS as u64 * 1_000_000;
/// Failed reopen attempts are logged at most this often, ns.
const REOPEN_LOG_NS: u64 = 1_000_000_000;

/// Attempts to reopen the port since it failed.
#[derive(Debug, Default)]
struct Reopen {
    failed: u64,
    /// The next failed attempt is logged at or after this time.
    log_at_ns: Option<u64>,
}
/// An input with no sample yet counts as this old (finite: the controller
/// treats non-finite ages as a fault), s.
const NEVER_AGE_S: f64 = 1.0e9;
/// Per-cycle receive buffer (about 100 cycles of servo bytes).
const RX_BYTES: usize = 4096;

/// Opens the port at a path and baud (a seam for tests).
pub type PortOpener = fn(&std::path::Path, u32) -> std::io::Result<Box<dyn MerlinPort>>;

fn open_serial(path: &std::path::Path, baud: u32) -> std::io::Result<Box<dyn MerlinPort>> {
    Ok(Box::new(SerialMerlinPort::open(path, baud)?))
}

/// The merlin-link service.
pub struct MerlinLinkService {
    core: LinkCore,
    out: LinkOutputs,
    port: Option<Box<dyn MerlinPort>>,
    path: PathBuf,
    baud: u32,
    opener: PortOpener,
    next_reopen_ns: u64,
    reopen: Reopen,
    rx: [u8; RX_BYTES],
    /// Bytes read / written since the port was opened.
    rx_total: u64,
    tx_total: u64,
    /// Lockstep, after a reopen: take the sim's count as ours on the next
    /// read (the sim counts since it started, the port since it opened).
    rebase_rx: bool,
    clock: ClockMode,
    truth: Option<Subscriber<SimTruth>>,
    command: Subscriber<TeleopCommand>,
    wrench: Subscriber<Wrench>,
    state: Publisher<SlaveState>,
    ticks_per_step: u64,
    tick_period_ns: u64,
    guard_warned_at: Option<Instant>,
}

impl MerlinLinkService {
    /// Ports on `node`; `port` already open (or `None`: opened on the first
    /// cycle through `opener`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        node: &SystemNode,
        core: LinkCore,
        port: Option<Box<dyn MerlinPort>>,
        path: PathBuf,
        baud: u32,
        opener: PortOpener,
        rate_hz: f64,
    ) -> Result<Self, ServiceError> {
        let context = node.context();
        let ticks_per_step = reflex_runtime::clock::ticks_per_step(context.tick_rate_hz, rate_hz);
        let clock = node.clock();
        Ok(Self {
            core,
            out: LinkOutputs::default(),
            port,
            path,
            baud,
            opener,
            next_reopen_ns: 0,
            reopen: Reopen::default(),
            rx: [0; RX_BYTES],
            rx_total: 0,
            tx_total: 0,
            rebase_rx: false,
            clock,
            truth: match clock {
                ClockMode::Lockstep => Some(Subscriber::new(node)?),
                ClockMode::Realtime => None,
            },
            command: Subscriber::new(node)?,
            wrench: Subscriber::new(node)?,
            state: Publisher::new(node)?,
            ticks_per_step,
            tick_period_ns: context.tick_period_ns(),
            guard_warned_at: None,
        })
    }

    /// The pure per-cycle core (protocol + controller), for inspection.
    pub fn core(&self) -> &LinkCore {
        &self.core
    }

    fn port_failed(&mut self, now_ns: u64, e: &std::io::Error) {
        tracing::error!(port = %self.path.display(), error = %e, "Merlin serial port failed");
        self.port = None;
        self.core.host_mut().port_failed(e.kind());
        self.next_reopen_ns = now_ns.saturating_add(REOPEN_NS);
    }

    /// Opens the port when it is not, at most once per [`REOPEN_NS`]: a
    /// device that went away (the sim's `close_port`, an unplugged adapter)
    /// is taken back as soon as it is there again. Failed attempts are
    /// logged at most once per [`REOPEN_LOG_NS`], with their count.
    fn ensure_open(&mut self, now_ns: u64) {
        if self.port.is_some() || now_ns < self.next_reopen_ns {
            return;
        }
        self.next_reopen_ns = now_ns.saturating_add(REOPEN_NS);
        match (self.opener)(&self.path, self.baud) {
            Ok(p) => {
                tracing::info!(
                    port = %self.path.display(),
                    baud = self.baud,
                    failed_attempts = self.reopen.failed,
                    "Merlin serial port open"
                );
                self.port = Some(p);
                self.rx_total = 0;
                self.tx_total = 0;
                self.rebase_rx = true;
                self.reopen = Reopen::default();
                self.core.host_mut().port_reopened();
            }
            Err(e) => {
                self.reopen.failed += 1;
                if self.reopen.log_at_ns.is_none_or(|t| now_ns >= t) {
                    self.reopen.log_at_ns = Some(now_ns.saturating_add(REOPEN_LOG_NS));
                    tracing::warn!(
                        port = %self.path.display(),
                        attempts = self.reopen.failed,
                        every_ms = REOPEN_NS / 1_000_000,
                        error = %e,
                        "Merlin serial port not reopened yet; trying again"
                    );
                }
            }
        }
    }

    /// Reads what is there; in lockstep until `target` bytes in total.
    fn read(&mut self, now_ns: u64, target: Option<u64>) -> usize {
        let mut len = 0;
        let start = Instant::now();
        loop {
            let Some(port) = self.port.as_mut() else {
                return len;
            };
            match port.read_available(&mut self.rx[len..]) {
                Ok(n) => {
                    len += n;
                    self.rx_total += n as u64;
                }
                Err(e) => {
                    self.port_failed(now_ns, &e);
                    return len;
                }
            }
            let Some(target) = target else {
                return len;
            };
            if target < self.rx_total || std::mem::take(&mut self.rebase_rx) {
                // The sim restarted (its count began again), or the port was
                // reopened: take its count as ours from here on.
                self.rx_total = target;
            }
            if self.rx_total >= target || len == self.rx.len() {
                return len;
            }
            if start.elapsed() >= READ_GUARD {
                if self
                    .guard_warned_at
                    .is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
                {
                    tracing::warn!(
                        read = self.rx_total,
                        expected = target,
                        "Merlin link: the sim's bytes did not arrive within 0.5 s (peer restarted?)"
                    );
                    self.guard_warned_at = Some(Instant::now());
                }
                self.rx_total = target;
                return len;
            }
            if let Err(e) = port.wait_readable(READ_SLICE) {
                self.port_failed(now_ns, &e);
                return len;
            }
        }
    }

    fn inputs(&mut self, now_ns: u64, system_fault: bool) -> Result<SlaveInputs, ServiceError> {
        let command = self.command.latest()?.copied();
        let wrench = self.wrench.latest()?.copied();
        Ok(slave_inputs(
            command.as_ref(),
            wrench.as_ref(),
            now_ns,
            self.clock,
            self.tick_period_ns,
            system_fault,
        ))
    }

    fn cycle(
        &mut self,
        cx: &mut StepContext,
        now_ns: u64,
        target: Option<u64>,
    ) -> Result<(), ServiceError> {
        self.ensure_open(now_ns);
        let len = self.read(now_ns, target);
        let inputs = self.inputs(now_ns, cx.system_fault())?;
        self.core
            .step(now_ns, &self.rx[..len], &inputs, &mut self.out);
        let tx = self.out.tx_bytes();
        if !tx.is_empty()
            && let Some(port) = self.port.as_mut()
        {
            match port.write_all_bytes(tx) {
                Ok(()) => self.tx_total += tx.len() as u64,
                Err(e) => self.port_failed(now_ns, &e),
            }
        }
        let fresh = self
            .out
            .fault
            .or_else(|| self.core.host_mut().take_fresh_fault());
        // A latched link fault is a lasting condition while nothing answers
        // on the port (closed, never reopened): reported every cycle, so the
        // supervisor refuses a reset until the servo is heard again. A servo
        // that reported a fault keeps sending heartbeats: its fault is
        // cleared by the reset.
        let host = self.core.host_mut();
        let lasting = host.fault().filter(|_| host.servo_silent(now_ns));
        if let Some(f) = fresh.or(lasting) {
            report(cx, &f);
        }
        let host_tx_bytes = self.tx_total;
        let state = &self.out.state;
        // The joint command just written derives from the operator's command:
        // its source stamp (the grip sample's) is the state's, for the grip →
        // joint command latency; before any command, the cycle's own.
        let mut stamp = cx.stamp();
        if let Some(c) = self.command.last() {
            stamp.source_stamp_ns = c.header.source_stamp_ns;
        }
        self.state.publish(stamp, |s| {
            let header = s.header;
            *s = *state;
            s.header = header;
            s.host_tx_bytes = host_tx_bytes;
        })?;
        Ok(())
    }
}

/// The controller's inputs of one link cycle at `now_ns` from the latest
/// command and wrench: ages in ticks × tick period in lockstep (bit-identical
/// runs), from the stamps in realtime; a missing input, or a wrench flagged
/// with any of `WrenchStatus::FAULTS`, counts as very old.
pub fn slave_inputs(
    command: Option<&TeleopCommand>,
    wrench: Option<&Wrench>,
    now_ns: u64,
    clock: ClockMode,
    tick_period_ns: u64,
    system_fault: bool,
) -> SlaveInputs {
    let lockstep = clock == ClockMode::Lockstep;
    let tick_s = tick_period_ns as f64 * 1e-9;
    let now_tick = now_ns / tick_period_ns.max(1);
    let age = |tick: u64, stamp_ns: u64| {
        if lockstep {
            now_tick.saturating_sub(tick) as f64 * tick_s
        } else {
            now_ns.saturating_sub(stamp_ns) as f64 * 1e-9
        }
    };
    let mut inputs = SlaveInputs {
        q: Vector6::zeros(),
        command: OperatorCommand::Rate(Vector6::zeros()),
        deadman: false,
        command_valid: false,
        command_age_s: NEVER_AGE_S,
        wrench: Vector6::zeros(),
        wrench_age_s: NEVER_AGE_S,
        system_fault,
    };
    if let Some(c) = command {
        let (cmd, known) = operator_command(c);
        inputs.command = cmd;
        inputs.deadman = c.deadman;
        inputs.command_valid = c.valid && known;
        inputs.command_age_s = age(c.header.tick, c.header.stamp_ns);
    }
    // A wrench the reader flagged untrustworthy (saturated, stale, sensor
    // error) is no wrench: the controller holds as for a missing one, at
    // once, instead of acting on it until the system fault arrives.
    if let Some(w) = wrench.filter(|w| !w.status_flags().is_fault()) {
        inputs.wrench = Vector6::from(w.crf.to_array());
        inputs.wrench_age_s = age(w.header.tick, w.header.stamp_ns);
    }
    inputs
}

/// The link core as `reflex service merlin-link` builds it for `inv`: its
/// files (from the service's own arguments), the scenario's overrides, the
/// engage thresholds of the system config, at the service's rate.
pub fn load_core(inv: &Invocation) -> anyhow::Result<(LinkFiles, LinkSetup, HarnessOptions)> {
    let args = LinkArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let files = args.files(&config.path, &config.instances.slave);
    let mut setup = load(&files, inv.scenario.as_deref(), options.rate_hz)?;
    // The engage thresholds live in the system config only (the supervisor
    // applies the same ones).
    setup
        .controller
        .set_engage_limits(reflex_control::EngageLimits {
            max_linear_rate: config.safety.engage_max_linear_rate,
            max_angular_rate: config.safety.engage_max_angular_rate,
        })
        .with_context(|| format!("{}: safety", config.path.display()))?;
    Ok((files, setup, options))
}

fn report(cx: &mut StepContext, fault: &LinkFault) {
    let mut text = ReasonText::new();
    // Truncation is fine: the log line above has the whole reason.
    let _ = write!(text, "{fault}");
    cx.report_fault(text.as_str());
}

/// `TeleopCommand` → the controller's command; false when the mode is unknown.
pub fn operator_command(c: &TeleopCommand) -> (OperatorCommand, bool) {
    match c.mode() {
        Some(TeleopMode::Rate) => (
            OperatorCommand::Rate(Vector6::from(c.twist.to_array())),
            true,
        ),
        Some(TeleopMode::Pose) => {
            let [x, y, z, w] = c.pose.orientation;
            (
                OperatorCommand::Pose {
                    position: Vector3::from(c.pose.position),
                    orientation: Quaternion::new(w, x, y, z),
                },
                true,
            )
        }
        None => (OperatorCommand::Rate(Vector6::zeros()), false),
    }
}

impl Service for MerlinLinkService {
    fn trigger(&mut self) -> Trigger<'_> {
        match &mut self.truth {
            Some(t) => Trigger::Input(t),
            None => Trigger::Periodic,
        }
    }

    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        if !tick.is_multiple_of(self.ticks_per_step) {
            return Ok(true);
        }
        Ok(self.command.has_tick(tick)? && self.wrench.has_tick(tick)?)
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.state.update_connections();
        Ok(())
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        let tick = cx.tick();
        let now_ns = cx.now_ns();
        match self.clock {
            ClockMode::Realtime => self.cycle(cx, now_ns, None),
            ClockMode::Lockstep => {
                if !tick.is_multiple_of(self.ticks_per_step) {
                    // Not a link tick: only let go of inputs older than it.
                    self.command.has_tick(tick)?;
                    self.wrench.has_tick(tick)?;
                    return Ok(());
                }
                let target = self
                    .truth
                    .as_mut()
                    .map(|t| t.peek().map(|s| s.map(|s| s.servo_tx_bytes)))
                    .transpose()?
                    .flatten();
                self.cycle(cx, now_ns, target)
            }
        }
    }

    fn lost_samples(&self) -> u64 {
        self.command.lost_samples()
            + self.wrench.lost_samples()
            + self.truth.as_ref().map_or(0, |t| t.lost_samples())
    }
}

/// `reflex service merlin-link`. Logging is the caller's (the `reflex`
/// dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let (files, setup, options) = load_core(inv)?;
    tracing::info!(
        link = %files.link.display(),
        baud = setup.link.baud,
        rate_hz = options.rate_hz,
        load_percent = setup.budget.load * 100.0,
        max_rate_hz = setup.budget.max_rate_hz,
        "Merlin link budget"
    );
    let context = &options.context;
    let path = device_path(
        &setup.link.device,
        &context.prefix,
        &context.instances.slave,
    );
    if !wait_for_path(&path, DEVICE_WAIT) {
        return Err(anyhow!(
            "{}: port.device: {} does not exist after {} s (is the sim running?)",
            files.link.display(),
            path.display(),
            DEVICE_WAIT.as_secs()
        ));
    }
    let port = open_serial(&path, setup.link.baud)
        .with_context(|| format!("{}: port.device", files.link.display()))?;
    let core = LinkCore::new(setup.controller, setup.link.scale, setup.period_ns);
    let mut runner = Runner::new(options.clone())?;
    let mut service = MerlinLinkService::new(
        runner.node(),
        core,
        Some(port),
        path,
        setup.link.baud,
        open_serial,
        options.rate_hz,
    )?;
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}
