//! FK and fused FK + Jacobian of both arms (DESIGN §9: Merlin FK+J ≤ 150 ns,
//! FreFlex ≤ 200 ns), beside the same chains evaluated by the `k` crate.
//!
//! `cargo bench -p reflex-kinematics --bench kinematics`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use k::nalgebra as kna;
use nalgebra::SVector;
use reflex_kinematics::{ArmSpec, Chain};

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");

/// The same modified-DH chain in `k`: each joint's origin is
/// Rot_x(α)·Trans_x(a)·Trans_z(d)·Rot_z(offset), then Rot_z(q) about z.
fn k_chain<const N: usize>(chain: &Chain<N>) -> k::SerialChain<f64> {
    let nodes: Vec<k::Node<f64>> = chain
        .rows
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let (sa, ca) = row.alpha_prev.sin_cos();
            let rotation =
                kna::UnitQuaternion::from_axis_angle(&kna::Vector3::x_axis(), row.alpha_prev)
                    * kna::UnitQuaternion::from_axis_angle(
                        &kna::Vector3::z_axis(),
                        row.theta_offset,
                    );
            let translation = kna::Translation3::new(row.a_prev, -row.d * sa, row.d * ca);
            k::NodeBuilder::new()
                .name(&format!("joint{}", i + 1))
                .joint_type(k::JointType::Rotational {
                    axis: kna::Vector3::z_axis(),
                })
                .origin(kna::Isometry3::from_parts(translation, rotation))
                .into_node()
        })
        .collect();
    for pair in nodes.windows(2) {
        pair[1].set_parent(&pair[0]);
    }
    // The node list is non-empty: N ≥ 1 rows.
    k::SerialChain::from_end(nodes.last().expect("chain has joints"))
}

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
