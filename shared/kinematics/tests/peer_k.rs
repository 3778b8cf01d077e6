//! The fused FK + Jacobian equals the `k` crate's on the same chains, so the
//! benchmark comparison with `k` measures the same computation.

use nalgebra::SVector;
use reflex_kinematics::{ArmSpec, Chain};

use crate::peer_chain;
use peer_chain::k_chain;

const MERLIN: &str = include_str!("../../../config/arms/merlin.toml");
const FREFLEX: &str = include_str!("../../../config/arms/freflex.toml");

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
