//! Start-up checks: the link-rate budget, and config errors naming the file
//! and the key.

use std::path::{Path, PathBuf};

use reflex_merlin_link::setup::{LinkArgs, LinkFiles, check_rate, load};

fn repo_config(rel: &str) -> PathBuf {
    reflex_test_kit::repo::config_path(rel)
}

fn shipped() -> LinkFiles {
    LinkFiles {
        link: repo_config("merlin-link.toml"),
        control: repo_config("control.toml"),
        arm: repo_config("arms/merlin.toml"),
    }
}

/// A scratch directory unique to this test process and `name`.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("t-merlin-link-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

#[test]
fn a_rate_above_the_baud_capacity_is_refused_with_the_arithmetic() {
    let e = check_rate(115_200, 1000.0, "config/merlin-link.toml")
        .expect_err("1000 Hz does not fit 115200 baud");
    let msg = e.to_string();
    for part in [
        "rate_hz = 1000",
        "config/merlin-link.toml: port.baud = 115200",
        "355.9 %",
        "41 bytes per cycle servo→host",
        "33 host→servo",
        "10 bits per byte",
        "limit is 90 %",
        "at most 252.9 Hz",
    ] {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
    let ok = check_rate(115_200, 250.0, "x").expect("250 Hz fits");
    assert!((ok.load - 0.8898).abs() < 1e-3, "{ok:?}");
    assert!(check_rate(460_800, 1000.0, "x").is_ok());
    // The same through the file loader, with the shipped files.
    let e = load(&shipped(), None, 1000.0).expect_err("refused at start-up");
    assert!(e.to_string().contains("at most 252.9 Hz"), "{e}");
}

#[test]
fn the_shipped_files_load_with_scenario_overrides() {
    let setup = load(&shipped(), None, 250.0).expect("shipped files load");
    assert_eq!(setup.period_ns, 4_000_000);
    assert_eq!(setup.link.baud, 115_200);
    let dir = scratch("overrides");
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        "[control.slave]\nk_force = [0.001, 0.001, 0.001, 0.02, 0.02, 0.02]\n",
    )
    .expect("write");
    let setup = load(&shipped(), Some(&scenario), 250.0).expect("overrides apply");
    assert_eq!(setup.controller.config().k_force[0], 0.001);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn config_errors_name_the_file_and_the_key() {
    let dir = scratch("errors");
    let bad_link = dir.join("merlin-link.toml");
    std::fs::write(&bad_link, "[port]\nbaud = -5\n").expect("write");
    let files = LinkFiles {
        link: bad_link.clone(),
        ..shipped()
    };
    let msg = load(&files, None, 250.0).expect_err("bad baud").to_string();
    assert!(
        msg.contains(&bad_link.display().to_string()) && msg.contains("port.baud"),
        "{msg}"
    );

    let bad_control = dir.join("control.toml");
    let text = std::fs::read_to_string(repo_config("control.toml")).expect("read");
    let text = text.replacen("k_rate = [1.0,", "k_rate = [-1.0,", 1);
    std::fs::write(&bad_control, text).expect("write");
    let files = LinkFiles {
        control: bad_control.clone(),
        ..shipped()
    };
    let msg = load(&files, None, 250.0).expect_err("bad gain").to_string();
    assert!(
        msg.contains(&bad_control.display().to_string()) && msg.contains("slave.k_rate[0]"),
        "{msg}"
    );

    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, "[control.slave]\nk_pose = [1.0, 2.0]\n").expect("write");
    let msg = load(&shipped(), Some(&scenario), 250.0)
        .expect_err("bad override")
        .to_string();
    assert!(
        msg.contains(&scenario.display().to_string()) && msg.contains("k_pose"),
        "{msg}"
    );

    let missing = dir.join("nope.toml");
    let files = LinkFiles {
        arm: missing.clone(),
        ..shipped()
    };
    let msg = format!("{:#}", load(&files, None, 250.0).expect_err("missing arm"));
    assert!(msg.contains(&missing.display().to_string()), "{msg}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn arguments_and_default_files() {
    let args = LinkArgs::parse(&["--link=a.toml".into(), "--arm".into(), "b.toml".into()])
        .expect("parses");
    let files = args.files(Path::new("/etc/reflex/system.toml"), "merlin");
    assert_eq!(files.link, PathBuf::from("a.toml"));
    assert_eq!(files.arm, PathBuf::from("b.toml"));
    assert_eq!(files.control, PathBuf::from("/etc/reflex/control.toml"));
    let files = LinkArgs::default().files(Path::new("cfg/system.toml"), "merlin");
    assert_eq!(files.link, PathBuf::from("cfg/merlin-link.toml"));
    assert_eq!(files.arm, PathBuf::from("cfg/arms/merlin.toml"));
    let e = LinkArgs::parse(&["--bogus".into()]).expect_err("unknown");
    assert!(e.to_string().contains("--bogus"));
    let e = LinkArgs::parse(&["--control".into()]).expect_err("no value");
    assert!(e.to_string().contains("--control"));
}
