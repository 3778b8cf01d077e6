//! JR3 decoding on arbitrary inputs: raw counts, status, age and pose
//! through the shipped pipeline (finite wrenches, or the named error the
//! first bad input calls for), and arbitrary calibrations (refused by a
//! `[calibration]` key, or decoding the extreme counts to a finite load).
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::{Isometry3, Matrix6, Quaternion, Translation3, UnitQuaternion, Vector6};
use reflex_jr3::{Jr3Calibration, Jr3Config, Jr3Error, Jr3Frames, Jr3Pipeline, Jr3Sample};
use reflex_kinematics::ArmSpec;

const JR3: &str = include_str!("../../../config/jr3.toml");
const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");

/// Reads fixed-size values off the front of the fuzzer's bytes (zeros once
/// they run out).
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

fn finite(v: &Vector6<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn pipeline() -> (Jr3Config, Jr3Pipeline) {
    let config = Jr3Config::from_toml_str(JR3, "config/jr3.toml").expect("shipped jr3.toml");
    let arm = ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").expect("shipped arm");
    let frames = Jr3Frames::from_arm(&arm).expect("sensor frames");
    let pipeline = Jr3Pipeline::new(&config, frames, "config/jr3.toml").expect("pipeline");
    (config, pipeline)
}

fn samples(mut bytes: Bytes<'_>) {
    let (config, mut pipeline) = pipeline();
    let limit = config.calibration.count_limit();
    while bytes.0.len() >= 24 {
        let counts = std::array::from_fn(|_| bytes.i32());
        let sample = Jr3Sample {
            counts,
            raw_status: bytes.u32(),
            age_s: bytes.f64(),
        };
        let t = [bytes.f64(), bytes.f64(), bytes.f64()];
        let q = [bytes.f64(), bytes.f64(), bytes.f64(), bytes.f64()];
        // A normalised rotation when the bytes give one, else as given.
        let quaternion = Quaternion::new(q[0], q[1], q[2], q[3]);
        let rotation = UnitQuaternion::try_new(quaternion, 1e-12)
            .unwrap_or_else(|| UnitQuaternion::new_unchecked(quaternion));
        let pose = Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rotation);
        let finite_pose =
            t.iter().all(|v| v.is_finite()) && rotation.coords.iter().all(|v| v.is_finite());
        match pipeline.process(&sample, &pose) {
            Ok(out) => {
                assert!(sample.age_s.is_finite() && finite_pose);
                assert!(
                    counts
                        .iter()
                        .all(|c| c.unsigned_abs() <= limit.unsigned_abs())
                );
                for v in [&out.load_s, &out.gravity_load_s, &out.s, &out.mrf, &out.crf] {
                    assert!(finite(v), "{v:?} from {sample:?} at {pose:?}");
                }
            }
            Err(Jr3Error::NonFinite { input: "age_s" }) => assert!(!sample.age_s.is_finite()),
            Err(Jr3Error::NonFinite { input }) => {
                assert_eq!(input, "crf_from_mrf");
                assert!(sample.age_s.is_finite());
            }
            Err(Jr3Error::CountOutOfRange { channel, count, .. }) => {
                assert_eq!(counts[channel], count);
                assert!(count.unsigned_abs() > limit.unsigned_abs());
            }
        }
    }
}

fn calibration(mut bytes: Bytes<'_>) {
    let decoupling = Matrix6::from_fn(|_, _| bytes.f64());
    let full_scale = Vector6::from_fn(|_, _| bytes.f64());
    let (cfs, limit) = (bytes.i32(), bytes.i32());
    match Jr3Calibration::new(decoupling, full_scale, cfs, limit, "cal.toml") {
        Err(e) => assert!(e.key.starts_with("calibration."), "{e}"),
        Ok(c) => {
            for signs in [[1; 6], [-1; 6], [1, -1, 1, -1, 1, -1]] {
                let counts = signs.map(|s| s * c.count_limit());
                let load = c.counts_to_wrench(&counts);
                assert!(finite(&load), "{counts:?} → {load:?} with {c:?}");
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode & 1 == 0 {
        samples(Bytes(rest));
    } else {
        calibration(Bytes(rest));
    }
});
