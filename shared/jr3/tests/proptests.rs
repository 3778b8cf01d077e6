//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the JR3 decoding: arbitrary
//! raw counts, statuses, ages and poses never panic, every output is finite
//! and every refusal is the named `Jr3Error` its input calls for (a refused
//! sample leaves the pipeline as it was); a calibration that is accepted
//! cannot decode any in-range count to a non-finite load; counts → load →
//! counts is the identity; a damaged `jr3.toml` is refused by an error
//! naming the file and the key or line. `cargo +nightly fuzz run jr3_decode`
//! runs the decoding properties longer (docs/testing.md).

use std::path::Path;

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector6};
use proptest::prelude::*;
use reflex_jr3::{Jr3Calibration, Jr3Config, Jr3Error, Jr3Sample, MAX_COUNT_LIMIT, status};
use reflex_test_kit::mutate::{self, Edit, Rejection, proptest_config as config};

use crate::common;

/// Counts around the interesting places: zero, the limit, the i32 rails.
fn count() -> impl Strategy<Value = i32> {
    prop_oneof![
        4 => -20_000..20_000i32,
        1 => prop_oneof![
            Just(0),
            Just(16_384),
            Just(-16_384),
            Just(16_385),
            Just(-16_385),
            Just(MAX_COUNT_LIMIT),
            Just(i32::MIN),
            Just(i32::MAX),
        ],
        1 => any::<i32>(),
    ]
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0..1.0f64,
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            Just(-f64::MAX),
        ],
        1 => any::<f64>(),
    ]
}

fn sample() -> impl Strategy<Value = Jr3Sample> {
    (
        proptest::array::uniform6(count()),
        prop_oneof![3 => Just(0u32), 1 => any::<u32>()],
        prop_oneof![3 => 0.0..0.1f64, 1 => any_f64()],
    )
        .prop_map(|(counts, raw_status, age_s)| Jr3Sample {
            counts,
            raw_status,
            age_s,
        })
}

/// ᶜT_M: mostly a real pose, sometimes a translation or rotation that is
/// not finite.
fn pose() -> impl Strategy<Value = Isometry3<f64>> {
    (
        proptest::array::uniform3(-3.2..3.2f64),
        proptest::array::uniform3(prop_oneof![8 => -2.0..2.0f64, 1 => any_f64()]),
        prop_oneof![8 => Just(false), 1 => Just(true)],
    )
        .prop_map(|(r, t, broken_rotation)| {
            let mut rotation = UnitQuaternion::from_euler_angles(r[0], r[1], r[2]);
            if broken_rotation {
                rotation = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                    f64::NAN,
                    0.0,
                    0.0,
                    0.0,
                ));
            }
            Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rotation)
        })
}

fn is_finite_pose(t: &Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
}

fn all_finite(v: &Vector6<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

proptest! {
    #![proptest_config(config(512))]

    /// A run of arbitrary samples through the shipped pipeline: each one is
    /// decoded to finite wrenches with the status its counts and flags call
    /// for, or refused by the error its first bad input calls for, leaving
    /// the pipeline's state as it was.
    #[test]
    fn arbitrary_samples_decode_finite_or_are_refused_by_name(
        samples in proptest::collection::vec((sample(), pose()), 1..24),
    ) {
        let config = common::config();
        let mut pipeline = common::pipeline(&config);
        let limit = config.calibration.count_limit();
        for (sample, pose) in &samples {
            let before = pipeline.clone();
            let result = pipeline.process(sample, pose);
            let beyond = sample.counts.iter().position(|c| c.unsigned_abs() > limit.unsigned_abs());
            let expected_error = if !sample.age_s.is_finite() {
                Some(Jr3Error::NonFinite { input: "age_s" })
            } else if !is_finite_pose(pose) {
                Some(Jr3Error::NonFinite { input: "crf_from_mrf" })
            } else {
                beyond.map(|channel| Jr3Error::CountOutOfRange {
                    channel,
                    count: sample.counts[channel],
                    limit,
                })
            };
            match (result, expected_error) {
                (Ok(out), None) => {
                    for (name, v) in [
                        ("load_s", &out.load_s),
                        ("gravity_load_s", &out.gravity_load_s),
                        ("s", &out.s),
                        ("mrf", &out.mrf),
                        ("crf", &out.crf),
                    ] {
                        prop_assert!(all_finite(v), "{} not finite: {:?} from {:?}", name, v, sample);
                    }
                    let saturated = sample.counts.iter().any(|c| c.unsigned_abs() >= limit.unsigned_abs())
                        || sample.raw_status & status::RAW_SATURATED != 0;
                    prop_assert_eq!(out.status & status::SATURATED != 0, saturated);
                    prop_assert_eq!(
                        out.status & status::SENSOR_ERROR != 0,
                        sample.raw_status & status::RAW_SENSOR_ERROR != 0
                    );
                    prop_assert_eq!(
                        out.status & status::STALE != 0,
                        sample.age_s > pipeline.stale_after_s()
                    );
                }
                (Err(got), Some(want)) => {
                    prop_assert_eq!(got, want);
                    prop_assert!(!got.to_string().is_empty());
                    // Refused: the pipeline is as it was (same next output).
                    let probe = Jr3Sample { counts: [100; 6], raw_status: 0, age_s: 0.0 };
                    let mut a = before.clone();
                    let mut b = pipeline.clone();
                    prop_assert_eq!(
                        a.process(&probe, &Isometry3::identity()),
                        b.process(&probe, &Isometry3::identity())
                    );
                    prop_assert_eq!(before.tare(), pipeline.tare());
                }
                (got, want) => {
                    prop_assert!(false, "{:?} for {:?} at {:?}, expected {:?}", got, sample, pose, want);
                }
            }
        }
    }

    /// counts → load → counts is the identity for every in-range count of the
    /// shipped calibration, saturated exactly at the limit.
    #[test]
    fn counts_round_trip_through_the_load(counts in proptest::array::uniform6(-16_384..=16_384i32)) {
        let calibration = common::config().calibration;
        let load = calibration.counts_to_wrench(&counts);
        prop_assert!(all_finite(&load));
        let (back, saturated) = calibration.wrench_to_counts(&load);
        prop_assert_eq!(back, counts);
        prop_assert_eq!(saturated, calibration.is_saturated(&counts));
    }

    /// Any load, finite or not, encodes to counts within ±limit; a load that
    /// is not finite is reported saturated, never as a small reading.
    #[test]
    fn any_load_encodes_to_counts_within_the_limit(load in proptest::array::uniform6(any_f64())) {
        let calibration = common::config().calibration;
        let load = Vector6::from_row_slice(&load);
        let (counts, saturated) = calibration.wrench_to_counts(&load);
        let limit = calibration.count_limit();
        prop_assert!(counts.iter().all(|c| c.abs() <= limit), "{:?}", counts);
        if !all_finite(&load) {
            prop_assert!(saturated, "{:?} → {:?}", load, counts);
        }
    }
}

/// A calibration's numbers, anywhere from plausible to absurd.
fn calibration_parts() -> impl Strategy<Value = (Matrix6<f64>, Vector6<f64>, i32, i32)> {
    let entry = prop_oneof![
        6 => -0.05..0.05f64,
        1 => any::<f64>().prop_filter("finite", |v| v.is_finite()),
        1 => prop_oneof![Just(f64::MAX), Just(-f64::MAX), Just(1e300), Just(f64::MIN_POSITIVE)],
    ];
    // One absurd entry of 36 almost always fails the condition check: most
    // matrices are plausible, so that the other numbers are reached.
    let entries = prop_oneof![
        3 => proptest::collection::vec(-0.05..0.05f64, 36),
        1 => proptest::collection::vec(entry, 36),
    ];
    let full_scale = prop_oneof![
        6 => 1.0..1000.0f64,
        1 => prop_oneof![Just(f64::MAX), Just(1e300), Just(1e-300), Just(f64::MIN_POSITIVE)],
        1 => any::<f64>(),
    ];
    let counts = prop_oneof![
        4 => 1..=MAX_COUNT_LIMIT,
        1 => any::<i32>(),
    ];
    (
        entries,
        proptest::array::uniform6(full_scale),
        counts.clone(),
        counts,
    )
        .prop_map(|(entries, fs, count_full_scale, count_limit)| {
            // Near identity most of the time, so that many pass the checks.
            let decoupling = Matrix6::identity() + Matrix6::from_row_slice(&entries);
            (
                decoupling,
                Vector6::from_row_slice(&fs),
                count_full_scale,
                count_limit,
            )
        })
}

proptest! {
    #![proptest_config(config(1024))]

    /// Whatever the numbers, a calibration is refused by a named key of
    /// `[calibration]`, or decodes every in-range count, up to the limit on
    /// every channel at once, to a finite load.
    #[test]
    fn an_accepted_calibration_never_decodes_to_a_non_finite_load(
        (decoupling, full_scale, count_full_scale, count_limit) in calibration_parts(),
        signs in proptest::array::uniform6(prop_oneof![Just(-1i32), Just(0), Just(1)]),
    ) {
        match Jr3Calibration::new(decoupling, full_scale, count_full_scale, count_limit, "cal.toml") {
            Err(e) => {
                prop_assert_eq!(e.file.as_path(), Path::new("cal.toml"));
                prop_assert!(e.key.starts_with("calibration."), "{}", e);
                prop_assert!(!e.message.is_empty());
            }
            Ok(c) => {
                let extreme = signs.map(|s| s * c.count_limit());
                let load = c.counts_to_wrench(&extreme);
                prop_assert!(all_finite(&load), "{:?} → {:?} with {:?}", extreme, load, c);
                let (counts, _) = c.wrench_to_counts(&load);
                prop_assert!(counts.iter().all(|n| n.abs() <= c.count_limit()));
            }
        }
    }
}

fn check_jr3(text: &str, mutant: Option<&mutate::Mutant>) -> Result<(), TestCaseError> {
    let file = Path::new("config/jr3.toml");
    let result = Jr3Config::from_toml_str(text, "config/jr3.toml");
    let display = result
        .as_ref()
        .err()
        .map(ToString::to_string)
        .unwrap_or_default();
    let rejection = result.as_ref().err().map(|e| Rejection {
        file: &e.file,
        key: &e.key,
        line: e.line,
        message: &e.message,
        display: &display,
    });
    mutate::check_rejection(file, text, mutant, &[], rejection).map_err(TestCaseError::fail)?;
    if let Ok(config) = result {
        // What parses decodes: the extreme counts give a finite load.
        let limit = config.calibration.count_limit();
        let load = config.calibration.counts_to_wrench(&[limit; 6]);
        prop_assert!(all_finite(&load), "{:?}", load);
        // And its pipeline decodes a plain sample to finite wrenches.
        let mut pipeline =
            reflex_jr3::Jr3Pipeline::new(&config, common::frames(), "config/jr3.toml")
                .map_err(|e| TestCaseError::fail(format!("parsed, but no pipeline: {e}")))?;
        for pose in [
            Isometry3::identity(),
            Isometry3::rotation(nalgebra::Vector3::new(0.3, -1.2, 2.0)),
        ] {
            let out = pipeline.process(
                &Jr3Sample {
                    counts: [limit; 6],
                    raw_status: 0,
                    age_s: 0.0,
                },
                &pose,
            );
            prop_assert!(out.is_ok(), "{:?} from a config that parsed", out);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(512))]

    /// The shipped `jr3.toml` with one edit: parsed, or refused by an error
    /// naming the file and the key or line (at the edit, where the edit
    /// cannot be valid).
    #[test]
    fn damaged_jr3_configs_are_refused_by_key_and_line(
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        if let Some(m) = mutate::mutate(common::JR3_TOML, edit, pick) {
            check_jr3(&m.text, Some(&m))?;
        }
    }

    /// TOML-like text from the file's own words.
    #[test]
    fn tomlish_jr3_configs_never_panic(picks in proptest::collection::vec(any::<usize>(), 0..64)) {
        let text = mutate::tomlish(&mutate::vocabulary(common::JR3_TOML), &picks);
        check_jr3(&text, None)?;
    }
}

/// Found by `an_accepted_calibration_never_decodes_to_a_non_finite_load`:
/// every value finite, yet full scale near `f64::MAX` with a cross-coupling
/// term decoded in-range counts to +∞ (and every sample was then refused as
/// a non-finite *pose*).
#[test]
fn a_calibration_whose_largest_reading_overflows_is_refused() {
    let mut decoupling = Matrix6::identity();
    decoupling[(0, 1)] = 0.5;
    let full_scale = Vector6::new(f64::MAX, 1.0, 1.0, 1.0, 1.0, 1.0);
    let e = Jr3Calibration::new(decoupling, full_scale, 16384, 16384, "cal.toml")
        .expect_err("its reading at the count limit is +∞");
    assert_eq!(e.file, Path::new("cal.toml"));
    assert_eq!(e.key, "calibration.full_scale[0]");
    assert!(e.message.contains("largest reading is finite"), "{e}");
    // The same sensor with a full scale a computer can hold is fine.
    let full_scale = Vector6::new(1e300, 1.0, 1.0, 1.0, 1.0, 1.0);
    let c = Jr3Calibration::new(decoupling, full_scale, 16384, 16384, "cal.toml")
        .expect("a large but finite reading");
    assert!(all_finite(&c.counts_to_wrench(&[16384; 6])));
}

/// Found reading the pipeline after the calibration case above: a finite
/// mass near `f64::MAX`, or a finite but huge COM, weighed ±∞, and every
/// sample was then refused as a non-finite pose.
#[test]
fn a_payload_whose_weight_overflows_is_refused() {
    let e = reflex_jr3::Payload::new(f64::MAX, nalgebra::Vector3::zeros(), "p.toml")
        .expect_err("weighs +∞");
    assert_eq!(e.key, "payload.mass_kg");
    assert!(e.message.contains("finite"), "{e}");
    let e = reflex_jr3::Payload::new(1.0, nalgebra::Vector3::new(f64::MAX, 0.0, 0.0), "p.toml")
        .expect_err("its moment is +∞");
    assert_eq!(e.key, "payload.com_m");
    let p = reflex_jr3::Payload::new(1e300, nalgebra::Vector3::zeros(), "p.toml")
        .expect("a large but finite weight");
    let load = p.gravity_load_in_s(&UnitQuaternion::from_euler_angles(0.3, -1.0, 2.0));
    assert!(all_finite(&load));
}
