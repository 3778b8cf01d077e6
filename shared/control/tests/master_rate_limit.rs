//! Property test of `ForceReflection`'s torque rate limit under realtime
//! input timing: one core driven through a few hundred steps whose intervals
//! are 0, sub-millisecond, a jittered millisecond (±30 %) or a gap of
//! 5–200 ms, with the deadman, reflect switch, system state and slave wrench
//! (fresh, stale, absent, non-finite, flagged bad, stamped a little ahead)
//! changing at random, the joints moving, and now and then a non-finite
//! master state (the step computes nothing). Between any two consecutive
//! outputs no joint's torque changes by more than its limit times the time
//! since the step before the later one, whether that step computed an output
//! or not (capped at `MAX_STEP_S`), and the first output is within that of
//! gravity: the strict bound of the core, not the 1 ms floor of the
//! end-to-end check.
//!
//! `PROPTEST_CASES=20000 cargo test -p reflex-control rate_limit` explores
//! more (`REFLEX_PROPTEST_SEED` other seeds).

use std::sync::LazyLock;

use crate::master_common::*;

use nalgebra::{Isometry3, Translation3, Vector3, Vector6};
use proptest::prelude::*;
use reflex_control::master::MAX_STEP_S;
use reflex_control::{
    ForceReflection, Joints, MasterMode, ReflectionInputs, ReflectionOutputs, SlaveWrenchInput,
    SupervisorState,
};
use reflex_test_kit::mutate::proptest_config;

use SupervisorState::{Disabled, Engaged, Fault, Unknown};

/// The shipped core in each mode, built once (cloned for every case).
static CORES: LazyLock<[ForceReflection; 2]> = LazyLock::new(|| {
    [MasterMode::Rate, MasterMode::Pose].map(|mode| {
        let mut c = shipped_master();
        c.mode = mode;
        reflection(c)
    })
});

/// The slave wrench one step sees.
#[derive(Clone, Copy, Debug)]
enum Wrench {
    /// Good, stamped `age_ns` before the step (within `wrench_stale_s`).
    Fresh { age_ns: u64 },
    /// Good, stamped up to 1 ms after the step's time (another service's
    /// clock read later than this step's).
    Ahead { ahead_ns: u64 },
    /// Good but older than `wrench_stale_s` by `extra_ns`.
    Stale { extra_ns: u64 },
    /// None received yet (or lost).
    Absent,
    /// Fresh, one component non-finite.
    NonFinite { index: usize, value: f64 },
    /// Fresh but flagged bad by the reader.
    NotOk,
}

/// A non-finite value put into the master state.
#[derive(Clone, Copy, Debug)]
enum Broken {
    Q(usize, f64),
    Qd(usize, f64),
    Reference(usize, f64),
}

#[derive(Clone, Copy, Debug)]
struct Step {
    interval_ns: u64,
    toggle_deadman: bool,
    toggle_reflect: bool,
    system: Option<SupervisorState>,
    wrench: Wrench,
    crf: [f64; 6],
    /// Joint rates, rad/s (the angles integrate them).
    qd: [f64; 7],
    /// Move the reference to the grip plus this offset (a fresh deadman press).
    rereference: Option<[f64; 3]>,
    broken: Option<Broken>,
}

fn interval_ns() -> impl Strategy<Value = u64> {
    prop_oneof![
        3 => Just(0u64),
        8 => 1u64..1_000_000,
        10 => Just(1_000_000u64),
        70 => 700_000u64..=1_300_000,
        4 => 5_000_000u64..=200_000_000,
    ]
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

fn wrench() -> impl Strategy<Value = Wrench> {
    prop_oneof![
        60 => (0u64..=20_000_000).prop_map(|age_ns| Wrench::Fresh { age_ns }),
        5 => (1u64..=1_000_000).prop_map(|ahead_ns| Wrench::Ahead { ahead_ns }),
        10 => (1u64..=500_000_000).prop_map(|extra_ns| Wrench::Stale { extra_ns }),
        8 => Just(Wrench::Absent),
        4 => (0usize..6, non_finite()).prop_map(|(index, value)| Wrench::NonFinite { index, value }),
        8 => Just(Wrench::NotOk),
    ]
}

fn system() -> impl Strategy<Value = Option<SupervisorState>> {
    prop_oneof![
        90 => Just(None),
        5 => Just(Some(Engaged)),
        2 => Just(Some(Disabled)),
        2 => Just(Some(Fault)),
        1 => Just(Some(Unknown)),
    ]
}

fn broken() -> impl Strategy<Value = Option<Broken>> {
    prop_oneof![
        97 => Just(None),
        1 => (0usize..7, non_finite()).prop_map(|(i, v)| Some(Broken::Q(i, v))),
        1 => (0usize..7, non_finite()).prop_map(|(i, v)| Some(Broken::Qd(i, v))),
        1 => (0usize..3, non_finite()).prop_map(|(i, v)| Some(Broken::Reference(i, v))),
    ]
}

fn step() -> impl Strategy<Value = Step> {
    // Slave forces up to 80 N (beyond the 30 N grip clip at force_scale
    // 0.5), moments up to 6 N·m (beyond the 2 N·m clip).
    let crf = (
        prop::array::uniform3(-80.0f64..80.0),
        prop::array::uniform3(-6.0f64..6.0),
    )
        .prop_map(|(f, m)| [f[0], f[1], f[2], m[0], m[1], m[2]]);
    let rereference = prop_oneof![
        97 => Just(None),
        3 => prop::array::uniform3(-0.03f64..0.03).prop_map(Some),
    ];
    (
        interval_ns(),
        prop::bool::weighted(0.03),
        prop::bool::weighted(0.02),
        system(),
        wrench(),
        crf,
        prop::array::uniform7(-2.0f64..2.0),
        rereference,
        broken(),
    )
        .prop_map(
            |(
                interval_ns,
                toggle_deadman,
                toggle_reflect,
                system,
                wrench,
                crf,
                qd,
                rereference,
                broken,
            )| {
                Step {
                    interval_ns,
                    toggle_deadman,
                    toggle_reflect,
                    system,
                    wrench,
                    crf,
                    qd,
                    rereference,
                    broken,
                }
            },
        )
}

/// The start of a case.
#[derive(Clone, Copy, Debug)]
struct Start {
    pose_mode: bool,
    /// CLOCK_MONOTONIC at the first step, ns.
    now_ns: u64,
    deadman: bool,
    reflect: bool,
    system: SupervisorState,
    reference_offset: [f64; 3],
}

fn start() -> impl Strategy<Value = Start> {
    (
        any::<bool>(),
        1_000_000_000u64..1_000_000_000_000_000,
        any::<bool>(),
        any::<bool>(),
        prop::sample::select(vec![Engaged, Disabled, Fault, Unknown]),
        prop::array::uniform3(-0.03f64..0.03),
    )
        .prop_map(
            |(pose_mode, now_ns, deadman, reflect, system, reference_offset)| Start {
                pose_mode,
                now_ns,
                deadman,
                reflect,
                system,
                reference_offset,
            },
        )
}

fn offset(fr: &ForceReflection, q: &Joints, d: [f64; 3]) -> Isometry3<f64> {
    let g = fr.kinematics().grip(q).0;
    Isometry3::from_parts(
        Translation3::from(g.translation.vector + Vector3::from(d)),
        g.rotation,
    )
}

/// What a run saw of the limit.
#[derive(Clone, Copy, Debug, Default)]
struct Seen {
    /// Steps where the limit bound a joint.
    limited: usize,
    /// The largest |Δτ| / (limit · dt) of a pair with dt > 0.
    worst: f64,
}

/// Runs `steps` from `s` on a fresh core, checking every output against the
/// previous one (or gravity, for the first).
fn run(s: &Start, steps: &[Step]) -> Result<Seen, TestCaseError> {
    let mut fr = CORES[usize::from(s.pose_mode)].clone();
    let c = *fr.config();
    let limit = c.torque_rate_limit_nm_s;
    let mut q = start_q();
    let mut reference = offset(&fr, &q, s.reference_offset);
    let (mut deadman, mut reflect, mut system) = (s.deadman, s.reflect, s.system);
    let mut now = s.now_ns;
    // The last step's time (Ok or Err: the core's own dt runs from it) and
    // the last output.
    let mut last_step_ns: Option<u64> = None;
    let mut last: Option<ReflectionOutputs> = None;
    let mut seen = Seen::default();
    for (k, st) in steps.iter().enumerate() {
        now += st.interval_ns;
        let dt_s = (st.interval_ns as f64 * 1e-9).min(MAX_STEP_S);
        let qd = Joints::from(st.qd);
        let base = start_q();
        for i in 0..7 {
            q[i] = (q[i] + qd[i] * dt_s).clamp(base[i] - 0.6, base[i] + 0.6);
        }
        deadman ^= st.toggle_deadman;
        reflect ^= st.toggle_reflect;
        system = st.system.unwrap_or(system);
        if let Some(d) = st.rereference {
            reference = offset(&fr, &q, d);
        }
        let crf = Vector6::from(st.crf);
        let good = |stamp_ns| {
            Some(SlaveWrenchInput {
                crf,
                stamp_ns,
                ok: true,
            })
        };
        let stale_ns = (c.wrench_stale_s * 1e9) as u64;
        let wrench = match st.wrench {
            Wrench::Fresh { age_ns } => good(now.saturating_sub(age_ns.min(stale_ns))),
            Wrench::Ahead { ahead_ns } => good(now + ahead_ns),
            Wrench::Stale { extra_ns } => good(now.saturating_sub(stale_ns + extra_ns)),
            Wrench::Absent => None,
            Wrench::NonFinite { index, value } => {
                let mut crf = crf;
                crf[index] = value;
                Some(SlaveWrenchInput {
                    crf,
                    stamp_ns: now,
                    ok: true,
                })
            }
            Wrench::NotOk => Some(SlaveWrenchInput {
                crf,
                stamp_ns: now,
                ok: false,
            }),
        };
        let mut input = ReflectionInputs {
            now_ns: now,
            q,
            qd,
            reference,
            deadman,
            reflect,
            wrench,
            system,
        };
        match st.broken {
            Some(Broken::Q(i, v)) => input.q[i] = v,
            Some(Broken::Qd(i, v)) => input.qd[i] = v,
            Some(Broken::Reference(i, v)) => input.reference.translation.vector[i] = v,
            None => {}
        }
        let result = fr.step(&input);
        let step_before = last_step_ns.replace(now);
        let o = match (st.broken, result) {
            (Some(_), Err(_)) => continue,
            (None, Ok(o)) => o,
            (b, r) => {
                return Err(TestCaseError::fail(format!(
                    "step {k}: broken state {b:?} gave {r:?}"
                )));
            }
        };
        prop_assert!(
            o.tau.iter().all(|v| v.is_finite()),
            "step {k}: tau {}",
            o.tau
        );
        // The strict bound, the core's own: from the previous output (this
        // step's gravity before the first) by at most the limit times the
        // time since the previous step, Ok or not (the period on the very
        // first step).
        let previous = last.map_or(o.gravity, |l| l.tau);
        let dt = step_before.map_or(DT, |t| {
            (now.saturating_sub(t) as f64 * 1e-9).min(MAX_STEP_S)
        });
        let mut limited = false;
        for i in 0..7 {
            let change = (o.tau[i] - previous[i]).abs();
            let max = limit[i] * dt;
            prop_assert!(
                change <= max * (1.0 + 1e-12) + 1e-12,
                "step {k} (+{} ns, dt {dt} s): joint {} changed {change:e} N·m > {max:e} \
                 (ratio {}; first output: {})",
                st.interval_ns,
                i + 1,
                change / max,
                last.is_none(),
            );
            if dt > 0.0 {
                seen.worst = seen.worst.max(change / max);
                limited |= change >= max * (1.0 - 1e-9);
            }
        }
        seen.limited += usize::from(limited);
        last = Some(o);
    }
    Ok(seen)
}

proptest! {
    #![proptest_config(proptest_config(64))]

    /// No joint's torque changes faster than its limit between consecutive
    /// outputs, whatever the step timing and the inputs.
    #[test]
    fn realtime_step_timing_never_breaks_the_torque_rate_limit(
        s in start(),
        steps in prop::collection::vec(step(), 50..400),
    ) {
        run(&s, &steps)?;
    }
}

/// The check of [`run`] does see the limit bind (a check that never limits
/// would prove nothing): a run of jittered steps through a wrench jump and
/// fast joint motion limits on many steps, with ratios at 1.
#[test]
fn the_rate_limit_property_exercises_the_limit() {
    let s = Start {
        pose_mode: false,
        now_ns: 123_456_789_012,
        deadman: true,
        reflect: true,
        system: Engaged,
        reference_offset: [0.02, 0.0, -0.01],
    };
    let steps: Vec<Step> = (0..400u64)
        .map(|k| Step {
            interval_ns: 700_000 + (k * 7_919) % 600_001,
            toggle_deadman: false,
            toggle_reflect: false,
            system: None,
            wrench: Wrench::Fresh { age_ns: 0 },
            crf: if (k / 50) % 2 == 0 {
                [0.0, 0.0, -60.0, 0.0, 0.0, 0.0]
            } else {
                [40.0, 0.0, 0.0, 0.0, 2.0, 0.0]
            },
            qd: [1.5, -1.5, 1.5, -1.5, 1.5, -1.5, 1.5]
                .map(|v| if (k / 25) % 2 == 0 { v } else { -v }),
            rereference: None,
            broken: None,
        })
        .collect();
    let seen = run(&s, &steps).expect("rate limit kept");
    assert!(seen.limited > 50, "{seen:?}");
    assert!(seen.worst > 1.0 - 1e-9, "{seen:?}");
}
