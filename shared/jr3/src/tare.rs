//! Bias (tare): the mean of N samples taken while the sensor is unloaded,
//! at start-up and on command; subtracted from every later sample.
//!
//! A running mean (m_k = m_{k−1} + (x_k − m_{k−1}) / k) rather than sum / N:
//! a constant input gives its exact value back, and the mean stays well
//! conditioned for large N.

use nalgebra::Vector6;

/// Tare state: the bias in force, and a collection in progress if any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tare {
    samples: usize,
    bias: Vector6<f64>,
    tared: bool,
    collecting: bool,
    mean: Vector6<f64>,
    have: usize,
}

impl Tare {
    /// A tare that averages `samples` samples (at least 1), not yet tared.
    pub fn new(samples: usize) -> Self {
        Self {
            samples: samples.max(1),
            bias: Vector6::zeros(),
            tared: false,
            collecting: false,
            mean: Vector6::zeros(),
            have: 0,
        }
    }

    /// Starts (or restarts) collecting; the previous bias stays applied
    /// until the new one is complete.
    pub fn start(&mut self) {
        self.collecting = true;
        self.mean = Vector6::zeros();
        self.have = 0;
    }

    /// Offers one unloaded sample; returns `true` when this sample completed
    /// the tare (the new bias is in force from now on). Ignored unless
    /// collecting.
    pub fn feed(&mut self, sample: &Vector6<f64>) -> bool {
        if !self.collecting {
            return false;
        }
        self.have += 1;
        // have ≤ samples ≤ usize::MAX; the f64 conversion is exact below 2^53.
        self.mean += (sample - self.mean) / self.have as f64;
        if self.have >= self.samples {
            self.bias = self.mean;
            self.tared = true;
            self.collecting = false;
            return true;
        }
        false
    }

    /// Drops the bias and any collection in progress (untared).
    pub fn reset(&mut self) {
        *self = Self::new(self.samples);
    }

    /// Subtracts the bias in force.
    pub fn remove(&self, sample: &Vector6<f64>) -> Vector6<f64> {
        sample - self.bias
    }

    /// The bias in force: mean payload-compensated sensor load in S, N and N·m
    /// (zero until the first tare completes).
    pub fn bias(&self) -> &Vector6<f64> {
        &self.bias
    }

    /// A tare has completed since construction or the last reset.
    pub fn is_tared(&self) -> bool {
        self.tared
    }

    /// A tare is in progress (started and not yet complete).
    pub fn is_collecting(&self) -> bool {
        self.collecting
    }

    /// Samples averaged per tare.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Samples collected so far in the tare in progress.
    pub fn collected(&self) -> usize {
        self.have
    }
}
