//! The pure per-sample step of the reader: [`Jr3Reader::step`] turns one raw
//! sample and the current ᶜT_M into the published wrench and its status,
//! with no I/O and no heap allocation.
//!
//! The signal chain itself is `reflex_jr3::Jr3Pipeline` (decoupling + full
//! scale → payload gravity at this pose → tare → unit-DC-gain low-pass → S →
//! MRF → CRF, saturation/stale bits). This layer adds what a service needs
//! around it: the age of a sample from its stamp, tares on command (a
//! `Jr3Command` through [`Jr3Reader::command`], or at configured ticks), and
//! a fault verdict with a fixed reason text. A
//! sample the pipeline refuses (counts beyond the rail, non-finite pose)
//! yields zero wrenches flagged `SENSOR_ERROR`, so nothing bad propagates and
//! a lockstep consumer still gets its tick.
//!
//! Two readings decode but are not the load, and are flagged
//! `SENSOR_ERROR` besides their own cause, so that every consumer's
//! freshness rule (STALE | SENSOR_ERROR, e.g. force reflection's) drops
//! them at once rather than acting on them until the system fault arrives:
//! - saturated (`SATURATED`): a channel at the rail reads a lower bound of
//!   the load at best, an open gauge bridge at worst;
//! - stuck: `status.stuck_after_samples` consecutive fresh samples (each
//!   stamped later than the one before) with identical counts on all six
//!   channels. A live JR3 always shows count noise (the simulated one σ ≈
//!   1.6–3.3 counts per channel), so such a run means a frozen converter. A
//!   sample re-delivered with its old stamp is no new measurement and does
//!   not extend the run: it ages into STALE instead.

use nalgebra::{Isometry3, Vector6};
use reflex_jr3::{Jr3Error, Jr3Pipeline, Jr3Sample, status};
use reflex_msgs::{Jr3Command, Wrench6};

use crate::sensor::RawSample;

/// Why a sample is not to be trusted. Each has a fixed reason text (no
/// allocation on the hot path).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReaderFault {
    /// The sample is older than `status.stale_after_s`.
    Stale,
    /// A raw channel is at full scale.
    Saturated,
    /// The board flagged an error.
    SensorError,
    /// The pipeline refused the sample.
    Rejected(Jr3Error),
    /// The counts have not changed for `status.stuck_after_samples` fresh samples.
    Stuck,
}

impl ReaderFault {
    /// The fixed, allocation-free text logged and reported for this fault.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::Stale => "jr3-reader: JR3 sample stale (older than status.stale_after_s)",
            Self::Saturated => "jr3-reader: JR3 saturated (a channel at full scale)",
            Self::SensorError => "jr3-reader: JR3 board reports a sensor error",
            Self::Rejected(Jr3Error::CountOutOfRange { .. }) => {
                "jr3-reader: JR3 raw counts beyond the count limit"
            }
            Self::Rejected(Jr3Error::NonFinite { .. }) => {
                "jr3-reader: non-finite input (sample age or MRF pose)"
            }
            Self::Stuck => {
                "jr3-reader: JR3 counts frozen (identical for status.stuck_after_samples samples: no sensor noise)"
            }
        }
    }
}

/// One processed sample: the payload of `slave/<slave>/wrench`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReaderOutput {
    /// Tick of the raw sample.
    pub tick: u64,
    /// Wrench the slave exerts on the environment: S axes about S, MRF axes
    /// about MRF, CRF axes about MRF.
    pub s: Wrench6,
    /// The same wrench in MRF axes, about the MRF origin (N, N·m).
    pub mrf: Wrench6,
    /// The same wrench in CRF axes, about the MRF origin (N, N·m).
    pub crf: Wrench6,
    /// Bit set of `reflex_msgs::WrenchStatus` (`reflex_jr3::status`).
    pub status: u32,
    /// Age of the sample when processed, s.
    pub age_s: f64,
    /// Set when the sample must not be trusted (most severe first:
    /// rejected, sensor error, stale, saturated, stuck).
    pub fault: Option<ReaderFault>,
}

fn w6(v: &Vector6<f64>) -> Wrench6 {
    Wrench6::from_array([v[0], v[1], v[2], v[3], v[4], v[5]])
}

/// A commanded tare is flagged "loaded" when the last published wrench (in
/// S) exceeds this fraction of full scale on some axis: the bias would then
/// hold the load, so the reader warns (and still tares, as commanded).
pub const UNLOADED_FRACTION_OF_FULL_SCALE: f64 = 0.02;

/// What the reader did with one `Jr3Command`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// A tare starts with the next sample. `loaded`: the last wrench was
    /// beyond [`UNLOADED_FRACTION_OF_FULL_SCALE`] on axis `axis` (0–5 =
    /// Fx..Mz, in S) with value `value` (N or N·m).
    Tare {
        /// `(axis, value)` of the first axis beyond the threshold, or `None`.
        loaded: Option<(usize, f64)>,
    },
    /// Not a command this reader knows: ignored.
    Refused(u32),
}

/// The reader's state: the pipeline and the tare schedule.
#[derive(Debug, Clone)]
pub struct Jr3Reader {
    pipeline: Jr3Pipeline,
    /// Ticks at which a tare starts (sorted); `next_tare` indexes the next one.
    tare_ticks: Vec<u64>,
    next_tare: usize,
    tare_requested: bool,
    /// Last published wrench in S (judges whether a commanded tare is loaded).
    last_s: [f64; 6],
    commanded_tares: u64,
    refused_commands: u64,
    /// Run length that means a frozen sensor (`None`: not checked).
    stuck_after: Option<u32>,
    /// Counts and stamp of the previous sample, and how many consecutive
    /// fresh samples have carried those counts.
    previous: Option<([i32; 6], u64)>,
    run: u32,
}

impl Jr3Reader {
    /// `tare_ticks`: ticks at which a new tare starts (the arm must be
    /// unloaded for `tare.samples` samples from there).
    pub fn new(pipeline: Jr3Pipeline, mut tare_ticks: Vec<u64>) -> Self {
        tare_ticks.sort_unstable();
        tare_ticks.dedup();
        Self {
            pipeline,
            tare_ticks,
            next_tare: 0,
            tare_requested: false,
            last_s: [0.0; 6],
            commanded_tares: 0,
            refused_commands: 0,
            stuck_after: None,
            previous: None,
            run: 0,
        }
    }

    /// Flags a sensor stuck once `n` consecutive fresh samples carry
    /// identical counts (`status.stuck_after_samples`; `None`: never).
    pub fn with_stuck_after(mut self, n: Option<u32>) -> Self {
        self.stuck_after = n;
        self
    }

    /// The run length that flags a stuck sensor, if checked.
    pub fn stuck_after(&self) -> Option<u32> {
        self.stuck_after
    }

    /// Counts the run of identical counts through `raw`; true once it is
    /// long enough to mean a frozen sensor.
    fn stuck(&mut self, raw: &RawSample) -> bool {
        self.run = match self.previous {
            // Re-delivered with its old stamp: not a new measurement.
            Some((_, stamp)) if raw.stamp_ns <= stamp => self.run,
            Some((counts, _)) if counts == raw.counts => self.run.saturating_add(1),
            _ => 1,
        };
        self.previous = Some((raw.counts, raw.stamp_ns));
        self.stuck_after.is_some_and(|n| self.run >= n)
    }

    /// Tare on command: starts with the next sample.
    pub fn request_tare(&mut self) {
        self.tare_requested = true;
    }

    /// Handles one `Jr3Command::command` value: `TARE` requests a tare
    /// exactly as a `--tare-at-tick` tick does (it starts with the next
    /// sample); anything else is refused. Allocation-free.
    pub fn command(&mut self, command: u32) -> CommandOutcome {
        if command != Jr3Command::TARE {
            self.refused_commands += 1;
            return CommandOutcome::Refused(command);
        }
        self.request_tare();
        self.commanded_tares += 1;
        let full_scale = self.pipeline.calibration().full_scale();
        let loaded = (0..6).find_map(|i| {
            let v = self.last_s[i];
            (v.abs() > UNLOADED_FRACTION_OF_FULL_SCALE * full_scale[i]).then_some((i, v))
        });
        CommandOutcome::Tare { loaded }
    }

    /// Tares requested by command so far.
    pub fn commanded_tares(&self) -> u64 {
        self.commanded_tares
    }

    /// Commands refused so far (unknown values).
    pub fn refused_commands(&self) -> u64 {
        self.refused_commands
    }

    /// Puts a bias measured earlier in this run in force instead of taring
    /// (a restarted reader; see `bias_store`), cancelling the start-up tare.
    pub fn restore_tare(&mut self, bias: nalgebra::Vector6<f64>) {
        self.pipeline.restore_tare(bias);
    }

    /// The signal chain (calibration, tare state, filter) behind the reader.
    pub fn pipeline(&self) -> &Jr3Pipeline {
        &self.pipeline
    }

    /// Processes `raw` at system time `now_ns` with ᶜT_M `crf_from_mrf`.
    pub fn step(
        &mut self,
        raw: &RawSample,
        now_ns: u64,
        crf_from_mrf: &Isometry3<f64>,
    ) -> ReaderOutput {
        self.step_after_own_stall(raw, now_ns, 0, crf_from_mrf)
    }

    /// [`Self::step`] by a reader that was itself not running for
    /// `own_stall_ns` before this step (`StepContext::own_stall_ns`): that
    /// time does not count towards the sample's staleness, since the reader
    /// could not have seen a newer sample in it; the reported age is the
    /// sample's true age.
    pub fn step_after_own_stall(
        &mut self,
        raw: &RawSample,
        now_ns: u64,
        own_stall_ns: u64,
        crf_from_mrf: &Isometry3<f64>,
    ) -> ReaderOutput {
        while self.next_tare < self.tare_ticks.len() && self.tare_ticks[self.next_tare] <= raw.tick
        {
            self.next_tare += 1;
            self.tare_requested = true;
        }
        if self.tare_requested {
            self.pipeline.start_tare();
            self.tare_requested = false;
        }
        // A stamp ahead of `now` (clock skew between processes) counts as fresh.
        let age_ns = now_ns.saturating_sub(raw.stamp_ns);
        let age_s = age_ns as f64 * 1e-9;
        let sample = Jr3Sample {
            counts: raw.counts,
            raw_status: raw.status,
            age_s: age_ns.saturating_sub(own_stall_ns) as f64 * 1e-9,
        };
        let stuck = self.stuck(raw);
        match self.pipeline.process(&sample, crf_from_mrf) {
            Ok(out) => {
                let fault = if out.status & status::SENSOR_ERROR != 0 {
                    Some(ReaderFault::SensorError)
                } else if out.status & status::STALE != 0 {
                    Some(ReaderFault::Stale)
                } else if out.status & status::SATURATED != 0 {
                    Some(ReaderFault::Saturated)
                } else if stuck {
                    Some(ReaderFault::Stuck)
                } else {
                    None
                };
                let mut bits = out.status;
                if stuck || bits & status::SATURATED != 0 {
                    bits |= status::SENSOR_ERROR;
                }
                self.last_s = [out.s[0], out.s[1], out.s[2], out.s[3], out.s[4], out.s[5]];
                ReaderOutput {
                    tick: raw.tick,
                    s: w6(&out.s),
                    mrf: w6(&out.mrf),
                    crf: w6(&out.crf),
                    status: bits,
                    age_s,
                    fault,
                }
            }
            Err(e) => {
                let mut bits = status::SENSOR_ERROR;
                if self.pipeline.tare().is_tared() {
                    bits |= status::TARED;
                }
                ReaderOutput {
                    tick: raw.tick,
                    s: Wrench6::default(),
                    mrf: Wrench6::default(),
                    crf: Wrench6::default(),
                    status: bits,
                    age_s,
                    fault: Some(ReaderFault::Rejected(e)),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::build_reader;

    const MS: u64 = 1_000_000;
    /// `status.stuck_after_samples` as the e2e test sets it.
    const N: u32 = 20;

    fn reader(stuck_after: Option<u32>) -> (Jr3Reader, Isometry3<f64>) {
        let (r, pose) = build_reader(
            &reflex_test_kit::repo::config_path("jr3.toml"),
            &reflex_test_kit::repo::config_path("arms/merlin.toml"),
            1000.0,
            [0.0, -45.0, 30.0, 0.0, 45.0, 0.0].map(f64::to_radians),
            vec![],
        )
        .expect("shipped reader");
        (r.with_stuck_after(stuck_after), *pose.initial())
    }

    fn raw(tick: u64, stamp_ns: u64, counts: [i32; 6]) -> RawSample {
        RawSample {
            tick,
            stamp_ns,
            counts,
            status: 0,
        }
    }

    /// One count of noise on channel `k % 6`, like a live sensor.
    fn noisy(k: u64) -> [i32; 6] {
        let mut c = [100, -40, 900, 3, -2, 1];
        c[(k % 6) as usize] += (k % 2) as i32 + 1;
        c
    }

    #[test]
    fn identical_counts_on_fresh_samples_flag_a_stuck_sensor_at_the_nth() {
        let (mut r, x) = reader(Some(N));
        for k in 0..500 {
            let out = r.step(&raw(k, k * MS, noisy(k)), k * MS, &x);
            assert_eq!(out.fault, None, "noise never trips it (tick {k})");
        }
        let frozen = [5, -5, 800, 2, 2, 2];
        for k in 500..500 + u64::from(N) {
            let out = r.step(&raw(k, k * MS, frozen), k * MS, &x);
            let nth = k - 500 + 1;
            if nth < u64::from(N) {
                assert_eq!(out.fault, None, "sample {nth} of the run");
            } else {
                assert_eq!(out.fault, Some(ReaderFault::Stuck));
                assert_ne!(out.status & status::SENSOR_ERROR, 0);
                assert!(out.fault.unwrap().reason().contains("frozen"));
            }
        }
        // Noise again: cleared at once.
        let k = 500 + u64::from(N);
        let out = r.step(&raw(k, k * MS, noisy(k)), k * MS, &x);
        assert_eq!(out.fault, None);
        assert_eq!(out.status & status::SENSOR_ERROR, 0);
    }

    #[test]
    fn a_redelivered_sample_ages_into_stale_not_stuck() {
        let (mut r, x) = reader(Some(N));
        for k in 0..300 {
            r.step(&raw(k, k * MS, noisy(k)), k * MS, &x);
        }
        // From tick 300 on the board repeats the sample taken at 299 ms.
        let last = noisy(299);
        let mut stale_at = None;
        for k in 300..400 {
            let out = r.step(&raw(k, 299 * MS, last), k * MS, &x);
            assert_ne!(out.fault, Some(ReaderFault::Stuck), "tick {k}");
            if out.fault == Some(ReaderFault::Stale) && stale_at.is_none() {
                stale_at = Some(k);
            }
        }
        // stale_after_s = 20 ms: the first sample older than that.
        assert_eq!(stale_at, Some(299 + 21));
    }

    #[test]
    fn without_the_key_identical_counts_are_not_judged() {
        let (mut r, x) = reader(None);
        assert_eq!(r.stuck_after(), None);
        for k in 0..2000 {
            let out = r.step(&raw(k, k * MS, [0; 6]), k * MS, &x);
            assert_eq!(out.fault, None);
        }
    }

    #[test]
    fn a_saturated_reading_is_a_sensor_error_too() {
        let (mut r, x) = reader(Some(N));
        let out = r.step(&raw(1, MS, [16_384, -16_384, 16_384, 0, 0, 0]), MS, &x);
        assert_eq!(out.fault, Some(ReaderFault::Saturated));
        assert_ne!(out.status & status::SATURATED, 0);
        assert_ne!(out.status & status::SENSOR_ERROR, 0);
        // Pinned for longer than a stuck run: still reported as saturation.
        for k in 2..100 {
            let out = r.step(&raw(k, k * MS, [16_384; 6]), k * MS, &x);
            assert_eq!(out.fault, Some(ReaderFault::Saturated), "tick {k}");
        }
    }

    #[test]
    fn nan_and_infinity_words_are_refused_as_beyond_the_rail() {
        let (mut r, x) = reader(Some(N));
        let words = [
            f32::NAN.to_bits() as i32,
            f32::INFINITY.to_bits() as i32,
            f32::NEG_INFINITY.to_bits() as i32,
            0,
            0,
            0,
        ];
        let out = r.step(&raw(1, MS, words), MS, &x);
        assert_eq!(out.crf.to_array(), [0.0; 6]);
        assert_ne!(out.status & status::SENSOR_ERROR, 0);
        assert!(matches!(
            out.fault,
            Some(ReaderFault::Rejected(Jr3Error::CountOutOfRange {
                channel: 0,
                ..
            }))
        ));
    }
}
