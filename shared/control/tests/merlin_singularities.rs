//! The solver on the Merlin (config/arms/merlin.toml, paper Table 2) at and
//! through its wrist (θ5 = 0) and elbow (θ3 = 0) singularities, with the
//! kinematics crate's Jacobian of the Wrist origin in frame 0.

use nalgebra::{Matrix6, SVector, Vector3, Vector6};
use reflex_control::{RateSolution, ResolvedRate, ResolvedRateConfig, SolvePath};
use reflex_kinematics::{ArmSpec, Chain, PreparedChain};

const INCH: f64 = 0.0254;
const JOINT_RATE_LIMIT: f64 = 1.0; // rad/s

fn merlin_chain() -> Chain<6> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arms/merlin.toml");
    let text = std::fs::read_to_string(path).expect("config/arms/merlin.toml is in the repo");
    let spec = ArmSpec::from_toml_str(&text, path).expect("the shipped Merlin file is valid");
    *spec.chain.as_six().expect("the Merlin has 6 joints")
}

fn merlin() -> PreparedChain<6> {
    merlin_chain().prepared()
}

fn jacobian(chain: &PreparedChain<6>, q: &SVector<f64, 6>) -> Matrix6<f64> {
    chain.fk_and_jacobian(q).jacobian
}

/// Independent eq. (5) with k = 0 from the joint frames: column i =
/// [z_i × (p_W − p_i); z_i]. Cross-checks the Jacobian the solver is fed.
fn jacobian_eq5(chain: &Chain<6>, q: &SVector<f64, 6>) -> Matrix6<f64> {
    let frames = chain.frames(q);
    let p_w = frames[5].translation.vector;
    let mut j = Matrix6::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        let lin = z.cross(&(p_w - f.translation.vector));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

fn solver() -> ResolvedRate<6> {
    ResolvedRate::new(ResolvedRateConfig {
        // About the shoulder-to-wrist distance of the Merlin (≈ 0.6 m).
        length_scale: 0.6,
        cond_threshold: 30.0,
        max_damping: 0.1,
        singular_speed_floor: 0.5,
        joint_rate_limits: [JOINT_RATE_LIMIT; 6],
    })
    .expect("valid config")
}

fn q(deg: [f64; 6]) -> SVector<f64, 6> {
    SVector::from_fn(|r, _| deg[r].to_radians())
}

/// 0.1 m/s and 0.2 rad/s along fixed, generic directions.
fn requests() -> [Vector6<f64>; 4] {
    [
        Vector6::new(0.06, -0.05, 0.06, 0.1, 0.12, -0.1),
        Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0),
        Vector6::new(0.0, 0.0, 0.0, 0.2, 0.0, 0.0),
        Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.2),
    ]
}

fn check_bounded(
    solver: &ResolvedRate<6>,
    j: &Matrix6<f64>,
    xdot: &Vector6<f64>,
) -> RateSolution<6> {
    let sol = solver.solve(j, xdot).expect("finite input");
    assert!(sol.qdot.iter().all(|v| v.is_finite()));
    let commanded = sol.scaled_qdot();
    // Bounded by the requested speed (the solver's task norm), before and
    // after the speed scale.
    let request = solver.task_norm(xdot);
    assert!(solver.task_norm(&(j * sol.qdot)) <= request * (1.0 + 1e-12));
    assert!(solver.task_norm(&(j * commanded)) <= request * (1.0 + 1e-12));
    assert!(commanded.amax() <= JOINT_RATE_LIMIT * (1.0 + 1e-12));
    assert!(sol.scale > 0.0 && sol.scale <= 1.0);
    sol
}

#[test]
fn the_arm_fed_to_the_solver_is_the_papers_merlin() {
    // q = 0 puts the Wrist at (34.625, 11.9, 0) in.
    let p = merlin().fk_and_jacobian(&SVector::zeros()).position / INCH;
    assert!((p - Vector3::new(34.625, 11.9, 0.0)).norm() < 1e-9, "{p}");
    let (chain, prepared) = (merlin_chain(), merlin());
    for deg in [
        [20.0, -40.0, -60.0, 30.0, 0.0, 10.0],
        [-30.0, -50.0, 0.0, 40.0, 35.0, -20.0],
    ] {
        let d = jacobian(&prepared, &q(deg)) - jacobian_eq5(&chain, &q(deg));
        assert!(d.amax() < 1e-12, "{d}");
    }
}

#[test]
fn wrist_singularity_gives_bounded_finite_rates() {
    let (chain, solver) = (merlin(), solver());
    let j = jacobian(&chain, &q([20.0, -40.0, -60.0, 30.0, 0.0, 10.0]));
    for xdot in requests() {
        let sol = check_bounded(&solver, &j, &xdot);
        assert_eq!(sol.path, SolvePath::Damped);
        assert!(sol.cond > 1e6, "θ5 = 0 is singular, cond {}", sol.cond);
        assert!((sol.damping - 0.1).abs() < 1e-6);
        // ‖Θ̇‖ ≤ ‖Ẋ_s‖ / 2λ_max.
        assert!(sol.qdot.norm() <= solver.task_norm(&xdot) / 0.2 * (1.0 + 1e-9));
    }
}

#[test]
fn elbow_singularity_gives_bounded_finite_rates() {
    let (chain, solver) = (merlin(), solver());
    let j = jacobian(&chain, &q([-30.0, -50.0, 0.0, 40.0, 35.0, -20.0]));
    for xdot in requests() {
        let sol = check_bounded(&solver, &j, &xdot);
        assert_eq!(sol.path, SolvePath::Damped);
        assert!(sol.cond > 1e6, "θ3 = 0 is singular, cond {}", sol.cond);
    }
}

#[test]
fn away_from_singularities_the_exact_lu_path_is_used() {
    let (chain, solver) = (merlin(), solver());
    let j = jacobian(&chain, &q([20.0, -40.0, -60.0, 30.0, 50.0, 10.0]));
    let sol = check_bounded(&solver, &j, &requests()[0]);
    assert_eq!(sol.path, SolvePath::Lu);
    assert!((j * sol.qdot - requests()[0]).norm() < 1e-12);
}

/// Largest successive change of Θ̇ and s·Θ̇ as θ5 sweeps [−10°, 10°].
fn sweep(steps: usize) -> (f64, usize, usize) {
    let (chain, solver) = (merlin(), solver());
    let xdot = requests()[0];
    let (mut prev, mut max_step) = (None::<(SVector<f64, 6>, SVector<f64, 6>)>, 0.0f64);
    let (mut exact, mut damped) = (0, 0);
    for k in 0..=steps {
        let theta5 = -10.0 + 20.0 * k as f64 / steps as f64;
        let j = jacobian(&chain, &q([20.0, -40.0, -60.0, 30.0, theta5, 10.0]));
        let sol = check_bounded(&solver, &j, &xdot);
        if sol.path == SolvePath::Damped {
            damped += 1;
        } else {
            exact += 1;
        }
        let cur = (sol.qdot, sol.scaled_qdot());
        if let Some((q0, s0)) = prev {
            max_step = max_step.max((cur.0 - q0).norm()).max((cur.1 - s0).norm());
        }
        prev = Some(cur);
    }
    (max_step, exact, damped)
}

#[test]
fn output_is_continuous_as_theta5_sweeps_through_zero() {
    // 2001 points include θ5 = 0 exactly.
    let (coarse, exact, damped) = sweep(2000);
    assert!(exact > 0 && damped > 0, "the sweep must cross the switch");
    // Bounded successive differences: 0.01° steps never jump by more than a
    // few hundredths of a rad/s (the damped gain is at most 1/2λ).
    assert!(coarse < 0.05, "largest step {coarse}");
    // And they shrink with the step: no hidden jump anywhere on the sweep.
    let (fine, _, _) = sweep(20_000);
    assert!(fine <= 0.15 * coarse, "fine {fine:e} vs coarse {coarse:e}");
}
