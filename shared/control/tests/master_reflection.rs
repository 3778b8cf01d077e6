//! `ForceReflection`: the sign and scale of the task term, its ramps (engage,
//! release, reflect, stale wrench, fault), the torque rate limit, the grip
//! limits, gravity against `GravityModel`, return-to-centre, walls, damping.

use crate::master_common::*;

use nalgebra::{Isometry3, Translation3, Vector3, Vector6};
use reflex_control::{
    ForceReflection, Joints, MasterConfig, MasterMode, ReflectionInputs, ReflectionOutputs,
    SupervisorState,
};
use reflex_kinematics::dynamics::GravityModel;
use reflex_status::MasterTorqueStatus;

use SupervisorState::{Disabled, Engaged, Fault};

/// The slave pushing down onto a surface with 20 N (F_M, CRF).
fn pushing_down() -> Vector6<f64> {
    Vector6::new(0.0, 0.0, -20.0, 0.0, 0.0, 0.0)
}

fn step(fr: &mut ForceReflection, i: &ReflectionInputs) -> ReflectionOutputs {
    fr.step(i).expect("finite input")
}

/// Asserts no joint torque changed faster than the rate limit.
fn assert_rate_limited(c: &MasterConfig, before: &Joints, after: &Joints, what: &str) {
    for i in 0..7 {
        let d = (after[i] - before[i]).abs();
        let max = c.torque_rate_limit_nm_s[i] * DT;
        assert!(
            d <= max + 1e-12,
            "{what}: joint {i} changed {d} N·m > {max}"
        );
    }
}

fn grip_at(fr: &ForceReflection, q: &Joints) -> Isometry3<f64> {
    fr.kinematics().grip(q).0
}

/// Runs `n` ticks from `k0`, checking the rate limit on every one.
fn run(
    fr: &mut ForceReflection,
    k0: u64,
    n: u64,
    mut f: impl FnMut(u64) -> ReflectionInputs,
) -> ReflectionOutputs {
    let c = *fr.config();
    let mut last: Option<ReflectionOutputs> = None;
    for k in k0..k0 + n {
        let o = step(fr, &f(k));
        if let Some(l) = last {
            assert_rate_limited(&c, &l.tau, &o.tau, &format!("tick {k}"));
        }
        last = Some(o);
    }
    last.unwrap()
}

fn ramp_ticks(c: &MasterConfig) -> u64 {
    (c.reflect_ramp_s / DT).round() as u64
}

#[test]
fn task_term_pushes_the_hand_up_when_the_slave_pushes_down() {
    let c = task_only();
    let mut fr = reflection(c);
    let q = start_q();
    let reference = grip_at(&fr, &q);
    let o = run(&mut fr, 0, ramp_ticks(&c) + 200, |k| {
        fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
    });
    assert_eq!(o.reflection_scale, 1.0);
    let expected = Vector6::new(0.0, 0.0, 20.0 * c.force_scale, 0.0, 0.0, 0.0);
    assert!(
        (o.grip_wrench - expected).amax() < 1e-12,
        "{}",
        o.grip_wrench
    );
    let (_, j) = fr.kinematics().grip(&q);
    assert!((o.task - j.transpose() * expected).amax() < 1e-12);
    assert!((o.tau - (o.gravity + o.task)).amax() < 1e-12);
    // Moments reflect with moment_scale, through the same minus sign.
    let mut fr = reflection(c);
    let m = Vector6::new(0.0, 0.0, 0.0, 0.4, 0.0, -0.2);
    let o = run(&mut fr, 0, ramp_ticks(&c) + 200, |k| {
        fr_inputs(k, &q, reference, m, true, Engaged)
    });
    let expected = Vector6::new(
        0.0,
        0.0,
        0.0,
        -0.4 * c.moment_scale,
        0.0,
        0.2 * c.moment_scale,
    );
    assert!(
        (o.grip_wrench - expected).amax() < 1e-12,
        "{}",
        o.grip_wrench
    );
}

#[test]
fn the_command_rotation_maps_the_wrench_back_to_master_axes() {
    let mut c = task_only();
    c.command_rotation = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 90.0 * DEG);
    let fr = reflection(c);
    // CRF +y is master +x under Rz(90°): a slave force along CRF +y is felt along −x.
    let w = fr.reflected(&Vector6::new(0.0, 10.0, 0.0, 0.0, 0.0, 0.0));
    let expected = Vector6::new(-10.0 * c.force_scale, 0.0, 0.0, 0.0, 0.0, 0.0);
    assert!((w - expected).amax() < 1e-12, "{w}");
}

#[test]
fn engaging_in_contact_ramps_the_task_term_in_without_a_step() {
    let c = task_only();
    let mut fr = reflection(c);
    let q = start_q();
    let reference = grip_at(&fr, &q);
    // In contact, deadman held, but not engaged yet: gravity only.
    let o = run(&mut fr, 0, 100, |k| {
        fr_inputs(k, &q, reference, pushing_down(), true, Disabled)
    });
    assert_eq!(o.reflection_scale, 0.0);
    assert_eq!(o.task, Joints::zeros());
    assert_eq!(o.tau, o.gravity);
    // Engage: the scale rises by dt/ramp each tick, every torque within the rate limit.
    let mut prev = o;
    let n = ramp_ticks(&c);
    for k in 100..100 + n + 5 {
        let o = step(
            &mut fr,
            &fr_inputs(k, &q, reference, pushing_down(), true, Engaged),
        );
        let ds = o.reflection_scale - prev.reflection_scale;
        assert!(
            ds <= DT / c.reflect_ramp_s + 1e-12,
            "tick {k}: scale stepped by {ds}"
        );
        assert_rate_limited(&c, &prev.tau, &o.tau, &format!("engage tick {k}"));
        if k == 100 {
            // The first engaged tick: one ramp step of the full task term.
            let s = o.reflection_scale;
            assert!((s - DT / c.reflect_ramp_s).abs() < 1e-12, "{s}");
            let full = Vector6::new(0.0, 0.0, 20.0 * c.force_scale, 0.0, 0.0, 0.0);
            assert!((o.grip_wrench - full * s).amax() < 1e-12);
        }
        prev = o;
    }
    assert_eq!(prev.reflection_scale, 1.0);
}

#[test]
fn deadman_release_mid_contact_ramps_the_task_out_within_the_ramp() {
    let c = task_only();
    let mut fr = reflection(c);
    let q = start_q();
    let reference = grip_at(&fr, &q);
    let n = ramp_ticks(&c);
    let o = run(&mut fr, 0, n + 50, |k| {
        fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
    });
    assert_eq!(o.reflection_scale, 1.0);
    let full = o.task;
    // The supervisor disengages on the release; either way the task ramps out.
    let o = run(&mut fr, n + 50, n, |k| {
        fr_inputs(k, &q, reference, pushing_down(), false, Disabled)
    });
    assert!(
        o.reflection_scale <= 1e-9,
        "ramped out within {} s",
        c.reflect_ramp_s
    );
    assert!(o.task.amax() <= 1e-9 * full.amax().max(1.0));
    assert!((o.tau - o.gravity).amax() < 1e-9);
}

#[test]
fn reflect_switch_turns_the_task_term_off_and_on_by_ramps() {
    let c = task_only();
    let mut fr = reflection(c);
    let q = start_q();
    let reference = grip_at(&fr, &q);
    let n = ramp_ticks(&c);
    run(&mut fr, 0, n + 10, |k| {
        fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
    });
    let off = |k| ReflectionInputs {
        reflect: false,
        ..fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
    };
    let half = run(&mut fr, n + 10, n / 2, off);
    assert!(
        (half.reflection_scale - 0.5).abs() < 0.01,
        "{}",
        half.reflection_scale
    );
    let o = run(&mut fr, n + 10 + n / 2, n, off);
    assert_eq!(o.reflection_scale, 0.0);
    let o = run(&mut fr, 3 * n, n + 1, |k| {
        fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
    });
    assert_eq!(o.reflection_scale, 1.0);
}

#[test]
fn a_stale_or_bad_wrench_ramps_the_task_out_from_its_last_value() {
    let c = task_only();
    let q = start_q();
    let n = ramp_ticks(&c);
    for case in ["stale", "nan", "flagged"] {
        let mut fr = reflection(c);
        let reference = grip_at(&fr, &q);
        let o = run(&mut fr, 0, n + 10, |k| {
            fr_inputs(k, &q, reference, pushing_down(), true, Engaged)
        });
        let held = o.grip_wrench;
        let k0 = n + 10;
        let stale_ticks = (c.wrench_stale_s / DT).round() as u64 + 1;
        let bad = |k: u64| {
            let mut i = fr_inputs(k, &q, reference, pushing_down(), true, Engaged);
            let w = i.wrench.as_mut().unwrap();
            match case {
                "stale" => w.stamp_ns = (k0 - 1) * DT_NS,
                "nan" => w.crf[2] = f64::NAN,
                _ => w.ok = false,
            }
            i
        };
        let o = run(&mut fr, k0, 10, bad);
        if case == "stale" {
            assert_eq!(o.reflection_scale, 1.0, "still fresh inside the bound");
        } else {
            // Ramping out from the last good wrench, not from the bad one.
            assert_ne!(o.status & MasterTorqueStatus::STALE_INPUT.bits(), 0);
            let s = o.reflection_scale;
            assert!(s < 1.0 && s > 0.9, "{case}: {s}");
            assert!((o.grip_wrench - held * s).amax() < 1e-12);
        }
        let o = run(&mut fr, k0 + 10, n + stale_ticks, bad);
        assert_ne!(o.status & MasterTorqueStatus::STALE_INPUT.bits(), 0);
        assert_eq!(o.reflection_scale, 0.0, "{case}");
        assert_eq!(o.task, Joints::zeros());
    }
}

#[test]
fn a_wrench_jump_never_reaches_the_hand_as_a_step() {
    let c = task_only();
    let mut fr = reflection(c);
    let q = start_q();
    let reference = grip_at(&fr, &q);
    let n = ramp_ticks(&c);
    run(&mut fr, 0, n + 10, |k| {
        fr_inputs(k, &q, reference, Vector6::zeros(), true, Engaged)
    });
    let jump = Vector6::new(30.0, -200.0, -150.0, 5.0, 0.0, 3.0);
    let o = run(&mut fr, n + 10, 500, |k| {
        fr_inputs(k, &q, reference, jump, true, Engaged)
    });
    assert_ne!(o.status & MasterTorqueStatus::LIMITED.bits(), 0);
    // Clipped grip force and moment.
    let f = o.grip_wrench.fixed_rows::<3>(0).norm();
    let m = o.grip_wrench.fixed_rows::<3>(3).norm();
    assert!((f - c.grip_force_max_n).abs() < 1e-9, "{f}");
    assert!((m - c.grip_moment_max_nm).abs() < 1e-9, "{m}");
}

#[test]
fn the_gravity_term_is_the_arm_files_gravity_model() {
    let arm = freflex();
    let model = GravityModel::from_arm7(&arm, 1.0).unwrap();
    let mut fr = reflection(task_only());
    let mut q = start_q();
    for k in 0..5u64 {
        q[1] += 5.0 * DEG;
        q[3] += 3.0 * DEG;
        let reference = grip_at(&fr, &q);
        let o = step(
            &mut fr,
            &fr_inputs(k * 1000, &q, reference, Vector6::zeros(), false, Disabled),
        );
        assert_eq!(o.gravity, model.compensation(&q), "pose {k}");
    }
    // Off: no gravity term.
    let mut c = task_only();
    c.gravity_compensation = false;
    let mut fr = reflection(c);
    let i = fr_inputs(0, &q, grip_at(&fr, &q), Vector6::zeros(), false, Disabled);
    let o = step(&mut fr, &i);
    assert_eq!(o.gravity, Joints::zeros());
    // A wrong mass scales it (the drift it causes is the sim's test).
    let mut c = task_only();
    c.gravity_mass_scale = 1.2;
    let mut fr = reflection(c);
    let i = fr_inputs(0, &q, grip_at(&fr, &q), Vector6::zeros(), false, Disabled);
    let o = step(&mut fr, &i);
    assert!((o.gravity - model.compensation(&q) * 1.2).amax() < 1e-12);
}

/// The reference placed so that grip − reference = `d` (World).
fn reference_offset(fr: &ForceReflection, q: &Joints, d: Vector3<f64>) -> Isometry3<f64> {
    let g = grip_at(fr, q);
    Isometry3::from_parts(Translation3::from(g.translation.vector - d), g.rotation)
}

#[test]
fn return_to_centre_is_constant_outside_its_radius_and_linear_inside() {
    let mut c = task_only();
    c.rtc_force_n = 2.0;
    let q = start_q();
    let dir = Vector3::new(1.0, -2.0, 0.5).normalize();
    for (dist, fraction) in [
        (0.05, 1.0),
        (0.02, 1.0),
        (0.5 * c.rtc_radius_m, 0.5),
        (0.0, 0.0),
    ] {
        let mut fr = reflection(c);
        let reference = reference_offset(&fr, &q, dir * dist);
        let o = step(
            &mut fr,
            &fr_inputs(0, &q, reference, Vector6::zeros(), true, Engaged),
        );
        let (_, j) = fr.kinematics().grip(&q);
        let force = -dir * (c.rtc_force_n * fraction);
        let expected = j.fixed_rows::<3>(0).transpose() * force;
        assert!(
            (o.return_to_centre - expected).amax() < 1e-12,
            "at {dist} m"
        );
        // Deadman released or pose mode: none.
        let mut fr = reflection(c);
        let o = step(
            &mut fr,
            &fr_inputs(0, &q, reference, Vector6::zeros(), false, Disabled),
        );
        assert_eq!(o.return_to_centre, Joints::zeros());
        let mut pose = c;
        pose.mode = MasterMode::Pose;
        let mut fr = reflection(pose);
        let o = step(
            &mut fr,
            &fr_inputs(0, &q, reference, Vector6::zeros(), true, Engaged),
        );
        assert_eq!(o.return_to_centre, Joints::zeros());
    }
}

#[test]
fn walls_push_back_off_the_dominant_axis_with_their_stiffness() {
    let mut c = task_only();
    c.wall_stiffness_n_per_m = 300.0;
    let q = start_q();
    let mut fr = reflection(c);
    let (_, j) = fr.kinematics().grip(&q);
    let jl = j.fixed_rows::<3>(0).transpose();
    let wall = |fr: &mut ForceReflection, k: u64, d: Vector3<f64>| {
        let reference = reference_offset(fr, &q, d);
        step(
            fr,
            &fr_inputs(k, &q, reference, Vector6::zeros(), true, Engaged),
        )
    };
    // Mostly along z (pushing down), 4 mm off in x: the wall pushes x back.
    let o = wall(&mut fr, 0, Vector3::new(0.004, 0.0, -0.03));
    assert_eq!(o.dominant_axis, Some(2));
    let expected = jl * Vector3::new(-300.0 * 0.004, 0.0, 0.0);
    assert!((o.walls - expected).amax() < 1e-12);
    // Hysteresis: x grows past z but not by the factor: z stays dominant.
    let o = wall(&mut fr, 1, Vector3::new(0.033, 0.0, -0.03));
    assert_eq!(o.dominant_axis, Some(2));
    let o = wall(&mut fr, 2, Vector3::new(0.04, 0.001, -0.03));
    assert_eq!(o.dominant_axis, Some(0));
    let expected = jl * Vector3::new(0.0, -0.3, 300.0 * 0.03);
    assert!((o.walls - expected).amax() < 1e-12);
    // Inside the deadband: no walls, and the axis is forgotten.
    let o = wall(&mut fr, 3, Vector3::new(0.001, 0.0, 0.0));
    assert_eq!(o.dominant_axis, None);
    assert_eq!(o.walls, Joints::zeros());
}

#[test]
fn damping_opposes_the_grip_velocity_in_both_modes() {
    for mode in [MasterMode::Rate, MasterMode::Pose] {
        let mut c = task_only();
        c.mode = mode;
        c.damping_ns_per_m = 5.0;
        c.damping_nms_per_rad = 0.05;
        let mut fr = reflection(c);
        let q = start_q();
        let qd = Joints::from([0.2, -0.1, 0.3, 0.1, -0.2, 0.4, 0.1]);
        let mut i = fr_inputs(0, &q, grip_at(&fr, &q), Vector6::zeros(), false, Disabled);
        i.qd = qd;
        let o = step(&mut fr, &i);
        let (_, j) = fr.kinematics().grip(&q);
        let v = j * qd;
        let wrench = Vector6::new(
            -5.0 * v[0],
            -5.0 * v[1],
            -5.0 * v[2],
            -0.05 * v[3],
            -0.05 * v[4],
            -0.05 * v[5],
        );
        assert!(
            (o.damping - j.transpose() * wrench).amax() < 1e-12,
            "{mode:?}"
        );
        assert!(o.damping.dot(&qd) < 0.0, "dissipates");
    }
}

#[test]
fn a_fault_ramps_everything_but_gravity_out() {
    let c = shipped_master();
    let mut fr = reflection(c);
    let q = start_q();
    let qd = Joints::from_element(0.05);
    let reference = reference_offset(&fr, &q, Vector3::new(0.004, 0.0, -0.03));
    let with = |k, system| ReflectionInputs {
        qd,
        ..fr_inputs(k, &q, reference, pushing_down(), true, system)
    };
    let n = ramp_ticks(&c);
    let o = run(&mut fr, 0, n + 10, |k| with(k, Engaged));
    assert!(o.task.amax() > 0.1 && o.walls.amax() > 0.0 && o.damping.amax() > 0.0);
    let o = run(&mut fr, n + 10, n + 1, |k| with(k, Fault));
    assert_ne!(o.status & MasterTorqueStatus::FAULT_HOLD.bits(), 0);
    for (name, t) in [
        ("task", o.task),
        ("rtc", o.return_to_centre),
        ("walls", o.walls),
        ("damping", o.damping),
    ] {
        assert_eq!(t, Joints::zeros(), "{name}");
    }
    assert!((o.tau - o.gravity).amax() < 1e-12);
}

#[test]
fn a_non_finite_master_state_computes_nothing() {
    let mut fr = reflection(shipped_master());
    let q = start_q();
    let mut i = fr_inputs(0, &q, grip_at(&fr, &q), Vector6::zeros(), true, Engaged);
    i.q[4] = f64::NAN;
    assert!(fr.step(&i).is_err());
}
