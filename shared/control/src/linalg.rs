//! Small dense kernels for the 6-row resolved-rate problem, on plain row-major
//! arrays: no heap, fully unrollable fixed loops (nalgebra's generic small
//! decompositions measured 3–10× slower here), and failures reported
//! precisely (nalgebra's `lu().solve()` only says `None`, and only for an
//! exactly zero pivot).

// Factorizations read as textbook index arithmetic; iterator rewrites of the
// triangular loops would hide the algorithm.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix6, Vector6};

/// Row-major 6×6.
pub type Mat6 = [[f64; 6]; 6];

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

/// x = A⁻¹·b by Gaussian elimination with partial pivoting, the right-hand
/// side eliminated alongside (one system per factorization is all the
/// solver needs, so no factors are kept).
///
/// A pivot of magnitude ≤ 6·ε·max|a_ij| is reported as singular: below it
/// the quotient is dominated by rounding error of the elimination, so any
/// "solution" would be garbage.
pub fn lu_solve_rows(a: &Mat6, b: &[f64; 6]) -> Result<[f64; 6], SingularPivot> {
    let mut u = *a;
    let mut x = *b;
    let mut amax = 0.0f64;
    for row in a {
        for &v in row {
            amax = amax.max(v.abs());
        }
    }
    let tolerance = 6.0 * f64::EPSILON * amax;
    let mut inv_pivot = [0.0; 6];
    for k in 0..6 {
        // Loops run over all 6 rows/columns with the triangle masked by a
        // condition: fixed trip counts let the compiler unroll them (~25%
        // faster than k+1..6 ranges, measured).
        let mut best = k;
        let mut magnitude = u[k][k].abs();
        for r in 0..6 {
            let m = u[r][k].abs();
            if r > k && m > magnitude {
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
        u.swap(best, k);
        x.swap(best, k);
        let inv = 1.0 / u[k][k];
        inv_pivot[k] = inv;
        let pivot_row = u[k];
        let pivot_x = x[k];
        for r in 0..6 {
            if r > k {
                let factor = u[r][k] * inv;
                for c in 0..6 {
                    u[r][c] -= factor * pivot_row[c];
                }
                x[r] -= factor * pivot_x;
            }
        }
    }
    for r in (0..6).rev() {
        let mut s = x[r];
        for c in 0..6 {
            if c > r {
                s -= u[r][c] * x[c];
            }
        }
        x[r] = s * inv_pivot[r];
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        // A non-finite entry that the pivot search skipped (NaN compares
        // false) ends up here rather than in the caller's hands.
        Err(SingularPivot {
            column: 5,
            magnitude: f64::NAN,
            tolerance,
        })
    }
}

/// x = A⁻¹·b for square A, by LU with partial pivoting.
pub fn lu_solve(a: &Matrix6<f64>, b: &Vector6<f64>) -> Result<Vector6<f64>, SingularPivot> {
    lu_solve_rows(&to_rows(a), &(*b).into()).map(Vector6::from)
}

/// Cholesky factor L of a symmetric positive-definite 6×6 matrix, A = L·Lᵀ.
#[derive(Clone, Copy, Debug)]
pub struct Cholesky6 {
    l: Mat6,
    inv_diag: [f64; 6],
}

impl Cholesky6 {
    /// Factors `a` (only its lower triangle is read). `None` when a diagonal
    /// term of the factorization is not strictly positive (A is not
    /// numerically positive definite) or not finite.
    pub fn new(a: &Mat6) -> Option<Self> {
        let mut l = [[0.0; 6]; 6];
        let mut inv_diag = [0.0; 6];
        for c in 0..6 {
            let mut d = a[c][c];
            for k in 0..c {
                d -= l[c][k] * l[c][k];
            }
            if d.is_nan() || d <= 0.0 || d.is_infinite() {
                return None;
            }
            let lcc = d.sqrt();
            l[c][c] = lcc;
            let inv = 1.0 / lcc;
            inv_diag[c] = inv;
            for r in c + 1..6 {
                let mut s = a[r][c];
                for k in 0..c {
                    s -= l[r][k] * l[c][k];
                }
                l[r][c] = s * inv;
            }
        }
        Some(Self { l, inv_diag })
    }

    /// Solves A·x = b.
    pub fn solve(&self, b: &[f64; 6]) -> [f64; 6] {
        let mut y = *b;
        for r in 0..6 {
            let mut s = y[r];
            for c in 0..r {
                s -= self.l[r][c] * y[c];
            }
            y[r] = s * self.inv_diag[r];
        }
        for r in (0..6).rev() {
            let mut s = y[r];
            for c in r + 1..6 {
                s -= self.l[c][r] * y[c];
            }
            y[r] = s * self.inv_diag[r];
        }
        y
    }

    /// trace(A⁻¹) = ‖L⁻¹‖_F², from the columns of L⁻¹ by forward substitution.
    pub fn trace_of_inverse(&self) -> f64 {
        let mut sum = 0.0;
        for j in 0..6 {
            // Column j of L⁻¹: zero above row j.
            let mut col = [0.0f64; 6];
            col[j] = self.inv_diag[j];
            sum += col[j] * col[j];
            for r in j + 1..6 {
                let mut s = 0.0;
                for c in j..r {
                    s -= self.l[r][c] * col[c];
                }
                col[r] = s * self.inv_diag[r];
                sum += col[r] * col[r];
            }
        }
        sum
    }
}

/// A·Aᵀ for a 6×N row-major matrix, both triangles filled.
pub fn gram<const N: usize>(rows: &[[f64; N]; 6]) -> Mat6 {
    let mut g = [[0.0; 6]; 6];
    for r in 0..6 {
        for c in 0..=r {
            let mut s = 0.0;
            for k in 0..N {
                s += rows[r][k] * rows[c][k];
            }
            g[r][c] = s;
            g[c][r] = s;
        }
    }
    g
}

/// Eigenvalues of a symmetric 6×6 (unordered), by Householder reduction to
/// tridiagonal form and the implicit-shift QL iteration (Numerical Recipes'
/// `tred2`/`tqli`, values only). `None` if an eigenvalue needs more than 30
/// iterations (does not happen for finite input; it bounds the loop).
pub fn symmetric_eigenvalues(m: &Mat6) -> Option<[f64; 6]> {
    const N: usize = 6;
    // Work on m / max|m_ij| so that squares neither overflow nor underflow.
    let mut amax = 0.0f64;
    for row in m {
        for &v in row {
            amax = amax.max(v.abs());
        }
    }
    if amax == 0.0 {
        return Some([0.0; 6]);
    }
    if !amax.is_finite() {
        return None;
    }
    let inv = 1.0 / amax;
    let mut a = [[0.0; 6]; 6];
    for r in 0..N {
        for c in 0..N {
            a[r][c] = m[r][c] * inv;
        }
    }

    let mut d = [0.0f64; N];
    let mut e = [0.0f64; N];
    // Householder: row i is reflected onto its subdiagonal entry.
    for i in (1..N).rev() {
        let l = i - 1;
        if l > 0 {
            let mut scale = 0.0;
            for k in 0..=l {
                scale += a[i][k].abs();
            }
            if scale == 0.0 {
                e[i] = a[i][l];
            } else {
                let mut h = 0.0;
                for k in 0..=l {
                    a[i][k] /= scale;
                    h += a[i][k] * a[i][k];
                }
                let f = a[i][l];
                let g = if f >= 0.0 { -h.sqrt() } else { h.sqrt() };
                e[i] = scale * g;
                h -= f * g;
                a[i][l] = f - g;
                let mut f = 0.0;
                for j in 0..=l {
                    let mut g = 0.0;
                    for k in 0..=j {
                        g += a[j][k] * a[i][k];
                    }
                    for k in j + 1..=l {
                        g += a[k][j] * a[i][k];
                    }
                    e[j] = g / h;
                    f += e[j] * a[i][j];
                }
                let hh = f / (h + h);
                for j in 0..=l {
                    let f = a[i][j];
                    let g = e[j] - hh * f;
                    e[j] = g;
                    for k in 0..=j {
                        a[j][k] -= f * e[k] + g * a[i][k];
                    }
                }
            }
        } else {
            e[i] = a[i][l];
        }
    }
    for i in 0..N {
        d[i] = a[i][i];
    }

    // QL with implicit Wilkinson-like shifts on (d, e); e[i] couples i, i+1.
    for i in 1..N {
        e[i - 1] = e[i];
    }
    e[N - 1] = 0.0;
    for l in 0..N {
        let mut iterations = 0;
        loop {
            let mut m = l;
            while m < N - 1 {
                let dd = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= f64::EPSILON * dd {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iterations += 1;
            if iterations > 30 {
                return None;
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            // Plain √(x² + y²) rather than libm's slow `hypot`: on the scaled
            // matrix |g| ≤ ~1/ε, so the squares stay far from overflow.
            let mut r = (g * g + 1.0).sqrt();
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0f64, 1.0f64, 0.0f64);
            let mut underflow = false;
            for i in (l..m).rev() {
                let f = s * e[i];
                let b = c * e[i];
                r = (f * f + g * g).sqrt();
                e[i + 1] = r;
                if r == 0.0 {
                    // Deflate and restart this eigenvalue.
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    underflow = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
            }
            if underflow {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    for v in &mut d {
        *v *= amax;
    }
    Some(d)
}

/// Row-major copy of a nalgebra 6×6.
pub fn to_rows(a: &Matrix6<f64>) -> Mat6 {
    let mut rows = [[0.0; 6]; 6];
    for r in 0..6 {
        for c in 0..6 {
            rows[r][c] = a[(r, c)];
        }
    }
    rows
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

    fn test_spd() -> Matrix6<f64> {
        let b = Matrix6::from_fn(|r, c| {
            ((r * 7 + c * 3) % 5) as f64 - 2.0 + if r == c { 3.0 } else { 0.0 }
        });
        b * b.transpose()
    }

    #[test]
    fn cholesky_matches_lu_and_inverse_trace() {
        let a = test_spd();
        let chol = Cholesky6::new(&to_rows(&a)).expect("B Bᵀ of an invertible B is SPD");
        let rhs = Vector6::new(1.0, -2.0, 3.0, 0.5, 0.25, -1.0);
        let x_chol = Vector6::from(chol.solve(&rhs.into()));
        let x_lu = lu_solve(&a, &rhs).expect("invertible");
        assert!((x_chol - x_lu).amax() < 1e-10 * x_lu.amax());
        let inv = a.try_inverse().expect("invertible");
        assert!((chol.trace_of_inverse() - inv.trace()).abs() < 1e-10 * inv.trace());
        assert!(Cholesky6::new(&[[0.0; 6]; 6]).is_none());
    }

    #[test]
    fn eigenvalues_match_nalgebra() {
        // Deterministic pseudo-random symmetric matrices, some rank-deficient
        // (B with a zero column gives B Bᵀ of rank 5), some indefinite.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for k in 0..500 {
            let mut b = Matrix6::from_fn(|_, _| next());
            if k % 3 == 0 {
                b.column_mut(k % 6).fill(0.0);
            }
            let a = if k % 4 == 1 {
                b + b.transpose()
            } else {
                b * b.transpose()
            };
            let mut ours = symmetric_eigenvalues(&to_rows(&a)).expect("converges");
            let mut theirs: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
            ours.sort_by(f64::total_cmp);
            theirs.sort_by(f64::total_cmp);
            let scale = a.amax();
            for (x, y) in ours.iter().zip(&theirs) {
                assert!(
                    (x - y).abs() <= 1e-13 * scale,
                    "case {k}: {ours:?} vs {theirs:?}"
                );
            }
        }
        assert_eq!(symmetric_eigenvalues(&[[0.0; 6]; 6]), Some([0.0; 6]));
        let diag = symmetric_eigenvalues(&to_rows(&Matrix6::from_diagonal(&Vector6::new(
            3.0, 1.0, 4.0, 1.0, 5.0, 9.0,
        ))))
        .expect("diagonal");
        let mut sorted = diag;
        sorted.sort_by(f64::total_cmp);
        assert_eq!(sorted, [1.0, 1.0, 3.0, 4.0, 5.0, 9.0]);
    }
}
