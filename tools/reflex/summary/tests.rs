//! Tests of the run summary.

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
        text.contains("force at hand   peak 10.00 N, steady 10.00 N, 0.500 × the contact force"),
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
