//! Shared test fixtures: the shipped config files and a sensor "sim".
#![allow(dead_code)]

use nalgebra::{Isometry3, Vector6};
use reflex_jr3::{Jr3Config, Jr3Frames, Jr3Pipeline, Jr3Sample, load_from_exerted};
use reflex_kinematics::ArmSpec;

pub const JR3_TOML: &str = include_str!("../../../../config/jr3.toml");
pub const MERLIN_TOML: &str = include_str!("../../../../config/arms/merlin.toml");

pub fn config() -> Jr3Config {
    Jr3Config::from_toml_str(JR3_TOML, "config/jr3.toml").expect("shipped jr3.toml parses")
}

pub fn frames() -> Jr3Frames {
    let arm = ArmSpec::from_toml_str(MERLIN_TOML, "config/arms/merlin.toml")
        .expect("shipped merlin.toml parses");
    Jr3Frames::from_arm(&arm).expect("merlin.toml has the sensor frames")
}

pub fn pipeline(config: &Jr3Config) -> Jr3Pipeline {
    Jr3Pipeline::new(config, frames(), "config/jr3.toml").expect("valid pipeline")
}

/// Raw counts for the wrench the slave exerts (in S) at pose ᶜT_M, with the
/// config's payload and a sensor offset `bias` (a load, in S): what the sim
/// does.
pub fn sensor_counts(
    config: &Jr3Config,
    crf_from_mrf: &Isometry3<f64>,
    exerted_s: &Vector6<f64>,
    bias: &Vector6<f64>,
) -> ([i32; 6], bool) {
    let world_from_s = frames().world_from_s(crf_from_mrf);
    let gravity = config.payload.gravity_load_in_s(&world_from_s.rotation);
    let load = load_from_exerted(exerted_s, &gravity) + bias;
    config.calibration.wrench_to_counts(&load)
}

pub fn sample(counts: [i32; 6]) -> Jr3Sample {
    Jr3Sample {
        counts,
        raw_status: 0,
        age_s: 0.0,
    }
}

/// The largest load one count stands for on any axis (quantisation bound).
pub fn one_count(config: &Jr3Config) -> Vector6<f64> {
    config.calibration.load_per_count().abs() * Vector6::repeat(1.0)
}
