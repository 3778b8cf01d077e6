//! Small dense factorizations on fixed-size nalgebra matrices, written out so
//! that they never allocate and report failure precisely (nalgebra's
//! `lu().solve()` only says `None`, and only for an exactly zero pivot).

// Factorizations read as textbook index arithmetic; iterator rewrites of the
// triangular loops would hide the algorithm.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix6, SMatrix, Vector6};

/// Gaussian elimination met a pivot too small to divide by.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error(
    "singular matrix: best pivot of column {column} is {magnitude:e}, \
     at or below the tolerance {tolerance:e}"
)]
pub struct SingularPivot {
    /// Column (0-based) whose elimination found no usable pivot.
    pub column: usize,
    /// Largest |entry| available as pivot in that column.
    pub magnitude: f64,
    /// Pivot tolerance used: 6·ε·max|a_ij|.
    pub tolerance: f64,
}

/// LU factors with row permutation, P·A = L·U, L unit lower triangular
/// stored below the diagonal of `lu`, U on and above it.
#[derive(Clone, Copy, Debug)]
pub struct Lu6 {
    lu: Matrix6<f64>,
    perm: [usize; 6],
}

impl Lu6 {
    /// Factors `a` by Gaussian elimination with partial pivoting.
    ///
    /// A pivot of magnitude ≤ 6·ε·max|a_ij| is reported as singular: below it
    /// the quotient is dominated by rounding error of the elimination, so any
    /// "solution" would be garbage.
    pub fn new(a: &Matrix6<f64>) -> Result<Self, SingularPivot> {
        let mut lu = *a;
        let mut perm = [0, 1, 2, 3, 4, 5];
        let tolerance = 6.0 * f64::EPSILON * a.amax();
        for k in 0..6 {
            let mut best = k;
            let mut magnitude = lu[(k, k)].abs();
            for r in k + 1..6 {
                let m = lu[(r, k)].abs();
                if m > magnitude {
                    best = r;
                    magnitude = m;
                }
            }
            if magnitude.is_nan() || magnitude <= tolerance {
                return Err(SingularPivot {
                    column: k,
                    magnitude,
                    tolerance,
                });
            }
            if best != k {
                lu.swap_rows(best, k);
                perm.swap(best, k);
            }
            let inv_pivot = 1.0 / lu[(k, k)];
            for r in k + 1..6 {
                let factor = lu[(r, k)] * inv_pivot;
                lu[(r, k)] = factor;
                for c in k + 1..6 {
                    lu[(r, c)] -= factor * lu[(k, c)];
                }
            }
        }
        Ok(Self { lu, perm })
    }

    /// Solves A·x = b with the stored factors.
    pub fn solve(&self, b: &Vector6<f64>) -> Vector6<f64> {
        let mut x = Vector6::from_fn(|r, _| b[self.perm[r]]);
        for r in 1..6 {
            let mut s = x[r];
            for c in 0..r {
                s -= self.lu[(r, c)] * x[c];
            }
            x[r] = s;
        }
        for r in (0..6).rev() {
            let mut s = x[r];
            for c in r + 1..6 {
                s -= self.lu[(r, c)] * x[c];
            }
            x[r] = s / self.lu[(r, r)];
        }
        x
    }
}

/// x = A⁻¹·b for square A, by LU with partial pivoting.
pub fn lu_solve(a: &Matrix6<f64>, b: &Vector6<f64>) -> Result<Vector6<f64>, SingularPivot> {
    Lu6::new(a).map(|lu| lu.solve(b))
}

/// Cholesky factor L of a symmetric positive-definite 6×6 matrix, A = L·Lᵀ.
#[derive(Clone, Copy, Debug)]
pub struct Cholesky6 {
    l: Matrix6<f64>,
}

impl Cholesky6 {
    /// Factors `a` (only its lower triangle is read). `None` when a diagonal
    /// term of the factorization is not strictly positive (A is not
    /// numerically positive definite) or not finite.
    pub fn new(a: &Matrix6<f64>) -> Option<Self> {
        let mut l = Matrix6::<f64>::zeros();
        for c in 0..6 {
            let mut d = a[(c, c)];
            for k in 0..c {
                d -= l[(c, k)] * l[(c, k)];
            }
            if d.is_nan() || d <= 0.0 || d.is_infinite() {
                return None;
            }
            let lcc = d.sqrt();
            l[(c, c)] = lcc;
            let inv = 1.0 / lcc;
            for r in c + 1..6 {
                let mut s = a[(r, c)];
                for k in 0..c {
                    s -= l[(r, k)] * l[(c, k)];
                }
                l[(r, c)] = s * inv;
            }
        }
        Some(Self { l })
    }

    /// Solves A·x = b.
    pub fn solve(&self, b: &Vector6<f64>) -> Vector6<f64> {
        let mut y = *b;
        for r in 0..6 {
            let mut s = y[r];
            for c in 0..r {
                s -= self.l[(r, c)] * y[c];
            }
            y[r] = s / self.l[(r, r)];
        }
        for r in (0..6).rev() {
            let mut s = y[r];
            for c in r + 1..6 {
                s -= self.l[(c, r)] * y[c];
            }
            y[r] = s / self.l[(r, r)];
        }
        y
    }

    /// trace(A⁻¹) = ‖L⁻¹‖_F², from the columns of L⁻¹ by forward substitution.
    pub fn trace_of_inverse(&self) -> f64 {
        let mut sum = 0.0;
        for j in 0..6 {
            // Column j of L⁻¹: zero above row j.
            let mut col = [0.0f64; 6];
            for r in j..6 {
                let mut s = if r == j { 1.0 } else { 0.0 };
                for c in j..r {
                    s -= self.l[(r, c)] * col[c];
                }
                col[r] = s / self.l[(r, r)];
                sum += col[r] * col[r];
            }
        }
        sum
    }
}

/// A·Aᵀ for a 6×N matrix, filling both triangles.
pub fn gram<const N: usize>(a: &SMatrix<f64, 6, N>) -> Matrix6<f64> {
    let mut g = Matrix6::<f64>::zeros();
    for r in 0..6 {
        for c in 0..=r {
            let mut s = 0.0;
            for k in 0..N {
                s += a[(r, k)] * a[(c, k)];
            }
            g[(r, c)] = s;
            g[(c, r)] = s;
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lu_reports_the_singular_column() {
        // Column 3 is twice column 1: row operations keep that relation, so
        // once column 1 is eliminated nothing usable is left in column 3.
        let mut a = Matrix6::<f64>::identity() + Matrix6::from_fn(|r, c| 0.1 * (r + 2 * c) as f64);
        let col1 = a.column(1).into_owned();
        a.set_column(3, &(col1 * 2.0));
        let err = lu_solve(&a, &Vector6::repeat(1.0)).unwrap_err();
        assert_eq!(err.column, 3);
        assert!(err.magnitude <= err.tolerance);
        assert!(lu_solve(&Matrix6::zeros(), &Vector6::repeat(1.0)).is_err());
    }

    #[test]
    fn lu_rejects_nan() {
        let mut a = Matrix6::<f64>::identity();
        a[(2, 2)] = f64::NAN;
        assert!(lu_solve(&a, &Vector6::repeat(1.0)).is_err());
    }

    #[test]
    fn cholesky_matches_lu_and_inverse_trace() {
        let b = Matrix6::from_fn(|r, c| {
            ((r * 7 + c * 3) % 5) as f64 - 2.0 + if r == c { 3.0 } else { 0.0 }
        });
        let a = b * b.transpose();
        let chol = Cholesky6::new(&a).expect("B Bᵀ of an invertible B is positive definite");
        let rhs = Vector6::new(1.0, -2.0, 3.0, 0.5, 0.25, -1.0);
        let x_chol = chol.solve(&rhs);
        let x_lu = lu_solve(&a, &rhs).expect("invertible");
        assert!((x_chol - x_lu).amax() < 1e-10 * x_lu.amax());
        let inv = a.try_inverse().expect("invertible");
        assert!((chol.trace_of_inverse() - inv.trace()).abs() < 1e-10 * inv.trace());
        assert!(Cholesky6::new(&Matrix6::zeros()).is_none());
    }
}
