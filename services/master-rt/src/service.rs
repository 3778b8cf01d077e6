//! The process shell: [`MasterRt`] under the harness. Triggered by the I/O
//! board (the sim's `hw/{master}/io`, lockstep and realtime); reads
//! `master/{master}/torque`, `slave/{slave}/state` and `system/state` as
//! latest values; publishes `master/{master}/state`, `teleop/{slave}/command`
//! and the motor torques (`hw/{master}/motor` through the device).
//!
//! Lockstep: tick k steps only once the torque command of tick k−1 is in
//! (force-reflection answers the state of k−1 with it), so runs are
//! bit-identical. A force-reflection that is gone would stall the whole
//! system; after [`LOCKSTEP_TORQUE_WAIT`] of wall time without it the unit
//! stops waiting (warned once) and its own fallback ramps the arm to
//! gravity-only, until a torque command arrives again.

use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use reflex_control::{
    MasterMode, MasterRt, MasterRtInputs, MasterRtOutputs, SupervisorState, TeleopOutput,
    TorqueCommand, rt_status,
};
use reflex_msgs::{
    MasterState, MasterTorque, Pose, SlaveState, SystemMode, SystemState, TeleopCommand,
    TeleopMode, Twist,
};
use reflex_runtime::config::Invocation;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemNode};

use crate::device::{FreflexIo, IoError, IoSample, SimFreflexIo};
use crate::setup::{MasterArgs, MasterFiles, load};

/// Lockstep: how long (wall time) a tick waits for the previous tick's
/// torque command before the unit treats force-reflection as gone.
pub const LOCKSTEP_TORQUE_WAIT: Duration = Duration::from_secs(2);

/// The system state as the core sees it.
pub fn supervisor_state(s: Option<&SystemState>) -> SupervisorState {
    match s.map(SystemState::mode) {
        None => SupervisorState::Unknown,
        Some(SystemMode::Disabled) => SupervisorState::Disabled,
        Some(SystemMode::Engaged) => SupervisorState::Engaged,
        Some(SystemMode::Fault) => SupervisorState::Fault,
    }
}

/// The core's inputs of one step: the I/O sample, the latest torque
/// command and slave state (latest values), the step's time and the system
/// state it sees.
pub fn rt_inputs(
    io: &IoSample,
    torque: Option<&MasterTorque>,
    slave: Option<&SlaveState>,
    now_ns: u64,
    system: SupervisorState,
) -> MasterRtInputs {
    MasterRtInputs {
        now_ns,
        motor_angles: io.motor_angle,
        deadman: io.deadman,
        index: io.index,
        reflect: io.reflect,
        torque: torque.map(|t| TorqueCommand {
            tau: t.tau,
            stamp_ns: t.header.stamp_ns,
        }),
        slave_pose: slave.and_then(|s| isometry(&s.mrf_pose)),
        system,
    }
}

/// `master/{master}/state` of one step (all but the header).
pub fn fill_state(m: &mut MasterState, out: &MasterRtOutputs, system: SupervisorState) {
    m.q = out.q.into();
    m.qd = out.qd.into();
    m.grip_pose = pose(&out.grip_pose);
    m.reference_pose = pose(&out.reference_pose);
    m.deadman = out.deadman;
    m.index = out.index;
    m.reflect = out.reflect;
    m.status = master_state_status(out.status, system);
}

/// `MasterState::status`: the core's status word plus the system state the
/// step saw ([`MasterState::STATUS_SYSTEM_ENGAGED`]), the one input of a
/// lockstep step that is not ordered by ticks.
pub fn master_state_status(core_status: u32, system: SupervisorState) -> u32 {
    core_status
        | if system.engaged() {
            MasterState::STATUS_SYSTEM_ENGAGED
        } else {
            0
        }
}

/// A message pose as an isometry; `None` unless finite with a unit quaternion.
pub fn isometry(p: &Pose) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = p.orientation;
    let q = Quaternion::new(w, x, y, z);
    let finite = p
        .position
        .iter()
        .chain(&p.orientation)
        .all(|v| v.is_finite());
    (finite && (q.norm() - 1.0).abs() < 1e-6).then(|| {
        Isometry3::from_parts(
            Translation3::from(nalgebra::Vector3::from(p.position)),
            UnitQuaternion::new_normalize(q),
        )
    })
}

/// An isometry as a message pose.
pub fn pose(p: &Isometry3<f64>) -> Pose {
    let q = p.rotation;
    Pose {
        position: p.translation.vector.into(),
        orientation: [q.i, q.j, q.k, q.w],
    }
}

/// Writes the core's teleop command into a `teleop/{slave}/command` sample
/// (the header is the publisher's).
pub fn fill_teleop(c: &TeleopOutput, m: &mut TeleopCommand) {
    m.mode = match c.mode {
        MasterMode::Rate => TeleopMode::Rate as u32,
        MasterMode::Pose => TeleopMode::Pose as u32,
    };
    m.twist = Twist::from_array(c.twist.into());
    m.pose = pose(&c.pose);
    m.deadman = c.deadman;
    m.valid = c.valid;
}

/// The master-rt service over any [`FreflexIo`].
pub struct MasterRtService<D: FreflexIo> {
    device: D,
    core: MasterRt,
    torque: Subscriber<MasterTorque>,
    slave: Subscriber<SlaveState>,
    state_out: Publisher<MasterState>,
    command_out: Publisher<TeleopCommand>,
    clock: ClockMode,
    /// Lockstep: the tick waiting for its torque command, since when.
    waiting: Option<(u64, Instant)>,
    torque_absent: bool,
    torque_seen: bool,
    last_status: u32,
    skipped: u64,
}

impl<D: FreflexIo> MasterRtService<D> {
    /// Its ports on `node`.
    pub fn new(node: &SystemNode, device: D, core: MasterRt) -> Result<Self, ServiceError> {
        Ok(Self {
            device,
            core,
            torque: Subscriber::new(node)?,
            slave: Subscriber::new(node)?,
            state_out: Publisher::new(node)?,
            command_out: Publisher::new(node)?,
            clock: node.clock(),
            waiting: None,
            torque_absent: false,
            torque_seen: false,
            last_status: 0,
            skipped: 0,
        })
    }

    /// The pure core.
    pub fn core(&self) -> &MasterRt {
        &self.core
    }

    fn publish(
        &mut self,
        stamp: Stamp,
        out: &MasterRtOutputs,
        system: SupervisorState,
    ) -> Result<(), ServiceError> {
        self.state_out
            .publish(stamp, |m| fill_state(m, out, system))?;
        self.command_out
            .publish(stamp, |m| fill_teleop(&out.command, m))?;
        match self.device.write(stamp, &out.motor_torque.into(), true) {
            Ok(()) | Err(IoError::NoSample) => Ok(()),
            Err(IoError::Channel(e)) => Err(e.into()),
        }
    }

    /// Logs changes of the status word (never per tick).
    fn log_transitions(&mut self, tick: u64, status: u32) {
        let changed = status ^ self.last_status;
        if changed & rt_status::TORQUE_STALE != 0 && self.torque_seen {
            if status & rt_status::TORQUE_STALE != 0 {
                tracing::warn!(tick, "torque command stale: ramping to gravity-only");
            } else {
                tracing::info!(tick, "torque command fresh again");
            }
        }
        if changed & rt_status::NO_SLAVE_POSE != 0 && status & rt_status::NO_SLAVE_POSE != 0 {
            tracing::warn!(
                tick,
                "pose mode: no slave state yet, the command stays invalid"
            );
        }
        if changed & rt_status::CLUTCHED != 0 {
            let clutched = status & rt_status::CLUTCHED != 0;
            tracing::info!(tick, clutched, "index clutch");
        }
        self.last_status = status;
    }
}

impl<D: FreflexIo> Service for MasterRtService<D> {
    fn trigger(&mut self) -> Trigger<'_> {
        self.device.trigger()
    }

    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        if self.clock != ClockMode::Lockstep || tick == 0 {
            return Ok(true);
        }
        // Latest values only: keep the lockstep publishers from blocking.
        self.slave.latest()?;
        let newest = self.torque.latest()?.map(|t| t.header.tick);
        if newest.is_some_and(|t| t + 1 >= tick) {
            self.waiting = None;
            if self.torque_absent {
                tracing::info!(
                    tick,
                    "torque commands arrive again: waiting for them per tick"
                );
            }
            self.torque_absent = false;
            return Ok(true);
        }
        if self.torque_absent {
            return Ok(true);
        }
        match self.waiting {
            Some((t, since)) if t == tick => {
                if since.elapsed() > LOCKSTEP_TORQUE_WAIT {
                    tracing::warn!(
                        tick,
                        wait_s = LOCKSTEP_TORQUE_WAIT.as_secs_f64(),
                        "no torque command of the previous tick: force-reflection is gone, \
                         stepping without it (gravity-only fallback)"
                    );
                    self.torque_absent = true;
                    self.waiting = None;
                    return Ok(true);
                }
            }
            _ => self.waiting = Some((tick, Instant::now())),
        }
        Ok(false)
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.device.idle();
        self.state_out.update_connections();
        self.command_out.update_connections();
        self.slave.latest()?;
        self.torque.latest()?;
        Ok(())
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        // The harness steps once the sample of this tick is next; older ones
        // (a realtime catch-up) are skipped on the way.
        let io = loop {
            match self.device.read() {
                Ok(s) if s.tick < cx.tick() => self.skipped += 1,
                Ok(s) => break s,
                Err(IoError::NoSample) => return Ok(()),
                Err(IoError::Channel(e)) => return Err(e.into()),
            }
        };
        let torque = self.torque.latest()?.copied();
        self.torque_seen |= torque.is_some();
        let slave = self.slave.latest()?.copied();
        let inputs = rt_inputs(
            &io,
            torque.as_ref(),
            slave.as_ref(),
            cx.now_ns(),
            supervisor_state(cx.system()),
        );
        let system = inputs.system;
        let out = self.core.step(&inputs);
        if out.status & rt_status::BAD_IO != 0 {
            cx.report_fault("FreFlex pot reading not finite: last good joint angles held");
        }
        self.log_transitions(io.tick, out.status);
        let stamp = Stamp {
            tick: io.tick,
            stamp_ns: cx.stamp().stamp_ns,
            source_stamp_ns: io.stamp_ns,
        };
        self.publish(stamp, &out, system)
    }

    fn lost_samples(&self) -> u64 {
        self.device.lost_samples() + self.skipped
    }
}

/// The core as `reflex service master-rt` builds it for `inv` (its own
/// arguments, the system config, the scenario's `[control.master]`), with
/// its files and the harness options of its service entry.
pub fn load_core(inv: &Invocation) -> anyhow::Result<(MasterFiles, MasterRt, HarnessOptions)> {
    let args = MasterArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let files = args.files(&config.path, &config.instances.master);
    let setup = load(&files, inv.scenario.as_deref())?;
    let core = setup.master_rt(options.rate_hz)?;
    Ok((files, core, options))
}

/// `reflex service master-rt`. Logging is the caller's (the `reflex`
/// dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let (files, core, options) = load_core(inv)?;
    let mut runner = Runner::new(options)?;
    let device = SimFreflexIo::new(runner.node())?;
    let mut service = MasterRtService::new(runner.node(), device, core)?;
    tracing::info!(
        arm = %files.arm.display(),
        mode = ?service.core().config().mode,
        "master-rt ready"
    );
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}
