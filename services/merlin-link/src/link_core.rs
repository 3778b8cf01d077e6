//! One link cycle, pure: the protocol ([`HostLink`]) around the Fig. 7
//! controller ([`SlaveController`]). The service shell feeds it the bytes
//! read from the port and writes back [`LinkOutputs::tx_bytes`]; tests feed
//! it the simulated servo's bytes directly. Nothing here allocates.

use nalgebra::Vector6;
use reflex_control::{SlaveController, SlaveInputs, SlaveOutputs, status};
use reflex_merlin_proto::{EncoderScale, JOINTS};
use reflex_msgs::{Pose, SlaveState, Twist};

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
        if events.cleared {
            self.controller.clear_fault();
        }
        if let Some(q) = events.anchor {
            // Counts convert to finite angles, which is all `reset` checks.
            if let Err(e) = self.controller.reset(Vector6::from(q)) {
                tracing::error!(error = %e, "slave controller not re-anchored");
            }
        }

        let measured = self.host.measured().copied();
        let streaming = self.host.phase() == LinkPhase::Streaming;
        let state = &mut out.state;
        match (streaming, measured) {
            (true, Some(m)) => {
                let mut input = *inputs;
                input.q = Vector6::from(m.q);
                // A link fault holds the controller like a system fault, so
                // it decelerates and needs a fresh deadman press after.
                input.system_fault = inputs.system_fault || self.host.fault().is_some();
                let o = self.controller.step(&input);
                if let Some(f) = o.fault {
                    self.host.latch(LinkFault::Controller(f));
                }
                fill_from_controller(state, &o);
            }
            _ => {
                let q = measured.map_or(*self.controller.q_cmd(), |m| Vector6::from(m.q));
                let (pose, _) = self.controller.mrf_pose(&q);
                state.q_cmd = (*self.controller.q_cmd()).into();
                state.qd_cmd = [0.0; JOINTS];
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
                let faulted = inputs.system_fault
                    || self.host.fault().is_some()
                    || self.controller.fault().is_some();
                state.status = status::HOLDING | if faulted { status::FAULT } else { 0 };
            }
        }
        if !streaming {
            state.status |= SlaveState::STATUS_LINK_DOWN;
        }
        let (q, qd) = measured.map_or(([0.0; JOINTS], [0.0; JOINTS]), |m| (m.q, m.qd));
        state.q = q;
        state.qd = qd;
        let stats = self.host.decoder_stats();
        state.crc_errors = saturate(stats.crc_errors);
        state.framing_errors = saturate(stats.framing_errors);
        state.sequence_errors = saturate(stats.seq_errors());

        let q_cmd: [f64; JOINTS] = (*self.controller.q_cmd()).into();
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
