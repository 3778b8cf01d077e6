//! A lockstep rig for the link tests: the sim's `SlaveWorld` (servo CPU,
//! paced serial line, arm) and a `LinkCore`, bytes passed directly in the
//! order of the lockstep contract (sim step k, then on link ticks the host
//! cycle k with every servo byte up to step k; the host's bytes enter the
//! sim at step k + 1).
#![allow(dead_code)]

use nalgebra::{Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveConfig, SlaveController, SlaveInputs};
use reflex_jr3::Jr3Calibration;
use reflex_kinematics::ArmSpec;
use reflex_merlin_link::{LinkCore, LinkOutputs};
use reflex_merlin_proto::EncoderScale;
use reflex_sim::{SlaveWorld, WorldConfig, WorldOutputs};

pub const BAUD: u32 = 115_200;
pub const TICK_NS: u64 = 1_000_000;
/// 250 Hz link: every 4th 1 kHz tick.
pub const LINK_EVERY: u64 = 4;
pub const LINK_PERIOD_NS: u64 = LINK_EVERY * TICK_NS;
pub const DEG: f64 = std::f64::consts::PI / 180.0;

pub fn merlin() -> ArmSpec {
    ArmSpec::from_toml_str(
        include_str!("../../../../config/arms/merlin.toml"),
        "config/arms/merlin.toml",
    )
    .expect("the shipped arm file parses")
}

pub fn control_config() -> SlaveConfig {
    SlaveConfig::from_toml_str(
        include_str!("../../../../config/control.toml"),
        "config/control.toml",
    )
    .expect("the shipped control config parses")
}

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
    /// Servo bytes not yet handed to the host.
    pub to_host: Vec<u8>,
    /// Host bytes not yet handed to the sim.
    pub to_servo: Vec<u8>,
    /// Tick of the next sim step.
    pub k: u64,
    /// Faults `LinkOutputs::fault` reported, with their tick.
    pub faults: Vec<(u64, reflex_merlin_link::LinkFault)>,
    /// Servo bytes the line loses before the host sees them (per tick).
    pub cut_to_host: bool,
    /// Host bytes the line loses before the sim sees them.
    pub cut_to_servo: bool,
}

impl Rig {
    pub fn new(world: SlaveWorld, scale: EncoderScale) -> Self {
        let q0 = Vector6::from(world.arm().q);
        let controller = SlaveController::new(
            control_config(),
            &merlin(),
            LINK_PERIOD_NS as f64 * 1e-9,
            q0,
        )
        .expect("controller builds");
        Self {
            world,
            core: LinkCore::new(controller, scale, LINK_PERIOD_NS),
            sim_out: WorldOutputs::default(),
            link_out: LinkOutputs::default(),
            to_host: Vec::new(),
            to_servo: Vec::new(),
            k: 0,
            faults: Vec::new(),
            cut_to_host: false,
            cut_to_servo: false,
        }
    }

    pub fn standard() -> Self {
        Self::new(world(""), EncoderScale::DEFAULT)
    }

    /// One 1 kHz tick: the sim step, then the host cycle on link ticks.
    /// Returns true when the host ran.
    pub fn tick(&mut self, inputs: &SlaveInputs) -> bool {
        let k = self.k;
        let host_bytes = std::mem::take(&mut self.to_servo);
        let host_bytes = if self.cut_to_servo {
            Vec::new()
        } else {
            host_bytes
        };
        self.world.step(&host_bytes, &mut self.sim_out);
        if !self.cut_to_host {
            self.to_host.extend_from_slice(self.sim_out.tx_bytes());
        }
        self.k += 1;
        if !k.is_multiple_of(LINK_EVERY) {
            return false;
        }
        let rx = std::mem::take(&mut self.to_host);
        self.core.step(k * TICK_NS, &rx, inputs, &mut self.link_out);
        self.to_servo.extend_from_slice(self.link_out.tx_bytes());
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
