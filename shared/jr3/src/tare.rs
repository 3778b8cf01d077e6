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
    /// Tares completed (or restored) since construction.
    completions: u64,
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
            completions: 0,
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
            self.completions += 1;
            return true;
        }
        false
    }

    /// Puts `bias` in force as if a tare had just completed, and stops any
    /// collection in progress: for a reader restarted during a run, which
    /// must not tare again under the load its predecessor was measuring.
    pub fn restore(&mut self, bias: Vector6<f64>) {
        self.bias = bias;
        self.tared = true;
        self.collecting = false;
        self.mean = Vector6::zeros();
        self.have = 0;
        self.completions += 1;
    }

    /// Tares completed or restored so far (a change means a new bias).
    pub fn completions(&self) -> u64 {
        self.completions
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restored_bias_is_in_force_and_ends_a_collection() {
        let mut tare = Tare::new(4);
        tare.start();
        assert!(!tare.feed(&Vector6::repeat(1.0)));
        let bias = Vector6::new(1.5, -2.0, 3.25, 0.1, -0.2, 0.3);
        tare.restore(bias);
        assert!(tare.is_tared() && !tare.is_collecting());
        assert_eq!(tare.completions(), 1);
        assert_eq!(tare.remove(&bias), Vector6::zeros());
        // The collection it ended does not complete later.
        for _ in 0..8 {
            assert!(!tare.feed(&Vector6::zeros()));
        }
        assert_eq!(*tare.bias(), bias);
    }
}
