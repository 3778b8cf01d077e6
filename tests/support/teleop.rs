//! Helpers of the full-loop tests (tests/teleop.rs, tests/teleop_safety.rs):
//! shipped scenarios edited and run to their end on the shipped system, and
//! what the recording says about the hand, the grip, the contact and the
//! master's torques.

use std::path::{Path, PathBuf};

use super::TempSystem;
use super::recorded::{
    MasterState, MasterTorque, SimTruth, Topics, norm3, read_topics, run_up, samples,
};

/// config/control.toml `[master] torque_rate_limit_nm_s`.
pub const TORQUE_RATE_LIMIT_NM_S: [f64; 7] = [100.0, 100.0, 80.0, 80.0, 40.0, 30.0, 30.0];
/// config/control.toml `[master] reflect_ramp_s`.
pub const REFLECT_RAMP_S: f64 = 0.3;
/// The system tick, s.
pub const DT: f64 = 1e-3;

pub fn scenario_text(name: &str) -> String {
    std::fs::read_to_string(reflex_test_kit::repo::path(&format!(
        "config/scenarios/{name}.toml"
    )))
    .expect("shipped scenario")
}

/// Writes `text` as scenario `name` in the system's directory.
pub fn write_scenario(sys: &TempSystem, name: &str, text: &str) -> PathBuf {
    let path = sys.dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// `key = value` of `[control.master]` replaced (the key must be there).
pub fn set_master(text: &str, key: &str, value: &str) -> String {
    let table = text.find("[control.master]").expect("[control.master]");
    let (head, tail) = text.split_at(table);
    let start = tail
        .find(&format!("\n{key} = "))
        .unwrap_or_else(|| panic!("{key} in [control.master]"))
        + 1;
    let end = start + tail[start..].find('\n').unwrap_or(tail.len() - start);
    format!("{head}{}{key} = {value}{}", &tail[..start], &tail[end..])
}

/// Runs `scenario` to its end on the shipped system; the recording.
pub fn run(tag: &str, scenario: &Path) -> Topics {
    let sys = super::shipped_system(tag, |s| s);
    let record = sys.dir.join(format!("{tag}.mcap"));
    let run = run_up(&sys, scenario, &record);
    assert_eq!(
        run.code,
        Some(0),
        "reflex up {}: {}",
        scenario.display(),
        run.log
    );
    read_topics(&record)
}

pub fn run_text(tag: &str, text: &str) -> Topics {
    let sys = super::shipped_system(tag, |s| s);
    let scenario = write_scenario(&sys, tag, text);
    let record = sys.dir.join(format!("{tag}.mcap"));
    let run = run_up(&sys, &scenario, &record);
    assert_eq!(run.code, Some(0), "reflex up {tag}: {}", run.log);
    read_topics(&record)
}

pub fn truth(topics: &Topics) -> Vec<SimTruth> {
    samples(topics, "/sim/truth")
}

pub fn torques(topics: &Topics) -> Vec<MasterTorque> {
    samples(topics, "/master/freflex/torque")
}

/// Grip positions (World, m) from master-rt's state, by header stamp (the
/// clock of every other sample's header, in either clock mode).
pub fn grip(topics: &Topics) -> Vec<(f64, [f64; 3])> {
    let states: Vec<MasterState> = samples(topics, "/master/freflex/state");
    states
        .iter()
        .map(|s| (s.header.t(), s.grip_pose.position))
        .collect()
}

pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// How far the grip moves from its position at `from` until `to`, m.
pub fn grip_drift(topics: &Topics, from: f64, to: f64) -> f64 {
    let g = grip(topics);
    let start = g
        .iter()
        .find(|(t, _)| *t >= from)
        .expect("grip at `from`")
        .1;
    g.iter()
        .filter(|(t, _)| *t >= from && *t <= to)
        .map(|(_, p)| norm3(sub(*p, start)))
        .fold(0.0, f64::max)
}

/// Mean of the true contact force (env on tool) and of the hand wrench
/// (grip on hand), World = CRF axes here, over `[from, to)`.
pub fn mean_forces(truth: &[SimTruth], from: f64, to: f64) -> ([f64; 3], [f64; 3]) {
    let w: Vec<_> = truth
        .iter()
        .filter(|s| s.header.t() >= from && s.header.t() < to)
        .collect();
    assert!(!w.is_empty(), "no truth in [{from}, {to})");
    let n = w.len() as f64;
    let mut c = [0.0; 3];
    let mut h = [0.0; 3];
    for s in &w {
        for i in 0..3 {
            c[i] += s.contact_wrench_crf.force[i] / n;
            h[i] += s.hand_wrench.force[i] / n;
        }
    }
    (c, h)
}

/// Oscillation measure of a signal sampled every `DT`: the RMS of its
/// deviation from its mean, and the largest spectral line (amplitude and
/// frequency, DC excluded) of a plain DFT over the window.
pub struct Oscillation {
    pub mean: f64,
    pub rms: f64,
    pub peak_amplitude: f64,
    pub peak_hz: f64,
}

pub fn oscillation(x: &[f64]) -> Oscillation {
    let n = x.len();
    assert!(n > 100, "{n} samples");
    let mean = x.iter().sum::<f64>() / n as f64;
    let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    let duration = n as f64 * DT;
    let (mut peak_amplitude, mut peak_hz) = (0.0, 0.0);
    // Lines from 1/duration up to 100 Hz (the loop's dynamics are far below).
    let max_k = ((100.0 * duration) as usize).min(n / 2);
    for k in 1..=max_k {
        let w = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x.iter().enumerate() {
            let (s, c) = (w * i as f64).sin_cos();
            re += (v - mean) * c;
            im -= (v - mean) * s;
        }
        let a = 2.0 * (re * re + im * im).sqrt() / n as f64;
        if a > peak_amplitude {
            peak_amplitude = a;
            peak_hz = k as f64 / duration;
        }
    }
    Oscillation {
        mean,
        rms,
        peak_amplitude,
        peak_hz,
    }
}

/// The contact force along z must be steady over `[from, to)`: no
/// sustained oscillation, i.e. no spectral line above 2 % of the mean force
/// (a limit cycle shows as one), and the broadband deviation (sensor noise
/// fed through the force loop) ≤ 5 % RMS.
pub fn assert_steady_contact(truth: &[SimTruth], from: f64, to: f64, what: &str) -> Oscillation {
    let fz: Vec<f64> = truth
        .iter()
        .filter(|s| s.header.t() >= from && s.header.t() < to)
        .map(|s| s.contact_wrench_crf.force[2])
        .collect();
    let o = oscillation(&fz);
    println!(
        "{what}: contact Fz mean {:.3} N, RMS deviation {:.4} N ({:.2} %), spectral peak {:.4} N at {:.2} Hz",
        o.mean,
        o.rms,
        100.0 * o.rms / o.mean.abs(),
        o.peak_amplitude,
        o.peak_hz
    );
    assert!(
        o.mean > 1.0,
        "{what}: not in contact (mean Fz {:.3} N)",
        o.mean
    );
    assert!(
        o.rms <= 0.05 * o.mean && o.peak_amplitude <= 0.02 * o.mean,
        "{what}: sustained oscillation: RMS {:.4} N, peak {:.4} N at {:.2} Hz (mean {:.3} N)",
        o.rms,
        o.peak_amplitude,
        o.peak_hz,
        o.mean
    );
    o
}

/// The largest joint torque change between two consecutive samples of one
/// force-reflection instance (consecutive `seq`: a restarted one starts
/// over, with master-rt ramping between them).
pub struct TorqueStep {
    /// The change as a share of what the rate limit allows over the pair's
    /// stamp interval.
    pub ratio: f64,
    /// The change, N·m.
    pub step_nm: f64,
    /// What the rate limit allows over the interval, N·m.
    pub allowed_nm: f64,
    /// The joint, 1-based.
    pub joint: usize,
    /// The two samples.
    pub pair: [MasterTorque; 2],
}

/// The largest [`TorqueStep`] of `torques`; at least one pair is compared.
/// The interval is the stamps' difference in nanoseconds, as the limiter
/// takes it (seconds since boot as `f64` would round a realtime interval
/// by up to ~1e-9 of itself).
pub fn largest_torque_step(torques: &[MasterTorque]) -> TorqueStep {
    let mut worst: Option<TorqueStep> = None;
    for pair in torques.windows(2) {
        if pair[1].header.seq != pair[0].header.seq + 1 {
            continue;
        }
        let interval_ns = pair[1]
            .header
            .stamp_ns
            .saturating_sub(pair[0].header.stamp_ns);
        let dt = interval_ns as f64 * 1e-9;
        for (j, limit) in TORQUE_RATE_LIMIT_NM_S.iter().enumerate() {
            let step_nm = (pair[1].tau[j] - pair[0].tau[j]).abs();
            let allowed_nm = limit * dt;
            // No change is within any limit; a change in no time is past it.
            let ratio = if step_nm == 0.0 {
                0.0
            } else if allowed_nm == 0.0 {
                f64::INFINITY
            } else {
                step_nm / allowed_nm
            };
            if worst.as_ref().is_none_or(|w| ratio > w.ratio) {
                worst = Some(TorqueStep {
                    ratio,
                    step_nm,
                    allowed_nm,
                    joint: j + 1,
                    pair: [pair[0], pair[1]],
                });
            }
        }
    }
    worst.expect("two consecutive master torque samples to compare")
}

/// No joint's total torque ever changes by more than its rate limit over
/// the interval between two consecutive samples of one instance (to float
/// rounding), in either clock mode; returns the largest step.
pub fn assert_torque_rate_limited(torques: &[MasterTorque], what: &str) -> TorqueStep {
    let w = largest_torque_step(torques);
    assert!(
        w.step_nm <= w.allowed_nm * (1.0 + 1e-9) + 1e-12,
        "{what}: joint {} torque stepped {:.6} N·m at t = {:.6} s, {:.6}× what the limit allows ({:.6} N·m); the samples: {:#?}",
        w.joint,
        w.step_nm,
        w.pair[1].header.t(),
        w.ratio,
        w.allowed_nm,
        w.pair
    );
    w
}

pub fn task_norm(t: &MasterTorque) -> f64 {
    t.task.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// A rate-mode scenario in free space: engage at rest, then the hand takes
/// the grip to `offset` (World, m) over 1 s; `after` is the rest of the
/// operator timeline and the `[control.master]` table.
pub fn rate_scenario(duration_s: f64, offset: [f64; 3], after: &str) -> String {
    format!(
        r#"duration_s = {duration_s}
clock = "lockstep"
[world.merlin]
initial_q_deg = [0.0, -45.0, 30.0, 0.0, 45.0, 0.0]
[world.freflex]
initial_q_deg = [-5.0, 40.0, 10.0, -90.0, 10.0, 100.0, 0.0]
[command]
source = "master"
[operator]
hand_stiffness_n_per_m = 400.0
hand_damping_ns_per_m = 25.0
hand_rot_stiffness_nm_per_rad = 8.0
hand_rot_damping_nms_per_rad = 0.3
[[operator.segment]]
duration_s = 0.5
hand_offset_m = [0.0, 0.0, 0.0]
deadman = false
[[operator.segment]]
duration_s = 0.5
hand_offset_m = [0.0, 0.0, 0.0]
[[operator.segment]]
duration_s = 1.0
hand_offset_m = [{}, {}, {}]
{after}"#,
        offset[0], offset[1], offset[2]
    )
}

/// Grip offset from its reference (World, m) and the hand wrench's force,
/// averaged over `[from, to)`.
pub fn offset_and_hand(topics: &Topics, from: f64, to: f64) -> ([f64; 3], [f64; 3]) {
    let states: Vec<MasterState> = samples(topics, "/master/freflex/state");
    let (mut d, mut n) = ([0.0; 3], 0.0);
    for s in states.iter().filter(|s| (from..to).contains(&s.header.t())) {
        let o = sub(s.grip_pose.position, s.reference_pose.position);
        for i in 0..3 {
            d[i] += o[i];
        }
        n += 1.0;
    }
    assert!(n > 0.0, "no master state in [{from}, {to})");
    let (_, hand) = mean_forces(&truth(topics), from, to);
    (d.map(|v| v / n), hand)
}

pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read_dir") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copy");
        }
    }
}

/// Removes the checkout copy and its iceoryx2 leftovers.
pub struct Cleanup {
    pub dir: PathBuf,
    pub prefix: String,
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        reflex_test_kit::iox::remove_leftovers(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
