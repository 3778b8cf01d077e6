//! Shared fixtures: the shipped Merlin arm file, a JR3 calibration with a
//! non-trivial decoupling matrix, worlds from scenario text, and a host end
//! of the link (encoder + decoder) to talk to the servo CPU.
#![allow(dead_code)]

use nalgebra::{Matrix6, Vector6};
use reflex_jr3::Jr3Calibration;
use reflex_kinematics::ArmSpec;
use reflex_merlin_proto::{
    Decoder, Direction, EncoderScale, Event, FrameWriter, Heartbeat, JointState, JointTargets,
    MAX_FRAME_WIRE_BYTES, Message, TargetFlags,
};
use reflex_sim::{SlaveWorld, WorldConfig, WorldOutputs};

pub const MERLIN: &str = include_str!("../../../../config/arms/merlin.toml");

pub fn merlin() -> ArmSpec {
    ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").expect("shipped arm file loads")
}

/// Full scale 400 N / 40 N·m, 16384 counts at full scale, limit 32767, and a
/// decoupling matrix with cross-talk so that its inverse is exercised.
pub fn calibration() -> Jr3Calibration {
    let mut d = Matrix6::identity();
    for r in 0..6 {
        for c in 0..6 {
            if r != c {
                d[(r, c)] = 0.01 * ((r * 7 + c * 3) % 5) as f64 - 0.02;
            }
        }
    }
    Jr3Calibration::new(
        d,
        Vector6::new(400.0, 400.0, 800.0, 40.0, 40.0, 40.0),
        16384,
        32767,
        "test",
    )
    .expect("valid calibration")
}

pub fn world_config(scenario: &str) -> WorldConfig {
    WorldConfig::from_scenario_str(scenario, "test.toml").expect("scenario parses")
}

pub const BAUD: u32 = 115_200;

pub fn world(scenario: &str) -> SlaveWorld {
    SlaveWorld::new(
        &world_config(scenario),
        &merlin(),
        calibration(),
        BAUD,
        "test.toml",
    )
    .expect("world builds")
}

/// The host end of the link.
pub struct Host {
    pub writer: FrameWriter,
    pub decoder: Decoder,
    pub scale: EncoderScale,
    pub states: Vec<JointState>,
    pub heartbeats: Vec<Heartbeat>,
    pub faults: Vec<reflex_merlin_proto::Fault>,
    pub errors: usize,
}

impl Host {
    pub fn new() -> Self {
        Self {
            writer: FrameWriter::new(Direction::HostToServo),
            decoder: Decoder::new(Direction::ServoToHost),
            scale: EncoderScale::DEFAULT,
            states: Vec::new(),
            heartbeats: Vec::new(),
            faults: Vec::new(),
            errors: 0,
        }
    }

    pub fn encode(&mut self, m: &Message) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
        let n = self.writer.encode(m, &mut buf).expect("host frame encodes");
        buf[..n].to_vec()
    }

    pub fn targets(&mut self, flags: u8, targets: [i32; 6]) -> Vec<u8> {
        let flags = TargetFlags::from_bits(flags).expect("defined flags");
        self.encode(&Message::JointTargets(JointTargets { flags, targets }))
    }

    pub fn heartbeat(&mut self, period_us: u32) -> Vec<u8> {
        let hb = Heartbeat::new(&self.scale, period_us, 0);
        self.encode(&Message::HostHeartbeat(hb))
    }

    pub fn receive(&mut self, bytes: &[u8]) {
        let events: Vec<Event> = self.decoder.feed(bytes).collect();
        for e in events {
            match e {
                Ok(r) => match r.frame.message {
                    Message::JointState(s) => self.states.push(s),
                    Message::ServoHeartbeat(h) => self.heartbeats.push(h),
                    Message::Fault(f) => self.faults.push(f),
                    _ => {}
                },
                Err(_) => self.errors += 1,
            }
        }
    }
}

/// Steps `world` `ticks` times with no host input, feeding its output to `host`.
pub fn run_idle(world: &mut SlaveWorld, host: &mut Host, out: &mut WorldOutputs, ticks: usize) {
    for _ in 0..ticks {
        world.step(&[], out);
        host.receive(out.tx_bytes());
    }
}
