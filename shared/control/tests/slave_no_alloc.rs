//! `SlaveController::step` allocates nothing (docs/architecture.md §9), on the LU and
//! damped paths, in pose mode, while holding and on a fault. Counted per
//! thread by the kit's allocator, so other tests running beside it in this
//! binary do not disturb the count.

use crate::slave_common;

use std::hint::black_box;

use nalgebra::{Quaternion, Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveController, SlaveInputs, SolvePath};
use reflex_test_kit::alloc::allocations;
use slave_common::*;

fn counted_step(
    c: &mut SlaveController,
    inputs: &SlaveInputs,
) -> (reflex_control::SlaveOutputs, usize) {
    let before = allocations();
    let out = black_box(c.step(black_box(inputs)));
    (out, allocations() - before)
}

#[test]
fn step_never_allocates() {
    reflex_test_kit::alloc::assert_counting_this_thread();

    let mut near = home();
    near[4] = 0.3 * DEG;
    for (q, path) in [(home(), SolvePath::Lu), (near, SolvePath::Damped)] {
        let mut c = controller(shipped_config(), 0.004, q);
        let mut inputs = SlaveInputs {
            q,
            command: OperatorCommand::Rate(Vector6::zeros()),
            deadman: true,
            command_valid: true,
            command_age_s: 0.0,
            wrench: Vector6::new(1.0, 0.0, -3.0, 0.0, 0.01, 0.0),
            wrench_age_s: 0.0,
            system_fault: false,
        };
        let (out, n) = counted_step(&mut c, &inputs);
        assert!(!out.holding());
        assert_eq!(n, 0, "engage step allocated");
        inputs.command = OperatorCommand::Rate(Vector6::new(0.01, 0.0, -0.01, 0.0, 0.02, 0.0));
        for _ in 0..10 {
            let (out, n) = counted_step(&mut c, &inputs);
            assert_eq!(out.solver, Some(path));
            assert_eq!(n, 0, "{path:?} step allocated");
        }
        let pose = c.mrf_pose(&q).0;
        inputs.command = OperatorCommand::Pose {
            position: pose.translation.vector + Vector3::new(0.001, 0.0, 0.0),
            orientation: *pose.rotation.quaternion(),
        };
        assert_eq!(counted_step(&mut c, &inputs).1, 0, "pose mode allocated");
        inputs.command = OperatorCommand::Pose {
            position: Vector3::zeros(),
            orientation: Quaternion::new(3.0, 0.0, 0.0, 0.0),
        };
        assert_eq!(counted_step(&mut c, &inputs).1, 0, "invalid pose allocated");
        inputs.deadman = false;
        assert_eq!(counted_step(&mut c, &inputs).1, 0, "hold allocated");
        inputs.wrench[0] = f64::NAN;
        let (out, n) = counted_step(&mut c, &inputs);
        assert!(out.fault.is_some());
        assert_eq!(n, 0, "fault path allocated");
    }
}
