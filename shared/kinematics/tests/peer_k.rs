//! The fused FK + Jacobian equals the `k` crate's on the same chains, so the
//! benchmark comparison with `k` measures the same computation.

use k::nalgebra as kna;
use nalgebra::SVector;
use reflex_kinematics::{ArmSpec, Chain};

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");

/// Same construction as in benches/kinematics.rs.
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
    k::SerialChain::from_end(nodes.last().unwrap())
}

fn compare<const N: usize>(chain: &Chain<N>) {
    let peer = k_chain(chain);
    assert_eq!(peer.dof(), N);
    let prepared = chain.prepared();
    for k_config in 0..8 {
        let q = SVector::<f64, N>::from_fn(|i, _| {
            let l = chain.limits[i];
            let f = ((k_config * 7 + i * 3) % 11) as f64 / 10.0;
            l.min + (l.max - l.min) * f
        });
        let q_vec: Vec<f64> = q.iter().copied().collect();
        peer.set_joint_positions_unchecked(&q_vec);
        let jk = k::jacobian(&peer);
        let tk = peer.end_transform();
        let ours = prepared.fk_and_jacobian(&q);
        for r in 0..3 {
            assert!((ours.position[r] - tk.translation.vector[r]).abs() < 1e-12);
        }
        let rk = tk.rotation.to_rotation_matrix();
        for r in 0..3 {
            for c in 0..3 {
                assert!((ours.rotation[(r, c)] - rk[(r, c)]).abs() < 1e-12);
            }
        }
        assert_eq!((jk.nrows(), jk.ncols()), (6, N));
        for r in 0..6 {
            for c in 0..N {
                let d = (ours.jacobian[(r, c)] - jk[(r, c)]).abs();
                assert!(d < 1e-12, "J[{r},{c}] differs by {d:e} at {q:?}");
            }
        }
    }
}

#[test]
fn merlin_matches_k() {
    let spec = ArmSpec::from_toml_str(MERLIN, "config/arms/merlin.toml").unwrap();
    compare(spec.chain.as_six().unwrap());
}

#[test]
fn freflex_matches_k() {
    let spec = ArmSpec::from_toml_str(FREFLEX, "config/arms/freflex.toml").unwrap();
    compare(spec.chain.as_seven().unwrap());
}
