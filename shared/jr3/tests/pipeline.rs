//! The whole chain: counts from a sensor model → wrench in S, MRF, CRF.

use crate::common;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use reflex_jr3::{Jr3Error, Jr3Sample, status};

fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

#[test]
fn force_at_the_tool_tip_reads_back_in_mrf_and_crf() {
    let cfg = common::config();
    let frames = common::frames();
    let bias = Vector6::new(-2.0, 1.0, 4.0, 0.1, 0.2, -0.1);
    let mut p = common::pipeline(&cfg);
    let start = pose([0.5, 0.1, 0.3], [std::f64::consts::PI, 0.0, 0.3]);
    // Start-up tare, unloaded.
    let (c0, _) = common::sensor_counts(&cfg, &start, &Vector6::zeros(), &bias);
    for _ in 0..cfg.tare.samples {
        p.process(&common::sample(c0), &start).unwrap();
    }
    assert!(p.tare().is_tared());
    // Now the tool tip (MRF origin) pushes with a pure force F_C (CRF axes).
    let cases = [
        (start, Vector3::new(0.0, 0.0, -25.0)),
        (
            pose([0.4, 0.2, 0.2], [2.8, 0.3, -0.5]),
            Vector3::new(5.0, -8.0, -30.0),
        ),
        (
            pose([0.6, -0.1, 0.4], [-2.9, -0.2, 1.5]),
            Vector3::new(-12.0, 3.0, 10.0),
        ),
    ];
    let tol = common::one_count(&cfg) * 4.0;
    for (crf_from_mrf, f_c) in cases {
        // The sensor sees it in S about the S origin: the MRF origin lies
        // at ˢp_M from S, so n_S = ˢp_M × f_S.
        let s_from_mrf = frames.mrf_from_s.inverse();
        let s_from_crf = s_from_mrf * crf_from_mrf.inverse();
        let f_s = s_from_crf.rotation * f_c;
        let n_s = s_from_mrf.translation.vector.cross(&f_s);
        let exerted_s = Vector6::new(f_s.x, f_s.y, f_s.z, n_s.x, n_s.y, n_s.z);
        let (counts, sat) = common::sensor_counts(&cfg, &crf_from_mrf, &exerted_s, &bias);
        assert!(!sat);
        let mut out = None;
        for _ in 0..100 {
            out = Some(p.process(&common::sample(counts), &crf_from_mrf).unwrap());
        }
        let out = out.unwrap();
        let expect_crf = Vector6::new(f_c.x, f_c.y, f_c.z, 0.0, 0.0, 0.0);
        let f_m = crf_from_mrf.rotation.inverse() * f_c;
        let expect_mrf = Vector6::new(f_m.x, f_m.y, f_m.z, 0.0, 0.0, 0.0);
        for k in 0..6 {
            // Moments about the MRF pick up force quantisation × lever arm.
            let t = tol[k].max(tol[k % 3] * 0.2);
            assert!((out.crf[k] - expect_crf[k]).abs() <= t, "crf {}", out.crf);
            assert!((out.mrf[k] - expect_mrf[k]).abs() <= t, "mrf {}", out.mrf);
            assert!((out.s[k] - exerted_s[k]).abs() <= t, "s {}", out.s);
        }
        assert_eq!(out.status, status::TARED);
    }
}

#[test]
fn status_bits_taring_tared_saturated_stale_sensor_error() {
    let cfg = common::config();
    let mut p = common::pipeline(&cfg);
    let at = pose([0.5, 0.0, 0.3], [std::f64::consts::PI, 0.0, 0.0]);
    let (c, _) = common::sensor_counts(&cfg, &at, &Vector6::zeros(), &Vector6::zeros());
    let n = cfg.tare.samples;
    for k in 0..n {
        let out = p.process(&common::sample(c), &at).unwrap();
        let expect = if k + 1 < n {
            status::TARING
        } else {
            status::TARED
        };
        assert_eq!(out.status, expect, "sample {k}");
    }
    // Saturated: a channel at the limit, or the board's flag.
    let limit = cfg.calibration.count_limit();
    let mut sat = c;
    sat[3] = -limit;
    let out = p.process(&common::sample(sat), &at).unwrap();
    assert_eq!(out.status, status::TARED | status::SATURATED);
    assert!(status::is_fault(out.status));
    let mut s = common::sample(c);
    s.raw_status = status::RAW_SATURATED;
    assert_ne!(p.process(&s, &at).unwrap().status & status::SATURATED, 0);
    s.raw_status = status::RAW_SENSOR_ERROR;
    assert_eq!(
        p.process(&s, &at).unwrap().status,
        status::TARED | status::SENSOR_ERROR
    );
    // Stale only beyond the bound.
    let mut s = common::sample(c);
    s.age_s = cfg.stale_after_s;
    assert_eq!(p.process(&s, &at).unwrap().status, status::TARED);
    s.age_s = cfg.stale_after_s * 1.01;
    let out = p.process(&s, &at).unwrap();
    assert_eq!(out.status, status::TARED | status::STALE);
    assert!(status::is_fault(out.status));
    // Tare on command: TARING beside TARED; saturated samples are not
    // averaged into the bias.
    p.start_tare();
    let out = p.process(&common::sample(c), &at).unwrap();
    assert_eq!(out.status, status::TARED | status::TARING);
    assert_eq!(p.tare().collected(), 1);
    p.process(&common::sample(sat), &at).unwrap();
    assert_eq!(p.tare().collected(), 1);
    p.reset_tare();
    let out = p.process(&common::sample(c), &at).unwrap();
    assert_eq!(out.status, 0);
}

#[test]
fn bad_inputs_are_errors_and_leave_the_state_untouched() {
    let cfg = common::config();
    let mut p = common::pipeline(&cfg);
    let at = pose([0.5, 0.0, 0.3], [std::f64::consts::PI, 0.0, 0.0]);
    let good = Jr3Sample {
        counts: [100, -200, 3000, 10, -20, 5],
        raw_status: 0,
        age_s: 0.0,
    };
    for _ in 0..10 {
        p.process(&good, &at).unwrap();
    }
    let mut reference = p.clone();
    let mut wild = good;
    wild.counts[4] = 20_000;
    assert_eq!(
        p.process(&wild, &at),
        Err(Jr3Error::CountOutOfRange {
            channel: 4,
            count: 20_000,
            limit: 16384
        })
    );
    let mut nan_age = good;
    nan_age.age_s = f64::NAN;
    assert_eq!(
        p.process(&nan_age, &at),
        Err(Jr3Error::NonFinite { input: "age_s" })
    );
    let mut bad_pose = at;
    bad_pose.translation.vector.x = f64::INFINITY;
    assert_eq!(
        p.process(&good, &bad_pose),
        Err(Jr3Error::NonFinite {
            input: "crf_from_mrf"
        })
    );
    let mut nan_rot = at;
    nan_rot.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert!(p.process(&good, &nan_rot).is_err());
    // Same state as a pipeline that never saw the bad samples.
    let next = Jr3Sample {
        counts: [900, 0, -3000, 0, 40, 0],
        ..good
    };
    assert_eq!(p.process(&next, &at), reference.process(&next, &at));
    assert_eq!(p.tare().collected(), reference.tare().collected());
}

#[test]
fn the_filter_smooths_noise_without_biasing_the_mean() {
    let cfg = common::config();
    let mut p = common::pipeline(&cfg);
    p.reset_tare(); // no tare: read the raw mean
    let at = pose([0.5, 0.0, 0.3], [std::f64::consts::PI, 0.0, 0.0]);
    let exerted = Vector6::new(0.0, 0.0, -15.0, 0.0, 0.0, 0.0);
    // Deterministic ±2 N alternating noise on Fz (at Nyquist): the filter
    // must cut it while the mean passes unchanged.
    let mut worst_in: f64 = 0.0;
    let mut worst_out: f64 = 0.0;
    for k in 0..2000 {
        let noise = if k % 2 == 0 { 2.0 } else { -2.0 };
        let w = exerted + Vector6::new(0.0, 0.0, noise, 0.0, 0.0, 0.0);
        let (counts, _) = common::sensor_counts(&cfg, &at, &w, &Vector6::zeros());
        let out = p.process(&common::sample(counts), &at).unwrap();
        if k > 200 {
            worst_in = worst_in.max((w[2] - exerted[2]).abs());
            worst_out = worst_out.max((out.s[2] - exerted[2]).abs());
        }
    }
    assert!(worst_in >= 2.0);
    assert!(worst_out < 0.05, "{worst_out}");
}
