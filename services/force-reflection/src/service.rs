//! The process shell: [`ForceReflection`] under the harness.
//!
//! Lockstep: the step of master state k waits for the slave wrench of the
//! newest wrench tick ≤ k (the JR3 reader's rate divides the base rate) and
//! uses that one, never a newer one that already arrived, so runs are
//! bit-identical; a reader that is gone would stall everything, so
//! after [`LOCKSTEP_WRENCH_WAIT`] of wall time without it the step goes on
//! (warned once) and the stale wrench ramps the task term out.

use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::Vector6;
use reflex_control::{
    ForceReflection, Joints, ReflectionInputs, ReflectionOutputs, SlaveWrenchInput, SupervisorState,
};
use reflex_master_rt::service::{isometry, supervisor_state};
use reflex_master_rt::setup::{MasterArgs, MasterFiles, load};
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
/// reader flagged it with any of `WrenchStatus::FAULTS` (saturated, stale,
/// sensor error).
pub fn slave_wrench(w: &Wrench) -> SlaveWrenchInput {
    SlaveWrenchInput {
        crf: Vector6::from(w.crf.to_array()),
        stamp_ns: w.header.stamp_ns,
        ok: !w.status_flags().is_fault(),
    }
}

/// The core's inputs for master state `state`: the slave wrench the step
/// uses (flagged not ok when the reader flagged it untrustworthy), the step's time and
/// the system state it sees; `None` when the reference pose is not a finite
/// unit pose (the step then publishes nothing).
pub fn reflection_inputs(
    state: &MasterState,
    wrench: Option<&Wrench>,
    now_ns: u64,
    system: SupervisorState,
) -> Option<ReflectionInputs> {
    Some(ReflectionInputs {
        now_ns,
        q: Joints::from(state.q),
        qd: Joints::from(state.qd),
        reference: isometry(&state.reference_pose)?,
        deadman: state.deadman,
        reflect: state.reflect,
        wrench: wrench.map(slave_wrench),
        system,
    })
}

/// `master/{master}/torque` of one step (all but the header).
pub fn fill_torque(m: &mut MasterTorque, out: &ReflectionOutputs, system: SupervisorState) {
    m.tau = out.tau.into();
    m.task = out.task.into();
    m.gravity = out.gravity.into();
    m.return_to_centre = out.return_to_centre.into();
    m.walls = out.walls.into();
    m.damping = out.damping.into();
    m.reflection_scale = out.reflection_scale;
    m.status = torque_status(out.status, system);
}

/// `MasterTorque::status`: the core's status word plus the system state the
/// step saw ([`MasterTorqueStatus::SYSTEM_ENGAGED`]; `FAULT_HOLD` is the
/// core's), the one input of a lockstep step that is not ordered by ticks.
pub fn torque_status(core_status: u32, system: SupervisorState) -> u32 {
    let engaged = if system.engaged() {
        MasterTorqueStatus::SYSTEM_ENGAGED.bits()
    } else {
        0
    };
    core_status | engaged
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
        // Never past this tick: the reader may already hold the next tick's
        // wrench (the sim steps on once master-rt's motor command is out).
        let newest = self.wrench.latest_up_to(tick)?.map(|w| w.header.tick);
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
        // Lockstep leaves newer wrenches for their own steps (the reader is
        // at most a tick ahead, far from filling the buffer).
        if self.clock != ClockMode::Lockstep {
            self.wrench.latest()?;
        }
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
        let wrench = match self.clock {
            // The newest wrench of a tick ≤ this one, whatever the reader
            // has produced since: bit-identical runs.
            ClockMode::Lockstep => self.wrench.latest_up_to(state.header.tick)?,
            ClockMode::Realtime => self.wrench.latest()?,
        };
        let latest_wrench = wrench.copied();
        let Some(inputs) = reflection_inputs(
            &state,
            latest_wrench.as_ref(),
            cx.now_ns(),
            supervisor_state(cx.system()),
        ) else {
            cx.report_fault("master state: reference pose not a finite unit pose");
            return Ok(());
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
        self.out
            .publish(stamp, |m| fill_torque(m, &out, inputs.system))?;
        Ok(())
    }

    fn lost_samples(&self) -> u64 {
        self.state.lost_samples() + self.skipped
    }
}

/// What [`load_core`] builds: the master files, the core, the JR3 reader's
/// divider of the base rate (see [`wrench_divider`]) and the harness options.
pub type LoadedCore = (MasterFiles, ForceReflection, Option<u64>, HarnessOptions);

/// The core as `reflex service force-reflection` builds it for `inv` (its
/// own arguments, the system config, the scenario's `[control.master]`).
pub fn load_core(inv: &Invocation) -> anyhow::Result<LoadedCore> {
    let args = MasterArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let files = args.files(&config.path, &config.instances.master);
    let setup = load(&files, inv.scenario.as_deref())?;
    let core = setup.force_reflection(options.rate_hz)?;
    Ok((files, core, wrench_divider(&config), options))
}

/// `reflex service force-reflection`. Logging is the caller's (the `reflex`
/// dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let (files, core, every, options) = load_core(inv)?;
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
