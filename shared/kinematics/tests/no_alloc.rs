//! The per-cycle kinematics (fused FK + Jacobian, FK, pose difference,
//! wrench/twist transforms, limit checks) never touch the heap: a counting
//! allocator sees no allocation on this thread while they run.

use nalgebra::{IsometryMatrix3, SVector, Vector3, Vector6};
use reflex_kinematics::{
    ArmSpec, pose_difference, shift_wrench, transform_twist, transform_wrench,
};
use reflex_test_kit::alloc::allocations;

#[test]
fn cycle_paths_do_not_allocate() {
    let merlin = ArmSpec::from_toml_str(
        include_str!("../../../config/arms/merlin.toml"),
        "config/arms/merlin.toml",
    )
    .unwrap();
    let freflex = ArmSpec::from_toml_str(
        include_str!("../../../config/arms/freflex.toml"),
        "config/arms/freflex.toml",
    )
    .unwrap();
    let m = merlin.chain.as_six().unwrap().prepared();
    let f = freflex.chain.as_seven().unwrap().prepared();
    let mrf = merlin.frames.mrf_in_wrist.unwrap();
    let mrf_m = IsometryMatrix3::from_parts(mrf.translation, mrf.rotation.to_rotation_matrix());
    let qm = SVector::<f64, 6>::new(0.1, -0.4, 0.3, 0.2, 0.5, -0.1);
    let qf = SVector::<f64, 7>::from_column_slice(&[0.1, 0.4, 0.3, -1.2, 0.5, 1.4, 0.2]);
    let wrench = Vector6::new(1.0, 2.0, 3.0, 0.1, 0.2, 0.3);

    let before = allocations();
    let mut sink = 0.0;
    for _ in 0..100 {
        let a = m.fk_and_jacobian(&qm);
        let b = m.fk_and_jacobian_of(&qm, &mrf_m);
        let c = f.fk_and_jacobian(&qf);
        let d = pose_difference(&a.pose(), &b.pose());
        let e = transform_wrench(&mrf, &wrench) + transform_twist(&mrf, &wrench);
        let g = shift_wrench(&wrench, &Vector3::new(0.1, 0.0, 0.0));
        let limits = m.chain.distance_to_limits(&qm);
        sink += a.jacobian[(0, 0)] + c.jacobian[(5, 6)] + d[0] + e[0] + g[5] + limits[0];
        sink += m.chain.fk(&qm).translation.x + f.chain.frames(&qf)[6].translation.x;
    }
    let after = allocations();
    assert!(sink.is_finite());
    assert_eq!(after - before, 0, "allocations in the cycle paths");
}
