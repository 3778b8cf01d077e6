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

/// The words a `jr3_nan` fault puts on the channels, in channel order: the
/// IEEE-754 single-precision bit patterns of a quiet NaN, +∞ and −∞, read
/// as counts (a driver handing float words through the count interface).
/// Each lies far beyond the 16-bit rail, which is how the reader can tell.
pub const NON_FINITE_WORDS: [i32; 6] = {
    let nan = f32::NAN.to_bits() as i32;
    let inf = f32::INFINITY.to_bits() as i32;
    let neg = f32::NEG_INFINITY.to_bits() as i32;
    [nan, inf, neg, nan, inf, neg]
};

/// A JR3 fault of the scenario (`[[world.faults]]` `jr3_*` kinds), applied
/// to the board's delivery.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Jr3Fault {
    /// Every channel a NaN / ±∞ word ([`NON_FINITE_WORDS`]).
    Nan,
    /// Every channel pinned at ±count_limit, the board's SATURATED bit set.
    Saturate,
    /// The first faulty sample's counts and status repeat, freshly stamped.
    Stuck,
    /// No new measurement: the last one is delivered again with its stamp.
    Silent,
}

/// How long a [`Jr3Fault`] lasts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Jr3FaultLength {
    /// This many delivered samples.
    Samples(u64),
    /// Deliveries stamped within this many ns of the first faulty one.
    Duration(u64),
    /// Until the end of the run.
    ForGood,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct ActiveFault {
    fault: Jr3Fault,
    length: Jr3FaultLength,
    delivered: u64,
    /// Stamp of the first faulty delivery, ns.
    started_ns: Option<u64>,
    /// What a stuck or silent sensor repeats: a reading and its stamp.
    frozen: Option<(Jr3Reading, u64)>,
}

/// What the JR3 board delivers on `hw/jr3/raw` each tick: the model's
/// reading, or what the fault in force makes of it. One fault at a time: a
/// new one replaces the one in force. Allocation-free.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Jr3Board {
    active: Option<ActiveFault>,
    /// The last sample delivered as measured, and its stamp.
    last_good: Option<(Jr3Reading, u64)>,
}

impl Jr3Board {
    /// A board delivering the model's readings as they are.
    pub fn new() -> Self {
        Self::default()
    }

    /// `fault` from the next delivery on, for `length`.
    pub fn start(&mut self, fault: Jr3Fault, length: Jr3FaultLength) {
        self.active = Some(ActiveFault {
            fault,
            length,
            delivered: 0,
            started_ns: None,
            frozen: None,
        });
    }

    /// The fault in force, if any.
    pub fn fault(&self) -> Option<Jr3Fault> {
        self.active.map(|a| a.fault)
    }

    /// The sample delivered for the model's `reading` taken at `stamp_ns`,
    /// and the stamp it carries (`count_limit`: the calibration's rail).
    pub fn deliver(
        &mut self,
        reading: &Jr3Reading,
        stamp_ns: u64,
        count_limit: i32,
    ) -> (Jr3Reading, u64) {
        let Some(mut a) = self.active else {
            self.last_good = Some((*reading, stamp_ns));
            return (*reading, stamp_ns);
        };
        let started = *a.started_ns.get_or_insert(stamp_ns);
        let over = match a.length {
            Jr3FaultLength::Samples(n) => a.delivered >= n,
            Jr3FaultLength::Duration(ns) => stamp_ns.saturating_sub(started) >= ns,
            Jr3FaultLength::ForGood => false,
        };
        if over {
            self.active = None;
            return self.deliver(reading, stamp_ns, count_limit);
        }
        a.delivered += 1;
        let out = match a.fault {
            Jr3Fault::Nan => (
                Jr3Reading {
                    counts: NON_FINITE_WORDS,
                    ..*reading
                },
                stamp_ns,
            ),
            Jr3Fault::Saturate => (
                Jr3Reading {
                    counts: reading
                        .counts
                        .map(|c| if c < 0 { -count_limit } else { count_limit }),
                    status: reading.status | JR3_STATUS_SATURATED,
                    ..*reading
                },
                stamp_ns,
            ),
            Jr3Fault::Stuck => {
                let (frozen, _) = *a.frozen.get_or_insert((*reading, stamp_ns));
                (
                    Jr3Reading {
                        load_in_s: reading.load_in_s,
                        ..frozen
                    },
                    stamp_ns,
                )
            }
            Jr3Fault::Silent => {
                // The last measurement before the fault (this one at the
                // very first tick), with the stamp of when it was taken.
                let (frozen, taken_ns) = *a
                    .frozen
                    .get_or_insert(self.last_good.unwrap_or((*reading, stamp_ns)));
                (
                    Jr3Reading {
                        load_in_s: reading.load_in_s,
                        ..frozen
                    },
                    taken_ns,
                )
            }
        };
        self.active = Some(a);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMIT: i32 = 16384;

    fn reading(k: i32) -> Jr3Reading {
        Jr3Reading {
            counts: [k, -k, 2 * k, 0, 1, -1],
            status: 0,
            load_in_s: Vector6::repeat(f64::from(k)),
        }
    }

    /// Delivers readings `from..to` (reading k stamped k ms).
    fn deliver(b: &mut Jr3Board, from: i32, to: i32) -> Vec<(Jr3Reading, u64)> {
        (from..to)
            .map(|k| b.deliver(&reading(k), k as u64 * 1_000_000, LIMIT))
            .collect()
    }

    #[test]
    fn without_a_fault_the_reading_goes_out_as_measured() {
        let mut b = Jr3Board::new();
        for (k, (r, stamp)) in deliver(&mut b, 0, 5).into_iter().enumerate() {
            assert_eq!(r, reading(k as i32));
            assert_eq!(stamp, k as u64 * 1_000_000);
        }
    }

    #[test]
    fn nan_words_lie_beyond_the_16_bit_rail_for_the_given_samples() {
        assert_eq!(NON_FINITE_WORDS[0], 0x7FC0_0000);
        assert_eq!(NON_FINITE_WORDS[1], 0x7F80_0000);
        assert_eq!(NON_FINITE_WORDS[2] as u32, 0xFF80_0000);
        assert!(NON_FINITE_WORDS.iter().all(|w| w.unsigned_abs() > 32767));
        assert!(f32::from_bits(NON_FINITE_WORDS[0] as u32).is_nan());
        let mut b = Jr3Board::new();
        deliver(&mut b, 0, 3);
        b.start(Jr3Fault::Nan, Jr3FaultLength::Samples(2));
        let out = deliver(&mut b, 3, 6);
        assert_eq!(out[0].0.counts, NON_FINITE_WORDS);
        assert_eq!(out[1].0.counts, NON_FINITE_WORDS);
        assert_eq!(out[2].0, reading(5), "over after 2 samples");
        assert_eq!(b.fault(), None);
    }

    #[test]
    fn saturation_pins_each_channel_at_the_rail_with_its_sign() {
        let mut b = Jr3Board::new();
        b.start(Jr3Fault::Saturate, Jr3FaultLength::Samples(1));
        let (r, _) = b.deliver(&reading(7), 0, LIMIT);
        assert_eq!(r.counts, [LIMIT, -LIMIT, LIMIT, LIMIT, LIMIT, -LIMIT]);
        assert_ne!(r.status & JR3_STATUS_SATURATED, 0);
        assert_eq!(b.deliver(&reading(8), 1, LIMIT).0, reading(8));
    }

    #[test]
    fn stuck_repeats_the_first_counts_freshly_stamped() {
        let mut b = Jr3Board::new();
        deliver(&mut b, 0, 2);
        b.start(Jr3Fault::Stuck, Jr3FaultLength::Samples(3));
        let out = deliver(&mut b, 2, 6);
        for (i, (r, stamp)) in out[..3].iter().enumerate() {
            assert_eq!(r.counts, reading(2).counts);
            assert_eq!(*stamp, (2 + i as u64) * 1_000_000);
            // The truth (the load) goes on.
            assert_eq!(r.load_in_s, reading(2 + i as i32).load_in_s);
        }
        assert_eq!(out[3].0, reading(5));
    }

    #[test]
    fn silent_redelivers_the_last_measurement_with_its_stamp_until_the_duration_ends() {
        let mut b = Jr3Board::new();
        deliver(&mut b, 0, 4);
        b.start(Jr3Fault::Silent, Jr3FaultLength::Duration(3_000_000));
        let out = deliver(&mut b, 4, 9);
        // 4, 5, 6 ms are within 3 ms of the first silent delivery (4 ms).
        for (r, stamp) in &out[..3] {
            assert_eq!(r.counts, reading(3).counts);
            assert_eq!(*stamp, 3_000_000, "the stamp of the last measurement");
        }
        assert_eq!(out[3], (reading(7), 7_000_000));
        // For good: never ends.
        b.start(Jr3Fault::Silent, Jr3FaultLength::ForGood);
        let out = deliver(&mut b, 9, 2000);
        assert!(
            out.iter()
                .all(|(r, s)| r.counts == reading(8).counts && *s == 8_000_000)
        );
        assert_eq!(b.fault(), Some(Jr3Fault::Silent));
    }

    #[test]
    fn a_new_fault_replaces_the_one_in_force() {
        let mut b = Jr3Board::new();
        b.start(Jr3Fault::Silent, Jr3FaultLength::ForGood);
        deliver(&mut b, 0, 2);
        b.start(Jr3Fault::Nan, Jr3FaultLength::Samples(1));
        assert_eq!(deliver(&mut b, 2, 3)[0].0.counts, NON_FINITE_WORDS);
        assert_eq!(deliver(&mut b, 3, 4)[0], (reading(3), 3_000_000));
    }
}
