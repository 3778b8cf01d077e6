//! Hold, engage and fault behaviour of the slave controller (docs/architecture.md §6):
//! deadman release mid-motion, stale / invalid / faulted inputs, non-finite
//! inputs, the engage rule.

use crate::slave_common;

use nalgebra::{Quaternion, Vector3, Vector6};
use reflex_control::{NonFiniteInput, OperatorCommand, SlaveFault, SlaveInputs, status};
use slave_common::*;

const DT: f64 = 0.004;

fn moving_plant() -> (Plant, OperatorCommand) {
    let mut plant = Plant::new(controller(shipped_config(), DT, home()), home());
    assert!(!plant.rate(Vector6::zeros()).holding(), "engage");
    let cmd = rate([0.05, 0.0, -0.02, 0.0, 0.1, 0.0]);
    for _ in 0..100 {
        assert!(!plant.step(cmd).holding());
    }
    (plant, cmd)
}

/// Steps `inputs_for` until the MRF speed falls below 1 mm/s; returns the
/// time that took, then checks it stays put (drift) for 2 s more.
fn assert_stops_and_holds(
    plant: &mut Plant,
    mut inputs_for: impl FnMut(&Plant) -> SlaveInputs,
    expect_bits: u32,
) -> f64 {
    let t0 = plant.t;
    let mut stopped_at = None;
    let mut rest = Vector3::zeros();
    while plant.t < t0 + 2.5 {
        let before = plant.position();
        let inputs = inputs_for(plant);
        let out = plant.step_with(&inputs);
        assert_finite(&out);
        assert!(out.holding(), "not holding at t {}", plant.t);
        assert_eq!(
            out.status & expect_bits,
            expect_bits,
            "status {:#x}",
            out.status
        );
        let speed = (plant.position() - before).norm() / DT;
        match stopped_at {
            None if speed < 1e-3 => {
                stopped_at = Some(plant.t - t0);
                rest = plant.position();
            }
            None => {}
            Some(_) => {
                let drift = (plant.position() - rest).norm();
                assert!(drift < 0.5e-3, "drift {drift} m");
                assert!(speed < 1e-3, "moving again: {speed} m/s");
            }
        }
    }
    let stopped = stopped_at.expect("never stopped");
    // Held means held: commanded angles exactly constant now.
    let q = *plant.controller.q_cmd();
    let inputs = inputs_for(plant);
    plant.step_with(&inputs);
    assert_eq!(*plant.controller.q_cmd(), q);
    assert_eq!(*plant.controller.qd_cmd(), Vector6::zeros());
    stopped
}

#[test]
fn deadman_release_mid_motion_stops_within_50_ms_without_drift() {
    let (mut plant, cmd) = moving_plant();
    let speed_before = {
        let p = plant.position();
        plant.step(cmd);
        (plant.position() - p).norm() / DT
    };
    assert!(speed_before > 0.04, "was moving at {speed_before} m/s");
    // The command itself stays non-zero: the deadman alone must stop it.
    let stopped = assert_stops_and_holds(
        &mut plant,
        |p| SlaveInputs {
            deadman: false,
            ..p.inputs(cmd)
        },
        status::HOLDING | status::DEADMAN_RELEASED,
    );
    assert!(stopped <= 0.050, "stopped after {stopped} s");

    // Pressed again with the rate still commanded: no engage (no jump).
    for _ in 0..10 {
        let out = plant.step(cmd);
        assert!(out.holding() && out.status & status::AWAITING_ENGAGE != 0);
        assert_eq!(out.qd_cmd, Vector6::zeros());
    }
    // Near-zero command: engages, then follows the command again.
    assert!(
        !plant
            .rate(Vector6::new(0.001, 0.0, 0.0, 0.0, 0.0, 0.0))
            .holding()
    );
    assert!(!plant.step(cmd).holding());
}

#[test]
fn engage_needs_near_zero_rate() {
    let mut plant = Plant::new(controller(shipped_config(), DT, home()), home());
    let q0 = plant.q;
    for _ in 0..20 {
        let out = plant.step(rate([0.02, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert!(out.holding());
        assert!(out.status & status::AWAITING_ENGAGE != 0);
        // The path is still computed and reported.
        assert!((out.xdot_rate[0] - 0.02).abs() < 1e-15);
    }
    assert_eq!(plant.q, q0);
    let out = plant.step(rate([0.004, 0.0, 0.0, 0.0, 0.0, 0.008]));
    assert!(!out.holding(), "within the engage thresholds");
}

#[test]
fn stale_command_holds_and_fresh_command_reengages() {
    let (mut plant, cmd) = moving_plant();
    let stale = shipped_config().command_stale_s * 1.2;
    let stopped = assert_stops_and_holds(
        &mut plant,
        |p| SlaveInputs {
            command_age_s: stale,
            ..p.inputs(cmd)
        },
        status::HOLDING | status::STALE_INPUT,
    );
    assert!(stopped <= 0.050);
    assert!(
        plant.controller.fault().is_none(),
        "stale is a hold, not a fault"
    );
    assert!(!plant.rate(Vector6::zeros()).holding(), "re-engage");
}

#[test]
fn stale_wrench_holds_only_while_the_wrench_path_is_on() {
    let (mut plant, cmd) = moving_plant();
    let stale = shipped_config().wrench_stale_s * 1.5;
    assert_stops_and_holds(
        &mut plant,
        |p| SlaveInputs {
            wrench_age_s: stale,
            ..p.inputs(cmd)
        },
        status::HOLDING | status::STALE_INPUT,
    );

    let mut config = shipped_config();
    config.force_path = false;
    let mut plant = Plant::new(controller(config, DT, home()), home());
    let inputs = SlaveInputs {
        wrench_age_s: stale,
        ..plant.inputs(rate([0.0; 6]))
    };
    let out = plant.step_with(&inputs);
    assert!(!out.holding(), "wrench not used, its age does not matter");
}

#[test]
fn invalid_command_holds() {
    let (mut plant, cmd) = moving_plant();
    assert_stops_and_holds(
        &mut plant,
        |p| SlaveInputs {
            command_valid: false,
            ..p.inputs(cmd)
        },
        status::HOLDING | status::INVALID_COMMAND,
    );
    // A finite but non-unit pose quaternion is an invalid command too.
    let out = plant.step(OperatorCommand::Pose {
        position: plant.position(),
        orientation: Quaternion::new(2.0, 0.0, 0.0, 0.0),
    });
    assert!(out.holding() && out.status & status::INVALID_COMMAND != 0);
    assert!(out.fault.is_none());
}

#[test]
fn system_fault_holds_and_needs_a_fresh_deadman_press() {
    let (mut plant, cmd) = moving_plant();
    assert_stops_and_holds(
        &mut plant,
        |p| SlaveInputs {
            system_fault: true,
            ..p.inputs(cmd)
        },
        status::HOLDING | status::FAULT,
    );
    // Fault gone, deadman still held, zero command: still no motion.
    for _ in 0..5 {
        let out = plant.rate(Vector6::zeros());
        assert!(out.holding() && out.status & status::AWAITING_ENGAGE != 0);
    }
    let released = SlaveInputs {
        deadman: false,
        ..plant.inputs(rate([0.0; 6]))
    };
    plant.step_with(&released);
    assert!(
        !plant.rate(Vector6::zeros()).holding(),
        "fresh press engages"
    );
}

fn poisoned(plant: &Plant, which: NonFiniteInput, cmd: OperatorCommand) -> SlaveInputs {
    let mut inputs = plant.inputs(cmd);
    match which {
        NonFiniteInput::JointAngles => inputs.q[2] = f64::NAN,
        NonFiniteInput::Command => inputs.command = rate([0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0]),
        NonFiniteInput::CommandAge => inputs.command_age_s = f64::NAN,
        NonFiniteInput::Wrench => inputs.wrench[4] = f64::NEG_INFINITY,
        NonFiniteInput::WrenchAge => inputs.wrench_age_s = f64::INFINITY,
    }
    inputs
}

#[test]
fn non_finite_input_holds_latches_a_fault_and_never_propagates() {
    for which in [
        NonFiniteInput::JointAngles,
        NonFiniteInput::Command,
        NonFiniteInput::CommandAge,
        NonFiniteInput::Wrench,
        NonFiniteInput::WrenchAge,
    ] {
        let (mut plant, cmd) = moving_plant();
        let pose_before = plant.step(cmd).mrf_pose;
        // One poisoned sample, then good inputs again.
        let bad = poisoned(&plant, which, cmd);
        let out = plant.controller.step(&bad);
        assert_finite(&out);
        assert!(out.holding());
        assert!(out.status & status::FAULT != 0);
        assert_eq!(out.fault, Some(SlaveFault::NonFinite(which)));
        if which == NonFiniteInput::JointAngles {
            // The pose reported is the last finite one.
            assert_eq!(out.mrf_pose, pose_before);
        }
        plant.q = out.q_cmd;
        // Latched: good inputs and a zero command do not clear it.
        let stopped = assert_stops_and_holds(&mut plant, |p| p.inputs(cmd), status::FAULT);
        assert!(stopped <= 0.050, "{which:?}: stopped after {stopped}");
        assert_eq!(plant.controller.fault(), Some(SlaveFault::NonFinite(which)));
        // Reset: cleared, but a fresh deadman press is still needed.
        plant.controller.clear_fault();
        assert!(plant.rate(Vector6::zeros()).holding());
        let released = SlaveInputs {
            deadman: false,
            ..plant.inputs(rate([0.0; 6]))
        };
        plant.step_with(&released);
        assert!(
            !plant.rate(Vector6::zeros()).holding(),
            "{which:?}: re-engage"
        );
    }
}

#[test]
fn huge_finite_inputs_saturate_at_the_rate_limits_or_fault() {
    let limits = shipped_config().joint_rate_limits;
    for wrench in [
        Vector6::new(1e6, -1e6, 0.0, 0.0, 0.0, 1e6),
        Vector6::new(f64::MAX, f64::MAX, 0.0, 0.0, 0.0, 0.0),
    ] {
        let (mut plant, _) = moving_plant();
        for _ in 0..50 {
            let mut inputs = plant.inputs(rate([0.0; 6]));
            inputs.wrench = wrench;
            let out = plant.step_with(&inputs);
            assert_finite(&out);
            // Either accommodated at (at most) the rate limits, or refused
            // as a solver overflow (a latched fault): never non-finite.
            match out.fault {
                None => assert!(!out.holding()),
                Some(f) => assert!(matches!(f, SlaveFault::Solver(_)), "{f:?}"),
            }
            for (rate, limit) in out.qd_cmd.iter().zip(limits) {
                assert!(rate.abs() <= limit * (1.0 + 1e-12));
            }
        }
    }
}

#[test]
fn bad_setup_is_an_error_not_a_panic() {
    let arm = merlin();
    let config = shipped_config();
    let q = home();
    use reflex_control::{SlaveController, SlaveSetupError};
    assert!(matches!(
        SlaveController::new(config, &arm, 0.0, q),
        Err(SlaveSetupError::Period(_))
    ));
    let mut bad_q = q;
    bad_q[1] = f64::NAN;
    assert!(matches!(
        SlaveController::new(config, &arm, DT, bad_q),
        Err(SlaveSetupError::InitialAngles { joint: 1, .. })
    ));
    let mut wide = config;
    wide.joint_margin = 100.0 * DEG; // joint 5 spans only ±90°
    assert!(matches!(
        SlaveController::new(wide, &arm, DT, q),
        Err(SlaveSetupError::Margin { joint: 4, .. })
    ));
    let mut no_mrf = arm.clone();
    no_mrf.frames.mrf_in_wrist = None;
    let e = SlaveController::new(config, &no_mrf, DT, q).unwrap_err();
    assert!(e.to_string().contains("mrf_in_wrist"), "{e}");
    let mut negative = config;
    negative.k_force[3] = -1.0;
    let e = SlaveController::new(negative, &arm, DT, q).unwrap_err();
    assert!(e.to_string().contains("k_force[3]"), "{e}");
}
