//! Sign convention, S → MRF → CRF transforms, payload gravity, tare.

use crate::common;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use reflex_jr3::{
    ConfigError, Jr3Frames, Payload, STANDARD_GRAVITY, Tare, exerted_from_load, load_from_exerted,
    wrench_mrf_to_crf, wrench_s_to_mrf,
};
use reflex_kinematics::ArmSpec;
use reflex_kinematics::pose::{rotate_6, transform_twist};

fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

#[test]
fn sensor_frame_from_the_merlin_arm_file() {
    let f = common::frames();
    // S is 1.5 in along wrist z, MRF 6 in: S sits 4.5 in behind the MRF.
    let expect = Vector3::new(0.0, 0.0, -4.5 * 0.0254);
    assert!((f.mrf_from_s.translation.vector - expect).norm() < 1e-12);
    assert!(f.mrf_from_s.rotation.angle() < 1e-12);
}

#[test]
fn missing_sensor_frame_names_the_arm_file_and_key() {
    let text = common::MERLIN_TOML
        .lines()
        .filter(|l| !l.starts_with("sensor_in_wrist"))
        .collect::<Vec<_>>()
        .join("\n");
    let arm = ArmSpec::from_toml_str(&text, "arms/no-sensor.toml").unwrap();
    match Jr3Frames::from_arm(&arm) {
        Err(ConfigError { file, key, .. }) => {
            assert_eq!(file, std::path::Path::new("arms/no-sensor.toml"));
            assert_eq!(key, "frames.sensor_in_wrist");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn pure_force_at_an_offset_gives_the_hand_computed_moment() {
    let f = common::frames();
    // 10 N along S x at the S origin, 0.1143 m behind the MRF origin (−z):
    // about the MRF origin n = r × f = (0, 0, −0.1143) × (10, 0, 0)
    // = (0, −1.143, 0).
    let w_s = Vector6::new(10.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let w_m = wrench_s_to_mrf(&f.mrf_from_s, &w_s);
    let expect = Vector6::new(10.0, 0.0, 0.0, 0.0, -1.143, 0.0);
    assert!((w_m - expect).amax() < 1e-12, "{w_m}");
    // In CRF axes with the MRF turned 90° about CRF z: x_M = y_C, so the
    // force reads along +y_C and the moment (about −y_M) along +x_C.
    let crf_from_mrf = pose([0.4, 0.1, 0.3], [0.0, 0.0, std::f64::consts::FRAC_PI_2]);
    let w_c = wrench_mrf_to_crf(&crf_from_mrf, &w_m);
    let expect_c = Vector6::new(0.0, 10.0, 0.0, 1.143, 0.0, 0.0);
    assert!((w_c - expect_c).amax() < 1e-12, "{w_c}");
    // A force along the S z axis (through both origins) has no moment.
    let w_m = wrench_s_to_mrf(&f.mrf_from_s, &Vector6::new(0.0, 0.0, -7.0, 0.0, 0.0, 0.0));
    assert!(w_m.fixed_rows::<3>(3).norm() < 1e-15);
}

#[test]
fn power_is_invariant_from_s_to_mrf_to_crf() {
    let mrf_from_s = pose([0.02, -0.03, -0.1143], [0.1, -0.2, 0.3]);
    let crf_from_mrf = pose([0.5, 0.2, 0.4], [0.7, -0.4, 2.1]);
    let s_from_mrf = mrf_from_s.inverse();
    for k in 0..20 {
        let t = k as f64;
        // Tool twist about the MRF origin in MRF axes; the same rigid-body
        // motion at the S origin in S axes.
        let v_m = Vector6::new(0.1 * t.sin(), 0.2, -0.05 * t, 0.3, -0.1 * t.cos(), 0.7);
        let v_s = transform_twist(&s_from_mrf, &v_m);
        let w_s = Vector6::new(3.0, -1.0 + t, 2.0, 0.5, 0.25 * t, -0.75);
        let w_m = wrench_s_to_mrf(&mrf_from_s, &w_s);
        let w_c = wrench_mrf_to_crf(&crf_from_mrf, &w_m);
        let v_c = rotate_6(&crf_from_mrf.rotation, &v_m);
        let p = w_s.dot(&v_s);
        assert!((w_m.dot(&v_m) - p).abs() < 1e-12 * p.abs().max(1.0));
        assert!((w_c.dot(&v_c) - p).abs() < 1e-12 * p.abs().max(1.0));
    }
}

#[test]
fn the_sensor_reads_the_reaction_and_we_report_the_exerted_wrench() {
    // Pushing down on a table with 20 N (S aligned with the world): the
    // table pushes the tool up, so the sensor's load is +20 N along z.
    let exerted = Vector6::new(0.0, 0.0, -20.0, 0.0, 0.0, 0.0);
    let load = load_from_exerted(&exerted, &Vector6::zeros());
    assert_eq!(load, Vector6::new(0.0, 0.0, 20.0, 0.0, 0.0, 0.0));
    // With a 1 kg payload, the weight adds −9.81 N (down) to the load.
    let g = Payload::new(1.0, Vector3::zeros(), "t")
        .unwrap()
        .gravity_load_in_s(&UnitQuaternion::identity());
    let load = load_from_exerted(&exerted, &g);
    assert!((load[2] - (20.0 - STANDARD_GRAVITY)).abs() < 1e-12);
    assert_eq!(exerted_from_load(&load, &g), exerted);
}

#[test]
fn off_axis_centre_of_mass_gives_the_right_moment() {
    let m = 0.8;
    let mg = m * STANDARD_GRAVITY;
    let p = Payload::new(m, Vector3::new(0.1, 0.0, 0.0), "t").unwrap();
    // S aligned with the world: f = (0, 0, −mg), n = c × f = (0, 0.1 mg, 0).
    let g = p.gravity_load_in_s(&UnitQuaternion::identity());
    let expect = Vector6::new(0.0, 0.0, -mg, 0.0, 0.1 * mg, 0.0);
    assert!((g - expect).amax() < 1e-12, "{g}");
    // S turned +90° about world x: S y points up, gravity is −y in S;
    // n = (0.1, 0, 0) × (0, −mg, 0) = (0, 0, −0.1 mg).
    let r = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
    let g = p.gravity_load_in_s(&r);
    let expect = Vector6::new(0.0, -mg, 0.0, 0.0, 0.0, -0.1 * mg);
    assert!((g - expect).amax() < 1e-12, "{g}");
    // Upside down: the weight pulls along +z of S, the moment flips.
    let r = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let g = p.gravity_load_in_s(&r);
    let expect = Vector6::new(0.0, 0.0, mg, 0.0, -0.1 * mg, 0.0);
    assert!((g - expect).amax() < 1e-12, "{g}");
}

#[test]
fn payload_reads_zero_after_compensation_in_every_orientation() {
    let cfg = common::config();
    // A distinctive payload: off-axis COM, so moments appear too.
    let mut cfg_heavy = cfg.clone();
    cfg_heavy.payload = Payload::new(1.2, Vector3::new(0.03, -0.02, 0.06), "t").unwrap();
    let bias = Vector6::new(1.5, -0.7, 3.0, 0.05, -0.02, 0.01);
    let tol = common::one_count(&cfg_heavy) * 3.0;
    let poses = [
        pose([0.5, 0.0, 0.3], [0.0, 0.0, 0.0]),
        pose([0.4, 0.2, 0.3], [std::f64::consts::PI, 0.0, 0.0]),
        pose([0.4, 0.2, 0.5], [0.0, std::f64::consts::FRAC_PI_2, 0.0]),
        pose([0.3, -0.2, 0.4], [0.3, -1.1, 2.0]),
        pose([0.6, 0.1, 0.2], [-2.0, 0.7, -0.4]),
        pose([0.2, 0.3, 0.6], [1.2, 1.3, 1.4]),
    ];
    let mut with = common::pipeline(&cfg_heavy);
    let mut without = {
        let mut c = cfg_heavy.clone();
        c.payload = Payload::none();
        common::pipeline(&c)
    };
    let mut worst_uncompensated: f64 = 0.0;
    // Tare at the first pose (unloaded), then visit the others.
    for (i, p) in poses.iter().enumerate() {
        let (counts, sat) = common::sensor_counts(&cfg_heavy, p, &Vector6::zeros(), &bias);
        assert!(!sat);
        for _ in 0..cfg.tare.samples + 50 {
            let out = with.process(&common::sample(counts), p).unwrap();
            let out0 = without.process(&common::sample(counts), p).unwrap();
            if i > 0 {
                for k in 0..6 {
                    assert!(out.s[k].abs() <= tol[k], "pose {i} axis {k}: {}", out.s);
                }
                worst_uncompensated = worst_uncompensated.max(out0.s.fixed_rows::<3>(0).norm());
            }
        }
    }
    assert!(with.tare().is_tared());
    // Without compensation the same samples read the weight changes (the
    // test can fail): up to 2 m g between upright and upside down.
    assert!(
        worst_uncompensated > STANDARD_GRAVITY,
        "{worst_uncompensated}"
    );
}

#[test]
fn tare_removes_a_constant_bias_exactly() {
    let bias = Vector6::new(0.1, -2.7, 33.3, 1.0 / 3.0, -0.07, 1e-5);
    let mut t = Tare::new(250);
    assert!(!t.is_tared() && !t.is_collecting());
    t.start();
    for k in 0..250 {
        assert!(t.is_collecting());
        assert_eq!(t.feed(&bias), k == 249);
    }
    assert!(t.is_tared() && !t.is_collecting());
    assert_eq!(*t.bias(), bias);
    let x = Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
    assert_eq!(t.remove(&(x + bias)), x + bias - bias);
    assert_eq!(t.remove(&bias), Vector6::zeros());
    // Noisy samples: the bias is their mean.
    t.start();
    // The old bias stays in force while collecting.
    assert_eq!(*t.bias(), bias);
    for k in 0..250 {
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        t.feed(&(bias + Vector6::repeat(s)));
    }
    assert!((t.bias() - bias).amax() < 1e-12);
    // Not collecting: samples are ignored.
    assert!(!t.feed(&Vector6::repeat(100.0)));
    t.reset();
    assert!(!t.is_tared() && *t.bias() == Vector6::zeros());
}

#[test]
fn world_orientation_of_s_matches_the_full_composition() {
    let f = common::frames();
    let crf_from_mrf = pose([0.3, -0.2, 0.4], [0.3, -1.1, 2.0]);
    let full = f.world_from_s(&crf_from_mrf);
    let r = f.world_from_s_rotation(&crf_from_mrf);
    assert!(full.rotation.angle_to(&r) < 1e-12);
}
