//! Closed loop through the serial link, in contact: the NTRFC into walls of
//! three stiffnesses (wall-contact.toml) and hybrid position/force
//! (force-hold.toml). Forces are the JR3 reader's F_M (what the controller
//! regulates) unless said otherwise; motion is read from `sim/truth`.
//!
//! The servo's compliance: in contact the arm is a spring (the servo's PD
//! stiffness, seen at the MRF as k_s = 1 / (J K_p⁻¹ Jᵀ)_zz) in series with
//! the wall, so the contact loop's time constant is 1 / (K_F k_eff) with
//! k_eff = k_e k_s / (k_e + k_s), not 1 / (K_F k_e). The steady force does
//! not depend on either. The tests print k_s.

use crate::rig::site::*;

use nalgebra::Matrix3;
use reflex_msgs::SlaveState;

/// The sim's default servo bandwidth, rad/s (wall-contact.toml stiffens its
/// servo to 250 rad/s; see [`ntrfc_steady_force_and_time_constant_at_three_wall_stiffnesses`]).
const DEFAULT_SERVO_BANDWIDTH: f64 = 60.0;

/// The servo's Cartesian stiffness along CRF z at the current pose, N/m:
/// the PD gains only (the integral acts far slower than the contact loop).
fn servo_stiffness_z(rig: &Rig) -> f64 {
    let kp = rig.world_config.merlin.servo.kp_nm_per_rad;
    let j0 = rig.world.mrf_jacobian_0();
    let jv = j0.fixed_view::<3, 6>(0, 0).into_owned();
    let mut c0 = Matrix3::zeros();
    for (j, k) in kp.iter().enumerate() {
        let col = jv.column(j);
        c0 += col * col.transpose() / *k;
    }
    let r = rig
        .world
        .crf_from_0()
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let c = r * c0 * r.transpose();
    1.0 / c[(2, 2)]
}

struct ContactRun {
    k_e: f64,
    k_s: f64,
    expected: f64,
    steady: f64,
    steady_true: f64,
    peak: f64,
    onset: f64,
    t63: f64,
    /// Time between the 63.2 % and 86.5 % levels: τ of an exponential tail,
    /// free of the loop's dead time.
    tail_tau: f64,
    lateral_max: f64,
}

fn wall_run(k_e: f64, bandwidth: Option<f64>) -> ContactRun {
    let mut scenario = Scenario::shipped("wall-contact");
    scenario.set_wall_stiffness(0, k_e);
    if let Some(w) = bandwidth {
        scenario.set_servo_bandwidth(w);
    }
    let mut rig = Rig::new(&scenario);
    let c = rig.config;
    let v = 0.01;
    let expected = c.k_rate[2] * v / c.k_force[2];
    // Up to the end of the script (the deadman is released after it).
    let samples = rig.run_until(rig.player.end_ns() as f64 * 1e-9);
    assert_all_finite(&samples);
    let k_s = servo_stiffness_z(&rig);
    let onset_sample = samples
        .iter()
        .find(|s| s.truth.in_contact)
        .expect("the tool reached the wall");
    let onset = onset_sample.t() - 1e-3;
    let force = |s: &Sample| -s.f_m.z;
    let level_time = |fraction: f64| {
        samples
            .iter()
            .filter(|s| s.t() >= onset)
            .find(|s| force(s) >= fraction * expected)
            .map_or(f64::NAN, |s| s.t() - onset)
    };
    let t63 = level_time(1.0 - (-1.0f64).exp());
    let t86 = level_time(1.0 - (-2.0f64).exp());
    let end = samples.last().expect("samples").t();
    let tail: Vec<&Sample> = samples.iter().filter(|s| s.t() > end - 0.5).collect();
    let steady = tail.iter().map(|s| force(s)).sum::<f64>() / tail.len() as f64;
    let steady_true = tail.iter().map(|s| -s.true_force().z).sum::<f64>() / tail.len() as f64;
    let peak = samples.iter().map(force).fold(0.0, f64::max);
    let lateral_max = samples
        .iter()
        .filter(|s| s.t() > onset)
        .map(|s| s.f_m.x.abs().max(s.f_m.y.abs()))
        .fold(0.0, f64::max);
    // Contact is reached in free motion, with no hold on the way.
    for (s, st) in states(&samples).filter(|(s, _)| s.t() > 1.1) {
        assert_eq!(
            st.status & SlaveState::STATUS_HOLDING,
            0,
            "tick {} held",
            s.k
        );
    }
    ContactRun {
        k_e,
        k_s,
        expected,
        steady,
        steady_true,
        peak,
        onset,
        t63,
        tail_tau: t86 - t63,
        lateral_max,
    }
}

fn report(label: &str, r: &ContactRun, k_f: f64) -> (f64, f64) {
    let tau = 1.0 / (k_f * r.k_e);
    let k_eff = r.k_e * r.k_s / (r.k_e + r.k_s);
    let tau_series = 1.0 / (k_f * k_eff);
    eprintln!(
        "{label} k_e {:.0e} N/m, k_s {:.3e} N/m: contact at {:.3} s; steady F_M {:.3} N \
         (truth {:.3} N, expected {:.3} N, error {:+.2} %); peak {:.3} N (overshoot {:+.1} %); \
         t63 {:.1} ms, tail τ {:.1} ms; τ = 1/(K_F k_e) {:.1} ms, series τ = 1/(K_F k_eff) {:.1} ms; \
         lateral ≤ {:.3} N",
        r.k_e,
        r.k_s,
        r.onset,
        r.steady,
        r.steady_true,
        r.expected,
        (r.steady / r.expected - 1.0) * 100.0,
        r.peak,
        (r.peak / r.expected - 1.0) * 100.0,
        r.t63 * 1e3,
        r.tail_tau * 1e3,
        tau * 1e3,
        tau_series * 1e3,
        r.lateral_max
    );
    (tau, tau_series)
}

fn assert_force(r: &ContactRun) {
    assert!(
        (r.steady - r.expected).abs() <= 0.05 * r.expected,
        "k_e {}: steady {} N vs {} N",
        r.k_e,
        r.steady,
        r.expected
    );
    assert!(
        r.peak <= 1.2 * r.expected,
        "k_e {}: overshoot, peak {} N",
        r.k_e,
        r.peak
    );
}

/// wall-contact.toml as shipped: its servo stiffened to 250 rad/s (k_s ≈
/// 1.3e5 N/m at the MRF, 17× the default servo's, and above the stiffest
/// wall), so the wall dominates the
/// series stiffness, and the contact force follows the first-order NTRFC
/// model: its exponential approach to K_R v / K_F has τ = 1/(K_F k_e)
/// within 30 % for all three walls. τ is measured as the time between the
/// 63.2 % and 86.5 % levels (exactly τ for F_ss (1 − e^(−(t − d)/τ)) with
/// any dead time d). The rise from contact onset also contains the loop's
/// dead time (≈ 13–15 ms: JR3 filter, link sampling, the targets' line
/// time and the servo's 4 ms interpolation); it is within 30 % of τ for
/// the two softer walls and reported for the stiff one (τ = 20 ms there).
#[test]
fn ntrfc_steady_force_and_time_constant_at_three_wall_stiffnesses() {
    let k_f = Scenario::shipped("wall-contact");
    let k_f = Rig::new(&k_f).config.k_force[2];
    for k_e in [5e3, 2e4, 1e5] {
        let r = wall_run(k_e, None);
        let (tau, _) = report("shipped (stiff) servo:", &r, k_f);
        assert_force(&r);
        assert!(
            (r.tail_tau - tau).abs() <= 0.3 * tau,
            "k_e {k_e}: τ {} ms measured vs 1/(K_F k_e) {} ms",
            r.tail_tau * 1e3,
            tau * 1e3
        );
        if k_e < 1e5 {
            assert!(
                (r.t63 - tau).abs() <= 0.3 * tau,
                "k_e {k_e}: t63 {} ms vs τ {} ms",
                r.t63 * 1e3,
                tau * 1e3
            );
        }
    }
}

/// The sim's default servo (60 rad/s): its PD stiffness seen at the MRF
/// along z is only k_s ≈ 7.4e3 N/m, softer than every wall, so the contact
/// dynamics are the servo's rather than the wall's (printed: t63 and τ
/// against both models). The NTRFC's steady force does not depend on
/// either, and holds within 5 % for all three walls; the overshoot stays
/// within 20 % for 5e3 and 2e4 N/m. (Against 1e5 N/m this compliant servo
/// overshoots ≈ 24 %: it stores the approach's momentum and the loop's dead
/// time lets it through; ≥ 100 rad/s brings it under 20 %, which is why
/// wall-contact.toml ships 250 rad/s.)
#[test]
fn ntrfc_with_the_default_servo_settles_on_the_same_force_whatever_the_wall() {
    let k_f = Scenario::shipped("wall-contact");
    let k_f = Rig::new(&k_f).config.k_force[2];
    for k_e in [5e3, 2e4, 1e5] {
        let r = wall_run(k_e, Some(DEFAULT_SERVO_BANDWIDTH));
        report("default servo:", &r, k_f);
        assert!(
            (r.steady - r.expected).abs() <= 0.05 * r.expected,
            "k_e {}: steady {} N vs {} N",
            r.k_e,
            r.steady,
            r.expected
        );
        if k_e < 1e5 {
            assert_force(&r);
        }
    }
}

#[test]
fn hybrid_force_hold_regulates_z_force_while_x_y_track() {
    let scenario = Scenario::shipped("force-hold");
    let mut rig = Rig::new(&scenario);
    let f_c = rig.config.wrench_cmd[2];
    let samples = rig.run_scenario(&scenario);
    assert_all_finite(&samples);
    let onset = samples
        .iter()
        .find(|s| s.truth.in_contact)
        .expect("the tool reached the plane")
        .t();
    // Pressing (5–6 s), sliding +x at 10 mm/s (6–10 s), holding (10–13 s);
    // each window starts after a settling margin.
    let windows = [(5.0, 6.0), (6.3, 10.0), (10.3, 13.0)];
    let mut f_err_max = 0.0f64;
    let mut v_err_max = 0.0f64;
    let mut v_err_tick = 0.0f64;
    for (a, b) in windows {
        let window: Vec<&Sample> = samples.iter().filter(|s| s.t() > a && s.t() <= b).collect();
        for s in &window {
            f_err_max = f_err_max.max((s.f_m.z - f_c).abs());
            let t = s.command.twist;
            let v = s.velocity();
            v_err_tick = v_err_tick.max(((v.x - t[0]).powi(2) + (v.y - t[1]).powi(2)).sqrt());
        }
        // x, y over 50 ms (the targets' count quantisation: see
        // closed_loop_motion.rs); z is the force axis, not compared.
        let twist = window[0].command.twist;
        for i in 50..window.len() {
            let d = (window[i].position() - window[i - 50].position()) / 0.05;
            let e = ((d.x - twist[0]).powi(2) + (d.y - twist[1]).powi(2)).sqrt();
            v_err_max = v_err_max.max(e);
        }
    }
    let slide: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.t() > 6.3 && s.t() <= 10.0)
        .collect();
    let travel = slide.last().expect("slide").position() - slide[0].position();
    // m per tick × 1000 ticks/s: m/s.
    let mean_vx = travel.x / (slide.len() - 1) as f64 * 1e3;
    let true_f_err = samples
        .iter()
        .filter(|s| s.t() > 6.3 && s.t() <= 13.0)
        .map(|s| (s.true_force().z - f_c).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "contact at {onset:.3} s; max |F_z − F_C| {:.3} N ({:.2} % of |F_C| = {:.1} N; truth {:.3} N); \
         max x,y speed error over 50 ms {:.4} mm/s (per tick {:.4}; of 10 mm/s); mean v_x while sliding {:.4} mm/s, \
         travel {:?} mm",
        f_err_max,
        f_err_max / f_c.abs() * 100.0,
        f_c.abs(),
        true_f_err,
        v_err_max * 1e3,
        v_err_tick * 1e3,
        mean_vx * 1e3,
        (travel * 1e3).as_slice()
    );
    assert!(f_err_max <= 0.05 * f_c.abs(), "F_z off by {f_err_max} N");
    assert!(
        v_err_max <= 0.02 * 0.01,
        "x,y off by {} mm/s",
        v_err_max * 1e3
    );
}
