//! The simulated FreFlex and operator, pure and stepped tick by tick (no
//! clock): gravity compensation through the motors holds a released grip,
//! without it the arm falls, energy only decays, the hand's spring balances
//! a push at F/K, the amplifiers saturate and their watchdog zeroes them.

use nalgebra::{Vector3, Vector6};
use reflex_kinematics::ArmSpec;
use reflex_scenario::{FreflexWorldConfig, OperatorConfig, Scenario};
use reflex_sim::freflex::{Amplifiers, FreflexParams, FreflexWorld, N, Vector7};
use reflex_test_kit::alloc::allocations as allocs;

const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");
/// The system tick, ns (1 kHz).
const TICK_NS: u64 = 1_000_000;

fn arm() -> ArmSpec {
    ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").expect("shipped arm file loads")
}

fn operator(text: &str) -> OperatorConfig {
    let s = Scenario::from_toml_str(
        &format!("[command]\nsource = \"master\"\n{text}"),
        "test.toml",
    )
    .expect("scenario parses");
    s.operator().expect("has an operator").clone()
}

const LET_GO: &str =
    "[operator]\n[[operator.segment]]\nduration_s = 10.0\ngrasp = false\ndeadman = false\n";
const HOLD: &str = "[operator]\nhand_stiffness_n_per_m = 400.0\nhand_rot_stiffness_nm_per_rad = 8.0\n\
                    [[operator.segment]]\nduration_s = 10.0\nhand_offset_m = [0.0, 0.0, 0.0]\n";

fn world(op: Option<&OperatorConfig>) -> FreflexWorld {
    FreflexWorld::new(&arm(), &FreflexWorldConfig::default(), op, TICK_NS).expect("world builds")
}

/// The gravity torque master-rt would command from the pots: q = C θ,
/// τ_motor = Cᵀ τ_g(q).
fn gravity_command(w: &FreflexWorld) -> [f64; N] {
    let theta = Vector7::from(w.outputs().motor_angle);
    let c = w.arm().coupling();
    let q = c.joints_from_motors(&theta);
    c.motor_torques(&w.arm().gravity_model().compensation(&q))
        .into()
}

fn grip(w: &FreflexWorld) -> Vector3<f64> {
    Vector3::from(w.outputs().grip_position)
}

#[test]
fn gravity_compensation_holds_the_released_grip() {
    let op = operator(LET_GO);
    let mut w = world(Some(&op));
    let start = grip(&w);
    let mut worst: f64 = 0.0;
    for _ in 0..2000 {
        let cmd = gravity_command(&w);
        w.command(&cmd, true);
        w.step();
        worst = worst.max((grip(&w) - start).norm());
        assert_eq!(w.outputs().hand_wrench, [0.0; 6], "the hand let go");
    }
    eprintln!(
        "gravity-compensated, released: worst grip drift in 2 s = {:.3} mm",
        worst * 1e3
    );
    assert!(worst < 0.005, "drift {worst} m");
}

#[test]
fn without_torque_the_arm_falls() {
    let op = operator(LET_GO);
    for enable in [true, false] {
        let mut w = world(Some(&op));
        let start = grip(&w);
        for _ in 0..2000 {
            // Enabled with zero torque, or gravity torque with the amplifiers off.
            let cmd = if enable {
                [0.0; N]
            } else {
                gravity_command(&w)
            };
            w.command(&cmd, enable);
            w.step();
        }
        let drop = start.z - grip(&w).z;
        eprintln!(
            "no motor torque (enable line {}): grip fell {:.1} mm in 2 s",
            !enable,
            drop * 1e3
        );
        assert!(drop > 0.05, "fell only {drop} m");
    }
}

/// No torque, no gravity: the kinetic energy never grows; with friction it
/// decays, without it it is conserved (the Coriolis terms are right).
#[test]
fn energy_only_decays() {
    let qd0 = Vector7::from([0.2, -0.2, 0.2, 0.2, -0.2, -0.2, 0.2]);
    let base = FreflexParams::from_arm(&arm()).unwrap();
    let frictionless = FreflexParams {
        viscous_nms_per_rad: [0.0; N],
        coulomb_nm: [0.0; N],
        ..base
    };
    let viscous_only = FreflexParams {
        coulomb_nm: [0.0; N],
        ..base
    };
    let cfg = FreflexWorldConfig::default();
    let mut results = Vec::new();
    for params in [frictionless, viscous_only] {
        let mut w = FreflexWorld::with_params(&arm(), &params, &cfg, None, TICK_NS).unwrap();
        w.arm_mut().set_gravity(Vector3::zeros());
        let q0 = *w.arm().q();
        w.arm_mut().set_state(q0, qd0);
        let e0 = w.arm().kinetic_energy();
        let mut last = e0;
        let mut max_rise: f64 = 0.0;
        for _ in 0..500 {
            w.step();
            let e = w.arm().kinetic_energy();
            max_rise = max_rise.max((e - last) / e0);
            last = e;
        }
        results.push((e0, last, max_rise));
    }
    let (e0, e_free, _) = results[0];
    eprintln!(
        "free arm, 0.5 s: kinetic energy {e0:.5} J → {e_free:.5} J ({:+.3} %)",
        (e_free / e0 - 1.0) * 100.0
    );
    assert!((e_free / e0 - 1.0).abs() < 0.01, "{e0} → {e_free}");
    let (e0, e_visc, rise) = results[1];
    eprintln!(
        "viscous only, 0.5 s: {e0:.5} J → {e_visc:.5} J ({:.1} % left, largest step rise {:.1e})",
        e_visc / e0 * 100.0,
        rise
    );
    assert!(e_visc < 0.9 * e0, "{e0} → {e_visc}");
    assert!(rise < 1e-4, "energy rose by {rise} of E0 in one tick");
}

/// Holds `push` (World, at the grip) against the hand for `ticks`, gravity
/// compensated from the true state; returns the grip's translation and
/// rotation from its start, and the wrench the grip applies to the hand.
fn pushed(w: &mut FreflexWorld, push: &Vector6<f64>, ticks: usize) -> [Vector3<f64>; 3] {
    let start = w.arm().grip().pose;
    for _ in 0..ticks {
        let g = w.arm().grip();
        let q = *w.arm().q();
        let tau = w.arm().gravity_model().compensation(&q) + g.jacobian.tr_mul(push);
        let cmd: [f64; N] = w.arm().coupling().motor_torques(&tau).into();
        w.command(&cmd, true);
        w.step();
    }
    let g = w.arm().grip().pose;
    let hand = Vector6::from(w.outputs().hand_wrench);
    [
        g.translation.vector - start.translation.vector,
        (g.rotation * start.rotation.inverse()).scaled_axis(),
        hand.fixed_rows::<3>(0).into_owned() - push.fixed_rows::<3>(0),
    ]
}

/// A constant push at the grip, with gravity compensated, settles where the
/// hand's spring balances it (F/K, M/K_r), and the grip then applies the
/// push to the hand.
#[test]
fn the_hand_balances_a_push_at_f_over_k() {
    let op = operator(HOLD);
    // A force, with the arm file's friction: 5 s.
    let mut w = world(Some(&op));
    let push = Vector6::new(1.0, -1.5, 2.0, 0.0, 0.0, 0.0);
    let [dp, _, dh] = pushed(&mut w, &push, 5000);
    let want = push.fixed_rows::<3>(0) / 400.0;
    let err = (dp - want).norm() / want.norm();
    let err_h = dh.norm() / push.norm();
    eprintln!(
        "push {:?} N: displacement {:.3?} mm (F/K {:.3?} mm: {:.2} % off); hand force {:.2} % off",
        push.fixed_rows::<3>(0).as_slice(),
        (dp * 1e3).as_slice(),
        (want * 1e3).as_slice(),
        err * 100.0,
        err_h * 100.0
    );
    assert!(err < 0.03, "translation {err}");
    assert!(err_h < 0.03, "hand force {err_h}");
    // A moment. The regularised Coulomb law acts as a stiff viscous term
    // below ε, which makes the soft rotational spring creep for many
    // seconds; without it the spring alone is measured.
    let params = FreflexParams {
        coulomb_nm: [0.0; N],
        ..FreflexParams::from_arm(&arm()).unwrap()
    };
    let mut w = FreflexWorld::with_params(
        &arm(),
        &params,
        &FreflexWorldConfig::default(),
        Some(&op),
        TICK_NS,
    )
    .unwrap();
    let push = Vector6::new(0.0, 0.0, 0.0, 0.02, 0.0, 0.05);
    let [_, dr, _] = pushed(&mut w, &push, 5000);
    let want = push.fixed_rows::<3>(3) / 8.0;
    let err = (dr - want).norm() / want.norm();
    eprintln!(
        "push {:?} N·m: rotation {:.3?} mrad (M/K_r {:.3?} mrad: {:.2} % off)",
        push.fixed_rows::<3>(3).as_slice(),
        (dr * 1e3).as_slice(),
        (want * 1e3).as_slice(),
        err * 100.0
    );
    assert!(err < 0.03, "rotation {err}");
}

#[test]
fn amplifiers_saturate_and_their_watchdog_zeroes() {
    let limit = FreflexParams::from_arm(&arm())
        .unwrap()
        .motor_torque_limit_nm;
    let mut a = Amplifiers::new(limit, 20_000_000);
    assert_eq!(a.output(0), [0.0; N], "nothing before the first command");
    a.command(&[100.0, -100.0, 1.0, f64::NAN, 0.5, -0.5, 2.0], true, 0);
    let out = a.output(0);
    assert_eq!(out, [limit[0], -limit[1], 1.0, 0.0, 0.5, -0.5, 2.0]);
    assert_eq!(a.output(20_000_000), out, "at the bound: still fresh");
    assert_eq!(a.output(20_000_001), [0.0; N], "beyond the bound: zero");
    assert_eq!(a.trips(), 1);
    a.command(&[1.0; N], false, 30_000_000);
    assert_eq!(a.output(30_000_000), [0.0; N], "disabled");
    a.command(&[1.0; N], true, 31_000_000);
    assert_eq!(a.output(31_000_000), [1.0; N], "a fresh command re-arms it");

    // In the world: a held command for 50 ms, then master-rt is gone.
    let op = operator(LET_GO);
    let mut w = world(Some(&op));
    let mut zero_after = None;
    for k in 0..100u64 {
        if k < 50 {
            let cmd = gravity_command(&w);
            w.command(&cmd, true);
        }
        w.step();
        let out = w.outputs();
        if out.motor_torque_nm == [0.0; N] && zero_after.is_none() && k >= 50 {
            zero_after = Some(k - 49);
        }
    }
    // The last command came at tick 49 (t = 49 ms); the output stays on
    // through t = 69 ms and is zero from the step starting at 70 ms.
    assert_eq!(zero_after, Some(21), "ticks after the last command");
    assert!(w.outputs().watchdog_tripped);
    assert_eq!(w.amplifiers().trips(), 1);
}

#[test]
fn the_operator_follows_its_timeline_and_holds_the_last_segment() {
    let op = operator(
        "[operator]\n[[operator.segment]]\nduration_s = 1.0\nhand_offset_m = [0.0, 0.0, -0.04]\n\
         [[operator.segment]]\nduration_s = 2.0\nhand_offset_m = [0.02, 0.0, -0.04]\nindex = true\n\
         [[operator.segment]]\nduration_s = 1.0\ngrasp = false\ndeadman = false\nreflect = false\n",
    );
    let w = world(Some(&op));
    let model = w.operator().unwrap();
    let p0 = model.grip_start().translation.vector;
    let at = |t: f64| model.at(t);
    let off = |t: f64| at(t).target_position - p0;
    assert!((off(0.0)).norm() < 1e-15);
    assert!((off(0.5) - Vector3::new(0.0, 0.0, -0.02)).norm() < 1e-12);
    assert!((off(2.0) - Vector3::new(0.01, 0.0, -0.04)).norm() < 1e-12);
    assert!((off(3.5) - Vector3::new(0.02, 0.0, -0.04)).norm() < 1e-12);
    assert!((off(100.0) - Vector3::new(0.02, 0.0, -0.04)).norm() < 1e-12);
    let s = |t: f64| {
        (
            at(t).grasp,
            at(t).switches.deadman,
            at(t).switches.index,
            at(t).switches.reflect,
        )
    };
    assert_eq!(s(0.5), (true, true, false, true));
    assert_eq!(s(1.5), (true, true, true, true));
    assert_eq!(s(3.5), (false, false, false, false));
    assert_eq!(
        s(50.0),
        (false, false, false, false),
        "the last segment holds"
    );
    assert_eq!(at(2.0).target_orientation, model.grip_start().rotation);
    // The switches reach the I/O outputs.
    let mut w = world(Some(&op));
    for _ in 0..1500 {
        w.step();
    }
    assert!(w.outputs().switches.index && w.outputs().switches.deadman);
}

#[test]
fn pots_read_motor_angles_to_their_resolution() {
    let w = world(None);
    let step = w.pot_step_rad();
    assert!((step - 340f64.to_radians() / 65536.0).abs() < 1e-18);
    let theta = w.arm().coupling().motors_from_joints(w.arm().q());
    for j in 0..N {
        let got = w.outputs().motor_angle[j];
        assert!((got - theta[j]).abs() <= step / 2.0 + 1e-15, "motor {j}");
        let counts = got / step;
        assert!(
            (counts - counts.round()).abs() < 1e-6,
            "motor {j} reads whole steps"
        );
    }
    // Without an operator: no switches pressed, no hand.
    assert_eq!(w.outputs().switches, Default::default());
    assert!(!w.outputs().grasp);
}

#[test]
fn steady_state_steps_do_not_allocate() {
    let op = operator(HOLD);
    let mut w = world(Some(&op));
    let cmd = gravity_command(&w);
    w.command(&cmd, true);
    w.step();
    let before = allocs();
    for _ in 0..1000 {
        let cmd = gravity_command(&w);
        w.command(&cmd, true);
        w.step();
    }
    assert_eq!(allocs() - before, 0, "allocations during 1000 steps");
}
