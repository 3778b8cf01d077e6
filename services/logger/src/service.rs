//! The logger process: subscribes to every registry channel and records,
//! under the service harness like every other service ([`Trigger::Any`] over
//! its inputs: a step records what every channel holds), until asked to stop;
//! then finishes the file. The harness sends its heartbeat on
//! `system/health/<name>`, with the samples it saw lost (seq gaps).

use crate::events::{self, EventTracker};
use crate::inputs::{Derive, Input, InputError, Sink, TimeBase, TypedInput, ViewTopics};
use crate::recorder::{DEFAULT_CHUNK_PERIOD, RecordError, Recorder};
use crate::records::{self, Rec, Recordable};
use crate::ros2::{JointState, PoseStamped, RosMessage, TfMessage, TwistStamped, WrenchStamped};
use crate::tf::{TfError, TfTree};
use crate::views::{MasterViews, SlaveViews};
use reflex_kinematics::arm::ArmSpec;
use reflex_msgs::registry::ChannelSpec;
use reflex_msgs::{
    ChannelKind, FreflexIo, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque, MotorCommand,
    SimTruth, SlaveState, SystemState, TeleopCommand, Wrench,
};
use reflex_runtime::channel::{ChannelError, Subscriber};
use reflex_runtime::config::RecordingLoss;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger, TriggerInput, TriggerSet,
};
use reflex_runtime::node::{NodeError, SystemContext, SystemNode};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// At most this many samples are taken from one channel before the next
/// channel's turn, so a busy channel cannot starve (and, in lockstep,
/// block) the others.
const BATCH: usize = 64;
/// Spacing of one arm's `/tf` messages in sample time.
pub const TF_PERIOD_NS: u64 = 10_000_000;

/// Why the logger could not record.
#[derive(Debug, thiserror::Error)]
pub enum LoggerError {
    /// The logger's node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A channel could not be opened or read.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// The recording could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The `/tf` tree could not be built from the arm files.
    #[error(transparent)]
    Tf(#[from] TfError),
    /// A message schema could not be generated.
    #[error("schema of {type_name}: {source}")]
    Schema {
        /// The schema's type.
        type_name: &'static str,
        /// Why it failed.
        source: crate::msgdef::MsgDefError,
    },
    /// The harness failed (other than by a channel or node).
    #[error(transparent)]
    Harness(ServiceError),
    /// The recording could not be finished (the reason was reported when
    /// the harness shut the logger down).
    #[error("recording {path}: could not be finished: {reason}")]
    Finish {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Bad arguments or files, described by the message.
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

impl From<ServiceError> for LoggerError {
    /// The logger's own errors come back out of the harness as they went in.
    fn from(e: ServiceError) -> Self {
        match e {
            ServiceError::Channel(c) => LoggerError::Channel(c),
            ServiceError::Node(n) => LoggerError::Node(n),
            ServiceError::Other(other) => match other.downcast::<LoggerError>() {
                Ok(e) => *e,
                Err(other) => LoggerError::Harness(ServiceError::Other(other)),
            },
            e => LoggerError::Harness(e),
        }
    }
}

impl From<LoggerError> for ServiceError {
    fn from(e: LoggerError) -> Self {
        match e {
            LoggerError::Channel(c) => ServiceError::Channel(c),
            LoggerError::Node(n) => ServiceError::Node(n),
            LoggerError::Harness(h) => h,
            e => ServiceError::Other(Box::new(e)),
        }
    }
}

/// What to record and where.
pub struct RecordingPlan {
    /// The system to record.
    pub context: SystemContext,
    /// This logger's service name (node `reflex-<name>`, heartbeat channel).
    pub name: String,
    /// Services whose `system/health/<service>` channels are recorded.
    pub services: Vec<String>,
    /// The slave's arm file, for its `/tf` frames.
    pub slave_arm: Option<ArmSpec>,
    /// The master's arm file, for its `/tf` frames.
    pub master_arm: Option<ArmSpec>,
    /// The MCAP file to write.
    pub path: PathBuf,
    /// Longest a message waits in memory before its chunk is written.
    pub chunk_period: Duration,
    /// Written into the file's `reflex` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// What a recording lost to a failed write is to the run
    /// (`[logger] on_write_error`).
    pub on_write_error: RecordingLoss,
    /// Recorded time per part (`[logger] part_s`); `None`: one file.
    pub part_span: Option<Duration>,
}

impl RecordingPlan {
    /// A plan recording every channel of `context` into `path`, no health
    /// channels, no arms, default chunk period, no metadata.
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
            on_write_error: RecordingLoss::default(),
            part_span: None,
        }
    }
}

/// Per-topic message counts of a finished recording.
#[derive(Debug, Clone, Default)]
pub struct RecordingSummary {
    /// The file it ended in (its last part).
    pub path: PathBuf,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Samples lost on all inputs (seq gaps).
    pub lost_samples: u64,
    /// Why the recording stopped early (a failed write), if it did: the
    /// file holds what came before, up to its last complete chunk.
    pub lost: Option<String>,
}

/// The logger: its harness [`Runner`] and the recording it steps.
pub struct Logger {
    runner: Runner,
    recording: Recording,
}

/// Every recorded channel, as the harness's trigger set.
struct Inputs(Vec<Box<dyn Input>>);

impl TriggerSet for Inputs {
    fn get(&mut self, index: usize) -> Option<&mut dyn TriggerInput> {
        self.0.get_mut(index).map(|i| i.trigger_input())
    }
}

/// The logger as a harness service: inputs, the file and its views.
struct Recording {
    inputs: Inputs,
    /// The recording's name: its parts are this and its continuations.
    base: PathBuf,
    sink: Sink,
    /// Set once the file is finished.
    summary: Option<RecordingSummary>,
    /// Why finishing the file failed, if it did.
    finish_failed: Option<String>,
    /// What a lost recording is to the run.
    on_write_error: RecordingLoss,
    /// Why the recording was lost (a failed write), once it was: reported in
    /// every step's heartbeat from then on, as a warning or a fault.
    lost: Option<String>,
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
    /// Creates the harness (node, heartbeat), the file (header, schemas,
    /// channels) and every subscriber. Installs no signal handlers: [`crate::run`]
    /// does, tests do not.
    pub fn new(plan: RecordingPlan) -> Result<Logger, LoggerError> {
        // A Trigger::Any service has no deadline: the rate only names the
        // pace its samples come at (the system's base rate).
        let rate_hz = plan.context.tick_rate_hz;
        let mut options = HarnessOptions::new(plan.name.clone(), plan.context.clone(), rate_hz);
        options.handle_signals = false;
        let runner = Runner::new(options)?;
        let recording = Recording::new(runner.node(), plan)?;
        Ok(Logger { runner, recording })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        self.recording.sink.recorder.path()
    }

    /// Samples lost on all inputs so far (seq gaps).
    pub fn lost_samples(&self) -> u64 {
        self.recording.lost_samples()
    }

    /// Records under the harness until a stop request (SIGINT/SIGTERM) or
    /// `stop()`, then records what was already delivered, finishes the file
    /// and sends the last heartbeat (flagged stopping).
    pub fn run_until(&mut self, stop: impl Fn() -> bool) -> Result<(), LoggerError> {
        self.runner.run_until(&mut self.recording, &stop)?;
        Ok(())
    }

    /// The summary of the finished file (finishing it now if
    /// [`Logger::run_until`] never ran).
    pub fn finish(mut self) -> Result<RecordingSummary, LoggerError> {
        self.recording.finish_file()?;
        if let Some(reason) = self.recording.finish_failed.take() {
            return Err(LoggerError::Finish {
                path: self.path().to_path_buf(),
                reason,
            });
        }
        let summary = self.recording.summary.take().unwrap_or_default();
        match &summary.lost {
            None => tracing::info!(
                path = %summary.path.display(),
                lost_samples = summary.lost_samples,
                "recording finished"
            ),
            Some(why) => tracing::warn!(
                path = %summary.path.display(),
                reason = %why,
                "recording ended early: the file holds what came before the failed write"
            ),
        }
        Ok(summary)
    }
}

impl Recording {
    /// Creates the file (header, schemas, channels) and every subscriber on `node`.
    fn new(node: &SystemNode, plan: RecordingPlan) -> Result<Recording, LoggerError> {
        // A file already there is an earlier logger's of this run (`reflex up`
        // clears the name before a run): keep it, continue in the next part.
        let path = reflex_runtime::recording_files::next_free(&plan.path);
        if path != plan.path {
            tracing::warn!(
                earlier = %plan.path.display(),
                path = %path.display(),
                "recording continues in a new part: an earlier logger of this run left the file"
            );
        }
        let mut recorder = Recorder::create(&path, plan.chunk_period)?;
        recorder.set_part_span(plan.part_span);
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
                ChannelKind::FreflexIo => add_input::<FreflexIo>(node, r, i, None, 0)?,
                ChannelKind::MotorCommand => add_input::<MotorCommand>(node, r, i, None, 0)?,
                ChannelKind::Jr3Raw => add_input::<Jr3Raw>(node, r, i, None, 0)?,
                ChannelKind::MasterState => add_input::<MasterState>(node, r, i, None, 0)?,
                ChannelKind::MasterTorque => add_input::<MasterTorque>(node, r, i, None, 0)?,
                ChannelKind::TeleopCommand => add_input::<TeleopCommand>(node, r, i, None, 0)?,
                ChannelKind::SlaveWrench => add_input::<Wrench>(node, r, i, None, 0)?,
                ChannelKind::SlaveState => add_input::<SlaveState>(node, r, i, None, 0)?,
                ChannelKind::SystemState => add_input::<SystemState>(node, r, i, None, 0)?,
                ChannelKind::SimTruth => add_input::<SimTruth>(node, r, i, None, 0)?,
                ChannelKind::Jr3Command => add_input::<Jr3Command>(node, r, i, None, 0)?,
                ChannelKind::Health => {
                    for (index, service) in plan.services.iter().enumerate() {
                        add_input::<Health>(node, r, i, Some(service), index)?;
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
        tracing::info!(
            path = %path.display(),
            channels = inputs.len(),
            "recording"
        );
        Ok(Recording {
            inputs: Inputs(inputs),
            base: plan.path,
            sink: Sink {
                recorder,
                topics,
                slave: SlaveViews::new(slave),
                master: MasterViews::new(master),
                tf,
                events: EventTracker::new(plan.services.len()),
                time_base: TimeBase::for_clock(node.clock()),
                time: 0,
                now: Instant::now(),
            },
            summary: None,
            finish_failed: None,
            on_write_error: plan.on_write_error,
            lost: None,
        })
    }

    fn lost_samples(&self) -> u64 {
        self.inputs.0.iter().map(|i| i.lost_samples()).sum()
    }

    /// One pass over every input (at most [`BATCH`] samples each), then the
    /// chunk is written if due. Once the recording is lost the inputs are
    /// still drained (in lockstep a full reader would hold every publisher
    /// back), and their samples dropped.
    fn record_pass(&mut self) -> Result<(), LoggerError> {
        self.sink.now = Instant::now();
        let mut failed = None;
        for input in &mut self.inputs.0 {
            match input.drain(&mut self.sink, BATCH) {
                Ok(_) => {}
                // Once lost, writes are no-ops: the first error is the one.
                Err(InputError::Record(e)) => {
                    failed.get_or_insert(e);
                }
                Err(e) => return Err(e.into()),
            }
        }
        if let Some(e) = failed {
            self.on_record_error(e)?;
        }
        let flushed = self.sink.recorder.flush_if_due(Instant::now());
        flushed.or_else(|e| self.on_record_error(e))?;
        self.roll_if_due()
    }

    /// Continues in the next part once this one spans its recorded time.
    fn roll_if_due(&mut self) -> Result<(), LoggerError> {
        if !self.sink.recorder.part_due() {
            return Ok(());
        }
        let finished = self.sink.recorder.path().to_path_buf();
        let next = reflex_runtime::recording_files::next_free(&self.base);
        match self.sink.recorder.roll(&next) {
            Ok(()) => {
                tracing::info!(
                    finished = %finished.display(),
                    path = %next.display(),
                    "recording continues in the next part"
                );
                Ok(())
            }
            Err(e) => self.on_record_error(e),
        }
    }

    /// A failed write loses the recording, not the logger: it is noted once
    /// (`lost`) and reported from then on; any other error ends the logger.
    fn on_record_error(&mut self, e: RecordError) -> Result<(), LoggerError> {
        if !matches!(e, RecordError::Lost { .. }) {
            return Err(e.into());
        }
        let reason = e.to_string();
        let messages: u64 = self.sink.recorder.counts().map(|(_, n)| n).sum();
        tracing::error!(
            path = %self.sink.recorder.path().display(),
            error = %reason,
            kept_bytes = self.sink.recorder.complete_bytes(),
            messages_written = messages,
            on_write_error = ?self.on_write_error,
            "recording lost: the logger stays up and records nothing more"
        );
        self.lost = Some(reason);
        Ok(())
    }

    /// Writes the summary and index once; later calls do nothing.
    fn finish_file(&mut self) -> Result<(), LoggerError> {
        if self.summary.is_some() {
            return Ok(());
        }
        self.summary = Some(RecordingSummary {
            path: self.sink.recorder.path().to_path_buf(),
            messages: self
                .sink
                .recorder
                .counts()
                .map(|(t, n)| (t.to_string(), n))
                .collect(),
            lost_samples: self.lost_samples(),
            lost: self.lost.clone(),
        });
        if let Err(e) = self.sink.recorder.finish() {
            self.finish_failed = Some(e.to_string());
            return Err(e.into());
        }
        Ok(())
    }
}

impl Service for Recording {
    fn trigger(&mut self) -> Trigger<'_> {
        Trigger::Any(&mut self.inputs)
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        self.record_pass()?;
        // A lasting condition: reported every step (the harness holds a
        // report for 250 ms), so a fault stays active and a reset is refused
        // until the operator stops the logger or the run ends.
        if let Some(reason) = &self.lost {
            match self.on_write_error {
                RecordingLoss::Warning => cx.report_warning(reason),
                RecordingLoss::Fault => cx.report_fault(reason),
            }
        }
        Ok(())
    }

    /// Chunks are written on time also while no sample arrives.
    fn idle(&mut self) -> Result<(), ServiceError> {
        let flushed = self.sink.recorder.flush_if_due(Instant::now());
        flushed.or_else(|e| self.on_record_error(e))?;
        Ok(self.roll_if_due()?)
    }

    fn lost_samples(&self) -> u64 {
        Recording::lost_samples(self)
    }

    /// Finishes the file whatever ended the run: what was recorded stays readable.
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        Ok(self.finish_file()?)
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
    let tf_static = recorder.add_latched_topic("/tf_static", TfMessage::SCHEMA_NAME, &tf)?;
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
        tf_static,
        events: add("/system/events".into(), events::SCHEMA_NAME, &ev)?,
    })
}
