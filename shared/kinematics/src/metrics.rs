//! Conditioning of a Jacobian and joint-limit checks.

use nalgebra::{SMatrix, SVector, Vector6};

use crate::dh::Chain;

/// Singular values of a 6×N Jacobian (N = 6 or 7) by fixed-size SVD.
pub trait SingularValues6 {
    /// The six singular values (unordered).
    fn singular_values6(&self) -> Vector6<f64>;
}

impl SingularValues6 for SMatrix<f64, 6, 6> {
    fn singular_values6(&self) -> Vector6<f64> {
        self.singular_values()
    }
}

impl SingularValues6 for SMatrix<f64, 6, 7> {
    fn singular_values6(&self) -> Vector6<f64> {
        self.singular_values()
    }
}

/// σmax / σmin of a 6×N Jacobian; `f64::INFINITY` when σmin = 0 (or the
/// matrix holds non-finite numbers).
///
/// Linear rows carry length units, so the value depends on the length unit;
/// callers compare against thresholds stated for SI Jacobians.
pub fn condition_number<const N: usize>(j: &SMatrix<f64, 6, N>) -> f64
where
    SMatrix<f64, 6, N>: SingularValues6,
{
    if !j.iter().all(|x| x.is_finite()) {
        return f64::INFINITY;
    }
    let s = j.singular_values6();
    let (max, min) = (s.max(), s.min());
    if min <= 0.0 { f64::INFINITY } else { max / min }
}

/// Yoshikawa's manipulability sqrt(det(J Jᵀ)) = the product of the singular
/// values of J; 0 at a singularity.
pub fn manipulability<const N: usize>(j: &SMatrix<f64, 6, N>) -> f64
where
    SMatrix<f64, 6, N>: SingularValues6,
{
    j.singular_values6().iter().map(|s| s.abs()).product()
}

impl<const N: usize> Chain<N> {
    /// For each joint: true when its variable is outside its limit (or NaN).
    pub fn limit_violations(&self, q: &SVector<f64, N>) -> [bool; N] {
        std::array::from_fn(|i| !self.limits[i].contains(q[i]))
    }

    /// Indices (0-based) of the joints outside their limits, as a bit mask
    /// (bit i set = joint i violated).
    pub fn violated_mask(&self, q: &SVector<f64, N>) -> u32 {
        self.limit_violations(q)
            .iter()
            .enumerate()
            .filter(|(_, v)| **v)
            .fold(0, |m, (i, _)| m | (1 << i))
    }

    /// Signed distance of each joint variable to its nearer limit:
    /// positive inside (room left), negative outside (overshoot), NaN for NaN.
    pub fn distance_to_limits(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|i, _| {
            let l = &self.limits[i];
            (q[i] - l.min).min(l.max - q[i])
        })
    }

    /// The joint nearest to (or furthest beyond) a limit and its signed
    /// distance, as in [`Chain::distance_to_limits`].
    pub fn closest_limit(&self, q: &SVector<f64, N>) -> (usize, f64) {
        let d = self.distance_to_limits(q);
        let mut best = (0, d[0]);
        for (i, &di) in d.iter().enumerate().skip(1) {
            if di < best.1 || di.is_nan() {
                best = (i, di);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dh::DhRow;
    use crate::limits::JointLimit;
    use nalgebra::{Matrix6, SMatrix};

    #[test]
    fn condition_and_manipulability_of_a_diagonal() {
        let j = Matrix6::from_diagonal(&Vector6::new(1.0, 2.0, 3.0, 4.0, 5.0, 0.5));
        assert!((condition_number(&j) - 10.0).abs() < 1e-12);
        assert!((manipulability(&j) - 60.0).abs() < 1e-10);
        let mut s = j;
        s[(5, 5)] = 0.0;
        assert_eq!(condition_number(&s), f64::INFINITY);
        assert_eq!(manipulability(&s), 0.0);
        s[(0, 0)] = f64::NAN;
        assert_eq!(condition_number(&s), f64::INFINITY);
    }

    #[test]
    fn manipulability_equals_sqrt_det_jjt_for_6x7() {
        // sin of a quadratic index: full rank (sin of a linear one is rank 2).
        let j = SMatrix::<f64, 6, 7>::from_fn(|r, c| (((r * 7 + c) as f64).powi(2) * 0.37).sin());
        let want = (j * j.transpose()).determinant().sqrt();
        assert!((manipulability(&j) - want).abs() < 1e-10 * want.max(1.0));
        assert!(condition_number(&j).is_finite());
    }

    #[test]
    fn limit_checks() {
        let row = DhRow {
            alpha_prev: 0.0,
            a_prev: 0.0,
            d: 0.0,
            theta_offset: 0.0,
        };
        let chain = Chain::new(
            [row; 3],
            [
                JointLimit::from_pair(-1.0, 1.0),
                JointLimit::from_pair(0.0, 2.0),
                JointLimit::from_pair(-3.0, -1.0),
            ],
        );
        let q = SVector::<f64, 3>::new(0.5, 2.5, -1.1);
        assert_eq!(chain.limit_violations(&q), [false, true, false]);
        assert_eq!(chain.violated_mask(&q), 0b010);
        let d = chain.distance_to_limits(&q);
        assert!((d - SVector::<f64, 3>::new(0.5, -0.5, 0.1)).amax() < 1e-12);
        let (i, di) = chain.closest_limit(&q);
        assert_eq!(i, 1);
        assert!((di + 0.5).abs() < 1e-12);
        let nan = SVector::<f64, 3>::new(f64::NAN, 1.0, -2.0);
        assert_eq!(chain.limit_violations(&nan), [true, false, false]);
        assert_eq!(chain.closest_limit(&nan).0, 0);
    }
}
