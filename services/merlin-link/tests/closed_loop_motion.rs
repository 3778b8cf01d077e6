//! Closed loop through the serial link, no contact: free-motion rate
//! tracking, a pass through the wrist singularity θ5 = 0, a deadman release
//! in mid-motion and a drive into a joint limit. The plant is the simulated
//! Merlin (servo CPU, PID loops, joint dynamics), the controller runs inside
//! `LinkCore`; every figure is read from `sim/truth` or the link's state.

use crate::rig::site::*;

use nalgebra::Vector3;
use reflex_msgs::SlaveState;
use reflex_script::SegmentCommand;

/// Seconds into a segment before tracking is checked: the servo's integral
/// action settles with τ_I = 20/ω = 0.33 s (60 rad/s, services/sim
/// `ServoConfig::derived`): its friction-balancing transient is a slowly
/// decaying lag, so "after settling" is 3 τ_I.
const SETTLE_S: f64 = 1.0;

/// The MRF twist is measured over this many ticks (12.5 link periods). The
/// targets travel as integer encoder counts once per link period, so the
/// commanded joint rate is quantised to 1 count / 4 ms (joints 1–3:
/// 2π/800000 rad / 4 ms = 2.0 mrad/s, ≈ 1.8 mm/s at the tool's 0.9 m
/// reach): per tick the true velocity ripples by that much, while the
/// position error of the rounding stays below half a count (3.5 µm at the
/// tool), so over 50 ms it contributes ≤ 2 × 3.5 µm / 50 ms = 0.14 mm/s.
const VELOCITY_WINDOW_TICKS: usize = 50;

/// Rate segments well inside the workspace (condition number ≤ 27): every
/// linear axis and two rotations, 20 mm/s and 0.1 rad/s, 2.5 s each.
const WELL_CONDITIONED_SEGMENTS: &str = r#"
[[segment]]
duration_s = 1.0
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 2.5
mode = "rate"
twist = [-0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 2.5
mode = "rate"
twist = [0.0, 0.02, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 2.5
mode = "rate"
twist = [0.0, 0.0, 0.02, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 2.5
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.1]
[[segment]]
duration_s = 2.5
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.1, 0.0, 0.0]
"#;

/// ‖(v, L ω)‖ of a twist: the solver's weighting of linear against angular.
fn twist_scale(twist: &[f64; 6], l: f64) -> f64 {
    let v = Vector3::new(twist[0], twist[1], twist[2]).norm();
    let w = Vector3::new(twist[3], twist[4], twist[5]).norm();
    (v * v + (l * w).powi(2)).sqrt()
}

/// Checks every moving rate segment of the run in (start + SETTLE_S, end];
/// returns how many segments were checked.
fn check_rate_tracking(rig: &Rig, samples: &[Sample]) -> usize {
    let l = rig.config.solver.length_scale;
    let mut checked = 0;
    for (start, end, seg) in segment_times(rig.player.script()) {
        let SegmentCommand::Rate(twist) = seg.command else {
            continue;
        };
        let scale = twist_scale(&twist, l);
        if scale == 0.0 {
            continue;
        }
        let window: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.t() > start + SETTLE_S && s.t() <= end)
            .collect();
        assert!(window.len() > 1000, "segment {start}..{end} s too short");
        checked += 1;
        let (ev, ew) = tracking_error(&window, &twist, VELOCITY_WINDOW_TICKS);
        let (ev1, ew1) = tracking_error(&window, &twist, 1);
        let (ev20, ew20) = tracking_error(&window, &twist, 20);
        let err = (ev * ev + (l * ew).powi(2)).sqrt() / scale;
        eprintln!(
            "segment {start:.1}..{end:.2} s, twist {twist:?}: over 50 ms max |Δv| {:.3} mm/s, \
             |Δω| {:.5} rad/s → {:.2} % of the command; per tick {:.3} mm/s, {:.5} rad/s; \
             over 20 ms {:.3} mm/s, {:.5} rad/s",
            ev * 1e3,
            ew,
            err * 100.0,
            ev1 * 1e3,
            ew1,
            ev20 * 1e3,
            ew20
        );
        assert!(
            err <= 0.02,
            "segment {start}..{end} s: tracking error {:.2} % of the commanded rate",
            err * 100.0
        );
        for (s, st) in states(samples).filter(|(s, _)| s.t() > start + SETTLE_S && s.t() <= end) {
            assert_eq!(
                st.status & (SlaveState::STATUS_HOLDING | SlaveState::STATUS_LINK_DOWN),
                0,
                "tick {}: status {:#x}",
                s.k,
                st.status
            );
        }
    }
    checked
}

#[test]
fn free_motion_mrf_velocity_tracks_the_commanded_rate_within_2_percent() {
    let mut scenario = Scenario::shipped("free-motion");
    scenario.set_segments(WELL_CONDITIONED_SEGMENTS);
    let mut rig = Rig::new(&scenario);
    let samples = rig.run_until(13.5);
    assert_all_finite(&samples);
    let streaming = streaming_from(&samples);
    eprintln!("link streaming from tick {streaming}");
    assert!(streaming < 100, "handshake took {streaming} ticks");
    let cond = states(&samples)
        .map(|(_, st)| st.condition_number)
        .fold(0.0, f64::max);
    eprintln!("largest condition number {cond:.1}");
    assert_eq!(check_rate_tracking(&rig, &samples), 5);
}

/// The shipped free-motion.toml as users run it: −x, −y and a rotation at
/// full speed (far from every singularity: no slow-down, no damped solve, no
/// hold), then the pose segment back to the start pose.
#[test]
fn free_motion_shipped_scenario_moves_at_full_speed_and_returns_to_the_start() {
    let scenario = Scenario::shipped("free-motion");
    let mut rig = Rig::new(&scenario);
    let samples = rig.run_scenario(&scenario);
    assert_all_finite(&samples);
    // Away from singularities the whole way: no slow-down, no damping, no hold.
    for (s, st) in states(&samples).filter(|(s, _)| s.t() > 1.0 && s.t() < 13.0) {
        assert_eq!(st.speed_scale, 1.0, "slowed at tick {}", s.k);
        assert_eq!(st.solver, 0, "damped solve at tick {}", s.k);
        assert_eq!(
            st.status & SlaveState::STATUS_HOLDING,
            0,
            "held at tick {}",
            s.k
        );
    }
    // The 3 s −x segment at 20 mm/s covers 60 mm (the servo lags a little at
    // its start and catches up by its end).
    let at = |t: f64| samples.iter().find(|s| s.t() >= t).expect("sample");
    let x_travel = at(4.0).position().x - at(1.0).position().x;
    let start = samples[0].pose();
    let e = reflex_kinematics::pose_difference(&start, &at(13.0).pose());
    let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
    eprintln!(
        "x travel in the 3 s −x segment {:.2} mm (commanded −60 mm); back at the start pose at \
         13 s within {:.3} mm, {:.4}°",
        x_travel * 1e3,
        ep * 1e3,
        er.to_degrees()
    );
    assert!(
        (x_travel + 0.060).abs() < 0.02 * 0.060,
        "x travel {:.2} mm",
        x_travel * 1e3
    );
    assert!(ep < 1e-3, "pose segment ended {} mm off", ep * 1e3);
    assert!(
        er < 0.5_f64.to_radians(),
        "pose segment ended {}° off",
        er.to_degrees()
    );
}

#[test]
fn singularity_through_theta5_zero_stays_within_rate_limits_finite_and_continuous() {
    let scenario = Scenario::shipped("singularity");
    let mut rig = Rig::new(&scenario);
    let limits = rig.config.joint_rate_limits;
    let samples = rig.run_scenario(&scenario);
    assert_all_finite(&samples);

    let (mut q5_min, mut q5_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut damped = 0;
    let mut cmd_ratio = 0.0f64;
    let mut true_ratio = 0.0f64;
    for (_, st) in states(&samples) {
        if st.solver == 1 {
            damped += 1;
        }
        for (qd, limit) in st.qd_cmd.iter().zip(&limits) {
            cmd_ratio = cmd_ratio.max(qd.abs() / limit);
        }
    }
    for s in &samples {
        q5_min = q5_min.min(s.truth.q[4]);
        q5_max = q5_max.max(s.truth.q[4]);
        for (qd, limit) in s.truth.qd.iter().zip(&limits) {
            true_ratio = true_ratio.max(qd.abs() / limit);
        }
    }
    // Continuity of the MRF path: the command is a pure rotation about the
    // MRF origin, so per tick the origin may move by servo lag only and the
    // orientation by at most the commanded ω·dt plus a tolerance.
    let (mut dp_max, mut dr_max) = (0.0f64, 0.0f64);
    let mut w_cmd_max = 0.0f64;
    for pair in samples.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        dp_max = dp_max.max((b.position() - a.position()).norm());
        dr_max = dr_max.max((b.orientation() * a.orientation().inverse()).angle());
        let t = a.command.twist;
        w_cmd_max = w_cmd_max.max(Vector3::new(t[3], t[4], t[5]).norm());
    }
    let p0 = samples[0].position();
    let drift = samples
        .iter()
        .map(|s| (s.position() - p0).norm())
        .fold(0.0f64, f64::max);
    eprintln!(
        "θ5 from {:.2}° to {:.2}°; damped solves {damped}; max |q̇_cmd|/limit {:.3}, \
         max |q̇_true|/limit {:.3}; per tick max |Δp| {:.4} mm, max |Δθ| {:.5} rad \
         (commanded ω·dt {:.5} rad); MRF origin drift {:.3} mm",
        q5_max.to_degrees(),
        q5_min.to_degrees(),
        cmd_ratio,
        true_ratio,
        dp_max * 1e3,
        dr_max,
        w_cmd_max * 1e-3,
        drift * 1e3
    );
    assert!(q5_min < 0.0 && q5_max > 0.0, "θ5 did not cross zero");
    assert!(damped > 0, "the damped solver path was never used");
    assert!(
        cmd_ratio <= 1.0 + 1e-12,
        "commanded joint rate beyond its limit"
    );
    assert!(
        true_ratio <= 1.05,
        "true joint rate {:.3} × its limit",
        true_ratio
    );
    assert!(
        dp_max <= 0.05e-3,
        "MRF origin jumped {} mm in a tick",
        dp_max * 1e3
    );
    assert!(
        dr_max <= 1.1 * w_cmd_max * 1e-3 + 1e-5,
        "MRF orientation jumped {dr_max} rad in a tick"
    );
}

#[test]
fn deadman_released_mid_motion_stops_within_50_ms_and_stays_put() {
    let mut scenario = Scenario::shipped("free-motion");
    // Moving at 20 mm/s along −x when the deadman is released at t = 2.5 s.
    scenario.set_segments(
        r#"
[[segment]]
duration_s = 1.0
mode = "rate"
twist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 1.5
mode = "rate"
twist = [-0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
[[segment]]
duration_s = 1.5
mode = "rate"
twist = [-0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
deadman = false
"#,
    );
    let mut rig = Rig::new(&scenario);
    let samples = rig.run_until(4.0);
    assert_all_finite(&samples);
    let release = samples
        .iter()
        .find(|s| !s.command.deadman)
        .expect("the deadman is released")
        .t();
    let speed_before = samples
        .iter()
        .rfind(|s| s.t() < release)
        .map(|s| s.velocity().norm())
        .unwrap_or(0.0);
    let stopped = samples
        .iter()
        .filter(|s| s.t() > release)
        .rev()
        .find(|s| s.velocity().norm() >= 1e-3)
        .map_or(release, Sample::t);
    let anchor = samples
        .iter()
        .find(|s| s.t() >= release + 0.05)
        .expect("run goes past release")
        .position();
    let after: Vec<&Sample> = samples.iter().filter(|s| s.t() >= release + 0.05).collect();
    let max_speed_after = after
        .iter()
        .map(|s| s.velocity().norm())
        .fold(0.0, f64::max);
    let drift = after
        .iter()
        .map(|s| (s.position() - anchor).norm())
        .fold(0.0, f64::max);
    let travel = (anchor
        - samples
            .iter()
            .find(|s| s.t() >= release)
            .expect("release sample")
            .position())
    .norm();
    eprintln!(
        "released at {release:.3} s at {:.2} mm/s; last tick ≥ 1 mm/s at +{:.1} ms; \
         travel in the first 50 ms {:.3} mm; then max speed {:.4} mm/s, drift {:.4} mm over {:.2} s",
        speed_before * 1e3,
        (stopped - release) * 1e3,
        travel * 1e3,
        max_speed_after * 1e3,
        drift * 1e3,
        after.len() as f64 * 1e-3
    );
    assert!(speed_before > 0.019, "was not moving at release");
    assert!(
        stopped - release <= 0.05,
        "still ≥ 1 mm/s {:.1} ms after release",
        (stopped - release) * 1e3
    );
    assert!(max_speed_after < 1e-3);
    assert!(drift < 0.5e-3, "drift {} mm", drift * 1e3);
    // The link holds: HOLDING in every state after the release.
    for (s, st) in states(&samples).filter(|(s, _)| s.t() > release + 0.005) {
        assert!(
            st.status & SlaveState::STATUS_HOLDING != 0,
            "tick {}: not holding",
            s.k
        );
    }
}

#[test]
fn joint_limit_stops_at_limit_minus_margin_never_beyond() {
    let scenario = Scenario::shipped("joint-limit");
    let mut rig = Rig::new(&scenario);
    let arm = merlin();
    let limit = arm.chain.as_six().expect("6 joints").limits[4].max;
    let bound = limit - rig.config.joint_margin;
    let samples = rig.run_scenario(&scenario);
    assert_all_finite(&samples);
    let q_true_max = samples
        .iter()
        .map(|s| s.truth.q[4])
        .fold(f64::NEG_INFINITY, f64::max);
    let q_cmd_max = states(&samples)
        .map(|(_, st)| st.q_cmd[4])
        .fold(f64::NEG_INFINITY, f64::max);
    let at_limit_states = states(&samples)
        .filter(|(_, st)| st.status & SlaveState::STATUS_JOINT_LIMIT != 0)
        .count();
    let last = samples.last().expect("samples").truth.q[4];
    eprintln!(
        "θ5 limit {:.3}°, limit − margin {:.3}°; max commanded {:.4}°, max true {:.4}° \
         (overshoot past the bound {:.4}°), final true {:.4}°; {at_limit_states} states \
         flagged JOINT_LIMIT",
        limit.to_degrees(),
        bound.to_degrees(),
        q_cmd_max.to_degrees(),
        q_true_max.to_degrees(),
        (q_true_max - bound).to_degrees(),
        last.to_degrees()
    );
    assert!(q_cmd_max <= bound, "commanded past limit − margin");
    // The true angle follows the commanded one through the servo: when
    // the commanded angle stops at the bound, the PID loop (critically
    // damped PD plus integral, 60 rad/s) rings past it by a small fraction
    // of the margin, and never reaches the joint's limit.
    assert!(
        q_true_max <= bound + 0.1_f64.to_radians(),
        "true θ5 {:.4}° beyond limit − margin + 0.1°",
        q_true_max.to_degrees()
    );
    assert!(q_true_max < limit);
    assert!(
        (last - bound).abs() < 0.02_f64.to_radians(),
        "stopped at {:.4}°, not at the bound",
        last.to_degrees()
    );
    assert!(at_limit_states > 0);
}
