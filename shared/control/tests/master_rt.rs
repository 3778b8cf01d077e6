//! `MasterRt`: coupling, velocity, debounce, reference, rate and pose
//! commands with the clutch, validity, and the torque path with its
//! gravity-only fallback.

use crate::master_common::*;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use reflex_control::{
    Joints, MasterMode, MasterRt, MasterRtInputs, MasterRtOutputs, SupervisorState, rt_status,
};
use reflex_kinematics::dynamics::GravityModel;
use reflex_kinematics::pose_difference;

use SupervisorState::{Disabled, Engaged};

/// Steps ticks `from..to` with the same inputs but the tick's time.
fn run(
    rt: &mut MasterRt,
    from: u64,
    to: u64,
    mut f: impl FnMut(u64) -> MasterRtInputs,
) -> MasterRtOutputs {
    let mut last = None;
    for k in from..to {
        last = Some(rt.step(&f(k)));
    }
    last.expect("at least one step")
}

fn grip(rt: &MasterRt, q: &Joints) -> Isometry3<f64> {
    rt.kinematics().grip(q).0
}

fn deadbanded(v: Vector3<f64>, band: f64) -> Vector3<f64> {
    let n = v.norm();
    if n <= band {
        Vector3::zeros()
    } else {
        v * ((n - band) / n)
    }
}

#[test]
fn joint_angles_come_through_the_coupling_and_rates_from_the_window() {
    let mut rt = rt(shipped_master());
    let q0 = start_q();
    let w = Joints::from([0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.4]);
    let mut out = None;
    for k in 0..20u64 {
        let q = q0 + w * (k as f64 * DT);
        let o = rt.step(&rt_inputs(k, &q, false, Disabled));
        assert!((o.q - q).amax() < 1e-12, "q = C θ at tick {k}");
        out = Some(o);
    }
    let out = out.unwrap();
    assert!(
        (out.qd - w).amax() < 1e-9,
        "windowed rate {} vs {w}",
        out.qd
    );
    // The grip twist is J q̇.
    let (_, j) = rt.kinematics().grip(&out.q);
    assert!((out.grip_twist - j * w).amax() < 1e-9);
}

#[test]
fn switches_are_debounced() {
    let c = shipped_master();
    let bounce = (c.switch_debounce_s / DT).round() as u64; // ticks the raw value must hold
    let mut rt = rt(c);
    let q = start_q();
    // A bounce shorter than the debounce time is ignored.
    for k in 0..bounce - 1 {
        assert!(!rt.step(&rt_inputs(k, &q, true, Engaged)).deadman);
    }
    for k in bounce - 1..bounce + 10 {
        assert!(!rt.step(&rt_inputs(k, &q, false, Engaged)).deadman);
    }
    // Held: on after exactly the debounce time.
    let start = 100;
    for k in start..start + bounce {
        let o = rt.step(&rt_inputs(k, &q, true, Engaged));
        assert!(!o.deadman, "tick {k}");
        assert!(!o.command.deadman);
    }
    let o = rt.step(&rt_inputs(start + bounce, &q, true, Engaged));
    assert!(o.deadman && o.command.deadman);
}

#[test]
fn rate_mode_reference_deadband_scale_and_validity() {
    let c = shipped_master();
    let mut rt = rt(c);
    let q0 = start_q();
    let mut q1 = q0;
    q1[0] += 2.0 * DEG;
    // Before any press the reference is the first grip pose.
    let o = run(&mut rt, 0, 10, |k| rt_inputs(k, &q0, false, Disabled));
    assert_eq!(o.reference_pose, grip(&rt, &q0));
    let o = run(&mut rt, 10, 20, |k| rt_inputs(k, &q1, false, Disabled));
    assert_eq!(o.reference_pose, grip(&rt, &q0), "no press: reference kept");
    assert!(!o.command.valid && o.command.twist == Vector6::zeros());
    // Press at q1: the reference is the grip there, and the rate is zero.
    let o = run(&mut rt, 20, 40, |k| rt_inputs(k, &q1, true, Disabled));
    assert!(o.deadman);
    assert_eq!(o.reference_pose, grip(&rt, &q1));
    assert!(!o.command.valid, "not engaged: invalid");
    let o = run(&mut rt, 40, 41, |k| rt_inputs(k, &q1, true, Engaged));
    assert!(o.command.valid);
    assert!(o.command.twist.norm() < 1e-12);

    // Move: the rate follows the offset through deadband and scale.
    let mut q2 = q1;
    q2[1] += 2.0 * DEG;
    q2[3] -= 3.0 * DEG;
    q2[4] += 4.0 * DEG;
    let o = run(&mut rt, 41, 42, |k| rt_inputs(k, &q2, true, Engaged));
    let d = pose_difference(&grip(&rt, &q2), &grip(&rt, &q1));
    let lin = deadbanded(d.fixed_rows::<3>(0).into_owned(), c.rate_deadband_m);
    let ang = deadbanded(d.fixed_rows::<3>(3).into_owned(), c.rate_deadband_rad);
    let mut expected = Vector6::zeros();
    for i in 0..3 {
        expected[i] = lin[i] * c.rate_scale[i];
        expected[i + 3] = ang[i] * c.rate_scale[i + 3];
    }
    assert!(
        lin.norm() > 0.0 && ang.norm() > 0.0,
        "test moves beyond the deadbands"
    );
    assert!(expected.fixed_rows::<3>(0).norm() < c.rate_max_linear);
    assert!(
        (o.command.twist - expected).amax() < 1e-12,
        "{} vs {expected}",
        o.command.twist
    );
    assert!(o.command.valid);
    assert_eq!(o.status & rt_status::RATE_SATURATED, 0);
    // The same offset with the system disabled: zero and invalid, deadman still true.
    let o = rt.step(&rt_inputs(42, &q2, true, Disabled));
    assert!(!o.command.valid && o.command.deadman);
    assert_eq!(o.command.twist, Vector6::zeros());
}

#[test]
fn small_offsets_are_inside_the_deadband() {
    let c = shipped_master();
    let mut rt = rt(c);
    let q0 = start_q();
    run(&mut rt, 0, 20, |k| rt_inputs(k, &q0, true, Engaged));
    let mut q = q0;
    q[6] += 0.5 * DEG; // wrist roll only: < 1° and a small grip shift
    let o = rt.step(&rt_inputs(20, &q, true, Engaged));
    let d = pose_difference(&o.grip_pose, &o.reference_pose);
    assert!(d.fixed_rows::<3>(0).norm() < c.rate_deadband_m);
    assert!(d.fixed_rows::<3>(3).norm() < c.rate_deadband_rad);
    assert_eq!(o.command.twist, Vector6::zeros());
    assert!(o.command.valid);
}

#[test]
fn large_offsets_saturate_and_the_command_rotation_maps_to_crf() {
    let mut c = shipped_master();
    let mut rt0 = rt(c);
    c.command_rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 90.0 * DEG);
    let mut rt1 = rt(c);
    let q0 = start_q();
    let mut q1 = q0;
    q1[1] += 15.0 * DEG;
    let mut outs = [None, None];
    for (i, r) in [&mut rt0, &mut rt1].into_iter().enumerate() {
        run(r, 0, 20, |k| rt_inputs(k, &q0, true, Engaged));
        outs[i] = Some(r.step(&rt_inputs(20, &q1, true, Engaged)));
    }
    let (a, b) = (outs[0].unwrap(), outs[1].unwrap());
    assert_ne!(a.status & rt_status::RATE_SATURATED, 0);
    let lin = a.command.twist.fixed_rows::<3>(0).norm();
    assert!(
        (lin - c.rate_max_linear).abs() < 1e-12,
        "saturated at {lin}"
    );
    let r = c.command_rotation;
    let rotated_lin = r * a.command.twist.fixed_rows::<3>(0).into_owned();
    let rotated_ang = r * a.command.twist.fixed_rows::<3>(3).into_owned();
    assert!((b.command.twist.fixed_rows::<3>(0) - rotated_lin).amax() < 1e-12);
    assert!((b.command.twist.fixed_rows::<3>(3) - rotated_ang).amax() < 1e-12);
}

#[test]
fn pose_mode_applies_the_relative_pose_and_the_clutch_never_jumps() {
    let mut c = shipped_master();
    c.mode = MasterMode::Pose;
    c.pose_scale = 0.5;
    let mut rt = rt(c);
    let slave = Isometry3::from_parts(
        Translation3::new(0.8, 0.1, 0.4),
        UnitQuaternion::from_euler_angles(0.1, 3.0, -0.2),
    );
    let inputs = |k: u64, q: &Joints, index: bool| MasterRtInputs {
        index,
        slave_pose: Some(slave * Translation3::new(0.0, 0.0, 0.001 * k as f64)),
        ..rt_inputs(k, q, true, Engaged)
    };
    let q0 = start_q();
    // The press captures the slave's pose of that tick as the base.
    let o = run(&mut rt, 0, 10, |k| inputs(k, &q0, false));
    assert_eq!(o.command.mode, MasterMode::Pose);
    assert!(o.command.valid);
    assert_eq!(o.command.twist, Vector6::zeros());
    let base = o.command.pose;
    let press_tick = (c.switch_debounce_s / DT).round() as u64;
    let captured = slave * Translation3::new(0.0, 0.0, 0.001 * press_tick as f64);
    assert!((base.translation.vector - captured.translation.vector).norm() < 1e-12);
    // Move: half the grip's displacement, the full rotation.
    let mut q1 = q0;
    q1[0] += 3.0 * DEG;
    q1[4] += 2.0 * DEG;
    let o = rt.step(&inputs(10, &q1, false));
    let d = pose_difference(&grip(&rt, &q1), &grip(&rt, &q0));
    let expected_p = base.translation.vector + d.fixed_rows::<3>(0) * 0.5;
    assert!((o.command.pose.translation.vector - expected_p).norm() < 1e-12);
    let expected_r =
        UnitQuaternion::from_scaled_axis(d.fixed_rows::<3>(3).into_owned()) * base.rotation;
    assert!(o.command.pose.rotation.angle_to(&expected_r) < 1e-12);
    // Index held: the command freezes while the grip moves on.
    let mut prev = o.command.pose;
    let mut q = q1;
    let mut frozen = None;
    for k in 11..60 {
        q[1] += 0.1 * DEG;
        let o = rt.step(&inputs(k, &q, true));
        if o.index {
            let f = *frozen.get_or_insert(o.command.pose);
            assert_eq!(o.command.pose, f, "tick {k}: clutched command moved");
            assert_ne!(o.status & rt_status::CLUTCHED, 0);
        }
        prev = o.command.pose;
    }
    let frozen = frozen.expect("index engaged");
    // Release (the grip elsewhere): the command continues from the frozen pose.
    for k in 60..80 {
        let o = rt.step(&inputs(k, &q, false));
        let step = (o.command.pose.translation.vector - prev.translation.vector).norm();
        assert!(step < 1e-12, "tick {k}: command jumped by {step} m");
        assert_eq!(o.command.pose, frozen);
        prev = o.command.pose;
    }
    let mut q3 = q;
    q3[2] += 2.0 * DEG;
    let o = rt.step(&inputs(80, &q3, false));
    let d = pose_difference(&grip(&rt, &q3), &grip(&rt, &q));
    let expected_p = frozen.translation.vector + d.fixed_rows::<3>(0) * 0.5;
    assert!((o.command.pose.translation.vector - expected_p).norm() < 1e-12);
}

#[test]
fn pose_mode_without_a_slave_pose_is_invalid() {
    let mut c = shipped_master();
    c.mode = MasterMode::Pose;
    let mut rt = rt(c);
    let o = run(&mut rt, 0, 20, |k| rt_inputs(k, &start_q(), true, Engaged));
    assert!(!o.command.valid);
    assert_ne!(o.status & rt_status::NO_SLAVE_POSE, 0);
}

#[test]
fn fresh_torque_goes_through_the_coupling_transpose() {
    let c = shipped_master();
    let mut rt = rt(c);
    let arm = freflex();
    let coupling = arm.coupling.unwrap();
    let q = start_q();
    let tau = Joints::from([1.0, -2.0, 0.5, 0.3, -0.2, 0.1, 0.05]);
    let ticks = (c.fallback_ramp_s / DT) as u64 + 2;
    // From start-up (gravity only) it ramps to the command, then applies it.
    let o = run(&mut rt, 0, ticks, |k| MasterRtInputs {
        torque: Some(torque_at(k, tau)),
        ..rt_inputs(k, &q, false, Disabled)
    });
    assert_eq!(o.fallback, 0.0);
    assert_eq!(o.joint_torque, tau);
    assert!((o.motor_torque - coupling.motor_torques(&tau)).amax() < 1e-12);
    assert_eq!(o.status & rt_status::TORQUE_STALE, 0);
    // Beyond the motor limits: clipped per motor.
    let big = Joints::from([100.0, 0.0, 0.0, 0.0, 0.0, 0.0, -50.0]);
    let o = rt.step(&MasterRtInputs {
        torque: Some(torque_at(ticks, big)),
        ..rt_inputs(ticks, &q, false, Disabled)
    });
    let limits = &arm.dynamics.as_ref().unwrap().motor_torque_limit_nm;
    assert_ne!(o.status & rt_status::MOTOR_LIMITED, 0);
    for (m, l) in o.motor_torque.iter().zip(limits) {
        assert!(m.abs() <= *l + 1e-12);
    }
    assert!((o.motor_torque[0].abs() - limits[0]).abs() < 1e-12);
}

#[test]
fn no_torque_command_means_gravity_only() {
    let mut rt = rt(shipped_master());
    let q = start_q();
    let g = GravityModel::from_arm7(&freflex(), 1.0)
        .unwrap()
        .compensation(&q);
    let o = rt.step(&rt_inputs(0, &q, false, Disabled));
    assert_eq!(o.fallback, 1.0);
    assert_eq!(o.joint_torque, g);
    assert!(g.norm() > 0.1, "the start pose needs holding: {g}");
    assert_ne!(o.status & rt_status::TORQUE_STALE, 0);
}

/// A stale and a non-finite torque command both ramp from the last good
/// one to gravity-only, never stepping and never through zero.
#[test]
fn stale_or_bad_torque_ramps_to_own_gravity() {
    let c = shipped_master();
    let q = start_q();
    let g = GravityModel::from_arm7(&freflex(), 1.0)
        .unwrap()
        .compensation(&q);
    let tau = g + Joints::from([2.0, -1.0, 0.5, 0.5, -0.3, 0.2, 0.1]);
    let warm = (c.fallback_ramp_s / DT) as u64 + 5;
    for bad in [false, true] {
        let mut rt = rt(c);
        let o = run(&mut rt, 0, warm, |k| MasterRtInputs {
            torque: Some(torque_at(k, tau)),
            ..rt_inputs(k, &q, false, Disabled)
        });
        assert_eq!(o.joint_torque, tau);
        let mut last = o.joint_torque;
        let max_step = (tau - g).abs() * (DT / c.fallback_ramp_s);
        let stale_ticks = (c.torque_stale_s / DT).round() as u64;
        let end = warm + stale_ticks + (c.fallback_ramp_s / DT) as u64 + 5;
        for k in warm..end {
            let torque = if bad {
                let mut t = tau;
                t[3] = f64::NAN;
                torque_at(k, t)
            } else {
                torque_at(warm - 1, tau) // the last one, ageing
            };
            let o = rt.step(&MasterRtInputs {
                torque: Some(torque),
                ..rt_inputs(k, &q, false, Disabled)
            });
            for i in 0..7 {
                let d = (o.joint_torque[i] - last[i]).abs();
                assert!(
                    d <= max_step[i] + 1e-12,
                    "bad={bad} tick {k} joint {i}: step {d}"
                );
            }
            assert!(
                o.joint_torque.norm() > 0.5 * g.norm().min(tau.norm()),
                "never zero"
            );
            if !bad && k + 1 < warm + stale_ticks {
                assert_eq!(o.joint_torque, tau, "tick {k}: still fresh");
            }
            last = o.joint_torque;
        }
        assert!(
            (last - g).amax() < 1e-12,
            "bad={bad}: ends at gravity, {last} vs {g}"
        );
        // A fresh command again ramps back, without a step.
        let o = rt.step(&MasterRtInputs {
            torque: Some(torque_at(end, tau)),
            ..rt_inputs(end, &q, false, Disabled)
        });
        assert!(o.fallback < 1.0 && o.fallback > 0.99);
        assert!((o.joint_torque - last).amax() <= max_step.max() + 1e-12);
    }
}

#[test]
fn a_non_finite_pot_reading_keeps_the_last_angles_and_invalidates() {
    let mut rt = rt(shipped_master());
    let q = start_q();
    run(&mut rt, 0, 20, |k| rt_inputs(k, &q, true, Engaged));
    let mut i = rt_inputs(20, &q, true, Engaged);
    i.motor_angles[2] = f64::NAN;
    let o = rt.step(&i);
    assert_ne!(o.status & rt_status::BAD_IO, 0);
    assert!((o.q - q).amax() < 1e-12);
    assert!(!o.command.valid);
    assert!(o.joint_torque.iter().all(|v| v.is_finite()));
}
