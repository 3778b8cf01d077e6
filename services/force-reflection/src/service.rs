//! The process shell: [`ForceReflection`] under the harness.
//!
//! Lockstep: the step of master state k waits for the slave wrench of the
//! newest wrench tick ≤ k (the JR3 reader's rate divides the base rate), so
//! runs are bit-identical; a reader that is gone would stall everything, so
//! after [`LOCKSTEP_WRENCH_WAIT`] of wall time without it the step goes on
//! (warned once) and the stale wrench ramps the task term out.

use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::Vector6;
use reflex_control::{ForceReflection, Joints, ReflectionInputs, SlaveWrenchInput};
use reflex_master_rt::service::{isometry, supervisor_state};
use reflex_master_rt::setup::{MasterArgs, load};
use reflex_msgs::{MasterState, MasterTorque, MasterTorqueStatus, Wrench};
use reflex_runtime::config::{Invocation, SystemConfig};
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemNode};

/// Lockstep: how long (wall time) a step waits for its slave wrench before
/// treating the JR3 reader as gone.
pub const LOCKSTEP_WRENCH_WAIT: Duration = Duration::from_secs(2);

/// The JR3 reader's divider of the base rate (`jr3-reader` in `config`),
/// `None` when the system has no such service (nothing to wait for).
pub fn wrench_divider(config: &SystemConfig) -> Option<u64> {
    let reader = config.services.iter().find(
        |s| matches!(&s.kind, reflex_runtime::config::ServiceKind::Builtin(b) if b == "jr3-reader"),
    )?;
    Some(reflex_runtime::clock::ticks_per_step(config.rate_hz, reader.rate_hz).max(1))
}

/// A `slave/{slave}/wrench` sample as the core reads it: good unless the
/// reader flagged it stale or a sensor error.
pub fn slave_wrench(w: &Wrench) -> SlaveWrenchInput {
    SlaveWrenchInput {
        crf: Vector6::from(w.crf.to_array()),
        stamp_ns: w.header.stamp_ns,
        ok: !w
            .status_flags()
            .intersects(reflex_msgs::WrenchStatus::STALE | reflex_msgs::WrenchStatus::SENSOR_ERROR),
    }
}

/// The force-reflection service.
pub struct ForceReflectionService {
    core: ForceReflection,
    state: Subscriber<MasterState>,
    wrench: Subscriber<Wrench>,
    out: Publisher<MasterTorque>,
    clock: ClockMode,
    wrench_every: Option<u64>,
    waiting: Option<(u64, Instant)>,
    wrench_absent: bool,
    last_status: u32,
    skipped: u64,
}

impl ForceReflectionService {
    /// Its ports on `node`; `wrench_every`: the JR3 reader's divider of the
    /// base rate (lockstep waits for its wrench), `None` not to wait.
    pub fn new(
        node: &SystemNode,
        core: ForceReflection,
        wrench_every: Option<u64>,
    ) -> Result<Self, ServiceError> {
        Ok(Self {
            core,
            state: Subscriber::new(node)?,
            wrench: Subscriber::new(node)?,
            out: Publisher::new(node)?,
            clock: node.clock(),
            wrench_every,
            waiting: None,
            wrench_absent: false,
            last_status: 0,
            skipped: 0,
        })
    }

    /// The pure core.
    pub fn core(&self) -> &ForceReflection {
        &self.core
    }

    fn log_transitions(&mut self, tick: u64, status: u32) {
        let changed = MasterTorqueStatus::from_bits_retain(status ^ self.last_status);
        let now = MasterTorqueStatus::from_bits_retain(status);
        if changed.contains(MasterTorqueStatus::STALE_INPUT) {
            if now.contains(MasterTorqueStatus::STALE_INPUT) {
                tracing::warn!(tick, "slave wrench stale: the task term ramps out");
            } else {
                tracing::info!(tick, "slave wrench fresh");
            }
        }
        if changed.contains(MasterTorqueStatus::FAULT_HOLD) {
            let fault = now.contains(MasterTorqueStatus::FAULT_HOLD);
            tracing::info!(tick, fault, "system fault: ramping to gravity-only");
        }
        self.last_status = status;
    }
}

impl Service for ForceReflectionService {
    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Input(&mut self.state)
    }

    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        let Some(every) = self.wrench_every else {
            return Ok(true);
        };
        if self.clock != ClockMode::Lockstep {
            return Ok(true);
        }
        let due = tick - tick % every;
        let newest = self.wrench.latest()?.map(|w| w.header.tick);
        if newest.is_some_and(|t| t >= due) {
            if self.wrench_absent {
                tracing::info!(
                    tick,
                    "slave wrenches arrive again: waiting for them per tick"
                );
            }
            self.waiting = None;
            self.wrench_absent = false;
            return Ok(true);
        }
        if self.wrench_absent {
            return Ok(true);
        }
        match self.waiting {
            Some((t, since)) if t == tick => {
                if since.elapsed() > LOCKSTEP_WRENCH_WAIT {
                    tracing::warn!(
                        tick,
                        wait_s = LOCKSTEP_WRENCH_WAIT.as_secs_f64(),
                        "no slave wrench of this tick: the JR3 reader is gone, stepping \
                         without it (the task term ramps out)"
                    );
                    self.wrench_absent = true;
                    self.waiting = None;
                    return Ok(true);
                }
            }
            _ => self.waiting = Some((tick, Instant::now())),
        }
        Ok(false)
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.out.update_connections();
        self.wrench.latest()?;
        Ok(())
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        let state = loop {
            match self.state.try_recv()? {
                Some(s) if s.header.tick < cx.tick() => self.skipped += 1,
                Some(s) => break s,
                None => return Ok(()),
            }
        };
        let latest_wrench = self.wrench.latest()?.copied();
        let wrench = latest_wrench.as_ref().map(slave_wrench);
        let Some(reference) = isometry(&state.reference_pose) else {
            cx.report_fault("master state: reference pose not a finite unit pose");
            return Ok(());
        };
        let inputs = ReflectionInputs {
            now_ns: cx.now_ns(),
            q: Joints::from(state.q),
            qd: Joints::from(state.qd),
            reference,
            deadman: state.deadman,
            reflect: state.reflect,
            wrench,
            system: supervisor_state(cx.system()),
        };
        // A non-finite state publishes nothing: master-rt's own fallback
        // (gravity-only) takes over when the torque command goes stale.
        let out = match self.core.step(&inputs) {
            Ok(out) => out,
            Err(e) => {
                cx.report_fault(&e.to_string());
                return Ok(());
            }
        };
        self.log_transitions(state.header.tick, out.status);
        // The force sample the reflected wrench came from is the torque's
        // source (JR3 sample → torque latency); with no wrench yet, the
        // master state's.
        let source_stamp_ns =
            latest_wrench.map_or(state.header.source_stamp_ns, |w| w.header.source_stamp_ns);
        let stamp = Stamp {
            tick: state.header.tick,
            stamp_ns: cx.stamp().stamp_ns,
            source_stamp_ns,
        };
        self.out.publish(stamp, |m| {
            m.tau = out.tau.into();
            m.task = out.task.into();
            m.gravity = out.gravity.into();
            m.return_to_centre = out.return_to_centre.into();
            m.walls = out.walls.into();
            m.damping = out.damping.into();
            m.reflection_scale = out.reflection_scale;
            m.status = out.status;
        })?;
        Ok(())
    }

    fn lost_samples(&self) -> u64 {
        self.state.lost_samples() + self.skipped
    }
}

/// `reflex service force-reflection`. Logging is the caller's (the `reflex`
/// dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let args = MasterArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let files = args.files(&config.path, &config.instances.master);
    let setup = load(&files, inv.scenario.as_deref())?;
    let core = setup.force_reflection(options.rate_hz)?;
    let every = wrench_divider(&config);
    let mut runner = Runner::new(options)?;
    let mut service = ForceReflectionService::new(runner.node(), core, every)?;
    tracing::info!(
        arm = %files.arm.display(),
        mode = ?service.core().config().mode,
        "force-reflection ready"
    );
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}
