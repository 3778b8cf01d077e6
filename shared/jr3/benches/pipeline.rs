//! One JR3 sample through the reader's chain, and the sim's inverse path.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector6};
use reflex_jr3::{Jr3Config, Jr3Frames, Jr3Pipeline, Jr3Sample};
use reflex_kinematics::ArmSpec;
use std::hint::black_box;

const JR3_TOML: &str = include_str!("../../../config/jr3.toml");
const MERLIN_TOML: &str = include_str!("../../../config/arms/merlin.toml");

fn bench(c: &mut Criterion) {
    let cfg = Jr3Config::from_toml_str(JR3_TOML, "config/jr3.toml").expect("shipped config");
    let arm = ArmSpec::from_toml_str(MERLIN_TOML, "config/arms/merlin.toml").expect("arm file");
    let frames = Jr3Frames::from_arm(&arm).expect("sensor frames");
    let mut pipeline = Jr3Pipeline::new(&cfg, frames, "config/jr3.toml").expect("pipeline");
    let pose = Isometry3::from_parts(
        Translation3::new(0.5, 0.1, 0.3),
        UnitQuaternion::from_euler_angles(3.0, 0.2, -0.4),
    );
    let load = Vector6::new(3.0, -2.0, 15.0, 0.2, -0.1, 0.05);
    let (counts, _) = cfg.calibration.wrench_to_counts(&load);
    let sample = Jr3Sample {
        counts,
        raw_status: 0,
        age_s: 0.0,
    };
    c.bench_function("jr3_pipeline_process", |b| {
        b.iter(|| pipeline.process(black_box(&sample), black_box(&pose)))
    });
    c.bench_function("jr3_wrench_to_counts", |b| {
        b.iter(|| cfg.calibration.wrench_to_counts(black_box(&load)))
    });
    c.bench_function("jr3_counts_to_wrench", |b| {
        b.iter(|| cfg.calibration.counts_to_wrench(black_box(&counts)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
