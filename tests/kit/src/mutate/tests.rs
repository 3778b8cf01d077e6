use super::*;

const TEXT: &str = "# comment\nname = \"arm\" # trailing\n\n[port]\nbaud = 115200\nrate = 2.5\nlist = [\n  1, 2,\n]\n";

#[test]
fn each_edit_lands_where_it_says() {
    let m = mutate(TEXT, Edit::DuplicateKey, 1).expect("applies");
    assert_eq!(
        (m.line, m.key.as_str(), m.table.as_str()),
        (6, "baud", "port")
    );
    assert_eq!(m.text.lines().nth(5), Some("baud = 115200"));

    let m = mutate(TEXT, Edit::MisspellKey, 2).expect("applies");
    assert_eq!(m.text.lines().nth(5), Some("ratee = 2.5"));
    assert_eq!((m.line, m.key.as_str()), (6, "ratee"));

    let m = mutate(TEXT, Edit::NumberToString, 0).expect("applies");
    assert_eq!(m.text.lines().nth(4), Some("baud = \"115200\""));
    let m = mutate(TEXT, Edit::NumberToHuge, 0).expect("applies");
    assert_eq!(m.text.lines().nth(4), Some("baud = 9223372036854775807"));
    let m = mutate(TEXT, Edit::NumberToHuge, 1).expect("applies");
    assert_eq!(m.text.lines().nth(5), Some("rate = 1e300"));
    let m = mutate(TEXT, Edit::NumberToNegative, 1).expect("applies");
    assert_eq!(m.text.lines().nth(5), Some("rate = -2.5"));
    let m = mutate(TEXT, Edit::NumberToNan, 1).expect("applies");
    assert_eq!(m.text.lines().nth(5), Some("rate = nan"));

    // The list's lines are not assignments; only name, baud, rate are.
    let keys: Vec<String> = (0..3)
        .map(|p| mutate(TEXT, Edit::MisspellKey, p).expect("applies").key)
        .collect();
    assert_eq!(keys, ["namee", "baudd", "ratee"]);
    assert_eq!(
        mutate(TEXT, Edit::MisspellKey, 3).map(|m| m.key),
        Some("namee".to_owned())
    );

    let m = mutate(TEXT, Edit::DropLine, 0).expect("applies");
    assert_eq!(m.text.lines().nth(1), Some(""));
    let m = mutate(TEXT, Edit::Truncate, 12).expect("applies");
    assert_eq!(m.text, "# comment\nna");
    assert_eq!(m.line, 2);
    assert_eq!(mutate("# only\n", Edit::NumberToNan, 0), None);
}

#[test]
fn the_property_refuses_what_it_should() {
    let file = Path::new("a.toml");
    let m = mutate(TEXT, Edit::DuplicateKey, 1).expect("applies");
    let ok = Rejection {
        file,
        key: "port.baud",
        line: Some(6),
        message: "duplicate key",
        display: "a.toml: port.baud: duplicate key (line 6)",
    };
    assert_eq!(
        check_rejection(file, &m.text, Some(&m), &[], Some(ok)),
        Ok(())
    );
    assert!(check_rejection(file, &m.text, Some(&m), &[], None).is_err());
    let elsewhere = Rejection {
        key: "name",
        line: Some(2),
        display: "a.toml: name: duplicate key (line 2)",
        ..ok
    };
    assert!(check_rejection(file, &m.text, Some(&m), &[], Some(elsewhere)).is_err());
    let nowhere = Rejection {
        key: "",
        line: None,
        display: "a.toml: duplicate key",
        ..ok
    };
    assert!(check_rejection(file, TEXT, None, &[], Some(nowhere)).is_err());
    let other_file = Rejection {
        file: Path::new("b.toml"),
        ..ok
    };
    assert!(check_rejection(file, TEXT, None, &[], Some(other_file)).is_err());
    let m = mutate(TEXT, Edit::MisspellKey, 1).expect("applies");
    assert_eq!(
        check_rejection(file, &m.text, Some(&m), &["port"], None),
        Ok(())
    );
}

#[test]
fn tomlish_text_uses_the_vocabulary() {
    let words = vocabulary(TEXT);
    assert!(words.contains(&"baud".to_owned()) && words.contains(&"port".to_owned()));
    let at = words.iter().position(|w| w == "baud").expect("present") + 30;
    assert_eq!(tomlish(&words, &[at, 0, 16]), "baud = 1");
}
