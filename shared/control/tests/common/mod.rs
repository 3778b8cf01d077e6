//! Helpers shared by the solver tests and benchmark (each uses a subset).
#![allow(dead_code)]

use nalgebra::{Matrix6, SMatrix, SVector, Vector6};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use reflex_control::{ResolvedRate, ResolvedRateConfig};

pub const LENGTH_SCALE: f64 = 0.5;
pub const COND_THRESHOLD: f64 = 20.0;
pub const MAX_DAMPING: f64 = 0.1;

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

pub fn config<const N: usize>(limit: f64) -> ResolvedRateConfig<N> {
    ResolvedRateConfig {
        length_scale: LENGTH_SCALE,
        cond_threshold: COND_THRESHOLD,
        max_damping: MAX_DAMPING,
        singular_speed_floor: 0.5,
        joint_rate_limits: [limit; N],
    }
}

pub fn solver<const N: usize>(limit: f64) -> ResolvedRate<N> {
    ResolvedRate::new(config::<N>(limit)).expect("test config is valid")
}

pub fn random_matrix<const R: usize, const C: usize>(rng: &mut StdRng) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|_, _| rng.random_range(-1.0..1.0))
}

pub fn random_vector6(rng: &mut StdRng) -> Vector6<f64> {
    Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0))
}

/// A random orthogonal matrix: Gram-Schmidt (twice, for full precision) on
/// the columns of a random matrix.
pub fn random_orthogonal<const D: usize>(rng: &mut StdRng) -> SMatrix<f64, D, D> {
    let mut m = random_matrix::<D, D>(rng);
    for c in 0..D {
        for _ in 0..2 {
            for p in 0..c {
                let proj = m.column(p).dot(&m.column(c));
                let prev = m.column(p).into_owned();
                m.column_mut(c).axpy(-proj, &prev, 1.0);
            }
        }
        let n = m.column(c).norm();
        m.column_mut(c).unscale_mut(n);
    }
    m
}

/// Undoes the solver's row scaling D, so that the *scaled* Jacobian of the
/// result is `js`.
pub fn unscale<const N: usize>(js: &SMatrix<f64, 6, N>) -> SMatrix<f64, 6, N> {
    let mut j = *js;
    for r in 0..3 {
        for c in 0..N {
            j[(r, c)] *= LENGTH_SCALE;
        }
    }
    j
}

/// A Jacobian whose scaled form is U·diag(sigma)·Vᵀ (first 6 columns of V).
pub fn jacobian_with_singular_values<const N: usize>(
    u: &Matrix6<f64>,
    v: &SMatrix<f64, N, N>,
    sigma: &Vector6<f64>,
) -> SMatrix<f64, 6, N> {
    let mut s = SMatrix::<f64, 6, N>::zeros();
    for i in 0..6 {
        s[(i, i)] = sigma[i];
    }
    unscale(&(u * s * v.transpose()))
}

pub fn all_finite<const N: usize>(v: &SVector<f64, N>) -> bool {
    v.iter().all(|x| x.is_finite())
}
