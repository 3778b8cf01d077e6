//! The in-process rigs of the link tests: the sim's `SlaveWorld` (servo
//! CPU, paced serial line, arm) and a `LinkCore`, in the lockstep order of
//! the link contract (docs/architecture.md §4) with the bytes passed
//! directly instead of through a pty and iceoryx2. Deterministic: nothing
//! a test asserts comes from wall time.
//!
//! Two layers, one [`Wire`] between the sim and the link:
//! - [`link`]: the link alone, under operator inputs the test gives
//!   (protocol, faults, no allocation; its world is also the sim of the
//!   service test, whose bytes go through a real pty);
//! - [`site`]: the closed loop of the whole slave site, with the JR3
//!   pipeline and the scripted operator between sim and link, built from
//!   the shipped scenario files with the services' parsers.
//!
//! Dev-dependencies these modules need in services/merlin-link/Cargo.toml:
//! reflex-sim, reflex-jr3, reflex-script, reflex-kinematics, toml, nalgebra
//! (plus the crate's own reflex-control, reflex-merlin-proto, reflex-msgs,
//! reflex-scenario).
#![allow(dead_code)]

pub mod link;
pub mod site;

use nalgebra::Vector6;
use reflex_control::{SlaveConfig, SlaveController, SlaveInputs};
use reflex_kinematics::ArmSpec;
use reflex_merlin_link::{LinkCore, LinkOutputs};
use reflex_merlin_proto::EncoderScale;
use reflex_sim::{SlaveWorld, WorldOutputs};

/// The sim's tick (the system rate, 1 kHz), ns.
pub const TICK_NS: u64 = 1_000_000;
/// Link ticks: every 4th tick (250 Hz).
pub const LINK_EVERY: u64 = 4;
/// The link period, ns and s.
pub const LINK_PERIOD_NS: u64 = TICK_NS * LINK_EVERY;
pub const LINK_DT: f64 = LINK_PERIOD_NS as f64 * 1e-9;

/// The text of repository file `rel` and its origin for the parsers.
pub fn read(rel: &str) -> (String, String) {
    reflex_test_kit::repo::read(rel)
}

pub fn merlin() -> ArmSpec {
    let (text, origin) = read("config/arms/merlin.toml");
    ArmSpec::from_toml_str(&text, &origin).expect("shipped arm file loads")
}

/// config/control.toml's `[control.slave]`, as shipped.
pub fn control_config() -> SlaveConfig {
    let (text, origin) = read("config/control.toml");
    SlaveConfig::from_toml_str(&text, &origin).expect("the shipped control config parses")
}

/// The link as merlin-link builds it: the Fig. 7 controller on the Merlin
/// at the link period, anchored at `q0`, behind the protocol with `scale`.
pub fn link_core(config: SlaveConfig, q0: Vector6<f64>, scale: EncoderScale) -> LinkCore {
    let controller =
        SlaveController::new(config, &merlin(), LINK_DT, q0).expect("controller builds");
    LinkCore::new(controller, scale, LINK_PERIOD_NS)
}

/// The serial line between the servo CPU and the host, in lockstep order:
/// sim step k gets the host's bytes of the last link cycle (tick ≤ k − 1);
/// on link ticks (k % [`LINK_EVERY`] == 0) the host cycle k gets every
/// servo byte up to step k, and its bytes enter the sim at step k + 1.
#[derive(Debug, Default)]
pub struct Wire {
    /// Host bytes not yet handed to the sim.
    to_servo: Vec<u8>,
    /// Servo bytes not yet handed to the host.
    to_host: Vec<u8>,
    /// Fault injection: the host's bytes never reach the servo.
    pub cut_to_servo: bool,
    /// Fault injection: the servo's bytes never reach the host.
    pub cut_to_host: bool,
    /// Bytes the host has written so far (what the service counts).
    pub host_tx_total: u64,
}

impl Wire {
    /// Sim step: the world consumes the pending host bytes and its servo
    /// writes the bytes the next host cycle reads.
    pub fn sim_step(&mut self, world: &mut SlaveWorld, out: &mut WorldOutputs) {
        let host: &[u8] = if self.cut_to_servo {
            &[]
        } else {
            &self.to_servo
        };
        world.step(host, out);
        self.to_servo.clear();
        let tx = out.tx_bytes();
        if !self.cut_to_host {
            self.to_host.extend_from_slice(tx);
        }
    }

    /// Host cycle of link tick `k` (now = k · 1 ms) on the pending servo
    /// bytes; its own bytes wait for the next sim step.
    pub fn link_step(
        &mut self,
        k: u64,
        core: &mut LinkCore,
        inputs: &SlaveInputs,
        out: &mut LinkOutputs,
    ) {
        core.step(k * TICK_NS, &self.to_host, inputs, out);
        self.to_host.clear();
        let tx = out.tx_bytes();
        self.host_tx_total += tx.len() as u64;
        self.to_servo.extend_from_slice(tx);
    }
}
