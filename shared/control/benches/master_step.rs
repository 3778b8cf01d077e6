//! One master-rt step and one force-reflection step, each with the 7-dof FK
//! and Jacobian of the grip (issue target: ≤ 1 µs each). The steps run in
//! their steady state: engaged, a fresh torque command / slave wrench, the
//! grip off its reference (rate command, return-to-centre, walls, damping
//! all active). Each bench asserts that state before timing.

use std::hint::black_box;

#[path = "../tests/master_common/mod.rs"]
mod master_common;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use master_common::*;
use nalgebra::{Translation3, Vector6};
use reflex_control::{Joints, MasterMode, MasterRtInputs, SupervisorState, rt_status};

fn bench_master_rt(c: &mut Criterion, name: &str, mode: MasterMode) {
    let mut config = shipped_master();
    config.mode = mode;
    let mut rt = rt(config);
    let q0 = start_q();
    let slave = Some(nalgebra::Isometry3::identity());
    let mut k = 0;
    while k < 400 {
        let i = MasterRtInputs {
            torque: Some(torque_at(k, Joints::from_element(0.5))),
            slave_pose: slave,
            ..rt_inputs(k, &q0, true, SupervisorState::Engaged)
        };
        rt.step(&i);
        k += 1;
    }
    let mut q = q0;
    q[1] += 2.0 * DEG;
    let inputs = MasterRtInputs {
        torque: Some(torque_at(k, Joints::from_element(0.5))),
        slave_pose: slave,
        ..rt_inputs(k, &q, true, SupervisorState::Engaged)
    };
    let out = rt.clone().step(&inputs);
    assert!(out.command.valid, "{name}: not engaged");
    assert_eq!(out.fallback, 0.0, "{name}: not on the fresh torque");
    assert_eq!(out.status & rt_status::TORQUE_STALE, 0);
    if mode == MasterMode::Rate {
        assert!(out.command.twist.norm() > 0.0, "{name}: no rate");
    }
    c.bench_function(name, |b| {
        b.iter_batched_ref(
            || rt.clone(),
            |r| r.step(black_box(&inputs)),
            BatchSize::SmallInput,
        )
    });
}

fn bench_force_reflection(c: &mut Criterion) {
    let mut fr = reflection(shipped_master());
    let q = start_q();
    let grip = fr.kinematics().grip(&q).0;
    // The grip 3 cm below and 4 mm beside its reference: rtc and walls on.
    let reference = Translation3::new(-0.004, 0.0, 0.03) * grip;
    let crf = Vector6::new(1.0, 0.0, -20.0, 0.0, 0.1, 0.0);
    let mut inputs = fr_inputs(0, &q, reference, crf, true, SupervisorState::Engaged);
    inputs.qd = Joints::from_element(0.02);
    for k in 0..400 {
        inputs.now_ns = k * DT_NS;
        inputs.wrench.as_mut().unwrap().stamp_ns = k * DT_NS;
        fr.step(&inputs).unwrap();
    }
    inputs.now_ns = 400 * DT_NS;
    inputs.wrench.as_mut().unwrap().stamp_ns = 400 * DT_NS;
    let out = fr.clone().step(&inputs).unwrap();
    assert_eq!(out.reflection_scale, 1.0, "not ramped in");
    assert!(out.walls.amax() > 0.0 && out.return_to_centre.amax() > 0.0);
    assert!(out.damping.amax() > 0.0 && out.gravity.amax() > 0.0);
    c.bench_function("force_reflection_step", |b| {
        b.iter_batched_ref(
            || fr.clone(),
            |f| f.step(black_box(&inputs)),
            BatchSize::SmallInput,
        )
    });
}

fn benches(c: &mut Criterion) {
    bench_master_rt(c, "master_rt_step/rate", MasterMode::Rate);
    bench_master_rt(c, "master_rt_step/pose", MasterMode::Pose);
    bench_force_reflection(c);
}

criterion_group!(master, benches);
criterion_main!(master);
