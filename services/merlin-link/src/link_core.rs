//! One link cycle, pure: the protocol ([`HostLink`]) around the Fig. 7
//! controller ([`SlaveController`]), whose half of the cycle is
//! [`controller_cycle`] (what `reflex replay` re-runs). The service shell feeds it the bytes
//! read from the port and writes back [`LinkOutputs::tx_bytes`]; tests feed
//! it the simulated servo's bytes directly. Nothing here allocates.

use nalgebra::Vector6;
use reflex_control::{SlaveController, SlaveFault, SlaveInputs, SlaveOutputs, status};
use reflex_merlin_proto::EncoderScale;
use reflex_msgs::{Pose, SlaveState, SlaveStatus, Twist};
use reflex_status::MERLIN_JOINTS;

use crate::fault::LinkFault;
use crate::host::{HostLink, LinkPhase, TX_CAPACITY};

/// What one cycle produces. Fixed buffers, no allocation.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkOutputs {
    tx: [u8; TX_CAPACITY],
    tx_len: usize,
    /// `slave/<slave>/state`: every field but `header` and `host_tx_bytes`
    /// (the shell's) is filled.
    pub state: SlaveState,
    /// A fault newly latched this cycle (also kept in [`LinkCore::host`]).
    pub fault: Option<LinkFault>,
}

impl Default for LinkOutputs {
    fn default() -> Self {
        Self {
            tx: [0; TX_CAPACITY],
            tx_len: 0,
            state: SlaveState::default(),
            fault: None,
        }
    }
}

impl LinkOutputs {
    /// This cycle's bytes for the port: write all of them.
    pub fn tx_bytes(&self) -> &[u8] {
        &self.tx[..self.tx_len]
    }
}

/// What the protocol hands the controller in one link cycle. All of it is
/// recorded in `slave/<slave>/state` (`q`, `qd`, the `LINK_DOWN`,
/// `LINK_FAULT` and `SYSTEM_FAULT` bits), so [`controller_cycle`] can be
/// re-run from a recording without the serial bytes (`reflex replay`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkView {
    /// The link is streaming: the controller steps this cycle.
    pub streaming: bool,
    /// The latest measured joint angles and rates (rad, rad/s), once a
    /// `JointState` arrived.
    pub measured: Option<([f64; MERLIN_JOINTS], [f64; MERLIN_JOINTS])>,
    /// The link has a latched fault (it holds the controller like a system fault).
    pub link_fault: bool,
    /// A latched link fault was cleared this cycle (the operator's reset).
    pub cleared: bool,
    /// Re-anchor the commanded angles to these measured ones (rad): the link
    /// anchored, or a hold ended.
    pub anchor: Option<[f64; MERLIN_JOINTS]>,
}

/// The controller half of one link cycle: clears and re-anchors the
/// controller as the protocol asks, steps it while streaming (with the
/// measured angles as `inputs.q`), and fills every field of `state` but
/// `header`, `host_tx_bytes` and the decoder counters. Returns the
/// controller's latched fault, if any (the link latches it too).
pub fn controller_cycle(
    controller: &mut SlaveController,
    view: &LinkView,
    inputs: &SlaveInputs,
    state: &mut SlaveState,
) -> Option<SlaveFault> {
    if view.cleared {
        controller.clear_fault();
    }
    if let Some(q) = view.anchor {
        // Counts convert to finite angles, which is all `reset` checks.
        if let Err(e) = controller.reset(Vector6::from(q)) {
            tracing::error!(error = %e, "slave controller not re-anchored");
        }
    }
    let mut fault = None;
    match (view.streaming, view.measured) {
        (true, Some((q, _))) => {
            let mut input = *inputs;
            input.q = Vector6::from(q);
            // A link fault holds the controller like a system fault, so
            // it decelerates and needs a fresh deadman press after.
            input.system_fault = inputs.system_fault || view.link_fault;
            let o = controller.step(&input);
            fault = o.fault;
            fill_from_controller(state, &o);
        }
        _ => {
            let q = view
                .measured
                .map_or(*controller.q_cmd(), |(q, _)| Vector6::from(q));
            let (pose, _) = controller.mrf_pose(&q);
            state.q_cmd = (*controller.q_cmd()).into();
            state.qd_cmd = [0.0; MERLIN_JOINTS];
            state.mrf_pose = Pose {
                position: pose.translation.vector.into(),
                orientation: [
                    pose.rotation.i,
                    pose.rotation.j,
                    pose.rotation.k,
                    pose.rotation.w,
                ],
            };
            state.xdot_rate = Twist::default();
            state.xdot_pose = Twist::default();
            state.xdot_force = Twist::default();
            state.xdot_total = Twist::default();
            state.condition_number = 0.0;
            state.damping = 0.0;
            state.speed_scale = 0.0;
            state.solver = 0;
            let faulted = inputs.system_fault || view.link_fault || controller.fault().is_some();
            state.status = status::HOLDING | if faulted { status::FAULT } else { 0 };
        }
    }
    let flags = [
        (!view.streaming, SlaveStatus::LINK_DOWN),
        (inputs.system_fault, SlaveStatus::SYSTEM_FAULT),
        (view.link_fault, SlaveStatus::LINK_FAULT),
    ];
    for (on, bit) in flags {
        if on {
            state.status |= bit.bits();
        }
    }
    let (q, qd) = view
        .measured
        .unwrap_or(([0.0; MERLIN_JOINTS], [0.0; MERLIN_JOINTS]));
    state.q = q;
    state.qd = qd;
    fault
}

/// [`HostLink`] + [`SlaveController`]: one call per link cycle.
#[derive(Clone, Debug)]
pub struct LinkCore {
    host: HostLink,
    controller: SlaveController,
}

impl LinkCore {
    /// `link_period_ns`: the host's cycle (4 ms at 250 Hz); `scale` from
    /// `LinkConfig`.
    pub fn new(controller: SlaveController, scale: EncoderScale, link_period_ns: u64) -> Self {
        Self {
            host: HostLink::new(scale, link_period_ns),
            controller,
        }
    }

    /// One link cycle at host time `now_ns` (simulated time in lockstep):
    /// feed the bytes received since the last cycle, advance the protocol,
    /// run the controller when streaming (its `inputs.q` is ignored and
    /// replaced by the measured angles), encode this cycle's frames.
    pub fn step(&mut self, now_ns: u64, rx: &[u8], inputs: &SlaveInputs, out: &mut LinkOutputs) {
        let events = self.host.update(now_ns, rx, inputs.system_fault);
        let view = LinkView {
            streaming: self.host.phase() == LinkPhase::Streaming,
            measured: self.host.measured().map(|m| (m.q, m.qd)),
            link_fault: self.host.fault().is_some(),
            cleared: events.cleared,
            anchor: events.anchor,
        };
        if let Some(f) = controller_cycle(&mut self.controller, &view, inputs, &mut out.state) {
            self.host.latch(LinkFault::Controller(f));
        }
        let stats = self.host.decoder_stats();
        let state = &mut out.state;
        state.crc_errors = saturate(stats.crc_errors);
        state.framing_errors = saturate(stats.framing_errors);
        state.sequence_errors = saturate(stats.seq_errors());

        let q_cmd: [f64; MERLIN_JOINTS] = (*self.controller.q_cmd()).into();
        out.tx_len = self.host.transmit(now_ns, &q_cmd, &mut out.tx);
        out.fault = self.host.take_fresh_fault();
    }

    /// The protocol state machine (phase, measurement, counters).
    pub fn host(&self) -> &HostLink {
        &self.host
    }

    /// The protocol, mutable (port failures, fault injection in tests).
    pub fn host_mut(&mut self) -> &mut HostLink {
        &mut self.host
    }

    /// The slave controller (commanded angles, its state).
    pub fn controller(&self) -> &SlaveController {
        &self.controller
    }
}

fn fill_from_controller(state: &mut SlaveState, o: &SlaveOutputs) {
    state.q_cmd = o.q_cmd.into();
    state.qd_cmd = o.qd_cmd.into();
    state.mrf_pose = Pose {
        position: o.mrf_pose.translation.vector.into(),
        orientation: o.mrf_orientation_xyzw(),
    };
    state.xdot_rate = Twist::from_array(o.xdot_rate.into());
    state.xdot_pose = Twist::from_array(o.xdot_pose.into());
    state.xdot_force = Twist::from_array(o.xdot_force.into());
    state.xdot_total = Twist::from_array(o.xdot_total.into());
    state.condition_number = o.condition_number;
    state.damping = o.damping;
    state.speed_scale = o.speed_scale;
    // No solve (condition_number 0 says so) reports the LU code.
    state.solver = o.solver_code().unwrap_or(0);
    state.status = o.status;
}

fn saturate(v: u64) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}
