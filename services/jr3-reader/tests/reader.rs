//! The pure reader step against the repository's config/jr3.toml and
//! config/arms/merlin.toml: tare, staleness, frames, rejection, pose choice.

use std::path::PathBuf;

use nalgebra::{Isometry3, Vector6};
use reflex_jr3::{load_from_exerted, status};
use reflex_jr3_reader::{
    Jr3Reader, PoseOrigin, PoseSource, RawSample, ReaderFault, ReaderOutput, build_reader,
};
use reflex_kinematics::pose::{rotate_6, transform_wrench};
use reflex_msgs::SlaveState;

const PERIOD_NS: u64 = 1_000_000;
const Q0_DEG: [f64; 6] = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0];

fn config(rel: &str) -> PathBuf {
    reflex_test_kit::repo::config_path(rel)
}

fn reader(tare_ticks: Vec<u64>) -> (Jr3Reader, PoseSource) {
    build_reader(
        &config("jr3.toml"),
        &config("arms/merlin.toml"),
        1000.0,
        Q0_DEG.map(f64::to_radians),
        tare_ticks,
    )
    .unwrap()
}

/// Raw counts a sensor reads when the slave exerts `exerted_crf` (CRF axes,
/// about the MRF origin) at pose `crf_from_mrf`, plus a sensor `bias` (load in
/// S) — the sim's model, built from the pipeline's own calibration and frames.
fn counts_for(
    r: &Jr3Reader,
    crf_from_mrf: &Isometry3<f64>,
    exerted_crf: Vector6<f64>,
    bias: Vector6<f64>,
) -> [i32; 6] {
    let p = r.pipeline();
    let exerted_mrf = rotate_6(&crf_from_mrf.rotation.inverse(), &exerted_crf);
    let exerted_s = transform_wrench(&p.frames().mrf_from_s.inverse(), &exerted_mrf);
    let gravity = p
        .payload()
        .gravity_load_in_s(&p.frames().world_from_s_rotation(crf_from_mrf));
    let load = load_from_exerted(&exerted_s, &gravity) + bias;
    let (counts, saturated) = p.calibration().wrench_to_counts(&load);
    assert!(!saturated);
    counts
}

fn raw(tick: u64, counts: [i32; 6]) -> RawSample {
    RawSample {
        tick,
        stamp_ns: tick * PERIOD_NS,
        counts,
        status: 0,
    }
}

/// Feeds `n` samples from tick `from` (fresh: now = the sample's stamp).
fn run(
    r: &mut Jr3Reader,
    pose: &Isometry3<f64>,
    from: u64,
    n: u64,
    counts: [i32; 6],
) -> ReaderOutput {
    let mut last = None;
    for k in from..from + n {
        last = Some(r.step(&raw(k, counts), k * PERIOD_NS, pose));
    }
    last.unwrap()
}

fn crf(o: &ReaderOutput) -> Vector6<f64> {
    Vector6::from(o.crf.to_array())
}

/// |force| of the CRF wrench (a drift in S keeps its size in any axes).
fn force_norm(o: &ReaderOutput) -> f64 {
    crf(o).fixed_rows::<3>(0).norm()
}

#[test]
fn startup_tare_removes_the_sensor_bias() {
    let (mut r, pose) = reader(vec![]);
    let x = *pose.initial();
    let bias = Vector6::new(3.0, -2.0, 5.0, 0.2, -0.1, 0.05);
    let c = counts_for(&r, &x, Vector6::zeros(), bias);
    // Before the tare completes the bias shows (filtered) and TARING is set.
    let first = run(&mut r, &x, 0, 50, c);
    assert_ne!(first.status & status::TARING, 0);
    assert_eq!(first.status & status::TARED, 0);
    assert!(
        crf(&first).norm() > 1.0,
        "untared bias should show: {:?}",
        first.crf
    );
    // config/jr3.toml: 200 samples; afterwards the output is zero.
    let out = run(&mut r, &x, 50, 400, c);
    assert_ne!(out.status & status::TARED, 0);
    assert_eq!(out.status & status::TARING, 0);
    assert!(crf(&out).norm() < 1e-6, "bias left: {:?}", out.crf);
    assert_eq!(out.fault, None);
}

#[test]
fn crf_wrench_matches_a_known_contact_after_tare() {
    let (mut r, pose) = reader(vec![]);
    let x = *pose.initial();
    let bias = Vector6::new(1.0, 0.5, -2.0, 0.05, 0.02, -0.03);
    let c = counts_for(&r, &x, Vector6::zeros(), bias);
    run(&mut r, &x, 0, 300, c);
    // Pressing down on a table at the tip: −20 N along CRF z, a small moment.
    let contact = Vector6::new(2.0, -1.0, -20.0, 0.0, 0.3, 0.0);
    let c = counts_for(&r, &x, contact, bias);
    let out = run(&mut r, &x, 300, 300, c);
    let err = (crf(&out) - contact).abs();
    // One count is ≤ 200 N / 16384 ≈ 0.012 N; the filter has settled (DC gain 1).
    assert!(err.max() < 0.05, "crf {:?} vs {contact:?}", out.crf);
    // MRF axes: the same wrench rotated into the tool frame.
    let mrf = Vector6::from(out.mrf.to_array());
    let expect_mrf = rotate_6(&x.rotation.inverse(), &contact);
    assert!((mrf - expect_mrf).abs().max() < 0.05);
    assert_eq!(out.tick, 599);
}

#[test]
fn payload_weight_is_compensated_in_any_orientation() {
    let (mut r, pose) = reader(vec![]);
    let x0 = *pose.initial();
    let c = counts_for(&r, &x0, Vector6::zeros(), Vector6::zeros());
    run(&mut r, &x0, 0, 300, c);
    // Turn the wrist (θ6 by 90°, θ5 to 20°): the payload's weight moves in S
    // but the reported wrench stays zero.
    let q = [0.0, -45.0, 30.0, 0.0, 20.0, 90.0].map(f64::to_radians);
    let x1 = pose.fk(&q);
    let c = counts_for(&r, &x1, Vector6::zeros(), Vector6::zeros());
    let out = run(&mut r, &x1, 300, 300, c);
    assert!(crf(&out).abs().max() < 0.03, "{:?}", out.crf);
}

#[test]
fn a_late_sample_is_flagged_stale_and_reported() {
    let (mut r, pose) = reader(vec![]);
    let x = *pose.initial();
    let c = counts_for(&r, &x, Vector6::zeros(), Vector6::zeros());
    let fresh = r.step(&raw(10, c), 10 * PERIOD_NS + 19_000_000, &x);
    assert_eq!(fresh.status & status::STALE, 0, "19 ms is within 20 ms");
    assert_eq!(fresh.fault, None);
    let stale = r.step(&raw(11, c), 11 * PERIOD_NS + 21_000_000, &x);
    assert_ne!(stale.status & status::STALE, 0);
    assert_eq!(stale.fault, Some(ReaderFault::Stale));
    assert!((stale.age_s - 0.021).abs() < 1e-12);
    assert!(stale.fault.unwrap().reason().contains("stale"));
}

#[test]
fn time_the_reader_itself_was_not_running_does_not_make_a_sample_stale() {
    // A machine stall: the sample is 30 ms old when the reader runs, but the
    // reader itself was descheduled for 20 of them (it could not have seen a
    // newer one). Its age is reported as it is; it is not flagged stale.
    let (mut r, pose) = reader(vec![]);
    let x = *pose.initial();
    let c = counts_for(&r, &x, Vector6::zeros(), Vector6::zeros());
    let now = 10 * PERIOD_NS + 30_000_000;
    let out = r.step_after_own_stall(&raw(10, c), now, 20_000_000, &x);
    assert_eq!(out.status & status::STALE, 0, "{:#x}", out.status);
    assert_eq!(out.fault, None);
    assert!((out.age_s - 0.030).abs() < 1e-12, "{}", out.age_s);
    // Running all along, the same age is stale.
    let out = r.step_after_own_stall(&raw(11, c), 11 * PERIOD_NS + 30_000_000, 0, &x);
    assert_eq!(out.fault, Some(ReaderFault::Stale));
}

#[test]
fn tare_on_command_and_at_a_configured_tick() {
    let (mut r, pose) = reader(vec![1000]);
    let x = *pose.initial();
    let zero = counts_for(&r, &x, Vector6::zeros(), Vector6::zeros());
    run(&mut r, &x, 0, 300, zero);
    // The sensor drifts by 4 N on z: visible until the scheduled tare at 1000.
    let drift = Vector6::new(0.0, 0.0, 4.0, 0.0, 0.0, 0.0);
    let drifted = counts_for(&r, &x, Vector6::zeros(), drift);
    let before = run(&mut r, &x, 300, 700, drifted);
    assert!((force_norm(&before) - 4.0).abs() < 0.05, "{:?}", before.crf);
    let at = r.step(&raw(1000, drifted), 1000 * PERIOD_NS, &x);
    assert_ne!(at.status & status::TARING, 0, "tare starts at tick 1000");
    let after = run(&mut r, &x, 1001, 300, drifted);
    assert!(crf(&after).norm() < 1e-6, "{:?}", after.crf);
    // On command: another drift, then request_tare.
    let drift2 = counts_for(&r, &x, Vector6::zeros(), drift * 2.0);
    let before = run(&mut r, &x, 1301, 300, drift2);
    assert!((force_norm(&before) - 4.0).abs() < 0.05, "{:?}", before.crf);
    r.request_tare();
    let after = run(&mut r, &x, 1601, 300, drift2);
    assert!(crf(&after).norm() < 1e-6, "{:?}", after.crf);
}

#[test]
fn counts_beyond_the_rail_give_zero_and_a_fault() {
    let (mut r, pose) = reader(vec![]);
    let x = *pose.initial();
    let out = r.step(&raw(3, [40_000, 0, 0, 0, 0, 0]), 3 * PERIOD_NS, &x);
    assert_eq!(out.crf.to_array(), [0.0; 6]);
    assert_ne!(out.status & status::SENSOR_ERROR, 0);
    assert!(matches!(out.fault, Some(ReaderFault::Rejected(_))));
    // A saturated channel is flagged too, and faulted.
    let full = r.step(&raw(4, [16_384, 0, 0, 0, 0, 0]), 4 * PERIOD_NS, &x);
    assert_ne!(full.status & status::SATURATED, 0);
    assert_eq!(full.fault, Some(ReaderFault::Saturated));
}

#[test]
fn pose_source_prefers_fresh_slave_state_then_initial() {
    let (_, pose) = reader(vec![]);
    // FK of the initial angles (values from an independent DH evaluation).
    let p = pose.initial().translation.vector;
    for (got, want) in p.iter().zip([0.86727, 0.30226, 0.34927]) {
        assert!((got - want).abs() < 1e-4, "{p:?}");
    }
    let (x, o) = pose.select(100, None);
    assert_eq!(o, PoseOrigin::Initial);
    assert_eq!(x, *pose.initial());

    let q1 = [10.0, -40.0, 25.0, 5.0, 50.0, -5.0].map(f64::to_radians);
    let mut state = SlaveState::default();
    state.header.tick = 96;
    state.mrf_pose.position = [0.5, 0.1, 0.2];
    state.mrf_pose.orientation = [0.0, 0.0, 0.0, 1.0];
    let (x, o) = pose.select(100, Some(&state));
    assert_eq!(o, PoseOrigin::SlaveState);
    assert_eq!(x.translation.vector.as_slice(), &[0.5, 0.1, 0.2]);
    // An unset (zero) quaternion: FK of the state's q instead.
    state.mrf_pose.orientation = [0.0; 4];
    state.q = q1;
    let (x, o) = pose.select(100, Some(&state));
    assert_eq!(o, PoseOrigin::SlaveState);
    assert!((x.translation.vector - pose.fk(&q1).translation.vector).norm() < 1e-12);
    // Too old (> 50 ms at 1 kHz): not used.
    state.header.tick = 10;
    assert_eq!(pose.select(100, Some(&state)).1, PoseOrigin::Initial);
}

#[test]
fn filter_rate_must_match_the_service_rate() {
    let e = build_reader(
        &config("jr3.toml"),
        &config("arms/merlin.toml"),
        250.0,
        Q0_DEG.map(f64::to_radians),
        vec![],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("jr3.toml") && e.contains("filter.sample_rate_hz"),
        "{e}"
    );
}

#[test]
fn reader_arguments_and_the_scenario_start_pose() {
    let a = reflex_jr3_reader::ReaderArgs::parse(&[
        "--jr3".into(),
        "x/jr3.toml".into(),
        "--tare-at-tick=500".into(),
        "--tare-at-tick".into(),
        "900".into(),
    ])
    .unwrap();
    assert_eq!(a.jr3, Some(PathBuf::from("x/jr3.toml")));
    assert_eq!(a.tare_ticks, vec![500, 900]);
    let e = reflex_jr3_reader::ReaderArgs::parse(&["--tare-at-tick".into(), "soon".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("--tare-at-tick") && e.contains("soon"), "{e}");
    assert!(reflex_jr3_reader::ReaderArgs::parse(&["--bogus".into()]).is_err());

    let q = reflex_jr3_reader::service::initial_q_from_scenario(Some(&config(
        "scenarios/joint-limit.toml",
    )))
    .unwrap();
    assert!((q[4].to_degrees() - 75.0).abs() < 1e-12);
    let q = reflex_jr3_reader::service::initial_q_from_scenario(None).unwrap();
    assert!((q[1].to_degrees() + 45.0).abs() < 1e-12);
}
