//! `MasterRt::step` and `ForceReflection::step` allocate nothing, in every
//! branch a run passes through (start-up, press, rate and pose commands, the
//! clutch, fresh and stale torque, engaged reflection, stale wrench, fault).

use crate::master_common::*;

use std::hint::black_box;

use nalgebra::{Isometry3, Vector6};
use reflex_control::{MasterMode, MasterRtInputs, SupervisorState};
use reflex_test_kit::alloc::allocations;

use SupervisorState::{Engaged, Fault};

#[test]
fn master_rt_step_never_allocates() {
    reflex_test_kit::alloc::assert_counting_this_thread();
    for mode in [MasterMode::Rate, MasterMode::Pose] {
        let mut c = shipped_master();
        c.mode = mode;
        let mut rt = rt(c);
        let mut q = start_q();
        for k in 0..600u64 {
            q[1] += 0.01 * DEG;
            let i = MasterRtInputs {
                index: (200..300).contains(&k),
                torque: (k < 400).then(|| torque_at(k, Joints::from_element(0.5))),
                slave_pose: Some(Isometry3::identity()),
                ..rt_inputs(k, &q, k > 20, Engaged)
            };
            let n = allocations();
            black_box(rt.step(black_box(&i)));
            assert_eq!(allocations() - n, 0, "{mode:?} tick {k} allocated");
        }
    }
}

use reflex_control::Joints;

#[test]
fn force_reflection_step_never_allocates() {
    let mut fr = reflection(shipped_master());
    let q = start_q();
    let reference = fr.kinematics().grip(&q).0;
    for k in 0..1000u64 {
        let system = if k < 800 { Engaged } else { Fault };
        let mut i = fr_inputs(
            k,
            &q,
            reference,
            Vector6::new(1.0, 0.0, -20.0, 0.0, 0.1, 0.0),
            k > 10,
            system,
        );
        i.qd = Joints::from_element(0.01);
        if (500..600).contains(&k) {
            i.wrench.as_mut().unwrap().stamp_ns = 0;
        }
        let n = allocations();
        black_box(fr.step(black_box(&i)).expect("finite"));
        assert_eq!(allocations() - n, 0, "tick {k} allocated");
    }
}
