//! The slave site as one deterministic, I/O-free step: the servo CPU and its
//! serial line, the arm's joint dynamics, the contact surfaces and the JR3.
//!
//! [`SlaveWorld::step`] advances one servo period (the 1 kHz tick by
//! default). The shell passes the bytes the host wrote since the last call
//! and gets back, in [`WorldOutputs`], the bytes that finished crossing the
//! line towards the host during this tick, the JR3 sample (`hw/jr3/raw`) and
//! the truth (`sim/truth`). Nothing is allocated per step.

use nalgebra::{
    Isometry3, IsometryMatrix3, Matrix3, Point3, SMatrix, SVector, UnitQuaternion, Vector3, Vector6,
};
use reflex_jr3::Jr3Calibration;
use reflex_kinematics::{ArmSpec, JointLimit, PreparedChain};
use reflex_merlin_proto::ServoStatus;

use crate::contact::{ContactSample, ContactWorld};
use crate::joints::ArmDynamics;
use crate::jr3_model::{Jr3Model, Jr3Reading};
use crate::servo_cpu::{ServoCpu, ServoCpuConfig};
use reflex_config::ConfigError;
use reflex_scenario::world::WorldConfig;
use reflex_status::MERLIN_JOINTS;

/// Largest number of servo bytes handed out per tick (921 600 baud carries
/// 93 bytes per ms; injected garbage may add a burst; the rest waits).
pub const MAX_TX_BYTES_PER_TICK: usize = 1024;

/// Ground truth of one tick, state at the end of it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SlaveTruth {
    /// The tick just simulated (0 for the first step).
    pub tick: u64,
    /// Simulated time at the end of that tick, ns ((tick + 1) × period).
    pub time_ns: u64,
    /// Wrench the environment exerts on the tool, about the MRF origin, CRF
    /// axes (`[fx, fy, fz, nx, ny, nz]`; the moment is 0 for a point contact
    /// at the MRF). This is `SimTruth::contact_wrench_crf`.
    pub contact_wrench_crf: [f64; 6],
    /// Wrench the slave exerts on the environment: the negative of the above
    /// (the sense of `/slave/merlin/wrench_crf`).
    pub wrench_on_environment_crf: [f64; 6],
    /// Joint angles, rad.
    pub q: [f64; MERLIN_JOINTS],
    /// Joint rates, rad/s.
    pub qd: [f64; MERLIN_JOINTS],
    /// MRF origin in CRF, m.
    pub mrf_position_crf: [f64; 3],
    /// MRF orientation in CRF, unit quaternion `[x, y, z, w]` (as `Pose`).
    pub mrf_orientation_crf: [f64; 4],
    /// MRF origin velocity in CRF, m/s.
    pub mrf_velocity_crf: [f64; 3],
    /// The tool penetrates at least one surface.
    pub in_contact: bool,
    /// Deepest penetration, m.
    pub penetration_m: f64,
    /// Motor torques applied during the tick, N·m.
    pub motor_torque_nm: [f64; MERLIN_JOINTS],
    /// Noise-free load on the JR3 in S (N, N·m).
    pub jr3_load_in_s: [f64; 6],
}

/// What one step produces.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldOutputs {
    tx: [u8; MAX_TX_BYTES_PER_TICK],
    tx_len: usize,
    /// The JR3 sample for `hw/jr3/raw`.
    pub jr3: Jr3Reading,
    /// The truth for `sim/truth`.
    pub truth: SlaveTruth,
    /// The servo status word at the end of the tick.
    pub servo_status: ServoStatus,
    /// The shell must close the port (fault injection); it stays closed
    /// until [`SlaveWorld::port_reopened`].
    pub close_port: bool,
}

impl Default for WorldOutputs {
    fn default() -> Self {
        Self {
            tx: [0; MAX_TX_BYTES_PER_TICK],
            tx_len: 0,
            jr3: Jr3Reading::default(),
            truth: SlaveTruth::default(),
            servo_status: ServoStatus::default(),
            close_port: false,
        }
    }
}

impl WorldOutputs {
    /// Bytes for the host: write them to the port now.
    pub fn tx_bytes(&self) -> &[u8] {
        &self.tx[..self.tx_len]
    }
}

/// Arm kinematics at one state, in the frames the world needs.
struct Kin {
    /// MRF origin in CRF.
    x: Vector3<f64>,
    /// Its velocity in CRF.
    v: Vector3<f64>,
    /// J M⁻¹ Jᵀ of the MRF origin in CRF.
    mobility: Matrix3<f64>,
    /// Linear rows of ⁰J of the MRF origin.
    jv0: SMatrix<f64, 3, MERLIN_JOINTS>,
    /// ⁰T_MRF.
    mrf_in_0: Isometry3<f64>,
}

/// The simulated slave site.
#[derive(Clone, Debug)]
pub struct SlaveWorld {
    chain: PreparedChain<MERLIN_JOINTS>,
    mrf_in_wrist: IsometryMatrix3<f64>,
    mrf_in_wrist_iso: Isometry3<f64>,
    sensor_in_wrist: Isometry3<f64>,
    /// ᶜᴿᶠT_0.
    crf_from_0: Isometry3<f64>,
    /// ᵂT_0.
    world_from_0: Isometry3<f64>,
    inv_inertia: [f64; MERLIN_JOINTS],
    substeps: u32,
    arm: ArmDynamics,
    cpu: ServoCpu,
    contact: ContactWorld,
    jr3: Jr3Model,
    last_contact: ContactSample,
}

impl SlaveWorld {
    /// Builds the world of `cfg` (parsed from `origin`) around the Merlin of
    /// `arm`, with the JR3 `calibration` and the serial line at `baud`.
    pub fn new(
        cfg: &WorldConfig,
        arm: &ArmSpec,
        calibration: Jr3Calibration,
        baud: u32,
        origin: &str,
    ) -> Result<Self, ConfigError> {
        let arm_err = |key: &str, msg: &str| ConfigError::new(&arm.origin, key, msg);
        let chain = *arm
            .chain
            .as_six()
            .ok_or_else(|| arm_err("joints", "the simulated Merlin needs a 6-joint arm"))?;
        let f = &arm.frames;
        let mrf = f
            .mrf_in_wrist
            .ok_or_else(|| arm_err("frames.mrf_in_wrist", "required by the sim"))?;
        let sensor = f
            .sensor_in_wrist
            .ok_or_else(|| arm_err("frames.sensor_in_wrist", "required by the sim"))?;
        let crf = f
            .crf_in_world
            .ok_or_else(|| arm_err("frames.crf_in_world", "required by the sim"))?;
        if baud == 0 {
            return Err(ConfigError::new(origin, "baud", "expected a baud rate > 0"));
        }
        let limits: [JointLimit; MERLIN_JOINTS] = chain.limits;
        // `reflex up` checked this already (with the line); a world built
        // from code or another arm file must not start outside a limit either.
        if let Some((j, message)) = cfg.merlin.outside_limits(&limits, &arm.origin) {
            return Err(ConfigError::new(
                origin,
                format!("world.merlin.initial_q_deg[{j}]"),
                message,
            ));
        }
        let q0 = cfg.merlin.initial_q_rad;
        let world_from_0 = f.frame0_in_world();
        let crf_from_0 = crf.inverse() * world_from_0;
        let jr3 = Jr3Model::new(
            calibration,
            &cfg.jr3,
            sensor.inverse() * mrf,
            cfg.seed,
            origin,
        )
        .map_err(|e| ConfigError::new(origin, "world.jr3", e.to_string()))?;
        let joints = cfg.merlin.joints;
        let cpu = ServoCpu::new(
            ServoCpuConfig {
                servo: cfg.merlin.servo,
                joints,
                limits,
                baud,
            },
            &q0,
        );
        let mut world = Self {
            chain: chain.prepared(),
            mrf_in_wrist: IsometryMatrix3::from_parts(
                mrf.translation,
                mrf.rotation.to_rotation_matrix(),
            ),
            mrf_in_wrist_iso: mrf,
            sensor_in_wrist: sensor,
            crf_from_0,
            world_from_0,
            inv_inertia: joints.inertia_kg_m2.map(|i| 1.0 / i),
            substeps: cfg.merlin.physics_substeps,
            arm: ArmDynamics::new(joints, limits, q0),
            cpu,
            contact: ContactWorld::default(),
            jr3,
            last_contact: ContactSample::default(),
        };
        let start = world.kinematics();
        world.contact = ContactWorld::new(&cfg.surfaces, &start.x);
        Ok(world)
    }

    fn kinematics(&self) -> Kin {
        let q = SVector::<f64, MERLIN_JOINTS>::from(self.arm.q);
        let qd = SVector::<f64, MERLIN_JOINTS>::from(self.arm.qd);
        let fkj = self.chain.fk_and_jacobian_of(&q, &self.mrf_in_wrist);
        let jv0: SMatrix<f64, 3, MERLIN_JOINTS> = fkj
            .jacobian
            .fixed_view::<3, MERLIN_JOINTS>(0, 0)
            .into_owned();
        let r = self.crf_from_0.rotation.to_rotation_matrix().into_inner();
        let x = (self.crf_from_0 * Point3::from(fkj.position)).coords;
        let v = r * (jv0 * qd);
        let mut jm = jv0;
        for c in 0..MERLIN_JOINTS {
            let s = self.inv_inertia[c];
            jm.column_mut(c).scale_mut(s);
        }
        let mobility = r * (jm * jv0.transpose()) * r.transpose();
        Kin {
            x,
            v,
            mobility,
            jv0,
            mrf_in_0: fkj.pose(),
        }
    }

    /// One servo period. `host_bytes`: what the host wrote since the last
    /// call (may be empty). Fills `out` completely.
    pub fn step(&mut self, host_bytes: &[u8], out: &mut WorldOutputs) {
        let tick = self.cpu.tick_count();
        let t0 = self.cpu.now_ns();
        let period_ns = self.cpu.period_ns();
        let tau = self.cpu.tick(host_bytes, &self.arm.q);
        let h = period_ns as f64 * 1e-9 / f64::from(self.substeps);
        let r0_from_crf = self.crf_from_0.rotation.inverse();
        for _ in 0..self.substeps {
            let k = self.kinematics();
            let c = self.contact.evaluate(&k.x, &k.v, Some((&k.mobility, h)));
            let f0 = r0_from_crf * c.force_on_tool;
            let tau_ext_v = k.jv0.transpose() * f0;
            let tau_ext: [f64; MERLIN_JOINTS] = tau_ext_v.into();
            self.arm.integrate(&tau, &tau_ext, h);
        }
        let k = self.kinematics();
        let c = self.contact.evaluate(&k.x, &k.v, Some((&k.mobility, h)));
        self.last_contact = c;

        let contact = Vector6::new(
            c.force_on_tool.x,
            c.force_on_tool.y,
            c.force_on_tool.z,
            0.0,
            0.0,
            0.0,
        );
        let mrf_in_crf = self.crf_from_0 * k.mrf_in_0;
        let wrist_in_0 = k.mrf_in_0 * self.mrf_in_wrist_iso.inverse();
        let s_in_world = self.world_from_0 * wrist_in_0 * self.sensor_in_wrist;
        out.jr3 = self
            .jr3
            .sample(&contact, &mrf_in_crf.rotation, &s_in_world.rotation);

        let q = mrf_in_crf.rotation;
        out.truth = SlaveTruth {
            tick,
            time_ns: t0 + period_ns,
            contact_wrench_crf: contact.into(),
            wrench_on_environment_crf: (-contact).into(),
            q: self.arm.q,
            qd: self.arm.qd,
            mrf_position_crf: mrf_in_crf.translation.vector.into(),
            mrf_orientation_crf: [q.i, q.j, q.k, q.w],
            mrf_velocity_crf: k.v.into(),
            in_contact: c.in_contact(),
            penetration_m: c.penetration,
            motor_torque_nm: tau,
            jr3_load_in_s: out.jr3.load_in_s.into(),
        };
        out.servo_status = self.cpu.status();
        out.close_port = self.cpu.port_close_requested();
        out.tx_len = self.cpu.transmit(t0 + period_ns, &mut out.tx);
    }

    /// Length of one step (the servo period), ns.
    pub fn tick_period_ns(&self) -> u64 {
        self.cpu.period_ns()
    }

    /// Steps taken so far.
    pub fn tick_count(&self) -> u64 {
        self.cpu.tick_count()
    }

    /// The shell reopened the port after a requested close.
    pub fn port_reopened(&mut self) {
        self.cpu.port_reopened();
    }

    /// The true joint state.
    pub fn arm(&self) -> &ArmDynamics {
        &self.arm
    }

    /// The servo CPU (status, counters, setpoint).
    pub fn servo_cpu(&self) -> &ServoCpu {
        &self.cpu
    }

    /// The servo CPU, for fault injection.
    pub fn servo_cpu_mut(&mut self) -> &mut ServoCpu {
        &mut self.cpu
    }

    /// The surfaces.
    pub fn contact(&self) -> &ContactWorld {
        &self.contact
    }

    /// The contact at the end of the last step.
    pub fn last_contact(&self) -> &ContactSample {
        &self.last_contact
    }

    /// The JR3 model.
    pub fn jr3(&self) -> &Jr3Model {
        &self.jr3
    }

    /// The MRF pose in CRF now.
    pub fn mrf_in_crf(&self) -> Isometry3<f64> {
        self.crf_from_0 * self.kinematics().mrf_in_0
    }

    /// ⁰J of the MRF origin now (6×6, rows vx vy vz ωx ωy ωz, frame-0 axes).
    pub fn mrf_jacobian_0(&self) -> SMatrix<f64, 6, MERLIN_JOINTS> {
        let q = SVector::<f64, MERLIN_JOINTS>::from(self.arm.q);
        self.chain
            .fk_and_jacobian_of(&q, &self.mrf_in_wrist)
            .jacobian
    }

    /// ᶜᴿᶠT_0.
    pub fn crf_from_0(&self) -> &Isometry3<f64> {
        &self.crf_from_0
    }

    /// ᵂR_S now (for the payload check).
    pub fn world_from_s(&self) -> UnitQuaternion<f64> {
        let k = self.kinematics();
        (self.world_from_0 * k.mrf_in_0 * self.mrf_in_wrist_iso.inverse() * self.sensor_in_wrist)
            .rotation
    }
}
