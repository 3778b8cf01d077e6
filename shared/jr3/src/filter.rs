//! Second-order Butterworth low-pass per axis, DC gain exactly 1.
//!
//! Bilinear transform with the cutoff prewarped (K = tan(π f_c / f_s)), so
//! the digital filter is −3 dB exactly at f_c:
//!
//! ```text
//! H(z) = (s/4)(1 + 2z⁻¹ + z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²),
//! s = 1 + a1 + a2 = 4K² / (1 + √2K + K²),  c1 = −a1 − 1 = (1 − √2K − 3K²) / (1 + √2K + K²)
//! ```
//!
//! The numerator sums to s, the denominator to s: DC gain 1 by construction,
//! not by rounding. The recursion is evaluated in error form: the state is
//! the last two inputs and the last two *tracking errors* e = y − x,
//!
//! ```text
//! e = (x₁ − x) + e₁ + c1·((x₁ − x₂) + e₁ − e₂) + s·((x − x₂)/4 + (x₁ − x₂)/2 − e₂),  y = x + e
//! ```
//!
//! (algebraically the same difference equation). A constant input makes
//! every input difference exactly 0, so e decays to 0 with the full relative
//! precision of small numbers and y becomes x exactly — no rounding deadband
//! even at cutoffs far below the sample rate, where a direct form would
//! amplify rounding by 1/s (≈ 10⁵ at 0.5 Hz / 1 kHz).
//!
//! The first sample primes the state (x₁ = x₂ = x, e = 0): no start-up
//! transient.

use nalgebra::Vector6;

use reflex_config::ConfigError;

use crate::config::FilterConfig;

/// The Butterworth biquad, by its two parameters (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    s: f64,
    c1: f64,
}

impl Biquad {
    /// The Butterworth low-pass of `config` (validated: 0 < f_c < f_s/2).
    pub fn butterworth_low_pass(config: &FilterConfig, origin: &str) -> Result<Self, ConfigError> {
        config.validate(origin)?;
        let k = (std::f64::consts::PI * config.cutoff_hz / config.sample_rate_hz).tan();
        let r2k = std::f64::consts::SQRT_2 * k;
        let norm = 1.0 / (1.0 + r2k + k * k);
        Ok(Self {
            // Computed directly, not as 1 + a1 + a2, to avoid cancellation.
            s: 4.0 * k * k * norm,
            c1: (1.0 - r2k - 3.0 * k * k) * norm,
        })
    }

    /// Numerator [b0, b1, b2] of H(z).
    pub fn numerator(&self) -> [f64; 3] {
        [self.s / 4.0, self.s / 2.0, self.s / 4.0]
    }

    /// Denominator [1, a1, a2] of H(z).
    pub fn denominator(&self) -> [f64; 3] {
        [1.0, -1.0 - self.c1, self.c1 + self.s]
    }

    /// |H(e^{jω})| at `freq_hz` for sample rate `sample_rate_hz`.
    pub fn gain_at(&self, freq_hz: f64, sample_rate_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * freq_hz / sample_rate_hz;
        let [b0, b1, b2] = self.numerator();
        let [_, a1, a2] = self.denominator();
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let num = (b0 + b1 * c1 + b2 * c2, b1 * s1 + b2 * s2);
        let den = (1.0 + a1 * c1 + a2 * c2, a1 * s1 + a2 * s2);
        num.0.hypot(num.1) / den.0.hypot(den.1)
    }
}

/// Six independent low-pass filters (one per wrench axis), same coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowPass6 {
    coeffs: Biquad,
    x1: Vector6<f64>,
    x2: Vector6<f64>,
    e1: Vector6<f64>,
    e2: Vector6<f64>,
    primed: bool,
}

impl LowPass6 {
    /// Six unprimed filters with coefficients `coeffs`; the first sample primes them.
    pub fn new(coeffs: Biquad) -> Self {
        Self {
            coeffs,
            x1: Vector6::zeros(),
            x2: Vector6::zeros(),
            e1: Vector6::zeros(),
            e2: Vector6::zeros(),
            primed: false,
        }
    }

    /// Butterworth low-pass from a config (see [`Biquad::butterworth_low_pass`]).
    pub fn from_config(config: &FilterConfig, origin: &str) -> Result<Self, ConfigError> {
        Biquad::butterworth_low_pass(config, origin).map(Self::new)
    }

    /// The biquad shared by all six axes.
    pub fn coefficients(&self) -> &Biquad {
        &self.coeffs
    }

    /// Whether a sample has been seen since construction or [`Self::reset`].
    pub fn is_primed(&self) -> bool {
        self.primed
    }

    /// Forgets the state; the next sample primes it again.
    pub fn reset(&mut self) {
        *self = Self::new(self.coeffs);
    }

    /// Sets the state to the rest point of a constant input `x` (the output
    /// is then exactly `x` until the input changes).
    pub fn prime(&mut self, x: &Vector6<f64>) {
        self.x1 = *x;
        self.x2 = *x;
        self.e1 = Vector6::zeros();
        self.e2 = Vector6::zeros();
        self.primed = true;
    }

    /// One sample on every axis.
    pub fn step(&mut self, x: &Vector6<f64>) -> Vector6<f64> {
        if !self.primed {
            self.prime(x);
        }
        let Biquad { s, c1 } = self.coeffs;
        let d12 = self.x1 - self.x2;
        let e = (self.x1 - x)
            + self.e1
            + (d12 + self.e1 - self.e2) * c1
            + ((x - self.x2) * 0.25 + d12 * 0.5 - self.e2) * s;
        self.x2 = self.x1;
        self.x1 = *x;
        self.e2 = self.e1;
        self.e1 = e;
        x + e
    }
}
