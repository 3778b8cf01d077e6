//! solve() allocates nothing, on every path, for 6×6 and 6×7 (docs/architecture.md §9).
//! The kit's counting allocator counts per thread, so the other tests of
//! this binary, on threads of their own, do not disturb the count.

use crate::common;

use std::hint::black_box;

use common::*;
use nalgebra::{SMatrix, Vector6};
use reflex_control::{ResolvedRate, SolveError, SolvePath};
use reflex_test_kit::alloc::allocations;

/// Scaled singular values (2, …, σ_min): σ_min picks the path.
fn jacobian<const N: usize>(seed: u64, sigma_min: f64) -> SMatrix<f64, 6, N> {
    let mut rng = rng(seed);
    let u = random_orthogonal::<6>(&mut rng);
    let v = random_orthogonal::<N>(&mut rng);
    jacobian_with_singular_values(&u, &v, &Vector6::new(2.0, 1.6, 1.3, 1.0, 0.8, sigma_min))
}

fn solve_counting<const N: usize>(
    solver: &ResolvedRate<N>,
    j: &SMatrix<f64, 6, N>,
    xdot: &Vector6<f64>,
) -> (Result<reflex_control::RateSolution<N>, SolveError>, usize) {
    let before = allocations();
    let out = black_box(solver.solve(black_box(j), black_box(xdot)));
    (out, allocations() - before)
}

#[test]
fn solve_never_allocates() {
    // The counter must see allocations at all, or the test proves nothing.
    reflex_test_kit::alloc::assert_counting_this_thread();

    let xdot = Vector6::new(0.05, -0.02, 0.03, 0.1, -0.2, 0.05);
    let s6 = solver::<6>(0.5);
    let s7 = solver::<7>(0.5);
    // σ_min = 1.5: cheap certificate → exact; 0.11 (cond ≈ 18 < 20): exact
    // after the spectral check; 0.05 and 0: damped.
    let cases6 = [
        (1.5, SolvePath::Lu),
        (0.11, SolvePath::Lu),
        (0.05, SolvePath::Damped),
        (0.0, SolvePath::Damped),
    ];
    let cases7 = [
        (1.5, SolvePath::MinNorm),
        (0.11, SolvePath::MinNorm),
        (0.05, SolvePath::Damped),
        (0.0, SolvePath::Damped),
    ];
    for (k, (sigma_min, path)) in cases6.into_iter().enumerate() {
        let j = jacobian::<6>(10 + k as u64, sigma_min);
        let (out, count) = solve_counting(&s6, &j, &xdot);
        let sol = out.expect("finite input");
        assert_eq!(sol.path, path, "6×6, σ_min {sigma_min}");
        assert_eq!(count, 0, "6×6 {path:?} path allocated {count} times");
    }
    for (k, (sigma_min, path)) in cases7.into_iter().enumerate() {
        let j = jacobian::<7>(20 + k as u64, sigma_min);
        let (out, count) = solve_counting(&s7, &j, &xdot);
        let sol = out.expect("finite input");
        assert_eq!(sol.path, path, "6×7, σ_min {sigma_min}");
        assert_eq!(count, 0, "6×7 {path:?} path allocated {count} times");
    }
    // The error paths too.
    let mut bad = jacobian::<7>(30, 1.0);
    bad[(1, 1)] = f64::NAN;
    let (out, count) = solve_counting(&s7, &bad, &xdot);
    assert!(matches!(out, Err(SolveError::NonFiniteJacobian { .. })));
    assert_eq!(count, 0);
}
