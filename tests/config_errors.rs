//! Bad configuration: exit code 2, a message naming the file and the key, and no
//! shared memory left behind.

use crate::support;

use support::TempSystem;

fn service_body(extra: &str) -> String {
    format!("[[services]]\nname = \"source\"\nexe = \"/bin/true\"\n{extra}\n")
}

/// `reflex up` on the system's config fails with code 2 and a message that
/// starts with the file and names `key`.
fn assert_rejected(sys: &TempSystem, key: &str, also: &str) {
    let before = sys.shm_entries();
    for args in [
        &["up", "--no-record", "--duration", "1"][..],
        &["status"][..],
    ] {
        let out = sys.reflex(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        let want = format!("{}: {key}: ", sys.config.display());
        assert!(
            err.contains(&want),
            "{args:?}: message must name file and key `{want}`: {err}"
        );
        assert!(err.contains(also), "{args:?}: expected `{also}` in: {err}");
    }
    assert_eq!(
        sys.shm_entries(),
        before,
        "stale shared memory after a config error"
    );
    assert!(sys.shm_entries().is_empty());
}

#[test]
fn unknown_key_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-key", "realtime", &service_body("colour = \"red\""));
    assert_rejected(&sys, "services[0].colour", "unknown field `colour`");
}

#[test]
fn wrong_type_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-type", "realtime", &service_body("rate_hz = \"fast\""));
    assert_rejected(&sys, "services[0].rate_hz", "expected a number");
}

#[test]
fn negative_rate_is_rejected_with_file_and_key() {
    let sys = TempSystem::new("cfg-neg", "realtime", &service_body("rate_hz = -5"));
    assert_rejected(
        &sys,
        "services[0].rate_hz",
        "expected a positive rate in Hz, from 1e-9 to 1e9, got -5",
    );
}

#[test]
fn watchdog_bound_below_the_period_is_rejected() {
    let sys = TempSystem::new(
        "cfg-wd",
        "realtime",
        &service_body("rate_hz = 10.0\nwatchdog = { heartbeat_timeout_s = 0.05 }"),
    );
    assert_rejected(
        &sys,
        "services[0].watchdog.heartbeat_timeout_s",
        "expected more than",
    );
}

#[test]
fn bad_scenario_and_duration_are_usage_errors() {
    let sys = TempSystem::new("cfg-scn", "realtime", &service_body(""));
    let scenario = sys.dir.join("scenario.toml");
    std::fs::write(&scenario, "duration_s = \"long\"\n[world]\nanything = 1\n").unwrap();
    let out = sys.reflex(&[
        "up",
        "--no-record",
        "--scenario",
        scenario.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{}: duration_s: ", scenario.display())),
        "{err}"
    );
    let out = sys.reflex(&["up", "--no-record", "--duration", "-3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(sys.shm_entries().is_empty());
}

#[test]
fn up_help_documents_the_exit_codes() {
    let out = std::process::Command::new(support::reflex_exe())
        .args(["up", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for line in [
        "0  the run ended without a fault",
        "1  a fault was latched",
        "2  usage or configuration error",
        "3  another supervisor",
        "4  services did not all become healthy",
    ] {
        assert!(help.contains(line), "`{line}` missing from:\n{help}");
    }
}

// ---- The scenario, checked whole by `reflex up` before anything starts ----

/// The shipped slave site (config/system.toml from `[instances]` on, with
/// copies of the files its services read) and one more service that would
/// leave `spawned` in the system's directory if anything were started.
fn slave_site(tag: &str) -> TempSystem {
    let sys = support::shipped_system(tag, |services| services);
    let marker = sys.dir.join("spawned");
    let body = format!(
        "\n[[services]]\nname = \"marker\"\nexe = \"/bin/sh\"\nargs = [\"-c\", \"touch '{}'\"]\n",
        marker.display()
    );
    let mut text = std::fs::read_to_string(&sys.config).expect("system.toml");
    text.push_str(&body);
    std::fs::write(&sys.config, text).expect("system.toml");
    sys
}

/// One `reflex up --scenario FILE --no-record`: exit code, stderr, wall time
/// and the CPU time the process itself used (user + system, from wait4: a
/// process-level measure that a loaded machine does not inflate).
struct Up {
    code: Option<i32>,
    stderr: String,
    wall: std::time::Duration,
    cpu: std::time::Duration,
}

fn up_once(sys: &TempSystem, scenario: &std::path::Path) -> Up {
    let err_path = sys.dir.join("up.stderr");
    let err_file = std::fs::File::create(&err_path).expect("stderr file");
    let start = std::time::Instant::now();
    // Reaped by wait4 below, which also gives its resource usage.
    #[allow(clippy::zombie_processes)]
    let child = std::process::Command::new(support::reflex_exe())
        .arg("up")
        .arg("--config")
        .arg(&sys.config)
        .arg("--scenario")
        .arg(scenario)
        .arg("--no-record")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(err_file)
        .spawn()
        .expect("spawn reflex up");
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value for wait4 to overwrite.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: wait4 on our own unreaped child, with valid out-pointers; the
    // Child is not waited on afterwards.
    let pid = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    let wall = start.elapsed();
    assert_eq!(pid, child.id() as libc::pid_t, "wait4 failed");
    let tv = |t: libc::timeval| {
        std::time::Duration::from_secs(t.tv_sec as u64)
            + std::time::Duration::from_micros(t.tv_usec as u64)
    };
    Up {
        code: libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status)),
        stderr: std::fs::read_to_string(&err_path).unwrap_or_default(),
        wall,
        cpu: tv(usage.ru_utime) + tv(usage.ru_stime),
    }
}

/// 1-based line of the first line of `text` that starts with `start`.
fn line_starting(text: &str, start: &str) -> usize {
    text.lines()
        .position(|l| l.trim_start().starts_with(start))
        .unwrap_or_else(|| panic!("no line starts with `{start}`"))
        + 1
}

/// A shipped scenario with one misspelling: `reflex up` refuses it with exit
/// 2 and `file: key: ... (line N)`, within the 1 s, having started
/// nothing and left nothing in /dev/shm.
fn assert_misspelling_refused(tag: &str, edit: impl Fn(&str) -> String, key: &str, at: &str) {
    let sys = slave_site(tag);
    let text = edit(
        &std::fs::read_to_string(reflex_test_kit::repo::path(
            "config/scenarios/wall-contact.toml",
        ))
        .expect("wall-contact.toml"),
    );
    let scenario = sys.dir.join("misspelt.toml");
    std::fs::write(&scenario, &text).expect("write scenario");
    let up = up_once(&sys, &scenario);
    assert_eq!(up.code, Some(2), "{}", up.stderr);
    let want = format!("{}: {key}: ", scenario.display());
    assert!(
        up.stderr.contains(&want),
        "must name `{want}`: {}",
        up.stderr
    );
    let line = format!("(line {})", line_starting(&text, at));
    assert!(up.stderr.contains(&line), "must name {line}: {}", up.stderr);
    assert!(!up.stderr.contains("panicked"), "{}", up.stderr);
    // The bound is on the work done: 1 s of the process's own CPU.
    // Wall time only has to show that nothing waited for a service (the old
    // failure took the 20 s startup timeout); a loaded CI machine may stall
    // a short process for a while.
    assert!(
        up.cpu < std::time::Duration::from_secs(1),
        "CPU {:?}",
        up.cpu
    );
    assert!(
        up.wall < std::time::Duration::from_secs(5),
        "wall {:?}",
        up.wall
    );
    assert!(!sys.dir.join("spawned").exists(), "a service was started");
    assert!(sys.shm_entries().is_empty(), "{:?}", sys.shm_entries());
}

#[test]
fn misspelt_command_table_is_refused_before_anything_starts() {
    assert_misspelling_refused(
        "scn-cmds",
        |t| t.replace("[command]\n", "[commands]\n"),
        "commands",
        "[commands]",
    );
}

#[test]
fn misspelt_duration_in_a_lockstep_scenario_is_refused() {
    assert_misspelling_refused(
        "scn-dur",
        |t| {
            assert!(t.contains("clock = \"lockstep\""));
            t.replacen("duration_s = 9.0", "duraton_s = 9.0", 1)
        },
        "duraton_s",
        "duraton_s",
    );
}

#[test]
fn unknown_key_in_world_merlin_is_refused() {
    assert_misspelling_refused(
        "scn-merlin",
        |t| t.replace("initial_q_deg = ", "initial_q_degs = "),
        "world.merlin.initial_q_degs",
        "initial_q_degs",
    );
}

#[test]
fn unknown_key_in_world_surfaces_is_refused() {
    assert_misspelling_refused(
        "scn-surf",
        |t| t.replace("damping_ns_per_m = ", "dampin_ns_per_m = "),
        "world.surfaces[0].dampin_ns_per_m",
        "dampin_ns_per_m",
    );
}

#[test]
fn a_start_pose_outside_the_arms_limits_is_refused_with_its_line() {
    assert_misspelling_refused(
        "scn-limit",
        |t| {
            t.replace(
                "[0.0, -45.0, 30.0, 0.0, 45.0, 0.0]",
                "[0.0, -45.0, 30.0, 0.0, 95.0, 0.0]",
            )
        },
        "world.merlin.initial_q_deg[4]",
        "initial_q_deg",
    );
}

#[test]
fn a_bad_file_of_a_builtin_service_is_refused_before_anything_starts() {
    let sys = slave_site("scn-ctl");
    let control = sys.dir.join("control.toml");
    let text = std::fs::read_to_string(&control).expect("control.toml");
    std::fs::write(&control, text.replace("k_pose = ", "k_poze = ")).expect("control.toml");
    let up = up_once(
        &sys,
        &reflex_test_kit::repo::path("config/scenarios/wall-contact.toml"),
    );
    assert_eq!(up.code, Some(2), "{}", up.stderr);
    let want = format!("{}: slave.k_poze: ", control.display());
    assert!(
        up.stderr.contains(&want),
        "must name `{want}`: {}",
        up.stderr
    );
    assert!(!sys.dir.join("spawned").exists(), "a service was started");
    assert!(sys.shm_entries().is_empty());
}

// ---- Property: every mutation of every key of every shipped scenario ----

#[derive(Clone, Copy, Debug)]
enum Mutation {
    /// The key misspelt (an `x` appended).
    Rename,
    /// The value of another TOML type (number → string, string → number,
    /// array or table → number, boolean → string).
    Retype,
    /// A number replaced by NaN.
    Nan,
}

/// A step into a TOML tree: a key of a table or an index of an array.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// Every (path, mutation) of `value`, in document-independent but
/// deterministic order (tables iterate sorted).
fn mutations(table: &toml::Table) -> Vec<(Vec<Step>, Mutation)> {
    fn walk(v: &toml::Value, path: &mut Vec<Step>, out: &mut Vec<(Vec<Step>, Mutation)>) {
        let keyed = matches!(path.last(), Some(Step::Key(_)));
        if keyed {
            out.push((path.clone(), Mutation::Rename));
        }
        out.push((path.clone(), Mutation::Retype));
        match v {
            toml::Value::Integer(_) | toml::Value::Float(_) => {
                out.push((path.clone(), Mutation::Nan));
            }
            toml::Value::Table(t) => {
                for (k, v) in t {
                    path.push(Step::Key(k.clone()));
                    walk(v, path, out);
                    path.pop();
                }
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    path.push(Step::Index(i));
                    walk(v, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    for (k, v) in table {
        let mut path = vec![Step::Key(k.clone())];
        walk(v, &mut path, &mut out);
    }
    out
}

/// `table` with `m` applied at `path`.
fn mutate(table: &toml::Table, path: &[Step], m: Mutation) -> toml::Table {
    fn slot<'a>(v: &'a mut toml::Value, step: &Step) -> &'a mut toml::Value {
        match (v, step) {
            (toml::Value::Table(t), Step::Key(k)) => t.get_mut(k).expect("key"),
            (toml::Value::Array(a), Step::Index(i)) => &mut a[*i],
            _ => panic!("path leaves the tree"),
        }
    }
    let mut root = toml::Value::Table(table.clone());
    let (last, parents) = path.split_last().expect("non-empty path");
    let mut parent = &mut root;
    for step in parents {
        parent = slot(parent, step);
    }
    match m {
        Mutation::Rename => {
            let (toml::Value::Table(t), Step::Key(k)) = (parent, last) else {
                panic!("rename of a non-key");
            };
            let v = t.remove(k).expect("key");
            t.insert(format!("{k}x"), v);
        }
        Mutation::Retype => {
            let v = slot(parent, last);
            *v = match v {
                toml::Value::Integer(_) | toml::Value::Float(_) => "x".into(),
                toml::Value::Boolean(b) => b.to_string().into(),
                toml::Value::String(_) | toml::Value::Array(_) | toml::Value::Table(_) => {
                    toml::Value::Integer(1)
                }
                toml::Value::Datetime(_) => toml::Value::Integer(1),
            };
        }
        Mutation::Nan => *slot(parent, last) = toml::Value::Float(f64::NAN),
    }
    let toml::Value::Table(t) = root else {
        unreachable!("the root stays a table")
    };
    t
}

fn shipped_scenarios() -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(reflex_test_kit::repo::path("config/scenarios"))
        .expect("config/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    assert!(v.len() >= 5, "{v:?}");
    v
}

/// Every mutant of every shipped scenario is refused by the schema (library
/// level, all of them), and a deterministic sample of them by `reflex up`
/// itself: exit 2, stderr naming the mutant file, no panic. Spawning the
/// whole set (~1000 runs) would take minutes on CI's 2 cores; the sample
/// covers each mutation kind in every file.
#[test]
fn every_mutation_of_a_shipped_scenario_is_refused_and_named() {
    let arm_path = reflex_test_kit::repo::path("config/arms/merlin.toml");
    let arm = reflex_kinematics::ArmSpec::from_toml_str(
        &std::fs::read_to_string(&arm_path).expect("arm file"),
        &arm_path.display().to_string(),
    )
    .expect("arm file");
    let sys = slave_site("scn-prop");
    let mut total = 0;
    let mut sampled = Vec::new();
    for path in shipped_scenarios() {
        let text = std::fs::read_to_string(&path).expect("scenario");
        let table: toml::Table = toml::from_str(&text).expect("shipped scenario is TOML");
        // The unmutated file is valid: every refusal below is the mutation's.
        let s = reflex_scenario::Scenario::from_toml_str(&text, &path).expect("valid");
        s.check_arm(&arm).expect("inside the limits");
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        for (i, (steps, m)) in mutations(&table).into_iter().enumerate() {
            let mutant = toml::to_string(&mutate(&table, &steps, m)).expect("serializes");
            let file = sys.dir.join(format!("{stem}-mutant-{i}.toml"));
            let refused = reflex_scenario::Scenario::from_toml_str(&mutant, &file)
                .and_then(|s| s.check_arm(&arm));
            let e = match refused {
                Ok(()) => panic!("{stem}: {m:?} at {steps:?} accepted:\n{mutant}"),
                Err(e) => e,
            };
            assert_eq!(e.file, file, "{e}");
            total += 1;
            // One in 17: co-prime with the mutation kinds' cycle of 3, so
            // each kind is sampled in every file.
            if i % 17 == 0 {
                std::fs::write(&file, &mutant).expect("write mutant");
                sampled.push((file, steps, m));
            }
        }
    }
    assert!(total > 500, "only {total} mutations");
    for (file, steps, m) in &sampled {
        // A fresh prefix for every run.
        let fresh = slave_site("scn-mut");
        let up = up_once(&fresh, file);
        let err = &up.stderr;
        assert_eq!(up.code, Some(2), "{m:?} at {steps:?}: {err}");
        assert!(
            err.contains(&format!("{}: ", file.display())),
            "{m:?} at {steps:?}: must name the file: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!fresh.dir.join("spawned").exists());
        assert!(fresh.shm_entries().is_empty());
    }
    assert!(sampled.len() >= 30, "only {} sampled", sampled.len());
}
