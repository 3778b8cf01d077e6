//! sin and cos of one angle with a single shared range reduction.
//!
//! `f64::sin_cos` calls libm's sin and cos separately, each reducing the
//! argument again; the joint-angle trigonometry is most of the cost of FK,
//! so the chain evaluation uses this fused version. Kernels are the fdlibm
//! minimax polynomials on [−π/4, π/4] (≤ 1 ulp there); the argument is
//! reduced by n·π/2 with a two-part (Cody–Waite) π/2, which is exact to
//! ~1e-20 absolute for the |x| < 1e5 accepted here. Anything else (large,
//! infinite or NaN arguments) goes to `f64::sin_cos`.

// The constants are fdlibm's, digit for digit, so they can be checked against it.
#![allow(clippy::excessive_precision)]

const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// π/2 split: the first 33 bits, so that n·PIO2_HI is exact for |n| < 2^20.
const PIO2_HI: f64 = 1.570_796_326_734_125_614_17e+00;
const PIO2_LO: f64 = 6.077_100_506_506_192_249_32e-11;
const LIMIT: f64 = 1e5;

const S1: f64 = -1.666_666_666_666_663_243_48e-01;
const S2: f64 = 8.333_333_333_322_489_461_24e-03;
const S3: f64 = -1.984_126_982_985_794_931_34e-04;
const S4: f64 = 2.755_731_370_707_006_767_89e-06;
const S5: f64 = -2.505_076_025_340_686_341_95e-08;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

const C1: f64 = 4.166_666_666_666_660_190_37e-02;
const C2: f64 = -1.388_888_888_887_410_957_49e-03;
const C3: f64 = 2.480_158_728_947_672_941_78e-05;
const C4: f64 = -2.755_731_435_139_066_330_35e-07;
const C5: f64 = 2.087_572_321_298_174_827_90e-09;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// sin(x + y) for |x| ≤ π/4, y the tail of the reduced argument.
#[inline(always)]
fn kernel_sin(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    x - ((z * (0.5 * y - v * r) - y) - v * S1)
}

/// cos(x + y) for |x| ≤ π/4.
#[inline(always)]
fn kernel_cos(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_minus = 1.0 - hz;
    one_minus + (((1.0 - one_minus) - hz) + (z * r - x * y))
}

/// (sin x, cos x), agreeing with `f64::sin_cos` to within an ulp or two.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= LIMIT {
        return x.sin_cos();
    }
    let n = (x * FRAC_2_PI).round();
    let hi = x - n * PIO2_HI;
    let lo_part = n * PIO2_LO;
    let r = hi - lo_part;
    let tail = (hi - r) - lo_part;
    let s = kernel_sin(r, tail);
    let c = kernel_cos(r, tail);
    // n fits in i64: |n| < LIMIT·2/π.
    match (n as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_std_over_the_joint_range_and_beyond() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = -40.0 + 80.0 * i as f64 / n as f64;
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
        assert!(worst <= 3e-16, "worst difference {worst:e}");
    }

    #[test]
    fn exact_points_and_fallbacks() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let (s, c) = sin_cos(std::f64::consts::FRAC_PI_2);
        assert!((s - 1.0).abs() < 1e-16 && c.abs() < 1e-16);
        let (s, c) = sin_cos(-std::f64::consts::PI);
        assert!(s.abs() < 1e-15 && (c + 1.0).abs() < 1e-16);
        assert_eq!(sin_cos(1e6), 1e6f64.sin_cos());
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        let (s, _) = sin_cos(f64::INFINITY);
        assert!(s.is_nan());
        // Tiny arguments keep full relative precision.
        let (s, c) = sin_cos(1e-300);
        assert_eq!((s, c), (1e-300, 1.0));
    }
}
