//! Resolved-rate control (Whitney 1969; paper Fig. 7): joint rates Θ̇ that
//! produce a commanded Cartesian rate Ẋ = J Θ̇, robust through singularities.
//!
//! # Scaling
//! J mixes units: its linear rows are m/rad, its angular rows rad/rad, so its
//! singular values and condition number change with the length unit. Every
//! quantity here is computed on the scaled Jacobian J_s = D J and Ẋ_s = D Ẋ,
//! D = diag(1/L, 1/L, 1/L, 1, 1, 1), L = [`ResolvedRateConfig::length_scale`]:
//! a tool speed of L m/s weighs like 1 rad/s. The exact solutions (J⁻¹Ẋ and
//! the minimum-norm Jᵀ(J Jᵀ)⁻¹Ẋ) do not depend on D; the condition number,
//! the damping and the damped residual do, and are meaningful only with it.
//! D is block-scalar, so the condition number is invariant to the frame k the
//! Jacobian is expressed in.
//!
//! # Paths
//! With w = 1/cond₂(J_s) and w₀ = 1/`cond_threshold`:
//! * w ≥ w₀: exact. 6 joints: Gaussian elimination with partial pivoting on
//!   J_s ([`SolvePath::Lu`], the paper's choice). More joints: minimum-norm
//!   Θ̇ = J_sᵀ (J_s J_sᵀ)⁻¹ Ẋ_s by Cholesky ([`SolvePath::MinNorm`]).
//! * w < w₀: damped least squares ([`SolvePath::Damped`]),
//!   Θ̇ = Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ Ẋ_s with λ² = λ_max² (1 − w/w₀)². λ rises
//!   from zero at the threshold with zero slope, and at λ = 0 the sum is the
//!   exact solution, so the output is continuous (C¹ in w) across the switch.
//!   With σᵢ vᵢ = J_sᵀ uᵢ the sum equals J_sᵀ (J_s J_sᵀ + λ² I)⁻¹ Ẋ_s, which
//!   is how it is computed: one Cholesky, no singular vectors. The singular
//!   values (for w) are the square roots of the eigenvalues of the 6×6
//!   J_s J_sᵀ (Householder tridiagonalization + implicit QL).
//!
//! # Cost
//! The eigenvalues are the expensive part, and they are needed only
//! near the threshold. Each cycle first forms A = J_s J_sᵀ and its Cholesky
//! factor and computes the Frobenius condition number
//! cond_F = √(tr A · tr A⁻¹), which bounds cond₂ ≤ cond_F ≤ 6 cond₂. When
//! cond_F ≤ threshold the exact path is certainly right (λ would be 0) and the
//! eigenvalues are skipped; otherwise they are computed and decide.

use nalgebra::{SMatrix, SVector, Vector6};

use crate::config::{ResolvedRateConfig, SolverConfigError};
use crate::linalg::{Cholesky6, Mat6, gram, lu_solve_rows, symmetric_eigenvalues};

/// Which computation produced [`RateSolution::qdot`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolvePath {
    /// Square J: Gaussian elimination with partial pivoting.
    Lu,
    /// Redundant J (N > 6): exact minimum-norm solution.
    MinNorm,
    /// The damped SVD sum with λ ≥ 0 (λ = 0 only in the rare case where
    /// the condition number is below the threshold yet the exact
    /// factorization rejected the matrix; the result is then the
    /// pseudo-inverse solution).
    Damped,
}

/// Result of one [`ResolvedRate::solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateSolution<const N: usize> {
    /// Joint rates before speed scaling (rad/s).
    pub qdot: SVector<f64, N>,
    /// Speed scale s ∈ (0, 1] for the caller to apply (command s·Θ̇): the
    /// largest s keeping every joint within its rate limit, further capped by
    /// the singularity slow-down.
    pub scale: f64,
    /// The largest s with |s·Θ̇ᵢ| ≤ limitᵢ for all i, alone.
    pub rate_limit_scale: f64,
    /// The singularity slow-down alone: 1 for w ≥ w₀, falling smoothly to
    /// `singular_speed_floor` at w = 0.
    pub singular_scale: f64,
    /// Condition number of the scaled Jacobian (see the module docs). Exact
    /// 2-norm value when [`Self::cond_is_upper_bound`] is false; otherwise
    /// the Frobenius bound cond_F (≤ 6× the 2-norm value), which was already
    /// below the threshold. `f64::INFINITY` at an exact singularity.
    pub cond: f64,
    /// True when `cond` is the Frobenius bound cond_F (eigenvalues skipped),
    /// false when it is the exact 2-norm condition number.
    pub cond_is_upper_bound: bool,
    /// Damping λ used (0 on the exact paths).
    pub damping: f64,
    /// Which computation produced `qdot`.
    pub path: SolvePath,
}

impl<const N: usize> RateSolution<N> {
    /// The joint rates to command: `scale · qdot`.
    pub fn scaled_qdot(&self) -> SVector<f64, N> {
        self.qdot * self.scale
    }
}

/// Why a solve produced no rates. Never carries heap data.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// An entry of the Jacobian was NaN or infinite.
    #[error("Jacobian entry ({row}, {col}) is not finite: {value}")]
    NonFiniteJacobian {
        /// Row of the entry, 0-based (0–2 linear vx vy vz, 3–5 angular ωx ωy ωz).
        row: usize,
        /// Column of the entry: the joint index, 0-based.
        col: usize,
        /// The non-finite value.
        value: f64,
    },
    /// A component of the commanded Cartesian rate Ẋ was NaN or infinite.
    #[error("commanded Cartesian rate component {index} is not finite: {value}")]
    NonFiniteRate {
        /// Component of Ẋ, 0-based (0–2 linear, m/s; 3–5 angular, rad/s).
        index: usize,
        /// The non-finite value.
        value: f64,
    },
    /// Inputs were finite but J_s J_sᵀ or the joint rates overflowed f64.
    #[error("solution overflowed (inputs finite but too large for f64)")]
    Overflow,
    /// The QL iteration for the eigenvalues of J_s J_sᵀ did not converge.
    #[error("symmetric eigen-decomposition of J Jᵀ did not converge")]
    NoConvergence,
    /// J_s J_sᵀ + λ²I had no Cholesky factor (not numerically positive definite).
    #[error("J Jᵀ + λ²I was not numerically positive definite")]
    Factorization,
}

/// The resolved-rate solver for an arm with `N` ≥ 6 joints (6 for the
/// Merlin, 7 for the FreFlex). Stateless per call; `solve` never allocates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResolvedRate<const N: usize> {
    config: ResolvedRateConfig<N>,
    inv_length: f64,
}

impl<const N: usize> ResolvedRate<N> {
    /// Validates `config`; the error names the offending field.
    pub fn new(config: ResolvedRateConfig<N>) -> Result<Self, SolverConfigError> {
        const {
            assert!(
                N >= 6,
                "a 6-dof Cartesian rate needs at least 6 joints to be solved exactly"
            )
        };
        config.validate()?;
        Ok(Self {
            config,
            inv_length: 1.0 / config.length_scale,
        })
    }

    /// The validated settings this solver was built with.
    pub fn config(&self) -> &ResolvedRateConfig<N> {
        &self.config
    }

    /// D·x: a Cartesian rate in the scaled units the solver works in.
    pub fn scale_task(&self, x: &Vector6<f64>) -> Vector6<f64> {
        let mut s = *x;
        for r in 0..3 {
            s[r] *= self.inv_length;
        }
        s
    }

    /// ‖D·x‖: the task-space norm the damped path never amplifies
    /// (‖D J Θ̇‖ ≤ ‖D Ẋ‖).
    pub fn task_norm(&self, x: &Vector6<f64>) -> f64 {
        self.scale_task(x).norm()
    }

    /// D·J.
    pub fn scale_jacobian(&self, j: &SMatrix<f64, 6, N>) -> SMatrix<f64, 6, N> {
        let mut s = *j;
        for r in 0..3 {
            for c in 0..N {
                s[(r, c)] *= self.inv_length;
            }
        }
        s
    }

    /// λ as a function of the inverse condition number w: 0 for w ≥ w₀,
    /// λ_max (1 − w/w₀) below (so λ² = λ_max² (1 − w/w₀)²).
    pub fn damping_at(&self, inv_cond: f64) -> f64 {
        let deficit = 1.0 - inv_cond * self.config.cond_threshold;
        if deficit > 0.0 {
            self.config.max_damping * deficit.min(1.0)
        } else {
            0.0
        }
    }

    /// Singularity slow-down as a function of w: 1 for w ≥ w₀, else
    /// 1 − (1 − floor)(1 − w/w₀)², continuous with zero slope at w₀.
    pub fn singular_scale_at(&self, inv_cond: f64) -> f64 {
        let deficit = (1.0 - inv_cond * self.config.cond_threshold).clamp(0.0, 1.0);
        1.0 - (1.0 - self.config.singular_speed_floor) * deficit * deficit
    }

    /// Joint rates for the Cartesian rate `xdot` of the frame whose Jacobian
    /// is `j` (rows vx vy vz ωx ωy ωz, SI units, both in the same frame k).
    /// Called every control cycle: no heap, no I/O.
    pub fn solve(
        &self,
        j: &SMatrix<f64, 6, N>,
        xdot: &Vector6<f64>,
    ) -> Result<RateSolution<N>, SolveError> {
        for c in 0..N {
            for r in 0..6 {
                let value = j[(r, c)];
                if !value.is_finite() {
                    return Err(SolveError::NonFiniteJacobian {
                        row: r,
                        col: c,
                        value,
                    });
                }
            }
        }
        for (index, &value) in xdot.iter().enumerate() {
            if !value.is_finite() {
                return Err(SolveError::NonFiniteRate { index, value });
            }
        }

        // Row-major scaled copies: the kernels below run on plain arrays.
        let mut js = [[0.0f64; N]; 6];
        let mut xs = [0.0f64; 6];
        for r in 0..6 {
            let row_scale = if r < 3 { self.inv_length } else { 1.0 };
            for c in 0..N {
                js[r][c] = j[(r, c)] * row_scale;
            }
            xs[r] = xdot[r] * row_scale;
        }
        let a = gram(&js);
        if !a.iter().flatten().all(|v| v.is_finite()) {
            return Err(SolveError::Overflow);
        }

        // Cheap certificate: cond₂ ≤ cond_F ≤ threshold means λ = 0.
        let chol = Cholesky6::new(&a);
        if let Some(ch) = chol.as_ref() {
            let trace: f64 = (0..6).map(|i| a[i][i]).sum();
            let cond_f = (trace * ch.trace_of_inverse()).sqrt();
            if cond_f <= self.config.cond_threshold
                && let Some((qdot, path)) = exact(&js, &xs, chol.as_ref())
            {
                return self.finish(qdot, cond_f, true, 0.0, path, 1.0);
            }
        }

        let eigenvalues = symmetric_eigenvalues(&a).ok_or(SolveError::NoConvergence)?;
        let (mut e_min, mut e_max) = (f64::INFINITY, 0.0f64);
        for &e in &eigenvalues {
            e_min = e_min.min(e);
            e_max = e_max.max(e);
        }
        // Rounding can leave the eigenvalue of an exact singularity slightly
        // negative; J_s J_sᵀ is positive semi-definite.
        let (s_min, s_max) = (e_min.max(0.0).sqrt(), e_max.sqrt());
        let inv_cond = if s_max > 0.0 { s_min / s_max } else { 0.0 };
        let cond = if s_min > 0.0 {
            s_max / s_min
        } else {
            f64::INFINITY
        };

        let damping = self.damping_at(inv_cond);
        if damping == 0.0
            && let Some((qdot, path)) = exact(&js, &xs, chol.as_ref())
        {
            return self.finish(qdot, cond, false, 0.0, path, 1.0);
        }

        // Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ Ẋ_s = J_sᵀ (J_s J_sᵀ + λ² I)⁻¹ Ẋ_s (with
        // σᵢ vᵢ = J_sᵀ uᵢ): one Cholesky instead of the singular vectors.
        let mut damped = a;
        let lambda_sq = damping * damping;
        for (i, row) in damped.iter_mut().enumerate() {
            row[i] += lambda_sq;
        }
        // Positive definite: λ > 0 here, or λ = 0 with w ≥ w₀ > 0 (all
        // σᵢ > 0) where only a failed exact factorization leads.
        let y = Cholesky6::new(&damped)
            .ok_or(SolveError::Factorization)?
            .solve(&xs);
        self.finish(
            transpose_mul(&js, &y),
            cond,
            false,
            damping,
            SolvePath::Damped,
            self.singular_scale_at(inv_cond),
        )
    }

    fn finish(
        &self,
        qdot: SVector<f64, N>,
        cond: f64,
        cond_is_upper_bound: bool,
        damping: f64,
        path: SolvePath,
        singular_scale: f64,
    ) -> Result<RateSolution<N>, SolveError> {
        let mut rate_limit_scale = 1.0f64;
        for (&rate, &limit) in qdot.iter().zip(self.config.joint_rate_limits.iter()) {
            if !rate.is_finite() {
                return Err(SolveError::Overflow);
            }
            let magnitude = rate.abs();
            if magnitude > limit {
                rate_limit_scale = rate_limit_scale.min(limit / magnitude);
            }
        }
        Ok(RateSolution {
            qdot,
            scale: rate_limit_scale.min(singular_scale),
            rate_limit_scale,
            singular_scale,
            cond,
            cond_is_upper_bound,
            damping,
            path,
        })
    }
}

/// J_sᵀ·y.
fn transpose_mul<const N: usize>(js: &[[f64; N]; 6], y: &[f64; 6]) -> SVector<f64, N> {
    let mut out = SVector::<f64, N>::zeros();
    for (row, &yr) in js.iter().zip(y) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v * yr;
        }
    }
    out
}

/// The exact solution, or `None` if elimination hit a singular pivot or,
/// for N > 6, J_s J_sᵀ had no Cholesky factor.
fn exact<const N: usize>(
    js: &[[f64; N]; 6],
    xs: &[f64; 6],
    chol: Option<&Cholesky6>,
) -> Option<(SVector<f64, N>, SolvePath)> {
    if N == 6 {
        let mut square: Mat6 = [[0.0; 6]; 6];
        for (dst, src) in square.iter_mut().zip(js) {
            // N == 6: the rows have exactly 6 entries.
            dst.copy_from_slice(&src[..6]);
        }
        let x6 = lu_solve_rows(&square, xs).ok()?;
        Some((SVector::<f64, N>::from_fn(|r, _| x6[r]), SolvePath::Lu))
    } else {
        Some((transpose_mul(js, &chol?.solve(xs)), SolvePath::MinNorm))
    }
}
