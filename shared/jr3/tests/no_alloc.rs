//! `Jr3Pipeline::process` allocates nothing: a counting global allocator
//! proves it (docs/architecture.md §9). It counts per thread, so the other tests of this
//! binary, on threads of their own, do not disturb the count.

use crate::common;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector6};
use reflex_test_kit::alloc::allocations;

#[test]
fn process_does_not_allocate() {
    let cfg = common::config();
    let mut p = common::pipeline(&cfg);
    let limit = cfg.calibration.count_limit();
    let poses: Vec<Isometry3<f64>> = (0..16)
        .map(|k| {
            let t = k as f64 * 0.4;
            Isometry3::from_parts(
                Translation3::new(0.5, 0.1 * t.sin(), 0.3),
                UnitQuaternion::from_euler_angles(3.0 + 0.1 * t, 0.2 * t.cos(), t),
            )
        })
        .collect();
    let samples: Vec<_> = (0..16)
        .map(|k| {
            let w = Vector6::new(k as f64, -2.0, -10.0 - k as f64, 0.1, 0.0, -0.2);
            let (mut counts, _) = common::sensor_counts(&cfg, &poses[k], &w, &Vector6::zeros());
            if k == 5 {
                counts[2] = limit; // saturated
            }
            if k == 9 {
                counts[1] = limit + 10; // out of range: the error path
            }
            let mut s = common::sample(counts);
            s.age_s = if k == 7 { 1.0 } else { 0.0 };
            s
        })
        .collect();
    let mut checksum = 0.0;
    let mut errors = 0;
    let before = allocations();
    for i in 0..20_000 {
        if i == 5_000 {
            p.start_tare();
        }
        if i == 12_000 {
            p.reset_tare();
        }
        match p.process(&samples[i % 16], &poses[i % 16]) {
            Ok(out) => checksum += out.crf[2] + f64::from(out.status),
            Err(_) => errors += 1,
        }
    }
    let after = allocations();
    assert_eq!(after - before, 0, "process allocated");
    assert_eq!(errors, 20_000 / 16);
    assert!(checksum.is_finite());
}
