//! `[[world.faults]]`: every kind at a time inside the run, with the keys
//! of its kind only, and `reopen_port` after a `close_port`.

use super::*;
use crate::FaultKind;

#[test]
fn faults_must_fall_inside_the_run() {
    let faults = "[[world.faults]]\nat_s = 1.0\nkind = \"estop\"\n[[world.faults]]\nat_s = 5.0\nkind = \"estop_release\"\n";
    let e = refused(&format!("duration_s = 5.0\n{faults}"));
    assert_at(&e, "world.faults[1].at_s", 6);
    assert!(e.message.contains("before the end of the run"), "{e}");
    // Without a duration the run ends when stopped: any time may come.
    let s = parse(faults).unwrap();
    assert_eq!(s.world.faults[1].kind, FaultKind::EstopRelease);
    parse(&format!("duration_s = 5.5\n{faults}")).unwrap();
    let e = refused("[[world.faults]]\nat_s = -1.0\nkind = \"estop\"\n");
    assert_at(&e, "world.faults[0].at_s", 2);
    assert!(e.message.contains("≥ 0"), "{e}");
    let e = refused("[[world.faults]]\nat_s = 1.0\nkind = \"garbage\"\nbytes = 3000\n");
    assert_at(&e, "world.faults[0].bytes", 4);
    assert!(e.message.contains("1..=2048"), "{e}");
    let e = refused("[[world.faults]]\nat_s = 1.0\nkind = \"drop_rx\"\n");
    assert_at(&e, "world.faults[0].bytes", 1);
}

#[test]
fn jr3_faults_take_samples_or_a_duration_and_refuse_other_keys() {
    let fault = |kind: &str, extra: &str| {
        format!("duration_s = 12.0\n[[world.faults]]\nat_s = 6.0\nkind = \"{kind}\"\n{extra}\n")
    };
    let kinds = |text: &str| -> Vec<FaultKind> {
        parse(text)
            .unwrap()
            .world
            .faults
            .iter()
            .map(|f| f.kind)
            .collect()
    };
    assert_eq!(
        kinds(&fault("jr3_nan", "samples = 50")),
        [FaultKind::Jr3Nan { samples: 50 }]
    );
    assert_eq!(
        kinds(&fault("jr3_saturate", "samples = 1")),
        [FaultKind::Jr3Saturate { samples: 1 }]
    );
    assert_eq!(
        kinds(&fault("jr3_stuck", "samples = 3600000")),
        [FaultKind::Jr3Stuck { samples: 3_600_000 }]
    );
    assert_eq!(
        kinds(&fault("jr3_silent", "duration_s = 0.25")),
        [FaultKind::Jr3Silent {
            duration_ns: Some(250_000_000)
        }]
    );
    // Without a duration the sensor stays silent for good.
    let silent = kinds(&fault("jr3_silent", ""));
    assert_eq!(silent, [FaultKind::Jr3Silent { duration_ns: None }]);
    assert_eq!(silent[0].name(), "jr3_silent");
    assert!(silent[0].is_jr3() && !FaultKind::Estop.is_jr3());

    // `samples` is required, in 1..=3 600 000, and only where it belongs.
    let e = refused(&fault("jr3_stuck", ""));
    assert_at(&e, "world.faults[0].samples", 2);
    assert!(
        e.message.contains("required for a `jr3_stuck` fault"),
        "{e}"
    );
    let e = refused(&fault("jr3_nan", "samples = 0"));
    assert_at(&e, "world.faults[0].samples", 5);
    assert!(e.message.contains("1..=3600000 samples, got 0"), "{e}");
    let e = refused(&fault("jr3_saturate", "samples = 3600001"));
    assert_at(&e, "world.faults[0].samples", 5);
    let e = refused(&fault("jr3_saturate", "samples = 5\nbytes = 4"));
    assert_at(&e, "world.faults[0].bytes", 6);
    assert!(
        e.message.contains("not a key of a `jr3_saturate` fault"),
        "{e}"
    );
    let e = refused(&fault("jr3_nan", "samples = 5\nduration_s = 1.0"));
    assert_at(&e, "world.faults[0].duration_s", 6);
    let e = refused(&fault("jr3_silent", "samples = 5"));
    assert_at(&e, "world.faults[0].samples", 5);
    assert!(
        e.message.contains("not a key of a `jr3_silent` fault"),
        "{e}"
    );
    let e = refused(&fault("garbage", "bytes = 4\nsamples = 5"));
    assert_at(&e, "world.faults[0].samples", 6);
    let e = refused(&fault("estop", "duration_s = 1.0"));
    assert_at(&e, "world.faults[0].duration_s", 5);
    // A duration is a positive number of seconds; a negative sample count
    // is no count; unknown keys are refused.
    assert_at(
        &refused(&fault("jr3_silent", "duration_s = 0.0")),
        "world.faults[0].duration_s",
        5,
    );
    assert_at(
        &refused(&fault("jr3_silent", "duration_s = nan")),
        "world.faults[0].duration_s",
        5,
    );
    assert_at(
        &refused(&fault("jr3_stuck", "samples = -1")),
        "world.faults[0].samples",
        5,
    );
    assert_at(
        &refused(&fault("jr3_stuck", "samples = 5\nchannels = 6")),
        "world.faults[0].channels",
        6,
    );
    // The injection time must fall inside the run, as for every fault.
    let e = refused(&fault("jr3_silent", "").replace("at_s = 6.0", "at_s = 12.0"));
    assert_at(&e, "world.faults[0].at_s", 3);
    let e = refused(&fault("jr3_frozen", ""));
    assert_at(&e, "world.faults[0].kind", 4);
}

#[test]
fn a_reopen_without_a_close_before_it_is_refused_at_its_kind() {
    let e = refused("[[world.faults]]\nat_s = 1.0\nkind = \"reopen_port\"\n");
    assert_at(&e, "world.faults[0].kind", 3);
    assert!(e.message.contains("no earlier `close_port`"), "{e}");
    let s = parse(
        "[[world.faults]]\nat_s = 1.0\nkind = \"close_port\"\n\
         [[world.faults]]\nat_s = 2.0\nkind = \"reopen_port\"\n",
    )
    .unwrap();
    assert_eq!(s.world.faults[1].kind, FaultKind::ReopenPort);
}
