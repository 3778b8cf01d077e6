//! Resolved-rate solver timings (docs/architecture.md §9: a full slave step incl. LU
//! ≤ 1 µs, with the SVD path ≤ 5 µs, so the solver must be well below).
//!
//! Jacobians are synthetic with chosen scaled singular values, so each bench
//! is pinned to one path (asserted before timing).

use std::hint::black_box;

#[path = "../tests/common/mod.rs"]
mod common;

use common::{random_orthogonal, rng, solver};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix6, SMatrix, Vector6};
use reflex_control::linalg::{symmetric_eigenvalues, to_rows};
use reflex_control::{SolvePath, lu_solve};

/// J whose scaled form has singular values (2, 1.6, 1.3, 1, 0.8, σ_min).
fn jacobian<const N: usize>(seed: u64, sigma_min: f64) -> SMatrix<f64, 6, N> {
    let mut rng = rng(seed);
    let (u, v) = (
        random_orthogonal::<6>(&mut rng),
        random_orthogonal::<N>(&mut rng),
    );
    let sigma = Vector6::new(2.0, 1.6, 1.3, 1.0, 0.8, sigma_min);
    common::jacobian_with_singular_values(&u, &v, &sigma)
}

fn bench_path<const N: usize>(c: &mut Criterion, name: &str, sigma_min: f64, path: SolvePath) {
    // Cond threshold 20, λ_max 0.1, rate limits 1 rad/s (tests/common).
    let solver = solver::<N>(1.0);
    let j = jacobian::<N>(N as u64, sigma_min);
    let xdot = Vector6::new(0.05, -0.02, 0.03, 0.1, -0.2, 0.05);
    let sol = solver.solve(&j, &xdot).expect("finite input");
    assert_eq!(sol.path, path, "{name}: wrong path");
    c.bench_function(name, |b| {
        b.iter(|| solver.solve(black_box(&j), black_box(&xdot)))
    });
}

fn benches(c: &mut Criterion) {
    // Far from singular: the cheap Frobenius certificate decides.
    bench_path::<6>(c, "solve 6x6 LU", 1.5, SolvePath::Lu);
    bench_path::<7>(c, "solve 6x7 min-norm", 1.5, SolvePath::MinNorm);
    // cond ≈ 18 just under the threshold 20: the spectral check runs, then
    // the exact path (the slowest exact case).
    bench_path::<6>(c, "solve 6x6 LU near threshold", 0.11, SolvePath::Lu);
    bench_path::<7>(
        c,
        "solve 6x7 min-norm near threshold",
        0.11,
        SolvePath::MinNorm,
    );
    // Damped (SVD) path.
    bench_path::<6>(c, "solve 6x6 damped", 0.01, SolvePath::Damped);
    bench_path::<7>(c, "solve 6x7 damped", 0.01, SolvePath::Damped);

    // The bare elimination, and nalgebra's own LU as the peer.
    let a: Matrix6<f64> = jacobian::<6>(1, 1.5);
    let b = Vector6::new(0.05, -0.02, 0.03, 0.1, -0.2, 0.05);
    c.bench_function("lu_solve 6x6 (ours)", |bn| {
        bn.iter(|| lu_solve(black_box(&a), black_box(&b)))
    });
    c.bench_function("nalgebra lu().solve 6x6 (peer)", |bn| {
        bn.iter(|| black_box(a).lu().solve(black_box(&b)))
    });
    // The eigenvalues of J_s J_sᵀ that the damped path needs, and nalgebra's.
    let gram: Matrix6<f64> = a * a.transpose();
    let rows = to_rows(&gram);
    c.bench_function("eigenvalues 6x6 (ours)", |bn| {
        bn.iter(|| symmetric_eigenvalues(black_box(&rows)))
    });
    c.bench_function("nalgebra symmetric_eigenvalues 6x6 (peer)", |bn| {
        bn.iter(|| black_box(gram).symmetric_eigenvalues())
    });
}

criterion_group!(solver_benches, benches);
criterion_main!(solver_benches);
