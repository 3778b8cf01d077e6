//! `SlaveWorld` end to end: the host drives joint targets over the paced
//! line into a plane and the steady contact force is what the servo and the
//! wall stiffness in series predict.

#![allow(clippy::needless_range_loop)]

use crate::common;

use common::Host;
use nalgebra::{Matrix3, SMatrix, Vector3, Vector6};
use reflex_merlin_proto::{EncoderScale, TargetFlags};
use reflex_sim::{SlaveWorld, WorldOutputs};

const K_WALL: f64 = 2.0e4;

fn scenario(servo: &str, joints: &str) -> String {
    format!(
        "duration_s = 3.0\nclock = \"lockstep\"\n\
         [world.merlin]\ninitial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]\n\
         [world.merlin.servo]\n{servo}\n[world.merlin.joints]\n{joints}\n\
         [[world.surfaces]]\nkind = \"plane\"\nnormal = [0.0, 0.0, 1.0]\ngap_m = 0.0\n\
         stiffness_n_per_m = {K_WALL}\ndamping_ns_per_m = 50.0\nfriction = 0.0\n"
    )
}

/// Joint targets that put the MRF `depth` below its start (in CRF −z),
/// orientation unchanged, to first order: J Δq = [0, 0, −depth, 0, 0, 0].
fn press_targets(world: &SlaveWorld, depth: f64) -> [f64; 6] {
    let j0 = world.mrf_jacobian_0();
    let r = world
        .crf_from_0()
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let mut j = SMatrix::<f64, 6, 6>::zeros();
    j.fixed_view_mut::<3, 6>(0, 0)
        .copy_from(&(r * j0.fixed_view::<3, 6>(0, 0)));
    j.fixed_view_mut::<3, 6>(3, 0)
        .copy_from(&(r * j0.fixed_view::<3, 6>(3, 0)));
    let dq = j
        .lu()
        .solve(&Vector6::new(0.0, 0.0, -depth, 0.0, 0.0, 0.0))
        .expect("not singular");
    let q = world.arm().q;
    std::array::from_fn(|i| q[i] + dq[i])
}

/// Streams a 0.5 s ramp to `goal` at 250 Hz, then holds it, for `seconds`;
/// returns the outputs of the last tick and the mean contact force of the
/// last 0.5 s.
fn drive(world: &mut SlaveWorld, goal: [f64; 6], seconds: f64) -> (WorldOutputs, Vector3<f64>) {
    let mut host = Host::new();
    let mut out = WorldOutputs::default();
    let scale = EncoderScale::DEFAULT;
    let q0 = world.arm().q;
    let hb = host.heartbeat(4000);
    world.step(&hb, &mut out);
    let ticks = (seconds * 1000.0) as usize;
    let mut mean = Vector3::zeros();
    let mut n = 0.0;
    for k in 1..ticks {
        let mut bytes = Vec::new();
        if k.is_multiple_of(4) {
            let frac = (k as f64 / 500.0).min(1.0);
            let q: [f64; 6] = std::array::from_fn(|i| q0[i] + frac * (goal[i] - q0[i]));
            bytes = host.targets(TargetFlags::ENABLE, scale.to_counts(&q).unwrap());
        }
        world.step(&bytes, &mut out);
        host.receive(out.tx_bytes());
        if k >= ticks - 500 {
            mean += Vector3::from_row_slice(&out.truth.contact_wrench_crf[..3]);
            n += 1.0;
        }
    }
    assert_eq!(host.errors, 0);
    assert!(!out.servo_status.fault_latched(), "{:?}", out.servo_status);
    (out, mean / n)
}

#[test]
fn with_integral_action_the_wall_takes_the_whole_commanded_depth() {
    let mut world = common::world(&scenario("", ""));
    let depth = 0.002;
    let goal = press_targets(&world, depth);
    // Against the wall the integral converges with the time constant
    // (Kp + k_wall,joint)/Ki ≈ 1.2 s here, not Kp/Ki: run 10 s.
    let (out, f) = drive(&mut world, goal, 10.0);
    let t = out.truth;
    assert!(t.in_contact);
    // The integral removes the servo's deflection: F = k_wall · δ_cmd. The
    // first-order targets miss the exact depth by O(δ²).
    let expected = K_WALL * depth;
    assert!(
        (f.z - expected).abs() < 0.02 * expected,
        "Fz {} vs {expected}",
        f.z
    );
    assert!(f.x.abs() < 0.01 * expected && f.y.abs() < 0.01 * expected);
    // Signs: the wall pushes the tool up; the slave pushes the wall down.
    assert!(t.contact_wrench_crf[2] > 0.0 && t.wrench_on_environment_crf[2] < 0.0);
    assert_eq!(t.contact_wrench_crf[2], -t.wrench_on_environment_crf[2]);
    assert!((t.penetration_m - f.z / K_WALL).abs() < 1e-4);
    // The JR3 sees it: counts decode to the load in S within a count.
    let cal = common::calibration();
    let decoded = cal.counts_to_wrench(&out.jr3.counts);
    assert!(
        (decoded - Vector6::from(t.jr3_load_in_s)).norm() < 0.5,
        "{decoded:?}"
    );
    // Torque limits held throughout.
    let limits = reflex_sim::JointsConfig::default().torque_limit_nm;
    for j in 0..6 {
        assert!(t.motor_torque_nm[j].abs() <= limits[j]);
    }
}

#[test]
fn without_integral_the_force_is_wall_and_servo_stiffness_in_series() {
    // P + D servo and no Coulomb friction (its dead band would blur the
    // equilibrium): F = k δ_cmd / (1 + k · nᵀ J Kp⁻¹ Jᵀ n).
    let servo = "ki_nm_per_rad_s = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]";
    let joints = "coulomb_nm = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]";
    let cfg = common::world_config(&scenario(servo, joints));
    let kp = cfg.merlin.servo.kp_nm_per_rad;
    let mut world = common::world(&scenario(servo, joints));
    let depth = 0.003;
    let goal = press_targets(&world, depth);
    let (out, f) = drive(&mut world, goal, 3.0);
    assert!(out.truth.in_contact);
    let j0 = world.mrf_jacobian_0();
    let jv = j0.fixed_view::<3, 6>(0, 0).into_owned();
    let mut jk = jv;
    for c in 0..6 {
        jk.column_mut(c).scale_mut(1.0 / kp[c]);
    }
    let compliance: Matrix3<f64> = jk * jv.transpose();
    let n = Vector3::z();
    let c_n = n.dot(&(compliance * n));
    let expected = K_WALL * depth / (1.0 + K_WALL * c_n);
    assert!(
        (f.z - expected).abs() < 0.03 * expected,
        "Fz {} vs series prediction {expected} (wall alone {}; servo compliance {c_n:e} m/N)",
        f.z,
        K_WALL * depth
    );
    // The servo is soft enough that the series effect is real (> 10 %).
    assert!(f.z < 0.9 * K_WALL * depth);
}

#[test]
fn runs_are_bit_identical_for_a_seed_and_differ_across_seeds() {
    let text = |seed: u64| {
        format!(
            "[world]\nseed = {seed}\n[world.jr3]\nnoise_sigma = [0.5, 0.5, 0.5, 0.02, 0.02, 0.02]\n\
             [[world.surfaces]]\nkind = \"box\"\ncentre_m = [0.3, 0.0, 0.0]\nhalf_extents_m = [0.1, 0.1, 0.1]\n\
             stiffness_n_per_m = 1e4\n"
        )
    };
    let run = |seed: u64| {
        let mut world = common::world(&text(seed));
        let mut host = Host::new();
        let mut out = WorldOutputs::default();
        let mut trace = Vec::new();
        let q0 = world.arm().q;
        for k in 0..400u32 {
            let mut bytes = Vec::new();
            if k.is_multiple_of(4) {
                let mut q = q0;
                q[1] += 1e-4 * k as f64;
                bytes = host.targets(
                    TargetFlags::ENABLE,
                    EncoderScale::DEFAULT.to_counts(&q).unwrap(),
                );
            }
            world.step(&bytes, &mut out);
            trace.push((out.jr3.counts, out.truth.q, out.tx_bytes().to_vec()));
        }
        trace
    };
    assert_eq!(run(5), run(5));
    let (a, b) = (run(5), run(6));
    assert!(
        a.iter().zip(&b).any(|(x, y)| x.0 != y.0),
        "noise differs across seeds"
    );
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.1 == y.1),
        "the arm does not depend on sensor noise"
    );
}

#[test]
fn a_stiff_frictional_wall_stays_stable_and_friction_opposes_the_slide() {
    // k = 1e5 N/m, μ = 0.5: press 1 mm, then slide 2 cm along +x.
    let text = "[world.merlin]\ninitial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]\n\
        [[world.surfaces]]\nkind = \"plane\"\nnormal = [0.0, 0.0, 1.0]\ngap_m = 0.0\n\
        stiffness_n_per_m = 1e5\ndamping_ns_per_m = 100.0\nfriction = 0.5\n";
    let mut world = common::world(text);
    let press = press_targets(&world, 0.001);
    let (out, _) = drive(&mut world, press, 2.0);
    assert!(out.truth.in_contact);
    // Slide: targets for +2 cm in x at the pressed depth, streamed over 2 s
    // (CRF = frame 0 in the shipped arm file, so ⁰J serves).
    let j0 = world.mrf_jacobian_0();
    let dq = j0
        .lu()
        .solve(&Vector6::new(0.02, 0.0, 0.0, 0.0, 0.0, 0.0))
        .expect("not singular");
    let mut host = Host::new();
    let mut out = WorldOutputs::default();
    let hb = host.heartbeat(4000);
    world.step(&hb, &mut out);
    let start = world.arm().q;
    let mut seen_sliding = 0;
    for k in 1..2000u32 {
        let mut bytes = Vec::new();
        if k.is_multiple_of(4) {
            let frac = f64::from(k) / 2000.0;
            let q: [f64; 6] = std::array::from_fn(|i| start[i] + frac * dq[i]);
            bytes = host.targets(
                TargetFlags::ENABLE,
                EncoderScale::DEFAULT.to_counts(&q).unwrap(),
            );
        }
        world.step(&bytes, &mut out);
        let t = out.truth;
        let f = t.contact_wrench_crf;
        assert!(
            f.iter().all(|x| x.is_finite()) && f[2] < 400.0,
            "tick {k}: {f:?}"
        );
        let v = t.mrf_velocity_crf;
        if t.in_contact && v[0] > 1e-3 {
            seen_sliding += 1;
            assert!(f[0] < 0.0, "friction opposes +x sliding: {f:?}");
            let ft = (f[0] * f[0] + f[1] * f[1]).sqrt();
            assert!(ft <= 0.5 * f[2] * (1.0 + 1e-9), "bounded by μ F_n: {f:?}");
        }
    }
    assert!(
        seen_sliding > 500,
        "slid in contact for {seen_sliding} ticks"
    );
    assert!(!out.servo_status.fault_latched());
}
