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
    /// Its parts when it is more than one finished file (a logger was
    /// restarted, or died and left a cut-off file); empty otherwise.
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
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn peak_and_steady_over_the_last_second() {
        let mut t = ForceTrack::new(1.0);
        // 0–2 s: contact rises linearly to 30 N at 1 s, then holds 20 N;
        // the hand feels half of it.
        for k in 0..=2000u64 {
            let c = if k <= 1000 { 0.03 * k as f64 } else { 20.0 };
            t.push(k * MS, [0.0, 0.0, c], [0.0, 0.0, -0.5 * c]);
        }
        let f = t.forces().expect("samples");
        assert_eq!(f.samples, 2001);
        assert!((f.span_s - 2.0).abs() < 1e-9, "{}", f.span_s);
        assert!((f.peak_contact_n - 30.0).abs() < 1e-9);
        assert!((f.peak_hand_n - 15.0).abs() < 1e-9);
        // The last 1.0 s: samples 1001..=2000, all at 20 N.
        assert!(
            (f.steady_contact_n - 20.0).abs() < 1e-9,
            "{}",
            f.steady_contact_n
        );
        assert!((f.steady_hand_n - 10.0).abs() < 1e-9);
        assert!(
            (f.steady_window_s - 1.0).abs() < 2e-3,
            "{}",
            f.steady_window_s
        );
        assert!((f.hand_ratio().expect("in contact") - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_steady_mean_is_the_mean_of_the_window() {
        let mut t = ForceTrack::new(0.010);
        // Magnitudes of 3-vectors, alternating 3 N and 5 N every ms.
        for k in 0..100u64 {
            let v = if k % 2 == 0 {
                [3.0, 0.0, 0.0]
            } else {
                [0.0, 3.0, 4.0]
            };
            t.push(k * MS, v, [0.0; 3]);
        }
        let f = t.forces().expect("samples");
        // 10 samples in the last 10 ms (90..=99): five of each.
        assert!(
            (f.steady_contact_n - 4.0).abs() < 1e-12,
            "{}",
            f.steady_contact_n
        );
        assert!((f.peak_contact_n - 5.0).abs() < 1e-12);
        assert_eq!(f.hand_ratio(), Some(0.0));
    }

    #[test]
    fn no_contact_gives_no_ratio_and_no_samples_no_forces() {
        let t = ForceTrack::default();
        assert_eq!(t.forces(), None);
        assert_eq!(t.latest(), None);
        let mut t = ForceTrack::default();
        t.push(0, [0.0, 0.0, 0.1], [0.0, 0.0, 0.05]);
        t.push(MS, [0.0, 0.0, 0.1], [0.0, 0.0, 0.05]);
        let f = t.forces().expect("samples");
        assert_eq!(f.hand_ratio(), None, "0.1 N is not contact");
        assert_eq!(t.latest(), Some((1e-3, 0.1, 0.05)));
    }

    #[test]
    fn non_finite_samples_are_left_out_and_counted() {
        let mut t = ForceTrack::default();
        t.push(0, [0.0, 0.0, 10.0], [0.0; 3]);
        t.push(MS, [f64::NAN, 0.0, 0.0], [0.0; 3]);
        t.push(2 * MS, [0.0, 0.0, 10.0], [f64::INFINITY, 0.0, 0.0]);
        let f = t.forces().expect("samples");
        assert_eq!((f.samples, f.skipped), (1, 2));
        assert_eq!(f.peak_contact_n, 10.0);
        assert!(f.peak_hand_n.is_finite());
    }

    #[test]
    fn a_clock_that_restarts_starts_the_window_over() {
        let mut t = ForceTrack::new(1.0);
        for k in 0..500u64 {
            t.push(k * MS, [0.0, 0.0, 50.0], [0.0; 3]);
        }
        for k in 0..100u64 {
            t.push(k * MS, [0.0, 0.0, 10.0], [0.0; 3]);
        }
        let f = t.forces().expect("samples");
        assert!((f.steady_contact_n - 10.0).abs() < 1e-12);
        assert_eq!(f.peak_contact_n, 50.0);
    }

    fn summary(forces: Option<Forces>, has_master: bool) -> RunSummary {
        RunSummary {
            forces,
            has_master,
            faults: Vec::new(),
            misses: vec![
                ServiceMisses {
                    name: "sim".into(),
                    misses: 0,
                },
                ServiceMisses {
                    name: "master-rt".into(),
                    misses: 3,
                },
            ],
            recording: Some("runs/20261216T180000Z.mcap".into()),
            ..RunSummary::default()
        }
    }

    #[test]
    fn settling_is_timed_from_first_contact_into_the_band() {
        // Free until 1 s, then a first-order rise to 20 N with τ = 0.1 s.
        let series: Vec<(f64, f64)> = (0..=3000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let f = if t < 1.0 {
                    0.0
                } else {
                    20.0 * (1.0 - (-(t - 1.0) / 0.1).exp())
                };
                (t, f)
            })
            .collect();
        let ts = settling_time_s(&series, 20.0).expect("settles");
        // Within 5 %: e^(-t/τ) <= 0.05, t = τ ln 20 ≈ 0.2996 s, less the
        // ramp to 0.5 N (≈ 2.5 ms).
        assert!(
            (ts - (0.1 * 20f64.ln() - 0.1 * (1.0f64 / 0.975).ln())).abs() < 2e-3,
            "{ts}"
        );
        assert_eq!(settling_time_s(&series, 0.1), None, "no contact");
        let mut still_moving = series.clone();
        still_moving.push((3.001, 30.0));
        assert_eq!(settling_time_s(&still_moving, 20.0), None);
    }

    #[test]
    fn the_report_figures_are_in_text_and_json() {
        let mut t = ForceTrack::new(1.0);
        for k in 0..=3000u64 {
            t.push(k * MS, [0.0, 0.0, 19.0], [0.0; 3]);
        }
        let mut s = summary(t.forces(), false);
        s.settling_s = Some(0.3);
        s.expected_contact_n = Some(20.0);
        s.seq_gaps = Some(vec![
            SeqGaps {
                topic: "/sim/truth".into(),
                samples: 10,
                missing: 0,
            },
            SeqGaps {
                topic: "/slave/merlin/wrench".into(),
                samples: 10,
                missing: 2,
            },
        ]);
        let text = s.render();
        assert!(text.contains("settling time   0.300 s"), "{text}");
        assert!(
            text.contains("expected steady 20.00 N (K_R v / K_F), measured -5.0 %"),
            "{text}"
        );
        assert!(
            text.contains("seq gaps        /slave/merlin/wrench 2\n"),
            "{text}"
        );
        let j = s.to_json();
        assert_eq!(j["forces"]["steady_contact_n"], 19.0);
        assert_eq!(j["expected_contact_n"], 20.0);
        assert_eq!(j["seq_gaps"][1]["missing"], 2);
        assert_eq!(j["deadline_misses"][1]["misses"], 3);
        assert!(j["forces"]["hand_ratio"].is_null(), "no master");
        assert!(summary(None, true).to_json()["seq_gaps"].is_null());
    }

    #[test]
    fn the_text_names_every_figure() {
        let mut t = ForceTrack::new(1.0);
        for k in 0..=3000u64 {
            t.push(k * MS, [0.0, 0.0, 20.0], [0.0, 0.0, 10.0]);
        }
        let mut s = summary(t.forces(), true);
        let text = s.render();
        assert!(text.contains("simulated time  3.00 s"), "{text}");
        assert!(text.contains("peak 20.00 N, steady 20.00 N"), "{text}");
        assert!(
            text.contains(
                "force at hand   peak 10.00 N, steady 10.00 N, 0.500 × the contact force"
            ),
            "{text}"
        );
        assert!(text.contains("faults          none"), "{text}");
        assert!(text.contains("deadline misses master-rt 3\n"), "{text}");
        assert!(
            text.contains("recording       runs/20261216T180000Z.mcap"),
            "{text}"
        );

        s.faults = vec!["service sim exited".into(), "service x late".into()];
        s.misses[1].misses = 0;
        s.recording = None;
        s.has_master = false;
        let text = s.render();
        assert!(
            text.contains("faults          service sim exited\n"),
            "{text}"
        );
        assert!(
            text.contains("                  service x late\n"),
            "{text}"
        );
        assert!(text.contains("deadline misses none"), "{text}");
        assert!(text.contains("recording       none"), "{text}");
        assert!(
            !text.contains("force at hand"),
            "no master, no hand: {text}"
        );
    }

    #[test]
    fn without_truth_the_text_says_so() {
        let text = summary(None, true).render();
        assert!(text.contains("no sim/truth sample arrived"), "{text}");
    }

    #[test]
    fn a_cut_off_part_is_named_with_what_it_holds() {
        let mut s = summary(None, false);
        s.recording_parts = vec![
            RecordingPart {
                path: "runs/a.mcap".into(),
                complete: false,
                messages: 8123,
                span_s: Some((0.0, 8.41)),
            },
            RecordingPart {
                path: "runs/a.1.mcap".into(),
                complete: true,
                messages: 2000,
                span_s: Some((8.9, 12.0)),
            },
        ];
        let text = s.render();
        assert!(
            text.contains(
                "  recording       runs/a.mcap (cut off after its last complete chunk: 8123 messages readable, 0.00–8.41 s)\n"
            ),
            "{text}"
        );
        assert!(
            text.contains("                  runs/a.1.mcap (2000 messages, 8.90–12.00 s)\n"),
            "{text}"
        );
        let json = s.to_json();
        assert_eq!(json["recording_parts"][0]["complete"], false);
        assert_eq!(json["recording_parts"][1]["messages"], 2000);
    }
}
