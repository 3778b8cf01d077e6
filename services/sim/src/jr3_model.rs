//! The simulated JR3: what the sensor in frame S reads, as raw counts.
//!
//! The load on the sensor (reflex-jr3's convention: the wrench the tool side
//! applies to the sensor, force and moment about the S origin in S axes) is
//!
//! load_S = ˢX*_MRF · (contact wrench on the tool at the MRF, MRF axes)
//!        + payload weight (mass at its COM in S, gravity −z of World)
//!        + seeded Gaussian noise (σ per axis),
//!
//! then converted to counts with [`Jr3Calibration::wrench_to_counts`] (the
//! exact inverse of the reader's decoupling and full-scale path), rounded and
//! saturated at the count limit. The tool is rigid and quasi-static: the
//! contact wrench passes through it unchanged.

use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use reflex_jr3::{Jr3Calibration, Payload};
use reflex_kinematics::{rotate_6, transform_wrench};
use reflex_msgs::Jr3RawStatus;

use crate::rng::NoiseRng;
use reflex_scenario::world::Jr3SimConfig;

/// [`Jr3RawStatus::SATURATED`] as a raw word.
pub const JR3_STATUS_SATURATED: u32 = Jr3RawStatus::SATURATED.bits();
/// [`Jr3RawStatus::SENSOR_ERROR`] as a raw word (the sim never sets it).
pub const JR3_STATUS_SENSOR_ERROR: u32 = Jr3RawStatus::SENSOR_ERROR.bits();

/// One JR3 sample.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jr3Reading {
    /// Raw counts Fx, Fy, Fz, Mx, My, Mz.
    pub counts: [i32; 6],
    /// Bit set of [`Jr3RawStatus`].
    pub status: u32,
    /// The noise-free load on the sensor in S (N, N·m), for truth.
    pub load_in_s: Vector6<f64>,
}

/// The sensor model.
#[derive(Clone, Debug)]
pub struct Jr3Model {
    calibration: Jr3Calibration,
    payload: Payload,
    sigma: [f64; 6],
    rng: NoiseRng,
    /// ˢT_MRF: the MRF in S (both fixed on the wrist).
    mrf_in_s: Isometry3<f64>,
}

impl Jr3Model {
    /// A sensor with `calibration`, configured by `cfg` (payload, noise),
    /// mounted so that the MRF sits at `mrf_in_s` (ˢT_MRF); `seed` fixes the
    /// noise stream. The payload is validated by reflex-jr3 (`origin` names
    /// the scenario file in its error).
    pub fn new(
        calibration: Jr3Calibration,
        cfg: &Jr3SimConfig,
        mrf_in_s: Isometry3<f64>,
        seed: u64,
        origin: &str,
    ) -> Result<Self, reflex_jr3::ConfigError> {
        let payload = Payload::new(
            cfg.payload.mass_kg,
            Vector3::from(cfg.payload.com_m),
            &format!("{origin}: world.jr3"),
        )?;
        Ok(Self {
            calibration,
            payload,
            sigma: cfg.noise_sigma,
            rng: NoiseRng::new(seed),
            mrf_in_s,
        })
    }

    /// The calibration the counts are produced with.
    pub fn calibration(&self) -> &Jr3Calibration {
        &self.calibration
    }

    /// ˢT_MRF.
    pub fn mrf_in_s(&self) -> &Isometry3<f64> {
        &self.mrf_in_s
    }

    /// The noise-free load on the sensor in S for a contact wrench on the tool
    /// (`[f; n]` about the MRF origin, in MRF axes) with S oriented as
    /// `world_from_s` (ᵂR_S, for the payload's weight).
    pub fn load_in_s(
        &self,
        contact_on_tool_mrf: &Vector6<f64>,
        world_from_s: &UnitQuaternion<f64>,
    ) -> Vector6<f64> {
        transform_wrench(&self.mrf_in_s, contact_on_tool_mrf)
            + self.payload.gravity_load_in_s(world_from_s)
    }

    /// One sample: the contact wrench on the tool about the MRF origin in CRF
    /// axes, the MRF orientation in CRF (ᶜᴿᶠR_MRF), and ᵂR_S.
    pub fn sample(
        &mut self,
        contact_on_tool_crf: &Vector6<f64>,
        crf_from_mrf: &UnitQuaternion<f64>,
        world_from_s: &UnitQuaternion<f64>,
    ) -> Jr3Reading {
        let in_mrf = rotate_6(&crf_from_mrf.inverse(), contact_on_tool_crf);
        let load = self.load_in_s(&in_mrf, world_from_s);
        let mut noisy = load;
        for (i, sigma) in self.sigma.iter().enumerate() {
            if *sigma > 0.0 {
                noisy[i] += sigma * self.rng.standard_normal();
            }
        }
        let (counts, saturated) = self.calibration.wrench_to_counts(&noisy);
        Jr3Reading {
            counts,
            status: if saturated { JR3_STATUS_SATURATED } else { 0 },
            load_in_s: load,
        }
    }
}
