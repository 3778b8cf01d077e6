//! One `SlaveWorld::step` (servo tick, 4 dynamics substeps with FK +
//! Jacobian + contact each, JR3 sample, line pacing), in free space and in
//! frictional contact with a streaming host.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix6, Vector6};
use reflex_jr3::Jr3Calibration;
use reflex_kinematics::ArmSpec;
use reflex_merlin_proto::{
    Direction, EncoderScale, FrameWriter, JointTargets, MAX_FRAME_WIRE_BYTES, Message, TargetFlags,
};
use reflex_sim::{SlaveWorld, WorldConfig, WorldOutputs};

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");

fn world(scenario: &str) -> SlaveWorld {
    let arm = ArmSpec::from_toml_str(MERLIN, "merlin.toml").expect("arm file");
    let cal = Jr3Calibration::new(
        Matrix6::identity(),
        Vector6::new(400.0, 400.0, 800.0, 40.0, 40.0, 40.0),
        16384,
        32767,
        "bench",
    )
    .expect("calibration");
    let cfg = WorldConfig::from_scenario_str(scenario, "bench.toml").expect("scenario");
    SlaveWorld::new(&cfg, &arm, cal, 115_200, "bench.toml").expect("world")
}

fn bench(c: &mut Criterion) {
    let mut free = world("");
    let mut out = WorldOutputs::default();
    c.bench_function("slave_world_step_free", |b| {
        b.iter(|| free.step(&[], &mut out))
    });

    let scenario = "[world.jr3]\nnoise_sigma = [0.5, 0.5, 0.5, 0.01, 0.01, 0.01]\n\
        [[world.surfaces]]\nkind = \"plane\"\nnormal = [0.0, 0.0, 1.0]\ngap_m = -0.001\n\
        stiffness_n_per_m = 2e4\ndamping_ns_per_m = 50.0\nfriction = 0.3\n";
    let mut contact = world(scenario);
    let q = contact.arm().q;
    let mut writer = FrameWriter::new(Direction::HostToServo);
    let targets = JointTargets {
        flags: TargetFlags::from_bits(TargetFlags::ENABLE).expect("flag"),
        targets: EncoderScale::DEFAULT.to_counts(&q).expect("counts"),
    };
    let mut frame = [0u8; MAX_FRAME_WIRE_BYTES];
    let mut k = 0u64;
    c.bench_function("slave_world_step_contact_streaming", |b| {
        b.iter(|| {
            k += 1;
            if k.is_multiple_of(4) {
                let n = writer
                    .encode(&Message::JointTargets(targets), &mut frame)
                    .expect("encode");
                contact.step(&frame[..n], &mut out);
            } else {
                contact.step(&[], &mut out);
            }
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
