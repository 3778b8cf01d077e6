//! End-to-end chain latencies of a realtime recording, from the sample
//! headers: each sample's `stamp_ns` (its service's step start) minus its
//! `source_stamp_ns` (the hardware sample it goes back to), the figures
//! `reflex bench latency` measures, here for the recorded run. A lockstep
//! recording's stamps are simulated time, so it has none.

use serde_json::{Value, json};

use super::RunData;
use super::decode::Header;
use crate::bench::latency::stats::{Figures, Samples};

/// One chain: what it spans, its latencies over the recording and their
/// percentiles.
pub struct Chain {
    /// From the hardware sample to the channel that ends the chain.
    pub name: &'static str,
    /// (s since the chain samples' first stamp, latency in µs).
    pub points: Vec<(f64, f64)>,
    /// p50, p99, p99.9 and max; `None` without samples.
    pub figures: Option<Figures>,
}

/// The chains of `d`, each with the samples whose source stamp is set and not
/// after their stamp; empty for a lockstep recording.
pub fn chains(d: &RunData) -> Vec<Chain> {
    if !d.realtime {
        return Vec::new();
    }
    let headers: [(&'static str, Vec<&Header>); 4] = [
        (
            "JR3 sample → slave wrench (jr3-reader)",
            d.wrench.iter().map(|w| &w.header).collect(),
        ),
        (
            "JR3 sample → master torque (force-reflection)",
            d.torque.iter().map(|m| &m.header).collect(),
        ),
        (
            "grip sample → teleop command (master-rt)",
            d.command.iter().map(|c| &c.header).collect(),
        ),
        (
            "grip sample → joint command on the serial link (merlin-link)",
            d.slave.iter().map(|s| &s.header).collect(),
        ),
    ];
    fn valid(h: &&Header) -> bool {
        h.source_stamp_ns != 0 && h.source_stamp_ns <= h.stamp_ns
    }
    let first_ns = headers
        .iter()
        .flat_map(|(_, hs)| hs.iter().filter(|h| valid(h)).map(|h| h.stamp_ns))
        .min()
        .unwrap_or(0);
    headers
        .into_iter()
        .map(|(name, hs)| {
            let hs: Vec<&Header> = hs.into_iter().filter(valid).collect();
            let points = hs
                .iter()
                .map(|h| {
                    (
                        (h.stamp_ns - first_ns) as f64 * 1e-9,
                        (h.stamp_ns - h.source_stamp_ns) as f64 * 1e-3,
                    )
                })
                .collect();
            let samples = Samples::new(hs.iter().map(|h| h.stamp_ns - h.source_stamp_ns).collect());
            Chain {
                name,
                points,
                figures: samples.figures(None),
            }
        })
        .collect()
}

/// The report JSON's `chain_latency`: one entry per chain with samples, or
/// `null` for a lockstep recording.
pub fn to_json(d: &RunData, chains: &[Chain]) -> Value {
    if !d.realtime {
        return Value::Null;
    }
    Value::Array(
        chains
            .iter()
            .filter_map(|c| {
                let f = c.figures?;
                Some(json!({
                    "chain": c.name,
                    "samples": f.samples,
                    "p50_ns": f.p50_ns,
                    "p99_ns": f.p99_ns,
                    "p999_ns": f.p999_ns,
                    "max_ns": f.max_ns,
                }))
            })
            .collect(),
    )
}

/// The summary's lines on chain latency.
pub fn render(d: &RunData, chains: &[Chain]) -> String {
    if !d.realtime {
        return "  chain latency   not measured: a lockstep recording's stamps are simulated time\n"
            .to_string();
    }
    let mut s = String::from("  chain latency   (stamp − source stamp; p50 / p99 / p99.9 / max)\n");
    for c in chains {
        match c.figures {
            Some(f) => s.push_str(&format!(
                "    {}: {:.1} / {:.1} / {:.1} / {:.1} µs ({} samples)\n",
                c.name,
                f.p50_ns as f64 * 1e-3,
                f.p99_ns as f64 * 1e-3,
                f.p999_ns as f64 * 1e-3,
                f.max_ns as f64 * 1e-3,
                f.samples
            )),
            None => s.push_str(&format!("    {}: no samples\n", c.name)),
        }
    }
    s
}
