//! Write path of the logger: CDR encoding + MCAP chunk write (zstd, chunks
//! ended every 50 ms) per message. The design budget was ~1.6 µs per message.

use criterion::{Criterion, criterion_group, criterion_main};
use reflex_logger::recorder::Recorder;
use reflex_logger::records::{self, Recordable};
use reflex_logger::ros2::{JointState, RosMessage};
use reflex_logger::views::SlaveViews;
use reflex_msgs::{SlaveState, Wrench};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn bench_write(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("reflex-logger-bench-{}", std::process::id()));
    let path = dir.join("bench.mcap");
    // The recorder never overwrites; an earlier bench run may have left one.
    let _ = std::fs::remove_file(&path);
    let mut rec = Recorder::create(&path, Duration::from_millis(50)).expect("temp file");
    let t_state = rec
        .add_topic(
            "/slave/merlin/state",
            SlaveState::SCHEMA_NAME,
            &records::schema_text::<SlaveState>().expect("schema"),
        )
        .expect("topic");
    let t_wrench = rec
        .add_topic(
            "/slave/merlin/wrench",
            Wrench::SCHEMA_NAME,
            &records::schema_text::<Wrench>().expect("schema"),
        )
        .expect("topic");
    let t_js = rec
        .add_topic(
            "/slave/merlin/joint_states",
            JointState::SCHEMA_NAME,
            &JointState::schema_text().expect("schema"),
        )
        .expect("topic");
    let mut state = SlaveState::default();
    let mut wrench = Wrench::default();
    let mut views = SlaveViews::new("merlin");
    let mut k = 0u64;
    let mut group = c.benchmark_group("logger_write");
    group.bench_function("slave_state_record", |b| {
        b.iter(|| {
            k += 1;
            state.header.seq = k;
            state.q[0] = k as f64 * 1e-3;
            rec.write(t_state, k, k, &black_box(&state).rec(), Instant::now())
                .expect("write");
        })
    });
    group.bench_function("wrench_record", |b| {
        b.iter(|| {
            k += 1;
            wrench.header.seq = k;
            wrench.crf.force[2] = k as f64;
            rec.write(t_wrench, k, k, &black_box(&wrench).rec(), Instant::now())
                .expect("write");
        })
    });
    group.bench_function("joint_states_view", |b| {
        b.iter(|| {
            k += 1;
            state.q[1] = k as f64 * 1e-3;
            let js = views.joint_states(black_box(&state), k);
            rec.write(t_js, k, k, js, Instant::now()).expect("write");
        })
    });
    group.finish();
    rec.finish().expect("finish");
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench_write);
criterion_main!(benches);
