//! The process shell: [`ScriptPlayer`] under the harness, publishing
//! `teleop/<slave>/command`.
//!
//! - **lockstep**: triggered by the sim's clock (`sim/truth` by default,
//!   `hw/jr3/raw` with `--trigger jr3`): for every tick k the sim publishes,
//!   the command of tick k, stamped k.
//! - **realtime**: a periodic source at the service's configured rate; tick
//!   counts base-rate periods since start, so script time is wall time.

use anyhow::{Context, anyhow};
use reflex_msgs::{Jr3Raw, SimTruth, TeleopCommand};
use reflex_runtime::config::Invocation;
use reflex_runtime::harness::{
    HarnessOptions, Runner, Service, ServiceError, StepContext, Trigger,
};
use reflex_runtime::{ClockMode, Publisher, Subscriber};
use reflex_scenario::Scenario;

use crate::player::ScriptPlayer;

/// Which sim channel paces the script in lockstep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepTrigger {
    /// `sim/truth` (default).
    Truth,
    /// `hw/jr3/raw`.
    Jr3,
}

// Built once at start-up; the size difference costs nothing per cycle.
#[allow(clippy::large_enum_variant)]
enum TriggerInput {
    Truth(Subscriber<SimTruth>),
    Jr3(Subscriber<Jr3Raw>),
}

/// The script service: one command per step.
pub struct ScriptService {
    player: ScriptPlayer,
    out: Publisher<TeleopCommand>,
    trigger: Option<TriggerInput>,
    period_ns: u64,
    last_segment: Option<Option<usize>>,
}

impl ScriptService {
    /// Ports on `runner`'s node; in lockstep it subscribes to `trigger`.
    pub fn new(
        runner: &Runner,
        player: ScriptPlayer,
        trigger: LockstepTrigger,
    ) -> Result<Self, ServiceError> {
        let node = runner.node();
        let trigger = match node.clock() {
            ClockMode::Realtime => None,
            ClockMode::Lockstep => Some(match trigger {
                LockstepTrigger::Truth => TriggerInput::Truth(Subscriber::new(node)?),
                LockstepTrigger::Jr3 => TriggerInput::Jr3(Subscriber::new(node)?),
            }),
        };
        Ok(Self {
            player,
            out: Publisher::new(node)?,
            trigger,
            period_ns: node.context().tick_period_ns(),
            last_segment: None,
        })
    }
}

impl Service for ScriptService {
    fn trigger(&mut self) -> Trigger<'_> {
        match &mut self.trigger {
            None => Trigger::Periodic,
            Some(TriggerInput::Truth(s)) => Trigger::Input(s),
            Some(TriggerInput::Jr3(s)) => Trigger::Input(s),
        }
    }

    fn idle(&mut self) -> Result<(), ServiceError> {
        self.out.update_connections();
        Ok(())
    }

    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        let command = self.player.command_at(cx.tick(), self.period_ns);
        if self.last_segment != Some(command.segment) {
            // Only on a segment change: a log line per segment, not per tick.
            match command.segment {
                Some(i) => tracing::info!(tick = cx.tick(), segment = i, "script segment starts"),
                None => tracing::info!(tick = cx.tick(), "script ended: deadman released"),
            }
            self.last_segment = Some(command.segment);
        }
        self.out.publish(cx.stamp(), |c| command.fill(c))?;
        Ok(())
    }

    fn lost_samples(&self) -> u64 {
        match &self.trigger {
            None => 0,
            Some(TriggerInput::Truth(s)) => s.lost_samples(),
            Some(TriggerInput::Jr3(s)) => s.lost_samples(),
        }
    }
}

/// The service's own arguments (after the supervisor's): `--trigger truth|jr3`.
pub fn parse_trigger(rest: &[String]) -> anyhow::Result<LockstepTrigger> {
    let mut trigger = LockstepTrigger::Truth;
    let mut it = rest.iter();
    while let Some(a) = it.next() {
        let value = match (a.as_str(), a.strip_prefix("--trigger=")) {
            ("--trigger", _) => it
                .next()
                .ok_or_else(|| anyhow!("--trigger: expected `truth` or `jr3` after it"))?
                .as_str(),
            (_, Some(v)) => v,
            (other, None) => return Err(anyhow!("reflex-script: unknown argument `{other}`")),
        };
        trigger = match value {
            "truth" => LockstepTrigger::Truth,
            "jr3" => LockstepTrigger::Jr3,
            v => return Err(anyhow!("--trigger: expected `truth` or `jr3`, got `{v}`")),
        };
    }
    Ok(trigger)
}

/// `reflex service script`: plays the `[command]` table of `--scenario FILE`.
/// Logging is the caller's (the `reflex` dispatcher sets it up).
pub fn run(inv: &Invocation) -> anyhow::Result<()> {
    let scenario = inv
        .scenario
        .as_ref()
        .ok_or_else(|| anyhow!("reflex-script: needs --scenario FILE (its [command] table)"))?;
    let script = Scenario::load(scenario)?.script()?.clone();
    let trigger = parse_trigger(&inv.rest)?;
    let (config, clock) = inv.load()?;
    let options = HarnessOptions::from_config(&config, clock, &inv.name)?;
    let mut runner = Runner::new(options)?;
    tracing::info!(
        scenario = %scenario.display(),
        segments = script.segments.len(),
        duration_s = script.duration_s(),
        "script loaded"
    );
    let mut service = ScriptService::new(&runner, ScriptPlayer::new(script), trigger)?;
    runner
        .run(&mut service)
        .with_context(|| format!("service `{}`", inv.name))?;
    Ok(())
}
