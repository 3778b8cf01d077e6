//! The JR3 model: counts decoded by reflex-jr3's forward calibration give
//! back the load in S, and that load moved to the MRF is the contact wrench.

#![allow(clippy::needless_range_loop)]

use crate::common;

use nalgebra::{UnitQuaternion, Vector3, Vector6};
use reflex_kinematics::{rotate_6, transform_wrench};
use reflex_sim::{JR3_STATUS_SATURATED, Jr3Model, Jr3SimConfig, PayloadConfig};

fn model(cfg: &Jr3SimConfig) -> Jr3Model {
    let arm = common::merlin();
    let f = arm.frames;
    let mrf_in_s = f.sensor_in_wrist.unwrap().inverse() * f.mrf_in_wrist.unwrap();
    Jr3Model::new(common::calibration(), cfg, mrf_in_s, 3, "test.toml").unwrap()
}

fn pose() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.3, -0.7, 1.9)
}

#[test]
fn decoded_counts_equal_the_load_in_s_within_one_count_and_map_back_to_the_contact() {
    let m = model(&Jr3SimConfig::default());
    let cal = *m.calibration();
    let crf_from_mrf = pose();
    let per_count = cal.load_per_count();
    for contact in [
        Vector6::new(0.0, 0.0, 40.0, 0.0, 0.0, 0.0),
        Vector6::new(-12.5, 33.0, 7.0, 0.0, 0.0, 0.0),
        Vector6::new(100.0, -80.0, -150.0, 0.0, 0.0, 0.0),
    ] {
        let mut m = model(&Jr3SimConfig::default());
        let s = m.sample(&contact, &crf_from_mrf, &UnitQuaternion::identity());
        assert_eq!(s.status & JR3_STATUS_SATURATED, 0);
        let decoded = cal.counts_to_wrench(&s.counts);
        // Within one count: |D·Δc| ≤ Σ|row| · 0.5 per axis.
        for i in 0..6 {
            let one_count: f64 = (0..6).map(|c| per_count[(i, c)].abs()).sum::<f64>() * 0.5;
            assert!(
                (decoded[i] - s.load_in_s[i]).abs() <= one_count + 1e-12,
                "axis {i}: {} vs {}",
                decoded[i],
                s.load_in_s[i]
            );
        }
        // Back to the MRF, then to CRF axes: the contact wrench again.
        let s_in_mrf = m.mrf_in_s().inverse();
        let back_mrf = transform_wrench(&s_in_mrf, &s.load_in_s);
        let back_crf = rotate_6(&crf_from_mrf, &back_mrf);
        assert!(
            (back_crf - contact).norm() < 1e-9 * (1.0 + contact.norm()),
            "{back_crf:?}"
        );
        // And from the decoded counts, within the count resolution.
        let from_counts = rotate_6(&crf_from_mrf, &transform_wrench(&s_in_mrf, &decoded));
        assert!((from_counts.fixed_rows::<3>(0) - contact.fixed_rows::<3>(0)).norm() < 0.2);
    }
}

#[test]
fn a_force_at_the_tool_tip_is_a_moment_about_the_sensor() {
    // MRF is 4.5 in beyond S along the wrist z: a sideways force at the tip
    // loads the sensor with f × lever.
    let m = model(&Jr3SimConfig::default());
    let lever = 4.5 * 0.0254;
    let load = m.load_in_s(
        &Vector6::new(10.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        &UnitQuaternion::identity(),
    );
    assert!(
        (load - Vector6::new(10.0, 0.0, 0.0, 0.0, 10.0 * lever, 0.0)).norm() < 1e-12,
        "{load:?}"
    );
}

#[test]
fn payload_weight_loads_the_sensor_with_a_general_com() {
    let cfg = Jr3SimConfig {
        noise_sigma: [0.0; 6],
        payload: PayloadConfig {
            mass_kg: 1.5,
            com_m: [0.01, -0.02, 0.05],
        },
    };
    let m = model(&cfg);
    // S pointing down (z of S along −z of World): the weight is +z in S.
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let load = m.load_in_s(&Vector6::zeros(), &down);
    let w = 1.5 * reflex_jr3::STANDARD_GRAVITY;
    let f = Vector3::new(0.0, 0.0, w);
    let n = Vector3::new(0.01, -0.02, 0.05).cross(&f);
    assert!(
        (load - Vector6::new(f.x, f.y, f.z, n.x, n.y, n.z)).norm() < 1e-12,
        "{load:?}"
    );
}

#[test]
fn noise_is_seeded_and_has_the_configured_sigma() {
    let cfg = Jr3SimConfig {
        noise_sigma: [2.0, 0.0, 0.5, 0.0, 0.1, 0.0],
        payload: PayloadConfig::default(),
    };
    let cal = common::calibration();
    let mut a = model(&cfg);
    let mut b = model(&cfg);
    let n = 20_000;
    let mut sums = [0.0f64; 6];
    let mut sq = [0.0f64; 6];
    for _ in 0..n {
        let sa = a.sample(&Vector6::zeros(), &pose(), &UnitQuaternion::identity());
        let sb = b.sample(&Vector6::zeros(), &pose(), &UnitQuaternion::identity());
        assert_eq!(sa.counts, sb.counts, "same seed, same stream");
        let w = cal.counts_to_wrench(&sa.counts);
        for i in 0..6 {
            sums[i] += w[i];
            sq[i] += w[i] * w[i];
        }
    }
    for i in 0..6 {
        let mean = sums[i] / n as f64;
        let sd = (sq[i] / n as f64 - mean * mean).sqrt();
        let want = cfg.noise_sigma[i];
        // Quantisation adds ≤ one count of spread; σ = 0 axes stay at 0.
        let count = cal.load_per_count()[(i, i)].abs();
        assert!(
            (sd - want).abs() < 0.03 * want + 2.0 * count,
            "axis {i}: σ {sd} vs {want}"
        );
    }
}

#[test]
fn saturates_at_the_count_limit() {
    let mut m = model(&Jr3SimConfig::default());
    // 2 × full scale = 32768 counts > the 32767 limit.
    let s = m.sample(
        &Vector6::new(0.0, 0.0, 2000.0, 0.0, 0.0, 0.0),
        &UnitQuaternion::identity(),
        &UnitQuaternion::identity(),
    );
    assert_ne!(s.status & JR3_STATUS_SATURATED, 0);
    assert!(s.counts.iter().all(|c| c.abs() <= 32767));
    assert!(s.counts.contains(&32767) || s.counts.contains(&-32767));
}
