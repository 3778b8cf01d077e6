//! The checks that need the whole scenario or another file, and the
//! warnings: valid scenarios that will not do what they seem to ask.

use std::fmt;

use reflex_config::{ConfigError, Document};
use reflex_kinematics::{ArmSpec, JointLimit};
use reflex_status::{FREFLEX_JOINTS, MERLIN_JOINTS};

use crate::Scenario;
use crate::command::{CommandSource, SegmentCommand};
use crate::world::{FreflexWorldConfig, MerlinConfig, WorldConfig};

/// Every fault must fall inside the run: one at or after `duration_s`
/// would never be injected, and the scenario would pass without testing it.
pub(crate) fn faults_within(
    doc: &Document,
    world: &WorldConfig,
    duration_s: f64,
) -> Result<(), ConfigError> {
    for (i, f) in world.faults.iter().enumerate() {
        if f.at_s >= duration_s {
            return Err(doc.error(
                &format!("world.faults[{i}].at_s"),
                format!(
                    "expected a time before the end of the run (duration_s = {duration_s} s), got {}",
                    f.at_s
                ),
            ));
        }
    }
    Ok(())
}

impl MerlinConfig {
    /// The first start angle outside `limits`: its joint index and what is
    /// wrong (naming `arm_file`, where the limits come from).
    pub fn outside_limits(
        &self,
        limits: &[JointLimit; MERLIN_JOINTS],
        arm_file: &str,
    ) -> Option<(usize, String)> {
        outside(&self.initial_q_rad, limits, arm_file)
    }
}

impl FreflexWorldConfig {
    /// The first start angle outside `limits`: its joint index and what is
    /// wrong (naming `arm_file`, where the limits come from).
    pub fn outside_limits(
        &self,
        limits: &[JointLimit; FREFLEX_JOINTS],
        arm_file: &str,
    ) -> Option<(usize, String)> {
        outside(&self.initial_q, limits, arm_file)
    }
}

fn outside<const N: usize>(
    q0: &[f64; N],
    limits: &[JointLimit; N],
    arm_file: &str,
) -> Option<(usize, String)> {
    (0..N).find(|&j| !limits[j].contains(q0[j])).map(|j| {
        (
            j,
            format!(
                "θ{} = {:.3}° is outside the joint's limits [{:.1}°, {:.1}°] ({arm_file})",
                j + 1,
                q0[j].to_degrees(),
                limits[j].min.to_degrees(),
                limits[j].max.to_degrees(),
            ),
        )
    })
}

/// The engage rule's thresholds (`[safety]` of the system config): the
/// operator's commanded rate must be this close to zero when the deadman is
/// pressed for the system to engage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngageThresholds {
    /// m/s, norm of the linear rate.
    pub max_linear_rate: f64,
    /// rad/s, norm of the angular rate.
    pub max_angular_rate: f64,
}

/// A valid scenario that will not do what it seems to ask: located like a
/// [`ConfigError`] (its fields are reachable through `Deref`) and shown the
/// same way, `file: key: message (line N)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Warning(ConfigError);

impl Warning {
    fn at(doc: &Document, key: &str, message: String) -> Self {
        // The same location a semantic error of this key gets.
        Self(doc.error(key, message))
    }
}

impl std::ops::Deref for Warning {
    type Target = ConfigError;
    fn deref(&self) -> &ConfigError {
        &self.0
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl Scenario {
    /// Checks the scenario against the slave arm's file: the Merlin must have
    /// six joints and start inside every joint limit.
    pub fn check_arm(&self, arm: &ArmSpec) -> Result<(), ConfigError> {
        let chain = arm.chain.as_six().ok_or_else(|| {
            ConfigError::new(
                &arm.origin,
                "joints",
                format!(
                    "the simulated Merlin needs a 6-joint arm, this one has {}",
                    arm.dof()
                ),
            )
        })?;
        match self.world.merlin.outside_limits(&chain.limits, &arm.origin) {
            Some((j, message)) => Err(self
                .document()
                .error(&format!("world.merlin.initial_q_deg[{j}]"), message)),
            None => Ok(()),
        }
    }

    /// Checks the scenario against the master arm's file (the FreFlex): it
    /// must have seven joints, a `[coupling]`, and the exoskeleton must start
    /// inside every joint limit. Run whatever the command source (the
    /// default pose is checked too), so a broken arm file is found early.
    pub fn check_master_arm(&self, arm: &ArmSpec) -> Result<(), ConfigError> {
        let chain = arm.chain.as_seven().ok_or_else(|| {
            ConfigError::new(
                &arm.origin,
                "joints",
                format!(
                    "the simulated FreFlex needs a 7-joint arm, this one has {}",
                    arm.dof()
                ),
            )
        })?;
        if arm.coupling.is_none() {
            return Err(ConfigError::new(
                &arm.origin,
                "coupling",
                "the simulated FreFlex needs the motor-to-joint [coupling] table",
            ));
        }
        match self
            .world
            .freflex
            .outside_limits(&chain.limits, &arm.origin)
        {
            Some((j, message)) => Err(self
                .document()
                .error(&format!("world.freflex.initial_q_deg[{j}]"), message)),
            None => Ok(()),
        }
    }

    /// What this scenario will not do as written:
    /// - a rate segment that the operator enters pressing the deadman (the
    ///   first one, or one after a released segment) asking for more than
    ///   the engage thresholds: the system will not engage during it;
    /// - a script or operator timeline longer than `duration_s`: its end is
    ///   never played;
    /// - an `[operator]` while the script commands the slave: it is unused.
    pub fn warnings(&self, engage: EngageThresholds) -> Vec<Warning> {
        let doc = self.document();
        let mut out = Vec::new();
        if let Some(op) = &self.operator {
            if self.command_source() == CommandSource::Script {
                out.push(Warning::at(
                    doc,
                    "operator",
                    "the operator drives the exoskeleton only with [command] source = \"master\"; \
                     with the script it is unused"
                        .to_owned(),
                ));
            }
            if let Some(d) = self.duration_s {
                let total = op.duration_s();
                if total > d + 1e-9 {
                    out.push(Warning::at(
                        doc,
                        "operator.segment",
                        format!(
                            "the operator's timeline lasts {total} s but the run ends after \
                             duration_s = {d} s: its end is never played"
                        ),
                    ));
                }
            }
        }
        let Some(script) = &self.command else {
            return out;
        };
        let mut held = false;
        for (i, s) in script.segments.iter().enumerate() {
            let pressed = s.deadman && !held;
            held = s.deadman;
            let SegmentCommand::Rate(twist) = s.command else {
                continue;
            };
            let (lin, ang) = (norm(&twist[..3]), norm(&twist[3..]));
            if pressed && (lin > engage.max_linear_rate || ang > engage.max_angular_rate) {
                let entered = if i == 0 {
                    "the first segment"
                } else {
                    "entered pressing the deadman"
                };
                out.push(Warning::at(
                    doc,
                    &format!("command.segment[{i}].twist"),
                    format!(
                        "{entered} commands {lin} m/s and {ang} rad/s, above the engage \
                         thresholds ({} m/s, {} rad/s of [safety]): the system will not \
                         engage during this segment",
                        engage.max_linear_rate, engage.max_angular_rate
                    ),
                ));
            }
        }
        if let Some(d) = self.duration_s {
            let total = script.duration_s();
            if total > d + 1e-9 {
                out.push(Warning::at(
                    doc,
                    "command.segment",
                    format!(
                        "the script lasts {total} s but the run ends after duration_s = {d} s: \
                         its end is never played"
                    ),
                ));
            }
        }
        out
    }
}
