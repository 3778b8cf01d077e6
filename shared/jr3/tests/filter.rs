//! Low-pass filter: DC gain exactly 1, −3 dB at the cutoff, step response,
//! priming, validation.

use nalgebra::Vector6;
use reflex_jr3::{Biquad, ConfigError, FilterConfig, LowPass6};

fn filter(cutoff_hz: f64, sample_rate_hz: f64) -> LowPass6 {
    LowPass6::from_config(
        &FilterConfig {
            cutoff_hz,
            sample_rate_hz,
        },
        "test",
    )
    .unwrap()
}

const CASES: [(f64, f64); 5] = [
    (100.0, 1000.0),
    (30.0, 1000.0),
    (0.5, 1000.0),
    (450.0, 1000.0),
    (250.0, 4000.0),
];

#[test]
fn dc_gain_is_one_and_constants_pass_unchanged() {
    let constant = Vector6::new(37.123, -0.001, 199.99, 1e-6, -9.80665, 3.5e3);
    for (fc, fs) in CASES {
        let mut f = filter(fc, fs);
        let c = f.coefficients();
        let (b, a) = (c.numerator(), c.denominator());
        let (sb, sa): (f64, f64) = (b.iter().sum(), a.iter().sum());
        assert!((sb / sa - 1.0).abs() < 1e-9, "{fc}/{fs}: {sb} / {sa}");
        // Start far away (primed at zero), then hold the constant.
        f.step(&Vector6::zeros());
        // Settling time ~ several 1/fc; give it 40 time constants.
        let n = (40.0 * fs / fc) as usize + 100;
        let mut y = Vector6::zeros();
        for _ in 0..n {
            y = f.step(&constant);
        }
        for i in 0..6 {
            let err = (y[i] - constant[i]).abs();
            assert!(
                err <= 1e-12 * constant[i].abs(),
                "{fc}/{fs} axis {i}: {err:e}"
            );
        }
        // In error form the rest point is exact, not merely close.
        assert_eq!(y, constant, "{fc}/{fs}");
    }
}

#[test]
fn first_sample_primes_the_state_without_transient() {
    let x = Vector6::new(5.0, -3.0, 120.0, 0.4, -0.2, 0.9);
    let mut f = filter(100.0, 1000.0);
    assert!(!f.is_primed());
    for _ in 0..50 {
        let y = f.step(&x);
        assert_eq!(y, x);
    }
    // Reset forgets the state: a new level is taken at once.
    f.reset();
    let x2 = x * -2.0;
    assert_eq!(f.step(&x2), x2);
}

#[test]
fn minus_3_db_at_the_cutoff() {
    for (fc, fs) in CASES {
        let c = *filter(fc, fs).coefficients();
        let g = c.gain_at(fc, fs);
        let target = std::f64::consts::FRAC_1_SQRT_2;
        assert!((g - target).abs() / target < 0.02, "{fc}/{fs}: gain {g}");
        // Monotone Butterworth: passband near 1, stopband falling.
        assert!(c.gain_at(fc / 10.0, fs) > 0.99);
        assert!(c.gain_at(fc.min(fs / 2.0 - fc) * 0.5 + fc, fs) < g);
    }
    // And measured on a sine, not only from the formula: 100 Hz at 1 kHz is
    // 10 samples per period.
    let (fc, fs) = (100.0, 1000.0);
    let mut f = filter(fc, fs);
    let w = 2.0 * std::f64::consts::PI * fc / fs;
    let (mut ss, mut sc) = (0.0, 0.0);
    let settle = 2000;
    let measure = 1000; // whole periods
    for k in 0..settle + measure {
        let x = (w * k as f64).sin();
        let y = f.step(&Vector6::repeat(x))[0];
        if k >= settle {
            ss += y * (w * k as f64).sin();
            sc += y * (w * k as f64).cos();
        }
    }
    let amplitude = 2.0 / measure as f64 * ss.hypot(sc);
    let target = std::f64::consts::FRAC_1_SQRT_2;
    assert!((amplitude - target).abs() / target < 0.02, "{amplitude}");
}

#[test]
fn step_response_settles_with_butterworth_overshoot() {
    let (fc, fs) = (100.0, 1000.0);
    let mut f = filter(fc, fs);
    f.step(&Vector6::zeros());
    let mut peak: f64 = 0.0;
    let mut last_outside = 0;
    for k in 1..=500 {
        let y = f.step(&Vector6::repeat(1.0))[0];
        peak = peak.max(y);
        if (y - 1.0).abs() > 0.01 {
            last_outside = k;
        }
    }
    // A 2nd-order Butterworth overshoots by ~4.3 %.
    assert!(peak > 1.02 && peak < 1.06, "peak {peak}");
    // Settles into ±1 % within a few periods of the cutoff (~20 samples).
    assert!(last_outside < 30, "settled after {last_outside} samples");
}

#[test]
fn validation_names_the_key() {
    let bad = |fc: f64, fs: f64| match Biquad::butterworth_low_pass(
        &FilterConfig {
            cutoff_hz: fc,
            sample_rate_hz: fs,
        },
        "cfg/jr3.toml",
    ) {
        Err(ConfigError { key, file, .. }) => {
            assert_eq!(file, std::path::Path::new("cfg/jr3.toml"));
            key
        }
        other => panic!("{fc}/{fs} accepted: {other:?}"),
    };
    assert_eq!(bad(500.0, 1000.0), "filter.cutoff_hz");
    assert_eq!(bad(600.0, 1000.0), "filter.cutoff_hz");
    assert_eq!(bad(0.0, 1000.0), "filter.cutoff_hz");
    assert_eq!(bad(-5.0, 1000.0), "filter.cutoff_hz");
    assert_eq!(bad(f64::NAN, 1000.0), "filter.cutoff_hz");
    assert_eq!(bad(10.0, 0.0), "filter.sample_rate_hz");
    assert_eq!(bad(10.0, f64::INFINITY), "filter.sample_rate_hz");
    assert!(
        Biquad::butterworth_low_pass(
            &FilterConfig {
                cutoff_hz: 499.0,
                sample_rate_hz: 1000.0
            },
            "x"
        )
        .is_ok()
    );
}
