//! The process shell: [`Jr3Reader`] under the harness. Triggered by the
//! sensor (the sim's `hw/jr3/raw`), reads `slave/<slave>/state` as a latest
//! value for ᶜT_M (never as an input of the tick: merlin-link, stepping at a
//! divided rate, itself waits for this reader's wrench in lockstep; a device
//! service never reads `sim/*`, which real hardware lacks), obeys
//! `slave/<slave>/jr3_command`
//! (`reflex tare`: a tare starts at the tick the command is seen), publishes
//! `slave/<slave>/wrench` with `tick` and `source_stamp_ns` of the raw
//! sample, and reports a fault
//! to the harness (heartbeat `last_fault`) when a sample is stale,
//! saturated, stuck, flagged by the board or refused.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use reflex_jr3::{Jr3Config, Jr3Frames, Jr3Pipeline};
use reflex_kinematics::ArmSpec;
use reflex_msgs::{Jr3Command, SlaveState, Wrench, WrenchStatus};
use reflex_runtime::config::{Invocation, arm_file_name, file_beside};
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::{Publisher, Stamp, Subscriber, SystemNode};

use crate::pose::{PoseOrigin, PoseSource};
use crate::reader::{CommandOutcome, Jr3Reader, ReaderFault, ReaderOutput};
use crate::sensor::{ForceSensor, SensorError, SimJr3};

/// A slave state this much older than the raw sample is not used for ᶜT_M, s.
pub const MAX_POSE_AGE_S: f64 = 0.05;

/// The reader's own arguments (after the supervisor's):
/// `[--jr3 FILE] [--arm FILE] [--tare-at-tick N]...`.
#[derive(Debug, Clone, PartialEq, Default, clap::Parser)]
#[command(
    name = "reflex-jr3-reader",
    no_binary_name = true,
    disable_help_flag = true
)]
pub struct ReaderArgs {
    /// Default: `jr3.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub jr3: Option<PathBuf>,
    /// Default: `arms/<slave>.toml` beside the system config.
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
    /// Ticks at which a tare (re)starts, besides the start-up one of `jr3.toml`.
    #[arg(long = "tare-at-tick", value_name = "TICK")]
    pub tare_ticks: Vec<u64>,
}

impl ReaderArgs {
    /// Parses the service's own arguments (`Invocation::rest`).
    pub fn parse(rest: &[String]) -> anyhow::Result<Self> {
        <Self as clap::Parser>::try_parse_from(rest).map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// The JR3 config and the arm file, defaults resolved beside
    /// `system_config` for the instance `slave`.
    pub fn files(&self, system_config: &Path, slave: &str) -> (PathBuf, PathBuf) {
        (
            file_beside(system_config, self.jr3.as_ref(), "jr3.toml"),
            file_beside(system_config, self.arm.as_ref(), arm_file_name(slave)),
        )
    }
}

/// The initial joint angles (rad): the scenario's `world.merlin.initial_q_deg`,
/// else `reflex_scenario::DEFAULT_INITIAL_Q_DEG`, from the same typed parse
/// of the whole scenario as every other service.
pub fn initial_q_from_scenario(path: Option<&Path>) -> anyhow::Result<[f64; 6]> {
    let world = match path {
        Some(p) => reflex_scenario::Scenario::load(p)?.world,
        None => reflex_scenario::WorldConfig::default(),
    };
    Ok(world.merlin.initial_q_rad)
}

/// Loads `jr3.toml` and the arm file and builds the reader and its pose
/// source; `rate_hz` is the service's sample rate (must match the filter's).
pub fn build_reader(
    jr3_path: &Path,
    arm_path: &Path,
    rate_hz: f64,
    initial_q: [f64; 6],
    tare_ticks: Vec<u64>,
) -> anyhow::Result<(Jr3Reader, PoseSource)> {
    let jr3_origin = jr3_path.display().to_string();
    let text = std::fs::read_to_string(jr3_path)
        .with_context(|| format!("{jr3_origin}: cannot read the JR3 config"))?;
    let config = Jr3Config::from_toml_str(&text, &jr3_origin)?;
    let fs = config.filter.sample_rate_hz;
    if (fs - rate_hz).abs() > 1e-6 * rate_hz {
        return Err(anyhow!(
            "{jr3_origin}: filter.sample_rate_hz = {fs} Hz, but the JR3 reader runs at \
             {rate_hz} Hz (the service's rate): the filter would have the wrong cutoff"
        ));
    }
    let arm_origin = arm_path.display().to_string();
    let text = std::fs::read_to_string(arm_path)
        .with_context(|| format!("{arm_origin}: cannot read the arm file"))?;
    let arm = ArmSpec::from_toml_str(&text, &arm_origin)?;
    let frames = Jr3Frames::from_arm(&arm)?;
    let pipeline = Jr3Pipeline::new(&config, frames, &jr3_origin)?;
    let max_age_ticks = (MAX_POSE_AGE_S * rate_hz).ceil() as u64;
    let pose = PoseSource::new(&arm, initial_q, max_age_ticks)?;
    let reader = Jr3Reader::new(pipeline, tare_ticks).with_stuck_after(config.stuck_after_samples);
    Ok((reader, pose))
}

/// The reader service over any [`ForceSensor`].
pub struct Jr3ReaderService<S: ForceSensor> {
    sensor: S,
    reader: Jr3Reader,
    pose: PoseSource,
    state: Subscriber<SlaveState>,
    commands: Subscriber<Jr3Command>,
    out: Publisher<Wrench>,
    last_fault: Option<ReaderFault>,
    last_origin: Option<PoseOrigin>,
    skipped: u64,
    /// Where each new bias is saved for a restarted reader (none outside a run).
    bias_file: Option<PathBuf>,
    saved_completions: u64,
}

impl<S: ForceSensor> Jr3ReaderService<S> {
    /// Its ports on `node` (`slave/<slave>/state`, `…/jr3_command`, `…/wrench`).
    pub fn new(
        node: &SystemNode,
        sensor: S,
        reader: Jr3Reader,
        pose: PoseSource,
    ) -> Result<Self, ServiceError> {
        Ok(Self {
            sensor,
            reader,
            pose,
            state: Subscriber::new(node)?,
            commands: Subscriber::new(node)?,
            out: Publisher::new(node)?,
            last_fault: None,
            last_origin: None,
            skipped: 0,
            bias_file: None,
            saved_completions: 0,
        })
    }

    /// Keeps the bias of this run in `file`: restores the one an earlier
    /// reader of the run saved there (no start-up tare then: the arm may be
    /// loaded), and saves every new one.
    pub fn keep_bias_in(&mut self, file: PathBuf) -> anyhow::Result<()> {
        if let Some(saved) = crate::bias_store::load(&file)? {
            self.reader
                .restore_tare(nalgebra::Vector6::from(saved.bias));
            tracing::warn!(
                file = %file.display(),
                tare_tick = saved.tick,
                "restarted during the run: the bias of the run's tare is restored, no new tare \
                 (the arm may be loaded)"
            );
        }
        self.saved_completions = self.reader.pipeline().tare().completions();
        self.bias_file = Some(file);
        Ok(())
    }

    /// Saves a bias that changed since the last save. File I/O on the step
    /// path, but only at the end of a tare (start-up or `reflex tare`).
    fn save_new_bias(&mut self, tick: u64) {
        let tare = self.reader.pipeline().tare();
        if tare.completions() == self.saved_completions || !tare.is_tared() {
            return;
        }
        self.saved_completions = tare.completions();
        if let Some(file) = &self.bias_file
            && let Err(e) = crate::bias_store::save(file, tick, tare.bias())
        {
            tracing::warn!(error = %e, "a restarted reader would tare again");
        }
    }

    /// The pure reader, to adjust it (tests).
    pub fn reader_mut(&mut self) -> &mut Jr3Reader {
        &mut self.reader
    }

    /// The pure reader (its tare and command counts).
    pub fn reader(&self) -> &Jr3Reader {
        &self.reader
    }
}

/// `slave/<slave>/wrench` of one sample (all but the header).
pub fn fill_wrench(w: &mut Wrench, out: &ReaderOutput, tare_commanded: bool) {
    w.s = out.s;
    w.mrf = out.mrf;
    w.crf = out.crf;
    w.status = out.status
        | if tare_commanded {
            WrenchStatus::TARE_COMMANDED.bits()
        } else {
            0
        };
}

/// Applies every pending `Jr3Command` before the sample of `tick`, so a
/// tare starts at this tick (as `--tare-at-tick` does); true when one of
/// them was a tare (flagged `TARE_COMMANDED` in this tick's wrench).
fn obey_commands(
    commands: &mut Subscriber<Jr3Command>,
    reader: &mut Jr3Reader,
    tick: u64,
) -> Result<bool, ServiceError> {
    let mut tared = false;
    commands.drain(|c| match reader.command(c.command) {
        CommandOutcome::Tare { loaded: None } => {
            tared = true;
            tracing::info!(tick, "tare on command");
        }
        CommandOutcome::Tare {
            loaded: Some((axis, value)),
        } => {
            tared = true;
            tracing::warn!(
                tick,
                axis = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"][axis],
                value,
                "tare on command while the sensor reads a load (the arm should be \
                 unloaded): the new bias will hold it; taring anyway"
            );
        }
        CommandOutcome::Refused(value) => {
            tracing::warn!(
                tick,
                command = value,
                "JR3 command {value} refused: unknown (expected {} = TARE)",
                Jr3Command::TARE
            );
        }
    })?;
    Ok(tared)
}

impl<S: ForceSensor> Service for Jr3ReaderService<S> {
    fn trigger(&mut self) -> Trigger<'_> {
        self.sensor.trigger()
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.out.update_connections();
        // Keep the state drained while waiting (lockstep publishers wait for
        // full subscribers).
        self.state.latest()?;
        Ok(())
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        // The harness steps once the sample of this tick is next; older ones
        // (a realtime catch-up) are skipped on the way.
        let raw = loop {
            match self.sensor.read() {
                Ok(r) if r.tick < cx.tick() => self.skipped += 1,
                Ok(r) => break r,
                Err(SensorError::NoSample) => return Ok(()),
                Err(SensorError::Channel(e)) => return Err(e.into()),
            }
        };
        let tare_commanded = obey_commands(&mut self.commands, &mut self.reader, raw.tick)?;
        // Latest value only: waiting for a state of this tick would deadlock
        // lockstep (merlin-link waits for this tick's wrench).
        let state = self.state.latest()?.copied();
        let (crf_from_mrf, origin) = self.pose.select(raw.tick, state.as_ref());
        if self.last_origin != Some(origin) {
            tracing::info!(tick = raw.tick, ?origin, "MRF pose source");
            self.last_origin = Some(origin);
        }
        let out =
            self.reader
                .step_after_own_stall(&raw, cx.now_ns(), cx.own_stall_ns(), &crf_from_mrf);
        self.save_new_bias(raw.tick);
        if let Some(f) = out.fault {
            cx.report_fault(f.reason());
            if self.last_fault != Some(f) {
                tracing::warn!(tick = raw.tick, age_s = out.age_s, fault = ?f, "{}", f.reason());
            }
        }
        self.last_fault = out.fault;
        let stamp = Stamp {
            tick: raw.tick,
            stamp_ns: cx.stamp().stamp_ns,
            source_stamp_ns: raw.stamp_ns,
        };
        self.out
            .publish(stamp, |w| fill_wrench(w, &out, tare_commanded))?;
        Ok(())
    }

    fn lost_samples(&self) -> u64 {
        self.sensor.lost_samples() + self.skipped
    }
}

/// The reader and its pose source as `reflex service jr3-reader` builds
/// them for `inv` (its own arguments, the system config, the scenario's
/// initial pose), with the harness options of its service entry.
pub fn load_reader(inv: &Invocation) -> anyhow::Result<(Jr3Reader, PoseSource, HarnessOptions)> {
    let args = ReaderArgs::parse(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let (jr3, arm) = args.files(&config.path, &config.instances.slave);
    let initial_q = initial_q_from_scenario(inv.scenario.as_deref())?;
    let (reader, pose) = build_reader(&jr3, &arm, options.rate_hz, initial_q, args.tare_ticks)?;
    Ok((reader, pose, options))
}

/// `reflex service jr3-reader`. Logging is the caller's (the `reflex`
/// dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let (reader, pose, options) = load_reader(inv)?;
    let mut runner = Runner::new(options)?;
    let sensor = SimJr3::new(runner.node())?;
    let mut service = Jr3ReaderService::new(runner.node(), sensor, reader, pose)?;
    if let Some(dir) = &inv.run_dir {
        service.keep_bias_in(crate::bias_store::path(dir, &inv.name))?;
    }
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}
