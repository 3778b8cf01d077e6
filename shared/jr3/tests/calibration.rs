//! Counts ↔ load round trips, saturation and config-file errors.

use nalgebra::{Matrix6, Vector6};
use reflex_jr3::{Jr3Calibration, Jr3Config};

const SHIPPED: &str = include_str!("../../../config/jr3.toml");
const ORIGIN: &str = "config/jr3.toml";

fn shipped() -> Jr3Calibration {
    Jr3Calibration::from_toml_str(SHIPPED, ORIGIN).expect("the shipped config/jr3.toml parses")
}

/// A small deterministic generator (LCG) so the test needs no dev-dep and
/// covers many points reproducibly.
struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

#[test]
fn shipped_file_parses_to_the_documented_values() {
    let cfg = Jr3Config::from_toml_str(SHIPPED, ORIGIN).unwrap();
    let cal = cfg.calibration;
    assert_eq!(cal.count_full_scale(), 16384);
    assert_eq!(cal.count_limit(), 16384);
    assert_eq!(
        *cal.full_scale(),
        Vector6::new(100.0, 100.0, 200.0, 10.0, 10.0, 10.0)
    );
    let d = cal.decoupling();
    assert!(
        *d != Matrix6::identity(),
        "the default must exercise decoupling"
    );
    assert!((d - Matrix6::identity()).amax() < 0.05, "near identity");
    assert!(cfg.filter.cutoff_hz < cfg.filter.sample_rate_hz / 2.0);
    assert!(cfg.tare.samples >= 1 && cfg.stale_after_s > 0.0);
}

#[test]
fn identity_decoupling_maps_full_scale_counts_to_full_scale_load() {
    let fs = Vector6::new(100.0, 100.0, 200.0, 10.0, 10.0, 10.0);
    let cal = Jr3Calibration::new(Matrix6::identity(), fs, 16384, 32767, "test").unwrap();
    for axis in 0..6 {
        let mut c = [0; 6];
        c[axis] = 16384;
        let w = cal.counts_to_wrench(&c);
        let mut expect = Vector6::zeros();
        expect[axis] = fs[axis];
        assert_eq!(w, expect);
        // Half scale, negative.
        c[axis] = -8192;
        assert_eq!(cal.counts_to_wrench(&c)[axis], -fs[axis] / 2.0);
    }
}

#[test]
fn counts_to_wrench_to_counts_is_exact() {
    let cal = shipped();
    let mut rng = Lcg(7);
    for _ in 0..20_000 {
        let counts: [i32; 6] = std::array::from_fn(|_| (rng.unit() * 16383.0).round() as i32);
        let (back, saturated) = cal.wrench_to_counts(&cal.counts_to_wrench(&counts));
        assert_eq!(back, counts);
        assert!(!saturated);
    }
}

#[test]
fn wrench_to_counts_to_wrench_within_one_count() {
    let cal = shipped();
    let fs = *cal.full_scale();
    let mut rng = Lcg(11);
    for _ in 0..20_000 {
        // Loads within ±0.9 full scale stay clear of the limit even with
        // the cross-coupling terms.
        let w = Vector6::from_fn(|i, _| 0.9 * fs[i] * rng.unit());
        let (counts, saturated) = cal.wrench_to_counts(&w);
        assert!(!saturated, "{w}");
        let back = cal.counts_to_wrench(&counts);
        // The error is at most half a count on each channel, so in counts
        // space (exact inverse) it is bounded by 0.5 per channel.
        let err_counts = cal.counts_per_load() * (back - w);
        assert!(err_counts.amax() <= 0.5 + 1e-9, "{err_counts}");
        // And per axis within one count's worth of load.
        let one_count = cal.load_per_count().abs() * Vector6::repeat(1.0);
        for i in 0..6 {
            assert!((back[i] - w[i]).abs() <= one_count[i], "axis {i}");
        }
    }
}

#[test]
fn saturation_at_the_count_limit() {
    let cal = shipped();
    let fs = *cal.full_scale();
    // Twice full scale on Fz: far beyond the limit on the Fz channel.
    let w = Vector6::new(0.0, 0.0, 2.0 * fs[2], 0.0, 0.0, 0.0);
    let (counts, saturated) = cal.wrench_to_counts(&w);
    assert!(saturated);
    assert_eq!(counts[2], cal.count_limit());
    assert!(counts.iter().all(|c| c.abs() <= cal.count_limit()));
    assert!(cal.is_saturated(&counts));
    // Exactly the limit on one channel is saturated; one below is not.
    let mut c = [0; 6];
    c[4] = -cal.count_limit();
    assert!(cal.is_saturated(&c));
    let (_, sat) = cal.wrench_to_counts(&cal.counts_to_wrench(&c));
    assert!(sat);
    c[4] += 1;
    assert!(!cal.is_saturated(&c));
    let (_, sat) = cal.wrench_to_counts(&cal.counts_to_wrench(&c));
    assert!(!sat);
    // Full scale on each axis (identity decoupling) reaches the limit.
    let ident = Jr3Calibration::new(Matrix6::identity(), fs, 16384, 16384, "t").unwrap();
    for axis in 0..6 {
        let mut w = Vector6::zeros();
        w[axis] = -fs[axis];
        let (counts, sat) = ident.wrench_to_counts(&w);
        assert!(sat);
        assert_eq!(counts[axis], -16384);
    }
    // Non-finite input never reads as a valid small load.
    let (counts, sat) = cal.wrench_to_counts(&Vector6::repeat(f64::NAN));
    assert!(sat);
    assert!(counts.iter().all(|c| c.abs() == cal.count_limit()));
    // Out-of-range counts are found.
    assert_eq!(cal.count_out_of_range(&[0, 0, 0, 0, 0, 0]), None);
    assert_eq!(
        cal.count_out_of_range(&[0, 0, 16385, 0, 0, 0]),
        Some((2, 16385))
    );
}

fn err_of(text: &str) -> String {
    match Jr3Config::from_toml_str(text, "cfg/bad-jr3.toml") {
        Ok(_) => panic!("accepted bad config:\n{text}"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.starts_with("cfg/bad-jr3.toml: "), "{s}");
            s
        }
    }
}

#[test]
fn parser_errors_name_the_key() {
    let unknown = SHIPPED.replace("cutoff_hz = 100.0", "cutoff_hz = 100.0\ncut_off = 3.0");
    assert!(err_of(&unknown).contains("cut_off"));

    let missing = SHIPPED.replace("stale_after_s = 0.02", "");
    assert!(err_of(&missing).contains("stale_after_s"));

    let wrong_type = SHIPPED.replace("mass_kg = 0.35", "mass_kg = \"heavy\"");
    assert!(err_of(&wrong_type).contains("mass_kg"));

    let zero_fs = SHIPPED.replace(
        "full_scale = [100.0, 100.0, 200.0,",
        "full_scale = [100.0, 100.0, 0.0,",
    );
    let e = err_of(&zero_fs);
    assert!(
        e.contains("calibration.full_scale[2]") && e.contains("> 0"),
        "{e}"
    );

    // Two equal rows: singular.
    let singular = SHIPPED.replace(
        "[ 0.0071,  0.9935, -0.0038, -0.0027,  0.0095, -0.0052]",
        "[ 1.0120, -0.0085,  0.0042,  0.0110, -0.0031,  0.0064]",
    );
    let e = err_of(&singular);
    assert!(
        e.contains("calibration.decoupling") && e.contains("invertible"),
        "{e}"
    );

    let short_row = SHIPPED.replace(
        "[ 0.0029, -0.0061,  0.0034,  0.0022, -0.0047,  0.9980]",
        "[ 0.0029, -0.0061,  0.0034,  0.0022, -0.0047]",
    );
    let e = err_of(&short_row);
    assert!(
        e.contains("calibration.decoupling[5]") && e.contains("6 entries"),
        "{e}"
    );

    let big_limit = SHIPPED.replace("count_limit = 16384", "count_limit = 40000");
    assert!(err_of(&big_limit).contains("calibration.count_limit"));

    let nyquist = SHIPPED.replace("cutoff_hz = 100.0", "cutoff_hz = 500.0");
    let e = err_of(&nyquist);
    assert!(
        e.contains("filter.cutoff_hz") && e.contains("Nyquist"),
        "{e}"
    );

    let no_samples = SHIPPED.replace("samples = 200", "samples = 0");
    assert!(err_of(&no_samples).contains("tare.samples"));

    let bad_com = SHIPPED.replace("com_m = [0.0, 0.0, 0.045]", "com_m = [0.0, nan, 0.045]");
    assert!(err_of(&bad_com).contains("payload.com_m[1]"));

    let neg_mass = SHIPPED.replace("mass_kg = 0.35", "mass_kg = -1.0");
    assert!(err_of(&neg_mass).contains("payload.mass_kg"));

    // Not TOML: an error about the whole file, at the line of the fault.
    let e = Jr3Config::from_toml_str("not toml [", "x.toml").unwrap_err();
    assert!(e.key.is_empty() && e.line == Some(1), "{e}");
}

#[test]
fn errors_point_at_the_line_of_the_key() {
    let line_of = |text: &str, needle: &str| {
        let at = text
            .find(needle)
            .unwrap_or_else(|| panic!("{needle} not in the text"));
        text[..at].matches('\n').count() + 1
    };
    let located = |text: &str, key: &str, needle: &str| {
        let e = Jr3Config::from_toml_str(text, "cfg/bad-jr3.toml").unwrap_err();
        assert_eq!(e.key, key, "{e}");
        assert_eq!(e.line, Some(line_of(text, needle)), "{e}");
        e
    };
    // Refused while parsing: not a number of seconds, a NaN rate, a
    // negative mass, a negative sample count.
    let text = SHIPPED.replace("stale_after_s = 0.02", "stale_after_s = nan");
    let e = located(&text, "status.stale_after_s", "stale_after_s = nan");
    assert!(e.message.contains("seconds"), "{e}");
    let text = SHIPPED.replace("sample_rate_hz = 1000.0", "sample_rate_hz = nan");
    located(&text, "filter.sample_rate_hz", "sample_rate_hz = nan");
    let text = SHIPPED.replace("mass_kg = 0.35", "mass_kg = -0.35");
    located(&text, "payload.mass_kg", "mass_kg = -0.35");
    let text = SHIPPED.replace("samples = 200", "samples = -200");
    located(&text, "tare.samples", "samples = -200");
    // Refused by a check after parsing: the key's line is looked up.
    let text = SHIPPED.replace("count_limit = 16384", "count_limit = 40000");
    located(&text, "calibration.count_limit", "count_limit = 40000");
    // An item of a list written over several lines: its own line.
    let text = SHIPPED.replace(
        "com_m = [0.0, 0.0, 0.045]",
        "com_m = [\n  0.0,\n  inf,\n  0.045,\n]",
    );
    located(&text, "payload.com_m[1]", "  inf,");
}
