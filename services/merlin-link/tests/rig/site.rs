//! The closed loop of the slave site: the simulated Merlin (`SlaveWorld`:
//! servo CPU, joint dynamics, contact, JR3) ↔ [`Wire`] ↔ `LinkCore`
//! (protocol + Fig. 7 controller), with the JR3 pipeline and the scripted
//! operator in between.
//!
//! Per 1 kHz tick k:
//! 1. `world.step(host bytes of the last link cycle, ..)` — the sim at step
//!    k consumes what the link wrote at its last link tick ≤ k − 1;
//! 2. JR3 pipeline on the raw counts of tick k → F_M (CRF), with ᶜT_M from
//!    the link's last state (as jr3-reader does), else from the truth;
//! 3. the script's command of tick k;
//! 4. on link ticks (k % 4 == 0) `link.step(now = k · 1 ms, servo bytes of
//!    ticks (k − 4, k], inputs)` → host bytes for the next world steps.
//!
//! Everything a test asserts comes from `sim/truth` ([`Sample::truth`]),
//! the JR3 output or the link's published state — never from wall time.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};
use reflex_control::{OperatorCommand, SlaveConfig, SlaveInputs};
use reflex_jr3::{Jr3Config, Jr3Frames, Jr3Pipeline, Jr3Sample};
use reflex_merlin_link::{LinkCore, LinkFault, LinkOutputs, LinkPhase};
use reflex_merlin_proto::LinkConfig;
use reflex_msgs::{SlaveState, TeleopMode};
use reflex_script::{CommandScript, ScriptCommand, ScriptPlayer};
use reflex_sim::{SlaveTruth, SlaveWorld, WorldConfig, WorldOutputs};

use super::{Wire, control_config, link_core, read};
// What the closed-loop tests use of the shared part, with this module's glob.
pub use super::{LINK_EVERY, TICK_NS, merlin};

/// A state older than this many ticks is not used for the JR3 pose
/// (jr3-reader's `PoseSource::max_age_ticks` of the same meaning).
const POSE_MAX_AGE_TICKS: u64 = 2 * LINK_EVERY;

/// A scenario file as a TOML document that a test may edit before the
/// rig hands its text to the services' parsers.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub origin: String,
    pub doc: toml::Table,
}

fn table<'a>(t: &'a mut toml::Table, key: &str) -> &'a mut toml::Table {
    t.entry(key)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .unwrap_or_else(|| panic!("scenario key `{key}` is not a table"))
}

impl Scenario {
    /// `config/scenarios/<name>.toml`, as shipped.
    pub fn shipped(name: &str) -> Self {
        let (text, origin) = read(&format!("config/scenarios/{name}.toml"));
        Self::from_str(&text, &origin)
    }

    pub fn from_str(text: &str, origin: &str) -> Self {
        let doc = text
            .parse::<toml::Table>()
            .unwrap_or_else(|e| panic!("{origin}: {e}"));
        Self {
            origin: origin.to_owned(),
            doc,
        }
    }

    pub fn text(&self) -> String {
        toml::to_string(&self.doc).expect("a TOML table serialises")
    }

    pub fn duration_s(&self) -> f64 {
        self.doc
            .get("duration_s")
            .and_then(toml::Value::as_float)
            .expect("scenario has duration_s")
    }

    /// `[world.merlin.servo] bandwidth_rad_s` (the PID gains derive from it).
    pub fn set_servo_bandwidth(&mut self, rad_s: f64) {
        let servo = table(table(table(&mut self.doc, "world"), "merlin"), "servo");
        servo.insert("bandwidth_rad_s".into(), toml::Value::Float(rad_s));
    }

    /// `[[world.surfaces]][index].stiffness_n_per_m`.
    pub fn set_wall_stiffness(&mut self, index: usize, n_per_m: f64) {
        let surfaces = table(&mut self.doc, "world")
            .get_mut("surfaces")
            .and_then(toml::Value::as_array_mut)
            .expect("scenario has [[world.surfaces]]");
        let s = surfaces[index]
            .as_table_mut()
            .expect("a surface is a table");
        s.insert("stiffness_n_per_m".into(), toml::Value::Float(n_per_m));
    }

    /// Replaces `[[command.segment]]` by `segments` (TOML tables).
    pub fn set_segments(&mut self, segments: &str) {
        let parsed: toml::Table = segments.parse().expect("segment TOML parses");
        let command = table(&mut self.doc, "command");
        command.insert(
            "segment".into(),
            parsed
                .get("segment")
                .cloned()
                .expect("segments given as [[segment]]"),
        );
    }

    /// `[control.slave]` key override.
    pub fn set_control(&mut self, key: &str, value: toml::Value) {
        let slave = table(table(&mut self.doc, "control"), "slave");
        slave.insert(key.into(), value);
    }
}

/// Everything one tick produced.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub k: u64,
    /// `sim/truth` of tick k (state at the end of the tick).
    pub truth: SlaveTruth,
    /// F_M: the JR3 reader's CRF wrench (exerted on the environment).
    pub f_m: Vector6<f64>,
    pub jr3_status: u32,
    pub command: ScriptCommand,
    /// The link's state (`slave/<slave>/state`) on link ticks.
    pub state: Option<SlaveState>,
    /// A link fault latched in this link cycle.
    pub fault: Option<LinkFault>,
    pub phase: Option<LinkPhase>,
}

impl Sample {
    /// End of the tick, s (the truth's time).
    pub fn t(&self) -> f64 {
        self.truth.time_ns as f64 * 1e-9
    }

    pub fn position(&self) -> Vector3<f64> {
        Vector3::from(self.truth.mrf_position_crf)
    }

    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::from(self.truth.mrf_velocity_crf)
    }

    pub fn orientation(&self) -> UnitQuaternion<f64> {
        let [x, y, z, w] = self.truth.mrf_orientation_crf;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }

    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.position()), self.orientation())
    }

    /// The contact force the slave exerts on the environment (truth), N.
    pub fn true_force(&self) -> Vector3<f64> {
        let w = self.truth.wrench_on_environment_crf;
        Vector3::new(w[0], w[1], w[2])
    }
}

/// The operator command of the script in the controller's form, as
/// merlin-link converts `TeleopCommand`.
pub fn operator_command(c: &ScriptCommand) -> OperatorCommand {
    match c.mode {
        TeleopMode::Rate => OperatorCommand::Rate(Vector6::from(c.twist)),
        TeleopMode::Pose => {
            let [x, y, z, w] = c.pose.orientation;
            OperatorCommand::Pose {
                position: Vector3::from(c.pose.position),
                orientation: Quaternion::new(w, x, y, z),
            }
        }
    }
}

/// The closed loop.
pub struct Rig {
    pub world: SlaveWorld,
    wout: WorldOutputs,
    pub jr3: Jr3Pipeline,
    pub player: ScriptPlayer,
    pub link: LinkCore,
    lout: LinkOutputs,
    pub wire: Wire,
    last_state: Option<(u64, SlaveState)>,
    pub config: SlaveConfig,
    pub world_config: WorldConfig,
    k: u64,
}

impl Rig {
    /// Builds every part from the shipped config files and `scenario`, with
    /// the parsers the services use: world (sim), `[control.slave]` over
    /// config/control.toml (merlin-link), `[command]` (script),
    /// config/jr3.toml (jr3-reader and the sim's calibration),
    /// config/merlin-link.toml (baud, scale: both link ends).
    pub fn new(scenario: &Scenario) -> Self {
        let text = scenario.text();
        let origin = scenario.origin.as_str();
        let arm = merlin();
        // One typed parse of the whole file, as every service does.
        let parsed = reflex_scenario::Scenario::from_toml_str(&text, origin)
            .unwrap_or_else(|e| panic!("scenario: {e}"));
        let world_config = parsed.world.clone();
        let (link_text, link_origin) = read("config/merlin-link.toml");
        let link_config = LinkConfig::from_toml_str(&link_text, &link_origin)
            .unwrap_or_else(|e| panic!("link config: {e}"));
        let (jr3_text, jr3_origin) = read("config/jr3.toml");
        let jr3_config =
            Jr3Config::from_toml_str(&jr3_text, &jr3_origin).unwrap_or_else(|e| panic!("{e}"));
        let world = SlaveWorld::new(
            &world_config,
            &arm,
            jr3_config.calibration,
            link_config.baud,
            origin,
        )
        .unwrap_or_else(|e| panic!("world: {e}"));
        let frames = Jr3Frames::from_arm(&arm).unwrap_or_else(|e| panic!("{e}"));
        let jr3 = Jr3Pipeline::new(&jr3_config, frames, &jr3_origin)
            .unwrap_or_else(|e| panic!("jr3: {e}"));
        let config = parsed
            .slave_config(&control_config())
            .unwrap_or_else(|e| panic!("{e}"));
        let q0 = nalgebra::Vector6::from(world_config.merlin.initial_q_rad);
        let link = link_core(config, q0, link_config.scale);
        let script = parsed.script().unwrap_or_else(|e| panic!("{e}")).clone();
        Self {
            world,
            wout: WorldOutputs::default(),
            jr3,
            player: ScriptPlayer::new(script),
            link,
            lout: LinkOutputs::default(),
            wire: Wire::default(),
            last_state: None,
            config,
            world_config,
            k: 0,
        }
    }

    /// The next tick to run.
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// The JR3 pose source: the link's measured MRF pose while it is fresh,
    /// else the truth (jr3-reader's order of preference).
    fn jr3_pose(&self, truth: &SlaveTruth) -> Isometry3<f64> {
        if let Some((tick, s)) = &self.last_state
            && self.k.saturating_sub(*tick) <= POSE_MAX_AGE_TICKS
            && s.status & SlaveState::STATUS_LINK_DOWN == 0
        {
            let o = s.mrf_pose.orientation;
            let q = Quaternion::new(o[3], o[0], o[1], o[2]);
            if q.norm().is_finite() && (q.norm() - 1.0).abs() < 1e-6 {
                return Isometry3::from_parts(
                    Translation3::from(Vector3::from(s.mrf_pose.position)),
                    UnitQuaternion::new_unchecked(q),
                );
            }
        }
        let [x, y, z, w] = truth.mrf_orientation_crf;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(truth.mrf_position_crf)),
            UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        )
    }

    /// One 1 kHz tick.
    pub fn step(&mut self) -> Sample {
        let k = self.k;
        self.wire.sim_step(&mut self.world, &mut self.wout);
        let truth = self.wout.truth;

        let pose = self.jr3_pose(&truth);
        let raw = Jr3Sample {
            counts: self.wout.jr3.counts,
            raw_status: self.wout.jr3.status,
            age_s: 0.0,
        };
        let (f_m, jr3_status) = match self.jr3.process(&raw, &pose) {
            Ok(o) => (o.crf, o.status),
            // jr3-reader publishes a zero wrench flagged SENSOR_ERROR.
            Err(_) => (Vector6::zeros(), reflex_jr3::status::SENSOR_ERROR),
        };
        let command = self.player.command_at(k, TICK_NS);

        let mut sample = Sample {
            k,
            truth,
            f_m,
            jr3_status,
            command,
            state: None,
            fault: None,
            phase: None,
        };
        if k.is_multiple_of(LINK_EVERY) {
            let inputs = SlaveInputs {
                // Ignored: LinkCore uses the measured angles.
                q: Vector6::zeros(),
                command: operator_command(&command),
                deadman: command.deadman,
                command_valid: command.valid,
                // Lockstep: the command and wrench of this very tick.
                command_age_s: 0.0,
                wrench: f_m,
                wrench_age_s: 0.0,
                system_fault: false,
            };
            self.wire
                .link_step(k, &mut self.link, &inputs, &mut self.lout);
            // Filled in as the service does: LinkCore leaves the count of
            // bytes written so far to it.
            let mut state = self.lout.state;
            state.host_tx_bytes = self.wire.host_tx_total;
            self.last_state = Some((k, state));
            sample.state = Some(state);
            sample.fault = self.lout.fault;
            sample.phase = Some(self.link.host().phase());
        }
        self.k += 1;
        sample
    }

    /// Runs `ticks` ticks, returning every sample.
    pub fn run(&mut self, ticks: u64) -> Vec<Sample> {
        (0..ticks).map(|_| self.step()).collect()
    }

    /// Runs until simulated time `t_s` (end of tick), returning every sample.
    pub fn run_until(&mut self, t_s: f64) -> Vec<Sample> {
        let end = (t_s * 1e9 / TICK_NS as f64).round() as u64;
        let n = end.saturating_sub(self.k);
        self.run(n)
    }

    /// Runs the whole scenario (`duration_s`).
    pub fn run_scenario(&mut self, scenario: &Scenario) -> Vec<Sample> {
        self.run_until(scenario.duration_s())
    }
}

/// Start and end (s) of each script segment.
pub fn segment_times(script: &CommandScript) -> Vec<(f64, f64, reflex_script::Segment)> {
    let mut t = 0.0;
    script
        .segments
        .iter()
        .map(|s| {
            let start = t;
            t += s.duration_s;
            (start, t, *s)
        })
        .collect()
}

/// The link states of a run, with their tick.
pub fn states(samples: &[Sample]) -> impl Iterator<Item = (&Sample, &SlaveState)> {
    samples
        .iter()
        .filter_map(|s| s.state.as_ref().map(|st| (s, st)))
}

/// Every sample of a run is finite (truth and JR3) and no state has a NaN.
pub fn assert_all_finite(samples: &[Sample]) {
    for s in samples {
        let t = &s.truth;
        let finite =
            t.q.iter()
                .chain(&t.qd)
                .chain(&t.mrf_position_crf)
                .chain(&t.mrf_orientation_crf)
                .chain(&t.mrf_velocity_crf)
                .chain(&t.contact_wrench_crf)
                .chain(&t.motor_torque_nm)
                .all(|v| v.is_finite())
                && s.f_m.iter().all(|v| v.is_finite());
        assert!(finite, "tick {}: non-finite truth or wrench", s.k);
        if let Some(st) = &s.state {
            let ok =
                st.q.iter()
                    .chain(&st.qd)
                    .chain(&st.q_cmd)
                    .chain(&st.qd_cmd)
                    .chain(&st.mrf_pose.position)
                    .chain(&st.mrf_pose.orientation)
                    .chain(&st.xdot_rate.linear)
                    .chain(&st.xdot_rate.angular)
                    .chain(&st.xdot_pose.linear)
                    .chain(&st.xdot_pose.angular)
                    .chain(&st.xdot_force.linear)
                    .chain(&st.xdot_force.angular)
                    .chain(&st.xdot_total.linear)
                    .chain(&st.xdot_total.angular)
                    .chain([&st.condition_number, &st.damping, &st.speed_scale])
                    .all(|v| v.is_finite());
            assert!(ok, "tick {}: non-finite link state {st:?}", s.k);
        }
    }
}

/// The first link tick at which the link streams (handshake and anchor done).
pub fn streaming_from(samples: &[Sample]) -> u64 {
    samples
        .iter()
        .find(|s| s.phase == Some(LinkPhase::Streaming))
        .map(|s| s.k)
        .expect("the link never reached Streaming")
}

/// Largest linear (m/s) and angular (rad/s) error of the MRF twist against
/// `twist`, the twist measured over `n` ticks (displacement / (n · 1 ms))
/// throughout `window` (consecutive ticks).
pub fn tracking_error(window: &[&Sample], twist: &[f64; 6], n: usize) -> (f64, f64) {
    let v_cmd = Vector3::new(twist[0], twist[1], twist[2]);
    let w_cmd = Vector3::new(twist[3], twist[4], twist[5]);
    let dt = n as f64 * TICK_NS as f64 * 1e-9;
    let (mut ev, mut ew) = (0.0f64, 0.0f64);
    for i in n..window.len() {
        let (a, b) = (window[i - n], window[i]);
        let v = (b.position() - a.position()) / dt;
        let w = angular_velocity(&a.orientation(), &b.orientation(), dt);
        ev = ev.max((v - v_cmd).norm());
        ew = ew.max((w - w_cmd).norm());
    }
    (ev, ew)
}

/// Angular velocity between two orientations `dt` apart (CRF axes), rad/s.
pub fn angular_velocity(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, dt: f64) -> Vector3<f64> {
    (b * a.inverse()).scaled_axis() / dt
}
