//! The latency histogram PNG: one series per hop, log-scale time axis, the
//! p50 / p99 / p99.9 of each marked on its curve.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use super::stats::{Figures, Samples};
use crate::plotting::{FONT, color, err};

/// The PNG's size, pixels.
pub const WIDTH: u32 = 1400;
/// The PNG's size, pixels.
pub const HEIGHT: u32 = 850;

/// Histogram bins per decade of time.
const BINS_PER_DECADE: f64 = 20.0;
/// Lowest share drawn, %: the log axis needs a floor; rarer bins fall below it.
const MIN_SHARE: f64 = 1e-3;

/// One series of the plot.
pub struct Series<'a> {
    /// Its key (`floor_shm`, …).
    pub name: &'a str,
    /// Its samples.
    pub samples: &'a Samples,
    /// Its figures.
    pub figures: Figures,
}

/// `ns` for an axis or legend: `850 ns`, `1.2 µs`, `3.4 ms`.
pub fn fmt_ns(ns: f64) -> String {
    if ns < 1e3 {
        format!("{ns:.0} ns")
    } else if ns < 1e6 {
        trim(ns / 1e3, "µs")
    } else {
        trim(ns / 1e6, "ms")
    }
}

/// An axis label: `100 ns`, `1 µs`, `10 ms` (no trailing zeros).
fn fmt_axis(ns: f64) -> String {
    let (v, unit) = if ns < 1e3 {
        (ns, "ns")
    } else if ns < 1e6 {
        (ns / 1e3, "µs")
    } else {
        (ns / 1e6, "ms")
    };
    let text = format!("{v:.2}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    format!("{text} {unit}")
}

fn trim(v: f64, unit: &str) -> String {
    if v >= 100.0 {
        format!("{v:.0} {unit}")
    } else if v >= 10.0 {
        format!("{v:.1} {unit}")
    } else {
        format!("{v:.2} {unit}")
    }
}

/// Log-spaced bins from `lo` covering `hi`: (bin's geometric centre, share
/// of the samples in it, %) for the non-empty bins.
pub fn histogram(samples: &Samples, lo: f64) -> Vec<(f64, f64)> {
    let n = samples.len();
    if n == 0 {
        return Vec::new();
    }
    let mut counts: Vec<u64> = Vec::new();
    for &v in samples.sorted() {
        let i = bin_of(v as f64, lo);
        if counts.len() <= i {
            counts.resize(i + 1, 0);
        }
        counts[i] += 1;
    }
    counts
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .map(|(i, c)| (centre(i, lo), *c as f64 * 100.0 / n as f64))
        .collect()
}

fn bin_of(v: f64, lo: f64) -> usize {
    ((v.max(lo) / lo).log10() * BINS_PER_DECADE).floor() as usize
}

fn centre(i: usize, lo: f64) -> f64 {
    lo * 10f64.powf((i as f64 + 0.5) / BINS_PER_DECADE)
}

/// Draws `series` into `path`; `subtitle` says how it was measured.
pub fn draw(path: &Path, series: &[Series], subtitle: &str) -> Result<()> {
    crate::plotting::register_font()?;
    let min = series
        .iter()
        .filter_map(|s| s.samples.sorted().first())
        .min()
        .copied()
        .ok_or_else(|| anyhow!("no samples to plot"))?;
    let max = series
        .iter()
        .filter_map(|s| s.samples.sorted().last())
        .max()
        .copied()
        .unwrap_or(min);
    // Whole decades around the data, so the axis labels are round.
    let lo = 10f64.powf((min.max(1) as f64).log10().floor());
    let hi = 10f64
        .powf((max.max(1) as f64 * 1.01).log10().ceil())
        .max(lo * 10.0);
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (top, body) = root.split_vertically(70);
    top.draw(&Text::new(
        "One-way latency per hop and end-to-end chain",
        (20, 10),
        (FONT, 26),
    ))
    .map_err(err)?;
    top.draw(&Text::new(subtitle.to_string(), (20, 44), (FONT, 16)))
        .map_err(err)?;
    let mut c = ChartBuilder::on(&body)
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((lo..hi).log_scale(), (MIN_SHARE..100.0).log_scale())
        .map_err(err)?;
    c.configure_mesh()
        .x_desc("one-way latency (log scale)")
        .y_desc("share of samples per bin, % (log scale; 20 bins per decade)")
        .x_label_formatter(&|x| fmt_axis(*x))
        .y_label_formatter(&|y| format!("{y}"))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for (i, s) in series.iter().enumerate() {
        let col = color(i);
        let points: Vec<(f64, f64)> = histogram(s.samples, lo)
            .into_iter()
            .map(|(x, y)| (x, y.max(MIN_SHARE)))
            .collect();
        let f = s.figures;
        let label = format!(
            "{}: p50 {}, p99 {}, p99.9 {}, max {} ({} samples)",
            s.name,
            fmt_ns(f.p50_ns as f64),
            fmt_ns(f.p99_ns as f64),
            fmt_ns(f.p999_ns as f64),
            fmt_ns(f.max_ns as f64),
            f.samples
        );
        c.draw_series(LineSeries::new(points.iter().copied(), col.stroke_width(2)))
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
        // Each percentile sits on the curve, at the share of its own bin.
        let at = |ns: u64| {
            let x = ns as f64;
            let bin = centre(bin_of(x, lo), lo);
            let y = points
                .iter()
                .find(|(px, _)| (px / bin - 1.0).abs() < 1e-9)
                .map_or(MIN_SHARE, |p| p.1);
            (x, y)
        };
        c.draw_series(std::iter::once(Circle::new(at(f.p50_ns), 6, col.filled())))
            .map_err(err)?;
        c.draw_series(std::iter::once(TriangleMarker::new(
            at(f.p99_ns),
            7,
            col.filled(),
        )))
        .map_err(err)?;
        c.draw_series(std::iter::once(Cross::new(
            at(f.p999_ns),
            7,
            col.stroke_width(3),
        )))
        .map_err(err)?;
    }
    // The marker shapes' key.
    c.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("marker ● p50")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.filled()));
    c.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("marker ▲ p99")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    c.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("marker ✕ p99.9")
        .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(3)));
    c.configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        // Below the curves: the shares under 0.01 % are only the rare tails.
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(err)?;
    root.present()
        .map_err(|e| anyhow!("write {}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_read_in_their_unit() {
        assert_eq!(fmt_ns(850.0), "850 ns");
        assert_eq!(fmt_ns(1_234.0), "1.23 µs");
        assert_eq!(fmt_ns(45_600.0), "45.6 µs");
        assert_eq!(fmt_ns(3_400_000.0), "3.40 ms");
        assert_eq!(fmt_axis(10_000_000.0), "10 ms");
        assert_eq!(fmt_axis(1_000.0), "1 µs");
        assert_eq!(fmt_axis(250.0), "250 ns");
    }

    #[test]
    fn the_histogram_shares_add_up_and_sit_in_their_decade() {
        let s = Samples::new(vec![150, 150, 1500, 15_000]);
        let h = histogram(&s, 100.0);
        let total: f64 = h.iter().map(|p| p.1).sum();
        assert!((total - 100.0).abs() < 1e-9, "{h:?}");
        assert_eq!(h.len(), 3);
        assert!((h[0].1 - 50.0).abs() < 1e-9);
        for ((x, _), v) in h.iter().zip([150.0, 1500.0, 15_000.0]) {
            assert!(
                *x / v > 10f64.powf(-1.0 / 20.0) && *x / v < 10f64.powf(1.0 / 20.0),
                "{x} vs {v}"
            );
        }
    }
}
