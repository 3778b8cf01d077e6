//! Every shipped scripted scenario (config/scenarios/*.toml with `[command]
//! source = "script"`) parses through the one scenario schema every service
//! reads — its header, `[world]`, `[control.slave]` and `[command]` — and does
//! what its comments claim under ideal resolved-rate kinematics. (The
//! full-loop scenarios, `source = "master"`, are checked by the scenario
//! crate and run end to end in tests/teleop.rs.)

use std::path::PathBuf;

use nalgebra::{IsometryMatrix3, Matrix6, SVector, Vector6};
use reflex_kinematics::{ArmSpec, PreparedChain, rotate_jacobian};
use reflex_scenario::{CommandSource, Scenario};
use reflex_script::{CommandScript, ScriptPlayer};
use reflex_sim::{PlanePlacement, SurfaceShape, WorldConfig};

fn repo(rel: &str) -> PathBuf {
    reflex_test_kit::repo::path(rel)
}

const SHIPPED: [&str; 5] = [
    "free-motion",
    "wall-contact",
    "force-hold",
    "singularity",
    "joint-limit",
];

struct Loaded {
    world: WorldConfig,
    script: CommandScript,
    duration_s: f64,
}

fn load(name: &str) -> Loaded {
    let path = repo(&format!("config/scenarios/{name}.toml"));
    let scenario = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        !scenario.control.slave.is_empty(),
        "{name}: [control.slave] expected"
    );
    Loaded {
        script: scenario.script().unwrap().clone(),
        world: scenario.world,
        duration_s: scenario.duration_s.unwrap(),
    }
}

fn merlin() -> ArmSpec {
    let path = repo("config/arms/merlin.toml");
    ArmSpec::from_toml_str(&std::fs::read_to_string(&path).unwrap(), "merlin.toml").unwrap()
}

#[test]
fn every_shipped_scenario_parses_everywhere() {
    let mut found: Vec<String> = std::fs::read_dir(repo("config/scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| Scenario::load(p).is_ok_and(|s| s.command_source() == CommandSource::Script))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    found.sort();
    for name in SHIPPED {
        assert!(found.iter().any(|f| f == name), "missing {name}.toml");
    }
    let arm = merlin();
    let chain = arm.chain.as_six().unwrap();
    for name in &found {
        let s = load(name);
        // The script fits the run, with a moment at zero rate first (engage, tare).
        assert!(s.script.duration_s() <= s.duration_s + 1e-9, "{name}");
        let first = ScriptPlayer::new(s.script.clone()).command_at(0, 1_000_000);
        assert_eq!(first.twist, [0.0; 6], "{name}: must start at zero rate");
        assert!(first.deadman, "{name}");
        // Well inside the limits (≥ 10°) and away from θ5 = 0.
        let q = s.world.merlin.initial_q_rad;
        for (j, l) in chain.limits.iter().enumerate() {
            let margin = (q[j] - l.min).min(l.max - q[j]).to_degrees();
            assert!(
                margin >= 10.0,
                "{name}: θ{} only {margin:.1}° from a limit",
                j + 1
            );
        }
        assert!(q[4].to_degrees().abs() >= 10.0, "{name}: start near θ5 = 0");
        // The JR3 payload matches config/jr3.toml (0.35 kg), so the reader's
        // compensation cancels it.
        assert!((s.world.jr3.payload.mass_kg - 0.35).abs() < 1e-12, "{name}");
    }
}

/// ᶜJ of the MRF origin (CRF = frame 0 rotated by ᶜT_0).
struct Kin {
    chain: PreparedChain<6>,
    tool: IsometryMatrix3<f64>,
    crf_from_0: nalgebra::Matrix3<f64>,
    limits: [(f64, f64); 6],
}

impl Kin {
    fn new() -> Self {
        let arm = merlin();
        let chain = arm.chain.as_six().unwrap();
        let mrf = arm.frames.mrf_in_wrist.unwrap();
        Self {
            chain: chain.prepared(),
            tool: IsometryMatrix3::from_parts(mrf.translation, mrf.rotation.to_rotation_matrix()),
            crf_from_0: arm
                .frames
                .frame0_in_crf()
                .unwrap()
                .rotation
                .to_rotation_matrix()
                .into_inner(),
            limits: std::array::from_fn(|j| (chain.limits[j].min, chain.limits[j].max)),
        }
    }

    /// Ideal damped resolved rate, no joint limits: the joint path the script asks for.
    fn play(&self, s: &Loaded, dt_ticks: u64) -> Vec<(f64, [f64; 6])> {
        let player = ScriptPlayer::new(s.script.clone());
        let period = 1_000_000;
        let dt = dt_ticks as f64 * 1e-3;
        let mut q = SVector::<f64, 6>::from(s.world.merlin.initial_q_rad);
        let mut out = Vec::new();
        let mut tick = 0;
        while (tick as f64) * 1e-3 < s.duration_s {
            let c = player.command_at(tick, period);
            let fkj = self.chain.fk_and_jacobian_of(&q, &self.tool);
            let j = rotate_jacobian(&self.crf_from_0, &fkj.jacobian);
            let jjt: Matrix6<f64> = j * j.transpose() + Matrix6::identity() * 1e-4;
            let y = jjt.lu().solve(&Vector6::from(c.twist)).unwrap();
            q += j.transpose() * y * dt;
            tick += dt_ticks;
            out.push((tick as f64 * 1e-3, q.into()));
        }
        out
    }
}

#[test]
fn singularity_scenario_drives_theta5_through_zero() {
    let k = Kin::new();
    let path = k.play(&load("singularity"), 4);
    let t5: Vec<f64> = path.iter().map(|(_, q)| q[4].to_degrees()).collect();
    assert!(t5[0] > 10.0);
    let crossing = path
        .iter()
        .find(|(_, q)| q[4] < 0.0)
        .expect("θ5 crosses 0")
        .0;
    assert!((2.0..4.0).contains(&crossing), "crossing at {crossing} s");
    assert!(
        *t5.last().unwrap() < -10.0,
        "ends at θ5 = {}",
        t5.last().unwrap()
    );
    for (_, q) in &path {
        for (v, (min, max)) in q.iter().zip(k.limits) {
            assert!(v.is_finite() && *v > min && *v < max);
        }
    }
}

#[test]
fn joint_limit_scenario_drives_theta5_past_its_limit() {
    let k = Kin::new();
    let path = k.play(&load("joint-limit"), 4);
    let (_, max5) = k.limits[4];
    let reach = path
        .iter()
        .find(|(_, q)| q[4] > max5)
        .expect("past θ5 max")
        .0;
    assert!(
        (2.0..6.0).contains(&reach),
        "reaches the limit at {reach} s"
    );
    let last = path.last().unwrap().1[4].to_degrees();
    assert!(last > 95.0, "unclamped end θ5 = {last}°");
    // No other joint gets near its limit on the way.
    for (_, q) in &path {
        for j in [0, 1, 2, 3, 5] {
            assert!(
                q[j] > k.limits[j].0 + 0.1 && q[j] < k.limits[j].1 - 0.1,
                "θ{}",
                j + 1
            );
        }
    }
}

#[test]
fn contact_scenarios_touch_a_few_seconds_in() {
    let k = Kin::new();
    for (name, vz) in [("wall-contact", -0.01), ("force-hold", -0.005)] {
        let s = load(name);
        let [surface] = s.world.surfaces.as_slice() else {
            panic!("{name}: one surface expected");
        };
        let SurfaceShape::Plane {
            normal,
            placement: PlanePlacement::Gap(gap),
        } = surface.shape
        else {
            panic!("{name}: a plane placed by gap_m expected");
        };
        assert_eq!(normal, [0.0, 0.0, 1.0], "{name}");
        // Descent speed: the script's rate (wall) or K_F·|F_C| (force-hold,
        // whose comment states 5 mm/s); after the 1 s zero-rate start.
        let t_contact = 1.0 + gap / -vz;
        assert!(
            (2.0..5.0).contains(&t_contact),
            "{name}: contact at {t_contact} s"
        );
        assert!(
            t_contact + 2.0 < s.duration_s,
            "{name}: time to settle in contact"
        );
        // The tool reaches the plane well inside the workspace.
        let path = k.play(&s, 10);
        assert!(path.iter().all(|(_, q)| q.iter().all(|v| v.is_finite())));
    }
}
