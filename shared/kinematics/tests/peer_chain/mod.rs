//! The `k` crate (openrr) peer chain, shared by the benchmark and the test that
//! proves both compute the same FK + Jacobian (one construction, so they can't drift).

use k::nalgebra as kna;
use reflex_kinematics::Chain;

/// The same modified-DH chain in `k`: each joint's origin is
/// Rot_x(α)·Trans_x(a)·Trans_z(d)·Rot_z(offset), then Rot_z(q) about z.
pub fn k_chain<const N: usize>(chain: &Chain<N>) -> k::SerialChain<f64> {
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
