//! reflex-inproc: the whole teleoperation loop in one process. Every
//! service's pure step core is built from the same files the service reads
//! and called in the lockstep order of `docs/architecture.md` §4, with the
//! samples handed over directly instead of through iceoryx2 and the Merlin
//! link's bytes instead of through a pseudo-terminal. No channel, no
//! process, no clock: a tick costs only the physics and the control laws,
//! which is what `reflex bench lockstep` compares the multi-process loop
//! against (the cost of process isolation).
//!
//! Per 1 kHz tick k (master source; with the script as source, the script
//! replaces master-rt and force-reflection):
//! 1. **sim**: the Merlin world steps with the host bytes of the last link
//!    cycle; the FreFlex and the operator step with the motor command of
//!    master-rt's tick k − 1 (tick 0 is the initial state, unstepped);
//! 2. **jr3-reader**: the raw counts of k → `slave/{slave}/wrench` of k, with
//!    ᶜT_M from the newest link state (of a link tick ≤ k − 1);
//! 3. **master-rt**: the FreFlex I/O of k, the torque of force-reflection's
//!    tick k − 1, the newest slave state and the system state → the master
//!    state, the teleop command and the motor command of k;
//! 4. **force-reflection**: the master state and the wrench of k → the torque
//!    of k (applied by master-rt at k + 1);
//! 5. **supervisor**: the master's deadman, then the teleop command, to the
//!    engage rule (the system state the services read from k + 1 on);
//! 6. **merlin-link** (link ticks, k divisible by 4): the command and wrench
//!    of k and the servo bytes since its last cycle → `slave/{slave}/state`
//!    of k and the host bytes for the sim's next ticks.
//!
//! This is the order the processes are forced into in lockstep, so the
//! physics matches a multi-process run; only the tick at which the
//! supervisor's engage reaches the services differs (it is published on the
//! supervisor's wall-clock loop there, here on the next tick).

use std::path::Path;

use nalgebra::Vector6;
use reflex_control::{MasterRt, MasterRtInputs, ReflectionInputs, SupervisorState, TorqueCommand};
use reflex_jr3_reader::{Jr3Reader, PoseSource, RawSample, build_reader};
use reflex_merlin_link::service::operator_command;
use reflex_merlin_link::setup::LinkArgs;
use reflex_merlin_link::{LinkCore, LinkOutputs};
use reflex_msgs::{SlaveState, SystemMode, TeleopCommand, Wrench};
use reflex_runtime::config::SystemConfig;
use reflex_scenario::{CommandSource, Scenario};
use reflex_script::ScriptPlayer;
use reflex_sim::{FreflexWorld, SlaveTruth, SlaveWorld, WorldOutputs};
use reflex_supervisor::DeadmanSource;
use reflex_supervisor::state::{EngageLimits, OperatorInputs, SystemStateMachine, TeleopInput};

/// The built-in whose rate sets the link period (as in the system config).
const LINK_SERVICE: &str = "merlin-link";

/// Why the loop could not be built.
#[derive(Debug, thiserror::Error)]
pub enum InprocError {
    /// A file of one of the services could not be loaded or is inconsistent;
    /// the message names the file and key.
    #[error("{service}: {message}")]
    Setup {
        /// The service whose files failed (`sim`, `merlin-link`, …).
        service: &'static str,
        /// The loader's message, with its context chain.
        message: String,
    },
}

fn setup_err(service: &'static str) -> impl FnOnce(anyhow::Error) -> InprocError {
    move |e| InprocError::Setup {
        service,
        message: format!("{e:#}"),
    }
}

/// The master site of the loop: the cores of master-rt and force-reflection
/// and the simulated FreFlex they drive.
struct MasterSite {
    world: FreflexWorld,
    rt: MasterRt,
    reflection: reflex_control::ForceReflection,
    /// master-rt's motor command of the previous tick (for the amplifiers).
    motor: Option<[f64; 7]>,
    /// force-reflection's torque of the previous tick (for master-rt).
    torque: Option<TorqueCommand>,
    /// The FreFlex's initial state has been read (tick 0 is not stepped).
    started: bool,
}

/// Where the teleop command comes from.
enum Source {
    Script(ScriptPlayer),
    Master(Box<MasterSite>),
}

/// What one tick produced.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// The tick (0, 1, …).
    pub k: u64,
    /// `sim/truth` of the Merlin side: the state at the end of the tick.
    pub truth: SlaveTruth,
    /// The wrench the grip applies to the operator's hand (World axes), N
    /// and N·m; zero with the script as source.
    pub hand_wrench: [f64; 6],
    /// `slave/{slave}/wrench` of the tick.
    pub wrench: Wrench,
    /// `teleop/{slave}/command` of the tick.
    pub command: TeleopCommand,
    /// `slave/{slave}/state` on link ticks.
    pub state: Option<SlaveState>,
    /// The system state after the tick.
    pub system: SystemMode,
}

impl Tick {
    /// |F| of the contact force on the tool (`sim/truth`), N: the force
    /// `reflex up`'s summary reports.
    pub fn contact_force_n(&self) -> f64 {
        let f = &self.truth.contact_wrench_crf;
        (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
    }
}

/// The loop: every core of a system, stepped in lockstep order.
pub struct Loop {
    world: SlaveWorld,
    wout: WorldOutputs,
    reader: Jr3Reader,
    pose: PoseSource,
    link: LinkCore,
    lout: LinkOutputs,
    source: Source,
    operator: OperatorInputs,
    system: SystemStateMachine,
    /// Base ticks per link tick.
    link_every: u64,
    tick_ns: u64,
    /// Host bytes of the last link cycle, for the world's next steps.
    to_servo: Vec<u8>,
    /// Servo bytes since the last link cycle.
    from_servo: Vec<u8>,
    host_tx_total: u64,
    last_state: Option<SlaveState>,
    k: u64,
}

impl std::fmt::Debug for Loop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loop")
            .field("k", &self.k)
            .field("system", &self.system.mode())
            .finish()
    }
}

impl Loop {
    /// Builds every core from the files the services of `config` read, with
    /// the scenario at `scenario` (its `[world]`, `[command]`, `[operator]`,
    /// `[control.*]`), as `reflex up` would start them.
    pub fn from_files(config: &SystemConfig, scenario: &Path) -> Result<Self, InprocError> {
        let parsed = Scenario::load(scenario).map_err(|e| InprocError::Setup {
            service: "scenario",
            message: e.to_string(),
        })?;
        // Every service's files as it resolves them with no arguments.
        let (path, slave, master) = (
            &config.path,
            &config.instances.slave,
            &config.instances.master,
        );
        let sim_files = reflex_sim::SimArgs::default().files(path, slave, master);
        let tick_ns = (1e9 / config.rate_hz).round() as u64;

        let (world, _, _) = reflex_sim::build_world(
            Some(&parsed),
            &sim_files.arm,
            &sim_files.jr3,
            &sim_files.link,
        )
        .map_err(setup_err("sim"))?;
        if world.tick_period_ns() != tick_ns {
            return Err(InprocError::Setup {
                service: "sim",
                message: format!(
                    "{}: world.merlin.servo.period_us: the servo period is {} µs but the system \
                     ticks every {} µs",
                    scenario.display(),
                    world.tick_period_ns() as f64 / 1e3,
                    tick_ns as f64 / 1e3
                ),
            });
        }

        let (jr3, slave_arm) = reflex_jr3_reader::ReaderArgs::default().files(path, slave);
        let (reader, pose) = build_reader(
            &jr3,
            &slave_arm,
            config.rate_hz,
            parsed.world.merlin.initial_q_rad,
            Vec::new(),
        )
        .map_err(setup_err("jr3-reader"))?;

        let link_rate = config
            .service(LINK_SERVICE)
            .map_or(config.rate_hz, |s| s.rate_hz);
        let files = LinkArgs::default().files(path, slave);
        let setup = reflex_merlin_link::setup::load(&files, Some(scenario), link_rate)
            .map_err(setup_err("merlin-link"))?;
        let link = LinkCore::new(setup.controller, setup.link.scale, setup.period_ns);
        let link_every = reflex_runtime::clock::ticks_per_step(config.rate_hz, link_rate).max(1);

        let (source, deadman) = match parsed.command_source() {
            CommandSource::Script => {
                let script = parsed.script().map_err(|e| InprocError::Setup {
                    service: "script",
                    message: e.to_string(),
                })?;
                (
                    Source::Script(ScriptPlayer::new(script.clone())),
                    DeadmanSource::Teleop,
                )
            }
            CommandSource::Master => {
                let world =
                    reflex_sim::launch::build_master(Some(&parsed), &sim_files.master_arm, tick_ns)
                        .map_err(setup_err("sim"))?
                        .ok_or_else(|| InprocError::Setup {
                            service: "sim",
                            message: format!("{}: no master site to simulate", scenario.display()),
                        })?;
                let files = reflex_master_rt::MasterArgs::default().files(path, master);
                let setup = reflex_master_rt::load(&files, Some(scenario))
                    .map_err(setup_err("master-rt"))?;
                let rate = |name: &str| config.service(name).map_or(config.rate_hz, |s| s.rate_hz);
                let rt = setup
                    .master_rt(rate("master-rt"))
                    .map_err(setup_err("master-rt"))?;
                let reflection = setup
                    .force_reflection(rate("force-reflection"))
                    .map_err(setup_err("force-reflection"))?;
                (
                    Source::Master(Box::new(MasterSite {
                        world,
                        rt,
                        reflection,
                        motor: None,
                        torque: None,
                        started: false,
                    })),
                    DeadmanSource::Master,
                )
            }
        };
        let limits = EngageLimits {
            max_linear_rate: config.safety.engage_max_linear_rate,
            max_angular_rate: config.safety.engage_max_angular_rate,
        };
        Ok(Self {
            world,
            wout: WorldOutputs::default(),
            reader,
            pose,
            link,
            lout: LinkOutputs::default(),
            source,
            operator: OperatorInputs::new(deadman),
            system: SystemStateMachine::new(limits),
            link_every,
            tick_ns,
            to_servo: Vec::with_capacity(256),
            from_servo: Vec::with_capacity(4096),
            host_tx_total: 0,
            last_state: None,
            k: 0,
        })
    }

    /// The next tick to run.
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// The tick period, ns.
    pub fn tick_ns(&self) -> u64 {
        self.tick_ns
    }

    /// The system state as the services see it.
    fn supervisor_state(&self) -> SupervisorState {
        match self.system.mode() {
            SystemMode::Disabled => SupervisorState::Disabled,
            SystemMode::Engaged => SupervisorState::Engaged,
            SystemMode::Fault => SupervisorState::Fault,
        }
    }

    /// Runs one tick.
    pub fn step(&mut self) -> Tick {
        let k = self.k;
        let now_ns = k * self.tick_ns;
        let system = self.supervisor_state();

        // 1. sim
        self.world.step(&self.to_servo, &mut self.wout);
        self.to_servo.clear();
        self.from_servo.extend_from_slice(self.wout.tx_bytes());
        let truth = self.wout.truth;
        let mut hand_wrench = [0.0; 6];
        if let Source::Master(m) = &mut self.source {
            if let Some(torque) = m.motor.take() {
                m.world.command(&torque, true);
            }
            if m.started {
                m.world.step();
            }
            m.started = true;
            hand_wrench = m.world.outputs().hand_wrench;
        }

        // 2. jr3-reader
        let raw = RawSample {
            tick: k,
            stamp_ns: now_ns,
            counts: self.wout.jr3.counts,
            status: self.wout.jr3.status,
        };
        let (crf_from_mrf, _) = self.pose.select(k, self.last_state.as_ref());
        let out = self.reader.step(&raw, now_ns, &crf_from_mrf);
        let mut wrench = Wrench::default();
        wrench.header.tick = k;
        wrench.header.stamp_ns = now_ns;
        wrench.s = out.s;
        wrench.mrf = out.mrf;
        wrench.crf = out.crf;
        wrench.status = out.status;

        // 3.–5. the command source (and the engage rule)
        let mut command = TeleopCommand::default();
        command.header.tick = k;
        command.header.stamp_ns = now_ns;
        match &mut self.source {
            Source::Script(player) => {
                player.command_at(k, self.tick_ns).fill(&mut command);
            }
            Source::Master(m) => {
                let io = m.world.outputs();
                let slave_pose = self
                    .last_state
                    .as_ref()
                    .and_then(|s| reflex_master_rt::service::isometry(&s.mrf_pose));
                let rt = m.rt.step(&MasterRtInputs {
                    now_ns,
                    motor_angles: io.motor_angle,
                    deadman: io.switches.deadman,
                    index: io.switches.index,
                    reflect: io.switches.reflect,
                    torque: m.torque,
                    slave_pose,
                    system,
                });
                reflex_master_rt::service::fill_teleop(&rt.command, &mut command);
                m.motor = Some(rt.motor_torque.into());
                // A non-finite master state publishes no torque: master-rt's
                // fallback takes over, as with the service.
                m.torque = m
                    .reflection
                    .step(&ReflectionInputs {
                        now_ns,
                        q: rt.q,
                        qd: rt.qd,
                        reference: rt.reference_pose,
                        deadman: rt.deadman,
                        reflect: rt.reflect,
                        wrench: Some(reflex_force_reflection::slave_wrench(&wrench)),
                        system,
                    })
                    .ok()
                    .map(|t| TorqueCommand {
                        tau: t.tau.into(),
                        stamp_ns: now_ns,
                    })
                    .or(m.torque);
                if let Some(t) = self.operator.master_deadman(rt.deadman) {
                    self.system.on_teleop(t);
                }
            }
        }
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let t = self.operator.teleop(TeleopInput {
            deadman: command.deadman,
            linear_rate: norm(command.twist.linear),
            angular_rate: norm(command.twist.angular),
        });
        self.system.on_teleop(t);

        // 6. merlin-link
        let mut state = None;
        if k.is_multiple_of(self.link_every) {
            let (cmd, known) = operator_command(&command);
            let inputs = reflex_control::SlaveInputs {
                // Ignored: LinkCore uses the measured angles.
                q: Vector6::zeros(),
                command: cmd,
                deadman: command.deadman,
                command_valid: command.valid && known,
                // Lockstep: the command and wrench of this very tick.
                command_age_s: 0.0,
                wrench: Vector6::from(wrench.crf.to_array()),
                wrench_age_s: 0.0,
                system_fault: system == SupervisorState::Fault,
            };
            self.link
                .step(now_ns, &self.from_servo, &inputs, &mut self.lout);
            self.from_servo.clear();
            let tx = self.lout.tx_bytes();
            self.host_tx_total += tx.len() as u64;
            self.to_servo.extend_from_slice(tx);
            let mut s = self.lout.state;
            s.header.tick = k;
            s.header.stamp_ns = now_ns;
            s.host_tx_bytes = self.host_tx_total;
            self.last_state = Some(s);
            state = Some(s);
        }
        self.k += 1;
        Tick {
            k,
            truth,
            hand_wrench,
            wrench,
            command,
            state,
            system: self.system.mode(),
        }
    }
}
