//! The six joint servos on the simulated servo CPU, against the joint
//! dynamics: step response, integral action, torque limits, quantisation.

// Joint-indexed loops read as the physics does.
#![allow(clippy::needless_range_loop)]

use crate::common;

use reflex_kinematics::JointLimit;
use reflex_merlin_proto::EncoderScale;
use reflex_sim::{ArmDynamics, JointServos, JointsConfig, ServoConfig};

const SUBSTEPS: usize = 4;

struct Loop {
    arm: ArmDynamics,
    servos: JointServos,
    scale: EncoderScale,
    period: f64,
    max_abs_torque: [f64; 6],
}

impl Loop {
    fn new(servo: ServoConfig, joints: JointsConfig, q0: [f64; 6]) -> Self {
        let limits = common::merlin().chain.as_six().unwrap().limits;
        Self::with_limits(servo, joints, q0, limits)
    }

    fn with_limits(
        servo: ServoConfig,
        joints: JointsConfig,
        q0: [f64; 6],
        limits: [JointLimit; 6],
    ) -> Self {
        Self {
            arm: ArmDynamics::new(joints, limits, q0),
            servos: JointServos::new(&servo, &joints),
            scale: servo.scale,
            period: servo.period_s(),
            max_abs_torque: [0.0; 6],
        }
    }

    /// One servo period with external joint torques `ext`; returns the torque.
    fn step(&mut self, q_ref: &[f64; 6], ext: &[f64; 6]) -> [f64; 6] {
        let counts = self.scale.to_counts(&self.arm.q).unwrap();
        let q_meas = self.scale.to_rad(&counts);
        let tau = self.servos.update(&q_meas, q_ref, &[0.0; 6]);
        for j in 0..6 {
            self.max_abs_torque[j] = self.max_abs_torque[j].max(tau[j].abs());
        }
        for _ in 0..SUBSTEPS {
            self.arm.integrate(&tau, ext, self.period / SUBSTEPS as f64);
        }
        tau
    }
}

const Q0: [f64; 6] = [0.0, -0.785, 0.524, 0.0, 0.785, 0.0];

#[test]
fn step_target_settles_with_small_overshoot_and_zero_steady_state_error() {
    // Bounds stated for the default gains: overshoot ≤ 10 % of the step
    // (8 % from the integral's zero), within 2 % after < 1 s.
    let joints = JointsConfig::default();
    let servo = ServoConfig::default();
    let mut lp = Loop::new(servo, joints, Q0);
    let step = 0.02; // rad on every joint
    let target: [f64; 6] = std::array::from_fn(|j| Q0[j] + step);
    let mut peak = [0.0f64; 6];
    let mut settled_at = [None; 6];
    for k in 0..5000 {
        lp.step(&target, &[0.0; 6]);
        for j in 0..6 {
            let progress = (lp.arm.q[j] - Q0[j]) / step;
            peak[j] = peak[j].max(progress);
            let inside = (progress - 1.0).abs() < 0.02;
            if !inside {
                settled_at[j] = None;
            } else if settled_at[j].is_none() {
                settled_at[j] = Some(k);
            }
        }
    }
    let res = servo.scale.resolution_rad();
    eprintln!(
        "step 0.02 rad: overshoot % {:?}",
        peak.map(|p| ((p - 1.0) * 1000.0).round() / 10.0)
    );
    eprintln!("step 0.02 rad: settled within 2 % at ms {settled_at:?}");
    for j in 0..6 {
        let overshoot = peak[j] - 1.0;
        assert!(
            overshoot <= 0.10,
            "joint {}: overshoot {:.1} %",
            j + 1,
            overshoot * 100.0
        );
        let t = settled_at[j].expect("settles within 2 %");
        assert!(t < 1000, "joint {}: settles within 2 % after {t} ms", j + 1);
        // Integral action: the error ends within two encoder counts.
        let err = (target[j] - lp.arm.q[j]).abs();
        assert!(
            err <= 2.0 * res[j] + 1e-12,
            "joint {}: steady-state error {err:e} rad",
            j + 1
        );
    }
}

#[test]
fn integral_removes_the_error_of_a_constant_load() {
    let joints = JointsConfig::default();
    let servo = ServoConfig::default();
    let mut lp = Loop::new(servo, joints, Q0);
    // A steady external load, a quarter of each torque limit.
    let load: [f64; 6] = std::array::from_fn(|j| 0.25 * joints.torque_limit_nm[j]);
    let mut worst_transient = [0.0f64; 6];
    let mut worst_late = [0.0f64; 6];
    for k in 0..6000 {
        lp.step(&Q0, &load);
        for j in 0..6 {
            let e = (lp.arm.q[j] - Q0[j]).abs();
            worst_transient[j] = worst_transient[j].max(e);
            if k >= 5000 {
                worst_late[j] = worst_late[j].max(e);
            }
        }
    }
    let res = servo.scale.resolution_rad();
    for j in 0..6 {
        // Without integral the offset would be load / Kp.
        let p_only = load[j] / servo.kp_nm_per_rad[j];
        assert!(worst_transient[j] < p_only, "joint {}", j + 1);
        let err = worst_late[j];
        // Within the quantisation limit cycle (a few counts) over the last second.
        assert!(
            err <= 3.0 * res[j] + 1e-12,
            "joint {}: error {err:e} rad under load, P-only would be {p_only:e}",
            j + 1
        );
        assert!(
            (lp.servos.integral()[j] + load[j]).abs() < 0.05 * load[j],
            "joint {}: integral carries the load",
            j + 1
        );
    }
}

#[test]
fn torque_limits_are_never_exceeded_and_the_integral_does_not_wind_up() {
    let joints = JointsConfig::default();
    let servo = ServoConfig::default();
    let mut lp = Loop::new(servo, joints, Q0);
    // A far target saturates every drive for a long time.
    let target: [f64; 6] = std::array::from_fn(|j| Q0[j] + 0.5);
    let mut saturated_ticks = 0;
    for _ in 0..2000 {
        let tau = lp.step(&target, &[0.0; 6]);
        if tau
            .iter()
            .zip(&joints.torque_limit_nm)
            .any(|(t, l)| t.abs() >= *l)
        {
            saturated_ticks += 1;
        }
    }
    assert!(
        saturated_ticks > 10,
        "the test must actually saturate the drives"
    );
    for j in 0..6 {
        assert!(
            lp.max_abs_torque[j] <= joints.torque_limit_nm[j],
            "joint {}",
            j + 1
        );
        assert!(lp.servos.integral()[j].abs() <= servo.integral_limit_nm[j]);
    }
    // Anti-windup: arriving after a long saturation, the overshoot stays small.
    for j in 0..6 {
        let overshoot = (lp.arm.q[j] - target[j]) / 0.5;
        assert!(
            overshoot < 0.05,
            "joint {}: {:.1} % past the target after saturating",
            j + 1,
            overshoot * 100.0
        );
    }
    // The dynamics clamp too, whatever torque a caller asks for.
    let mut arm = ArmDynamics::new(joints, lp.arm.limits().to_owned(), Q0);
    let before = arm.qd;
    arm.integrate(&[1e9; 6], &[0.0; 6], 0.001);
    for j in 0..6 {
        let max_dv = joints.torque_limit_nm[j] / joints.inertia_kg_m2[j] * 0.001;
        assert!(
            arm.qd[j] - before[j] <= max_dv * (1.0 + 1e-9),
            "joint {}",
            j + 1
        );
    }
}

#[test]
fn encoder_quantisation_is_visible_at_the_configured_resolution() {
    // A coarse 4096-count encoder: the servo can only hold to its counts.
    let joints = JointsConfig::default();
    let servo = ServoConfig {
        scale: EncoderScale::new([4096; 6]).unwrap(),
        ..ServoConfig::default()
    };
    let res = servo.scale.resolution_rad()[0];
    assert!((res - std::f64::consts::TAU / 4096.0).abs() < 1e-15);
    let mut lp = Loop::new(servo, joints, [0.0, -0.785, 0.524, 0.0, 0.785, 0.0]);
    // A target between two counts: the measured value sits on a count.
    let target: [f64; 6] = std::array::from_fn(|j| Q0[j] + 10.4 * res);
    let mut measured_values = std::collections::BTreeSet::new();
    for k in 0..3000 {
        lp.step(&target, &[0.0; 6]);
        if k > 2000 {
            let c = lp.scale.to_counts(&lp.arm.q).unwrap();
            let back = lp.scale.to_rad(&c);
            // Reported angles are whole multiples of the resolution.
            assert!((back[0] / res - (back[0] / res).round()).abs() < 1e-9);
            measured_values.insert(c[0]);
        }
    }
    // The true angle ends within about one count of the target, but the
    // measurement can only show whole counts around it.
    for j in 0..6 {
        assert!(
            (lp.arm.q[j] - target[j]).abs() < 1.5 * res,
            "joint {}",
            j + 1
        );
    }
    let expected: i32 = (target[0] / res).round() as i32;
    assert!(
        measured_values.iter().all(|c| (c - expected).abs() <= 1),
        "{measured_values:?} vs {expected}"
    );
}

#[test]
fn hard_stops_hold_the_joint_inside_its_range() {
    let joints = JointsConfig::default();
    let servo = ServoConfig::default();
    let limits = common::merlin().chain.as_six().unwrap().limits;
    let mut q0 = Q0;
    q0[4] = limits[4].max - 0.01;
    let mut lp = Loop::with_limits(servo, joints, q0, limits);
    let mut target = q0;
    target[4] = limits[4].max + 0.2;
    for _ in 0..1000 {
        lp.step(&target, &[0.0; 6]);
        assert!(lp.arm.q[4] <= limits[4].max);
    }
    assert_eq!(lp.arm.q[4], limits[4].max);
}
