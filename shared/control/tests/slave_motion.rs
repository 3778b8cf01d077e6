//! The Fig. 7 controller against a kinematic plant: free-motion rate
//! tracking, the NTRFC against walls of different stiffness, hybrid
//! position/force, a pass through the θ5 = 0 wrist singularity, and a joint
//! limit. Control-law tests: the arm follows q_cmd exactly.

use crate::slave_common;

use nalgebra::{Isometry3, Vector3, Vector6};
use reflex_control::{OperatorCommand, SolvePath, status};
use reflex_kinematics::pose::rotation_vector;
use slave_common::*;

/// Measured MRF twist between two poses dt apart (CRF axes).
fn twist_between(a: &Isometry3<f64>, b: &Isometry3<f64>, dt: f64) -> Vector6<f64> {
    let v = (b.translation.vector - a.translation.vector) / dt;
    let w = rotation_vector(&(b.rotation * a.rotation.inverse())) / dt;
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

fn engage(plant: &mut Plant) {
    let out = plant.rate(Vector6::zeros());
    assert!(!out.holding(), "did not engage: status {:#x}", out.status);
}

#[test]
fn free_motion_tracks_the_commanded_rate_within_2_percent() {
    let dt = 0.004;
    let mut plant = Plant::new(controller(shipped_config(), dt, home()), home());
    engage(&mut plant);
    let cmd = Vector6::new(0.02, -0.01, 0.015, 0.05, -0.03, 0.04);
    let (v_cmd, w_cmd) = (cmd.fixed_rows::<3>(0).norm(), cmd.fixed_rows::<3>(3).norm());
    let mut checked = 0;
    // 1.2 s: the motion stays well-conditioned (LU path, no slow-down;
    // near a singularity the speed scale is meant to cut the rate).
    for k in 0..300 {
        let before = plant.pose();
        let out = plant.rate(cmd);
        assert_finite(&out);
        assert!(!out.holding());
        let measured = twist_between(&before, &plant.pose(), dt);
        // Settled after the acceleration-limited ramp (a few cycles).
        if k >= 25 {
            let e = measured - cmd;
            let (ev, ew) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            assert!(ev <= 0.02 * v_cmd, "step {k}: linear error {ev} m/s");
            assert!(ew <= 0.02 * w_cmd, "step {k}: angular error {ew} rad/s");
            assert_eq!(out.solver, Some(SolvePath::Lu));
            assert_eq!(out.speed_scale, 1.0);
            checked += 1;
        }
        // The rate path carries the command; no force, no pose error.
        assert!((out.xdot_rate - cmd).amax() < 1e-15);
        assert_eq!(out.xdot_force, Vector6::zeros());
        assert_eq!(out.xdot_total, out.xdot_rate);
    }
    assert_eq!(checked, 275);
}

/// Discrete first-order model of the contact loop: δ_{k+1} = δ_k + dt (v −
/// K_F k_e δ_k), whose pole 1 − dt/τ has time constant −dt / ln(1 − dt/τ).
fn discrete_tau(tau: f64, dt: f64) -> f64 {
    -dt / (1.0 - dt / tau).ln()
}

struct ContactRun {
    steady: f64,
    peak: f64,
    t63: f64,
    lateral_max: f64,
}

fn run_into_wall(stiffness: f64, dt: f64) -> ContactRun {
    let config = shipped_config();
    let mut plant = Plant::new(controller(config, dt, home()), home());
    let start = plant.position();
    plant.plane = Some(Plane {
        normal: Vector3::z(),
        point: start - Vector3::new(0.0, 0.0, 0.005),
        stiffness,
    });
    engage(&mut plant);
    let v = Vector6::new(0.0, 0.0, -0.01, 0.0, 0.0, 0.0);
    let tau = 1.0 / (config.k_force[2] * stiffness);
    let steady_expected = config.k_rate[2] * 0.01 / config.k_force[2];
    let mut contact_at = None;
    let mut t63 = f64::NAN;
    let mut peak = 0.0f64;
    let mut lateral_max = 0.0f64;
    let mut force = 0.0;
    let end = 0.5 + 12.0 * tau;
    while plant.t < end {
        let inputs = plant.inputs(OperatorCommand::Rate(v));
        let f = inputs.wrench;
        let out = plant.step_with(&inputs);
        assert_finite(&out);
        assert!(!out.holding());
        force = f.z.abs();
        if force > 0.0 && contact_at.is_none() {
            contact_at = Some(plant.t - dt);
        }
        if t63.is_nan() && force >= (1.0 - (-1.0f64).exp()) * steady_expected {
            t63 = plant.t - dt - contact_at.expect("force implies contact");
        }
        peak = peak.max(force);
        lateral_max = lateral_max.max(f.x.abs().max(f.y.abs()));
    }
    ContactRun {
        steady: force,
        peak,
        t63,
        lateral_max,
    }
}

#[test]
fn ntrfc_steady_force_is_kr_v_over_kf_whatever_the_wall_stiffness() {
    let config = shipped_config();
    let expected = config.k_rate[2] * 0.01 / config.k_force[2];
    for stiffness in [5e3, 2e4, 1e5] {
        let dt = 0.001;
        let run = run_into_wall(stiffness, dt);
        let tau = 1.0 / (config.k_force[2] * stiffness);
        let tau_d = discrete_tau(tau, dt);
        assert!(
            (run.steady - expected).abs() <= 0.05 * expected,
            "k_e {stiffness}: steady force {} N, expected {expected}",
            run.steady
        );
        assert!(
            run.peak <= 1.2 * expected,
            "k_e {stiffness}: overshoot, peak {} N",
            run.peak
        );
        // A first-order step response reaches 63.2 % at t = τ; the contact
        // starts at an unknown point within the first step, hence ± dt.
        assert!(
            (run.t63 - tau_d).abs() <= 0.3 * tau_d,
            "k_e {stiffness}: t63 {} s, τ {tau} s (discrete {tau_d})",
            run.t63
        );
        assert!(
            run.lateral_max < 1e-9 * expected,
            "lateral force {}",
            run.lateral_max
        );
    }
}

#[test]
fn ntrfc_link_period_of_the_link_rate_still_settles_on_the_same_force() {
    // 250 Hz against the stiffest wall: the discrete pole is 0.8, still
    // well-damped; the steady force does not depend on the period either.
    let config = shipped_config();
    let expected = config.k_rate[2] * 0.01 / config.k_force[2];
    let run = run_into_wall(1e5, 0.004);
    assert!(
        (run.steady - expected).abs() <= 0.05 * expected,
        "{}",
        run.steady
    );
    assert!(run.peak <= 1.2 * expected, "peak {}", run.peak);
    let tau_d = discrete_tau(1.0 / (config.k_force[2] * 1e5), 0.004);
    assert!((run.t63 - tau_d).abs() <= 0.3 * tau_d, "t63 {}", run.t63);
}

#[test]
fn hybrid_regulates_z_force_while_x_and_y_track_motion() {
    let dt = 0.004;
    let mut config = shipped_config();
    // Raibert–Craig by zeros: z force-controlled, x y position (rate)
    // controlled, orientation held by rate control at zero.
    config.k_rate = Vector6::new(1.0, 1.0, 0.0, 1.0, 1.0, 1.0);
    config.k_force = Vector6::new(0.0, 0.0, 0.0005, 0.0, 0.0, 0.0);
    config.wrench_cmd = Vector6::new(0.0, 0.0, -10.0, 0.0, 0.0, 0.0);
    let mut plant = Plant::new(controller(config, dt, home()), home());
    let start = plant.position();
    plant.plane = Some(Plane {
        normal: Vector3::z(),
        point: start - Vector3::new(0.0, 0.0, 0.004),
        stiffness: 2e4,
    });
    engage(&mut plant);
    let cmd = Vector6::new(0.01, -0.005, 0.0, 0.0, 0.0, 0.0);
    let mut checked = 0;
    // Approach at K_F·F_C = 5 mm/s (0.8 s), then τ = 0.1 s: settled by 2.5 s.
    while plant.t < 4.0 {
        let before = plant.pose();
        let inputs = plant.inputs(OperatorCommand::Rate(cmd));
        let out = plant.step_with(&inputs);
        assert_finite(&out);
        assert!(!out.holding());
        if plant.t > 2.5 {
            let fz = inputs.wrench.z;
            assert!((fz + 10.0).abs() <= 0.5, "t {}: F_z {fz} N", plant.t);
            let v = twist_between(&before, &plant.pose(), dt);
            let e = (v.fixed_rows::<2>(0) - cmd.fixed_rows::<2>(0)).norm();
            assert!(e <= 0.02 * cmd.fixed_rows::<2>(0).norm(), "x,y error {e}");
            checked += 1;
        }
    }
    assert!(checked > 300);
}

#[test]
fn pose_mode_passes_through_the_wrist_singularity_smoothly() {
    let dt = 0.004;
    let config = shipped_config();
    let mut q_start = home();
    q_start[4] = 8.0 * DEG;
    let mut q_goal = q_start;
    q_goal[4] = -8.0 * DEG;
    let mut plant = Plant::new(controller(config, dt, q_start), q_start);
    let goal = plant.controller.mrf_pose(&q_goal).0;
    let command = OperatorCommand::Pose {
        position: goal.translation.vector,
        orientation: *goal.rotation.quaternion(),
    };
    // Engage at zero error, then the goal (a master re-anchoring would do
    // the same): the pose path then drives the wrist through θ5 = 0.
    let here = plant.pose();
    let out = plant.step(OperatorCommand::Pose {
        position: here.translation.vector,
        orientation: *here.rotation.quaternion(),
    });
    assert!(!out.holding());
    let mut crossed = false;
    let mut damped = false;
    let mut max_linear = 0.0f64;
    let mut max_angular = 0.0f64;
    while plant.t < 8.0 {
        let before = plant.pose();
        let out = plant.step(command);
        assert_finite(&out);
        assert!(!out.holding(), "held at t {}", plant.t);
        for i in 0..6 {
            assert!(
                out.qd_cmd[i].abs() <= config.joint_rate_limits[i] * (1.0 + 1e-12),
                "joint {i} rate {}",
                out.qd_cmd[i]
            );
        }
        damped |= out.solver == Some(SolvePath::Damped);
        crossed |= plant.q[4] < 0.0;
        let v = twist_between(&before, &plant.pose(), dt);
        max_linear = max_linear.max(v.fixed_rows::<3>(0).norm());
        max_angular = max_angular.max(v.fixed_rows::<3>(3).norm());
    }
    assert!(damped, "never used the damped path");
    assert!(crossed, "θ5 never crossed zero: {}", plant.q[4]);
    // Continuity: no step moved the MRF faster than the largest pose-loop
    // rate at the start (K_P times the initial error).
    let e0 = reflex_kinematics::pose_difference(&goal, &plant.controller.mrf_pose(&q_start).0);
    let bound_v = config.k_pose[0] * e0.fixed_rows::<3>(0).norm() * 1.05;
    let bound_w = config.k_pose[3] * e0.fixed_rows::<3>(3).norm() * 1.05;
    assert!(
        max_linear <= bound_v,
        "MRF jumped: {max_linear} m/s > {bound_v}"
    );
    assert!(
        max_angular <= bound_w,
        "MRF jumped: {max_angular} rad/s > {bound_w}"
    );
    let e = reflex_kinematics::pose_difference(&goal, &plant.pose());
    assert!(
        e.fixed_rows::<3>(0).norm() < 1e-3,
        "final position error {e}"
    );
    assert!(
        e.fixed_rows::<3>(3).norm() < 0.5 * DEG,
        "final orientation error {e}"
    );
}

#[test]
fn joint_limit_stops_at_limit_minus_margin_never_beyond() {
    let dt = 0.004;
    let config = shipped_config();
    let mut q0 = home();
    q0[0] = 130.0 * DEG;
    let mut plant = Plant::new(controller(config, dt, q0), q0);
    let (_, upper) = plant.controller.joint_bounds();
    assert!((upper[0] - 145.0 * DEG).abs() < 1e-12, "147° − 2° margin");
    engage(&mut plant);
    let omega = 0.3;
    let mut at_limit_seen = false;
    let mut was_at_limit = false;
    // Spin the MRF about the base axis (joint 1): v = ω × p.
    while plant.t < 3.0 {
        let p = plant.position();
        let w = Vector3::new(0.0, 0.0, omega);
        let v = w.cross(&p);
        let out = plant.step(OperatorCommand::Rate(Vector6::new(
            v.x, v.y, v.z, 0.0, 0.0, omega,
        )));
        assert_finite(&out);
        assert!(
            out.q_cmd[0] <= upper[0],
            "beyond the limit: {}",
            out.q_cmd[0] / DEG
        );
        if was_at_limit {
            assert_eq!(out.qd_cmd[0], 0.0, "rate into the limit must be zero");
            assert!(out.status & status::JOINT_LIMIT != 0);
        }
        was_at_limit = out.status & status::at_limit(0) != 0;
        at_limit_seen |= was_at_limit;
    }
    assert!(at_limit_seen);
    assert!(
        (plant.q[0] - upper[0]).abs() < 1e-9,
        "stopped at {}°",
        plant.q[0] / DEG
    );
    // Away from the limit the joint moves freely again.
    let q_at = plant.q[0];
    for _ in 0..50 {
        let p = plant.position();
        let w = Vector3::new(0.0, 0.0, -omega);
        let v = w.cross(&p);
        plant.step(OperatorCommand::Rate(Vector6::new(
            v.x, v.y, v.z, 0.0, 0.0, -omega,
        )));
    }
    assert!(
        plant.q[0] < q_at - 1.0 * DEG,
        "did not back off: {}",
        plant.q[0] / DEG
    );
}
