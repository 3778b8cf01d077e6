//! The end-of-run summary of `reflex up`: peak and steady contact force, the
//! force at the operator's hand and its ratio to the contact force, faults,
//! deadline misses per service and the recording. Pure arithmetic and text
//! over samples handed in (from `sim/truth` and the supervisor's report), so
//! it is tested without a system and is fed from a recording by
//! `reflex report` as well.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::Path;

/// The steady values are the mean over this last stretch of simulated time.
pub const STEADY_WINDOW_S: f64 = 1.0;

/// The contact force has settled once it stays within this fraction of its
/// steady value to the end of the run.
pub const SETTLING_BAND: f64 = 0.05;

/// Below this steady contact force (N) there is no contact to compare the
/// hand's force with: the ratio is not given.
pub const MIN_CONTACT_FOR_RATIO_N: f64 = 0.5;

/// Force magnitudes over a run, accumulated one `sim/truth` sample at a time.
#[derive(Debug, Clone)]
pub struct ForceTrack {
    window_ns: u64,
    /// (stamp ns, |contact force| N, |hand force| N) of the last window.
    recent: VecDeque<(u64, f64, f64)>,
    first_ns: Option<u64>,
    last_ns: u64,
    peak_contact: f64,
    peak_hand: f64,
    samples: u64,
    skipped: u64,
}

/// What a [`ForceTrack`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forces {
    /// Simulated time from the first sample to the last, s.
    pub span_s: f64,
    /// Samples taken.
    pub samples: u64,
    /// Samples with a non-finite force, left out.
    pub skipped: u64,
    /// Largest |contact force| (the environment on the tool), N.
    pub peak_contact_n: f64,
    /// Mean |contact force| over the last [`Forces::steady_window_s`], N.
    pub steady_contact_n: f64,
    /// Largest |force the grip applies to the hand|, N.
    pub peak_hand_n: f64,
    /// Mean |force at the hand| over the same window, N.
    pub steady_hand_n: f64,
    /// The stretch the steady means cover, s (shorter than
    /// [`STEADY_WINDOW_S`] when the run was).
    pub steady_window_s: f64,
}

impl Forces {
    /// Steady force at the hand per steady contact force (the reflection's
    /// effective scale), when there is contact to speak of.
    pub fn hand_ratio(&self) -> Option<f64> {
        (self.steady_contact_n >= MIN_CONTACT_FOR_RATIO_N)
            .then(|| self.steady_hand_n / self.steady_contact_n)
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Default for ForceTrack {
    fn default() -> Self {
        Self::new(STEADY_WINDOW_S)
    }
}

impl ForceTrack {
    /// Steady values over the last `window_s` seconds of simulated time.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_ns: (window_s.max(0.0) * 1e9) as u64,
            recent: VecDeque::new(),
            first_ns: None,
            last_ns: 0,
            peak_contact: 0.0,
            peak_hand: 0.0,
            samples: 0,
            skipped: 0,
        }
    }

    /// One sample at simulated time `stamp_ns`: the contact force (the
    /// environment on the tool) and the force the grip applies to the hand.
    pub fn push(&mut self, stamp_ns: u64, contact_force: [f64; 3], hand_force: [f64; 3]) {
        let (contact, hand) = (norm(contact_force), norm(hand_force));
        if !(contact.is_finite() && hand.is_finite()) {
            self.skipped += 1;
            return;
        }
        if stamp_ns < self.last_ns {
            // Time went back (a restarted clock): the window starts over.
            self.recent.clear();
        }
        self.first_ns.get_or_insert(stamp_ns);
        self.last_ns = stamp_ns;
        self.samples += 1;
        self.peak_contact = self.peak_contact.max(contact);
        self.peak_hand = self.peak_hand.max(hand);
        self.recent.push_back((stamp_ns, contact, hand));
        while let Some(&(t, _, _)) = self.recent.front() {
            if stamp_ns - t >= self.window_ns && self.recent.len() > 1 {
                self.recent.pop_front();
            } else {
                break;
            }
        }
    }

    /// The newest sample's simulated time (s) and force magnitudes (N).
    pub fn latest(&self) -> Option<(f64, f64, f64)> {
        self.recent.back().map(|&(t, c, h)| (t as f64 * 1e-9, c, h))
    }

    /// The figures so far; `None` before the first good sample.
    pub fn forces(&self) -> Option<Forces> {
        let first = self.first_ns?;
        let n = self.recent.len() as f64;
        let (sum_c, sum_h) = self
            .recent
            .iter()
            .fold((0.0, 0.0), |(c, h), &(_, ci, hi)| (c + ci, h + hi));
        // n samples one tick apart stand for n ticks: the spread between the
        // first and the last plus one tick.
        let spread =
            (self.last_ns - self.recent.front().map_or(self.last_ns, |r| r.0)) as f64 * 1e-9;
        let steady_window_s = if n > 1.0 { spread * n / (n - 1.0) } else { 0.0 };
        Some(Forces {
            span_s: (self.last_ns - first) as f64 * 1e-9,
            samples: self.samples,
            skipped: self.skipped,
            peak_contact_n: self.peak_contact,
            steady_contact_n: sum_c / n,
            peak_hand_n: self.peak_hand,
            steady_hand_n: sum_h / n,
            steady_window_s,
        })
    }
}

/// One service's deadline misses at the end of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceMisses {
    /// The service's name.
    pub name: String,
    /// Deadline misses from its latest heartbeat.
    pub misses: u64,
}

/// When `series` (time s, |contact force| N, in order) settled: the time from
/// its first sample at or above [`MIN_CONTACT_FOR_RATIO_N`] (first contact)
/// until it entered [`SETTLING_BAND`] around `steady_n` for good, s. `None`
/// without contact or when the last sample is still outside the band.
pub fn settling_time_s(series: &[(f64, f64)], steady_n: f64) -> Option<f64> {
    if steady_n < MIN_CONTACT_FOR_RATIO_N {
        return None;
    }
    let onset = series.iter().find(|s| s.1 >= MIN_CONTACT_FOR_RATIO_N)?.0;
    let band = SETTLING_BAND * steady_n;
    let outside = |s: &&(f64, f64)| (s.1 - steady_n).abs() > band;
    let settled_at = match series.iter().rposition(|s| outside(&s)) {
        Some(i) if i + 1 == series.len() => return None,
        Some(i) => series[i + 1].0,
        None => series.first()?.0,
    };
    Some((settled_at - onset).max(0.0))
}

/// Missing sequence numbers on one recorded channel.
#[derive(Debug, Clone, PartialEq)]
pub struct SeqGaps {
    /// The channel's topic.
    pub topic: String,
    /// Samples recorded.
    pub samples: u64,
    /// Sequence numbers skipped between consecutive samples.
    pub missing: u64,
}

/// One file of the run's recording as found at the end of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingPart {
    /// The file.
    pub path: std::path::PathBuf,
    /// Its logger finished it (else it was cut off: its logger died, or
    /// stopped recording on a failed write).
    pub complete: bool,
    /// Messages readable from it.
    pub messages: u64,
    /// Its first and last message on the recording's time base, s from the
    /// first message of the first part.
    pub span_s: Option<(f64, f64)>,
}

/// Everything the summary says.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunSummary {
    /// Force figures; `None` when no `sim/truth` sample arrived.
    pub forces: Option<Forces>,
    /// Whether the run had an operator at the master (a hand to feel forces).
    pub has_master: bool,
    /// Every fault latched during the run, in order.
    pub faults: Vec<String>,
    /// Warnings services reported (`service NAME: TEXT`), e.g. a recording
    /// the logger lost to a full disk; the run went on.
    pub warnings: Vec<String>,
    /// Deadline misses per service.
    pub misses: Vec<ServiceMisses>,
    /// The MCAP file, if the run was recorded.
    pub recording: Option<std::path::PathBuf>,
    /// Its parts when it is more than one finished file (a run longer than
    /// `[logger] part_s`, a restarted logger, or one that died and left a
    /// cut-off file); empty otherwise.
    pub recording_parts: Vec<RecordingPart>,
    /// Settling time of the contact force ([`settling_time_s`]), when known
    /// (from a recording, which holds the whole force history).
    pub settling_s: Option<f64>,
    /// The steady contact force the scenario implies (K_R v / K_F), when it
    /// implies one.
    pub expected_contact_n: Option<f64>,
    /// Sequence gaps per channel; `None` when not counted (live runs).
    pub seq_gaps: Option<Vec<SeqGaps>>,
}

impl RunSummary {
    /// The summary as a few lines of text for the operator.
    pub fn render(&self) -> String {
        let mut s = String::from("run summary\n");
        match &self.forces {
            Some(f) => {
                let _ = writeln!(
                    s,
                    "  simulated time  {:.2} s ({} samples of sim/truth)",
                    f.span_s, f.samples
                );
                let _ = writeln!(
                    s,
                    "  contact force   peak {:.2} N, steady {:.2} N (mean of the last {:.2} s)",
                    f.peak_contact_n, f.steady_contact_n, f.steady_window_s
                );
                if let Some(t) = self.settling_s {
                    let _ = writeln!(
                        s,
                        "  settling time   {t:.3} s from first contact to within {:.0} % of steady",
                        SETTLING_BAND * 100.0
                    );
                }
                if let Some(e) = self.expected_contact_n {
                    let _ = writeln!(
                        s,
                        "  expected steady {e:.2} N (K_R v / K_F), measured {:+.1} %",
                        (f.steady_contact_n / e - 1.0) * 100.0
                    );
                }
                if self.has_master {
                    let ratio = match f.hand_ratio() {
                        Some(r) => format!("{r:.3} × the contact force"),
                        None => "no contact to compare with".to_string(),
                    };
                    let _ = writeln!(
                        s,
                        "  force at hand   peak {:.2} N, steady {:.2} N, {ratio}",
                        f.peak_hand_n, f.steady_hand_n
                    );
                }
                if f.skipped > 0 {
                    let _ = writeln!(s, "  non-finite      {} samples left out", f.skipped);
                }
            }
            None => s.push_str("  forces          no sim/truth sample arrived\n"),
        }
        if self.faults.is_empty() {
            s.push_str("  faults          none\n");
        } else {
            for (i, f) in self.faults.iter().enumerate() {
                let label = if i == 0 { "faults" } else { "" };
                let _ = writeln!(s, "  {label:<15} {f}");
            }
        }
        for (i, w) in self.warnings.iter().enumerate() {
            let label = if i == 0 { "warnings" } else { "" };
            let _ = writeln!(s, "  {label:<15} {w}");
        }
        let missed: Vec<String> = self
            .misses
            .iter()
            .filter(|m| m.misses > 0)
            .map(|m| format!("{} {}", m.name, m.misses))
            .collect();
        let _ = writeln!(
            s,
            "  deadline misses {}",
            if missed.is_empty() {
                "none".to_string()
            } else {
                missed.join(", ")
            }
        );
        if let Some(gaps) = &self.seq_gaps {
            let gapped: Vec<String> = gaps
                .iter()
                .filter(|g| g.missing > 0)
                .map(|g| format!("{} {}", g.topic, g.missing))
                .collect();
            let _ = writeln!(
                s,
                "  seq gaps        {}",
                if gapped.is_empty() {
                    "none".to_string()
                } else {
                    gapped.join(", ")
                }
            );
        }
        match (&self.recording, self.recording_parts.as_slice()) {
            (Some(p), []) => {
                let _ = writeln!(s, "  recording       {}", display(p));
            }
            (_, parts @ [_, ..]) => {
                for (i, part) in parts.iter().enumerate() {
                    let head = if i == 0 {
                        "  recording       "
                    } else {
                        "                  "
                    };
                    let span = part
                        .span_s
                        .map_or(String::new(), |(a, b)| format!(", {a:.2}–{b:.2} s"));
                    let what = if part.complete {
                        format!("{} messages{span}", part.messages)
                    } else {
                        format!(
                            "cut off after its last complete chunk: {} messages readable{span}",
                            part.messages
                        )
                    };
                    let _ = writeln!(s, "{head}{} ({what})", display(&part.path));
                }
            }
            (None, []) => s.push_str("  recording       none (--no-record)\n"),
        }
        s
    }
}

impl RunSummary {
    /// The same figures as [`RunSummary::render`], as JSON (`reflex report --json`).
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let forces = self.forces.map(|f| {
            json!({
                "duration_s": f.span_s,
                "samples": f.samples,
                "skipped": f.skipped,
                "peak_contact_n": f.peak_contact_n,
                "steady_contact_n": f.steady_contact_n,
                "steady_window_s": f.steady_window_s,
                "peak_hand_n": f.peak_hand_n,
                "steady_hand_n": f.steady_hand_n,
                "hand_ratio": if self.has_master { f.hand_ratio() } else { None },
            })
        });
        json!({
            "forces": forces,
            "settling_s": self.settling_s,
            "expected_contact_n": self.expected_contact_n,
            "has_master": self.has_master,
            "faults": self.faults,
            "warnings": self.warnings,
            "deadline_misses": self.misses.iter()
                .map(|m| json!({"service": m.name, "misses": m.misses}))
                .collect::<Vec<_>>(),
            "seq_gaps": self.seq_gaps.as_ref().map(|g| g.iter()
                .map(|g| json!({"topic": g.topic, "samples": g.samples, "missing": g.missing}))
                .collect::<Vec<_>>()),
            "recording": self.recording.as_ref().map(|p| display(p)),
            "recording_parts": self.recording_parts.iter()
                .map(|p| json!({"path": display(&p.path), "complete": p.complete,
                    "messages": p.messages, "span_s": p.span_s.map(|(a, b)| [a, b])}))
                .collect::<Vec<_>>(),
        })
    }
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

#[cfg(test)]
mod tests;
