//! One full slave control step (docs/architecture.md §9: ≤ 1 µs on the LU path, ≤ 5 µs
//! with the damped/SVD path): FK + Jacobian of the MRF, the three paths,
//! the resolved-rate solve, acceleration/velocity/position limits and the
//! integration. Each bench asserts its solver path before timing.

use std::hint::black_box;

#[path = "../tests/slave_common/mod.rs"]
mod slave_common;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use nalgebra::{Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveController, SlaveInputs, SolvePath};
use slave_common::*;

fn engaged(q: Vector6<f64>) -> (SlaveController, SlaveInputs) {
    let mut c = controller(shipped_config(), 0.004, q);
    let mut inputs = SlaveInputs {
        q,
        command: rate([0.0; 6]),
        deadman: true,
        command_valid: true,
        command_age_s: 0.0,
        wrench: Vector6::new(1.0, -2.0, -5.0, 0.05, 0.02, -0.01),
        wrench_age_s: 0.0,
        system_fault: false,
    };
    let out = c.step(&inputs);
    assert!(!out.holding(), "bench controller failed to engage");
    inputs.command = OperatorCommand::Rate(Vector6::new(0.01, -0.005, -0.01, 0.02, 0.0, -0.01));
    (c, inputs)
}

fn bench_step(c: &mut Criterion, name: &str, q: Vector6<f64>, path: SolvePath) {
    let (controller, inputs) = engaged(q);
    let out = controller.clone().step(&inputs);
    assert_eq!(out.solver, Some(path), "{name}: wrong solver path");
    assert!(!out.holding(), "{name}: holding");
    c.bench_function(name, |b| {
        b.iter_batched_ref(
            || controller.clone(),
            |ctl| ctl.step(black_box(&inputs)),
            BatchSize::SmallInput,
        )
    });
}

fn benches(c: &mut Criterion) {
    bench_step(c, "slave_step/lu", home(), SolvePath::Lu);
    // θ5 = 0.3°: the wrist is nearly singular, the damped path runs.
    let mut near = home();
    near[4] = 0.3 * DEG;
    bench_step(c, "slave_step/damped", near, SolvePath::Damped);

    // Pose mode on the LU path (adds the difference rotation).
    let (mut controller, mut inputs) = engaged(home());
    let pose = controller.mrf_pose(&home()).0;
    inputs.command = OperatorCommand::Pose {
        position: pose.translation.vector + Vector3::new(0.001, 0.0, -0.001),
        orientation: *pose.rotation.quaternion(),
    };
    assert_eq!(controller.step(&inputs).solver, Some(SolvePath::Lu));
    c.bench_function("slave_step/pose_lu", |b| {
        b.iter_batched_ref(
            || controller.clone(),
            |ctl| ctl.step(black_box(&inputs)),
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(slave, benches);
criterion_main!(slave);
