//! Percentiles of one hop's samples (exact, from the sorted values) and the
//! JSON figures of a hop.

use serde::Serialize;

/// Sorted one-way latencies of one hop, ns.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    sorted: Vec<u64>,
}

impl Samples {
    /// The samples of `values` (any order).
    pub fn new(mut values: Vec<u64>) -> Self {
        values.sort_unstable();
        Self { sorted: values }
    }

    /// How many samples.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// The values, ascending.
    pub fn sorted(&self) -> &[u64] {
        &self.sorted
    }

    /// The `q` quantile (0 < q ≤ 1) by nearest rank: the smallest value with
    /// at least `q` of the samples at or below it. `None` without samples.
    pub fn quantile(&self, q: f64) -> Option<u64> {
        let n = self.sorted.len();
        if n == 0 || !(q > 0.0 && q <= 1.0) {
            return None;
        }
        // ceil(q n) - 1, computed in integers where q n is exact (p99.9 of
        // 100 000 is the 99 900th value, not one off by rounding).
        let rank = (q * n as f64 - 1e-9).ceil().max(1.0) as usize;
        self.sorted.get(rank.min(n) - 1).copied()
    }

    /// p50, p99, p99.9 and max against `floor_p50`; `None` without samples.
    pub fn figures(&self, floor_p50: Option<u64>) -> Option<Figures> {
        let p50 = self.quantile(0.50)?;
        let p99 = self.quantile(0.99)?;
        let p999 = self.quantile(0.999)?;
        let max = *self.sorted.last()?;
        Some(Figures {
            p50_ns: p50,
            p99_ns: p99,
            p999_ns: p999,
            max_ns: max,
            ratio_to_floor_p50: ratio(p50, floor_p50),
            samples: self.sorted.len(),
        })
    }
}

/// `value / floor`, or NaN-free `None` when the floor is missing or zero.
pub fn ratio(value: u64, floor: Option<u64>) -> Option<f64> {
    floor.filter(|f| *f > 0).map(|f| value as f64 / f as f64)
}

/// One hop's entry in the JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Figures {
    /// Median one-way latency, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest sample, ns.
    pub max_ns: u64,
    /// `p50_ns` over the shared-memory floor's `p50_ns` (null without a floor).
    pub ratio_to_floor_p50: Option<f64>,
    /// Samples the figures are taken from (after the warm-up).
    pub samples: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_one_to_a_thousand() {
        // Shuffled on purpose: the order given must not matter.
        let values: Vec<u64> = (1..=1000).rev().collect();
        let s = Samples::new(values);
        assert_eq!(s.quantile(0.5), Some(500));
        assert_eq!(s.quantile(0.99), Some(990));
        assert_eq!(s.quantile(0.999), Some(999));
        assert_eq!(s.quantile(1.0), Some(1000));
        assert_eq!(s.quantile(0.0001), Some(1));
        assert_eq!(s.quantile(0.0), None);
        assert_eq!(s.quantile(1.5), None);
    }

    #[test]
    fn p999_of_a_hundred_thousand_is_the_99900th_value() {
        let s = Samples::new((1..=100_000).collect());
        assert_eq!(s.quantile(0.999), Some(99_900));
        assert_eq!(s.quantile(0.99), Some(99_000));
    }

    #[test]
    fn one_outlier_shows_in_max_and_p999_only_when_it_is_that_rare() {
        let mut v = vec![100u64; 999];
        v.push(50_000);
        let f = Samples::new(v).figures(Some(50)).expect("figures");
        assert_eq!(
            (f.p50_ns, f.p99_ns, f.p999_ns, f.max_ns),
            (100, 100, 100, 50_000)
        );
        assert_eq!(f.ratio_to_floor_p50, Some(2.0));
        assert_eq!(f.samples, 1000);
        let mut v = vec![100u64; 998];
        v.extend([50_000, 60_000]);
        let f = Samples::new(v).figures(None).expect("figures");
        assert_eq!((f.p999_ns, f.max_ns), (50_000, 60_000));
        assert_eq!(f.ratio_to_floor_p50, None);
    }

    #[test]
    fn no_samples_no_figures_and_no_ratio_to_a_zero_floor() {
        assert_eq!(Samples::new(Vec::new()).figures(Some(1)), None);
        assert_eq!(ratio(10, Some(0)), None);
        assert_eq!(ratio(10, None), None);
        assert_eq!(ratio(30, Some(20)), Some(1.5));
    }
}
