//! One subscriber per recorded channel, and what each sample type adds to
//! the recording beside its own topic (the standard views, `/tf`, events).

use crate::events::EventTracker;
use crate::recorder::{RecordError, Recorder, TopicId};
use crate::records::{Rec, Recordable};
use crate::tf::{TfOut, TfTree};
use crate::views::{MasterViews, SlaveViews};
use reflex_msgs::{
    FreflexIo, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque, MotorCommand, Sample,
    SimTruth, SlaveState, SystemState, TeleopCommand, Wrench,
};
use reflex_runtime::channel::{ChannelError, Subscriber};
use reflex_runtime::{ClockMode, TriggerInput};
use serde::Serialize;
use std::time::Instant;

/// Topics of the derived views (docs/architecture.md §8 table).
#[derive(Debug, Clone, Copy)]
pub struct ViewTopics {
    /// `/slave/<slave>/joint_states`: measured q (rad) and q̇ (rad/s).
    pub slave_joint_states: TopicId,
    /// `/slave/<slave>/mrf_pose`: MRF pose in CRF (m).
    pub slave_mrf_pose: TopicId,
    /// `/slave/<slave>/wrench_crf`: measured wrench on the environment, CRF axes,
    /// about the MRF origin.
    pub slave_wrench_crf: TopicId,
    /// `/master/<master>/joint_states`: q, q̇ and the latest commanded torque as effort.
    pub master_joint_states: TopicId,
    /// `/master/<master>/grip_pose`: grip pose in World (m).
    pub master_grip_pose: TopicId,
    /// `/teleop/<slave>/twist`: commanded Cartesian rate in CRF.
    pub teleop_twist: TopicId,
    /// `/sim/contact_wrench_crf`: true contact wrench on the tool (sim only).
    pub sim_contact_wrench: TopicId,
    /// `/sim/hand_wrench`: wrench on the operator's hand, World axes (sim only).
    pub sim_hand_wrench: TopicId,
    /// `/tf`: the moving frames (`0 → wrist`) of each arm seen.
    pub tf: TopicId,
    /// `/tf_static` (transient local): the fixed frames of each arm seen, once.
    pub tf_static: TopicId,
    /// `/system/events`: state changes and faults with their reasons.
    pub events: TopicId,
}

/// Everything a sample may write into.
pub struct Sink {
    /// The MCAP file every message is written to.
    pub recorder: Recorder,
    /// Topic ids of the derived views.
    pub topics: ViewTopics,
    /// Reused slave, teleop and sim-truth view messages.
    pub slave: SlaveViews,
    /// Reused master view messages (and the latest commanded torque).
    pub master: MasterViews,
    /// Builds the `/tf` messages from the joint angles.
    pub tf: TfTree,
    /// Turns `system/state` and health samples into `/system/events` entries.
    pub events: EventTracker,
    /// The recording's time base.
    pub time_base: TimeBase,
    /// Time of the sample being handled on [`Sink::time_base`] (ns): its
    /// messages' `log_time`, `publish_time` and header stamps.
    pub time: u64,
    /// Monotonic time of the current recording pass; drives the chunk timer.
    pub now: Instant,
}

/// The one clock of a recording: every message's `log_time`, `publish_time`
/// and the header stamp of its ROS view are the sample's time on it, so the
/// timeline plays at the speed the samples were produced. The reflex types
/// keep their own `stamp_ns` (CLOCK_MONOTONIC in realtime, for latency).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeBase {
    /// Lockstep: physics time, a sample's `stamp_ns` (tick × period) as it is.
    Physics,
    /// Realtime: UTC (CLOCK_REALTIME, ns since the Unix epoch), a sample's
    /// CLOCK_MONOTONIC `stamp_ns` plus this offset (CLOCK_REALTIME −
    /// CLOCK_MONOTONIC, measured when the recording started; a later step of
    /// the wall clock does not move it, so the timeline stays continuous).
    WallClock {
        /// CLOCK_REALTIME − CLOCK_MONOTONIC, ns.
        offset_ns: i64,
    },
}

impl TimeBase {
    /// The time base of a recording of a system on `clock`, measured now.
    pub fn for_clock(clock: ClockMode) -> TimeBase {
        match clock {
            ClockMode::Lockstep => TimeBase::Physics,
            ClockMode::Realtime => {
                let (wall, mono) = (realtime_ns(), reflex_runtime::clock::monotonic_ns());
                TimeBase::WallClock {
                    offset_ns: wall as i64 - mono as i64,
                }
            }
        }
    }

    /// A sample's `stamp_ns` on this time base (ns).
    pub fn time_ns(self, stamp_ns: u64) -> u64 {
        match self {
            TimeBase::Physics => stamp_ns,
            TimeBase::WallClock { offset_ns } => stamp_ns.saturating_add_signed(offset_ns),
        }
    }
}

/// CLOCK_REALTIME now: ns since the Unix epoch.
pub fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_REALTIME always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Sink {
    /// Writes `msg` with `log_time` = `publish_time` = `time`.
    fn view<M: Serialize + ?Sized>(
        recorder: &mut Recorder,
        topic: TopicId,
        time: u64,
        now: Instant,
        msg: &M,
    ) -> Result<(), RecordError> {
        recorder.write(topic, time, time, msg, now)
    }
}

/// What a sample type contributes beyond its own topic.
pub trait Derive: Sample + Recordable {
    /// `index` and `source` identify the channel (the service of a health channel).
    fn derive(&self, _sink: &mut Sink, _index: usize, _source: &str) -> Result<(), RecordError> {
        Ok(())
    }
}

impl Derive for FreflexIo {}
impl Derive for MotorCommand {}
impl Derive for Jr3Raw {}
impl Derive for Jr3Command {}

impl Derive for SlaveState {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        let (t, time, now) = (sink.topics, sink.time, sink.now);
        let r = &mut sink.recorder;
        let js = sink.slave.joint_states(self, time);
        Sink::view(r, t.slave_joint_states, time, now, js)?;
        let pose = sink.slave.mrf_pose(self, time);
        Sink::view(r, t.slave_mrf_pose, time, now, pose)?;
        write_tf(r, &t, time, now, sink.tf.slave_q(&self.q, time))
    }
}

/// Writes what a joint sample added to the frame tree.
fn write_tf(
    r: &mut Recorder,
    t: &ViewTopics,
    time: u64,
    now: Instant,
    out: TfOut<'_>,
) -> Result<(), RecordError> {
    if let Some(fixed) = out.fixed {
        Sink::view(r, t.tf_static, time, now, &fixed)?;
    }
    if let Some(moving) = out.moving {
        Sink::view(r, t.tf, time, now, &moving)?;
    }
    Ok(())
}

impl Derive for Wrench {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        let msg = sink.slave.wrench_crf(self, sink.time);
        let t = sink.topics.slave_wrench_crf;
        Sink::view(&mut sink.recorder, t, sink.time, sink.now, msg)
    }
}

impl Derive for MasterState {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        let (t, time, now) = (sink.topics, sink.time, sink.now);
        let r = &mut sink.recorder;
        let js = sink.master.joint_states(self, time);
        Sink::view(r, t.master_joint_states, time, now, js)?;
        let grip = sink.master.grip_pose(self, time);
        Sink::view(r, t.master_grip_pose, time, now, grip)?;
        write_tf(r, &t, time, now, sink.tf.master_q(&self.q, time))
    }
}

impl Derive for MasterTorque {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        sink.master.note_torque(self);
        Ok(())
    }
}

impl Derive for TeleopCommand {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        let msg = sink.slave.twist(self, sink.time);
        let t = sink.topics.teleop_twist;
        Sink::view(&mut sink.recorder, t, sink.time, sink.now, msg)
    }
}

impl Derive for SimTruth {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        let (t, time, now) = (sink.topics, sink.time, sink.now);
        let r = &mut sink.recorder;
        let contact = sink.slave.contact_wrench(self, time);
        Sink::view(r, t.sim_contact_wrench, time, now, contact)?;
        let hand = sink.slave.hand_wrench(self, time);
        Sink::view(r, t.sim_hand_wrench, time, now, hand)
    }
}

impl Derive for SystemState {
    fn derive(&self, sink: &mut Sink, _: usize, _: &str) -> Result<(), RecordError> {
        if let Some(event) = sink.events.system_state(self, sink.time) {
            tracing::info!(
                kind = %event.kind, from = %event.previous_state, to = %event.state,
                reason = %event.reason, "system event"
            );
            let t = sink.topics.events;
            Sink::view(&mut sink.recorder, t, sink.time, sink.now, &event)?;
        }
        Ok(())
    }
}

impl Derive for Health {
    fn derive(&self, sink: &mut Sink, index: usize, source: &str) -> Result<(), RecordError> {
        if let Some(event) = sink.events.health(index, source, self, sink.time) {
            tracing::info!(service = %source, reason = %event.reason, "service fault recorded");
            let t = sink.topics.events;
            Sink::view(&mut sink.recorder, t, sink.time, sink.now, &event)?;
        }
        Ok(())
    }
}

/// Why recording a channel's samples failed.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Receiving from the channel failed.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// Writing to the recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// A recorded channel, type-erased so the logger can hold them all in one list.
pub trait Input {
    /// The channel's name.
    fn channel(&self) -> &str;
    /// Records up to `max` available samples; returns how many.
    fn drain(&mut self, sink: &mut Sink, max: usize) -> Result<usize, InputError>;
    /// The subscriber as one of the harness's trigger inputs (the logger
    /// steps when any channel holds a sample).
    fn trigger_input(&mut self) -> &mut dyn TriggerInput;
    /// Samples lost on this channel so far (seq gaps).
    fn lost_samples(&self) -> u64;
    /// Samples received so far.
    fn received(&self) -> u64;
}

/// The [`Input`] of a channel of sample type `T`: records each sample on its
/// topic, then what the type derives from it.
pub struct TypedInput<T: Derive> {
    subscriber: Subscriber<T>,
    topic: TopicId,
    index: usize,
    /// Service name of a health channel (else empty).
    source: String,
}

impl<T: Derive> TypedInput<T> {
    /// Records `subscriber`'s samples on `topic`; `index` and `source` are the
    /// health channel's index and service name (`source` empty for other channels).
    pub fn new(subscriber: Subscriber<T>, topic: TopicId, index: usize, source: &str) -> Self {
        TypedInput {
            subscriber,
            topic,
            index,
            source: source.to_string(),
        }
    }
}

impl<T: Derive> Input for TypedInput<T>
where
    for<'a> Rec<'a, T>: Serialize,
{
    fn channel(&self) -> &str {
        self.subscriber.channel()
    }

    fn drain(&mut self, sink: &mut Sink, max: usize) -> Result<usize, InputError> {
        let mut n = 0;
        while n < max {
            let Some(sample) = self.subscriber.try_recv()? else {
                break;
            };
            n += 1;
            if !sink.recorder.recording() {
                // Lost to a failed write: drained, not recorded.
                continue;
            }
            sink.time = sink.time_base.time_ns(sample.header().stamp_ns);
            Sink::view(
                &mut sink.recorder,
                self.topic,
                sink.time,
                sink.now,
                &Rec(&sample),
            )?;
            sample.derive(sink, self.index, &self.source)?;
        }
        Ok(n)
    }

    fn trigger_input(&mut self) -> &mut dyn TriggerInput {
        &mut self.subscriber
    }

    fn lost_samples(&self) -> u64 {
        self.subscriber.lost_samples()
    }

    fn received(&self) -> u64 {
        self.subscriber.received()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_is_physics_time_and_realtime_is_utc() {
        assert_eq!(
            TimeBase::for_clock(ClockMode::Lockstep).time_ns(2_500_000),
            2_500_000
        );
        let base = TimeBase::for_clock(ClockMode::Realtime);
        let mono = reflex_runtime::clock::monotonic_ns();
        let utc = base.time_ns(mono);
        let wall = realtime_ns();
        // A monotonic stamp of now is now in UTC (well after 2020).
        assert!(utc > 1_577_836_800_000_000_000, "{utc}");
        assert!(wall.abs_diff(utc) < 100_000_000, "{wall} vs {utc}");
        // Stamps keep their spacing.
        assert_eq!(base.time_ns(mono + 1_000) - utc, 1_000);
    }
}
