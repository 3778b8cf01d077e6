//! The logger process: subscribes to every registry channel, records until
//! asked to stop, then finishes the file; heartbeats on
//! `system/health/<name>` with the samples it saw lost (seq gaps).

use crate::events::{self, EventTracker};
use crate::inputs::{Derive, Input, InputError, Sink, TypedInput, ViewTopics};
use crate::recorder::{DEFAULT_CHUNK_PERIOD, RecordError, Recorder};
use crate::records::{self, Rec, Recordable};
use crate::ros2::{JointState, PoseStamped, RosMessage, TfMessage, TwistStamped, WrenchStamped};
use crate::tf::{TfError, TfTree};
use crate::views::{MasterViews, SlaveViews};
use reflex_kinematics::arm::ArmSpec;
use reflex_msgs::registry::ChannelSpec;
use reflex_msgs::{
    ChannelKind, FreflexIo, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque, MotorCommand,
    NameText, ReasonText, SimTruth, SlaveState, SystemState, TeleopCommand, Wrench,
};
use reflex_runtime::channel::{ChannelError, Publisher, Stamp, Subscriber};
use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::node::{Clock, NodeError, SystemContext, SystemNode};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Heartbeat period on `system/health/<name>` (DESIGN §3: 100 Hz).
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(10);
/// At most this many samples are taken from one channel before the next
/// channel's turn, so a busy channel cannot starve (and, in lockstep,
/// block) the others.
const BATCH: usize = 64;
/// Longest idle wait before the next pass. Short, because a subscriber only
/// connects to a new publisher when it next receives, and iceoryx2 drops
/// (even in lockstep) what a publisher sends to a not-yet-connected
/// subscriber once its buffer is full.
const IDLE_WAIT: Duration = Duration::from_micros(200);
/// `/tf` spacing in sample time.
pub const TF_PERIOD_NS: u64 = 10_000_000;

#[derive(Debug, thiserror::Error)]
pub enum LoggerError {
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error(transparent)]
    Channel(#[from] ChannelError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Tf(#[from] TfError),
    #[error("schema of {type_name}: {source}")]
    Schema {
        type_name: &'static str,
        source: crate::msgdef::MsgDefError,
    },
    #[error("{0}")]
    Setup(String),
}

impl From<InputError> for LoggerError {
    fn from(e: InputError) -> Self {
        match e {
            InputError::Channel(c) => LoggerError::Channel(c),
            InputError::Record(r) => LoggerError::Record(r),
        }
    }
}

/// What to record and where.
pub struct RecordingPlan {
    pub context: SystemContext,
    /// This logger's service name (node `reflex-<name>`, heartbeat channel).
    pub name: String,
    /// Services whose `system/health/<service>` channels are recorded.
    pub services: Vec<String>,
    pub slave_arm: Option<ArmSpec>,
    pub master_arm: Option<ArmSpec>,
    pub path: PathBuf,
    pub chunk_period: Duration,
    /// Written into the file's `reflex` metadata record.
    pub metadata: BTreeMap<String, String>,
}

impl RecordingPlan {
    pub fn new(context: SystemContext, name: &str, path: PathBuf) -> RecordingPlan {
        RecordingPlan {
            context,
            name: name.to_string(),
            services: Vec::new(),
            slave_arm: None,
            master_arm: None,
            path,
            chunk_period: DEFAULT_CHUNK_PERIOD,
            metadata: BTreeMap::new(),
        }
    }
}

/// Per-topic message counts of a finished recording.
#[derive(Debug, Clone, Default)]
pub struct RecordingSummary {
    pub path: PathBuf,
    pub messages: BTreeMap<String, u64>,
    pub lost_samples: u64,
}

pub struct Logger {
    node: SystemNode,
    health: Publisher<Health>,
    inputs: Vec<Box<dyn Input>>,
    sink: Sink,
    /// Input that delivered last: the idle wait sleeps on its listener, since
    /// the channels of one tick arrive together.
    pacer: Option<usize>,
    next_heartbeat: Instant,
    passes: u64,
    max_pass_ns: u64,
    total_pass_ns: u128,
    fault: ReasonText,
}

fn schema<T: Recordable>() -> Result<String, LoggerError>
where
    for<'a> Rec<'a, T>: Serialize,
{
    records::schema_text::<T>().map_err(|source| LoggerError::Schema {
        type_name: T::SCHEMA_NAME,
        source,
    })
}

fn ros_schema<M: RosMessage>() -> Result<String, LoggerError> {
    M::schema_text().map_err(|source| LoggerError::Schema {
        type_name: M::SCHEMA_NAME,
        source,
    })
}

fn add_input<T: Derive>(
    node: &SystemNode,
    recorder: &mut Recorder,
    inputs: &mut Vec<Box<dyn Input>>,
    service: Option<&str>,
    index: usize,
) -> Result<(), LoggerError>
where
    for<'a> Rec<'a, T>: Serialize,
{
    let spec: &ChannelSpec = T::KIND.spec();
    let channel = spec
        .name(&node.context().instances, service)
        .map_err(ChannelError::from)?;
    let topic = recorder.add_topic(
        &ChannelSpec::mcap_topic(&channel),
        T::SCHEMA_NAME,
        &schema::<T>()?,
    )?;
    let subscriber = Subscriber::<T>::on(node, &channel)?;
    inputs.push(Box::new(TypedInput::new(
        subscriber,
        topic,
        index,
        service.unwrap_or(""),
    )));
    Ok(())
}

impl Logger {
    /// Creates the node, the file (header, schemas, channels) and every subscriber.
    pub fn new(plan: RecordingPlan) -> Result<Logger, LoggerError> {
        let node = SystemNode::new(&plan.context, &plan.name)?;
        let mut recorder = Recorder::create(&plan.path, plan.chunk_period)?;
        if !plan.metadata.is_empty() {
            recorder.write_metadata("reflex", &plan.metadata)?;
        }
        let instances = node.context().instances.clone();
        let (slave, master) = (instances.slave.as_str(), instances.master.as_str());
        let mut inputs: Vec<Box<dyn Input>> = Vec::new();
        for kind in ChannelKind::ALL {
            let r = &mut recorder;
            let i = &mut inputs;
            match kind {
                ChannelKind::FreflexIo => add_input::<FreflexIo>(&node, r, i, None, 0)?,
                ChannelKind::MotorCommand => add_input::<MotorCommand>(&node, r, i, None, 0)?,
                ChannelKind::Jr3Raw => add_input::<Jr3Raw>(&node, r, i, None, 0)?,
                ChannelKind::MasterState => add_input::<MasterState>(&node, r, i, None, 0)?,
                ChannelKind::MasterTorque => add_input::<MasterTorque>(&node, r, i, None, 0)?,
                ChannelKind::TeleopCommand => add_input::<TeleopCommand>(&node, r, i, None, 0)?,
                ChannelKind::SlaveWrench => add_input::<Wrench>(&node, r, i, None, 0)?,
                ChannelKind::SlaveState => add_input::<SlaveState>(&node, r, i, None, 0)?,
                ChannelKind::SystemState => add_input::<SystemState>(&node, r, i, None, 0)?,
                ChannelKind::SimTruth => add_input::<SimTruth>(&node, r, i, None, 0)?,
                ChannelKind::Jr3Command => add_input::<Jr3Command>(&node, r, i, None, 0)?,
                ChannelKind::Health => {
                    for (index, service) in plan.services.iter().enumerate() {
                        add_input::<Health>(&node, r, i, Some(service), index)?;
                    }
                }
            }
        }
        let topics = view_topics(&mut recorder, slave, master)?;
        let tf = TfTree::new(
            plan.slave_arm.as_ref().map(|a| (slave, a)),
            plan.master_arm.as_ref().map(|a| (master, a)),
            TF_PERIOD_NS,
        )?;
        // Channel and schema records go out at once, so even a logger killed
        // before its first sample leaves a file that lists every topic.
        recorder.flush()?;
        let health = Publisher::<Health>::new(&node)?;
        tracing::info!(
            path = %plan.path.display(),
            channels = inputs.len(),
            "recording"
        );
        Ok(Logger {
            node,
            health,
            inputs,
            sink: Sink {
                recorder,
                topics,
                slave: SlaveViews::new(slave),
                master: MasterViews::new(master),
                tf,
                events: EventTracker::new(plan.services.len()),
                log_time: 0,
                now: Instant::now(),
            },
            pacer: None,
            next_heartbeat: Instant::now(),
            passes: 0,
            max_pass_ns: 0,
            total_pass_ns: 0,
            fault: ReasonText::new(),
        })
    }

    pub fn path(&self) -> &Path {
        self.sink.recorder.path()
    }

    /// Samples lost on all inputs so far (seq gaps).
    pub fn lost_samples(&self) -> u64 {
        self.inputs.iter().map(|i| i.lost_samples()).sum()
    }

    /// One pass over every input; returns the samples recorded.
    pub fn poll(&mut self) -> Result<usize, LoggerError> {
        let start = Instant::now();
        self.sink.now = start;
        let mut total = 0;
        for (i, input) in self.inputs.iter_mut().enumerate() {
            let n = input.drain(&mut self.sink, BATCH)?;
            if n > 0 {
                self.pacer = Some(i);
                total += n;
            }
        }
        let now = Instant::now();
        self.sink.recorder.flush_if_due(now)?;
        if total > 0 {
            let ns = now.duration_since(start).as_nanos() as u64;
            self.passes += 1;
            self.max_pass_ns = self.max_pass_ns.max(ns);
            self.total_pass_ns += ns as u128;
        }
        if now >= self.next_heartbeat {
            self.heartbeat(false)?;
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
        }
        Ok(total)
    }

    /// Sleeps until a sample is likely there (the last active channel
    /// notifies) or the next heartbeat/flush is due, at most `IDLE_WAIT`.
    ///
    /// In lockstep the logger never sleeps, it only yields: a publisher that
    /// appears mid-run (a service starting) sends its first ticks within
    /// microseconds, and iceoryx2 drops what exceeds the buffer of a
    /// subscriber that has not yet connected (it connects on its next
    /// receive). Lockstep runs are batch runs, so the spent CPU only slows
    /// them; realtime keeps the short sleep.
    pub fn wait(&mut self) -> Result<(), LoggerError> {
        if self.node.clock() == Clock::Lockstep {
            std::thread::yield_now();
            return Ok(());
        }
        let now = Instant::now();
        let mut timeout = IDLE_WAIT.min(self.next_heartbeat.saturating_duration_since(now));
        if let Some(t) = self.sink.recorder.time_to_flush(now) {
            timeout = timeout.min(t);
        }
        match self.pacer.and_then(|i| self.inputs.get_mut(i)) {
            Some(input) => {
                input.wait(timeout)?;
            }
            None => std::thread::sleep(timeout),
        }
        Ok(())
    }

    /// Records until `stop()` is true, then drains what is left.
    pub fn run_until(&mut self, stop: impl Fn() -> bool) -> Result<(), LoggerError> {
        while !stop() {
            if self.poll()? == 0 {
                self.wait()?;
            }
        }
        // Samples published before the stop request are still recorded.
        while self.poll()? > 0 {}
        Ok(())
    }

    fn heartbeat(&mut self, stopping: bool) -> Result<(), LoggerError> {
        let lost = self.lost_samples();
        let (passes, max, total) = (self.passes, self.max_pass_ns, self.total_pass_ns);
        let mean = if passes == 0 {
            0
        } else {
            (total / passes as u128) as u64
        };
        let fault = self.fault;
        let stamp = Stamp {
            tick: passes,
            stamp_ns: monotonic_ns(),
            source_stamp_ns: 0,
        };
        self.health.publish(stamp, |h| {
            h.pid = std::process::id();
            h.status = if stopping { Health::STATUS_STOPPING } else { 0 }
                | if fault.is_empty() {
                    0
                } else {
                    Health::STATUS_FAULT
                };
            h.cycles = passes;
            h.max_cycle_ns = max;
            h.mean_cycle_ns = mean;
            h.lost_samples = lost;
            h.service = NameText::from_str_truncating(self.node.service());
            h.last_fault = fault;
        })?;
        Ok(())
    }

    /// Writes the summary and index, sends a last "stopping" heartbeat.
    pub fn finish(mut self) -> Result<RecordingSummary, LoggerError> {
        let lost = self.lost_samples();
        let summary = RecordingSummary {
            path: self.path().to_path_buf(),
            messages: self
                .sink
                .recorder
                .counts()
                .map(|(t, n)| (t.to_string(), n))
                .collect(),
            lost_samples: lost,
        };
        let result = self.sink.recorder.finish();
        if let Err(e) = &result {
            self.fault.set(&e.to_string());
        }
        // The supervisor tells a clean stop from a hang by this flag; failing
        // to send it changes nothing for the file.
        let _ = self.heartbeat(true);
        result?;
        tracing::info!(path = %summary.path.display(), lost_samples = lost, "recording finished");
        Ok(summary)
    }
}

fn view_topics(
    recorder: &mut Recorder,
    slave: &str,
    master: &str,
) -> Result<ViewTopics, LoggerError> {
    let js = ros_schema::<JointState>()?;
    let pose = ros_schema::<PoseStamped>()?;
    let wrench = ros_schema::<WrenchStamped>()?;
    let twist = ros_schema::<TwistStamped>()?;
    let tf = ros_schema::<TfMessage>()?;
    let ev = events::schema_text().map_err(|source| LoggerError::Schema {
        type_name: events::SCHEMA_NAME,
        source,
    })?;
    let mut add = |topic: String, name: &str, text: &str| recorder.add_topic(&topic, name, text);
    let topic_js = JointState::SCHEMA_NAME;
    let topic_pose = PoseStamped::SCHEMA_NAME;
    let topic_wrench = WrenchStamped::SCHEMA_NAME;
    Ok(ViewTopics {
        slave_joint_states: add(format!("/slave/{slave}/joint_states"), topic_js, &js)?,
        slave_mrf_pose: add(format!("/slave/{slave}/mrf_pose"), topic_pose, &pose)?,
        slave_wrench_crf: add(format!("/slave/{slave}/wrench_crf"), topic_wrench, &wrench)?,
        master_joint_states: add(format!("/master/{master}/joint_states"), topic_js, &js)?,
        master_grip_pose: add(format!("/master/{master}/grip_pose"), topic_pose, &pose)?,
        teleop_twist: add(
            format!("/teleop/{slave}/twist"),
            TwistStamped::SCHEMA_NAME,
            &twist,
        )?,
        sim_contact_wrench: add("/sim/contact_wrench_crf".into(), topic_wrench, &wrench)?,
        sim_hand_wrench: add("/sim/hand_wrench".into(), topic_wrench, &wrench)?,
        tf: add("/tf".into(), TfMessage::SCHEMA_NAME, &tf)?,
        events: add("/system/events".into(), events::SCHEMA_NAME, &ev)?,
    })
}
