//! The error shapes every config file gets.

use serde::Deserialize;

use crate::{ConfigError, Deg, Document, Hz, MAX_SECONDS, Name, Positive, Seconds};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    duration_s: Option<Seconds>,
    #[serde(default)]
    world: World,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct World {
    #[serde(default)]
    surfaces: Vec<Surface>,
    rate_hz: Option<Hz>,
    q_deg: Option<[Deg; 2]>,
    name: Option<Name>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Surface {
    stiffness: Positive,
}

fn parse(text: &str) -> Result<File, ConfigError> {
    Document::new("s.toml", text).parse()
}

#[test]
fn unknown_top_level_key_names_key_and_line() {
    let e = parse("\n\nduraton_s = 1.0\n").unwrap_err();
    assert_eq!(e.key, "duraton_s");
    assert_eq!(e.line, Some(3));
    let shown = e.to_string();
    assert!(
        shown.starts_with("s.toml: duraton_s: unknown field `duraton_s`"),
        "{shown}"
    );
    assert!(shown.ends_with("(line 3)"), "{shown}");
}

#[test]
fn misspelt_table_names_the_table() {
    let e = parse("[wrold]\nx = 1\n").unwrap_err();
    assert_eq!(e.key, "wrold");
    assert_eq!(e.line, Some(1));
}

#[test]
fn unknown_key_in_array_of_tables_has_its_index() {
    let e = parse("[[world.surfaces]]\nstiffness = 1.0\n[[world.surfaces]]\nstiffnes = 2.0\n")
        .unwrap_err();
    assert_eq!(e.key, "world.surfaces[1].stiffnes");
    assert_eq!(e.line, Some(4));
}

#[test]
fn newtype_checks_carry_the_parsers_location() {
    let e = parse("[[world.surfaces]]\nstiffness = -1.0\n").unwrap_err();
    assert_eq!(e.key, "world.surfaces[0].stiffness");
    assert_eq!(e.line, Some(2));
    assert!(
        e.message.contains("expected a positive number, got -1"),
        "{e}"
    );

    let e = parse("duration_s = nan\n").unwrap_err();
    assert_eq!(e.key, "duration_s");
    assert!(e.message.contains("positive number of seconds"), "{e}");

    let e = parse("[world]\nrate_hz = 0\n").unwrap_err();
    assert_eq!(e.key, "world.rate_hz");

    let e = parse("[world]\nname = \"Bad_Name\"\n").unwrap_err();
    assert_eq!(e.key, "world.name");
    assert!(e.message.contains("a-z, 0-9"), "{e}");
}

#[test]
fn an_array_elements_error_names_the_element() {
    let e = parse("[world]\nq_deg = [0.0,\n  nan]\n").unwrap_err();
    assert_eq!(e.key, "world.q_deg[1]");
    assert_eq!(e.line, Some(3));
    assert!(e.message.contains("finite number of degrees"), "{e}");
    let e = parse("[world]\nq_deg = [0.0, \"x\"]\n").unwrap_err();
    assert_eq!(e.key, "world.q_deg[1]");
    assert!(e.message.contains("expected a number"), "{e}");
    // A crate's own checked number gets the same location.
    #[derive(Debug, Deserialize)]
    struct Gains {
        k: [Small; 3],
    }
    #[derive(Debug)]
    struct Small(f64);
    impl<'de> Deserialize<'de> for Small {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            crate::units::checked_number(d, |v| {
                if v.abs() < 1.0 {
                    Ok(Small(v))
                } else {
                    Err(format!("expected |k| < 1, got {v}"))
                }
            })
        }
    }
    let e = Document::new("g.toml", "k = [0.5, 0, 2]\n")
        .parse::<Gains>()
        .unwrap_err();
    assert_eq!(e.key, "k[2]");
    assert_eq!(e.message, "expected |k| < 1, got 2");
    let g: Gains = Document::new("g.toml", "k = [0.5, 0, -0.25]\n")
        .parse()
        .unwrap();
    assert_eq!(g.k.map(|s| s.0), [0.5, 0.0, -0.25]);
}

#[test]
fn wrong_type_reads_in_toml_terms() {
    let e = parse("duration_s = \"long\"\n").unwrap_err();
    assert_eq!(e.key, "duration_s");
    assert!(e.message.contains("expected a number"), "{e}");
}

#[test]
fn units_convert_to_si_and_integers_are_numbers() {
    let f = parse("duration_s = 2\n[world]\nq_deg = [90, -180.0]\nrate_hz = 250\n").unwrap();
    assert_eq!(f.duration_s.unwrap().get(), 2.0);
    let q = f.world.q_deg.unwrap();
    assert!((q[0].rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    assert!((q[1].deg() + 180.0).abs() < 1e-12);
    assert_eq!(
        f.world.rate_hz.unwrap().period(),
        std::time::Duration::from_millis(4)
    );
    assert!(f.world.surfaces.is_empty() && f.world.name.is_none());
    let f = parse("[[world.surfaces]]\nstiffness = 3\n[world]\nname = \"a-1\"\n");
    let w = f.unwrap().world;
    assert_eq!(w.surfaces[0].stiffness.get(), 3.0);
    assert_eq!(w.name.unwrap().as_str(), "a-1");
}

#[test]
fn semantic_errors_find_their_line() {
    let doc = Document::new(
        "s.toml",
        "duration_s = 1.0\n\n[[world.surfaces]]\nstiffness = 1.0\n[[world.surfaces]]\nstiffness = 2.0\n",
    );
    let e = doc.error("world.surfaces[1].stiffness", "too stiff");
    assert_eq!(e.line, Some(6));
    assert_eq!(
        e.to_string(),
        "s.toml: world.surfaces[1].stiffness: too stiff (line 6)"
    );
    // An omitted key points at its deepest present ancestor.
    assert_eq!(doc.line_of("world.surfaces[1].damping"), Some(5));
    assert_eq!(doc.line_of("world.surfaces[0]"), Some(3));
    assert_eq!(doc.line_of("nothing.here"), None);
}

#[test]
fn sub_table_errors_are_rebased() {
    let doc = Document::new("s.toml", "[control.slave]\n\nk_rate = [1.0]\n");
    let inner = ConfigError::new("(control.slave)", "k_rate", "expected 6 values");
    let e = doc.locate(inner, "control.slave");
    assert_eq!(e.file, std::path::PathBuf::from("s.toml"));
    assert_eq!(e.key, "control.slave.k_rate");
    assert_eq!(e.line, Some(3));
}

#[test]
fn syntax_errors_have_a_line() {
    let e = parse("duration_s = = 1\n").unwrap_err();
    assert_eq!(e.line, Some(1));
}

#[test]
fn unreadable_file_names_the_file() {
    let e = Document::read("/nonexistent/x.toml").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/x.toml: cannot read:"),
        "{e}"
    );
}

#[test]
fn spans_and_rates_too_large_for_a_duration_are_refused_by_key() {
    // Found by the system.toml property test: 1e300 s made the runtime's
    // Duration conversion panic instead of naming the key.
    let e = parse("duration_s = 1e300\n").unwrap_err();
    assert_eq!((e.key.as_str(), e.line), ("duration_s", Some(1)), "{e}");
    assert!(e.message.contains("at most 1e9"), "{e}");
    let e = parse("[world]\nrate_hz = 1e-300\n").unwrap_err();
    assert_eq!(e.key, "world.rate_hz", "{e}");
    let e = parse("[world]\nrate_hz = 1e300\n").unwrap_err();
    assert_eq!(e.key, "world.rate_hz", "{e}");
    assert!(Seconds::new(MAX_SECONDS).unwrap().duration() > std::time::Duration::ZERO);
    assert!(Hz::new(1.0 / MAX_SECONDS).is_ok() && Hz::new(MAX_SECONDS).is_ok());
}
