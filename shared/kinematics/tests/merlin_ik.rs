//! Closed-form Merlin inverse pose against the forward kinematics.

use nalgebra::Isometry3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use reflex_kinematics::merlin_ik::{
    Elbow, MerlinIk, MerlinIkError, MerlinJoints, Reachability, Shoulder, Wrist,
};
use reflex_kinematics::{Chain, DhRow, JointLimit};
use std::f64::consts::TAU;

const INCH: f64 = 0.0254;

fn row(alpha_deg: f64, a_in: f64, d_in: f64, offset_deg: f64) -> DhRow {
    DhRow {
        alpha_prev: alpha_deg.to_radians(),
        a_prev: a_in * INCH,
        d: d_in * INCH,
        theta_offset: offset_deg.to_radians(),
    }
}

fn limit(a_deg: f64, b_deg: f64) -> JointLimit {
    JointLimit::from_pair(a_deg.to_radians(), b_deg.to_radians())
}

/// Paper Table 2 with the nominal lengths, in SI.
fn merlin() -> Chain<6> {
    Chain::new(
        [
            row(0.0, 0.0, 0.0, 0.0),
            row(-90.0, 0.0, 11.9, 0.0),
            row(0.0, 17.375, 0.0, -90.0),
            row(-90.0, 0.0, 17.25, 0.0),
            row(90.0, 0.0, 0.0, 0.0),
            row(-90.0, 0.0, 0.0, 0.0),
        ],
        [
            limit(147.0, -147.0),
            limit(56.0, -230.0),
            limit(56.0, -230.0),
            limit(360.0, -360.0),
            limit(90.0, -90.0),
            limit(360.0, -360.0),
        ],
    )
}

fn deg(q: [f64; 6]) -> MerlinJoints {
    MerlinJoints::from_iterator(q.iter().map(|v| v.to_radians()))
}

fn random_in_limits(chain: &Chain<6>, rng: &mut StdRng) -> MerlinJoints {
    MerlinJoints::from_iterator(chain.limits.iter().map(|l| rng.random_range(l.min..=l.max)))
}

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let position = (a.translation.vector - b.translation.vector).norm();
    let rotation = a.rotation.angle_to(&b.rotation);
    (position, rotation)
}

fn assert_round_trip(chain: &Chain<6>, target: &Isometry3<f64>, q: &MerlinJoints) {
    let (dp, dr) = pose_error(&chain.fk(q), target);
    assert!(
        dp < 1e-9 && dr < 1e-9,
        "FK(IK) off by {dp:e} m, {dr:e} rad at {q:?}"
    );
}

#[test]
fn fk_of_every_solution_matches_random_reachable_poses() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Table 2 is Merlin-structured");
    let mut rng = StdRng::seed_from_u64(0x6500);
    let mut total = 0;
    for _ in 0..2000 {
        let q = random_in_limits(&chain, &mut rng);
        let target = chain.fk(&q);
        let current = random_in_limits(&chain, &mut rng);
        let result = ik.solve(&target, &current).expect("finite input");
        assert_eq!(result.reachability, Reachability::Reachable);
        assert!(!result.wrist_singular && !result.shoulder_singular);
        assert!(!result.is_empty());
        let mut previous = 0.0;
        let mut branches = Vec::new();
        for solution in result.solutions() {
            assert_round_trip(&chain, &target, &solution.q);
            assert!(chain.within_limits(&solution.q), "{:?}", solution.q);
            let distance = (solution.q - current).norm();
            assert!((solution.distance - distance).abs() < 1e-12);
            assert!(solution.distance >= previous, "not sorted");
            previous = solution.distance;
            if !branches.contains(&solution.branch) {
                branches.push(solution.branch);
            }
        }
        // Every one of the 8 branches is either returned or counted as rejected.
        assert_eq!(branches.len() + result.rejected_by_limits, 8);
        let origin = result
            .solutions()
            .iter()
            .map(|s| (s.q - q).amax())
            .fold(f64::INFINITY, f64::min);
        assert!(
            origin < 1e-7,
            "originating q missing: {origin:e} rad, {q:?}"
        );
        total += result.len();

        // Sorting towards the originating configuration puts it first.
        let own = ik.solve(&target, &q).expect("finite input");
        let nearest = own.nearest().expect("q itself is a solution");
        assert!((nearest.q - q).amax() < 1e-7);
    }
    // ±360° wrist joints double θ4 and θ6 at least sometimes.
    assert!(total > 2000 * 8, "only {total} solutions in all");
}

#[test]
fn known_configuration_has_expected_branch_labels() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    // Upper arm horizontal, forearm pointing down and out: the elbow is above
    // the shoulder → wrist line.
    let q = deg([0.0, 0.0, 30.0, 10.0, 30.0, 20.0]);
    let result = ik.solve(&chain.fk(&q), &q).expect("finite input");
    let own = result.nearest().expect("reachable");
    assert!((own.q - q).amax() < 1e-9);
    assert_eq!(own.branch.shoulder, Shoulder::Left);
    assert_eq!(own.branch.elbow, Elbow::Up);
    assert_eq!(own.branch.wrist, Wrist::NoFlip);
    // Its wrist twin: θ4 + 180°, −θ5, θ6 + 180° (modulo 360°).
    let twin = result
        .solutions()
        .iter()
        .find(|s| {
            s.branch.shoulder == Shoulder::Left
                && s.branch.elbow == Elbow::Up
                && s.branch.wrist == Wrist::Flip
        })
        .expect("flip twin within limits");
    assert!((twin.q[4] + q[4]).abs() < 1e-9);
    let turn = |x: f64| (x / TAU - (x / TAU).round()).abs() * TAU;
    assert!(turn(twin.q[3] - q[3] - TAU / 2.0) < 1e-9);
    assert!(turn(twin.q[5] - q[5] - TAU / 2.0) < 1e-9);
}

#[test]
fn zero_configuration_is_found() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    let q = deg([0.0, 0.0, 0.0, 0.0, 20.0, 0.0]);
    let target = chain.fk(&q);
    let p = target.translation.vector / INCH;
    assert!((p - nalgebra::Vector3::new(34.625, 11.9, 0.0)).norm() < 1e-9);
    // Arm stretched (elbow singular): both elbow branches coincide.
    let result = ik.solve(&target, &q).expect("finite input");
    assert_eq!(result.reachability, Reachability::Reachable);
    for s in result.solutions() {
        assert_round_trip(&chain, &target, &s.q);
    }
    assert!((result.nearest().expect("reachable").q - q).amax() < 1e-6);
}

#[test]
fn unreachable_targets_are_reported() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    let current = MerlinJoints::zeros();
    let mut far = chain.fk(&current);
    far.translation.vector.x = 40.0 * INCH;
    let result = ik.solve(&far, &current).expect("finite input");
    assert_eq!(result.reachability, Reachability::OutsideElbowRange);
    assert!(!result.reachability.in_workspace());
    assert!(result.is_empty());

    // Closer to joint 1's axis than the 11.9 in shoulder offset.
    let mut near_axis = chain.fk(&current);
    near_axis.translation.vector = nalgebra::Vector3::new(5.0, 5.0, 3.0) * INCH;
    let result = ik.solve(&near_axis, &current).expect("finite input");
    assert_eq!(result.reachability, Reachability::InsideShoulderOffset);
    assert!(result.is_empty());
}

#[test]
fn reachable_but_out_of_limits_is_reported() {
    let mut chain = merlin();
    chain.limits[0] = limit(0.0, 10.0);
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    // θ1 = 90° (other shoulder −52°): neither within [0°, 10°].
    let q = deg([90.0, -30.0, 20.0, 10.0, 40.0, 10.0]);
    let result = ik
        .solve(&chain.fk(&q), &MerlinJoints::zeros())
        .expect("finite input");
    assert_eq!(result.reachability, Reachability::OutOfLimits);
    assert!(result.reachability.in_workspace());
    assert!(result.is_empty());
    assert_eq!(result.rejected_by_limits, 8);
}

#[test]
fn wrist_singularity_keeps_current_theta4() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    let q = deg([20.0, -40.0, 30.0, 50.0, 0.0, -70.0]);
    let target = chain.fk(&q);
    let current = deg([10.0, -30.0, 20.0, 35.0, 5.0, 0.0]);
    let result = ik.solve(&target, &current).expect("finite input");
    assert!(result.wrist_singular);
    assert_eq!(result.reachability, Reachability::Reachable);
    let nearest = result.nearest().expect("reachable");
    assert!(nearest.wrist_singular);
    assert!((nearest.q[3] - current[3]).abs() < 1e-12);
    // Only θ4 + θ6 is determined: it equals the original sum.
    let sum_error = nearest.q[3] + nearest.q[5] - (q[3] + q[5]);
    assert!((sum_error / TAU - (sum_error / TAU).round()).abs() < 1e-10);
    assert!((nearest.q.fixed_rows::<3>(0) - q.fixed_rows::<3>(0)).amax() < 1e-7);
    // θ5 = 0 on this shoulder/elbow branch only; the others are regular.
    let mut regular = 0;
    for s in result.solutions() {
        assert_round_trip(&chain, &target, &s.q);
        assert!(chain.within_limits(&s.q));
        if s.wrist_singular {
            assert_eq!(s.branch.shoulder, nearest.branch.shoulder);
            assert_eq!(s.branch.elbow, nearest.branch.elbow);
            assert_eq!(s.branch.wrist, Wrist::NoFlip);
            let d4 = s.q[3] - current[3];
            assert!((d4 / TAU - (d4 / TAU).round()).abs() < 1e-10);
        } else {
            regular += 1;
        }
    }
    assert!(regular > 0);
}

#[test]
fn shoulder_singularity_keeps_current_theta1() {
    // Without a shoulder offset the wrist centre can sit on joint 1's axis.
    let mut chain = merlin();
    chain.rows[1].d = 0.0;
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    let (a2, d4) = (chain.rows[2].a_prev, chain.rows[3].d);
    let theta3: f64 = (30.0f64 - 90.0).to_radians();
    let (x, y) = (a2 - d4 * theta3.sin(), d4 * theta3.cos());
    let q2 = (-x).atan2(-y);
    let q = MerlinJoints::new(0.0, q2, 30f64.to_radians(), 0.4, 0.5, 0.6);
    let target = chain.fk(&q);
    assert!(target.translation.vector.xy().norm() < 1e-12);
    let current = MerlinJoints::new(0.3, 0.0, 0.0, 0.0, 0.0, 0.0);
    let result = ik.solve(&target, &current).expect("finite input");
    assert!(result.shoulder_singular);
    assert!(!result.is_empty());
    for s in result.solutions() {
        assert!((s.q[0] - 0.3).abs() < 1e-12);
        assert_round_trip(&chain, &target, &s.q);
    }
}

#[test]
fn non_merlin_chains_are_rejected() {
    let mut chain = merlin();
    chain.rows[4].alpha_prev = -chain.rows[4].alpha_prev;
    match MerlinIk::new(chain) {
        Err(MerlinIkError::NotMerlin {
            joint, parameter, ..
        }) => assert_eq!((joint, parameter), (5, "alpha_prev")),
        other => panic!("expected NotMerlin, got {other:?}"),
    }
    let mut chain = merlin();
    chain.rows[5].d = 0.1;
    assert!(matches!(
        MerlinIk::new(chain),
        Err(MerlinIkError::NotMerlin {
            joint: 6,
            parameter: "d",
            ..
        })
    ));
    let mut chain = merlin();
    chain.rows[2].a_prev = 0.0;
    assert!(matches!(
        MerlinIk::new(chain),
        Err(MerlinIkError::Degenerate(_))
    ));
    let mut chain = merlin();
    chain.limits[3] = limit(-1000.0, 1000.0);
    assert!(matches!(
        MerlinIk::new(chain),
        Err(MerlinIkError::TooManyTurns { .. })
    ));
}

#[test]
fn non_finite_input_is_an_error() {
    let chain = merlin();
    let ik = MerlinIk::new(chain).expect("Merlin-structured");
    let mut target = chain.fk(&MerlinJoints::zeros());
    target.translation.vector.y = f64::NAN;
    assert_eq!(
        ik.solve(&target, &MerlinJoints::zeros()).err(),
        Some(MerlinIkError::NonFiniteTarget)
    );
    let target = chain.fk(&MerlinJoints::zeros());
    let mut current = MerlinJoints::zeros();
    current[2] = f64::INFINITY;
    assert_eq!(
        ik.solve(&target, &current).err(),
        Some(MerlinIkError::NonFiniteCurrent)
    );
}

#[test]
fn shipped_merlin_arm_file_is_merlin_structured() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arms/merlin.toml");
    let text = std::fs::read_to_string(path).expect("config/arms/merlin.toml is shipped");
    let spec = reflex_kinematics::ArmSpec::from_toml_str(&text, path).expect("valid arm file");
    let chain = *spec.chain.as_six().expect("six joints");
    let reference = merlin();
    for (loaded, expected) in chain.rows.iter().zip(&reference.rows) {
        assert!((loaded.alpha_prev - expected.alpha_prev).abs() < 1e-12);
        assert!((loaded.a_prev - expected.a_prev).abs() < 1e-12);
        assert!((loaded.d - expected.d).abs() < 1e-12);
        assert!((loaded.theta_offset - expected.theta_offset).abs() < 1e-12);
    }
    let ik = MerlinIk::new(chain).expect("the shipped Merlin is Merlin-structured");
    let q = deg([-20.0, -100.0, 40.0, -200.0, 60.0, 300.0]);
    let target = chain.fk(&q);
    let result = ik.solve(&target, &q).expect("finite input");
    assert!((result.nearest().expect("reachable").q - q).amax() < 1e-9);
}
