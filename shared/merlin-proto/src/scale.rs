//! Encoder scaling: joint angles travel as i32 encoder counts, the unit a
//! servo CPU works in; these helpers convert to and from radians.
//!
//! Count 0 is joint angle θᵢ = 0 of the Merlin DH table (Craig convention,
//! angular offsets included), and counts grow with θᵢ. Any index offset of
//! the physical encoders is the servo CPU's calibration, not the host's.

use crate::crc::crc16;
use reflex_status::MERLIN_JOINTS;
use std::f64::consts::TAU;

/// Default counts per joint revolution. The Merlin service manual is not
/// available, so these are assumed: a 2000-line quadrature encoder (8000
/// counts per motor turn) behind a 100:1 reduction on joints 1–3 and 50:1 on
/// the wrist joints 4–6, giving 7.85 µrad and 15.7 µrad per count.
pub const DEFAULT_COUNTS_PER_REV: [u32; MERLIN_JOINTS] =
    [800_000, 800_000, 800_000, 400_000, 400_000, 400_000];

/// Largest accepted counts per revolution: keeps ±128 turns inside i32.
pub const MAX_COUNTS_PER_REV: u32 = 1 << 24;

/// A scaling the constructor refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("encoder counts per revolution of joint {} is {value}, expected 1..={MAX_COUNTS_PER_REV}", joint + 1)]
pub struct ScaleError {
    /// Joint index 0..=5.
    pub joint: usize,
    /// The refused value.
    pub value: u32,
}

/// An angle that has no encoder count.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("joint {} angle {value} rad is not finite or outside the encoder range", joint + 1)]
pub struct ConversionError {
    /// Joint index 0..=5.
    pub joint: usize,
    /// The angle.
    pub value: f64,
}

/// Counts per revolution of each joint, and the conversions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderScale {
    counts_per_rev: [u32; MERLIN_JOINTS],
}

impl Default for EncoderScale {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl EncoderScale {
    /// [`DEFAULT_COUNTS_PER_REV`].
    pub const DEFAULT: Self = Self {
        counts_per_rev: DEFAULT_COUNTS_PER_REV,
    };

    /// A scaling from counts per joint revolution (each 1..=2²⁴).
    pub fn new(counts_per_rev: [u32; MERLIN_JOINTS]) -> Result<Self, ScaleError> {
        for (joint, &value) in counts_per_rev.iter().enumerate() {
            if value == 0 || value > MAX_COUNTS_PER_REV {
                return Err(ScaleError { joint, value });
            }
        }
        Ok(Self { counts_per_rev })
    }

    /// Counts per joint revolution.
    pub const fn counts_per_rev(&self) -> [u32; MERLIN_JOINTS] {
        self.counts_per_rev
    }

    /// Counts per radian of each joint.
    pub fn counts_per_rad(&self) -> [f64; MERLIN_JOINTS] {
        self.counts_per_rev.map(|c| f64::from(c) / TAU)
    }

    /// Radians per count (the quantisation step) of each joint.
    pub fn resolution_rad(&self) -> [f64; MERLIN_JOINTS] {
        self.counts_per_rev.map(|c| TAU / f64::from(c))
    }

    /// Joint angles (rad) to the nearest encoder counts.
    pub fn to_counts(
        &self,
        q_rad: &[f64; MERLIN_JOINTS],
    ) -> Result<[i32; MERLIN_JOINTS], ConversionError> {
        let mut counts = [0i32; MERLIN_JOINTS];
        for (joint, (out, (&q, &cpr))) in counts
            .iter_mut()
            .zip(q_rad.iter().zip(&self.counts_per_rev))
            .enumerate()
        {
            let c = (q * f64::from(cpr) / TAU).round();
            if !c.is_finite() || c < f64::from(i32::MIN) || c > f64::from(i32::MAX) {
                return Err(ConversionError { joint, value: q });
            }
            // In range and integral: checked just above.
            *out = c as i32;
        }
        Ok(counts)
    }

    /// Encoder counts to joint angles (rad).
    pub fn to_rad(&self, counts: &[i32; MERLIN_JOINTS]) -> [f64; MERLIN_JOINTS] {
        std::array::from_fn(|j| f64::from(counts[j]) * TAU / f64::from(self.counts_per_rev[j]))
    }

    /// Count rates (counts per second) to joint rates (rad/s).
    pub fn rate_to_rad_s(&self, counts_per_s: &[f64; MERLIN_JOINTS]) -> [f64; MERLIN_JOINTS] {
        std::array::from_fn(|j| counts_per_s[j] * TAU / f64::from(self.counts_per_rev[j]))
    }

    /// CRC-16 of the six counts per revolution (u32 LE), carried in every
    /// heartbeat so host and servo detect that they scale differently.
    pub fn fingerprint(&self) -> u16 {
        let mut bytes = [0u8; 4 * MERLIN_JOINTS];
        for (chunk, c) in bytes.chunks_exact_mut(4).zip(&self.counts_per_rev) {
            chunk.copy_from_slice(&c.to_le_bytes());
        }
        crc16(&bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_within_half_a_count() {
        let scale = EncoderScale::DEFAULT;
        let q = [0.1, -std::f64::consts::FRAC_PI_4, 1.5, -3.0, 2.9, 1.0e-6];
        let counts = scale.to_counts(&q).expect("angles in range");
        let back = scale.to_rad(&counts);
        for j in 0..MERLIN_JOINTS {
            assert!((back[j] - q[j]).abs() <= 0.5 * scale.resolution_rad()[j] + 1e-15);
        }
        // 0.1 rad × 800000 / 2π = 12732.395 → 12732
        assert_eq!(counts[0], 12732);
        assert_eq!(
            scale.to_counts(&[0.0; MERLIN_JOINTS]),
            Ok([0; MERLIN_JOINTS])
        );
    }

    #[test]
    fn non_finite_and_huge_angles_are_refused() {
        let scale = EncoderScale::DEFAULT;
        let mut q = [0.0; MERLIN_JOINTS];
        q[3] = f64::NAN;
        assert_eq!(scale.to_counts(&q).unwrap_err().joint, 3);
        q[3] = 1.0e6;
        assert!(scale.to_counts(&q).is_err());
        q[3] = f64::NEG_INFINITY;
        assert!(scale.to_counts(&q).is_err());
    }

    #[test]
    fn bad_scales_are_refused_and_fingerprint_differs() {
        assert_eq!(
            EncoderScale::new([1, 0, 1, 1, 1, 1]),
            Err(ScaleError { joint: 1, value: 0 })
        );
        assert!(EncoderScale::new([MAX_COUNTS_PER_REV + 1; MERLIN_JOINTS]).is_err());
        let other = EncoderScale::new([800_000, 800_000, 800_000, 400_000, 400_000, 400_001])
            .expect("valid scale");
        assert_ne!(other.fingerprint(), EncoderScale::DEFAULT.fingerprint());
    }
}
