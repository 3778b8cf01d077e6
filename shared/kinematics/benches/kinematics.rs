//! FK and fused FK + Jacobian of both arms (docs/architecture.md §9: Merlin FK+J ≤ 150 ns,
//! FreFlex ≤ 200 ns), beside the same chains evaluated by the `k` crate.
//!
//! `cargo bench -p reflex-kinematics --bench kinematics`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use reflex_kinematics::{ArmSpec, Chain};

#[path = "../tests/peer_chain/mod.rs"]
mod peer_chain;
use peer_chain::k_chain;

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");

fn bench_arm<const N: usize>(c: &mut Criterion, name: &str, chain: &Chain<N>) {
    let q = SVector::<f64, N>::from_fn(|i, _| {
        let l = chain.limits[i];
        l.min + (l.max - l.min) * (0.3 + 0.05 * i as f64)
    });
    let prepared = chain.prepared();
    let mut group = c.benchmark_group(name);
    group.bench_function("fk", |b| b.iter(|| chain.fk(black_box(&q))));
    group.bench_function("fk_prepared", |b| {
        b.iter(|| prepared.fk_matrix(black_box(&q)))
    });
    group.bench_function("fk_jacobian", |b| {
        b.iter(|| prepared.fk_and_jacobian(black_box(&q)))
    });
    group.bench_function("fk_jacobian_unprepared", |b| {
        b.iter(|| chain.fk_and_jacobian(black_box(&q)))
    });
    let peer = k_chain(chain);
    let q_vec: Vec<f64> = q.iter().copied().collect();
    group.bench_function("k_fk_jacobian", |b| {
        b.iter(|| {
            peer.set_joint_positions_unchecked(black_box(&q_vec));
            let j = k::jacobian(&peer);
            (peer.end_transform(), j)
        })
    });
    group.finish();
}

/// The joint-angle trigonometry alone (six sin_cos): the floor under FK on
/// this machine, measured in the same run.
fn trigonometry(c: &mut Criterion) {
    let angles = [0.3, -1.2, 2.5, 0.7, -0.4, 1.9];
    let mut group = c.benchmark_group("trig6");
    group.bench_function("std_sin_cos", |b| {
        b.iter(|| black_box(&angles).map(f64::sin_cos))
    });
    group.finish();
}

fn kinematics(c: &mut Criterion) {
    // The shipped files are part of the build; a parse failure is a bug.
    let merlin = ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").expect("merlin.toml");
    let freflex =
        ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").expect("freflex.toml");
    bench_arm(c, "merlin", merlin.chain.as_six().expect("6 joints"));
    bench_arm(c, "freflex", freflex.chain.as_seven().expect("7 joints"));
}

criterion_group!(benches, kinematics, trigonometry);
criterion_main!(benches);
