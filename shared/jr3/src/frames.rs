//! Sign convention and frame transforms of the measured wrench.
//!
//! The sensor reads the *load*: the wrench the tool side applies to it
//! (see [`crate::calibration`]). Quasi-statically the tool is in balance
//! under the sensor, the environment and gravity, so
//!
//! ```text
//! load = gravity_load − exerted
//! ```
//!
//! where `exerted` is the wrench the slave (its tool) exerts ON the
//! environment and `gravity_load` the payload's weight (both in S about the
//! S origin). Every wrench this crate reports is `exerted` (docs/architecture.md §8): the
//! opposite sign of the sensor's measured reaction, payload removed. Pushing
//! down on a table thus reports a force along −z of the world.
//!
//! Moving the reference point: with ᴬT_B = (R, p), a wrench about B's origin
//! in B axes becomes f_A = R f_B, n_A = R n_B + p × f_A about A's origin
//! ([`reflex_kinematics::pose::transform_wrench`]).

use nalgebra::{Isometry3, UnitQuaternion, Vector6};
use reflex_kinematics::ArmSpec;
use reflex_kinematics::pose::{rotate_6, transform_wrench};

use reflex_config::ConfigError;

/// The load a sensor reads when the slave exerts `exerted_s` on the
/// environment while carrying a payload of weight `gravity_load_s` (both in S
/// about the S origin). What the sim feeds to
/// [`crate::Jr3Calibration::wrench_to_counts`].
pub fn load_from_exerted(exerted_s: &Vector6<f64>, gravity_load_s: &Vector6<f64>) -> Vector6<f64> {
    gravity_load_s - exerted_s
}

/// The wrench the slave exerts on the environment, from the sensor's load
/// and the payload's weight (inverse of [`load_from_exerted`]).
pub fn exerted_from_load(load_s: &Vector6<f64>, gravity_load_s: &Vector6<f64>) -> Vector6<f64> {
    gravity_load_s - load_s
}

/// Wrench in S about the S origin → MRF axes about the MRF origin, given
/// ᴹT_S (`mrf_from_s`).
pub fn wrench_s_to_mrf(mrf_from_s: &Isometry3<f64>, wrench_s: &Vector6<f64>) -> Vector6<f64> {
    transform_wrench(mrf_from_s, wrench_s)
}

/// Wrench in MRF axes about the MRF origin → CRF axes, still about the MRF
/// origin (the paper's "MRF relative to CRF" coordinates), given ᶜT_M.
pub fn wrench_mrf_to_crf(crf_from_mrf: &Isometry3<f64>, wrench_mrf: &Vector6<f64>) -> Vector6<f64> {
    rotate_6(&crf_from_mrf.rotation, wrench_mrf)
}

/// The fixed frames the pipeline needs, from the Merlin arm file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jr3Frames {
    /// ᴹT_S: the sensor frame in MRF (fixed: both ride on the wrist).
    pub mrf_from_s: Isometry3<f64>,
    /// ᵂT_C: CRF in World, for the direction of gravity.
    pub world_from_crf: Isometry3<f64>,
}

impl Jr3Frames {
    /// ᴹT_S = (ᵂʳT_M)⁻¹ · ᵂʳT_S from `frames.mrf_in_wrist` and
    /// `frames.sensor_in_wrist`, and ᵂT_C from `frames.crf_in_world`.
    /// A missing frame is an error naming the arm file and the key.
    pub fn from_arm(spec: &ArmSpec) -> Result<Self, ConfigError> {
        let missing = |key: &str| {
            ConfigError::new(
                &spec.origin,
                format!("frames.{key}"),
                "expected this frame: the slave arm file must give it for the JR3 sensor",
            )
        };
        let f = &spec.frames;
        let sensor = f
            .sensor_in_wrist
            .ok_or_else(|| missing("sensor_in_wrist"))?;
        let mrf = f.mrf_in_wrist.ok_or_else(|| missing("mrf_in_wrist"))?;
        let crf = f.crf_in_world.ok_or_else(|| missing("crf_in_world"))?;
        Ok(Self {
            mrf_from_s: mrf.inverse() * sensor,
            world_from_crf: crf,
        })
    }

    /// ᵂT_S for the current ᶜT_M.
    pub fn world_from_s(&self, crf_from_mrf: &Isometry3<f64>) -> Isometry3<f64> {
        self.world_from_crf * crf_from_mrf * self.mrf_from_s
    }

    /// ᵂR_S for the current ᶜT_M (all that gravity needs).
    pub fn world_from_s_rotation(&self, crf_from_mrf: &Isometry3<f64>) -> UnitQuaternion<f64> {
        self.world_from_crf.rotation * crf_from_mrf.rotation * self.mrf_from_s.rotation
    }
}
