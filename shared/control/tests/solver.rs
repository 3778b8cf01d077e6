//! Resolved-rate solver on synthetic Jacobians with known singular values.

use crate::common;

use common::*;
use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector6};
use reflex_control::{
    ConfigField, ResolvedRate, ResolvedRateConfig, SolveError, SolvePath, lu_solve,
};

/// Singular values in [0.5, 2]: scaled cond ≤ 4, far below the threshold.
fn well_conditioned_sigma(rng: &mut rand::rngs::StdRng) -> Vector6<f64> {
    use rand::Rng;
    Vector6::from_fn(|_, _| rng.random_range(0.5..2.0))
}

/// Singular values with σ_min/σ_max below 1/COND_THRESHOLD (or zero).
fn near_singular_sigma(rng: &mut rand::rngs::StdRng, exact: bool) -> Vector6<f64> {
    use rand::Rng;
    let mut s = well_conditioned_sigma(rng);
    let s_max = s.fixed_rows::<5>(0).max();
    s[5] = if exact {
        0.0
    } else {
        rng.random_range(0.0..0.9) * s_max / COND_THRESHOLD
    };
    s
}

#[test]
fn lu_solve_equals_the_known_inverse() {
    let mut rng = rng(1);
    for _ in 0..300 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<6>(&mut rng);
        let sigma = well_conditioned_sigma(&mut rng);
        let a = u * Matrix6::from_diagonal(&sigma) * v.transpose();
        // Known by construction: A⁻¹ = V Σ⁻¹ Uᵀ.
        let inverse = v * Matrix6::from_diagonal(&sigma.map(|s| 1.0 / s)) * u.transpose();
        let b = random_vector6(&mut rng);
        let x = lu_solve(&a, &b).expect("well conditioned");
        let expected = inverse * b;
        assert!(
            (x - expected).norm() <= 1e-12 * expected.norm(),
            "{x} vs {expected}"
        );
    }
}

#[test]
fn square_jacobian_takes_the_lu_path_and_solves_exactly() {
    let mut rng = rng(2);
    let solver = solver::<6>(1e3);
    for _ in 0..300 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<6>(&mut rng);
        let j = jacobian_with_singular_values(&u, &v, &well_conditioned_sigma(&mut rng));
        let xdot = random_vector6(&mut rng);
        let sol = solver.solve(&j, &xdot).expect("finite input");
        assert_eq!(sol.path, SolvePath::Lu);
        assert_eq!(sol.damping, 0.0);
        assert!(sol.cond <= COND_THRESHOLD);
        let expected = j.try_inverse().expect("invertible") * xdot;
        assert!((sol.qdot - expected).norm() <= 1e-11 * expected.norm());
        assert_eq!(sol.scale, 1.0);
    }
}

#[test]
fn redundant_jacobian_gets_the_exact_minimum_norm_solution() {
    use rand::Rng;
    let mut rng = rng(3);
    let solver = solver::<7>(1e3);
    for _ in 0..300 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<7>(&mut rng);
        let j = jacobian_with_singular_values(&u, &v, &well_conditioned_sigma(&mut rng));
        let xdot = random_vector6(&mut rng);
        let sol = solver.solve(&j, &xdot).expect("finite input");
        assert_eq!(sol.path, SolvePath::MinNorm);
        // Exact: J Θ̇ = Ẋ.
        assert!((j * sol.qdot - xdot).norm() <= 1e-12 * xdot.norm().max(1.0));
        // Minimal: every other solution Θ̇ + t·n (n spans the null space,
        // the 7th column of V) is longer, because Θ̇ ⊥ n.
        let n: SVector<f64, 7> = v.column(6).into_owned();
        assert!((j * n).norm() < 1e-12);
        assert!(sol.qdot.dot(&n).abs() <= 1e-12 * sol.qdot.norm());
        let t: f64 = rng.random_range(-1.0..1.0);
        let other = sol.qdot + n * t;
        assert!((j * other - xdot).norm() <= 1e-11 * xdot.norm().max(1.0));
        assert!(other.norm() > sol.qdot.norm() || t.abs() < 1e-9);
        // Another exact solution: lock joint 7 and solve the square rest.
        let square = Matrix6::from_fn(|r, c| j[(r, c)]);
        if let Ok(x6) = lu_solve(&square, &xdot) {
            let locked = SVector::<f64, 7>::from_fn(|r, _| if r < 6 { x6[r] } else { 0.0 });
            assert!(locked.norm() >= sol.qdot.norm() * (1.0 - 1e-12));
        }
    }
}

/// Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ Ẋ_s from the SVD known by construction
/// (J_s = U diag(σ) Vᵀ). Not nalgebra's SVD: on exactly rank-deficient
/// inputs such as σ₆ = 0 it was seen to return factors that reconstruct J
/// only to ~1e-4.
fn reference_damped<const N: usize>(
    solver: &ResolvedRate<N>,
    (u, v, sigma): (&Matrix6<f64>, &SMatrix<f64, N, N>, &Vector6<f64>),
    xdot: &Vector6<f64>,
    lambda: f64,
) -> SVector<f64, N> {
    let xs = solver.scale_task(xdot);
    let mut out = SVector::<f64, N>::zeros();
    for i in 0..6 {
        let s = sigma[i];
        out += v.column(i) * (s / (s * s + lambda * lambda) * u.column(i).dot(&xs));
    }
    out
}

fn check_damped<const N: usize>(seed: u64) {
    let mut rng = rng(seed);
    let solver = solver::<N>(1e3);
    for k in 0..300 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<N>(&mut rng);
        let sigma = near_singular_sigma(&mut rng, k % 5 == 0);
        let j = jacobian_with_singular_values(&u, &v, &sigma);
        let xdot = random_vector6(&mut rng);
        let sol = solver.solve(&j, &xdot).expect("finite input");
        assert_eq!(sol.path, SolvePath::Damped);
        assert!(sol.damping > 0.0 && sol.damping <= MAX_DAMPING);
        assert!(!sol.cond_is_upper_bound && sol.cond > COND_THRESHOLD);
        assert!(all_finite(&sol.qdot));
        // Never amplifies the request, in the solver's task norm.
        let achieved = solver.task_norm(&(j * sol.qdot));
        assert!(achieved <= solver.task_norm(&xdot) * (1.0 + 1e-12));
        // Joint rates bounded by ‖Ẋ_s‖ / 2λ (max of σ/(σ²+λ²)).
        assert!(sol.qdot.norm() <= solver.task_norm(&xdot) / (2.0 * sol.damping) * (1.0 + 1e-9));
        // It is the damped SVD sum.
        let reference = reference_damped(&solver, (&u, &v, &sigma), &xdot, sol.damping);
        assert!(
            (sol.qdot - reference).norm() <= 1e-9 * reference.norm().max(1e-3),
            "case {k}: {} vs {} (λ {}, σ {sigma})",
            sol.qdot,
            reference,
            sol.damping
        );
        // Slow-down near the singularity, never below the floor.
        assert!(sol.singular_scale < 1.0 && sol.singular_scale >= 0.5);
        assert!(sol.scale <= sol.singular_scale);
    }
}

#[test]
fn damped_solution_is_the_damped_svd_sum_and_never_amplifies() {
    check_damped::<6>(4);
    check_damped::<7>(5);
}

/// Largest successive difference of (s·Θ̇, Θ̇) over a sweep of σ_min across
/// the threshold, and the paths seen.
fn sweep_max_step<const N: usize>(steps: usize) -> (f64, bool, bool) {
    let mut rng = rng(6);
    let solver = solver::<N>(1.0);
    let u = random_orthogonal::<6>(&mut rng);
    let v = random_orthogonal::<N>(&mut rng);
    let mut sigma = Vector6::new(2.0, 1.7, 1.4, 1.1, 0.9, 0.0);
    let xdot = random_vector6(&mut rng);
    // σ_min/σ_max from 3 w₀ down to 0.3 w₀: crosses the switch at w₀.
    let (w_hi, w_lo) = (3.0 / COND_THRESHOLD, 0.3 / COND_THRESHOLD);
    let (mut prev, mut max_step) = (None::<(SVector<f64, N>, SVector<f64, N>)>, 0.0f64);
    let (mut saw_exact, mut saw_damped) = (false, false);
    for k in 0..=steps {
        let w = w_hi + (w_lo - w_hi) * k as f64 / steps as f64;
        sigma[5] = w * 2.0;
        let j = jacobian_with_singular_values(&u, &v, &sigma);
        let sol = solver.solve(&j, &xdot).expect("finite input");
        saw_exact |= sol.path != SolvePath::Damped;
        saw_damped |= sol.path == SolvePath::Damped;
        let cur = (sol.qdot, sol.scaled_qdot());
        if let Some((q, sq)) = prev {
            max_step = max_step.max((cur.0 - q).norm()).max((cur.1 - sq).norm());
        }
        prev = Some(cur);
    }
    (max_step, saw_exact, saw_damped)
}

fn check_continuity<const N: usize>() {
    let (coarse, exact, damped) = sweep_max_step::<N>(400);
    assert!(exact && damped, "the sweep must cross the switch");
    let (fine, _, _) = sweep_max_step::<N>(4000);
    // Continuous: the largest step shrinks with the step size (a jump at the
    // switch would not). Lipschitz-like: 10× finer sweep → ~10× smaller steps.
    assert!(fine <= 0.15 * coarse, "fine {fine:e} vs coarse {coarse:e}");
    assert!(fine > 0.0);
}

#[test]
fn output_is_continuous_across_the_threshold() {
    check_continuity::<6>();
    check_continuity::<7>();
}

#[test]
fn damping_law_is_continuous_and_zero_above_the_threshold() {
    let solver = solver::<6>(1.0);
    let w0 = 1.0 / COND_THRESHOLD;
    assert_eq!(solver.damping_at(w0), 0.0);
    assert_eq!(solver.damping_at(2.0 * w0), 0.0);
    assert_eq!(solver.damping_at(0.0), MAX_DAMPING);
    assert_eq!(solver.singular_scale_at(w0), 1.0);
    assert_eq!(solver.singular_scale_at(0.0), 0.5);
    let mut prev = solver.damping_at(0.0);
    for k in 1..=10_000 {
        let w = 2.0 * w0 * k as f64 / 10_000.0;
        let d = solver.damping_at(w);
        // Slope λ_max / w₀ at most.
        assert!((d - prev).abs() <= MAX_DAMPING / w0 * (2.0 * w0 / 10_000.0) * (1.0 + 1e-9));
        assert!(d <= prev);
        prev = d;
    }
}

#[test]
fn scale_is_the_largest_that_respects_every_rate_limit() {
    let mut rng = rng(7);
    let limit = 0.05;
    let solver = solver::<7>(limit);
    for _ in 0..200 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<7>(&mut rng);
        let j = jacobian_with_singular_values(&u, &v, &well_conditioned_sigma(&mut rng));
        let xdot = random_vector6(&mut rng);
        let sol = solver.solve(&j, &xdot).expect("finite input");
        let commanded = sol.scaled_qdot();
        let peak = commanded.amax();
        assert!(peak <= limit * (1.0 + 1e-12));
        if sol.scale < 1.0 {
            // The largest such s: some joint sits exactly at its limit.
            assert!((peak - limit).abs() <= 1e-12 * limit);
        } else {
            assert!(sol.qdot.amax() <= limit);
        }
        assert!(sol.scale > 0.0 && sol.scale <= 1.0);
    }
}

#[test]
fn task_frame_rotation_changes_nothing() {
    // D is block-scalar, so expressing J and Ẋ in another frame k leaves the
    // condition number, the damping and the joint rates unchanged.
    let mut rng = rng(8);
    let solver = solver::<6>(1e3);
    for k in 0..50 {
        let u = random_orthogonal::<6>(&mut rng);
        let v = random_orthogonal::<6>(&mut rng);
        let sigma = if k % 2 == 0 {
            near_singular_sigma(&mut rng, false)
        } else {
            well_conditioned_sigma(&mut rng)
        };
        let j = jacobian_with_singular_values(&u, &v, &sigma);
        let xdot = random_vector6(&mut rng);
        let mut r: Matrix3<f64> = random_orthogonal::<3>(&mut rng);
        if r.determinant() < 0.0 {
            r = -r;
        }
        let mut block = Matrix6::<f64>::zeros();
        block.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        block.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        let a = solver.solve(&j, &xdot).expect("finite");
        let b = solver.solve(&(block * j), &(block * xdot)).expect("finite");
        assert!((a.qdot - b.qdot).norm() <= 1e-10 * a.qdot.norm());
        assert!((a.damping - b.damping).abs() <= 1e-10);
        if !a.cond_is_upper_bound && !b.cond_is_upper_bound {
            assert!((a.cond - b.cond).abs() <= 1e-8 * a.cond);
        }
    }
}

#[test]
fn zero_jacobian_yields_zero_rates() {
    let solver = solver::<6>(1.0);
    let sol = solver
        .solve(&Matrix6::zeros(), &Vector6::repeat(0.1))
        .expect("finite input");
    assert_eq!(sol.path, SolvePath::Damped);
    assert_eq!(sol.qdot, SVector::<f64, 6>::zeros());
    assert_eq!(sol.cond, f64::INFINITY);
    assert_eq!(sol.damping, MAX_DAMPING);
}

#[test]
fn non_finite_input_is_an_error_never_nan() {
    let solver = solver::<6>(1.0);
    let mut j = Matrix6::<f64>::identity();
    j[(2, 3)] = f64::NAN;
    match solver.solve(&j, &Vector6::zeros()) {
        Err(SolveError::NonFiniteJacobian { row: 2, col: 3, .. }) => {}
        other => panic!("expected NonFiniteJacobian at (2, 3), got {other:?}"),
    }
    let mut x = Vector6::<f64>::zeros();
    x[4] = f64::INFINITY;
    match solver.solve(&Matrix6::identity(), &x) {
        Err(SolveError::NonFiniteRate { index: 4, .. }) => {}
        other => panic!("expected NonFiniteRate at 4, got {other:?}"),
    }
    // Finite but so large that J Jᵀ overflows.
    let huge = Matrix6::<f64>::identity() * 1e200;
    assert_eq!(
        solver.solve(&huge, &Vector6::repeat(1.0)),
        Err(SolveError::Overflow)
    );
    let text = SolveError::NonFiniteJacobian {
        row: 2,
        col: 3,
        value: f64::NAN,
    }
    .to_string();
    assert!(text.contains("(2, 3)"), "{text}");
}

#[test]
fn config_errors_name_the_field() {
    let good = config::<7>(1.0);
    assert!(ResolvedRate::new(good).is_ok());
    let cases: [(ResolvedRateConfig<7>, ConfigField, &str); 9] = [
        (
            ResolvedRateConfig {
                length_scale: f64::NAN,
                ..good
            },
            ConfigField::LengthScale,
            "length_scale",
        ),
        (
            ResolvedRateConfig {
                length_scale: 0.0,
                ..good
            },
            ConfigField::LengthScale,
            "length_scale",
        ),
        (
            ResolvedRateConfig {
                cond_threshold: 0.5,
                ..good
            },
            ConfigField::CondThreshold,
            "cond_threshold",
        ),
        (
            ResolvedRateConfig {
                cond_threshold: 1e7,
                ..good
            },
            ConfigField::CondThreshold,
            "cond_threshold",
        ),
        (
            ResolvedRateConfig {
                max_damping: 0.0,
                ..good
            },
            ConfigField::MaxDamping,
            "max_damping",
        ),
        (
            ResolvedRateConfig {
                max_damping: f64::INFINITY,
                ..good
            },
            ConfigField::MaxDamping,
            "max_damping",
        ),
        (
            ResolvedRateConfig {
                singular_speed_floor: 0.0,
                ..good
            },
            ConfigField::SingularSpeedFloor,
            "singular_speed_floor",
        ),
        (
            ResolvedRateConfig {
                singular_speed_floor: 1.5,
                ..good
            },
            ConfigField::SingularSpeedFloor,
            "singular_speed_floor",
        ),
        (
            ResolvedRateConfig {
                joint_rate_limits: [1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0],
                ..good
            },
            ConfigField::JointRateLimit(3),
            "joint_rate_limits[3]",
        ),
    ];
    for (cfg, field, name) in cases {
        let err = ResolvedRate::new(cfg).expect_err("invalid config must be rejected");
        assert_eq!(err.field, field);
        let text = err.to_string();
        assert!(text.contains(&format!("`{name}`")), "{text}");
        assert!(text.contains("expected"), "{text}");
    }
}
