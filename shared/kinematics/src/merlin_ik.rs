//! Closed-form inverse pose of the Merlin 6500 (paper Table 2).
//!
//! The Merlin is PUMA-like: joints 2 and 3 are parallel, the shoulder offset
//! (d2 on joint 2) is along their axes, and joints 4–6 form a spherical wrist
//! whose centre is the Wrist origin. So the wrist centre fixes θ1..θ3 (Craig
//! ch. 4, adapted), and the remaining rotation fixes θ4..θ6 (Z-Y-Z form).
//!
//! Every length and offset is read from the given [`Chain<6>`]; only its
//! structure (twist angles, zero lengths) is required to be the Merlin's.
//! Solving never allocates: solutions live in a fixed array.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry3, Rotation3, SVector, Vector3};
use thiserror::Error;

use crate::dh::Chain;
use crate::limits::JointLimit;

/// Joint vector of the Merlin (rad).
pub type MerlinJoints = SVector<f64, 6>;

/// Upper bound of the solution count: 2 shoulder × 2 elbow × 2 wrist
/// branches × up to 3 turns each for θ4 and θ6 (±360° limits hold q − 2π, q
/// and q + 2π when q is exactly 0). [`MerlinIk::new`] rejects limits that
/// could produce more.
pub const MAX_SOLUTIONS: usize = 72;
const BRANCHES: usize = 8;
/// Most 2π-equivalents one joint may contribute (MAX_SOLUTIONS / BRANCHES).
const MAX_TURNS: usize = MAX_SOLUTIONS / BRANCHES;

/// Tolerance of the structure check on twist angles (rad) and lengths (m).
const STRUCTURE_TOLERANCE: f64 = 1e-9;
/// Below this |sin θ5| only θ4 ± θ6 is determined. Kept tiny so that fixing
/// θ4 costs at most |sin θ5|·2π ≈ 6e-11 rad of orientation error.
const WRIST_SINGULAR_SIN: f64 = 1e-11;
/// A solution this close outside a limit (rad) is clamped onto it, so that
/// rounding does not reject a configuration that sits exactly on a limit.
const LIMIT_TOLERANCE: f64 = 1e-9;
/// Relative tolerance on the squared-length reachability tests (boundary of
/// the workspace counts as reachable despite rounding).
const REACH_TOLERANCE: f64 = 1e-12;

/// Why a chain cannot be solved in closed form, or a solve got invalid input.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MerlinIkError {
    /// A twist angle or length differs from the Merlin structure.
    #[error(
        "chain is not Merlin-structured: joint {joint} {parameter} is {found}, expected {expected}"
    )]
    NotMerlin {
        /// Joint number, 1-based (the DH row).
        joint: usize,
        /// The DH parameter checked (`alpha_prev`, `a_prev` or `d`).
        parameter: &'static str,
        /// The value the Merlin structure requires, with its unit.
        expected: &'static str,
        /// The value found, with its unit.
        found: String,
    },
    /// A length or offset makes the chain degenerate (non-finite, zero upper arm or forearm).
    #[error("chain is degenerate: {0}")]
    Degenerate(&'static str),
    /// The joint limits admit more than [`MAX_SOLUTIONS`] solutions per pose.
    #[error(
        "joint limits span too many turns: up to {count} solutions per pose, at most {MAX_SOLUTIONS} are supported"
    )]
    TooManyTurns {
        /// Upper bound of the solutions per pose: 8 branches × the 2π-equivalents each
        /// joint's limits can hold.
        count: f64,
    },
    /// The target pose has a NaN or infinite component.
    #[error("target pose has a non-finite component")]
    NonFiniteTarget,
    /// A joint angle of the current configuration is NaN or infinite.
    #[error("current configuration has a non-finite joint angle")]
    NonFiniteCurrent,
}

/// Whether the target can be reached, and if not, why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reachability {
    /// At least one solution lies within the joint limits.
    Reachable,
    /// The pose is in the workspace, but every solution violates a limit.
    OutOfLimits,
    /// The wrist centre is closer to the joint-1 axis than the shoulder
    /// offset |d2 + d3|.
    InsideShoulderOffset,
    /// The shoulder-to-wrist-centre distance is outside what the upper arm
    /// and forearm can span.
    OutsideElbowRange,
}

impl Reachability {
    /// True for the two cases where the pose is geometrically reachable.
    pub fn in_workspace(self) -> bool {
        matches!(self, Self::Reachable | Self::OutOfLimits)
    }
}

/// Shoulder branch. Viewed from above (along +z0), looking from joint 1's
/// axis towards the wrist centre: `Left` when the shoulder offset d2 lies to
/// the left of that reach direction (the zero configuration, d2 > 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shoulder {
    /// Shoulder offset d2 to the left of the reach direction (as at the zero configuration).
    Left,
    /// Shoulder offset d2 to the right of the reach direction.
    Right,
}

/// Elbow branch: `Up` when the elbow lies above the line from the shoulder
/// (frame 2 origin) to the wrist centre, measured along z0. When that line
/// is vertical, `Up` is the elbow farther from joint 1's axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Elbow {
    /// Elbow above the shoulder-to-wrist-centre line (farther from joint 1's axis when it is vertical).
    Up,
    /// Elbow below the shoulder-to-wrist-centre line (nearer joint 1's axis when it is vertical).
    Down,
}

/// Wrist branch: `NoFlip` has sin θ5 ≥ 0 (θ5 the DH angle, offset included);
/// `Flip` is its twin (θ4 + 180°, −θ5, θ6 + 180°).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrist {
    /// sin θ5 ≥ 0 (θ5 the DH angle, offset included).
    NoFlip,
    /// The twin with θ4 + 180°, −θ5, θ6 + 180° (sin θ5 ≤ 0).
    Flip,
}

/// The arm configuration a solution belongs to: one of the 8 combinations of
/// shoulder, elbow and wrist branches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Branch {
    /// Side of the reach direction the shoulder offset d2 lies on.
    pub shoulder: Shoulder,
    /// Whether the elbow is above or below the shoulder-to-wrist-centre line.
    pub elbow: Elbow,
    /// Wrist flip branch (sign of sin θ5).
    pub wrist: Wrist,
}

/// One inverse-pose solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint variables (rad), within the chain's limits.
    pub q: MerlinJoints,
    /// The shoulder/elbow/wrist branch this solution lies on.
    pub branch: Branch,
    /// Euclidean joint-space distance to the current configuration (rad).
    pub distance: f64,
    /// sin θ5 ≈ 0 on this arm branch: only θ4 ± θ6 is determined, θ4 was
    /// kept at the current configuration's value, and there is no flip twin.
    pub wrist_singular: bool,
}

impl IkSolution {
    const EMPTY: Self = Self {
        q: MerlinJoints::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        branch: Branch {
            shoulder: Shoulder::Left,
            elbow: Elbow::Up,
            wrist: Wrist::NoFlip,
        },
        distance: 0.0,
        wrist_singular: false,
    };
}

/// All inverse-pose solutions of one target, nearest to the current
/// configuration first.
#[derive(Clone, Copy, Debug)]
pub struct IkSolutions {
    storage: [IkSolution; MAX_SOLUTIONS],
    len: usize,
    /// Whether the target is reachable, and if not, why.
    pub reachability: Reachability,
    /// Branch solutions (shoulder × elbow × wrist) that had no 2π-equivalent
    /// within the joint limits.
    pub rejected_by_limits: usize,
    /// Some shoulder/elbow branch is wrist-singular (see
    /// [`IkSolution::wrist_singular`]); the other branches need not be.
    pub wrist_singular: bool,
    /// The wrist centre lies on joint 1's axis (possible only when
    /// d2 + d3 = 0): θ1 was kept at the current value, one shoulder branch.
    pub shoulder_singular: bool,
}

impl IkSolutions {
    fn new() -> Self {
        Self {
            storage: [IkSolution::EMPTY; MAX_SOLUTIONS],
            len: 0,
            reachability: Reachability::Reachable,
            rejected_by_limits: 0,
            wrist_singular: false,
            shoulder_singular: false,
        }
    }

    /// The solutions, sorted by ascending distance to the current configuration.
    pub fn solutions(&self) -> &[IkSolution] {
        &self.storage[..self.len]
    }

    /// The solution nearest to the current configuration.
    pub fn nearest(&self) -> Option<&IkSolution> {
        self.solutions().first()
    }

    /// Number of solutions within the joint limits (at most [`MAX_SOLUTIONS`]).
    pub fn len(&self) -> usize {
        self.len
    }

    /// No solution lies within the joint limits.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn push(&mut self, solution: IkSolution) {
        // Cannot overflow: MerlinIk::new bounds the number of 2π-equivalents
        // so that all branches together fit; the guard keeps that a non-panic.
        if self.len < MAX_SOLUTIONS {
            self.storage[self.len] = solution;
            self.len += 1;
        }
    }

    /// Stable insertion sort by distance (n ≤ 72, no allocation).
    fn sort_by_distance(&mut self) {
        let s = &mut self.storage[..self.len];
        for i in 1..s.len() {
            let mut j = i;
            while j > 0 && s[j - 1].distance > s[j].distance {
                s.swap(j - 1, j);
                j -= 1;
            }
        }
    }
}

/// Geometry read from the chain rows (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Geometry {
    d1: f64,
    /// d2 + d3: offset along the parallel axes of joints 2 and 3.
    shoulder_offset: f64,
    a2: f64,
    a3: f64,
    d4: f64,
    /// a3 c3 − d4 s3 = ρ cos(θ3 + φ).
    rho: f64,
    phi: f64,
    /// Squared-length tolerance of the reachability tests.
    reach_tolerance: f64,
}

/// Closed-form inverse pose for a Merlin-structured chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MerlinIk {
    chain: Chain<6>,
    geometry: Geometry,
}

fn wrap_angle(x: f64) -> f64 {
    (x + PI).rem_euclid(TAU) - PI
}

/// Most 2π-equivalents of one joint value that a limit can hold.
fn max_turns(limit: &JointLimit) -> f64 {
    ((limit.max - limit.min + 2.0 * LIMIT_TOLERANCE) / TAU).floor() + 1.0
}

fn check_angle(
    chain: &Chain<6>,
    index: usize,
    expected: f64,
    expected_text: &'static str,
) -> Result<(), MerlinIkError> {
    let found = chain.rows[index].alpha_prev;
    if wrap_angle(found - expected).abs() > STRUCTURE_TOLERANCE {
        return Err(MerlinIkError::NotMerlin {
            joint: index + 1,
            parameter: "alpha_prev",
            expected: expected_text,
            found: format!("{:.6} deg", found.to_degrees()),
        });
    }
    Ok(())
}

fn check_zero(value: f64, joint: usize, parameter: &'static str) -> Result<(), MerlinIkError> {
    if value.abs() > STRUCTURE_TOLERANCE {
        return Err(MerlinIkError::NotMerlin {
            joint,
            parameter,
            expected: "0",
            found: format!("{value} m"),
        });
    }
    Ok(())
}

impl MerlinIk {
    /// Checks the Merlin structure (α = 0, −90°, 0, −90°, +90°, −90°;
    /// a0 = a1 = a4 = a5 = 0; d5 = d6 = 0; a2 ≠ 0; (a3, d4) ≠ 0). d1, d2,
    /// d3, a2, a3, d4 and all offsets are free and read from the rows.
    pub fn new(chain: Chain<6>) -> Result<Self, MerlinIkError> {
        let expected = [
            (0.0, "0 deg"),
            (-FRAC_PI_2, "-90 deg"),
            (0.0, "0 deg"),
            (-FRAC_PI_2, "-90 deg"),
            (FRAC_PI_2, "+90 deg"),
            (-FRAC_PI_2, "-90 deg"),
        ];
        for (index, (angle, text)) in expected.into_iter().enumerate() {
            check_angle(&chain, index, angle, text)?;
        }
        let rows = &chain.rows;
        check_zero(rows[0].a_prev, 1, "a_prev")?;
        check_zero(rows[1].a_prev, 2, "a_prev")?;
        check_zero(rows[4].a_prev, 5, "a_prev")?;
        check_zero(rows[5].a_prev, 6, "a_prev")?;
        check_zero(rows[4].d, 5, "d")?;
        check_zero(rows[5].d, 6, "d")?;

        let a2 = rows[2].a_prev;
        let a3 = rows[3].a_prev;
        let d4 = rows[3].d;
        let values = [rows[0].d, rows[1].d, rows[2].d, a2, a3, d4];
        if values.iter().any(|v| !v.is_finite()) || rows.iter().any(|r| !r.theta_offset.is_finite())
        {
            return Err(MerlinIkError::Degenerate("a DH parameter is not finite"));
        }
        if a2.abs() <= STRUCTURE_TOLERANCE {
            return Err(MerlinIkError::Degenerate(
                "upper arm a2 (joint 3 a_prev) is zero",
            ));
        }
        let rho = a3.hypot(d4);
        if rho <= STRUCTURE_TOLERANCE {
            return Err(MerlinIkError::Degenerate(
                "forearm (joint 4 a_prev and d) has zero length",
            ));
        }
        let count = chain
            .limits
            .iter()
            .map(max_turns)
            .fold(BRANCHES as f64, |acc, turns| acc * turns);
        // NaN limits (NaN count) are rejected too.
        if count.is_nan() || count > MAX_SOLUTIONS as f64 {
            return Err(MerlinIkError::TooManyTurns { count });
        }
        let shoulder_offset = rows[1].d + rows[2].d;
        let scale = a2.abs() + rho + shoulder_offset.abs() + rows[0].d.abs();
        Ok(Self {
            chain,
            geometry: Geometry {
                d1: rows[0].d,
                shoulder_offset,
                a2,
                a3,
                d4,
                rho,
                phi: d4.atan2(a3),
                reach_tolerance: REACH_TOLERANCE * scale * scale,
            },
        })
    }

    /// The chain the solver was built from (DH rows and joint limits).
    pub fn chain(&self) -> &Chain<6> {
        &self.chain
    }

    /// All solutions q with FK(q) = `target` (⁰_6 T, SI), within limits,
    /// nearest to `current` first. Errors only on non-finite input;
    /// unreachable targets are reported in [`IkSolutions::reachability`].
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        current: &MerlinJoints,
    ) -> Result<IkSolutions, MerlinIkError> {
        let p = target.translation.vector;
        if !p
            .iter()
            .chain(target.rotation.coords.iter())
            .all(|v| v.is_finite())
        {
            return Err(MerlinIkError::NonFiniteTarget);
        }
        if !current.iter().all(|v| v.is_finite()) {
            return Err(MerlinIkError::NonFiniteCurrent);
        }
        let g = &self.geometry;
        let rows = &self.chain.rows;
        let mut out = IkSolutions::new();

        // Wrist centre = Wrist origin (a4 = a5 = d5 = d6 = 0). In frame 1 it
        // sits at (r, D, z'): (px, py) = Rz(θ1)·(r, D).
        let planar_sq = p.x * p.x + p.y * p.y;
        let offset = g.shoulder_offset;
        let r_sq = planar_sq - offset * offset;
        if r_sq < -g.reach_tolerance {
            out.reachability = Reachability::InsideShoulderOffset;
            return Ok(out);
        }
        let r_abs = r_sq.max(0.0).sqrt();
        let z = p.z - g.d1;
        // r² + z'² = a2² + a3² + d4² + 2·a2·(a3 c3 − d4 s3).
        let k = (r_abs * r_abs + z * z - g.a2 * g.a2 - g.a3 * g.a3 - g.d4 * g.d4) / (2.0 * g.a2);
        let elbow_disc = g.rho * g.rho - k * k;
        if elbow_disc < -g.reach_tolerance {
            out.reachability = Reachability::OutsideElbowRange;
            return Ok(out);
        }
        let elbow_root = elbow_disc.max(0.0).sqrt();

        out.shoulder_singular = planar_sq <= g.reach_tolerance;
        let shoulder_signs: &[f64] = if out.shoulder_singular {
            &[1.0]
        } else {
            &[1.0, -1.0]
        };
        let target_rotation = target.rotation.to_rotation_matrix();
        let mut candidates = 0usize;

        for &shoulder_sign in shoulder_signs {
            let r = shoulder_sign * r_abs;
            let theta1 = if out.shoulder_singular {
                current[0] + rows[0].theta_offset
            } else {
                p.y.atan2(p.x) - offset.atan2(r)
            };
            let shoulder = if (shoulder_sign > 0.0) == (offset >= 0.0) {
                Shoulder::Left
            } else {
                Shoulder::Right
            };
            let q1 = theta1 - rows[0].theta_offset;
            let t01 = rows[0].transform(q1);

            // Both elbow branches first, so the up/down labels come as a pair.
            let mut elbows = [(0.0, 0.0, 0.0); 2];
            for (slot, elbow_sign) in elbows.iter_mut().zip([1.0, -1.0]) {
                let theta3 = (elbow_sign * elbow_root).atan2(k) - g.phi;
                let (s3, c3) = theta3.sin_cos();
                let x = g.a2 + g.a3 * c3 - g.d4 * s3;
                let y = g.a3 * s3 + g.d4 * c3;
                // (r, −z') = Rz(θ2)·(X, Y) in the plane of joints 2 and 3.
                let theta2 = (-z).atan2(r) - y.atan2(x);
                let q2 = theta2 - rows[1].theta_offset;
                let q3 = theta3 - rows[2].theta_offset;
                let height = self.elbow_height(&t01, q2, q3, &p, theta1);
                *slot = (q2, q3, height);
            }
            let first_up = elbows[0].2 >= elbows[1].2;

            for (index, &(q2, q3, _)) in elbows.iter().enumerate() {
                let elbow = if (index == 0) == first_up {
                    Elbow::Up
                } else {
                    Elbow::Down
                };
                let t03 = t01 * rows[1].transform(q2) * rows[2].transform(q3);
                // Strip the fixed twist of row 4: Rx(α3)ᵀ·³R₆ = Rz(θ4)·Ry(−θ5)·Rz(θ6).
                let m = (Rotation3::from_axis_angle(&Vector3::x_axis(), rows[3].alpha_prev)
                    .inverse()
                    * t03.rotation.to_rotation_matrix().inverse()
                    * target_rotation)
                    .into_inner();
                let s5_abs = m[(0, 2)].hypot(m[(1, 2)]);
                let singular = s5_abs < WRIST_SINGULAR_SIN;
                out.wrist_singular |= singular;
                let wrist_signs: &[f64] = if singular { &[1.0] } else { &[1.0, -1.0] };
                for &wrist_sign in wrist_signs {
                    let s5 = wrist_sign * s5_abs;
                    let theta5 = s5.atan2(m[(2, 2)]);
                    let theta4 = if singular {
                        current[3] + rows[3].theta_offset
                    } else {
                        // M02 = −c4 s5, M12 = −s4 s5.
                        (-m[(1, 2)] * wrist_sign).atan2(-m[(0, 2)] * wrist_sign)
                    };
                    let q4 = theta4 - rows[3].theta_offset;
                    let q5 = theta5 - rows[4].theta_offset;
                    // θ6 from the residual rotation, so that any error in θ4
                    // (ill-conditioned near the singularity) is absorbed.
                    let t05 = t03 * rows[3].transform(q4) * rows[4].transform(q5);
                    let n = (Rotation3::from_axis_angle(&Vector3::x_axis(), rows[5].alpha_prev)
                        .inverse()
                        * t05.rotation.to_rotation_matrix().inverse()
                        * target_rotation)
                        .into_inner();
                    let theta6 = n[(1, 0)].atan2(n[(0, 0)]);
                    let q6 = theta6 - rows[5].theta_offset;
                    let wrist = if wrist_sign > 0.0 {
                        Wrist::NoFlip
                    } else {
                        Wrist::Flip
                    };
                    candidates += 1;
                    let q = MerlinJoints::new(q1, q2, q3, q4, q5, q6);
                    let branch = Branch {
                        shoulder,
                        elbow,
                        wrist,
                    };
                    if !self.push_equivalents(&mut out, &q, branch, singular, current) {
                        out.rejected_by_limits += 1;
                    }
                }
            }
        }
        if out.is_empty() && candidates > 0 {
            out.reachability = Reachability::OutOfLimits;
        }
        out.sort_by_distance();
        Ok(out)
    }

    /// Signed height of the elbow (frame 3 origin) above the shoulder →
    /// wrist-centre line, along z0 (see [`Elbow`]).
    fn elbow_height(
        &self,
        t01: &Isometry3<f64>,
        q2: f64,
        q3: f64,
        wrist_centre: &Vector3<f64>,
        theta1: f64,
    ) -> f64 {
        let t02 = t01 * self.chain.rows[1].transform(q2);
        let t03 = t02 * self.chain.rows[2].transform(q3);
        let shoulder = t02.translation.vector;
        let elbow = t03.translation.vector - shoulder;
        let line = wrist_centre - shoulder;
        let line_sq = line.norm_squared();
        let up = if line_sq > 0.0 {
            Vector3::z() - line * (line.z / line_sq)
        } else {
            Vector3::z()
        };
        if up.norm_squared() > 1e-18 {
            elbow.dot(&up)
        } else {
            // Vertical shoulder → wrist line: fall back to the radial direction.
            let (s1, c1) = theta1.sin_cos();
            elbow.dot(&Vector3::new(c1, s1, 0.0))
        }
    }

    /// Adds every 2π-equivalent of `q` that lies within the limits; false
    /// when some joint has none.
    fn push_equivalents(
        &self,
        out: &mut IkSolutions,
        q: &MerlinJoints,
        branch: Branch,
        wrist_singular: bool,
        current: &MerlinJoints,
    ) -> bool {
        let mut turns = [[0.0; MAX_TURNS]; 6];
        let mut counts = [0usize; 6];
        for joint in 0..6 {
            counts[joint] = in_limit_equivalents(
                wrap_angle(q[joint]),
                &self.chain.limits[joint],
                &mut turns[joint],
            );
            if counts[joint] == 0 {
                return false;
            }
        }
        // Mixed-radix enumeration of the per-joint choices.
        let mut digits = [0usize; 6];
        loop {
            let mut candidate = MerlinJoints::zeros();
            for joint in 0..6 {
                candidate[joint] = turns[joint][digits[joint]];
            }
            out.push(IkSolution {
                q: candidate,
                branch,
                distance: (candidate - current).norm(),
                wrist_singular,
            });
            let mut joint = 0;
            loop {
                if joint == 6 {
                    return true;
                }
                digits[joint] += 1;
                if digits[joint] < counts[joint] {
                    break;
                }
                digits[joint] = 0;
                joint += 1;
            }
        }
    }
}

/// Writes q + 2πk for every k that lies within `limit` (clamping values
/// within [`LIMIT_TOLERANCE`] outside onto it); returns how many.
fn in_limit_equivalents(q: f64, limit: &JointLimit, out: &mut [f64; MAX_TURNS]) -> usize {
    let k_min = ((limit.min - LIMIT_TOLERANCE - q) / TAU).ceil();
    let k_max = ((limit.max + LIMIT_TOLERANCE - q) / TAU).floor();
    let mut count = 0;
    let mut k = k_min;
    while k <= k_max && count < MAX_TURNS {
        out[count] = limit.clamp(q + k * TAU);
        count += 1;
        k += 1.0;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equivalents_cover_the_limit_range() {
        let limit = JointLimit::from_pair(-TAU, TAU);
        let mut out = [0.0; MAX_TURNS];
        assert_eq!(in_limit_equivalents(0.0, &limit, &mut out), 3);
        assert_eq!(in_limit_equivalents(1.0, &limit, &mut out), 2);
        assert!((out[0] - (1.0 - TAU)).abs() < 1e-15 && (out[1] - 1.0).abs() < 1e-15);
        let narrow = JointLimit::from_pair(-230f64.to_radians(), 56f64.to_radians());
        // 170° is outside, its equivalent −190° inside.
        assert_eq!(
            in_limit_equivalents(170f64.to_radians(), &narrow, &mut out),
            1
        );
        assert!((out[0].to_degrees() + 190.0).abs() < 1e-9);
        assert_eq!(
            in_limit_equivalents(100f64.to_radians(), &narrow, &mut out),
            0
        );
    }

    #[test]
    fn wrap_angle_stays_in_half_open_interval() {
        for x in [-10.0, -PI, -1.0, 0.0, 1.0, PI, 10.0] {
            let w = wrap_angle(x);
            assert!((-PI..PI).contains(&w), "{x} -> {w}");
            assert!(((x - w) / TAU - ((x - w) / TAU).round()).abs() < 1e-12);
        }
    }
}
