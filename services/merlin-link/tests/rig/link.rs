//! The link alone: the sim's `SlaveWorld` ↔ [`Wire`] ↔ a `LinkCore` under
//! operator inputs the test gives, with the shipped control config and a
//! world of the test's own (a servo config to vary, a JR3 calibration of
//! its own).

use nalgebra::{Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveInputs};
use reflex_jr3::Jr3Calibration;
use reflex_merlin_link::{LinkCore, LinkFault, LinkOutputs};
use reflex_merlin_proto::EncoderScale;
use reflex_sim::{SlaveWorld, WorldConfig, WorldOutputs};

use super::Wire;
// What the link and service tests use of the shared part, with this
// module's glob.
pub use super::{LINK_EVERY, TICK_NS, control_config, link_core, merlin};

pub const BAUD: u32 = 115_200;

pub fn scenario(servo_extra: &str) -> String {
    format!(
        "duration_s = 3.0\nclock = \"lockstep\"\n\
         [world.merlin]\ninitial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]\n\
         [world.merlin.servo]\n{servo_extra}\n"
    )
}

fn calibration() -> Jr3Calibration {
    Jr3Calibration::new(
        nalgebra::Matrix6::identity(),
        Vector6::new(400.0, 400.0, 800.0, 40.0, 40.0, 40.0),
        16384,
        32767,
        "test",
    )
    .expect("valid calibration")
}

pub fn world(servo_extra: &str) -> SlaveWorld {
    let cfg = WorldConfig::from_scenario_str(&scenario(servo_extra), "test.toml")
        .expect("scenario parses");
    SlaveWorld::new(&cfg, &merlin(), calibration(), BAUD, "test.toml").expect("world builds")
}

/// Operator inputs: rate mode, `twist` in CRF, deadman as given, fresh.
pub fn inputs(twist: [f64; 6], deadman: bool, system_fault: bool) -> SlaveInputs {
    SlaveInputs {
        q: Vector6::zeros(),
        command: OperatorCommand::Rate(Vector6::from(twist)),
        deadman,
        command_valid: true,
        command_age_s: 0.0,
        wrench: Vector6::zeros(),
        wrench_age_s: 0.0,
        system_fault,
    }
}

pub struct Rig {
    pub world: SlaveWorld,
    pub core: LinkCore,
    pub sim_out: WorldOutputs,
    pub link_out: LinkOutputs,
    pub wire: Wire,
    /// Tick of the next sim step.
    pub k: u64,
    /// Faults `LinkOutputs::fault` reported, with their tick.
    pub faults: Vec<(u64, LinkFault)>,
}

impl Rig {
    pub fn new(world: SlaveWorld, scale: EncoderScale) -> Self {
        let q0 = Vector6::from(world.arm().q);
        Self {
            world,
            core: link_core(control_config(), q0, scale),
            sim_out: WorldOutputs::default(),
            link_out: LinkOutputs::default(),
            wire: Wire::default(),
            k: 0,
            faults: Vec::new(),
        }
    }

    pub fn standard() -> Self {
        Self::new(world(""), EncoderScale::DEFAULT)
    }

    /// One 1 kHz tick: the sim step, then the host cycle on link ticks.
    /// Returns true when the host ran.
    pub fn tick(&mut self, inputs: &SlaveInputs) -> bool {
        let k = self.k;
        self.wire.sim_step(&mut self.world, &mut self.sim_out);
        self.k += 1;
        if !k.is_multiple_of(LINK_EVERY) {
            return false;
        }
        self.wire
            .link_step(k, &mut self.core, inputs, &mut self.link_out);
        if let Some(f) = self.link_out.fault {
            self.faults.push((k, f));
        }
        true
    }

    /// Runs `ms` ticks with the same inputs.
    pub fn run(&mut self, ms: u64, inputs: &SlaveInputs) {
        for _ in 0..ms {
            self.tick(inputs);
        }
    }

    /// Runs until `pred` holds after a host cycle, at most `ms` ticks;
    /// returns the tick it held at.
    pub fn run_until(
        &mut self,
        ms: u64,
        inputs: &SlaveInputs,
        mut pred: impl FnMut(&Rig) -> bool,
    ) -> Option<u64> {
        for _ in 0..ms {
            let k = self.k;
            if self.tick(inputs) && pred(self) {
                return Some(k);
            }
        }
        None
    }

    /// MRF origin in CRF (truth), m.
    pub fn mrf_position(&self) -> Vector3<f64> {
        Vector3::from(self.sim_out.truth.mrf_position_crf)
    }
}
