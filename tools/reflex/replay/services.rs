//! One replay per service: which layer is re-run, which recorded samples
//! feed it, in which lockstep order, and which outputs are compared.
//!
//! Every core comes from the service crate's own loader and every input is
//! converted by the service shell's own function (`slave_inputs`,
//! `rt_inputs`, `reflection_inputs`, …), so nothing of the control logic is
//! re-implemented here. A step of tick k sees, as in a lockstep run:
//!
//! - **merlin-link** (every link tick k, n = base rate / link rate): the
//!   recorded `slave/<slave>/state` of tick k gives what the serial link
//!   decoded (measured `q`, `qd`) and the protocol's view (`LINK_DOWN`,
//!   `LINK_FAULT`, and `SYSTEM_FAULT`, the system state the cycle saw). The
//!   servo CPU's bytes are not recorded, so the layer replayed is the
//!   controller half of the link cycle, `reflex_merlin_link::controller_cycle`
//!   (the Fig. 7 `SlaveController` with its anchoring and fault clearing),
//!   not `HostLink`: it re-anchors where the link went up or a hold ended,
//!   clears where a link fault cleared. Command and wrench: the newest of a
//!   tick ≤ k (the shell waits for both of tick k). Compared: every field of
//!   the state but the link's own counters (`crc_errors`, `framing_errors`,
//!   `sequence_errors`, `host_tx_bytes`), which are protocol outputs.
//!   Measured angles that are all exactly zero read as "no state yet".
//! - **jr3-reader** (every `hw/jr3/raw` sample of tick k): the slave state is
//!   the newest of a tick < k (the sim steps k only after the state of the
//!   last link tick before k, and merlin-link's next one waits for this
//!   wrench). A `reflex tare` command arrives at a wall-clock moment; the
//!   reader flags the sample it obeyed it at (`TARE_COMMANDED`) and the
//!   replay tares there. Compared: the wrench.
//! - **master-rt** (every `hw/<master>/io` sample of tick k): the torque
//!   command and the slave state are the newest of a tick < k (the shell
//!   waits for the torque of k − 1; neither can be newer); the system state
//!   is the one recorded in `master/<master>/state`'s status
//!   (`STATUS_SYSTEM_ENGAGED`). Compared: the master state, the teleop
//!   command and the motor command.
//! - **force-reflection** (every `master/<master>/state` sample of tick k):
//!   the wrench is the newest of a tick ≤ k (the shell waits for it and
//!   never looks past k); the system state is the one recorded in the
//!   torque's status (`SYSTEM_ENGAGED`, `FAULT_HOLD`). Compared: the torque.
//!
//! A step's time is tick × tick period in lockstep (the recorded stamp in
//! realtime). The header's `seq` is the runtime's counter and is not compared.

use std::collections::BTreeSet;

use anyhow::Result;
use reflex_control::SupervisorState;
use reflex_logger::records::{Rec, Recordable};
use reflex_msgs::{
    FreflexIo, Header, Jr3Command, Jr3Raw, MasterState, MasterTorque, MasterTorqueStatus,
    MotorCommand, SimTruth, SlaveState, SlaveStatus, TeleopCommand, Wrench, WrenchStatus,
};
use reflex_runtime::ClockMode;
use serde::Serialize;

use super::compare::Comparison;
use super::{ByTick, Source};

/// The link's own outputs in the slave state (not the controller's).
const LINK_COUNTERS: &[&str] = &[
    "crc_errors",
    "framing_errors",
    "sequence_errors",
    "host_tx_bytes",
];

/// The step's time: tick × period in lockstep, else the recorded stamp.
fn step_ns(src: &Source, tick: u64, period_ns: u64, recorded: Option<&Header>) -> u64 {
    match src.clock {
        ClockMode::Lockstep => tick.saturating_mul(period_ns),
        ClockMode::Realtime => recorded.map_or(tick.saturating_mul(period_ns), |h| h.stamp_ns),
    }
}

/// Recorded outputs the replay produced nothing for are differences too.
fn unmatched<T>(
    cmp: &mut Comparison,
    channel: &str,
    recorded: &ByTick<T>,
    seen: &BTreeSet<u64>,
) -> Result<()>
where
    T: Recordable + reflex_msgs::Sample,
    for<'a> Rec<'a, T>: Serialize,
{
    for s in recorded.all() {
        let tick = s.header().tick;
        if !seen.contains(&tick) {
            cmp.sample::<T>(channel, tick, Some(s), None, &[])?;
        }
    }
    Ok(())
}

/// merlin-link: the controller half of every link cycle.
pub fn merlin_link(src: &Source, cmp: &mut Comparison) -> Result<()> {
    let (_, setup, options) = reflex_merlin_link::service::load_core(&src.invocation)?;
    let mut controller = setup.controller;
    let period = options.context.tick_period_ns();
    let channel = format!("slave/{}/state", src.slave);
    let states = src.required::<SlaveState>(&channel)?;
    let commands =
        ByTick::new(src.samples::<TeleopCommand>(&format!("teleop/{}/command", src.slave))?);
    let wrenches = ByTick::new(src.samples::<Wrench>(&format!("slave/{}/wrench", src.slave))?);
    let truth = ByTick::new(src.samples::<SimTruth>("sim/truth")?);
    let bits = |s: &SlaveState| SlaveStatus::from_bits_retain(s.status);
    let mut prev: Option<SlaveStatus> = None;
    for rec in &states {
        let k = rec.header.tick;
        let now_ns = step_ns(src, k, period, Some(&rec.header));
        let status = bits(rec);
        let streaming = !status.contains(SlaveStatus::LINK_DOWN);
        let link_fault = status.contains(SlaveStatus::LINK_FAULT);
        let system_fault = status.contains(SlaveStatus::SYSTEM_FAULT);
        let hold = SlaveStatus::SYSTEM_FAULT | SlaveStatus::LINK_FAULT;
        // The protocol's events, as HostLink raised them: anchored on the
        // cycle the link went up, re-anchored when a hold ended, cleared
        // when a latched link fault went.
        let went_up = prev.is_none_or(|p| p.contains(SlaveStatus::LINK_DOWN));
        let hold_ended = prev.is_some_and(|p| p.intersects(hold)) && !status.intersects(hold);
        let cleared = prev.is_some_and(|p| p.contains(SlaveStatus::LINK_FAULT)) && !link_fault;
        let any_state = rec.q.iter().chain(&rec.qd).any(|v| v.to_bits() != 0);
        let view = reflex_merlin_link::LinkView {
            streaming,
            measured: any_state.then_some((rec.q, rec.qd)),
            link_fault,
            cleared,
            anchor: (streaming && (went_up || hold_ended)).then_some(rec.q),
        };
        let inputs = reflex_merlin_link::service::slave_inputs(
            commands.up_to(Some(k)),
            wrenches.up_to(Some(k)),
            now_ns,
            src.clock,
            period,
            system_fault,
        );
        let mut out = SlaveState::default();
        reflex_merlin_link::controller_cycle(&mut controller, &view, &inputs, &mut out);
        // The harness stamps a triggered step with the trigger's source stamp.
        let source_stamp_ns = match src.clock {
            ClockMode::Lockstep => truth.at(k).map_or(now_ns, |t| t.header.source_stamp_ns),
            ClockMode::Realtime => rec.header.source_stamp_ns,
        };
        out.header = Header {
            seq: rec.header.seq,
            tick: k,
            stamp_ns: now_ns,
            source_stamp_ns,
        };
        cmp.sample(&channel, k, Some(rec), Some(&out), LINK_COUNTERS)?;
        prev = Some(status);
    }
    Ok(())
}

/// jr3-reader: every raw sample through the reader.
pub fn jr3_reader(src: &Source, cmp: &mut Comparison) -> Result<()> {
    let (mut reader, pose, options) = reflex_jr3_reader::load_reader(&src.invocation)?;
    let period = options.context.tick_period_ns();
    let channel = format!("slave/{}/wrench", src.slave);
    let raws = src.required::<Jr3Raw>("hw/jr3/raw")?;
    let recorded = ByTick::new(src.samples::<Wrench>(&channel)?);
    let states = ByTick::new(src.samples::<SlaveState>(&format!("slave/{}/state", src.slave))?);
    let mut seen = BTreeSet::new();
    for raw in &raws {
        let k = raw.header.tick;
        let rec = recorded.at(k);
        // Every obeyed command is a tare: one request is all of them.
        let tare_commanded =
            rec.is_some_and(|w| w.status_flags().contains(WrenchStatus::TARE_COMMANDED));
        if tare_commanded {
            reader.command(Jr3Command::TARE);
        }
        let now_ns = step_ns(src, k, period, rec.map(|w| &w.header));
        let (crf_from_mrf, _) = pose.select(k, states.up_to(k.checked_sub(1)));
        let out = reader.step(&raw.into(), now_ns, &crf_from_mrf);
        let mut replayed = Wrench {
            header: Header {
                seq: 0,
                tick: k,
                stamp_ns: now_ns,
                source_stamp_ns: raw.header.stamp_ns,
            },
            ..Default::default()
        };
        reflex_jr3_reader::service::fill_wrench(&mut replayed, &out, tare_commanded);
        cmp.sample(&channel, k, rec, Some(&replayed), &[])?;
        seen.insert(k);
    }
    unmatched(cmp, &channel, &recorded, &seen)
}

/// master-rt: every I/O sample through the unit.
pub fn master_rt(src: &Source, cmp: &mut Comparison) -> Result<()> {
    use reflex_master_rt::service::{fill_state, fill_teleop, load_core, rt_inputs};
    let (_, mut core, options) = load_core(&src.invocation)?;
    let period = options.context.tick_period_ns();
    let (m, s) = (&src.master, &src.slave);
    let state_ch = format!("master/{m}/state");
    let command_ch = format!("teleop/{s}/command");
    let motor_ch = format!("hw/{m}/motor");
    let ios = src.required::<FreflexIo>(&format!("hw/{m}/io"))?;
    let rec_state = ByTick::new(src.samples::<MasterState>(&state_ch)?);
    let rec_command = ByTick::new(src.samples::<TeleopCommand>(&command_ch)?);
    let rec_motor = ByTick::new(src.samples::<MotorCommand>(&motor_ch)?);
    let torques = ByTick::new(src.samples::<MasterTorque>(&format!("master/{m}/torque"))?);
    let slaves = ByTick::new(src.samples::<SlaveState>(&format!("slave/{s}/state"))?);
    let mut seen = BTreeSet::new();
    for io in &ios {
        let k = io.header.tick;
        let recorded = rec_state.at(k);
        // Only ENGAGED matters to the unit (Disabled and Unknown act alike).
        let system = match recorded {
            Some(r) if r.status & MasterState::STATUS_SYSTEM_ENGAGED != 0 => {
                SupervisorState::Engaged
            }
            _ => SupervisorState::Disabled,
        };
        let now_ns = step_ns(src, k, period, recorded.map(|r| &r.header));
        let before = k.checked_sub(1);
        let inputs = rt_inputs(
            &io.into(),
            torques.up_to(before),
            slaves.up_to(before),
            now_ns,
            system,
        );
        let out = core.step(&inputs);
        let header = Header {
            seq: 0,
            tick: k,
            stamp_ns: now_ns,
            source_stamp_ns: io.header.stamp_ns,
        };
        let mut state = MasterState {
            header,
            ..Default::default()
        };
        fill_state(&mut state, &out, system);
        let mut command = TeleopCommand {
            header,
            ..Default::default()
        };
        fill_teleop(&out.command, &mut command);
        let motor = MotorCommand {
            header,
            torque: out.motor_torque.into(),
            enable: true,
        };
        cmp.sample(&state_ch, k, recorded, Some(&state), &[])?;
        cmp.sample(&command_ch, k, rec_command.at(k), Some(&command), &[])?;
        cmp.sample(&motor_ch, k, rec_motor.at(k), Some(&motor), &[])?;
        seen.insert(k);
    }
    unmatched(cmp, &state_ch, &rec_state, &seen)?;
    unmatched(cmp, &command_ch, &rec_command, &seen)?;
    unmatched(cmp, &motor_ch, &rec_motor, &seen)
}

/// force-reflection: every master state through the processor.
pub fn force_reflection(src: &Source, cmp: &mut Comparison) -> Result<()> {
    use reflex_force_reflection::service::{fill_torque, load_core, reflection_inputs};
    let (_, mut core, _, options) = load_core(&src.invocation)?;
    let period = options.context.tick_period_ns();
    let m = &src.master;
    let channel = format!("master/{m}/torque");
    let states = src.required::<MasterState>(&format!("master/{m}/state"))?;
    let recorded = ByTick::new(src.samples::<MasterTorque>(&channel)?);
    let wrenches = ByTick::new(src.samples::<Wrench>(&format!("slave/{}/wrench", src.slave))?);
    let mut seen = BTreeSet::new();
    for state in &states {
        let k = state.header.tick;
        let rec = recorded.at(k);
        let status = rec.map(|t| MasterTorqueStatus::from_bits_retain(t.status));
        let system = match status {
            Some(s) if s.contains(MasterTorqueStatus::FAULT_HOLD) => SupervisorState::Fault,
            Some(s) if s.contains(MasterTorqueStatus::SYSTEM_ENGAGED) => SupervisorState::Engaged,
            _ => SupervisorState::Disabled,
        };
        let now_ns = step_ns(src, k, period, rec.map(|t| &t.header));
        seen.insert(k);
        // The shell publishes nothing for a bad reference pose or a failed step.
        let out = reflection_inputs(state, wrenches.up_to(Some(k)), now_ns, system)
            .and_then(|inputs| core.step(&inputs).ok());
        let replayed = out.map(|out| {
            let mut t = MasterTorque {
                header: Header {
                    seq: 0,
                    tick: k,
                    stamp_ns: now_ns,
                    source_stamp_ns: state.header.source_stamp_ns,
                },
                ..Default::default()
            };
            fill_torque(&mut t, &out, system);
            t
        });
        cmp.sample(&channel, k, rec, replayed.as_ref(), &[])?;
    }
    unmatched(cmp, &channel, &recorded, &seen)
}
